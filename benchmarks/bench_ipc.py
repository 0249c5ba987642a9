"""Benchmarks of the IPC bongo-board controller (``rhc``, issue 5).

- ``rhc_solve``: the receding-horizon solve per tick, warm-started, on the features the
  controller saw during a 3 s trial (replayed through a fresh controller);
- ``task_features``: evaluating and filtering the features per tick;
- ``base_policy``: the base pose policy per tick;
- ``controller_tick``: the whole controller per tick (estimation + task + base), from
  the trial's own per-tick timer;
- ``realtime_factor``: simulated / wall time of a whole 10 s trial (simulation,
  controller, failure checks, logging);
- ``rebuild_s``: the task model rebuilt after a base-policy gain change (3 changes).

Each timed loop is preceded by a warm-up.  Run
``.venv/bin/python benchmarks/bench_ipc.py``; writes ``benchmarks/results/ipc.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.cascade.bongo import BongoRHCController
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.sim import TrialConfig, run_trial
from ipcontrol.world import World

RESULTS = Path(__file__).parent / "results" / "ipc.json"


def _stats(us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "n": int(us.size)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds of the real-time-factor trial")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    cfg = TrialConfig(task="bongo", controller="rhc", duration_s=3.0, seed=0)
    run_trial(cfg.replace(duration_s=0.3))  # warm-up
    trial = run_trial(cfg)
    tr = trial.trace
    nq, nv = len([c for c in tr.names if c.startswith("qpos.")]), None
    del nv

    world = World.load("bongo", "ideal")
    ctrl = BongoRHCController(world)
    task, base = ctrl.cascade.policies[1], ctrl.cascade.policies[0]
    feats = [f"ctrl.x.{f}" for f in task.model.features]
    X = np.column_stack([tr[f] for f in feats])
    for x in X[:200]:  # warm-up
        task.solver.solve(x, elapsed=0.001)
    task.solver.reset()
    solve = np.array([task.solver.solve(x, elapsed=0.001).solve_us for x in X])

    Q = np.column_stack([tr[f"qpos.{i}"] for i in range(nq)])
    states = [EstimatedState(float(t), q, np.zeros(world.nv), None) for t, q in zip(tr["time"], Q, strict=True)]
    feat_us, base_us = [], []
    for k, st in enumerate(states):
        t0 = time.perf_counter_ns()
        task.features(st)
        t1 = time.perf_counter_ns()
        base.compute(st)
        t2 = time.perf_counter_ns()
        if k >= 200:
            feat_us.append((t1 - t0) * 1e-3)
            base_us.append((t2 - t1) * 1e-3)

    rebuild = []
    for kp, kd in ((2.0, 1.0), (1.0, 2.0), (0.5, 0.5)):
        w0 = time.perf_counter()
        events = ctrl.set_gain_scale(kp, kd)
        rebuild.append(
            {
                "kp": kp,
                "kd": kd,
                "wall_s": time.perf_counter() - w0,
                "events": [(e.level, e.event, e.build_s) for e in events],
            }
        )

    rt = run_trial(cfg.replace(duration_s=args.duration))
    out: dict[str, Any] = {
        "machine": machine_info(),
        "model": {"features": list(task.model.features), "horizon": task.options.horizon},
        "rhc_solve": _stats(solve),
        "task_features": _stats(np.array(feat_us)),
        "base_policy": _stats(np.array(base_us)),
        "controller_tick": {
            "median_us": trial.summary["control_tick_us_median"],
            "p99_us": trial.summary["control_tick_us_p99"],
        },
        "realtime_factor": {
            "value": rt.summary["realtime_factor"],
            "simulated_s": rt.summary["simulated_s"],
            "balanced": rt.summary["balanced"],
        },
        "rebuild_s": rebuild,
        "goals": {"rhc_solve_median_us": 200, "controller_tick_median_us": 300, "realtime_factor": 3, "rebuild_s": 1.0},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "machine"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
