"""What a trial returns: its configuration, trace and summary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.trace import Trace

FAILURE_REASONS: dict[str, str] = {
    "board_touched_floor": "the plank touched the floor (bongo; geometric test in the ideal plant)",
    "roller_left_board": "the roller's contact line left the plank's end",
    "foot_lifted": "a foot's normal force fell below the threshold (ideal) or its sole lifted (contact)",
    "foot_rolled": "a foot's centre of pressure reached its sole's edge (ideal) or the sole tilted (contact)",
    "foot_slipped": "a foot's tangential force exceeded friction (ideal) or the sole slid (contact)",
    "roller_unloaded": "the rolling constraints carried a tensile (non-compressive) load (ideal bongo)",
    "pelvis_low": "the pelvis dropped below the minimum height",
    "non_finite_state": "the state became NaN or infinite",
    "non_finite_torque": "the controller returned a NaN or infinite torque (never sent to the plant)",
    "simulator_unstable": "MuJoCo reported a warning (instability, bad QACC)",
}
"""Documented failure reasons: name → meaning."""

SUMMARY_KEYS: tuple[str, ...] = (
    "task",
    "controller",
    "plant",
    "seed",
    "duration_s",
    "balanced",
    "failure",
    "failure_time_s",
    "max_abs_board_angle_rad",
    "max_abs_roller_x_m",
    "max_abs_com_x_m",
    "min_cop_margin_m",
    "control_tick_us_median",
    "control_tick_us_p99",
    "realtime_factor",
    "models",
    "faults",
)
"""Keys every ``summary.json`` has (``failure`` is null or one of
:data:`FAILURE_REASONS`; ``roller_x`` and ``com_x`` are world x, the lateral axis;
``models`` is the controller's model provenance: one entry per cascade level that has a
model, with its ``level``, ``name``, ``kind``, ``fingerprint`` and ``loop_fingerprint``,
empty for a controller that builds no models)."""


@dataclass(frozen=True)
class TrialResult:
    """A finished trial.

    Attributes:
        config: the resolved configuration (re-running it reproduces the trace).
        trace: the recorded time series (see :mod:`ipcontrol.sim.trace`).
        summary: the metrics of :data:`SUMMARY_KEYS` (plus extras).
    """

    config: TrialConfig
    trace: Trace
    summary: dict[str, Any]
