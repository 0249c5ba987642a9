"""§6.4.1's two roller estimators on the ``rhc`` bongo-board controller.

``record_observation_model``  the learned observation model of the force plate's roller
    reading (:mod:`ipcontrol.estimation.observation`): trials with the plate's
    roller-sensing error ``c`` (``--roller-sensing-error``) and the ordinary estimator,
    a simulated motion-capture record of the roller (its own latency, 10 ms, and
    noise, 0.3 mm), and the least-squares fit of the plate's reading on the roller's
    position, the foot load cells' forces and moments and the plank's tilt and rate.
    Off line, as §6.4.1 proposes: the motion-capture series is shifted back by its
    latency and smoothed (a centred moving average) before the fit.  ``ipcontrol
    observation-model --out DIR`` writes it.
``learned-observation`` (``ipcontrol reproduce``)  the largest ``c`` that still balances
    (2 s, 3 seeds; at each of :data:`LIMIT_LEVELS_S2`, with every level below it),
    with the ordinary estimator and with ``--estimator learned`` (each ``c`` its own
    model, recorded on other seeds), and the two estimators' roller errors at the
    thesis's bang-bang level c = 0.0025 s².
``no-roller-sensor`` (``ipcontrol reproduce``)  ``--estimator no-roller-sensor``
    (:class:`~ipcontrol.estimation.roller.ForceRollerEstimator`) nominal and after the
    thesis's roller push (50 N, 0.2 s), 3 seeds: balance and the roller estimate's
    error; the nominal case with the force plate (the ordinary estimator) beside them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.observation import (
    ObservationModel,
    board_tilt,
    fit_observation_model,
    held,
    regressor_names,
    save_observation_model,
)
from ipcontrol.experiments.failure_analysis import classify
from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.reproduce import experiment
from ipcontrol.experiments.sweep_backends import map_items
from ipcontrol.sim.config import Push, TrialConfig

FloatArray = NDArray[np.float64]

MOCAP_LATENCY_S = 0.010
"""The simulated motion capture's latency [s]."""
MOCAP_NOISE_M = 3e-4
"""The simulated motion capture's noise std [m] (per 1 kHz sample)."""
MOCAP_SMOOTHING = 9
"""The off-line centred moving average of the motion-capture series [samples]."""
RECORD_SEEDS: tuple[int, ...] = (100, 101, 102)
"""The seeds of the recording trials (not those the models are evaluated on)."""
SEEDS: tuple[int, ...] = (0, 1, 2)
THESIS_C_S2 = 0.0025
"""The roller-sensing coefficient of the thesis's bang-bang failure [s²]."""
ROLLER_PUSH = Push("roller", 50.0, 1.0, 0.2)
"""The thesis's roller push (50 N, 0.2 s), here at 1 s."""
LIMIT_LEVELS_S2: tuple[float, ...] = (0.01, 0.015, 0.02, 0.03)
"""The roller-sensing errors at which the ``learned-observation`` item tries both
estimators [s²] (a bisection from 0.04 s² visits 0.02 and 0.01 or 0.03 only, and the
learned loop's balance is not monotone in c there)."""


def trial_config(seed: int, duration_s: float, **changes: Any) -> TrialConfig:
    """The ``rhc`` trial on the bongo-board with the realistic sensor defaults."""
    return TrialConfig(task="bongo", controller="rhc", duration_s=duration_s, seed=seed, **changes)


# ---------------------------------------------------------------------- the record
def mocap_record(
    trace: Any, seed: int, latency_s: float = MOCAP_LATENCY_S, noise_m: float = MOCAP_NOISE_M
) -> FloatArray:
    """The roller's x as a motion-capture system records it: the true ``roller.x``
    delayed by ``latency_s`` (the first value held) plus Gaussian noise (seeded)."""
    t = np.asarray(trace["time"], float)
    x = np.asarray(trace["roller.x"], float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1e-3
    lag = round(latency_s / dt)
    delayed = np.concatenate([np.full(lag, x[0]), x[: x.size - lag]]) if lag else x.copy()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 6041]))
    return np.asarray(delayed + noise_m * rng.standard_normal(x.size))


def mocap_aligned(
    record: FloatArray, dt: float, latency_s: float = MOCAP_LATENCY_S, window: int = MOCAP_SMOOTHING
) -> FloatArray:
    """The off-line truth from a motion-capture ``record``: shifted back by the known
    latency (the last ``latency`` samples repeat the last value), then a centred moving
    average of ``window`` samples (its ends averaged over the samples there are)."""
    lag = round(latency_s / dt)
    x = np.asarray(record, float)
    shifted = np.concatenate([x[lag:], np.full(lag, x[-1])]) if lag else x.copy()
    if window <= 1:
        return shifted
    kernel = np.ones(window)
    num = np.convolve(shifted, kernel, mode="same")
    den = np.convolve(np.ones_like(shifted), kernel, mode="same")
    return np.asarray(num / den)


def trace_regressors(trace: Any, hold_period_s: float) -> FloatArray:
    """The regressors φ of every trace row, as the ``learned`` estimator forms them at
    run time: the sensed foot forces and moments, the plank tilt and rate from the
    plank IMU, held at the plate's sampling instants."""
    sides, axes = ("left", "right"), "xyz"
    cols = [
        np.asarray(trace[f"sensor.foot_{q}.{s}.{a}"], float) for q in ("force", "moment") for s in sides for a in axes
    ]
    quat = np.column_stack([np.asarray(trace[f"sensor.board_quat.{a}"], float) for a in "wxyz"])
    gyro = np.column_stack([np.asarray(trace[f"sensor.board_gyro.{a}"], float) for a in axes])
    angle, rate = board_tilt(quat, gyro)
    phi = np.column_stack([*cols, angle, rate])
    return held(phi, np.asarray(trace["time"], float), hold_period_s)


def _record_job(job: tuple[float, int, float]) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.world.props import FORCE_PLATE_RATE_HZ

    c, seed, duration = job
    result = run_trial(trial_config(seed, duration, roller_sensing_error_s2=c))
    tr = result.trace
    t = np.asarray(tr["time"], float)
    end = t.size if result.summary["balanced"] else max(1, int(0.8 * t.size))  # not the fall itself
    dt = float(np.median(np.diff(t)))
    truth = mocap_aligned(mocap_record(tr, seed), dt)
    phi = trace_regressors(tr, 1.0 / FORCE_PLATE_RATE_HZ)
    keep = slice(int(0.2 / dt), end)  # after the start-up transient
    return {
        "seed": seed,
        "balanced": bool(result.summary["balanced"]),
        "reading": np.asarray(tr["sensor.plate_cop.x"], float)[keep],
        "truth": truth[keep],
        "true_roller": np.asarray(tr["roller.x"], float)[keep],
        "phi": phi[keep],
    }


def record_observation_model(
    c: float,
    out_dir: Path | None,
    seeds: tuple[int, ...] = RECORD_SEEDS,
    duration_s: float = 3.0,
) -> ObservationModel:
    """Record ``seeds`` trials at roller-sensing error ``c`` [s²] with the ordinary
    estimator, fit the observation model of the plate's roller reading (module
    docstring) and, with ``out_dir``, write it there (``model.json``,
    ``residuals.json``)."""
    from ipcontrol.world.props import FORCE_PLATE_RATE_HZ

    rows = map_items(_record_job, [(c, s, duration_s) for s in seeds], desc="observation-model")
    rows = [r for r in rows if r["reading"].size >= 100]  # a trial that fell at once has nothing to fit
    if not rows:
        raise InvalidValue(f"every recording trial at c = {c:g} s² fell before it could be recorded")
    model = fit_observation_model(
        [r["reading"] for r in rows],
        [r["truth"] for r in rows],
        [r["phi"] for r in rows],
        regressor_names(),
        hold_period_s=1.0 / FORCE_PLATE_RATE_HZ,
    )
    # the fit against the simulator's truth (which the fit never saw)
    err_true = np.concatenate([r["reading"] - r["true_roller"] for r in rows])
    pred = np.concatenate([model.predict(r["true_roller"], r["phi"]) for r in rows])
    resid_true = np.concatenate([r["reading"] for r in rows]) - pred
    extra = {
        "roller_sensing_error_s2": c,
        "record_seeds": list(seeds),
        "record_duration_s": duration_s,
        "record_balanced": [r["balanced"] for r in rows],
        "mocap": {"latency_s": MOCAP_LATENCY_S, "noise_m": MOCAP_NOISE_M, "smoothing_samples": MOCAP_SMOOTHING},
        "coef_truth": model.coef_truth,
        "rms_error_vs_simulator_truth_m": float(np.sqrt(np.mean(err_true**2))),
        "rms_residual_vs_simulator_truth_m": float(np.sqrt(np.mean(resid_true**2))),
    }
    model = dataclasses.replace(model, fit={**model.fit, **extra})
    if out_dir is not None:
        save_observation_model(model, out_dir)
    return model


# ---------------------------------------------------------------------- trials
def roller_error(trace: Any) -> dict[str, float]:
    """The estimated roller position (``ctrl.x.roller.x``) against the truth: RMS,
    largest and mean error [m]."""
    e = np.asarray(trace["ctrl.x.roller.x"], float) - np.asarray(trace["roller.x"], float)
    return {"rms_m": float(np.sqrt(np.mean(e**2))), "max_abs_m": float(np.max(np.abs(e))), "mean_m": float(e.mean())}


def _trial_job(job: tuple[dict[str, Any], int, float]) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial

    changes, seed, duration = job
    result = run_trial(trial_config(seed, duration, **changes))
    s = result.summary
    row = {
        **{k: v for k, v in changes.items() if k != "pushes"},
        "push": bool(changes.get("pushes")),
        "seed": seed,
        "balanced": bool(s["balanced"]),
        "failure": s["failure"],
        "failure_time_s": s["failure_time_s"],
        "roller_error": roller_error(result.trace),
        "max_abs_roller_x_m": float(s["max_abs_roller_x_m"]),
        **classify(result),
    }
    if seed == SEEDS[0]:
        tr, every = result.trace, 10
        row["_trace"] = {
            "time": np.asarray(tr["time"])[::every],
            "roller_x": np.asarray(tr["roller.x"])[::every],
            "estimated_roller_x": np.asarray(tr["ctrl.x.roller.x"])[::every],
        }
    return row


def balances(changes: dict[str, Any], seeds: tuple[int, ...], duration_s: float) -> tuple[bool, list[dict[str, Any]]]:
    """Whether the trial with ``changes`` balances on every seed, and the rows."""
    rows = map_items(_trial_job, [(changes, s, duration_s) for s in seeds], desc="trials")
    for r in rows:
        r.pop("_trace", None)
    return all(r["balanced"] for r in rows), rows


def _balances_at(
    estimator: str,
    c: float,
    seeds: tuple[int, ...],
    duration_s: float,
    models_dir: Path,
    record_duration_s: float,
    runs: list[dict[str, Any]],
) -> bool:
    """Whether ``estimator`` balances at roller-sensing error ``c`` on every seed
    (``learned``: with a model recorded at ``c`` into ``models_dir``; a recording that
    cannot be fitted counts as a failure); the run is appended to ``runs``."""
    changes: dict[str, Any] = {"roller_sensing_error_s2": c}
    if estimator == "learned":
        folder = models_dir / f"c{c:.6f}"
        try:
            record_observation_model(c, folder, duration_s=record_duration_s)
        except InvalidValue as err:  # the recording trials fell too soon to fit
            runs.append({"c_s2": c, "balanced": False, "record_failed": str(err), "rows": []})
            return False
        changes.update(estimator="learned", observation_model=str(folder))
    good, rows = balances(changes, seeds, duration_s)
    runs.append({"c_s2": c, "balanced": good, "rows": rows})
    return good


def largest_c(
    estimator: str,
    seeds: tuple[int, ...],
    duration_s: float,
    hi: float,
    steps: int,
    models_dir: Path,
    record_duration_s: float,
) -> dict[str, Any]:
    """The largest roller-sensing error in [0, ``hi``] that balances on every seed with
    ``estimator`` (``sensors`` or ``learned``: then a model per ``c``, recorded under
    ``models_dir``), by ``steps`` bisection steps after trying ``hi``."""
    runs: list[dict[str, Any]] = []

    def ok(c: float) -> bool:
        return _balances_at(estimator, c, seeds, duration_s, models_dir, record_duration_s, runs)

    lo, top = 0.0, hi
    if ok(hi):
        return {"estimator": estimator, "balances_s2": hi, "fails_s2": None, "runs": runs}
    for _ in range(steps):
        mid = 0.5 * (lo + top)
        if ok(mid):
            lo = mid
        else:
            top = mid
    return {"estimator": estimator, "balances_s2": lo, "fails_s2": top, "runs": runs}


def check_levels(
    estimator: str,
    levels: tuple[float, ...],
    seeds: tuple[int, ...],
    duration_s: float,
    models_dir: Path,
    record_duration_s: float,
) -> dict[str, Any]:
    """``estimator`` at each roller-sensing error of ``levels`` (ascending) on every
    seed (a bisection's bracket checked on more seeds): the largest level below the
    first that fails, and that one."""
    runs: list[dict[str, Any]] = []
    good = [_balances_at(estimator, c, seeds, duration_s, models_dir, record_duration_s, runs) for c in levels]
    first_fail = next((c for c, g in zip(levels, good, strict=True) if not g), None)
    below = [c for c, g in zip(levels, good, strict=True) if g and (first_fail is None or c < first_fail)]
    return {"estimator": estimator, "balances_s2": max(below, default=None), "fails_s2": first_fail, "runs": runs}


def learned_observation(
    out_dir: Path,
    seeds: tuple[int, ...],
    duration_s: float,
    hi: float,
    steps: int,
    record_duration_s: float,
    levels: tuple[float, ...] = (),
) -> tuple[dict[str, Any], str]:
    """The ``learned-observation`` item (module docstring) with these settings: the
    largest c by ``steps`` bisection steps in [0, ``hi``], or, with ``levels``, at
    those c (:func:`check_levels`); ``steps`` < 0 and no ``levels``: the comparison at
    the thesis's c alone."""
    models = out_dir / "models"
    at_thesis = {}
    model = record_observation_model(THESIS_C_S2, models / "thesis_c", duration_s=record_duration_s)
    traces = []
    for est, changes in (
        ("sensors", {}),
        ("learned", {"estimator": "learned", "observation_model": str(models / "thesis_c")}),
    ):
        rows = map_items(
            _trial_job, [({"roller_sensing_error_s2": THESIS_C_S2, **changes}, s, duration_s) for s in seeds], desc=est
        )
        for r in rows:
            tr = r.pop("_trace", None)
            if tr is not None:
                traces.append((est, tr))
        at_thesis[est] = rows
    limits = {
        est: check_levels(est, tuple(sorted(levels)), seeds, duration_s, models, record_duration_s)
        if levels
        else largest_c(est, seeds, duration_s, hi, steps, models, record_duration_s)
        for est in (("sensors", "learned") if levels or steps >= 0 else ())
    }
    _plot_learned(traces, out_dir / "learned_observation.png")
    lines = [
        f"observation model at c = {THESIS_C_S2:g} s²: plate error RMS {1e3 * model.fit['rms_error_m']:.2f} mm, "
        f"residual {1e3 * model.fit['rms_residual_held_out_m']:.2f} mm held out, a = {model.coef_truth:.3f}",
        "estimator  seed  balanced  roller error RMS [mm]  max [mm]  patterns (limit share, switch Hz)",
    ]
    for est, rows in at_thesis.items():
        for r in rows:
            e, ev = r["roller_error"], r["evidence"]
            lines.append(
                f"{est:<10} {r['seed']:>4}  {r['balanced']!s:<8}  {1e3 * e['rms_m']:>21.2f}  {1e3 * e['max_abs_m']:>8.2f}"
                f"  {'+'.join(r['patterns']) or r['mode']} ({ev['limit_share']:.2f}, {ev['limit_switch_hz']:.1f})"
            )
    for est, lim in limits.items():
        lines.append(f"largest c balanced, {est}: {lim['balances_s2']} s² (fails at {lim['fails_s2']})")
    results = {
        "duration_s": duration_s,
        "seeds": list(seeds),
        "record_duration_s": record_duration_s,
        "record_seeds": list(RECORD_SEEDS),
        "model_at_thesis_c": model.fit,
        "at_thesis_c": at_thesis,
        "largest_c": limits,
        "bisection": None if levels else {"hi_s2": hi, "steps": steps},
        "levels_s2": sorted(levels) if levels else None,
    }
    return results, "\n".join(lines)


def _plot_learned(traces: list[tuple[str, dict[str, Any]]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(traces), 1, figsize=(6.5, 2.2 * len(traces)), squeeze=False)
    for ax, (est, tr) in zip(axes[:, 0], traces, strict=True):
        ax.plot(tr["time"], 1e3 * tr["roller_x"], lw=0.9, label="roller x (true)")
        ax.plot(tr["time"], 1e3 * tr["estimated_roller_x"], lw=0.6, label=f"estimated ({est})")
        ax.set_ylabel("[mm]")
        ax.set_title(f"c = {THESIS_C_S2:g} s², estimator {est}", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return save_figure(fig, path)


@experiment(
    "learned-observation",
    "§6.4.1 (beyond the thesis)",
    "learned observation model of the plate's roller reading: largest c balanced with and without it (3 seeds)",
)
def learned_observation_item(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The learned observation model experiment (module docstring)."""
    if quick:
        return learned_observation(out_dir, SEEDS[:1], 1.5, 0.0, -1, 1.5, levels=(0.01, 0.02))
    return learned_observation(out_dir, SEEDS, 2.0, 0.0, -1, 2.0, levels=LIMIT_LEVELS_S2)


def no_roller_sensor(out_dir: Path, seeds: tuple[int, ...], duration_s: float) -> tuple[dict[str, Any], str]:
    """The ``no-roller-sensor`` item (module docstring) with these settings."""
    cases = {
        "nominal": {"estimator": "no-roller-sensor"},
        "roller push": {"estimator": "no-roller-sensor", "pushes": (ROLLER_PUSH,)},
        "nominal, plate (reference)": {},
    }
    jobs = [(ch, s, duration_s) for ch in cases.values() for s in seeds]
    rows = map_items(_trial_job, jobs, desc="no-roller-sensor")
    names = [n for n in cases for _ in seeds]
    traces = []
    for name, r in zip(names, rows, strict=True):
        r["case"] = name
        tr = r.pop("_trace", None)
        if tr is not None:
            traces.append((name, tr))
    fig_path = out_dir / "no_roller_sensor.png"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(traces), 1, figsize=(6.5, 2.2 * len(traces)), squeeze=False)
    for ax, (name, tr) in zip(axes[:, 0], traces, strict=True):
        ax.plot(tr["time"], 1e3 * tr["roller_x"], lw=0.9, label="roller x (true)")
        ax.plot(tr["time"], 1e3 * tr["estimated_roller_x"], lw=0.6, label="estimated")
        ax.set_title(name, fontsize=8)
        ax.set_ylabel("[mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    save_figure(fig, fig_path)
    lines = [
        "case                            seed  balanced  failure        roller error RMS [mm]  max [mm]  max |x| [mm]"
    ]
    for r in rows:
        e = r["roller_error"]
        lines.append(
            f"{r['case']:<31} {r['seed']:>4}  {r['balanced']!s:<8}  {r['failure'] or '-':<13}  "
            f"{1e3 * e['rms_m']:>21.2f}  {1e3 * e['max_abs_m']:>8.2f}  {1e3 * r['max_abs_roller_x_m']:>12.1f}"
        )
    return {
        "duration_s": duration_s,
        "seeds": list(seeds),
        "push": dataclasses.asdict(ROLLER_PUSH),
        "rows": rows,
    }, "\n".join(lines)


@experiment(
    "no-roller-sensor",
    "§6.4.1 (beyond the thesis)",
    "roller position from the foot loads and the plank's inertia: balance nominal and after the 50 N 0.2 s push",
)
def no_roller_sensor_item(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The no-roller-sensor experiment (module docstring)."""
    if quick:
        return no_roller_sensor(out_dir, SEEDS[:1], 1.5)
    return no_roller_sensor(out_dir, SEEDS, 3.0)


def main(argv: list[str] | None = None) -> int:
    """``python -m ipcontrol.experiments.observation_model learned|limits|no-roller
    [--seeds ..] [--duration S] [--hi C] [--steps N] [--record-duration S]
    [--at C ..] [--estimators ..] --out DIR``: an item with other settings than its
    ``reproduce`` version's (``results.json`` and the figure into DIR); ``learned --steps
    -1`` the comparison at the thesis's c without the bisection, ``limits`` the
    bisection alone (``--at``, both: the given levels instead of the bisection)."""
    import argparse

    parser = argparse.ArgumentParser(description="§6.4.1 roller estimators with chosen settings")
    parser.add_argument("item", choices=("learned", "limits", "no-roller"))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--hi", type=float, default=0.04)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--record-duration", type=float, default=3.0)
    parser.add_argument("--at", type=float, nargs="+", help="learned, limits: these c [s²] instead of the bisection")
    parser.add_argument("--estimators", nargs="+", choices=("sensors", "learned"), default=["sensors", "learned"])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    from ipcontrol.experiments.sweep_backends import ExecutionSettings, execution

    args.out.mkdir(parents=True, exist_ok=True)
    with execution(ExecutionSettings(workers=args.workers)):
        if args.item == "learned":
            results, table = learned_observation(
                args.out,
                tuple(args.seeds),
                args.duration,
                args.hi,
                args.steps,
                args.record_duration,
                levels=tuple(args.at or ()),
            )
        elif args.item == "limits":
            limits = {}
            models = args.out / "models"
            for est in args.estimators:  # each estimator's result written as it ends
                if args.at:
                    limits[est] = check_levels(
                        est, tuple(sorted(args.at)), tuple(args.seeds), args.duration, models, args.record_duration
                    )
                else:
                    limits[est] = largest_c(
                        est, tuple(args.seeds), args.duration, args.hi, args.steps, models, args.record_duration
                    )
                (args.out / f"results_{est}.json").write_text(json.dumps(limits[est], indent=1, default=float) + "\n")
            results = {
                "duration_s": args.duration,
                "seeds": list(args.seeds),
                "record_duration_s": args.record_duration,
                "record_seeds": list(RECORD_SEEDS),
                "bisection": {"hi_s2": args.hi, "steps": args.steps} if not args.at else None,
                "levels_s2": sorted(args.at) if args.at else None,
                "largest_c": limits,
            }
            table = "\n".join(
                f"largest c balanced, {est}: {lim['balances_s2']} s² (fails at {lim['fails_s2']})"
                for est, lim in limits.items()
            )
        else:
            results, table = no_roller_sensor(args.out, tuple(args.seeds), args.duration)
    (args.out / "results.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
