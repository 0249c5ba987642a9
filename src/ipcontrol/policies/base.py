"""The controller interface.

A controller maps the estimated state to joint torques once per control tick.  It
is built against the *controller's* model instance (which may carry model errors),
never against the plant."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.world.world import World

if TYPE_CHECKING:  # the simulation layer imports the policies
    from ipcontrol.sim.config import TrialConfig


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built from.

    Attributes:
        world: the controller's model instance (separate from the plant's).
        config: the trial configuration (``controller_options`` holds its options).
        com_offset: offset added to the controller's CoM estimate, world frame [m].
    """

    world: World
    config: TrialConfig
    com_offset: np.ndarray


class Controller(Protocol):
    """A torque controller."""

    name: str

    def compute(self, state: EstimatedState) -> np.ndarray:
        """Joint torques for this tick, in actuated-joint order [N·m]."""
        ...

    def internals(self) -> dict[str, float]:
        """Named internal signals for the trace (same keys every tick)."""
        ...
