"""``ipcontrol calibrate PROCEDURE``: the procedures of thesis ch. 5 run against their
simulated rigs, their data written as Parquet, their fits as JSON, their figures.

:data:`PROCEDURES` names them; :func:`run_procedure` runs one with ``KEY=VALUE``
overrides of its options (:func:`ipcontrol.options.apply_overrides`);
:func:`write_outputs` writes a result's folder; :func:`plot_result` draws its figure.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.calibration.foot_load import FootLoadOptions, calibrate_foot_load
from ipcontrol.calibration.inertial import InertialOptions, identify_inertia
from ipcontrol.calibration.joint_load import JointLoadOptions, calibrate_joint_load, fitted_calibration
from ipcontrol.calibration.kinematic import KinematicOptions, calibrate_kinematics
from ipcontrol.calibration.recalibrate import RecalibrationOptions, recalibrate
from ipcontrol.calibration.result import CalibrationResult
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.options import OptionGroup, apply_overrides
from ipcontrol.sensors.calibration import LinearCalibration
from ipcontrol.world.world import World

PROCEDURES: dict[str, tuple[type[OptionGroup], str]] = {
    "kinematic": (KinematicOptions, "§5.1.1 potentiometer scales and zero offsets on the stand"),
    "recalibrate": (RecalibrationOptions, "§5.1.2 zero offsets from feet in a jig"),
    "joint-load": (JointLoadOptions, "§5.2.1 joint load cells from filament pulls"),
    "foot-load": (FootLoadOptions, "§5.2.2 foot load cells: ridge-regressed 6x8 matrices"),
    "inertial": (InertialOptions, "§5.3 link masses, first moments and the umbilical force"),
}
"""The procedures: their options class and one line."""
ALL = "all"


def procedure_options(name: str, assignments: Sequence[str] = ()) -> OptionGroup:
    """The options of procedure ``name`` with ``KEY=VALUE`` overrides applied.

    Raises:
        InvalidChoice: an unknown procedure.
        InvalidOption: an unknown key or a bad value.
    """
    if name not in PROCEDURES:
        raise InvalidChoice("calibration procedure", name, (*PROCEDURES, ALL))
    cls = PROCEDURES[name][0]
    return apply_overrides(cls(), list(assignments))


def run_procedure(
    name: str, world: World, options: OptionGroup, *, seed: int, context: dict[str, Any] | None = None
) -> CalibrationResult:
    """Run one procedure; ``context`` carries earlier results of an ``all`` run (the
    joint-load calibration is handed to the inertial fit)."""
    context = context if context is not None else {}
    runners: dict[str, Callable[[], CalibrationResult]] = {
        "kinematic": lambda: calibrate_kinematics(world, options, seed=seed),  # type: ignore[arg-type]
        "recalibrate": lambda: recalibrate(world, options, seed=seed),  # type: ignore[arg-type]
        "joint-load": lambda: calibrate_joint_load(world, options, seed=seed),  # type: ignore[arg-type]
        "foot-load": lambda: calibrate_foot_load(world, options, seed=seed),  # type: ignore[arg-type]
        "inertial": lambda: identify_inertia(
            world,
            options,  # type: ignore[arg-type]
            seed=seed,
            torque_sensors=_torque_sensors(context["joint-load"]) if "joint-load" in context else None,
        ),
    }
    result = runners[name]()
    context[name] = result
    return result


def _torque_sensors(result: CalibrationResult) -> tuple[LinearCalibration, LinearCalibration]:
    """The joint-load procedure's true load cells and its calibration of them."""
    s, o = result.group("torque_scale"), result.group("torque_offset")
    return LinearCalibration(s.true, o.true), fitted_calibration(result)


def _write_parquet(table: dict[str, np.ndarray], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({k: np.asarray(v, dtype=float) for k, v in table.items()}), path)


def write_outputs(result: CalibrationResult, out_dir: Path, options: OptionGroup, seed: int) -> list[Path]:
    """``<procedure>.json`` (the fit, the options, the seed), one Parquet file per data
    table and ``<procedure>.png``; returns the paths written."""
    from ipcontrol.options import to_dict

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    doc = {**result.to_dict(), "seed": seed, "options": to_dict(options)}
    doc["metrics"] = {k: v for k, v in doc["metrics"].items() if k != "identified_model"}
    path = out_dir / f"{result.procedure}.json"
    path.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    written.append(path)
    for name, table in result.data.items():
        p = out_dir / f"{result.procedure}_{name}.parquet"
        _write_parquet(table, p)
        written.append(p)
    if "identified_model" in result.metrics:
        from ipcontrol.world.model_errors import IDENTIFIED_MODEL_FILE

        model = {**result.metrics["identified_model"], "seed": seed, "options": to_dict(options)}
        p = out_dir / IDENTIFIED_MODEL_FILE
        p.write_text(json.dumps(model, indent=2) + "\n")
        written.append(p)
    fig = out_dir / f"{result.procedure}.png"
    plot_result(result, fig)
    written.append(fig)
    return written


def plot_result(result: CalibrationResult, path: Path) -> Path:
    """The procedure's figure: Fig. 5.1 (kinematic: observed vs predicted foot
    accelerations), offsets and CoM (recalibrate), the four pulls per joint
    (joint-load), the ridge sweep (foot-load), Fig. 5.3 (inertial: torque fit)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ipcontrol.experiments.io import save_figure

    fig, ax = plt.subplots(figsize=(8, 4.5))
    proc = result.procedure
    if proc == "kinematic":
        t = next(iter(result.data.values()))
        for axis, c in zip("xyz", ("C0", "C1", "C2"), strict=True):
            ax.plot(t[f"foot_accel_{axis}"], ".", ms=2, color=c, label=f"observed {axis}")
            ax.plot(t[f"foot_accel_predicted_{axis}"], "-", lw=0.8, color=c, label=f"predicted {axis}")
        ax.set_xlabel("sample")
        ax.set_ylabel("foot accelerometer [m/s²]")
        ax.set_title("Fig. 5.1: foot accelerations after the kinematic calibration")
    elif proc == "recalibrate":
        g = result.group("zero_offset")
        x = np.arange(len(g.labels))
        ax.bar(x - 0.2, g.true, 0.4, label="true")
        ax.bar(x + 0.2, g.recovered, 0.4, label="recovered")
        ax.set_xticks(x, g.labels, rotation=70, fontsize=7)
        ax.set_ylabel("zero offset [rad]")
        ax.set_title(
            f"§5.1.2: CoM error {1e3 * result.metrics['com_error_before_m']:.1f} mm → "
            f"{1e3 * result.metrics['com_error_after_m']:.1f} mm"
        )
    elif proc == "joint-load":
        t = result.data["pulls"]
        ax.plot(t["raw"], t["model_torque_nm"], ".", ms=4, label="one pull (4 per joint)")
        ax.set_xlabel("raw load-cell reading")
        ax.set_ylabel("model torque [N·m]")
        ax.set_title("§5.2.1: four pulls per joint")
    elif proc == "foot-load":
        for name, t in result.data.items():
            r = t["ridge"][1:]
            ax.loglog(r, t["held_out_rms"][1:], "-o", ms=3, label=f"{name}: held-out RMS error")
            ax.axhline(t["held_out_rms"][0], ls=":", lw=0.8)
        ax2 = ax.twinx()
        for name, t in result.data.items():
            ax2.loglog(t["ridge"][1:], t["max_coefficient"][1:], "--", lw=0.8, label=f"{name}: largest coefficient")
        ax.set_xlabel("ridge weight λ")
        ax.set_ylabel("held-out wrench error [fraction of full scale]")
        ax2.set_ylabel("largest coefficient")
        ax.set_title("§5.2.2: ridge sweep (dotted: no ridge)")
    elif proc == "inertial":
        t = result.data["torque_fit"]
        for k in t:
            if k.startswith("measured_"):
                j = k[len("measured_") :]
                ax.plot(t[k], ".", ms=2, label=f"{j} observed")
                ax.plot(t[f"predicted_{j}"], "-", lw=0.8, label=f"{j} predicted")
        ax.set_xlabel("sample")
        ax.set_ylabel("torque [N·m]")
        ax.set_title("Fig. 5.3: observed and predicted torques after the mass-model fit")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)


def run_calibration(
    procedure: str,
    *,
    seed: int = 0,
    assignments: Sequence[str] = (),
    task: str = "stand",
) -> list[tuple[CalibrationResult, OptionGroup]]:
    """Run ``procedure`` (or every one, ``"all"``, in the order of :data:`PROCEDURES`)
    on the task world's robot.  ``assignments`` are ``KEY=VALUE`` overrides; for
    ``all`` they are ``PROCEDURE.KEY=VALUE``.

    Raises:
        InvalidChoice, InvalidValue: an unknown procedure, key or a bad value.
    """
    names = list(PROCEDURES) if procedure == ALL else [procedure]
    if procedure != ALL and procedure not in PROCEDURES:
        raise InvalidChoice("calibration procedure", procedure, (*PROCEDURES, ALL))
    per: dict[str, list[str]] = {n: [] for n in names}
    for a in assignments:
        if procedure == ALL:
            head, _, rest = a.partition(".")
            if head not in PROCEDURES or not rest:
                raise InvalidValue(f"with 'all', options are PROCEDURE.KEY=VALUE ({', '.join(PROCEDURES)}): {a!r}")
            per[head].append(rest)
        else:
            per[procedure].append(a)
    opts = {n: procedure_options(n, per[n]) for n in names}  # validate everything first
    world = World.load(task)
    context: dict[str, Any] = {}
    return [(run_procedure(n, world, opts[n], seed=seed, context=context), opts[n]) for n in names]
