"""The mixing controller's handling of a plank under the feet (the seesaw): the
desired CoM's crossing of the pivot, the plank-moment observer and the held-plank
detector (options ``MixingOptions.seesaw``; docs/policy_mixing.md, "The plank" and
"A hand on the plank").  :class:`PlankHandling` is a base of
:class:`~ipcontrol.policies.mixing.controller.MixingController`, whose state it reads
and updates."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ipcontrol.policies.mixing.rocking import RockingTarget

if TYPE_CHECKING:
    from ipcontrol.dynamics import DynamicsState
    from ipcontrol.estimation.kinematic import EstimatedState
    from ipcontrol.policies.mixing.options import MixingOptions
    from ipcontrol.policies.mixing.solve import MixingSolution
    from ipcontrol.policies.mixing.subpolicies import MixingTick

FloatArray = NDArray[np.float64]


class PlankHandling:
    """The plank's part of the mixing controller (module docstring)."""

    options: MixingOptions
    dt: float
    board_dof: int
    board_qadr: int
    board_limit: float
    pivot_x: float
    plank_inertia: float
    nc_feet: int
    _com0: FloatArray
    _tipped_at: tuple[float, float] | None
    _last_target_x: float
    _held: bool
    _held_x: float | None
    _hand: float
    _hand_rate_prev: float | None
    _plank_ext: float
    _plank_rate_prev: float | None
    _stop: float
    _last: MixingSolution | None
    _rocking: RockingTarget | None = None

    def _jc(self, dyn: DynamicsState) -> FloatArray:
        """The constraint Jacobian of this tick, with the plank's end-stop row
        (the controller's)."""
        raise NotImplementedError

    def _com_target(self, tick: MixingTick) -> FloatArray:
        """The desired CoM of :meth:`_com_target_nominal`; while a hand holds the plank
        (``seesaw.hand.detect_nm``) it moves towards the pivot, to ``seesaw.hand.com_margin_m`` on its
        side of it, at ``seesaw.hand.com_speed_m_s`` (a plank let go there starts slowly; a
        little load stays on the hand, so that it is still seen) and afterwards back at
        ``seesaw.crossing.speed_m_s`` (or the same speed)."""
        target = self._com_target_nominal(tick)
        o = self.options
        if o.seesaw.hand.detect_nm <= 0 or o.seesaw.hand.com_speed_m_s <= 0 or self.board_dof < 0:
            return target
        if self._held_x is None and not self._held:
            return target
        nominal = float(target[0])
        side = math.copysign(1.0, nominal - self.pivot_x)
        goal = (
            self.pivot_x + side * min(o.seesaw.hand.com_margin_m, abs(nominal - self.pivot_x))
            if self._held
            else nominal
        )
        x = float(target[0]) if self._held_x is None else self._held_x
        speed = (
            o.seesaw.hand.com_speed_m_s if self._held else (o.seesaw.crossing.speed_m_s or o.seesaw.hand.com_speed_m_s)
        )
        x += float(np.clip(goal - x, -speed * self.dt, speed * self.dt))
        self._held_x = None if (not self._held and x == goal) else x
        return np.array([x, target[1]])

    def _com_target_nominal(self, tick: MixingTick) -> FloatArray:
        """The desired CoM.  ``shift`` (S1) on the seesaw: (a) a smooth shift from the
        start to ``seesaw.crossing.offset_m`` short of the pivot over ``com.shift_duration_s``,
        arriving at rest; (b) then across the pivot at ``seesaw.crossing.speed_m_s`` until the
        plank has tipped (past half way to the other stop); (c) then a smooth shift to
        the end point plus the hysteresis over ``seesaw.crossing.settle_s``.  The CoM has to reach
        the pivot slowly: its momentum there goes into the light plank.  Without a
        plank (or with ``seesaw.crossing.speed_m_s`` = 0) one smooth shift to the end."""
        o = self.options
        c0 = self._com0
        if o.com.target == "hold" or (o.com.target == "rock" and self.board_dof < 0):
            return c0
        if o.com.target == "rock":
            if self._rocking is None:
                self._rocking = RockingTarget(
                    o.seesaw.rock,
                    o.seesaw.crossing,
                    self.pivot_x,
                    self.board_limit,
                    float(c0[0]),
                    o.com.shift_start_s,
                    self.dt,
                    omega=math.sqrt(float(np.linalg.norm(tick.state.gravity)) / max(tick.com_height, 1e-6)),
                    pivot_margin=o.seesaw.transit.pivot_margin_m,
                )
            x = self._rocking.update(
                tick.time, tick.board_angle, tick.board_side, float(tick.com_xy[0]), float(tick.com_vel_xy[0])
            )
            return np.array([x, c0[1]])
        c1x = -c0[0] if o.com.shift_to_m is None else o.com.shift_to_m
        direction = math.copysign(1.0, c1x - c0[0]) if c1x != c0[0] else 0.0
        tipped = bool(direction) and tick.board_angle * direction > 0.5 * self.board_limit
        t = tick.time - o.com.shift_start_s
        if self.board_dof < 0 or o.seesaw.crossing.speed_m_s <= 0 or not direction:
            s = float(np.clip(t / max(o.com.shift_duration_s, 1e-9), 0.0, 1.0))
            x = c0[0] + (c1x - c0[0]) * s * s * (3 - 2 * s)
            if tipped:
                x += direction * o.seesaw.crossing.hysteresis_m
            return np.array([x, c0[1]])
        if tipped and self._tipped_at is None:
            self._tipped_at = (tick.time, self._last_target_x)
        if self._tipped_at is not None:
            t_tip, x_tip = self._tipped_at
            s = float(np.clip((tick.time - t_tip) / max(o.seesaw.crossing.settle_s, 1e-9), 0.0, 1.0))
            x = x_tip + (c1x + direction * o.seesaw.crossing.hysteresis_m - x_tip) * s * s * (3 - 2 * s)
        else:
            xa = self.pivot_x - direction * o.seesaw.crossing.offset_m
            s = float(np.clip(t / max(o.com.shift_duration_s, 1e-9), 0.0, 1.0))
            x = c0[0] + (xa - c0[0]) * s * s * (3 - 2 * s)
            if t > o.com.shift_duration_s:
                x = xa + direction * o.seesaw.crossing.speed_m_s * (t - o.com.shift_duration_s)
                if (x - c1x) * direction > 0:
                    x = c1x
        self._last_target_x = x
        return np.array([x, c0[1]])

    def _update_plank_observer(self, state: EstimatedState) -> None:
        """The plank-moment observer (``seesaw.plank.observer_gain``): while the plank is free,
        the measured plank acceleration minus the one the last solve planned, times the
        plank's inertia, integrated with the gain; zero while it rests on a stop."""
        gain = self.options.seesaw.plank.observer_gain
        if self.board_dof < 0 or gain <= 0:
            return
        rate = float(state.qvel[self.board_dof])
        prev, self._plank_rate_prev = self._plank_rate_prev, rate
        if self._stop or prev is None or self._last is None:
            self._plank_ext = 0.0
            return
        measured = (rate - prev) / self.dt
        planned = float(self._last.qacc[self.board_dof])
        self._plank_ext += gain * self.plank_inertia * (measured - planned)
        self._plank_ext = float(np.clip(self._plank_ext, -200.0, 200.0))

    def _update_hand(self, state: EstimatedState, dyn: DynamicsState, lam_obs: FloatArray | None) -> None:
        """The held-plank detector (``seesaw.hand.detect_nm``): the plank's equation of motion
        with the measured plank acceleration and foot loads leaves the moment of an
        outside agent (and, on a stop, the stop's, so it is judged only off the stops
        or while already held, when the model's constraint load is added back)."""
        o = self.options
        if self.board_dof < 0 or o.seesaw.hand.detect_nm <= 0 or lam_obs is None:
            return
        b = self.board_dof
        rate = float(state.qvel[b])
        prev, self._hand_rate_prev = self._hand_rate_prev, rate
        if prev is None:
            return
        acc = (rate - prev) / self.dt
        lam = lam_obs.copy()
        lam[self.nc_feet :] = 0.0
        raw = float(dyn.mass_matrix[b, b]) * acc + float(dyn.bias[b] - dyn.passive[b])
        raw -= float(self._jc(dyn)[:, b] @ lam)
        board = float(state.qpos[self.board_qadr])
        on_stop = abs(board) >= self.board_limit - 0.004 and rate * math.copysign(1.0, board) > -0.02
        if on_stop:
            # the stop's load is not told apart from a hand's there; a plank held on
            # its stop is the stop's row in the model anyway
            raw, self._held = 0.0, False
        self._hand += min(1.0, self.dt / max(o.seesaw.hand.filter_s, 1e-9)) * (raw - self._hand)
        if not self._held and abs(self._hand) > o.seesaw.hand.detect_nm and not on_stop:
            self._held = True
        elif (
            self._held
            and abs(self._hand) < 0.5 * o.seesaw.hand.detect_nm
            and abs(rate) >= o.seesaw.hand.release_rate_rad_s
        ):
            # let go: nothing pushes and the plank moves (a plank at rest with no load on
            # the hand is the same as a held one)
            self._held = False
