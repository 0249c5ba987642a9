"""The base pose policy's whole control tick on the 34-joint model (issue 4's speed goal:
≤ 100 µs median on one core).

One tick = :meth:`BasePosePolicy.compute`: the dynamics state of the controller's model
(``DynamicsModel.state``), the pose command and inflation, the modal PD, the
minimum-variance gravity QP (daqp) and the output QP (daqp; skipped when the
unconstrained torques are feasible).  States: the stance perturbed by a slow random
walk of the joint angles (±0.02 rad scale) and random joint rates, so the tick sees
fresh inputs and the output QP is active on part of them.  Besides the whole tick, its
parts are timed separately on the same states.

Run: ``.venv/bin/python benchmarks/bench_base_policy.py`` (writes
``benchmarks/results/base_policy.json``; about a minute).  Single-threaded BLAS;
warm-up before timing; median and p99 per configuration.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy, constraint_force_map, cop_constraints
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

RESULTS = Path(__file__).resolve().parent / "results" / "base_policy.json"
CASES = (("stand", False), ("bongo", True), ("bongo", False))


def _stats(ns: list[int]) -> dict[str, float]:
    t = np.asarray(ns, dtype=float) * 1e-3
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "n": len(ns)}


def _states(world: World, n: int, seed: int) -> list[EstimatedState]:
    rng = np.random.default_rng(seed)
    q0 = world.stance_qpos()
    dq = np.zeros(world.nu)
    out = []
    for k in range(n):
        dq = 0.99 * dq + 0.002 * rng.standard_normal(world.nu)
        q = q0.copy()
        q[world.actuated_qpos] += dq
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.05 * rng.standard_normal(world.nu)
        out.append(EstimatedState(k * 1e-3, q, v, None))
    return out


def bench(task: str, locked: bool, n: int, warmup: int, options: dict[str, Any]) -> dict[str, Any]:
    world = World(world_xml(task, "ideal", PhysicsOptions(board_locked=locked)))
    extra = {"action_basis": "board_tilt", "command": [0.01]} if task == "bongo" else {}
    policy = BasePosePolicy(world, BasePolicyOptions.from_dict({**extra, **options}))
    states = _states(world, n + warmup, seed=7)
    for s in states[:warmup]:
        policy.compute(s)
    tick, status = [], []
    for s in states[warmup:]:
        t0 = time.perf_counter_ns()
        tau = policy.compute(s)
        tick.append(time.perf_counter_ns() - t0)
        status.append(policy.internals()["qp_status"])
        if not np.all(np.isfinite(tau)):
            raise RuntimeError("non-finite torques")
    parts: dict[str, list[int]] = {"dynamics_state": [], "gravity_qp": [], "cop_rows": [], "output_qp": []}
    for s in states[warmup:]:
        t0 = time.perf_counter_ns()
        st = policy.dynamics.state(s.qpos, s.qvel, s.time)
        t1 = time.perf_counter_ns()
        tau_g = policy.gravity(st)
        t2 = time.perf_counter_ns()
        fmap = constraint_force_map(st)
        cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0, fmap)
        t3 = time.perf_counter_ns()
        if policy.qp is not None:
            err = s.qpos[world.actuated_qpos] - policy.q_ref[world.actuated_qpos]
            policy.qp.solve(-policy.gains.kp @ err + tau_g, cons)
        t4 = time.perf_counter_ns()
        for key, a, b in (
            ("dynamics_state", t0, t1),
            ("gravity_qp", t1, t2),
            ("cop_rows", t2, t3),
            ("output_qp", t3, t4),
        ):
            parts[key].append(b - a)
    st_arr = np.asarray(status)
    return {
        "task": task,
        "board_locked": locked,
        "options": options,
        "tick": _stats(tick),
        "qp_active_fraction": float(np.mean(st_arr == 1.0)),
        "fallback_fraction": float(np.mean(st_arr == 2.0)),
        "parts": {k: _stats(v) for k, v in parts.items()},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    rows = [bench(task, locked, args.ticks, args.warmup, {}) for task, locked in CASES]
    rows.append(bench("stand", False, args.ticks, args.warmup, {"output_qp": False, "gravity_support": False}))
    doc = {"goal_median_us": 100.0, "machine": machine_info(), "results": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1))
    for r in rows:
        t = r["tick"]
        parts = ", ".join(f"{k} {v['median_us']:.0f}" for k, v in r["parts"].items())
        print(
            f"{r['task']:5s} locked={r['board_locked']!s:5s} {r['options']}: tick median {t['median_us']:.0f} µs, "
            f"p99 {t['p99_us']:.0f} µs (QP active {100 * r['qp_active_fraction']:.0f} %); parts [µs]: {parts}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
