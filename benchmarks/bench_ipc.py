"""Benchmarks of the IPC bongo-board controller (``rhc``, issue 5).

Replayed per tick, on the sensor readings of a 3 s trial (rebuilt from its trace, so
the estimator sees exactly what it saw in the trial):

- ``estimator``: the kinematic estimator (sensors → q, v, and the tick's shared
  kinematics);
- ``task_features``: the task policy's features from the shared kinematics
  (``TaskPolicy.features``);
- ``rhc_solve``: the receding-horizon solve, warm-started, on the trial's features;
- ``damper``: the roller-rate damper between them (the default third level);
- ``base_policy``: the base pose policy;

and, from the trial itself:

- ``controller_tick``: the whole controller per tick (estimation + task + base),
  from the trial's own per-tick timer;
- ``realtime_factor``: simulated / wall time of a whole 10 s trial (simulation,
  sensors, controller, failure checks, logging);
- ``rebuild_s``: the task model rebuilt after a base-policy gain change: one
  warm-up, then ``--rebuilds`` changes, median and p99 of the wall time of
  ``set_gain_scale`` -- with the rollouts in (at least) two forked worker processes
  and serially (``IPCONTROL_WORKERS=1``), same machine, same run (the library's
  default picks one worker per idle CPU).

Each timed loop is preceded by a warm-up.  BLAS is pinned to one thread.  Run
``.venv/bin/python benchmarks/bench_ipc.py``; writes ``benchmarks/results/ipc.json``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from ipcontrol.estimation.kinematic import EstimatedState, KinematicEstimator  # noqa: E402
from ipcontrol.experiments import run_trial  # noqa: E402
from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.sim import TrialConfig  # noqa: E402
from ipcontrol.sim.sensors import Measurement  # noqa: E402
from ipcontrol.sim.trace import Trace  # noqa: E402
from ipcontrol.systems.parallel import WORKERS_ENV, available_workers  # noqa: E402
from ipcontrol.tasks.bongo import BongoController  # noqa: E402
from ipcontrol.world import World  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ipc.json"
WARMUP_TICKS = 200
GAIN_CHANGES = ((2.0, 1.0), (1.0, 2.0), (0.5, 1.0), (1.0, 0.5), (1.5, 0.75), (0.75, 1.5), (1.25, 1.25))
"""Gain scales (stiffness, damping) of the timed rebuilds: all different, none the
warm-up's or the default's, so every change is a cache miss (checked)."""


def _stats(us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "n": int(us.size)}


def measurements(trace: Trace, world: World) -> list[Measurement]:
    """The sensor readings of every tick of a trial, from its trace's ``sensor.*`` columns."""
    joints = world.actuated_joints

    def cols(names: list[str]) -> np.ndarray:
        return np.column_stack([trace[n] for n in names])

    jp = cols([f"sensor.joint_pos.{j}" for j in joints])
    jv = cols([f"sensor.joint_vel.{j}" for j in joints])
    jt = cols([f"sensor.joint_torque.{j}" for j in joints])
    ff = cols([f"sensor.foot_force.{s}.{a}" for s in ("left", "right") for a in "xyz"])
    fm = cols([f"sensor.foot_moment.{s}.{a}" for s in ("left", "right") for a in "xyz"])
    iq = cols([f"sensor.imu_quat.{a}" for a in "wxyz"])
    ig = cols([f"sensor.imu_gyro.{a}" for a in "xyz"])
    ia = cols([f"sensor.imu_accel.{a}" for a in "xyz"])
    bq = cols([f"sensor.board_quat.{a}" for a in "wxyz"])
    bg = cols([f"sensor.board_gyro.{a}" for a in "xyz"])
    pz, pc = trace["sensor.plate_force_z"], cols(["sensor.plate_cop.x", "sensor.plate_cop.y"])
    return [
        Measurement(
            float(t),
            jp[k],
            jv[k],
            jt[k],
            ff[k].reshape(2, 3),
            fm[k].reshape(2, 3),
            iq[k],
            ig[k],
            ia[k],
            bq[k],
            bg[k],
            float(pz[k]),
            pc[k],
        )
        for k, t in enumerate(trace["time"])
    ]


def replay(trace: Trace) -> dict[str, Any]:
    """Per-tick timings of the controller's parts on the trial's sensor readings."""
    world = World.load("bongo", "ideal")
    ctrl = BongoController(world)
    task, base = ctrl.task, ctrl.cascade.base
    damper = ctrl.cascade.policies[1] if len(ctrl.cascade.policies) == 3 else None
    est = KinematicEstimator(world)
    meas = measurements(trace, world)
    state = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    feats = [f"ctrl.x.{f}" for f in task.model.features]
    X = np.column_stack([trace[f] for f in feats])
    for x in X[:WARMUP_TICKS]:
        task.solver.solve(x, elapsed=0.001)
    task.solver.reset()
    solve = np.array([task.solver.solve(x, elapsed=0.001).solve_us for x in X])
    est_us, feat_us, damp_us, base_us = [], [], [], []
    for k, m in enumerate(meas):
        t0 = time.perf_counter_ns()
        est.estimate(m, state)
        t1 = time.perf_counter_ns()
        task.features(state)
        t2 = time.perf_counter_ns()
        if damper is not None:
            damper.set_command(np.zeros(1))
            base.set_command(damper.compute(state))
        t3 = time.perf_counter_ns()
        base.compute(state)
        t4 = time.perf_counter_ns()
        if k >= WARMUP_TICKS:
            est_us.append((t1 - t0) * 1e-3)
            feat_us.append((t2 - t1) * 1e-3)
            damp_us.append((t3 - t2) * 1e-3)
            base_us.append((t4 - t3) * 1e-3)
    return {
        "model": {"features": list(task.model.features), "horizon": task.options.rhc.horizon},
        "estimator": _stats(np.array(est_us)),
        "task_features": _stats(np.array(feat_us)),
        "rhc_solve": _stats(solve),
        **({"damper": _stats(np.array(damp_us))} if damper is not None else {}),
        "base_policy": _stats(np.array(base_us)),
    }


def rebuilds(n: int, workers: int) -> dict[str, Any]:
    """Wall time of ``set_gain_scale`` (task model rebuilt) with ``workers`` rollout workers."""
    old = os.environ.get(WORKERS_ENV)
    os.environ[WORKERS_ENV] = str(workers)
    try:
        ctrl = BongoController(World.load("bongo", "ideal"))
        ctrl.set_gain_scale(1.5, 1.5)  # warm-up (pool start, caches)
        runs = []
        if n > len(GAIN_CHANGES):
            raise ValueError(f"at most {len(GAIN_CHANGES)} rebuilds (distinct gain changes)")
        for kp, kd in GAIN_CHANGES[:n]:
            w0 = time.perf_counter()
            events = ctrl.set_gain_scale(kp, kd)
            wall = time.perf_counter() - w0
            built = [e.build_s for e in events if e.event == "build"]
            if len(built) != 1:
                raise RuntimeError(f"gain change {kp}, {kd}: expected one model build, got {events}")
            runs.append({"kp": kp, "kd": kd, "wall_s": wall, "model_build_s": built[0]})
    finally:
        if old is None:
            os.environ.pop(WORKERS_ENV, None)
        else:
            os.environ[WORKERS_ENV] = old
    walls = np.array([r["wall_s"] for r in runs])
    return {
        "workers": workers,
        "median_s": float(np.median(walls)),
        "p99_s": float(np.percentile(walls, 99)),
        "n": len(runs),
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds of the real-time-factor trial")
    parser.add_argument("--rebuilds", type=int, default=6, help="gain changes timed per worker setting (<= 7)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    cfg = TrialConfig(task="bongo", controller="rhc", duration_s=3.0, seed=0)
    run_trial(cfg.replace(duration_s=0.3))  # warm-up
    trial = run_trial(cfg)
    parts = replay(trial.trace)
    rt = run_trial(cfg.replace(duration_s=args.duration))
    par = rebuilds(args.rebuilds, max(2, available_workers()))
    ser = rebuilds(args.rebuilds, 1)
    out: dict[str, Any] = {
        "machine": machine_info(),
        "load_average": list(os.getloadavg()),
        **parts,
        "controller_tick": {
            "median_us": trial.summary["control_tick_us_median"],
            "p99_us": trial.summary["control_tick_us_p99"],
        },
        "realtime_factor": {
            "value": rt.summary["realtime_factor"],
            "simulated_s": rt.summary["simulated_s"],
            "balanced": rt.summary["balanced"],
            "control_tick_us_median": rt.summary["control_tick_us_median"],
        },
        "rebuild": {"parallel": par, "serial": ser},
        "goals": {
            "rhc_solve_median_us": 200,
            "controller_tick_median_us": 300,
            "realtime_factor": 3,
            "rebuild_s": 0.25,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    short = {k: v for k, v in out.items() if k not in ("machine", "rebuild")}
    short["rebuild"] = {k: {"median_s": v["median_s"], "p99_s": v["p99_s"]} for k, v in out["rebuild"].items()}
    print(json.dumps(short, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
