"""Receding-horizon solve per call (thesis §4.10, §6.2.1: "less than 1 millisecond given a
good initial guess").  Goal: ≤ 200 µs median with warm start.

Model: the fixed-body reduced bongo-board model (4 states: roller.x, com_rel_roller.x and
their rates; action command.0, the base policy's board_tilt command; 0.2 s nodes; from
``ipcontrol model bongo --policy base --json``, the
matrices of tests/test_rhc.py).  The 2-action cases add a synthetic second action column
(the first column rotated in the position/rate planes) — the thesis's second action is not
built here.  Closed loop: the plant is the node model itself plus seeded process noise
(σ = 2 mm, 5 mm/s per node) so the bounds (|u| ≤ 0.1, |x − x*| ≤ 0.1 m on the positions)
are active on part of the calls.  Cases: horizon 10 and 17; 1 and 2 actions; warm (shifted
active set) and cold (reset before every call); with and without state bounds; and the SQP
path (a callable model, 3 iterations at most) to show the per-iteration cost of
re-condensing; and, as the reference, the warm-started linear cases with daqp on every
call (``interior=False``: without the interior fast path, which skips daqp when no bound
is active; ``calls_without_daqp`` counts the calls that took it).

Run: ``.venv/bin/python benchmarks/bench_rhc.py`` (writes ``benchmarks/results/rhc.json``;
about half a minute).  Single-threaded BLAS.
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
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions

A = np.array(
    [
        [0.6799425074631686, -0.16207482398837336, 0.17326155408932947, -0.009400266189206325],
        [0.2574698143594407, 1.2900118998936494, 0.022830273634845886, 0.21778971427190774],
        [-3.0060046895645343, -1.5831965779480948, 0.6526296955000466, -0.1442614492580301],
        [2.4631624790699944, 2.9486607987021762, 0.28787457889584944, 1.274171664347776],
    ]
)
B1 = np.array([[0.057224214479945336], [-0.04954248534855786], [0.7512171737513654], [-0.6116231467892452]])
B2 = np.hstack([B1, np.array([[0.043], [0.057], [0.60], [0.75]])])


def run_case(
    horizon: int, m: int, warm: bool, bounded: bool, sqp: bool, calls: int, warmup: int, interior: bool = True
) -> dict[str, Any]:
    B = B1 if m == 1 else B2
    model = NodeModel(A, B, np.zeros(4), np.zeros(4))
    opts = RHCOptions(
        horizon=horizon,
        state_weight=(100.0, 100.0, 1.0, 1.0),
        action_bound=0.1,
        state_bound=(0.1, 0.1, np.inf, np.inf) if bounded else None,
        max_iterations=3,
    )
    ctrl = RecedingHorizonController((lambda x, u: model) if sqp else model, opts, np.zeros(4), n_state=4, n_action=m)
    ctrl.interior = interior
    rng = np.random.default_rng(0)
    noise = np.array([0.002, 0.002, 0.005, 0.005])
    x = np.zeros(4)
    times, statuses, iters, n_sat = [], {}, [], 0
    for i in range(warmup + calls):
        if i == warmup:
            skipped0 = ctrl.interior_solves
        if not warm:
            ctrl.reset()
        t0 = time.perf_counter()
        s = ctrl.solve(x)
        dt = (time.perf_counter() - t0) * 1e6
        if i >= warmup:
            times.append(dt)
            statuses[s.status] = statuses.get(s.status, 0) + 1
            iters.append(s.iterations)
            n_sat += int(np.any(np.isclose(np.abs(s.U), 0.1)))
        x = model.predict(x, s.u0) + noise * rng.standard_normal(4)
        if np.max(np.abs(x[:2])) > 0.05:  # restart a loop pushed out of its recoverable region
            x = np.zeros(4)
    t = np.array(times)
    return {
        "horizon": horizon,
        "actions": m,
        "warm_start": warm,
        "state_bounds": bounded,
        "model": "callable (SQP)" if sqp else "single linear",
        "calls": calls,
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "mean_iterations": float(np.mean(iters)),
        "calls_with_saturated_plan": n_sat,
        "statuses": statuses,
        "interior_path": interior,
        "calls_without_daqp": ctrl.interior_solves - skipped0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "rhc.json")
    args = ap.parse_args()
    results = []
    for horizon in (10, 17):
        for m in (1, 2):
            for bounded in (False, True):
                for warm in (True, False):
                    results.append(run_case(horizon, m, warm, bounded, False, args.calls, args.warmup))
                # the reference: daqp on every call (no interior fast path)
                results.append(run_case(horizon, m, True, bounded, False, args.calls, args.warmup, interior=False))
        results.append(run_case(horizon, 1, True, True, True, args.calls // 4, args.warmup // 4))
    for r in results:
        print(
            f"N={r['horizon']:2d} m={r['actions']} bounds={r['state_bounds']!s:5} warm={r['warm_start']!s:5} "
            f"{r['model']:15} {'interior' if r['interior_path'] else 'daqp only':9} "
            f"median {r['median_us']:7.1f} µs  p99 {r['p99_us']:7.1f} µs  "
            f"it {r['mean_iterations']:.2f}  sat {r['calls_with_saturated_plan']}  "
            f"no daqp {r['calls_without_daqp']}  {r['statuses']}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": machine_info(), "goal_median_us": 200.0, "results": results}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
