"""Speed of the Policy Mixing solve per control tick on the 34-joint model, both
solve modes, against a TSID-style whole-body QP on the same model.

Timed per tick, at seeded states near the seesaw stance (plank on its stop) and the
``stand`` stance:

``mixing.qr``          build the problem (dynamics rows, sub-policy rows) and solve the
                       weighted least squares (§4.3.3) by the fast path the controller
                       uses (``solve_qr`` default ``method="kkt"``: τ eliminated, the
                       heavy rows kept through a regularized KKT system, one 74 × 74
                       LU factorization);
``mixing.qr_householder``  the same problem by the thesis's stacked QR (``dgeqrf``),
                       x = [q̈, λ, τ], 87/88 unknowns -- the reference;
``mixing.qr_householder_elim``  the stacked QR with τ substituted (53/54 unknowns);
``mixing.qp``          the dynamics as equalities and the CoP, friction and torque-limit
                       inequalities, DAQP, posed over [q̈, λ] (τ eliminated, the default);
``mixing.qp_full``     the same QP over the full x (88 unknowns);
``tsid_style``         the formulation of TSID's ``InverseDynamicsFormulationAccForce``
                       on our model (x = [q̈, λ], the dynamics' unactuated rows and the
                       contact constraints as equalities, CoM and posture tasks as
                       weighted costs, contact wrench cones as inequalities, τ recovered
                       from the actuated rows), solved by DAQP -- a stand-in kept beside
                       TSID itself (``benchmarks/bench_tsid.py``, run by ``make bench-tsid``);
``solve.*``            the solve alone of each mode, on problems built beforehand;
``state``              the shared per-tick ``DynamicsState`` (not part of any of the above;
                       TSID's step includes its equivalent, ``computeAllTerms``);
``lean_state``         the controller's per-tick dynamics on its fast path
                       (``MixingDynamics``: the lean MuJoCo stages, CoM Jacobian);
``step.qr``, ``step.qp``  **the whole step** as the controller runs it after the settle
                       phase (the controller's default): the tick's
                       dynamics from (q, v), the problem, the solve -- (q, v) → τ, the
                       counterpart of TSID's ``computeProblemData`` + ``solve``;
``step.qp_daqp``       ``step.qp`` with ``qp_method="daqp"`` (DAQP on every tick, the
                       reference; ``step.qp`` is the default ``equality_first``: the
                       equality-constrained optimum, DAQP only when it violates a row);
``step.qp_binding``, ``step.qp_daqp_binding``  the same two with the CoM estimate
                       0.5 m off (the desired CoM far away: on ``stand`` CoP, friction
                       and torque-limit rows bind every tick and ``equality_first``
                       falls back to DAQP, warm-started from the previous tick);
``step_reference.qr``  the same on the reference path (``_use_reference_dynamics``: the full
                       ``DynamicsState``, the NumPy KKT solve instead of the compiled
                       kernel).

With ``--only-step`` only the ``step.*`` entries are timed (also against another
source tree with the same options API, for back-to-back A/B runs: ``--ab OLD_SRC``
alternates this script on ``OLD_SRC`` (``PYTHONPATH``) and on the working tree and writes
``benchmarks/results/mixing_lean_ab.json``, or ``--ab-out``).

Warm-up, then ``--ticks`` timed calls each, the modes interleaved in ``--rounds`` rounds
(a shared machine's load drifts; each round times every mode once); median and p99 in
µs over all rounds.  Run ``.venv/bin/python benchmarks/bench_mixing.py`` (writes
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

import ipcontrol
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.options import apply_overrides
from ipcontrol.policies.mixing import MixingController, MixingOptions, QPSolver, solve_qr
from ipcontrol.policies.mixing.controller import _use_reference_dynamics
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


def _time(fn: Callable[[int], Any], n: int, warmup: int) -> np.ndarray:
    for i in range(warmup):
        fn(i)
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        ts[i] = (time.perf_counter_ns() - t0) * 1e-3
    return ts


def _stats(ts: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(ts)),
        "p90_us": float(np.percentile(ts, 90)),
        "p99_us": float(np.percentile(ts, 99)),
        "mean_us": float(ts.mean()),
    }


MODES: dict[str, tuple[str, dict[str, Any]]] = {
    "qr": ("qr", {}),
    "qr_householder": ("qr", {"method": "householder", "eliminate_torques": False}),
    "qr_householder_elim": ("qr", {"method": "householder", "eliminate_torques": True}),
    "qp": ("qp", {"eliminate_torques": True}),
    "qp_full": ("qp", {"eliminate_torques": False}),
}


def _whole_steps(world: World, states: list, board: float) -> dict[str, Callable[[int], Any]]:
    """``step.*``: (q, v) → τ as the controller's tick computes it after the settle
    phase (dynamics, problem, solve)."""
    import ipcontrol.policies.mixing.fast as fast_module

    steps: dict[str, Callable[[int], Any]] = {}
    # (name, mode, fast path, QP method, CoM estimate offset along x [m])
    variants: list[tuple[str, str, bool, str | None, float]] = [
        ("step.qr", "qr", True, None, 0.0),
        ("step.qp", "qp", True, None, 0.0),
        ("step_reference.qr", "qr", False, None, 0.0),
        ("step.qp_daqp", "qp", True, "daqp", 0.0),
        ("step.qp_binding", "qp", True, None, 0.5),
        ("step.qp_daqp_binding", "qp", True, "daqp", 0.5),
    ]
    for name, mode, fast, qp_method, shift in variants:
        opts: dict[str, Any] = {"solve.mode": mode}
        if qp_method is not None:
            opts["solve.qp_method"] = qp_method
        ctrl = MixingController(world, apply_overrides(MixingOptions(), opts))
        if not fast:
            _use_reference_dynamics(ctrl)
        q0, v0 = states[0]
        ctrl._switch(EstimatedState(0.0, q0, v0, None), ctrl.dynamics.state(q0, v0), board)
        ests = [EstimatedState(1.0, q, v, None) for q, v in states]
        tick = getattr(ctrl, "lean", None) or ctrl.dynamics
        compiled = getattr(fast_module, "USE_COMPILED", False) and fast
        com_offset = np.array([shift, 0.0])

        def step(
            i: int,
            ctrl: MixingController = ctrl,
            tick: Any = tick,
            ests: list = ests,
            compiled: bool = compiled,
            offset: np.ndarray = com_offset,
        ) -> np.ndarray:
            e = ests[i % len(ests)]
            if hasattr(fast_module, "USE_COMPILED"):
                fast_module.USE_COMPILED = compiled
            d = tick.state(e.qpos, e.qvel, e.time)
            # (offset: the CoM estimate 0.5 m off -- the desired CoM is far, CoP rows bind)
            problem = ctrl.build_problem(d, e, d.com[:2] + offset, d.com_vel[:2], board)
            return ctrl._solve(problem).tau  # type: ignore[no-any-return]

        steps[name] = step
    return steps


def bench(task: str, ticks: int, warmup: int, rounds: int = 3, only_step: bool = False) -> dict[str, Any]:
    world = World.load(task, "ideal")
    board = -0.1745 if task == "seesaw" else 0.0
    states = _states(world, 64, board)
    out: dict[str, Any] = {"task": task, "nv": world.nv, "nu": world.nu}
    steps: dict[str, Callable[[int], Any]] = {}
    unknowns: dict[str, int] = {}
    if only_step:
        steps.update(_whole_steps(world, states, board))
        return _run_rounds(out, steps, unknowns, ticks, warmup, rounds)
    for name, (mode, kw) in MODES.items():
        ctrl = MixingController(world, apply_overrides(MixingOptions(), {"solve.mode": mode}))
        q0, v0 = states[0]
        ctrl._switch(EstimatedState(0.0, q0, v0, None), ctrl.dynamics.state(q0, v0), board)
        dyns = [ctrl.dynamics.state(q, v) for q, v in states]
        ests = [EstimatedState(1.0, q, v, None) for q, v in states]
        if mode == "qp":
            qp = QPSolver(eliminate_torques=kw["eliminate_torques"])

            def solve(problem: Any, qp: QPSolver = qp) -> Any:
                return qp.solve(problem)
        else:

            def solve(problem: Any, kw: dict[str, Any] = kw) -> Any:
                return solve_qr(problem, **kw)

        def step(
            i: int,
            ctrl: MixingController = ctrl,
            dyns: list = dyns,
            ests: list = ests,
            solve: Callable[[Any], Any] = solve,
        ) -> np.ndarray:
            k = i % len(dyns)
            d = dyns[k]
            problem = ctrl.build_problem(d, ests[k], d.com[:2], d.com_vel[:2], board)
            return solve(problem).tau  # type: ignore[no-any-return]

        steps[f"mixing.{name}"] = step
        # the solve alone, on problems built beforehand
        problems = [ctrl.build_problem(d, e, d.com[:2], d.com_vel[:2], board) for d, e in zip(dyns, ests, strict=True)]
        steps[f"solve.{name}"] = lambda i, solve=solve, problems=problems: solve(problems[i % len(problems)])
        eliminated = name == "qr" or name.endswith("_elim") or name == "qp"
        unknowns[f"mixing.{name}"] = ctrl.layout.n - (ctrl.layout.nu if eliminated else 0)
    ctrl = MixingController(world)
    dyns = [ctrl.dynamics.state(q, v) for q, v in states]
    for d in dyns:
        _ = d.com_jdot_v  # lazy, computed once per state (as a tick would)
    rng = np.random.default_rng(1)
    post = [0.5 * rng.standard_normal(world.nu) for _ in dyns]
    steps["tsid_style"] = lambda i: tsid_style_step(
        ctrl, dyns[i % len(dyns)], np.array([0.1, 0.0, 0.0]), post[i % len(post)]
    )
    unknowns["tsid_style"] = world.nv + dyns[0].nc
    steps["state"] = lambda i: ctrl.dynamics.state(*states[i % len(states)])
    lean = getattr(ctrl, "lean", None)
    if lean is not None:
        steps["lean_state"] = lambda i: lean.state(*states[i % len(states)])
    steps.update(_whole_steps(world, states, board))
    return _run_rounds(out, steps, unknowns, ticks, warmup, rounds)


def _run_rounds(
    out: dict[str, Any],
    steps: dict[str, Callable[[int], Any]],
    unknowns: dict[str, int],
    ticks: int,
    warmup: int,
    rounds: int,
) -> dict[str, Any]:
    import ipcontrol.policies.mixing.fast as fast_module

    default = getattr(fast_module, "USE_COMPILED", None)
    samples: dict[str, list[np.ndarray]] = {k: [] for k in steps}
    for _ in range(rounds):
        for name, fn in steps.items():
            if default is not None:
                fast_module.USE_COMPILED = default  # (step_reference switches it off per call)
            samples[name].append(_time(fn, max(ticks // rounds, 1), warmup))
    if default is not None:
        fast_module.USE_COMPILED = default
    for name, parts in samples.items():
        out[name] = _stats(np.concatenate(parts))
        out[name]["round_medians_us"] = [float(np.median(p)) for p in parts]
        if name in unknowns:
            out[name]["unknowns"] = unknowns[name]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--only-step", action="store_true", help="time the whole-step entries only")
    parser.add_argument("--ab", type=Path, default=None, help="OLD_SRC: A/B of the whole step against that tree")
    parser.add_argument("--ab-rounds", type=int, default=3)
    parser.add_argument(
        "--ab-out", type=Path, default=RESULTS.parent / "mixing_lean_ab.json", help="where --ab writes its JSON"
    )
    args = parser.parse_args()
    if args.ab is not None:
        ab(args.ab, args.ab_rounds, args.ticks, args.ab_out)
        return
    results = {
        "machine": machine_info(),
        "ticks": args.ticks,
        "rounds": args.rounds,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average": list(os.getloadavg()),
        "tasks": [bench(t, args.ticks, args.warmup, args.rounds, args.only_step) for t in ("seesaw", "stand")],
        "ipcontrol": str(Path(ipcontrol.__file__).resolve().parent),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    for t in results["tasks"]:
        print(t["task"], {k: (round(v["median_us"]), round(v["p99_us"])) for k, v in t.items() if isinstance(v, dict)})
    print("load average", results["load_average"])


def ab(old_src: Path, rounds: int, ticks: int, path: Path = RESULTS.parent / "mixing_lean_ab.json") -> None:
    """Back-to-back A/B of the whole step: this script with ``--only-step`` on
    ``old_src`` (first on ``PYTHONPATH``) and on the working tree, alternated."""
    import subprocess
    import sys

    runs: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
    for r in range(rounds):
        for label in ("old", "new"):
            tmp = Path(f"/tmp/ipcontrol_mixing_ab_{label}{r}.json")
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
            if label == "old":
                env["PYTHONPATH"] = str(old_src.resolve())
            cmd = [sys.executable, __file__, "--only-step", "--ticks", str(ticks), "--rounds", "1", "--out", str(tmp)]
            subprocess.run(cmd, check=True, env=env)
            res = json.loads(tmp.read_text())
            runs[label].append(
                {
                    "ipcontrol": res["ipcontrol"],
                    "load_average": res["load_average"],
                    **{
                        t["task"]: {k: v["median_us"] for k, v in t.items() if isinstance(v, dict)}
                        for t in res["tasks"]
                    },
                }
            )
    summary = {
        f"{label} {task} {entry} median_us (per round)": [rd[task][entry] for rd in runs[label]]
        for label in ("old", "new")
        for task in ("stand", "seesaw")
        for entry in ("step.qr", "step.qp")
    }
    out = {"old_src": str(old_src), "rounds": rounds, "ticks": ticks, "runs": runs, "summary": summary}
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
