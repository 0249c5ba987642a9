"""Which dense QP solver the base policy's output QP uses (thesis §4.9).

The problem of every control tick: ``min ½ (τ − τ_d)ᵀ H (τ − τ_d)`` over the 34 joint
torques, subject to the 10 CoP / normal-force rows of the two feet and the 34 torque
bounds, with ``H`` the acceleration metric of :func:`acceleration_metric`.  Instances
come from a sequence of states and desired torques that drift slowly from tick to
tick (a random walk of the joint error driving the modal PD), as in closed loop, so a
warm start has something to reuse.  Only instances where the unconstrained torques
violate a row are timed (the policy skips the QP otherwise).

Solvers: daqp (dual active set; warm start from the last active set; cold) and
proxsuite dense (eps 1e-9; warm from the last primal/dual; cold).  Reported per solver:
median and p99 solve time [µs], the largest difference from daqp-cold's solution and
the number of failures.

Run: ``.venv/bin/python benchmarks/bench_qp_solvers.py`` (writes
``benchmarks/results/qp_solvers.json``; about half a minute).  Single-threaded BLAS.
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

from ipcontrol.experiments.machine import machine_info
from ipcontrol.policies.base_pose import (
    BasePolicyOptions,
    BasePosePolicy,
    OutputQP,
    constraint_force_map,
    cop_constraints,
)
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

RESULTS = Path(__file__).resolve().parent / "results" / "qp_solvers.json"
SOLVERS = (("daqp", True), ("daqp", False), ("proxsuite", True), ("proxsuite", False))


def instances(task: str, locked: bool, n: int, seed: int) -> tuple[list[Any], BasePosePolicy]:
    world = World(world_xml(task, "ideal", PhysicsOptions(board_locked=locked)))
    policy = BasePosePolicy(world, BasePolicyOptions())
    rng = np.random.default_rng(seed)
    err = np.zeros(world.nu)
    out = []
    q0 = world.stance_qpos()
    for _ in range(n):
        err = 0.98 * err + 0.004 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.05 * rng.standard_normal(world.nu)
        st = policy.dynamics.state(q0, v)
        tau_d = -policy.gains.kp @ err - policy.gains.kd @ v[world.actuated_dofs] + policy.gravity(st)
        cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0, constraint_force_map(st))
        if np.any(cons.G @ tau_d > cons.h) or np.any(np.abs(tau_d) > world.torque_limits):
            out.append((tau_d, cons))
    return out, policy


def bench(task: str, locked: bool, n: int, seed: int) -> dict[str, Any]:
    probs, policy = instances(task, locked, n, seed)
    limits = policy.world.torque_limits
    H = policy.qp._H if policy.qp is not None else None
    reference = [OutputQP(limits, "daqp", warm_start=False, hessian=H).solve(td, c).tau for td, c in probs]
    result: dict[str, Any] = {"task": task, "board_locked": locked, "active_instances": len(probs)}
    for solver, warm in SOLVERS:
        qp = OutputQP(limits, solver, warm_start=warm, hessian=H)
        for td, c in probs[:20]:  # warm-up
            qp.solve(td, c)
        qp = OutputQP(limits, solver, warm_start=warm, hessian=H)
        times, diffs, fails = [], [], 0
        for (td, c), ref in zip(probs, reference, strict=True):
            t0 = time.perf_counter_ns()
            res = qp.solve(td, c)
            times.append(time.perf_counter_ns() - t0)
            fails += res.status == "fallback"
            diffs.append(float(np.max(np.abs(res.tau - ref))))
        t = np.asarray(times, dtype=float) * 1e-3
        result[f"{solver}{'_warm' if warm else '_cold'}"] = {
            "median_us": float(np.median(t)),
            "p99_us": float(np.percentile(t, 99)),
            "max_abs_diff_from_daqp_cold_nm": float(max(diffs)),
            "failures": int(fails),
        }
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    rows = [bench("stand", False, args.ticks, 1), bench("bongo", True, args.ticks, 2)]
    doc = {"machine": machine_info(), "ticks": args.ticks, "results": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1))
    for r in rows:
        print(f"{r['task']} (board_locked={r['board_locked']}): {r['active_instances']} active instances")
        for solver, warm in SOLVERS:
            s = r[f"{solver}{'_warm' if warm else '_cold'}"]
            print(
                f"  {solver:9s} {'warm' if warm else 'cold'}: median {s['median_us']:7.1f} µs  p99 {s['p99_us']:7.1f} µs  "
                f"max diff {s['max_abs_diff_from_daqp_cold_nm']:.2e} N·m  failures {s['failures']}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
