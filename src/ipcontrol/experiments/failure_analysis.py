"""The failure analysis of thesis §6.4 with the ``rhc`` bongo-board controller.

Items of ``ipcontrol reproduce`` (each writes ``results.json`` and a figure into its
output folder; ``--quick`` runs a short version: fewer seeds and levels, shorter trials):

``roller-sensing``  Figs. 6.22–6.23: the force plate's roller position corrupted by
    ``c · ẍ_roller`` (:attr:`~ipcontrol.sim.config.TrialConfig.roller_sensing_error_s2`)
    for ``c`` = 0, 0.001, 0.0025, 0.01 s², with the roller-rate damper on (the default)
    and off (``damper.gain=0``, the thesis's two-level cascade), 3 seeds; every run
    classified by :func:`~ipcontrol.reports.failure_modes.classify_failure`.  Per ``c``:
    the fit of the roller's lateral acceleration on the pose along the action basis
    and on the command (the thesis: ẍ ≈ 8.5 × the excitation); from the ``c = 0`` runs
    the task policy's CoM-velocity gain (a least-squares fit of its output on the
    reduced state; the thesis: ≈ 50 with an output range of ±0.3).
``sensor-delays``  Figs. 6.20–6.21: per signal group (joint velocity, IMU orientation,
    IMU rate, force plate), the largest transport delay that still balances
    (:class:`DelaySearch`: 64 ms first, doubled up to 512 ms, then bisection on whole
    milliseconds; a delay balances when every seed does); each failing run classified.
    (The action transient of Figs. 6.13–6.14 is
    :mod:`ipcontrol.experiments.action_transient`.)
``cop-regression``  Figs. 6.24–6.25: on the contact plant, after the thesis's roller
    push, the plate's true CoP x minus the roller's true x regressed on the roller's
    velocity and acceleration: the RMS error before and after.

Trials are 6 s (``--quick``: 1–1.5 s), without pushes except in ``cop-regression``
(the disturbances are the sensor noise and the error under test); they run on the
workers of :func:`~ipcontrol.experiments.sweep_backends.map_items`
(``reproduce --workers N``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.reproduce import experiment
from ipcontrol.experiments.sweep_backends import map_items
from ipcontrol.sim.config import Push, SignalNoise, TrialConfig

FloatArray = NDArray[np.float64]

SENSING_ERRORS_S2: tuple[float, ...] = (0.0, 0.001, 0.0025, 0.01)
"""The roller-sensing coefficients of §6.4 [s²]."""
DAMPER_SETTINGS: dict[str, dict[str, Any]] = {"damper on": {}, "damper off": {"damper": {"gain": 0.0}}}
"""The roller-rate damper on (the ``rhc`` default) and off (the two-level cascade)."""
SEEDS: tuple[int, ...] = (0, 1, 2)
DELAY_SIGNALS: dict[str, tuple[str, ...]] = {
    "joint velocity": ("joint_vel",),
    "IMU orientation": ("imu_orientation",),
    "IMU rate": ("imu_gyro",),
    "force plate": ("plate_force", "plate_cop"),
}
"""The signal groups of Fig. 6.20, by the trial's signal names (:data:`~ipcontrol.sim.config.SIGNALS`)."""
THESIS_DELAYS_MS: dict[str, float] = {
    "joint velocity": 20.0,
    "IMU orientation": 4.0,
    "IMU rate": 20.0,
    "force plate": 10.0,
}
"""The delays of Fig. 6.20 (each borderline on the thesis's controller) [ms]."""
ROLLER_PUSH = Push("roller", 50.0, 1.0, 0.2)
"""The thesis's roller push (50 N, 0.2 s), here at 1 s."""


def trial_config(seed: int, duration_s: float, plant: str = "ideal", **changes: Any) -> TrialConfig:
    """The ``rhc`` trial on the bongo-board with the realistic sensor defaults."""
    return TrialConfig(task="bongo", plant=plant, controller="rhc", duration_s=duration_s, seed=seed, **changes)


def classify(result: Any) -> dict[str, Any]:
    """The failure mode of an ``rhc`` trial (``ctrl.u0`` against the RHC's first action
    bound, the pose ``ctrl.x.pose.board_tilt``, the estimated roller ``ctrl.x.roller.x``)."""
    from ipcontrol.options import from_dict
    from ipcontrol.reports.failure_modes import FailureSignals, classify_failure
    from ipcontrol.tasks.bongo.options import BongoOptions

    tr, s = result.trace, result.summary
    opts = from_dict(BongoOptions, dict(result.config.controller_options), "rhc")
    bounds = opts.action_bounds
    bound = float(bounds if isinstance(bounds, float) else bounds[0])
    ends = [p.start_s + p.duration_s for p in result.config.pushes]
    signals = FailureSignals.of(
        tr["time"],
        tr["ctrl.u0"],
        bound,
        tr["ctrl.x.pose.board_tilt"],
        tr["ctrl.x.roller.x"],
        failure_time_s=s["failure_time_s"],
        disturbance_end_s=max(ends, default=0.0),
    )
    mode = classify_failure(signals)
    return {"mode": mode.kind, "patterns": list(mode.patterns), "evidence": mode.evidence, "action_bound": bound}


def _row(result: Any, **labels: Any) -> dict[str, Any]:
    s = result.summary
    return {
        **labels,
        "balanced": bool(s["balanced"]),
        "failure": s["failure"],
        "failure_time_s": s["failure_time_s"],
        **classify(result),
    }


# ---------------------------------------------------------------------- roller sensing
def roller_acceleration(trace: Any) -> FloatArray:
    """The roller's true lateral acceleration [m/s²]: the central difference of the
    trace's ``roller.xdot``."""
    return np.asarray(np.gradient(np.asarray(trace["roller.xdot"], float), np.asarray(trace["time"], float)))


def excitation_fit(trace: Any, settle_s: float = 0.5) -> dict[str, float]:
    """Least squares of the roller's lateral acceleration on the body's excitation along
    the action basis after ``settle_s``, two ways: on the pose
    (``ctrl.x.pose.board_tilt``, the joint displacement projected on the basis),
    ``ẍ_roller ≈ k · pose + b`` (``k``, ``b``, ``r2``), and on the commanded pose
    (``ctrl.u0``, where the trace has it), ``ẍ_roller ≈ k_command · u + b_command``
    (``k_command``, ``b_command``, ``r2_command``)."""
    t = np.asarray(trace["time"], float)
    keep = t > settle_s
    a = roller_acceleration(trace)[keep]

    def fit(x: FloatArray) -> tuple[float, float, float]:
        (k, b), *_ = np.linalg.lstsq(np.column_stack([x, np.ones_like(x)]), a, rcond=None)
        resid = a - (k * x + b)
        return float(k), float(b), 1.0 - float(resid.var() / a.var()) if a.var() > 0 else 0.0

    k, b, r2 = fit(np.asarray(trace["ctrl.x.pose.board_tilt"], float)[keep])
    out = {"k": k, "b": b, "r2": r2, "max_abs_accel": float(np.max(np.abs(a)))}
    if "ctrl.u0" in trace:
        kc, bc, r2c = fit(np.asarray(trace["ctrl.u0"], float)[keep])
        out |= {"k_command": kc, "b_command": bc, "r2_command": r2c}
    return out


def relation_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The 8.5 relation and the CoM-velocity gain over sensing rows: per ``c`` the
    medians of :func:`excitation_fit` over its runs; the CoM-velocity gain (fitted on
    the ``c = 0`` runs only), with the thesis's values beside them."""
    per_c: dict[str, Any] = {}
    for c in sorted({r["c_s2"] for r in rows if "excitation_fit" in r}):
        fits = [r["excitation_fit"] for r in rows if r["c_s2"] == c and "excitation_fit" in r]
        per_c[f"{c:g}"] = {
            key: float(np.median([f[key] for f in fits]))
            for key in ("k", "r2", "k_command", "r2_command", "max_abs_accel")
            if all(key in f for f in fits)
        } | {"runs": len(fits)}
    gains = [r["com_velocity_fit"] for r in rows if "com_velocity_fit" in r]

    def median(key: str) -> float | None:
        return float(np.median([g[key] for g in gains])) if gains else None

    return {
        "thesis_k": 8.5,
        "excitation_fit_by_c": per_c,
        "thesis_com_velocity_gain": 50.0,
        "thesis_output_range": 0.3,
        "com_velocity_gain_median": median("com_velocity_gain"),
        "com_velocity_gain_by_damper": {
            d: float(
                np.median(
                    [
                        r["com_velocity_fit"]["com_velocity_gain"]
                        for r in rows
                        if r.get("damper") == d and "com_velocity_fit" in r
                    ]
                )
            )
            for d in DAMPER_SETTINGS
            if any(r.get("damper") == d and "com_velocity_fit" in r for r in rows)
        },
        "fit_r2_median": median("r2"),
        "velocity_for_full_output_m_s_median": median("velocity_for_full_output_m_s"),
    }


def relation_lines(relation: dict[str, Any]) -> list[str]:
    """:func:`relation_summary` as text."""
    lines = []
    for c, f in relation["excitation_fit_by_c"].items():
        lines.append(
            f"c = {c} s²: roller accel ≈ k × pose: k {f['k']:.1f} (R² {f['r2']:.2f}); ≈ k × command: "
            f"k {f.get('k_command', float('nan')):.2f} (R² {f.get('r2_command', float('nan')):.2f}); thesis 8.5"
        )
    g = relation["com_velocity_gain_median"]
    if g is not None:
        lines.append(
            f"CoM-velocity gain median {g:.2f} (fit R² {relation['fit_r2_median']:.2f}; by damper "
            f"{relation['com_velocity_gain_by_damper']}), {1e3 * relation['velocity_for_full_output_m_s_median']:.0f} "
            "mm/s to the bound; thesis ≈ 50, 6 mm/s"
        )
    return lines


def com_velocity_gain(trace: Any, bound: float, settle_s: float = 0.5) -> dict[str, float]:
    """The task policy's output fitted as a linear feedback of its reduced state
    (``u ≈ k · [x_r, x_c, ẋ_r, ẋ_c] + b``, x_c the CoM relative to the roller), the
    samples within 90 % of the bound only; returned in roller/CoM coordinates: the gain on
    the CoM velocity (the coefficient of ẋ_c, the CoM's absolute velocity being
    ẋ_r + ẋ_c) and on the roller velocity, R², and ``bound / gain``: the CoM-velocity
    error that drives the output over half its range."""
    t = np.asarray(trace["time"], float)
    u = np.asarray(trace["ctrl.u0"], float)
    keep = (t > settle_s) & (np.abs(u) < 0.9 * bound)
    cols = ["ctrl.x.roller.x", "ctrl.x.com_rel_roller.x", "ctrl.x.roller.x_rate", "ctrl.x.com_rel_roller.x_rate"]
    x = np.column_stack([np.asarray(trace[c], float)[keep] for c in cols] + [np.ones(int(keep.sum()))])
    coef, *_ = np.linalg.lstsq(x, u[keep], rcond=None)
    resid = u[keep] - x @ coef
    r2 = 1.0 - float(resid.var() / u[keep].var()) if u[keep].var() > 0 else 0.0
    # u = k1 r + k2 c + k3 ṙ + k4 ċ with c = com - r: the CoM-velocity gain is k4,
    # the roller-velocity gain (CoM held) k3 - k4
    gain = float(coef[3])
    return {
        "com_velocity_gain": gain,
        "roller_velocity_gain": float(coef[2] - coef[3]),
        "r2": r2,
        "bound": bound,
        "velocity_for_full_output_m_s": float(bound / abs(gain)) if gain else float("inf"),
    }


def _sensing_job(job: tuple[float, str, int, float]) -> dict[str, Any]:
    c, damper, seed, duration = job
    from ipcontrol.experiments.trial import run_trial

    config = trial_config(seed, duration, roller_sensing_error_s2=c, controller_options=DAMPER_SETTINGS[damper])
    result = run_trial(config)
    row = _row(result, c_s2=c, damper=damper, seed=seed)
    tr = result.trace
    row["excitation_fit"] = excitation_fit(tr)
    if c == 0.0:
        row["com_velocity_fit"] = com_velocity_gain(tr, row["action_bound"])
    if seed == SEEDS[0]:
        every = 10
        row["_trace"] = {
            "time": np.asarray(tr["time"])[::every],
            "roller_x": np.asarray(tr["roller.x"])[::every],
            "sensed_roller_x": np.asarray(tr["ctrl.x.roller.x"])[::every],
            "u": np.asarray(tr["ctrl.u0"])[::every],
            "pose": np.asarray(tr["ctrl.x.pose.board_tilt"])[::every],
        }
    return row


def _split_traces(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    traces = []
    for r in rows:
        tr = r.pop("_trace", None)
        if tr is not None:
            traces.append({**{k: r[k] for k in ("c_s2", "damper", "seed") if k in r}, **tr})
    return traces


def _plot_sensing(traces: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cs = sorted({t["c_s2"] for t in traces})
    dampers = list(DAMPER_SETTINGS)
    fig, axes = plt.subplots(2 * len(dampers), len(cs), figsize=(3.0 * len(cs), 2.2 * 2 * len(dampers)), squeeze=False)
    for t in traces:
        j, i = cs.index(t["c_s2"]), dampers.index(t["damper"])
        ax = axes[2 * i][j]
        ax.plot(t["time"], 1e3 * t["roller_x"], lw=0.8, label="roller x (true)")
        ax.plot(t["time"], 1e3 * t["sensed_roller_x"], lw=0.6, label="roller x (estimated)")
        ax.set_title(f"c = {t['c_s2']:g} s², {t['damper']}", fontsize=8)
        ax.set_ylabel("[mm]", fontsize=8)
        ax2 = axes[2 * i + 1][j]
        ax2.plot(t["time"], t["u"], "k--", lw=0.6, label="command u0")
        ax2.plot(t["time"], t["pose"], lw=0.8, label="pose along the action")
        ax2.set_xlabel("time [s]", fontsize=8)
        for a in (ax, ax2):
            a.grid(alpha=0.3)
            a.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6)
    axes[1][0].legend(fontsize=6)
    fig.tight_layout()
    return save_figure(fig, path)


@experiment(
    "roller-sensing",
    "§6.4, Figs. 6.22-6.23",
    "force-plate roller error c·ẍ (c = 0..0.01 s²), damper on/off, 3 seeds, failure modes; the 8.5 fit",
)
def roller_sensing(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The roller-sensing experiment (module docstring)."""
    if quick:
        return sensing_sweep(out_dir, (0.0, 0.01), SEEDS[:1], 1.0)
    return sensing_sweep(out_dir, SENSING_ERRORS_S2, SEEDS, 6.0)


def sensing_sweep(
    out_dir: Path, cs: tuple[float, ...], seeds: tuple[int, ...], duration: float
) -> tuple[dict[str, Any], str]:
    """Every (c, damper setting, seed) trial of ``roller-sensing``, its figure
    (``roller_sensing.png``, the first seed's traces) and table."""
    jobs = [(c, d, s, duration) for c in cs for d in DAMPER_SETTINGS for s in seeds]
    rows = map_items(_sensing_job, jobs, desc="roller-sensing")
    traces = _split_traces(rows)
    _plot_sensing(traces, out_dir / "roller_sensing.png")
    relation = relation_summary(rows)
    lines = ["c [s²]  damper      seed  balanced  failure             patterns (limit share, switch Hz)"]
    for r in rows:
        ev = r["evidence"]
        lines.append(
            f"{r['c_s2']:<7g} {r['damper']:<11} {r['seed']:>4}  {r['balanced']!s:<8}  {r['failure'] or '-':<18}  "
            f"{'+'.join(r['patterns']) or r['mode']} ({ev['limit_share']:.2f}, {ev['limit_switch_hz']:.1f})"
        )
    lines.extend(relation_lines(relation))
    return {"duration_s": duration, "seeds": list(seeds), "rows": rows, "relation": relation}, "\n".join(lines)


# ---------------------------------------------------------------------- delays
def delayed_config(signal: str, delay_ms: float, seed: int, duration_s: float) -> TrialConfig:
    """:func:`trial_config` with every signal of the group ``signal`` delayed by ``delay_ms``."""
    base = trial_config(seed, duration_s)
    signals = dict(base.signals)
    for name in DELAY_SIGNALS[signal]:
        signals[name] = dataclasses.replace(signals.get(name, SignalNoise()), delay_ms=float(delay_ms))
    return base.replace(signals=signals)


def _delay_job(job: tuple[str, float, int, float]) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial

    signal, delay, seed, duration = job
    return _row(run_trial(delayed_config(signal, delay, seed, duration)), signal=signal, delay_ms=delay, seed=seed)


def next_probe(
    lo: float,
    fail: float | None,
    start: float,
    hi: float,
    tol: Callable[[float], float],
    grow: float = 2.0,
    snap: Callable[[float], float] = float,
) -> float | None:
    """The next value to try when searching the largest value in (0, ``hi``] that
    balances, assuming it balances below a threshold and fails above; ``lo``: the
    largest value found to balance (0: none yet), ``fail``: the smallest found to fail
    (None: none yet).  ``start`` first, multiplied by ``grow`` while it balances (capped
    at ``hi``), then bisection (snapped by ``snap``) until the bracket is within
    ``tol(lo)``.  None: the search is over."""
    if fail is None:
        if lo <= 0.0:
            return start
        return None if lo >= hi else min(hi, snap(lo * grow))
    if fail - lo <= tol(lo):
        return None
    mid = snap(0.5 * (lo + fail))
    return None if mid in (lo, fail) else mid


def bisect_limit(
    balances: Callable[[float], bool],
    start: float,
    hi: float,
    tol: Callable[[float], float],
    grow: float = 2.0,
    snap: Callable[[float], float] = float,
) -> tuple[float, float | None]:
    """The search of :func:`next_probe` with one predicate: (the largest value found to
    balance, 0 when even the smallest tried fails; the smallest found to fail, None
    when ``hi`` balances)."""
    lo, fail = 0.0, None
    x = next_probe(lo, fail, start, hi, tol, grow, snap)
    while x is not None:
        if balances(x):
            lo = x
        else:
            fail = x
        x = next_probe(lo, fail, start, hi, tol, grow, snap)
    return lo, fail


def bisect_delays(
    signals: tuple[str, ...],
    seeds: tuple[int, ...],
    start_ms: float,
    hi_ms: float,
    tol_ms: float,
    rel_tol: float,
    duration_s: float,
) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """Per signal group, the largest delay in (0, ``hi_ms``] that balances on every seed:
    the search of :func:`next_probe` from ``start_ms``, doubling, then bisection on whole
    milliseconds to ``max(tol_ms, rel_tol · lo)``; every group's trials of one step run
    together.  Returns (per group: ``balances_ms``, ``fails_ms`` (None: ``hi_ms``
    balanced), ``thesis_ms``; every run's row)."""

    def tol(lo: float) -> float:
        return max(tol_ms, rel_tol * lo)

    def snap(d: float) -> float:
        return float(round(d))

    bracket: dict[str, tuple[float, float | None]] = dict.fromkeys(signals, (0.0, None))
    rows: list[dict[str, Any]] = []
    pending = {s: start_ms for s in signals}
    while pending:
        jobs = [(s, d, seed, duration_s) for s, d in pending.items() for seed in seeds]
        out = map_items(_delay_job, jobs, desc="sensor-delays")
        rows.extend(out)
        for s, d in pending.items():
            ok = all(r["balanced"] for r in out if r["signal"] == s and r["delay_ms"] == d)
            lo, fail = bracket[s]
            bracket[s] = (d, fail) if ok else (lo, d)
        pending = {}
        for s, (lo, fail) in bracket.items():
            x = next_probe(lo, fail, start_ms, hi_ms, tol, snap=snap)
            if x is not None:
                pending[s] = x
    result = {
        s: {"balances_ms": lo, "fails_ms": fail, "thesis_ms": THESIS_DELAYS_MS[s]} for s, (lo, fail) in bracket.items()
    }
    return result, rows


@dataclass(frozen=True)
class DelaySearch:
    """The settings of the delay search (:func:`bisect_delays`) [ms]: the first delay
    tried, the cap, the absolute and relative tolerance."""

    start_ms: float = 64.0
    hi_ms: float = 512.0
    tol_ms: float = 4.0
    rel_tol: float = 0.25


@experiment(
    "sensor-delays",
    "§6.4, Figs. 6.20-6.21",
    "largest delay per sensor signal that still balances (bisection, 3 seeds), failures classified",
)
def sensor_delays(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The delay experiment (module docstring)."""
    if quick:
        return delay_limits(out_dir, SEEDS[:1], 2.0, DelaySearch(hi_ms=128.0, tol_ms=16.0, rel_tol=0.5))
    return delay_limits(out_dir, SEEDS, 6.0, DelaySearch())


def delay_limits(
    out_dir: Path, seeds: tuple[int, ...], duration: float, search: DelaySearch
) -> tuple[dict[str, Any], str]:
    """:func:`bisect_delays` over every group of :data:`DELAY_SIGNALS`, its figure
    (``sensor_delays.png``) and table."""
    limits, rows = bisect_delays(
        tuple(DELAY_SIGNALS), seeds, search.start_ms, search.hi_ms, search.tol_ms, search.rel_tol, duration
    )
    _plot_delays(limits, out_dir / "sensor_delays.png")
    lines = ["signal            balances [ms]  fails [ms]  thesis [ms]  failure modes at the failing delay"]
    for s, lim in limits.items():
        modes = sorted({r["mode"] for r in rows if r["signal"] == s and r["delay_ms"] == lim["fails_ms"]})
        lim["modes_at_failure"] = modes
        lines.append(
            f"{s:<17} {lim['balances_ms']:>13g}  {lim['fails_ms'] if lim['fails_ms'] is not None else '-':>10}"
            f"  {lim['thesis_ms']:>11g}  {', '.join(modes) or '-'}"
        )
    settings = {"duration_s": duration, "seeds": list(seeds), **dataclasses.asdict(search)}
    return {**settings, "limits": limits, "rows": rows}, "\n".join(lines)


def _plot_delays(limits: dict[str, dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(limits)
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6.0, 2.8))
    lo = [limits[n]["balances_ms"] for n in names]
    ax.barh(y, lo, color="tab:blue", label="largest delay balanced (every seed)")
    fails = [limits[n]["fails_ms"] for n in names]
    gap = [(f - b) if f is not None else 0.0 for f, b in zip(fails, lo, strict=True)]
    ax.barh(y, gap, left=lo, color="tab:red", alpha=0.3, label="up to the smallest delay that failed")
    ax.scatter([limits[n]["thesis_ms"] for n in names], y, color="k", marker="x", zorder=3, label="thesis Fig. 6.20")
    ax.set_yticks(y, names)
    ax.set_xlabel("delay [ms]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


# ---------------------------------------------------------------------- CoP regression
def cop_regression(trace: Any, settle_s: float = 0.2) -> dict[str, Any]:
    """Least squares of (plate CoP x − roller x) on the roller's velocity and
    acceleration (and a constant) after ``settle_s``: the RMS error before and after
    [m], the coefficients ``[s, s², m]``."""
    t = np.asarray(trace["time"], float)
    keep = t > settle_s
    err = (np.asarray(trace["plate.cop_x"], float) - np.asarray(trace["roller.x"], float))[keep]
    on = np.asarray(trace["plate.force_z"], float)[keep] > 1.0
    err = err[on]
    v = np.asarray(trace["roller.xdot"], float)[keep][on]
    a = roller_acceleration(trace)[keep][on]
    x = np.column_stack([v, a, np.ones_like(v)])
    coef, *_ = np.linalg.lstsq(x, err, rcond=None)
    resid = err - x @ coef
    return {
        "rms_before_m": float(np.sqrt(np.mean(err**2))),
        "rms_after_m": float(np.sqrt(np.mean(resid**2))),
        "coef_velocity_s": float(coef[0]),
        "coef_acceleration_s2": float(coef[1]),
        "offset_m": float(coef[2]),
        "samples": int(err.size),
        "_series": (t[keep][on], err, x @ coef),
    }


def _cop_job(job: tuple[int, float]) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial

    seed, duration = job
    result = run_trial(trial_config(seed, duration, plant="contact", pushes=(ROLLER_PUSH,)))
    fit = cop_regression(result.trace)
    series = fit.pop("_series")
    row = _row(result, seed=seed, **fit)
    if seed == SEEDS[0]:
        row["_series"] = [s[::5] for s in series]
    return row


@experiment(
    "cop-regression",
    "§6.4, Figs. 6.24-6.25",
    "contact plant: plate CoP minus roller x regressed on roller velocity and acceleration (thesis 4.7 → 1.8 mm)",
)
def cop_regression_item(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The CoP-regression experiment (module docstring)."""
    seeds = SEEDS if not quick else SEEDS[:1]
    duration = 6.0 if not quick else 1.5
    rows = map_items(_cop_job, [(s, duration) for s in seeds], desc="cop-regression")
    series = next((r.pop("_series") for r in rows if "_series" in r), None)
    if series is not None:
        plot_cop_regression(series, out_dir / "cop_regression.png")
    return {"duration_s": duration, "push": dataclasses.asdict(ROLLER_PUSH), "rows": rows}, cop_regression_table(rows)


def plot_cop_regression(series: Any, path: Path) -> Path:
    """One run's (plate CoP x − roller x) before and after the regression: ``series``
    the ``_series`` of a :func:`_cop_job` row (time, error, fitted error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, err, fitted = (np.asarray(s, float) for s in series)
    fig, ax = plt.subplots(figsize=(6.5, 2.8))
    ax.plot(t, 1e3 * err, lw=0.8, label="plate CoP x − roller x")
    ax.plot(t, 1e3 * (err - fitted), lw=0.8, label="after the regression")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def cop_regression_table(rows: list[dict[str, Any]]) -> str:
    """The CoP-regression rows as text, the thesis's numbers last."""
    lines = ["seed  balanced  RMS before [µm]  after [µm]  v coef [s]  a coef [s²]"]
    for r in rows:
        lines.append(
            f"{r['seed']:>4}  {r['balanced']!s:<8}  {1e6 * r['rms_before_m']:>15.3f}  {1e6 * r['rms_after_m']:>10.3f}"
            f"  {r['coef_velocity_s']:>10.2e}  {r['coef_acceleration_s2']:>11.2e}"
        )
    lines.append("thesis (human on the board, motion capture): 4700 → 1800 µm (4.7 → 1.8 mm)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m ipcontrol.experiments.failure_analysis delays|sensing [--seeds ..]
    [--duration S] [--start MS] [--hi MS] [--tol MS] [--rel-tol R] [--c C ..] --out DIR``: the delay bisection or the
    roller-sensing sweep with other settings than their ``reproduce`` items'
    (``results.json`` and the figure into DIR)."""
    import argparse
    import json

    parser = argparse.ArgumentParser(description="§6.4 delay bisection or roller-sensing sweep with chosen settings")
    parser.add_argument("item", choices=("delays", "sensing"))
    parser.add_argument("--c", type=float, nargs="+", default=list(SENSING_ERRORS_S2), help="sensing: c [s²]")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--duration", type=float, default=6.0)
    d = DelaySearch()
    parser.add_argument("--start", type=float, default=d.start_ms, help="delays: first delay tried [ms]")
    parser.add_argument("--hi", type=float, default=d.hi_ms, help="delays: largest delay tried [ms]")
    parser.add_argument("--tol", type=float, default=d.tol_ms, help="delays: absolute tolerance [ms]")
    parser.add_argument("--rel-tol", type=float, default=d.rel_tol, help="delays: relative tolerance")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    from ipcontrol.experiments.sweep_backends import ExecutionSettings, execution

    args.out.mkdir(parents=True, exist_ok=True)
    with execution(ExecutionSettings(workers=args.workers)):
        if args.item == "delays":
            search = DelaySearch(args.start, args.hi, args.tol, args.rel_tol)
            results, table = delay_limits(args.out, tuple(args.seeds), args.duration, search)
        else:
            results, table = sensing_sweep(args.out, tuple(args.c), tuple(args.seeds), args.duration)
    (args.out / "results.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
