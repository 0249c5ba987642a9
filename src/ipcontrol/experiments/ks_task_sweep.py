"""The Ks sweep at Kp = 10 with the task policy holding the board (thesis §6.4,
Figs. 6.16–6.17).

The thesis ran its Ks sweep with the whole bongo-board controller: the receding-horizon
task policy over the base pose policy, board and roller free.  It reports that low Ks
(0.5) made the pose loop unstable at ≈ 10 Hz while the task policy still damped the
reduced-model state, and that Ks = 1 let a slow oscillation grow.  This module runs the
same sweep with our ``rhc`` controller (ideal plant, realistic sensor defaults, 10 s)
and measures, per trial:

- whether it balanced, and the first failure;
- the roller's largest travel from its start [m];
- the joint velocities' content above 5 Hz (RMS summed over joints) and the frequency of
  its largest peak above 3 Hz: a pose-loop oscillation shows as a peak whose size grows
  as Ks falls;
- the task policy's action: standard deviation and dominant frequency (the task loop).

Data first, plots apart (STYLE.md).  Command line (writes JSON and a PNG)::

    python -m ipcontrol.experiments.ks_task_sweep --out docs/figures
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.trial import run_trial
from ipcontrol.sim import TrialConfig
from ipcontrol.sim.config import SignalNoise

FloatArray = NDArray[np.float64]

THESIS_KS: tuple[float, ...] = (0.5, 0.67, 0.83, 1.0)
"""The four Ks values of thesis Fig. 6.16 (Kp = 10)."""


@dataclass(frozen=True)
class KsTrial:
    """One trial of the sweep (module docstring for the definitions)."""

    Kp: float
    Ks: float
    seed: int
    joint_vel_delay_ms: float
    balanced: bool
    failure: str | None
    failure_time_s: float | None
    roller_travel_m: float
    velocity_rms_above_5hz: float
    velocity_peak_hz: float
    action_std: float
    action_peak_hz: float


@dataclass(frozen=True)
class KsTrace:
    """Time series kept for the plot (every ``every``-th sample)."""

    Ks: float
    time: FloatArray
    roller_x: FloatArray
    pose: FloatArray
    action: FloatArray


def _spectrum(x: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """One-sided power spectrum of the columns of ``x`` (mean removed), summed over columns."""
    x = x - x.mean(axis=0)
    f = np.asarray(np.fft.rfftfreq(x.shape[0], dt), dtype=float)
    p = np.abs(np.fft.rfft(x, axis=0)) ** 2
    return f, np.asarray(p.sum(axis=1) if p.ndim == 2 else p, dtype=float)


def run_ks_trial(
    Ks: float,
    Kp: float = 10.0,
    seed: int = 0,
    duration_s: float = 10.0,
    joint_vel_delay_ms: float = 0.0,
    settle_s: float = 1.0,
) -> tuple[KsTrial, KsTrace]:
    """One ``rhc`` trial on the ideal bongo-board with the base policy's (Kp, Ks)."""
    config = TrialConfig(
        task="bongo",
        plant="ideal",
        controller="rhc",
        duration_s=duration_s,
        seed=seed,
        controller_options={"base": {"gains": {"Kp": Kp, "Ks": Ks}}},
    )
    if joint_vel_delay_ms > 0:
        signals = dict(config.signals)
        signals["joint_vel"] = replace(signals.get("joint_vel", SignalNoise()), delay_ms=float(joint_vel_delay_ms))
        config = config.replace(signals=signals)
    result = run_trial(config)
    tr = result.trace
    time = np.asarray(tr["time"], dtype=float)
    dt = float(time[1] - time[0])
    after = time > settle_s
    vel = np.column_stack([tr[n] for n in tr.names if n.startswith("v.")])[after]
    f, p = _spectrum(vel, dt)
    n = vel.shape[0]
    rms_hf = float(np.sqrt(2.0 * p[f > 5.0].sum()) / n)
    hf = f > 3.0
    action = np.asarray(tr["ctrl.u0"], dtype=float)
    fa, pa = _spectrum(action[after], dt)
    roller = np.asarray(tr["roller.x"], dtype=float)
    s = result.summary
    trial = KsTrial(
        Kp=Kp,
        Ks=Ks,
        seed=seed,
        joint_vel_delay_ms=joint_vel_delay_ms,
        balanced=bool(s["balanced"]),
        failure=s.get("failure"),
        failure_time_s=s.get("failure_time_s"),
        roller_travel_m=float(np.max(np.abs(roller - roller[0]))),
        velocity_rms_above_5hz=rms_hf,
        velocity_peak_hz=float(f[hf][np.argmax(p[hf])]) if hf.any() else float("nan"),
        action_std=float(action[after].std()),
        action_peak_hz=float(fa[1:][np.argmax(pa[1:])]) if fa.size > 1 else float("nan"),
    )
    every = 10
    pose = (
        np.asarray(tr["ctrl.x.pose.board_tilt"], dtype=float) if "ctrl.x.pose.board_tilt" in tr else np.zeros_like(time)
    )
    trace = KsTrace(Ks, time[::every], roller[::every], pose[::every], action[::every])
    return trial, trace


def ks_sweep(
    ks_values: tuple[float, ...] = THESIS_KS,
    seeds: tuple[int, ...] = (0, 1),
    **kwargs: Any,
) -> tuple[list[KsTrial], list[KsTrace]]:
    """Every (Ks, seed) trial; traces of the first seed only.  The trials run on the
    workers of :func:`ipcontrol.experiments.sweep_backends.map_items` (``reproduce
    --workers``)."""
    from ipcontrol.experiments.sweep_backends import map_items

    jobs = [(ks, seed, kwargs) for ks in ks_values for seed in seeds]
    trials: list[KsTrial] = []
    traces: list[KsTrace] = []
    for (_, seed, _), (trial, trace) in zip(jobs, map_items(_ks_job, jobs, desc="Ks sweep"), strict=True):
        trials.append(trial)
        if seed == seeds[0]:
            traces.append(trace)
    return trials, traces


def _ks_job(job: tuple[float, int, dict[str, Any]]) -> tuple[KsTrial, KsTrace]:
    ks, seed, kwargs = job
    return run_ks_trial(ks, seed=seed, **kwargs)


def plot_ks_task_sweep(traces: list[KsTrace], path: str | Path) -> Path:
    """Roller position (Fig. 6.16) and pose vs command (Fig. 6.17), one column per Ks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(traces), figsize=(3.2 * len(traces), 5.0), sharex=True, sharey="row", squeeze=False)
    for j, tr in enumerate(traces):
        axes[0][j].plot(tr.time, 1e3 * tr.roller_x, lw=0.8)
        axes[0][j].set_title(f"Kp = 10, Ks = {tr.Ks:g}", fontsize=9)
        axes[1][j].plot(tr.time, tr.action, "k--", lw=0.7, label="command")
        axes[1][j].plot(tr.time, tr.pose, lw=0.8, label="pose (filtered feature)")
        axes[1][j].set_xlabel("time [s]")
        for ax in (axes[0][j], axes[1][j]):
            ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("roller x [mm]")
    axes[1][0].set_ylabel("board_tilt [rad]")
    axes[1][0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Ks sweep at Kp = 10 with the rhc task policy (thesis Figs. 6.16-6.17)"
    )
    parser.add_argument("--out", default="docs/figures", help="folder for base_ks_task_sweep.{json,png}")
    parser.add_argument("--ks", type=float, nargs="+", default=list(THESIS_KS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--joint-vel-delay-ms", type=float, default=0.0)
    args = parser.parse_args(argv)
    trials, traces = ks_sweep(
        tuple(args.ks), tuple(args.seeds), duration_s=args.duration, joint_vel_delay_ms=args.joint_vel_delay_ms
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.joint_vel_delay_ms <= 0 else f"_delay{args.joint_vel_delay_ms:g}ms"
    (out / f"base_ks_task_sweep{suffix}.json").write_text(json.dumps([asdict(t) for t in trials], indent=1))
    plot_ks_task_sweep(traces, out / f"base_ks_task_sweep{suffix}.png")
    for t in trials:
        print(
            f"Ks={t.Ks:4g} seed={t.seed}  balanced={t.balanced} {t.failure or ''}  roller {1e3 * t.roller_travel_m:.1f} mm  "
            f"vel>5Hz {t.velocity_rms_above_5hz:.4f} rad/s (peak {t.velocity_peak_hz:.1f} Hz)  "
            f"action std {t.action_std:.4f} (peak {t.action_peak_hz:.2f} Hz)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
