"""What the trial plots show, computed from a trace without drawing anything.

:func:`trial_figures` picks the series to plot from a :class:`~ipcontrol.sim.Trace`
(skipping columns the trace does not have, and the board and roller columns of a world
without them, which the trace holds as zeros) and reduces long series to a min/max
envelope, so :mod:`ipcontrol.reports.plots` only has to draw them.  The trial's pushes
and holds (:func:`events_of`) are shaded spans, its failure a vertical line.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.trace import Trace

MAX_POINTS = 4000
"""Longest series drawn as is; longer ones are reduced to a min/max envelope."""


@dataclass(frozen=True)
class Series:
    """One line: ``y`` against ``x`` (already scaled to the panel's units)."""

    label: str
    x: np.ndarray
    y: np.ndarray
    color: str | None = None  # None: the colour cycle
    linestyle: str | None = None  # None: by position in the panel


@dataclass(frozen=True)
class Event:
    """Something done to the robot over a time window: a push or a hand on the plank."""

    kind: str  # "push" or "hold"
    start_s: float
    end_s: float
    label: str  # e.g. "push pelvis +20 N x", "hold board -0.09 rad"


@dataclass(frozen=True)
class Panel:
    """One set of axes."""

    ylabel: str
    series: tuple[Series, ...]
    hlines: tuple[float, ...] = ()
    legend: bool = True


@dataclass(frozen=True)
class FigureSpec:
    """One PNG file (``<name>.png``): panels stacked over a shared time axis."""

    name: str
    title: str
    panels: tuple[Panel, ...]
    markers: tuple[tuple[float, str], ...] = field(default=())  # (time [s], label) vertical lines
    events: tuple[Event, ...] = field(default=())  # shaded spans
    marker_colours: tuple[str, ...] = field(default=())  # per marker; () or too few: red


def events_of(config: TrialConfig | None) -> tuple[Event, ...]:
    """The pushes and holds of a trial, in start order (none for ``None``)."""
    if config is None:
        return ()
    out = [
        Event("push", p.start_s, p.start_s + p.duration_s, f"push {p.target} {p.force_n:+g} N {p.axis}")
        for p in config.pushes
    ]
    out += [
        Event("hold", h.start_s, h.start_s + h.move_s + h.hold_s, f"hold {h.target} {h.angle_rad:+g} rad")
        for h in config.holds
    ]
    return tuple(sorted(out, key=lambda e: (e.start_s, e.end_s, e.label)))


def decimate(x: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a series to at most ``max_points`` points keeping each bucket's min and max."""
    n = len(x)
    if n <= max_points:
        return x, y
    buckets = max(max_points // 2, 1)
    edges = np.linspace(0, n, buckets + 1).astype(int)
    xs: list[float] = []
    ys: list[float] = []
    for a, b in itertools.pairwise(edges.tolist()):
        if b <= a:
            continue
        seg = y[a:b]
        if np.all(np.isnan(seg)):
            xs.append(float(x[a]))
            ys.append(math.nan)
            continue
        i, j = int(np.nanargmin(seg)), int(np.nanargmax(seg))
        for k in sorted({i, j}):
            xs.append(float(x[a + k]))
            ys.append(float(seg[k]))
    return np.asarray(xs), np.asarray(ys)


def _series(
    trace: Trace, column: str, label: str, scale: float = 1.0, relative: bool = False, absent_if_zero: bool = False
) -> Series | None:
    """``column`` against time, times ``scale`` (minus its first value if ``relative``);
    None where the trace lacks it, or (``absent_if_zero``) where it is exactly zero
    throughout (a body the world does not have: ``stand`` has no board or roller)."""
    if column not in trace or "time" not in trace or len(trace) == 0:
        return None
    y = np.asarray(trace[column], float)
    if absent_if_zero and not np.any(y):
        return None
    if relative:
        y = y - y[0]
    x, y = decimate(np.asarray(trace["time"], float), y * scale)
    return Series(label, x, y)


def _panel(
    ylabel: str, items: list[Series | None], hlines: tuple[float, ...] = (), legend: bool = True
) -> Panel | None:
    series = tuple(s for s in items if s is not None)
    return Panel(ylabel, series, hlines, legend) if series else None


def _figure(
    name: str,
    title: str,
    panels: list[Panel | None],
    markers: tuple[tuple[float, str], ...],
    events: tuple[Event, ...] = (),
) -> FigureSpec | None:
    kept = tuple(p for p in panels if p is not None)
    return FigureSpec(name, title, kept, markers, events) if kept else None


def _joint_groups(names: list[str], robot: str | None = None) -> list[tuple[str, list[str]]]:
    """The torque panels' joint groups, from the robot's description (its ``legs``
    group split by side; ``arms``; the rest)."""
    from ipcontrol.world.robot import load_robot

    r = load_robot(robot)
    legs = {side: set(leg.values()) for side, leg in r.legs.items()}
    leg_group = set(r.leg_joints)
    arms = set(r.groups.get("arms", ()))
    groups: dict[str, list[str]] = {"left leg": [], "right leg": [], "arms": [], "torso and neck": []}
    for n in names:
        if n in leg_group:
            side = "left" if n in legs["left"] or ("left" in n and n not in legs["right"]) else "right"
            groups[f"{side} leg"].append(n)
        elif n in arms:
            groups["arms"].append(n)
        else:
            groups["torso and neck"].append(n)
    return [(g, members) for g, members in groups.items() if members]


def title_of(summary: Mapping[str, Any]) -> str:
    """``bongo · pd · ideal · seed 0 — balanced`` (or ``failed: foot_rolled at 1.23 s``)."""
    parts = [str(summary[k]) for k in ("task", "controller", "plant") if summary.get(k) is not None]
    if summary.get("seed") is not None:
        parts.append(f"seed {summary['seed']}")
    head = " · ".join(parts) or "trial"
    return f"{head} — {outcome_of(summary)}"


def outcome_of(summary: Mapping[str, Any]) -> str:
    """``balanced`` or ``failed: <reason> at <t> s``."""
    if summary.get("balanced", summary.get("failure") is None):
        return "balanced"
    reason = summary.get("failure") or "failure"
    t = summary.get("failure_time_s")
    return f"failed: {reason}" + (f" at {float(t):.3f} s" if isinstance(t, int | float) else "")


def trial_figures(trace: Trace, summary: Mapping[str, Any], events: tuple[Event, ...] = ()) -> list[FigureSpec]:
    """The figures of a trial: board, positions, cop, torques (those the trace supports),
    each with ``events`` (:func:`events_of`) and the failure marked."""
    title = title_of(summary)
    markers: tuple[tuple[float, str], ...] = ()
    t_fail = summary.get("failure_time_s")
    if isinstance(t_fail, int | float) and math.isfinite(t_fail):
        markers = ((float(t_fail), str(summary.get("failure") or "failure")),)
    deg = 180.0 / math.pi
    figs = [
        _figure(
            "board",
            title,
            [
                _panel(
                    "board angle [deg]",
                    [_series(trace, "board.angle", "board angle", deg, absent_if_zero=True)],
                    legend=False,
                ),
                _panel(
                    "board rate [deg/s]",
                    [_series(trace, "board.rate", "board rate", deg, absent_if_zero=True)],
                    legend=False,
                ),
            ],
            markers,
            events,
        ),
        _figure(
            "positions",
            title,
            [
                _panel(
                    "lateral x [m]",
                    [_series(trace, "roller.x", "roller x", absent_if_zero=True), _series(trace, "com.x", "CoM x")],
                ),
                _panel(
                    "roller velocity [m/s]",
                    [_series(trace, "roller.xdot", "roller ẋ", absent_if_zero=True)],
                    legend=False,
                ),
                _panel("CoM fore-aft y [m]", [_series(trace, "com.y", "CoM y")], legend=False),
                _panel(
                    "CoM height change [mm]",
                    [_series(trace, "com.z", "CoM z - z(0)", 1000.0, relative=True)],
                    legend=False,
                ),
            ],
            markers,
            events,
        ),
        _figure(
            "cop",
            title,
            [
                _panel(
                    "CoP margin [m]",
                    [_series(trace, "cop_margin.left", "left foot"), _series(trace, "cop_margin.right", "right foot")],
                    hlines=(0.0,),
                ),
                _panel(
                    "normal force [N]",
                    [_series(trace, "force.left.z", "left foot"), _series(trace, "force.right.z", "right foot")],
                ),
            ],
            markers,
            events,
        ),
    ]
    joint_names, _ = trace.group("tau")
    torque_panels: list[Panel | None] = [
        _panel(f"{group} torque [N·m]", [_series(trace, f"tau.{j}", j) for j in members])
        for group, members in _joint_groups(joint_names, summary.get("robot"))
    ]
    figs.append(_figure("torques", title, torque_panels, markers, events))
    return [f for f in figs if f is not None]
