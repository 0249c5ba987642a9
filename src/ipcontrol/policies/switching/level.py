"""The mode-switching level: two mirrored commands and a decision rule (thesis §4.11, §6.3.1).

The level holds one of two commands ``±a`` (in the command coordinates of the loop
beneath; for the bongo-board the base policy's board-tilt action, so P± = the
reference ± a·basis).  Per tick it evaluates the reduced state ``x̂`` on the estimate,
mirrors it onto the P+ side (``z = x̂`` on side +1, ``z = M x̂`` on side −1) and asks the
decision rule whether to switch; a switch moves the command smoothly
(``(1 − cos πσ)/2``) to the other side over ``ramp_s`` and locks further switches out
until ``transition_s`` has passed.  Its internal state (side, time since the last
switch started) is part of the closed loop's state (thesis Fig. 4.5).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.features import FeatureMap
from ipcontrol.systems.base import FloatArray


def ramp(sigma: float) -> float:
    """The smooth shift ``(1 − cos πσ)/2`` for σ in [0, 1] (0 before, 1 after)."""
    if sigma <= 0.0:
        return 0.0
    if sigma >= 1.0:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * sigma))


def transition_command(amplitude: float, start_side: float, end_side: float, tau: float, ramp_s: float) -> float:
    """The command ``tau`` [s] into a transition from ``start_side·a`` to ``end_side·a``."""
    return amplitude * (start_side + (end_side - start_side) * ramp(tau / ramp_s))


class SwitchingPolicy:
    """The mode-switching level (module docstring).

    Args:
        fmap: the reduced state's features on the controller's world.
        decide: ``decide(z) -> bool`` on the mirrored state: switch now.
        amplitude: ``a`` [command units].
        ramp_s: the command's shift [s].
        transition_s: the lockout after a switch starts [s] (≥ ``ramp_s``).
        mirror: M (n x n), the mirror of the P− side onto the P+ side.
        offset: added to the measured features (e.g. a CoM-estimate offset).
        control_dt: the control period [s].
        filter_s: a first-order low-pass on the features (0: none).
        start_side: the side the level starts on (its command ramps from 0 to it).
        start_fraction: κ: the start ramps onto ``κ·a`` on ``start_side`` (the first
            switch then moves from ``κ·a`` to the other side's full ``a``).
    """

    name = "switch"

    def __init__(
        self,
        fmap: FeatureMap,
        decide: Callable[[FloatArray], bool],
        amplitude: float,
        ramp_s: float,
        transition_s: float,
        mirror: FloatArray,
        offset: FloatArray | None = None,
        control_dt: float = 0.001,
        filter_s: float = 0.0,
        start_side: float = 1.0,
        start_fraction: float = 1.0,
    ) -> None:
        if not 0.0 < start_fraction <= 1.0:
            raise InvalidValue(f"switching level: start_fraction must be in (0, 1], got {start_fraction}")
        if not (amplitude > 0 and ramp_s > 0 and transition_s >= ramp_s):
            raise InvalidValue(
                f"switching level: need amplitude > 0 and 0 < ramp_s <= transition_s, got {amplitude}, {ramp_s}, "
                f"{transition_s}"
            )
        self.fmap, self.decide = fmap, decide
        self.amplitude, self.ramp_s, self.transition_s = float(amplitude), float(ramp_s), float(transition_s)
        self.mirror = np.asarray(mirror, dtype=float)
        self.offset = np.zeros(len(fmap)) if offset is None else np.asarray(offset, dtype=float)
        self.dt = float(control_dt)
        self._alpha = 1.0 if filter_s <= 0 else 1.0 - math.exp(-self.dt / filter_s)
        self.side = float(start_side)
        self.start_fraction = float(start_fraction)
        self.from_side = 0.0  # the start: a ramp from the reference onto start_side
        self.tau = 0.0
        self.switches = 0
        self.x_hat = np.zeros(len(fmap))
        self.z = np.zeros(len(fmap))
        self._started = False
        self.command = np.array([self.amplitude * self.side * 0.0])

    # ------------------------------------------------------------------ internal state
    def internal_state(self) -> FloatArray:
        """(side, the side the current transition started from, time since it started [s])."""
        return np.array([self.side, self.from_side, self.tau])

    def set_internal_state(self, x: FloatArray) -> None:
        self.side, self.from_side, self.tau = float(x[0]), float(x[1]), float(x[2])

    @property
    def in_transition(self) -> bool:
        return self.tau < self.transition_s

    # ------------------------------------------------------------------ the tick
    def compute(self, state: EstimatedState) -> FloatArray:
        raw = self.fmap.at(state)
        raw += self.offset
        if not self._started:
            self.x_hat, self._started = raw, True
        else:
            self.x_hat = self.x_hat + self._alpha * (raw - self.x_hat)
        self.z = self.x_hat if self.side > 0 else self.mirror @ self.x_hat
        if not self.in_transition and self.decide(self.z):
            start = self.side * (self.start_fraction if self.switches == 0 else 1.0)
            self.from_side, self.side, self.tau = start, -self.side, 0.0
            self.switches += 1
        self.tau += self.dt
        if self.switches == 0:  # the start: from the reference onto κ·a
            u = self.start_fraction * transition_command(self.amplitude, 0.0, self.side, self.tau, self.ramp_s)
        else:
            u = transition_command(self.amplitude, self.from_side, self.side, self.tau, self.ramp_s)
        self.command = np.array([u])
        return self.command

    def set_command(self, a: FloatArray) -> None:  # the top level takes no command
        raise InvalidValue("the switching level is the top of its cascade and takes no command")
