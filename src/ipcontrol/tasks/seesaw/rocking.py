"""The seesaw's plank from stop to stop, read off a trace (thesis §1.1, §6.1.2): where
it came to rest, how many times it changed ends, and whether it rocked back.

A *rest* is a stretch of at least ``rest_s`` with the plank within ``tol_rad`` of one
of its end stops (±``limit_rad``).  An *end switch* is a rest on the other stop than
the rest before it: the plank left one stop and came to rest on the other.  A
*rock-back* is a switch that undoes the one before it after a rest shorter than
``rock_back_s``: the plank came down on the new stop and went straight back, as
the thesis's robot did once ("it caused the board to move back to the left. Then
... the board shifted one final time", §6.1.2).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.world.props import SEESAW_HALF_RANGE_RAD

__all__ = [
    "REST_S",
    "ROCK_BACK_S",
    "TOL_RAD",
    "BoardRest",
    "board_end_switches",
    "board_rests",
    "board_rock_backs",
    "rocking_summary",
]

TOL_RAD = 0.01
"""A plank within this of an end stop is on it [rad] (0.57°)."""
REST_S = 0.2
"""It rests there once it has stayed this long [s]."""
ROCK_BACK_S = 2.0
"""A switch back after a rest shorter than this is a rock-back [s]."""


@dataclass(frozen=True)
class BoardRest:
    """One rest of the plank on an end stop.

    Attributes:
        side: -1 (left stop, negative angle) or +1 (right stop).
        start_s: when the plank came onto the stop [s].
        end_s: when it left it (or the trace ended) [s].
    """

    side: int
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        """How long it rested [s]."""
        return self.end_s - self.start_s


def board_rests(
    time: Sequence[float] | np.ndarray,
    angle: Sequence[float] | np.ndarray,
    *,
    limit_rad: float = SEESAW_HALF_RANGE_RAD,
    tol_rad: float = TOL_RAD,
    rest_s: float = REST_S,
) -> list[BoardRest]:
    """The plank's rests on its end stops, in time order (module docstring).  Two
    rests on the same stop with a departure between them that reached no other stop
    are kept apart (the plank left and came back).

    Raises:
        InvalidValue: ``time`` and ``angle`` of different lengths, or a non-positive
            ``limit_rad`` / ``tol_rad``.
    """
    t = np.asarray(time, dtype=float)
    a = np.asarray(angle, dtype=float)
    if t.shape != a.shape or t.ndim != 1:
        raise InvalidValue(f"time and angle must be 1-D of one length, got {t.shape} and {a.shape}")
    if not (limit_rad > 0 and tol_rad > 0):
        raise InvalidValue(f"limit_rad and tol_rad must be > 0, got {limit_rad!r}, {tol_rad!r}")
    side = np.where(a >= limit_rad - tol_rad, 1, np.where(a <= -limit_rad + tol_rad, -1, 0))
    rests: list[BoardRest] = []
    if not len(t):
        return rests
    # runs of a constant side
    edges = np.flatnonzero(np.diff(side)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t)]])
    for i0, i1 in zip(starts, ends, strict=True):
        s = int(side[i0])
        if s == 0:
            continue
        t0 = float(t[i0])
        t1 = float(t[i1]) if i1 < len(t) else float(t[-1])
        if t1 - t0 >= rest_s:
            rests.append(BoardRest(s, t0, t1))
    return rests


def board_end_switches(rests: Sequence[BoardRest]) -> int:
    """How many times the plank left one stop and came to rest on the other."""
    return sum(1 for prev, cur in itertools.pairwise(rests) if cur.side != prev.side)


def board_rock_backs(rests: Sequence[BoardRest], rock_back_s: float = ROCK_BACK_S) -> list[float]:
    """The times [s] the plank rocked back: it came to rest on a new stop for less
    than ``rock_back_s`` and returned to the one it had come from.  The switch that
    follows a rock-back is not one itself (left, right briefly, left briefly, right
    is one rock-back)."""
    out = []
    i = 1
    while i + 1 < len(rests):
        a, b, c = rests[i - 1], rests[i], rests[i + 1]
        if a.side != b.side and c.side == a.side and b.duration_s < rock_back_s:
            out.append(b.end_s)
            i += 2
        else:
            i += 1
    return out


def rocking_summary(trace: Any, limit_rad: float = SEESAW_HALF_RANGE_RAD) -> dict[str, Any]:
    """The summary entries of a seesaw trial (``trace``: anything with ``time`` and
    ``board.angle`` columns, e.g. an ``ipcontrol.sim.Trace``): ``board_end_switches``,
    ``board_rock_backs`` (how many) and ``board_rest_sides`` (the stop of each
    rest, -1 / +1, in order)."""
    rests = board_rests(np.asarray(trace["time"]), np.asarray(trace["board.angle"]), limit_rad=limit_rad)
    return {
        "board_end_switches": board_end_switches(rests),
        "board_rock_backs": len(board_rock_backs(rests)),
        "board_rest_sides": [r.side for r in rests],
    }
