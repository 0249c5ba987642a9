"""What the ``rhc`` and ``mixing`` controllers survive: faults injected into the loop
(``ipcontrol reproduce fault-survival``; docs/faults.md).

Each fault of :data:`FAULTS` is injected at :data:`FAULT_AT_S` into a trial of each
controller -- ``rhc`` on the bongo board (the default trial, 6 s), ``mixing`` on the
seesaw (scenario S4's settings: the CoM held on the plank's stop, 6 s) -- on both
plants; the table reports whether each trial balanced or the failure it ended in, the
largest board angle, and the fault counts of its summary (all but the deadline
overruns, which depend on the machine's load: kept apart in the results).  Thesis §6.3 reports the
controller stable under "constant offsets and scaling in the estimated center of mass
and joint torque outputs"; the torque scale rows test the second.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ipcontrol.experiments.reproduce import experiment
from ipcontrol.sim.config import Fault, TrialConfig, default_config

FAULT_AT_S = 2.0
"""When every fault starts [s] (both controllers stand still by then)."""
DURATION_S = 6.0
"""Length of each trial [s]."""

FAULTS: dict[str, dict[str, Any]] = {
    "none": {},
    "force plate dropout 50 ms": {"faults": (Fault("plate_force", "dropout", FAULT_AT_S, 0.05),)},
    "foot load cells dropout 50 ms": {"faults": (Fault("foot_force", "dropout", FAULT_AT_S, 0.05),)},
    "IMU orientation freeze 20 ms": {"faults": (Fault("imu_orientation", "freeze", FAULT_AT_S, 0.02),)},
    "IMU gyro NaN 20 ms": {"faults": (Fault("imu_gyro", "nan", FAULT_AT_S, 0.02),)},
    "left knee encoder NaN bursts (3 x 10 ms)": {
        "faults": tuple(Fault("joint_pos", "nan", FAULT_AT_S + 0.1 * i, 0.01, "left_knee") for i in range(3))
    },
    "left ankle roll encoder spike 0.2 rad, 1 tick": {
        "faults": (Fault("joint_pos", "spike", FAULT_AT_S, 0.0, "left_ankle_roll"),)
    },
    "left ankle roll torque limit halved": {
        "faults": (Fault("actuator", "half_limit", FAULT_AT_S, DURATION_S, "left_ankle_roll"),)
    },
    "left ankle pitch torque limit halved": {
        "faults": (Fault("actuator", "half_limit", FAULT_AT_S, DURATION_S, "left_ankle_pitch"),)
    },
    "torque output scale error ±10 %": {"torque_scale_error": 0.1},
    "torque output scale error ±25 %": {"torque_scale_error": 0.25},
}
"""The faults of the table: label → the trial's config fields."""

QUICK = ("none", "left knee encoder NaN bursts (3 x 10 ms)")
"""The rows of a quick run (tests)."""


def trial_config(controller: str, plant: str, fault: str, duration_s: float = DURATION_S) -> TrialConfig:
    """The trial of one table row."""
    if controller == "rhc":
        base = default_config("bongo", plant=plant, controller="rhc", duration_s=duration_s)
    else:
        from ipcontrol.experiments.seesaw import scenario_config

        base = scenario_config("S4", plant, duration_s=duration_s).replace(controller="mixing")
    return base.replace(**FAULTS[fault])


def row(controller: str, plant: str, fault: str, duration_s: float = DURATION_S) -> dict[str, Any]:
    """Run one table row's trial; its outcome, largest board angle and fault counts."""
    from ipcontrol.experiments.trial import run_trial

    s = run_trial(trial_config(controller, plant, fault, duration_s=duration_s)).summary
    return {
        "controller": controller,
        "plant": plant,
        "fault": fault,
        "balanced": s["balanced"],
        "failure": s["failure"],
        "failure_time_s": s["failure_time_s"],
        "max_abs_board_angle_rad": s["max_abs_board_angle_rad"],
        # the deadline overruns depend on the machine and its load, not the fault
        "faults": {k: v for k, v in s["faults"].items() if v and k != "deadline_overrun"},
        "deadline_overruns": s["faults"]["deadline_overrun"],
    }


def rows_of(quick: bool) -> list[tuple[str, str, str]]:
    """The (controller, plant, fault) of every row, in the table's order."""
    plants = ("ideal",) if quick else ("ideal", "contact")
    return [
        (controller, plant, fault)
        for controller in ("rhc", "mixing")
        for plant in plants
        for fault in (QUICK if quick else tuple(FAULTS))
    ]


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a fixed-width text table."""
    lines = [f"{'controller':<8} {'plant':<7}  {'fault':<46} {'outcome':<28} max|θ| [rad]  fault counts"]
    for r in rows:
        outcome = "balanced" if r["balanced"] else f"{r['failure']} at {r['failure_time_s']:.3f} s"
        counts = ", ".join(f"{k} {v}" for k, v in sorted(r["faults"].items())) or "-"
        lines.append(
            f"{r['controller']:<8} {r['plant']:<7}  {r['fault']:<46} {outcome:<28} "
            f"{r['max_abs_board_angle_rad']:>11.4f}  {counts}"
        )
    return "\n".join(lines)


@experiment(
    "fault-survival",
    "§6.3 (and issue 21)",
    "faults injected into the loop (dropout, freeze, NaN, spike, torque limit, torque scale): rhc and mixing",
)
def run(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    duration_s = 2.5 if quick else DURATION_S
    rows = [row(c, p, f, duration_s=duration_s) for c, p, f in rows_of(quick)]
    return {"fault_at_s": FAULT_AT_S, "duration_s": duration_s, "rows": rows}, table(rows)
