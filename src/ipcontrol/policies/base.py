"""The controller interface.

A controller maps the estimated state to joint torques once per control tick.  It
is built from a :class:`ControllerContext`: the *controller's* model instance (which may
carry model errors), never the plant, the world its models are built on, the model
errors drawn for the trial, and its resolved options."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.world.model_errors import ModelErrors
from ipcontrol.world.world import World


class TrialSettings(Protocol):
    """What a controller may read of the trial it runs in
    (:class:`ipcontrol.sim.TrialConfig` has every one of these)."""

    @property
    def task(self) -> str: ...
    @property
    def plant(self) -> str: ...
    @property
    def controller(self) -> str: ...
    @property
    def seed(self) -> int: ...
    @property
    def duration_s(self) -> float: ...
    @property
    def control_rate_hz(self) -> float: ...
    @property
    def control_dt(self) -> float: ...
    @property
    def pushes(self) -> tuple[Any, ...]: ...
    @property
    def holds(self) -> tuple[Any, ...]: ...
    @property
    def umbilical_n(self) -> float: ...
    @property
    def mass_error(self) -> float: ...
    @property
    def mass_error_scope(self) -> str: ...
    @property
    def com_offset_m(self) -> float: ...
    @property
    def initial_board_angle_rad(self) -> float: ...
    @property
    def initial_roller_x_m(self) -> float: ...
    @property
    def estimator(self) -> str: ...
    @property
    def joint_zero_offset_std_rad(self) -> float: ...
    @property
    def joint_zero_offsets_rad(self) -> Mapping[str, float]: ...
    @property
    def signals(self) -> Mapping[str, Any]: ...
    @property
    def physics(self) -> Any: ...
    @property
    def failure(self) -> Any: ...
    @property
    def controller_options(self) -> Mapping[str, Any]: ...


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built from.

    Attributes:
        world: the controller's model instance (separate from the plant's; it carries
            the mass errors unless they are confined to model building, scope
            ``"models"`` of a controller that builds models).
        config: the trial configuration (``controller_options`` holds its options as
            plain data).
        com_offset: offset added to the controller's CoM estimate, world frame [m].
        model_world: the world a model-building controller builds its models on: an
            instance of the trial's description carrying the trial's mass errors in
            either scope (:attr:`model_errors`).
        model_errors: what was drawn for the trial (mass factors, CoM offset, scope).
        options: the controller's resolved options (an instance of its options class;
            :func:`ipcontrol.controllers.make_controller` sets it), or None when the
            controller was handed in without a registry entry.
    """

    world: World
    config: TrialSettings
    com_offset: np.ndarray
    model_world: World
    model_errors: ModelErrors
    options: Any = None


class Controller(Protocol):
    """A torque controller.

    Optional: ``internals_into(out)`` (the values of :meth:`internals` written into an
    array, in the same key order) and ``model_provenance()`` (one dict per cascade level
    that has a model: ``level``, ``name``, ``kind``, ``fingerprint``,
    ``loop_fingerprint``), which the trial's summary records under ``"models"``."""

    name: str

    def compute(self, state: EstimatedState) -> np.ndarray:
        """Joint torques for this tick, in actuated-joint order [N·m]."""
        ...

    def internals(self) -> dict[str, float]:
        """Named internal signals for the trace (same keys every tick)."""
        ...


ControllerFactory = Callable[[ControllerContext], Controller]
"""Builds a controller for a trial from its context."""
