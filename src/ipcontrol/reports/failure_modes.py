"""Failure modes of a balance trial, classified from its trace (§6.4, Figs. 6.7–6.12).

The thesis names three ways its bongo-board controller failed on hardware and one more
that simulation produced at once:

- ``high_frequency_pose``: the body pose oscillates fast (≈ 10 Hz in simulation with a
  small :math:`K_s`, Figs. 6.7–6.8, 6.16–6.17) — the pose controller itself is unstable;
- ``bang_bang``: the task command jumps between its output limits at a few hertz
  (3–7 Hz on hardware, Figs. 6.9–6.10, 6.22–6.23);
- ``growing_oscillation``: the reduced state (roller, centre of mass) swings side to
  side two or three times with a growing amplitude (Figs. 6.11–6.12, 6.18–6.19);
- ``immediate_fall``: the trial fails within about a second of its start or of its last
  disturbance, before any of the three patterns develops (delays longer than those of
  Fig. 6.20, c = 0.01 s² in Fig. 6.22's experiment).

:func:`classify_failure` looks at the last :attr:`FailureModeOptions.window_s` seconds
before the failure (or the end of the trial) and returns every pattern it finds, the
first by the order above being the primary ``kind``; a trial with none is ``balanced``
when it did not fail and ``other_failure`` when it did.  The detectors are simple and
stated in the options: each threshold is a documented option, so a reader can see why a
trace got its class.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ipcontrol.options import OptionGroup, option

__all__ = ["FAILURE_KINDS", "FailureMode", "FailureModeOptions", "FailureSignals", "classify_failure"]

FAILURE_KINDS = (
    "high_frequency_pose",
    "bang_bang",
    "growing_oscillation",
    "immediate_fall",
    "other_failure",
    "balanced",
)
"""Every kind :func:`classify_failure` returns, the oscillation patterns first."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FailureModeOptions(OptionGroup):
    """The detectors' thresholds."""

    window_s: float = option(3.0, "seconds of trace before the failure (or the end) that are examined", unit="s", gt=0)
    high_hz: float = option(5.0, "a pose oscillation above this frequency is 'high frequency'", unit="Hz", gt=0)
    high_fraction: float = option(0.5, "share of the pose's variance above high_hz that marks it", gt=0, lt=1)
    pose_floor: float = option(1e-3, "pose RMS below which no pose oscillation is reported", gt=0)
    limit_margin: float = option(0.1, "a command within this fraction of its bound is 'at the limit'", gt=0, lt=1)
    limit_fraction: float = option(0.5, "share of the window at either limit that marks bang-bang", gt=0, lt=1)
    min_switches: int = option(3, "limit-to-limit switches a bang-bang window needs", lo=1)
    low_hz: float = option(2.5, "a state oscillation below this frequency is 'low frequency'", unit="Hz", gt=0)
    min_cycles: float = option(1.5, "full cycles a growing oscillation needs", gt=0)
    growth: float = option(1.3, "last over first half-cycle peak that marks growth", gt=1)
    state_floor: float = option(2e-3, "state amplitude below which no oscillation is reported", gt=0)
    immediate_s: float = option(
        1.5, "a failure this soon after the start or the last disturbance is immediate", unit="s", gt=0
    )


@dataclass(frozen=True)
class FailureSignals:
    """The trace signals the classifier reads, sampled at the same times.

    Attributes:
        time: (n,) seconds, increasing.
        command: (n,) the task policy's output along its action (``ctrl.u0``).
        command_bound: the output limit ``|u| ≤ bound``.
        pose: (n,) the body pose along the action basis (what tracks the command).
        state: (n,) one reduced-state position (the roller, or the CoM relative to it).
        failure_time_s: when the trial failed, None if it did not.
        disturbance_end_s: when the last push ended (0 without one).
    """

    time: FloatArray
    command: FloatArray
    command_bound: float
    pose: FloatArray
    state: FloatArray
    failure_time_s: float | None = None
    disturbance_end_s: float = 0.0

    @staticmethod
    def of(
        time: ArrayLike,
        command: ArrayLike,
        command_bound: float,
        pose: ArrayLike,
        state: ArrayLike,
        failure_time_s: float | None = None,
        disturbance_end_s: float = 0.0,
    ) -> FailureSignals:
        """Signals from array-likes, checked for equal lengths and finite times."""
        arrays = [np.asarray(a, dtype=float).ravel() for a in (time, command, pose, state)]
        n = arrays[0].size
        if n < 2 or any(a.size != n for a in arrays):
            raise ValueError(
                f"time, command, pose and state need one sample each, n ≥ 2; got {[a.size for a in arrays]}"
            )
        if not np.all(np.diff(arrays[0]) > 0):
            raise ValueError("time must increase")
        if not command_bound > 0:
            raise ValueError(f"command_bound must be > 0; got {command_bound}")
        return FailureSignals(
            arrays[0], arrays[1], float(command_bound), arrays[2], arrays[3], failure_time_s, disturbance_end_s
        )


@dataclass(frozen=True)
class FailureMode:
    """A trial's class: ``kind`` (one of :data:`FAILURE_KINDS`), every pattern found, evidence."""

    kind: str
    failed: bool
    patterns: tuple[str, ...]
    evidence: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return {"kind": self.kind, "failed": self.failed, "patterns": list(self.patterns), "evidence": self.evidence}


def classify_failure(signals: FailureSignals, options: FailureModeOptions | None = None) -> FailureMode:
    """The failure mode of one trial (§6.4); see the module docstring for the classes."""
    o = options or FailureModeOptions()
    t = signals.time
    failed = signals.failure_time_s is not None
    end = float(signals.failure_time_s) if failed else float(t[-1])  # type: ignore[arg-type]
    window = (t >= end - o.window_s) & (t <= end)
    if window.sum() < 4:
        window = t <= end
    dt = float(np.median(np.diff(t)))
    evidence: dict[str, Any] = {"window_s": [round(float(t[window][0]), 4), round(float(t[window][-1]), 4)]}
    patterns: list[str] = []

    share, pose_rms = _high_share(signals.pose[window], dt, o.high_hz)
    evidence["pose_high_share"] = round(share, 4)
    evidence["pose_rms"] = float(pose_rms)
    if pose_rms > o.pose_floor and share > o.high_fraction:
        patterns.append("high_frequency_pose")

    at_limit, switches, switch_hz = _limit_switches(signals.command[window], signals.command_bound, o.limit_margin, dt)
    evidence.update(limit_share=round(at_limit, 4), limit_switches=switches, limit_switch_hz=round(switch_hz, 3))
    if at_limit > o.limit_fraction and switches >= o.min_switches:
        patterns.append("bang_bang")

    cycles, freq, growth, amplitude = _growing(signals.state[window], dt)
    evidence.update(state_cycles=round(cycles, 3), state_hz=round(freq, 3), state_growth=round(growth, 3))
    if cycles >= o.min_cycles and freq < o.low_hz and growth > o.growth and amplitude > o.state_floor:
        patterns.append("growing_oscillation")

    since = end - max(float(t[0]), signals.disturbance_end_s)
    evidence["failure_after_s"] = round(since, 4) if failed else None
    if failed and not patterns and since <= o.immediate_s:
        patterns.append("immediate_fall")
    kind = patterns[0] if patterns else ("other_failure" if failed else "balanced")
    return FailureMode(kind, failed, tuple(patterns), evidence)


def _high_share(x: FloatArray, dt: float, high_hz: float) -> tuple[float, float]:
    """The share of ``x``'s (detrended) variance above ``high_hz``, and its RMS."""
    if x.size < 4:
        return 0.0, 0.0
    n = np.arange(x.size)
    y = x - np.polyval(np.polyfit(n, x, 1), n)
    power = np.abs(np.fft.rfft(y)) ** 2
    freqs = np.fft.rfftfreq(x.size, dt)
    total = float(power[1:].sum())
    if total <= 0:
        return 0.0, 0.0
    return float(power[freqs > high_hz].sum() / total), float(np.sqrt(np.mean(y**2)))


def _limit_switches(u: FloatArray, bound: float, margin: float, dt: float) -> tuple[float, int, float]:
    """Share of samples at either limit, the number of limit-to-limit switches, their rate."""
    level = np.where(u >= bound * (1 - margin), 1, np.where(u <= -bound * (1 - margin), -1, 0))
    at_limit = float(np.mean(level != 0))
    sides = level[level != 0]
    switches = int(np.count_nonzero(np.diff(sides))) if sides.size > 1 else 0
    duration = u.size * dt
    return at_limit, switches, switches / (2 * duration) if duration > 0 else 0.0


def _growing(x: FloatArray, dt: float) -> tuple[float, float, float, float]:
    """Full cycles about the mean, their frequency, last/first half-cycle peak, last peak."""
    y = x - x.mean()
    crossings = np.flatnonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))
    if crossings.size < 3:
        return crossings.size / 2, 0.0, 1.0, float(np.max(np.abs(y))) if y.size else 0.0
    peaks = [float(np.max(np.abs(y[a : b + 1]))) for a, b in itertools.pairwise(crossings)]
    cycles = (crossings.size - 1) / 2
    freq = cycles / ((crossings[-1] - crossings[0]) * dt)
    growth = peaks[-1] / peaks[0] if peaks[0] > 0 else np.inf
    return cycles, float(freq), float(growth), peaks[-1]
