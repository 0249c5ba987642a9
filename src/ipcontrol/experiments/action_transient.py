"""The action transient of thesis §6.4 (Figs. 6.13–6.14): does the pose lag change the
reduced state's evolution?

The reduced model of the bongo-board assumes that the body pose equals the commanded
pose at every instant.  Two runs test what happens when it does not: the same reduced
state (roller and CoM at the same places, at rest), the same constant command ``u`` along
the ``board_tilt`` action, and two initial body poses:

- ``desired``: the base policy's desired pose for ``u`` (``inflate(u)``, thesis §4.6),
  so the pose tracks the command from the first tick;
- ``neutral``: the reference pose (``inflate(0)``), so the pose has to travel to ``u``
  and lags it.

The ``board_tilt`` action moves neither the roller nor the humanoid's lateral CoM
(:func:`~ipcontrol.policies.base_pose.inflation.board_tilt_basis`), so both starts have
the same reduced state (to the inflation's second-order correction, reported as
``initial_difference``).  The loop is the plant closed by the base policy alone (the
``rhc`` controller's base options, no roller-rate damper, no task policy), on the true
state, without noise: both runs are deterministic.  With a constant command the
reduced system is open-loop unstable and both runs fall eventually; the window is the
part before either does.

Item of ``ipcontrol reproduce``: ``action-transient`` (``results.json``,
``action_transient.png``; ``--quick``: a shorter window).  Command line with other
settings: ``python -m ipcontrol.experiments.action_transient [--command U]
[--duration S] [--plant P] --out DIR``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.reproduce import experiment

FloatArray = NDArray[np.float64]

STARTS: tuple[str, ...] = ("desired", "neutral")
"""The two initial body poses (module docstring)."""
STATE_FEATURES: tuple[str, ...] = ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate")
"""The reduced state of the ``rhc`` task model (its ``fixed_body`` feature set)."""


@dataclass(frozen=True)
class TransientRun:
    """One run of the transient.

    Attributes:
        start: ``"desired"`` or ``"neutral"``.
        command: the constant command along ``board_tilt`` [action units].
        time: [s].
        state: (n, 4) the reduced state :data:`STATE_FEATURES` [m, m, m/s, m/s].
        board_angle: the plank's angle [rad].
        pose: the body pose projected on the action axis (the ordinate of Fig. 6.14)
            [action units].
        floor_gap: height of the plank's lowest corner above the floor [m] (the
            plank touches the floor at 0: the run has fallen).
        fallbacks: ticks on which the base policy fell back (a failed QP or dynamics
            evaluation).
    """

    start: str
    command: float
    time: FloatArray = field(repr=False)
    state: FloatArray = field(repr=False)
    board_angle: FloatArray = field(repr=False)
    pose: FloatArray = field(repr=False)
    floor_gap: FloatArray = field(repr=False)
    fallbacks: int = 0

    def truncated(self, n: int) -> TransientRun:
        """The first ``n`` samples."""
        return TransientRun(
            self.start,
            self.command,
            self.time[:n],
            self.state[:n],
            self.board_angle[:n],
            self.pose[:n],
            self.floor_gap[:n],
            self.fallbacks,
        )

    def to_dict(self, every: int = 2) -> dict[str, Any]:
        """JSON-friendly, the series decimated by ``every``."""
        series = {name: self.state[::every, i].round(7).tolist() for i, name in enumerate(STATE_FEATURES)}
        return {
            "start": self.start,
            "command": self.command,
            "fallbacks": self.fallbacks,
            "time": self.time[::every].round(4).tolist(),
            **series,
            "board.angle": self.board_angle[::every].round(7).tolist(),
            "pose": self.pose[::every].round(7).tolist(),
            "floor_gap": self.floor_gap[::every].round(6).tolist(),
        }


def run_transient(
    command: float = 0.05, duration_s: float = 0.9, plant: str = "ideal", record_dt: float = 0.005
) -> dict[str, TransientRun]:
    """Both runs of the transient (module docstring), the state recorded every
    ``record_dt`` [s] (a whole number of 1 ms control ticks), for ``duration_s`` or
    until the plank of either run touches the floor (both runs cut there)."""
    import mujoco

    from ipcontrol.models.features import FeatureMap, resolve_features
    from ipcontrol.options import from_dict
    from ipcontrol.policies.base_pose.policy import BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.systems.base import SystemState
    from ipcontrol.tasks.bongo import balanced_reference
    from ipcontrol.tasks.bongo.options import BongoOptions
    from ipcontrol.world import World

    world = World.load("bongo", plant)
    options = from_dict(BongoOptions, {}, "rhc")
    ref = balanced_reference(world)
    features = FeatureMap(world, resolve_features(world, [*STATE_FEATURES, "board.angle"]))
    u = np.array([float(command)])
    n = round(duration_s / record_dt)
    runs: dict[str, TransientRun] = {}
    scratch = mujoco.MjData(world.model)
    for start in STARTS:
        policy = BasePosePolicy(world, options.base_options(ref))
        if policy.inflation is None:  # pragma: no cover - the rhc base options have an action basis
            raise RuntimeError("the base policy has no action basis")
        loop = ClosedLoop(PlantSystem(world, 0.001), policy)
        q0 = policy.inflation.inflate(u) if start == "desired" else ref
        x = loop.project(SystemState(np.array(q0), np.zeros(world.nv), loop.reference_state().internal))
        rows = []
        for k in range(n + 1):
            if k:
                x = loop.step(x, u, record_dt)
            f = features(x)
            scratch.qpos[:], scratch.qvel[:] = x.qpos, x.qvel
            mujoco.mj_kinematics(world.model, scratch)
            gap = world.prop_state(scratch).board_lowest_z
            rows.append([x.time, *f, policy.pose_displacement(x.qpos[world.actuated_qpos]), gap])
            if gap <= 0.0:
                break
        a = np.array(rows)
        runs[start] = TransientRun(
            start,
            float(command),
            a[:, 0],
            a[:, 1:5],
            a[:, 5],
            a[:, 6],
            a[:, 7],
            int(policy.internals().get("fallbacks", 0)),
        )
    n_common = min(len(r.time) for r in runs.values())
    return {s: r.truncated(n_common) for s, r in runs.items()}


def transient_metrics(desired: TransientRun, neutral: TransientRun, settle: float = 0.9) -> dict[str, Any]:
    """How the two runs differ: the initial reduced-state difference; the time the
    neutral run's pose takes to reach ``settle`` of the command (the lag); the
    reduced-state difference (neutral − desired) at that time and at the end; each
    run's motion of the roller and the CoM over the window, for scale."""
    if desired.time.shape != neutral.time.shape or not np.allclose(desired.time, neutral.time):
        raise ValueError("the two runs must share their time samples")
    t, u = neutral.time, neutral.command
    diff = neutral.state - desired.state
    reached = np.flatnonzero(neutral.pose * np.sign(u) >= settle * abs(u))
    k = int(reached[0]) if reached.size else len(t) - 1

    def named(row: FloatArray) -> dict[str, float]:
        return {name: float(row[i]) for i, name in enumerate(STATE_FEATURES)}

    return {
        "command": u,
        "initial_difference": named(diff[0]),
        "pose_lag_s": float(t[k] - t[0]) if reached.size else None,
        "pose_settle_fraction": settle,
        "difference_at_pose_lag": named(diff[k]),
        "difference_at_end": named(diff[-1]),
        "max_abs_difference": named(np.max(np.abs(diff), axis=0)),
        "desired_motion_at_pose_lag": named(desired.state[k] - desired.state[0]),
        "desired_motion_at_end": named(desired.state[-1] - desired.state[0]),
        "pose_error_desired_max": float(np.max(np.abs(desired.pose - u))),
        "window_s": float(t[-1] - t[0]),
        "min_floor_gap_m": float(min(desired.floor_gap.min(), neutral.floor_gap.min())),
    }


def plot_transient(desired: TransientRun, neutral: TransientRun, path: Path) -> Path:
    """Fig. 6.13 (the reduced state of both runs) beside Fig. 6.14 (command and pose)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11.0, 3.2))
    labels = {"desired": "start at the desired pose", "neutral": "start at the neutral pose"}
    for run, style in ((desired, "-"), (neutral, "--")):
        axes[0].plot(run.time, 1e3 * run.state[:, 0], style, color="tab:blue", lw=1.0, label=f"roller x, {run.start}")
        axes[0].plot(
            run.time, 1e3 * run.state[:, 1], style, color="tab:red", lw=1.0, label=f"CoM − roller, {run.start}"
        )
        axes[1].plot(run.time, run.state[:, 2], style, color="tab:blue", lw=1.0, label=f"roller ẋ, {run.start}")
        axes[1].plot(run.time, run.state[:, 3], style, color="tab:red", lw=1.0, label=f"CoM − roller ẋ, {run.start}")
        axes[2].plot(run.time, run.pose, style, color="tab:green", lw=1.0, label=f"pose, {labels[run.start]}")
    axes[2].axhline(neutral.command, color="k", lw=0.8, ls=":", label="command")
    axes[0].set_ylabel("[mm]")
    axes[1].set_ylabel("[m/s]")
    axes[2].set_ylabel("pose along the action")
    axes[0].set_title("reduced state (Fig. 6.13)", fontsize=9)
    axes[1].set_title("reduced-state rates", fontsize=9)
    axes[2].set_title("command and pose (Fig. 6.14)", fontsize=9)
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    return save_figure(fig, path)


def transient_results(
    out_dir: Path, command: float = 0.05, duration_s: float = 0.9, plant: str = "ideal"
) -> tuple[dict[str, Any], str]:
    """Both runs, their metrics, the figure ``action_transient.png`` and a table."""
    runs = run_transient(command, duration_s, plant)
    metrics = transient_metrics(runs["desired"], runs["neutral"])
    plot_transient(runs["desired"], runs["neutral"], out_dir / "action_transient.png")
    results = {
        "plant": plant,
        "command": command,
        "duration_s": duration_s,
        "metrics": metrics,
        "fallbacks": {s: r.fallbacks for s, r in runs.items()},
        "runs": {s: r.to_dict() for s, r in runs.items()},
    }
    lag = metrics["pose_lag_s"]
    d_lag, d_end = metrics["difference_at_pose_lag"], metrics["difference_at_end"]
    m_lag, m_end = metrics["desired_motion_at_pose_lag"], metrics["desired_motion_at_end"]
    lines = [
        f"command {command:g} along board_tilt, {plant} plant, {metrics['window_s']:.3f} s "
        f"(asked {duration_s:g} s; lowest plank corner {1e3 * metrics['min_floor_gap_m']:.1f} mm above the floor)",
        "initial reduced-state difference: "
        + ", ".join(f"{k} {v:.2e}" for k, v in metrics["initial_difference"].items()),
        f"neutral start: pose reaches 90 % of the command after {lag if lag is None else f'{lag:.3f}'} s",
    ]
    for label, d, m in (("at the pose lag", d_lag, m_lag), ("at the end", d_end, m_end)):
        lines.append(
            f"{label}: roller x {1e3 * d['roller.x']:+.1f} mm (desired run moved {1e3 * m['roller.x']:+.1f}), "
            f"CoM − roller {1e3 * d['com_rel_roller.x']:+.1f} mm ({1e3 * m['com_rel_roller.x']:+.1f}), "
            f"roller ẋ {d['roller.x_rate']:+.3f} m/s ({m['roller.x_rate']:+.3f})  [neutral − desired]"
        )
    return results, "\n".join(lines)


@experiment(
    "action-transient",
    "§6.4, Figs. 6.13-6.14",
    "same reduced state and constant command, desired vs neutral initial pose: the reduced states diverge",
)
def action_transient(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    """The action transient (module docstring)."""
    return transient_results(out_dir, duration_s=0.4 if quick else 0.9)


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring)."""
    parser = argparse.ArgumentParser(description="§6.4 action transient with chosen settings")
    parser.add_argument("--command", type=float, default=0.05, help="constant board_tilt command")
    parser.add_argument("--duration", type=float, default=0.9, help="window [s]")
    parser.add_argument("--plant", choices=("ideal", "contact"), default="ideal")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if not 0.0 < abs(args.command) <= 0.2:
        parser.error(f"--command must be nonzero and in [-0.2, 0.2], got {args.command!r}")
    if not 0.0 < args.duration <= 5.0:
        parser.error(f"--duration must be in (0, 5] s, got {args.duration!r}")
    args.out.mkdir(parents=True, exist_ok=True)
    results, table = transient_results(args.out, args.command, args.duration, args.plant)
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
