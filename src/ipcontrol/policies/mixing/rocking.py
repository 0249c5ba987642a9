"""Rocking the seesaw's plank from stop to stop (thesis §1.1, §6.1.2): the desired CoM
taken over the pivot and back, ``seesaw.rock.switches`` times, at a pace the
controller sets from its own state.

Each switch is the S1 crossing (``seesaw.crossing``): a smooth shift from the rest
point to ``crossing.offset_m`` short of the pivot, arriving at rest (peak speed
``rock.approach_speed_m_s``); then across the pivot at ``crossing.speed_m_s`` until
the plank has tipped (past half way to the other stop); then a smooth shift over
``crossing.settle_s`` to the rest point on the new side, ``rock.rest_m`` from the pivot
(by default as far as the CoM started: S1's mirror image) plus ``crossing.hysteresis_m`` (§6.1.2: "we moved the desired center of mass slightly
further to the right when the board was tipped to the right").  The next switch
starts only once the robot has settled: the plank has rested on the stop the desired
CoM is over for ``rock.dwell_s``, the desired CoM has reached its rest point, and the
CoM estimate is within ``rock.settle_m`` of it, moving slower than
``rock.settle_m_s``.  After the last switch the desired CoM stays at its rest point.

With ``rock.rock_back``, once the plank has landed the CoM must be capturable on the
new stop: the balance policy keeps the CoP ``pivot_margin`` on the stop's side of the
pivot, and a linear-inverted-pendulum CoM whose capture point ξ = x + ẋ/ω lies beyond
that edge cannot be stopped by any CoP the rule allows (ξ̇ = ω (ξ − p) moves ξ away
from the CoP).  Then the desired CoM goes back to the rest point on the side it came
from, the pivot rule lets the CoP cross the pivot, and the plank rocks back, as the
thesis's robot's did ("as the robot compensated for the board's unexpected rotation,
it caused the board to move back to the left", §6.1.2); the switch is made again
from there.  ``rock_backs`` counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ipcontrol.policies.mixing.plank_options import CrossingOptions, RockOptions

__all__ = ["ROCK_PHASES", "RockingTarget"]

ROCK_PHASES: tuple[str, ...] = ("wait", "approach", "creep", "settle", "rest", "done")
"""The phases of :class:`RockingTarget`, in order within one switch (``wait``: before
the first one starts; ``done``: after the last)."""


def _smooth(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass
class RockingTarget:
    """The desired CoM's lateral (world x) position while rocking (module docstring).

    Args:
        rock, crossing: the options (``MixingOptions.seesaw.rock`` / ``.crossing``).
        pivot_x: the pivot's world x [m].
        plank_limit: the plank's end-stop angle [rad].
        start_x: the desired CoM at the start [m].
        start_s: when the first switch starts [s].
        dt: the control period [s] (the creep across the pivot advances by one tick's
            travel per call).
        omega: the CoM's pendulum rate sqrt(g / h) for the capture point [rad/s].
        pivot_margin: the balance policy's CoP margin on a stop's side of the pivot [m].

    Attributes:
        switches: how many switches have been made (the plank past half way).
        rock_backs: how many times the desired CoM was taken back after a landing.
        phase: the current phase (:data:`ROCK_PHASES`).
        direction: +1 / -1, the side the plank is being taken to (or rests on, after
            a switch).
    """

    rock: RockOptions
    crossing: CrossingOptions
    pivot_x: float
    plank_limit: float
    start_x: float
    start_s: float = 1.0
    dt: float = 0.001
    omega: float = 3.5
    pivot_margin: float = 0.005
    switches: int = 0
    rock_backs: int = 0
    phase: str = "wait"
    direction: int = 0
    _x: float = math.nan
    _t0: float = 0.0
    _x0: float = 0.0
    _duration: float = 0.0
    _landed_at: float | None = None

    def __post_init__(self) -> None:
        self._x = self.start_x
        side = self.start_x - self.pivot_x
        self.direction = -1 if side > 0 else 1
        if self.rock.switches <= 0:
            self.phase = "done"

    def rest_point(self, side: int) -> float:
        """The rest point on ``side`` of the pivot after the plank has tipped there [m]."""
        rest = self.rock.rest_m if self.rock.rest_m is not None else abs(self.start_x - self.pivot_x)
        return self.pivot_x + side * (rest + self.crossing.hysteresis_m)

    def _start_switch(self, time: float) -> None:
        self.phase = "approach"
        self._t0, self._x0 = time, self._x
        goal = self.pivot_x - self.direction * self.crossing.offset_m
        # a smoothstep's peak speed is 1.5 x its mean speed
        self._duration = 1.5 * abs(goal - self._x0) / self.rock.approach_speed_m_s

    def settled(self, time: float, com_x: float, com_vx: float) -> bool:
        """Whether the next switch may start (module docstring)."""
        r = self.rock
        return (
            self._landed_at is not None
            and time - self._landed_at >= r.dwell_s
            and time - self._t0 >= self._duration
            and abs(com_x - self._x) < r.settle_m
            and abs(com_vx) < r.settle_m_s
        )

    def update(self, time: float, board_angle: float, board_side: int, com_x: float, com_vx: float) -> float:
        """The desired CoM x at ``time`` [m].

        Args:
            time: [s].
            board_angle: the plank's angle [rad].
            board_side: -1 / +1 while the plank rests on its left / right stop, else 0.
            com_x, com_vx: the controller's CoM estimate [m] and its velocity [m/s].
        """
        c = self.crossing
        d = self.direction
        if self.phase == "wait" and time >= self.start_s:
            self._start_switch(time)
        tipped = board_angle * d > 0.5 * self.plank_limit
        if self.phase in ("approach", "creep") and tipped:
            self.switches += 1
            self.phase = "settle"
            self._t0, self._x0, self._duration = time, self._x, c.settle_s
            self._landed_at = None
        if self.phase == "approach":
            goal = self.pivot_x - d * c.offset_m
            s = (time - self._t0) / self._duration if self._duration > 0 else 1.0
            self._x = self._x0 + (goal - self._x0) * _smooth(s)
            if s >= 1.0:
                self.phase = "creep"
        elif self.phase == "creep":
            speed = c.speed_m_s if c.speed_m_s > 0 else self.rock.approach_speed_m_s
            limit = self.rest_point(d)
            x = self._x + d * speed * self.dt
            self._x = min(x, limit) if d > 0 else max(x, limit)
        elif self.phase in ("settle", "rest", "done") and self.switches:
            s = (time - self._t0) / self._duration if self._duration > 0 else 1.0
            self._x = self._x0 + (self.rest_point(d) - self._x0) * _smooth(s)
            if self.phase == "settle" and s >= 1.0:
                self.phase = "rest"
        if board_side == d:
            if self._landed_at is None:
                self._landed_at = time
        else:
            self._landed_at = None
        if self.rock.rock_back and board_side == d and self.phase in ("settle", "rest", "done") and self.switches:
            edge = self.pivot_x + d * self.pivot_margin
            if d * (com_x + com_vx / self.omega - edge) < 0:
                # not capturable on this stop: back over the pivot (module docstring)
                self.rock_backs += 1
                self.direction = -d
                self.phase = "settle"
                self._t0, self._x0, self._duration = time, self._x, c.settle_s
                self._landed_at = None
                return self._x
        if self.phase == "rest" and self.settled(time, com_x, com_vx):
            if self.switches >= self.rock.switches:
                self.phase = "done"
            else:
                self.direction = -d
                self._start_switch(time)
        return self._x
