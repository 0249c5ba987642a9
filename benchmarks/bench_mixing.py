"""Speed of the Policy Mixing solve per control tick on the 34-joint model, both
solve modes, against a TSID-style whole-body QP on the same model.

Timed per tick, at seeded states near the seesaw stance (plank on its stop) and the
``stand`` stance:

``mixing.qr``     build the problem (dynamics rows, sub-policy rows) and solve it by
                  weighted least squares / QR (§4.3.3) -- x = [q̈, λ, τ], 87 unknowns;
``mixing.qr_elim`` the same with τ eliminated through the actuated dynamics rows
                  (53 unknowns in the QR);
``mixing.qp``     the same with the dynamics as equalities and the CoP, friction and
                  torque-limit inequalities, DAQP;
``tsid_style``    the formulation of TSID's ``InverseDynamicsFormulationAccForce``
                  (x = [q̈, λ], the dynamics' unactuated rows and the contact
                  constraints as equalities, CoM and posture tasks as weighted costs,
                  contact wrench cones as inequalities, τ recovered from the actuated
                  rows), solved by DAQP.  TSID itself (C++, needs a source build against
                  pinocchio 3 / ``pin==4.0.0``) was not built in this environment --
                  see docs/policy_mixing.md -- so this documented equivalent stands in
                  for "TSID's whole-body QP step": same problem class and size, same
                  solver class (TSID's default, eiquadprog, is also a dense active-set
                  method).
``state``         the shared per-tick ``DynamicsState`` (not part of either solve).

Warm-up, then ``--ticks`` timed calls each; median and p99 in µs.  Run
``.venv/bin/python benchmarks/bench_mixing.py`` (writes
``benchmarks/results/mixing.json``).
"""

from __future__ import annotations

import os

# single-threaded BLAS: the matrices are small (< 200 x 100) and on a shared machine
# OpenBLAS threads only add contention (dgeqrf on 179 x 88 measured 2.5-5 ms threaded
# with other jobs running, 0.24 ms single-threaded).  Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import time
from collections.abc import Callable
from ctypes import c_int
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.policies.mixing import MixingController, MixingOptions, QPSolver, solve_qr
from ipcontrol.policies.mixing.problem import Layout, foot_inequalities
from ipcontrol.world import World

RESULTS = Path(__file__).resolve().parent / "results" / "mixing.json"


def _states(world: World, n: int, board: float, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    base = world.stance_qpos_at(board) if board else world.stance_qpos()
    out = []
    for _ in range(n):
        q = base.copy()
        q[world.actuated_qpos] += 0.01 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.05 * rng.standard_normal(world.nu)
        out.append((q, v))
    return out


def tsid_style_step(ctrl: MixingController, dyn: Any, com_acc_des: np.ndarray, qacc_posture: np.ndarray) -> np.ndarray:
    """One TSID-style step (see the module docstring); returns τ."""
    import daqp

    nv, nc, _nu = dyn.nv, dyn.nc, dyn.nu
    n = nv + nc
    un = np.setdiff1d(np.arange(nv), ctrl.act_dofs)
    M, h, Jc = dyn.mass_matrix, dyn.bias - dyn.passive, dyn.jc
    # equalities: unactuated dynamics rows and the contact constraints
    Aeq = np.zeros((len(un) + nc, n))
    Aeq[: len(un), :nv] = M[un]
    Aeq[: len(un), nv:] = -Jc.T[un]
    Aeq[len(un) :, :nv] = Jc
    beq = np.concatenate([-h[un], -dyn.jdot_v])
    # costs: CoM task (w=1e2) and posture task (w=1) on q̈, small regularization
    Jcom = dyn.com_jacobian
    H = 1e4 * Jcom.T @ Jcom
    g = -1e4 * Jcom.T @ (com_acc_des - dyn.com_jdot_v)
    H[:nv, :nv] += 0.0
    Hf = np.zeros((n, n))
    Hf[:nv, :nv] = H
    Hf[ctrl.act_dofs, ctrl.act_dofs] += 1.0
    gf = np.zeros(n)
    gf[:nv] = g
    gf[ctrl.act_dofs] -= qacc_posture
    Hf += 1e-6 * np.eye(n)
    L = Layout(nv, nc, 0)
    G, hh = foot_inequalities(L, ctrl.foot_cols, dict(dyn.sole_mat), ctrl.world.sole_half_size)
    C = np.vstack([Aeq, G[:, :n]])
    upper = np.concatenate([beq, hh])
    lower = np.concatenate([beq, np.full(len(hh), -1e30)])
    sense = np.concatenate([np.full(len(beq), 5), np.zeros(len(hh))]).astype(c_int)
    x, _, _flag, _ = daqp.solve(Hf, gf, C, upper, lower, sense)
    qacc, lam = x[:nv], x[nv:]
    tau_gen = M @ qacc + h - Jc.T @ lam
    return tau_gen[ctrl.act_dofs]  # type: ignore[no-any-return]


def _time(fn: Callable[[int], Any], n: int, warmup: int) -> dict[str, float]:
    for i in range(warmup):
        fn(i)
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        ts[i] = (time.perf_counter_ns() - t0) * 1e-3
    return {"median_us": float(np.median(ts)), "p99_us": float(np.percentile(ts, 99)), "mean_us": float(ts.mean())}


def bench(task: str, ticks: int, warmup: int) -> dict[str, Any]:
    world = World.load(task, "ideal")
    board = -0.1745 if task == "seesaw" else 0.0
    states = _states(world, 64, board)
    out: dict[str, Any] = {"task": task, "nv": world.nv, "nu": world.nu}
    for mode in ("qr", "qr_elim", "qp"):
        ctrl = MixingController(world, MixingOptions(solve_mode="qp" if mode == "qp" else "qr"))
        q0, v0 = states[0]
        ctrl._switch(EstimatedState(0.0, q0, v0, None), ctrl.dynamics.state(q0, v0), board)
        dyns = [ctrl.dynamics.state(q, v) for q, v in states]
        ests = [EstimatedState(1.0, q, v, None) for q, v in states]
        qp = QPSolver()

        def step(
            i: int,
            ctrl: MixingController = ctrl,
            dyns: list = dyns,
            ests: list = ests,
            mode: str = mode,
            qp: QPSolver = qp,
        ) -> np.ndarray:
            k = i % len(dyns)
            d = dyns[k]
            problem = ctrl.build_problem(d, ests[k], d.com[:2], d.com_vel[:2], board)
            sol = qp.solve(problem) if mode == "qp" else solve_qr(problem, eliminate_torques=mode == "qr")
            return sol.tau

        out[f"mixing.{mode}"] = _time(step, ticks, warmup)
        out[f"mixing.{mode}"]["unknowns"] = ctrl.layout.n - (ctrl.layout.nu if mode == "qr_elim" else 0)
    ctrl = MixingController(world)
    dyns = [ctrl.dynamics.state(q, v) for q, v in states]
    for d in dyns:
        _ = d.com_jdot_v  # lazy, computed once per state (as a tick would)
    rng = np.random.default_rng(1)
    post = [0.5 * rng.standard_normal(world.nu) for _ in dyns]
    out["tsid_style"] = _time(
        lambda i: tsid_style_step(ctrl, dyns[i % len(dyns)], np.array([0.1, 0.0, 0.0]), post[i % len(post)]),
        ticks,
        warmup,
    )
    out["tsid_style"]["unknowns"] = world.nv + dyns[0].nc
    out["state"] = _time(lambda i: ctrl.dynamics.state(*states[i % len(states)]), ticks, warmup)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    results = {
        "machine": machine_info(),
        "ticks": args.ticks,
        "tasks": [bench(t, args.ticks, args.warmup) for t in ("seesaw", "stand")],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    for t in results["tasks"]:
        print(t["task"], {k: (round(v["median_us"]), round(v["p99_us"])) for k, v in t.items() if isinstance(v, dict)})


if __name__ == "__main__":
    main()
