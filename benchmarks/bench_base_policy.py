"""The base pose policy's whole control tick on the 34-joint model (issue 4's speed goal:
≤ 100 µs median on one core).

One tick = :meth:`BasePosePolicy.compute`: the dynamics of the controller's model, the
pose command and inflation, the modal PD, the minimum-variance gravity QP and the
output QP (skipped when the unconstrained torques are feasible).  Three
implementations of the same tick are timed on the same states:

``compiled``   the per-tick path with its arithmetic in numba kernels (the default
               when numba is installed);
``numpy``      the same path in NumPy/LAPACK calls (``_select_path("numpy")``);
``reference``  the straightforward computation (``_select_path("reference")``:
               :meth:`BasePosePolicy.torques`, the 18-24-variable gravity QP with
               equality rows, the (nc x nu) force map and the 34-variable output QP).

States: the stance perturbed by a slow random walk of the joint angles (±0.02 rad
scale) and random joint rates, so the tick sees fresh inputs and the output QP is
active on most of them.  Besides the whole tick, its parts are timed separately on the
same states (fast path: the dynamics state's stages, gravity QP, output QP with its
wrench map -- the state's other quantities are computed on first access, inside the
parts that read them;
reference path: ``DynamicsState``, gravity QP, CoP rows, output QP).  The bongo-board
rows use a fixed command (0.01, inflated once, cached); the "moving" rows (free board)
set a new command every tick (a seeded random walk within |a| ≤ 0.1, as the cascade's
task policy does), so the pose inflation runs every tick; ``--moving-only`` runs just
those (e.g. on another source tree via ``PYTHONPATH=OLD/src`` →
``base_policy_moving_before.json``).

Run: ``.venv/bin/python benchmarks/bench_base_policy.py`` (writes
``benchmarks/results/base_policy.json``; about two minutes).  Each configuration times
``--repeats`` passes over the same states (default 3): the median and p99 are over all
passes, the per-pass medians show how much the machine's load moved them.  BLAS and numba are pinned
to one thread (``OPENBLAS_NUM_THREADS=1`` etc., set below before NumPy loads); warm-up
before timing; median and p99 per configuration.  Timings on a shared machine carry
the other processes' load (recorded as the load average).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.options import from_dict
from ipcontrol.policies.base_pose import (
    BasePolicyOptions,
    BasePosePolicy,
    _kernels,
    constraint_force_map,
    cop_constraints,
)
from ipcontrol.policies.base_pose.output_qp import WrenchRows, sole_wrench_selector, wrench_map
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


def _policy(world: World, task: str, path: str, options: dict[str, Any]) -> BasePosePolicy:
    extra = {"command": {"action_basis": "board_tilt", "action": [0.01]}} if task == "bongo" else {}
    opts = from_dict(BasePolicyOptions, {**extra, **options})
    policy = BasePosePolicy(world, opts)
    policy._select_path(path)
    return policy


def _commands(n: int, seed: int) -> np.ndarray:
    """A seeded random walk of the one-axis command within the task policy's bound
    |a| ≤ 0.1 (a new value every tick, as the cascade's task policy sends)."""
    rng = np.random.default_rng(seed)
    return np.clip(np.cumsum(0.005 * rng.standard_normal(n)), -0.1, 0.1)


def _parts_fast(
    policy: BasePosePolicy, states: list[EstimatedState], commands: np.ndarray | None = None
) -> dict[str, list[int]]:
    """The fast tick's parts, in the order :meth:`BasePosePolicy._torques_compiled` /
    ``_torques_fast`` run them (``commands``: one per state, set before each)."""
    parts: dict[str, list[int]] = {"lean_dynamics": [], "inflation": [], "gravity_qp": [], "output_qp": []}
    qp = policy.qp
    for i, s in enumerate(states):
        if commands is not None:
            policy.set_command(commands[i : i + 1])
        a = policy.command_at(s.time)
        t0 = time.perf_counter_ns()
        ls = policy.dynamics.state(s.qpos, s.qvel, s.time)
        t1 = time.perf_counter_ns()
        q_des = policy._desired_joints(a)
        t1b = time.perf_counter_ns()
        err = ls.qpos[policy._aq] - q_des
        vel = ls.qvel[policy._ad]
        if policy.path == "compiled":
            tau_p, P, z, sel = policy.gravity.solve_lean_compiled(ls)
            t2 = time.perf_counter_ns()
            if qp is not None:
                ad = policy._ad
                assert isinstance(ad, slice)
                out = _kernels.output_prep(
                    tau_p,
                    P,
                    z,
                    policy._zeros_nu,
                    err,
                    vel,
                    policy._nkp,
                    policy._kd,
                    ls.jc,
                    ls.mass_solve_rows(ls.jc),
                    ls.passive,
                    ls.bias,
                    ls.jdot_v,
                    sel,
                    ad.start,
                    ad.stop - ad.start,
                    policy._lim,
                    policy._out_rows,
                    policy._out_bound,
                    qp._Hinv,
                )
                _tg, td, omega, w0, w_d, viol, excess, OH, P6, A6, _ok = out
                rows = WrenchRows(omega, w0, policy._out_rows, policy._out_bound, policy._row_names)
                qp.solve_prepared(td, rows, w_d, viol, excess, OH, P6, A6)
        else:
            sel = sole_wrench_selector(ls)
            tau_g, _ = policy.gravity.solve_lean(ls, sel)
            t2 = time.perf_counter_ns()
            if qp is not None:
                td = policy._nkp @ err - policy.gains.kd @ vel + tau_g
                omega, w0 = wrench_map(ls, sel, policy._ad)
                qp.solve_wrench(td, WrenchRows(omega, w0, policy._out_rows, policy._out_bound, policy._row_names))
        t3 = time.perf_counter_ns()
        parts["lean_dynamics"].append(t1 - t0)
        parts["inflation"].append(t1b - t1)
        parts["gravity_qp"].append(t2 - t1b)
        parts["output_qp"].append(t3 - t2)
    return parts


def _parts_reference(policy: BasePosePolicy, world: World, states: list[EstimatedState]) -> dict[str, list[int]]:
    parts: dict[str, list[int]] = {"dynamics_state": [], "gravity_qp": [], "cop_rows": [], "output_qp": []}
    opt = policy.options
    for s in states:
        t0 = time.perf_counter_ns()
        st = policy.dynamics.state(s.qpos, s.qvel, s.time)
        t1 = time.perf_counter_ns()
        tau_g = policy.gravity(st)
        t2 = time.perf_counter_ns()
        fmap = constraint_force_map(st)
        qo = opt.output_qp
        cons = cop_constraints(st, world.sole_half_size, qo.cop_margin_m, qo.min_normal_force_n, fmap)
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
    return parts


def bench(
    task: str,
    locked: bool,
    path: str,
    n: int,
    warmup: int,
    options: dict[str, Any],
    repeats: int = 1,
    moving: bool = False,
) -> dict[str, Any]:
    """One configuration; ``moving``: a new command every tick (:func:`_commands`,
    set by ``set_command`` outside the timed call), so the pose inflation runs every
    tick as in the cascade, instead of the fixed command 0.01 (inflated once)."""
    world = World(world_xml(task, "ideal", PhysicsOptions(board_locked=locked)))
    policy = _policy(world, task, path, options)
    states = _states(world, n + warmup, seed=7)
    commands = _commands(n + warmup, seed=11) if moving else None
    for i, s in enumerate(states[:warmup]):
        if commands is not None:
            policy.set_command(commands[i : i + 1])
        policy.compute(s)
    tick: list[int] = []
    status: list[float] = []
    repeat_medians = []
    for _ in range(repeats):  # the same states again: the spread shows the machine's load
        run = []
        for i, s in enumerate(states[warmup:], start=warmup):
            if commands is not None:
                policy.set_command(commands[i : i + 1])
            t0 = time.perf_counter_ns()
            tau = policy.compute(s)
            run.append(time.perf_counter_ns() - t0)
            status.append(policy.internals()["qp_status"])
            if not np.all(np.isfinite(tau)):
                raise RuntimeError("non-finite torques")
        tick += run
        repeat_medians.append(float(np.median(run)) * 1e-3)
    parts = (
        _parts_reference(policy, world, states[warmup:])
        if path == "reference"
        else _parts_fast(policy, states[warmup:], None if commands is None else commands[warmup:])
    )
    st_arr = np.asarray(status)
    return {
        "task": task,
        "board_locked": locked,
        "path": path,
        "options": options,
        "command": "moving" if moving else "fixed",
        "tick": _stats(tick),
        "tick_median_per_repeat_us": repeat_medians,
        "qp_active_fraction": float(np.mean(st_arr == 1.0)),
        "fallback_fraction": float(np.mean(st_arr == 2.0)),
        "parts": {k: _stats(v) for k, v in parts.items()},
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3, help="timing passes over the same states")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--moving-only", action="store_true", help="only the free-board rows with a new command every tick"
    )
    args = parser.parse_args()
    paths = (("compiled",) if _kernels.AVAILABLE else ()) + ("numpy", "reference")
    rows = []
    if not args.moving_only:
        rows += [
            bench(task, locked, path, args.ticks, args.warmup, {}, args.repeats)
            for task, locked in CASES
            for path in paths
        ]
        no_qp = {"output_qp": {"enabled": False}, "gravity": {"support": False}}
        rows += [bench("stand", False, path, args.ticks, args.warmup, no_qp, args.repeats) for path in paths]
    rows += [bench("bongo", False, path, args.ticks, args.warmup, {}, args.repeats, moving=True) for path in paths]
    doc = {
        "goal_median_us": 100.0,
        "threads": {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "NUMBA_NUM_THREADS")},
        "numba": _kernels.AVAILABLE,
        "machine": machine_info(),
        "results": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1))
    for r in rows:
        t = r["tick"]
        parts = ", ".join(f"{k} {v['median_us']:.0f}" for k, v in r["parts"].items())
        print(
            f"{r['task']:5s} locked={r['board_locked']!s:5s} {r['path']:9s} {r['command']:6s} {r['options']}: tick median "
            f"{t['median_us']:.0f} µs (passes {', '.join(f'{x:.0f}' for x in r['tick_median_per_repeat_us'])}), "
            f"p99 {t['p99_us']:.0f} µs (QP active {100 * r['qp_active_fraction']:.0f} %, "
            f"load {r['load_average_1min']:.1f}); parts [µs]: {parts}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
