"""Whole-trial benchmark: control tick (estimation + controller) and real-time factor
(simulation + controller + failure checks + logging), per task, plant and controller.

Run: ``.venv/bin/python benchmarks/bench_trial.py [--duration S] [--controllers pd,...]``;
writes ``benchmarks/results/trial.json``.  A short warm-up trial precedes each
measured one.  Median and p99 of the control tick come from the trial's own
per-tick timer (``summary.json``'s ``control_tick_us_*``).  A controller that does not
support a task (``rhc``: the bongo-board only) is skipped there.  BLAS is pinned to one
thread; the 1-minute load average is recorded with each trial (the machine is shared).
Each row also has the loop's own CPU time per tick and the real-time factor it gives
(``realtime_factor_cpu``: simulated time / loop CPU time), which other processes'
load does not change.

``--breakdown TASK/PLANT/CONTROLLER``: the CPU time of each part of the tick inside one
trial (``trial_breakdown.json``), and a repeat probe: pure per-tick functions timed in
the tick and called again at once (warm caches).  ``--ab SRC``: back-to-back rounds of
``--case`` on another source tree (before) and this one (after), alternating, each in
its own process (``trial_ab.json``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from ipcontrol.controllers import controller_names  # noqa: E402
from ipcontrol.errors import InvalidValue  # noqa: E402
from ipcontrol.experiments import run_trial  # noqa: E402
from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.sim import TrialConfig  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "trial.json"
BREAKDOWN = Path(__file__).parent / "results" / "trial_breakdown.json"
AB = Path(__file__).parent / "results" / "trial_ab.json"

# (module, attribute, label) of the per-tick parts timed by --breakdown
_PARTS = (
    ("ipcontrol.sim.plant", "Plant.refresh", "plant.refresh (mj_forward)"),
    ("ipcontrol.sim.plant", "Plant.step", "plant.step (2 physics steps)"),
    ("ipcontrol.sim.sensors", "SensorSuite.read", "sensors.read"),
    ("ipcontrol.estimation.kinematic", "KinematicEstimator.estimate", "estimator"),
    ("ipcontrol.tasks.bongo.task_policy", "TaskPolicy.features", "task features"),
    ("ipcontrol.tasks.bongo.task_policy", "TaskPolicy.compute", "task policy (features + observer/filter + RHC)"),
    ("ipcontrol.policies.rhc.observer", "BiasObserver.update", "task observer update"),
    ("ipcontrol.policies.rhc.controller", "RecedingHorizonController.solve", "task RHC solve"),
    ("ipcontrol.policies.base_pose.policy", "BasePosePolicy.compute", "base pose policy"),
    ("ipcontrol.policies.base_pose.inflation", "PoseInflation.inflate", "base pose inflation (new command)"),
    ("ipcontrol.policies.base_pose.inflation", "PoseInflation.joints", "base pose inflation, joints (per tick)"),
    ("ipcontrol.dynamics.model", "DynamicsModel.state", "dynamics state (its MuJoCo stages)"),
    ("ipcontrol.policies.base_pose.gravity", "GravityCompensator.solve_lean_compiled", "base gravity compensation"),
    ("ipcontrol.policies.base_pose._kernels", "output_prep", "base output-QP preparation (kernel)"),
    ("ipcontrol.policies.base_pose._kernels", "base_tick_into", "base gravity + output-QP preparation (one kernel)"),
    ("ipcontrol.dynamics.state", "DynamicsState.mass_solve_rows", "base M⁻¹ Jcᵀ (mj_solveM)"),
    ("ipcontrol.policies.base_pose.output_qp", "OutputQP.solve_prepared", "base output QP solve"),
    ("ipcontrol.policies.base_pose.policy", "BasePosePolicy._desired_joints", "base desired joints"),
    ("ipcontrol.policies.base_pose.policy", "BasePosePolicy.pose_displacement", "base pose displacement"),
    ("ipcontrol.tasks.bongo.controller", "BongoController._fill_internals", "controller internals"),
    ("ipcontrol.sim._monitor", "FootMonitor.status", "foot status + trace CoPs (trace, failures)"),
    ("ipcontrol.sim._monitor", "PropMonitor.state", "prop state (trace, failures)"),
    ("ipcontrol.sim.failures", "FailureDetector.check", "failure checks"),
    ("ipcontrol.sim._monitor", "TickMonitor.check", "foot status + prop state + failure checks (one call)"),
    ("ipcontrol.sim.runner", "_RowLayout.write_measurement_checked", "trace row: readings + finite + stale (one call)"),
    ("ipcontrol.sim.runner", "write_state_row_checked", "trace row: state + torque checks (one call)"),
    ("ipcontrol.sim.faults", "InputGuard.remember", "input guard (remember)"),
    ("ipcontrol.sim.plant", "Plant.unstable", "plant warnings"),
    ("ipcontrol.sim.plant", "Disturbances.lateral_force", "push column"),
    ("ipcontrol.sim.trace", "TraceRecorder.next_row", "trace row (next)"),
)

_PURE = (
    ("ipcontrol.policies.base_pose._kernels", "lwr1_joints", "base pose inflation (closed-form LWR kernel)"),
    ("ipcontrol.tasks.bongo.task_policy", "TaskPolicy.features", "task features"),
    ("ipcontrol.sim._monitor", "FootMonitor.status", "foot status + trace CoPs"),
    ("ipcontrol.sim._monitor", "PropMonitor.state", "prop state"),
    ("ipcontrol.policies.rhc.condensed", "horizon_cost", "RHC horizon cost (NumPy, as before)"),
)
"""Pure per-tick functions (no side effects, their result a function of their
arguments) timed twice in a row inside a trial by ``--breakdown``'s repeat probe: the
first call is the tick's, the second the same call again with warm caches."""


def repeat_probe(cfg: TrialConfig) -> dict[str, Any]:
    """CPU time of each :data:`_PURE` function inside a trial and of an immediate
    repeat of the same call (median per call [µs]; the repeat's result is dropped).
    ``horizon_cost`` is no longer on the tick: the probe calls it after each RHC solve
    on that solve's plan, then again."""
    import importlib

    acc: dict[str, tuple[list[int], list[int]]] = {}
    restore = []
    for mod_name, attr, label in _PURE:
        mod = importlib.import_module(mod_name)
        owner_name, _, fn_name = attr.rpartition(".")
        owner = getattr(mod, owner_name) if owner_name else mod
        fn = getattr(owner, fn_name)
        first: list[int] = []
        again: list[int] = []
        acc[label] = (first, again)
        if fn_name == "horizon_cost":
            ctl = importlib.import_module("ipcontrol.policies.rhc.controller")
            solve = ctl.RecedingHorizonController.solve

            def solve_probe(
                self: Any, *a: Any, _f: Any = fn, _s: Any = solve, _o: Any = (first, again), **k: Any
            ) -> Any:
                sol = _s(self, *a, **k)
                args = (sol.X[0], sol.X[1:], sol.U + self._offset, self._pending_uprev + self._offset, self.cost)
                for out in _o:
                    t0 = time.thread_time_ns()
                    _f(*args)
                    out.append(time.thread_time_ns() - t0)
                return sol

            restore.append((ctl.RecedingHorizonController, "solve", solve))
            ctl.RecedingHorizonController.solve = solve_probe
            continue
        restore.append((owner, fn_name, fn))

        def twice(*a: Any, _fn: Any = fn, _o: Any = (first, again), **k: Any) -> Any:
            t0 = time.thread_time_ns()
            r = _fn(*a, **k)
            t1 = time.thread_time_ns()
            _fn(*a, **k)
            _o[1].append(time.thread_time_ns() - t1)
            _o[0].append(t1 - t0)
            return r

        setattr(owner, fn_name, twice)
    try:
        run_trial(cfg.replace(duration_s=0.2))
        for a, b in acc.values():
            a.clear()
            b.clear()
        run_trial(cfg)
    finally:
        for owner, name, fn in restore:
            setattr(owner, name, fn)
    return {
        label: {
            "calls": len(a),
            "first_median_us": float(np.median(a)) * 1e-3 if a else None,
            "repeat_median_us": float(np.median(b)) * 1e-3 if b else None,
        }
        for label, (a, b) in acc.items()
    }


def timed_trial(cfg: TrialConfig) -> tuple[Any, float]:
    """``run_trial(cfg)`` and the CPU time [s] of its loop alone (this thread's, from
    the progress bar's creation just before the loop to the trace's assembly just
    after it: the controller's construction and model building do not count)."""
    import importlib

    runner = importlib.import_module("ipcontrol.sim.runner")
    trace_mod = importlib.import_module("ipcontrol.sim.trace")
    marks: dict[str, float] = {}
    bar, assemble = runner.tqdm, trace_mod.TraceRecorder.trace

    def bar_marked(*a: Any, **k: Any) -> Any:
        marks["start"] = time.thread_time()
        return bar(*a, **k)

    def trace_marked(self: Any) -> Any:
        marks["end"] = time.thread_time()
        return assemble(self)

    runner.tqdm, trace_mod.TraceRecorder.trace = bar_marked, trace_marked
    try:
        result = run_trial(cfg)
    finally:
        runner.tqdm, trace_mod.TraceRecorder.trace = bar, assemble
    return result, marks["end"] - marks["start"]


def bench(task: str, plant: str, controller: str, duration: float) -> dict[str, Any] | None:
    """One measured trial (None: the controller does not support the task)."""
    base = TrialConfig(task=task, plant=plant, controller=controller)
    try:
        run_trial(base.replace(duration_s=0.2))  # warm-up: imports, caches, allocations
    except InvalidValue:
        return None
    load_before = os.getloadavg()[0]
    result, cpu = timed_trial(base.replace(duration_s=duration))
    s = result.summary
    ticks = len(result.trace)
    return {
        "task": task,
        "plant": plant,
        "controller": controller,
        "simulated_s": s["simulated_s"],
        "balanced": s["balanced"],
        "control_tick_us_median": s["control_tick_us_median"],
        "control_tick_us_p99": s["control_tick_us_p99"],
        "realtime_factor": s["realtime_factor"],
        "wall_s": s["wall_s"],
        "loop_cpu_per_tick_us": cpu / ticks * 1e6,
        "realtime_factor_cpu": s["simulated_s"] / cpu if cpu > 0 else float("inf"),
        "load_average_1min_before": load_before,
        "load_average_1min": os.getloadavg()[0],
    }


def ab(src: Path, case: str, duration: float, rounds: int) -> dict[str, Any]:
    """Back-to-back rounds of one trial (``TASK/PLANT/CONTROLLER``) on another source
    tree (``src``, e.g. ``git archive HEAD src | tar -x -C /tmp/old``: "before") and on
    this one ("after"), alternating, each in its own process (its own warm-up)."""
    here = Path(__file__).resolve()
    runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    for _ in range(rounds):
        for label, path in (("before", str(src)), ("after", str(here.parents[1] / "src"))):
            env = dict(os.environ, PYTHONPATH=path)
            out = subprocess.run(
                [sys.executable, str(here), "--one", case, "--duration", str(duration)],
                env=env,
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            row = json.loads(out.strip().splitlines()[-1])
            runs[label].append(row)
            print(
                f"{label:>6}: tick median {row['control_tick_us_median']:6.1f} µs, loop CPU per tick "
                f"{row['loop_cpu_per_tick_us']:6.1f} µs, real-time factor {row['realtime_factor']:.2f} "
                f"(CPU {row['realtime_factor_cpu']:.2f}), load {row['load_average_1min_before']:.2f}"
            )
    keys = (
        "control_tick_us_median",
        "control_tick_us_p99",
        "loop_cpu_per_tick_us",
        "realtime_factor",
        "realtime_factor_cpu",
    )
    medians = {label: {k: float(np.median([r[k] for r in rows])) for k in keys} for label, rows in runs.items()}
    return {
        "case": case,
        "duration_s": duration,
        "rounds": rounds,
        "before_src": str(src),
        "median": medians,
        "load_average_1min_before": {
            label: [r["load_average_1min_before"] for r in rows] for label, rows in runs.items()
        },
        "runs": runs,
    }


def breakdown(task: str, plant: str, controller: str, duration: float) -> dict[str, Any]:
    """CPU time (this thread's, so other processes' load does not count) of each part
    of the tick inside a whole trial, by wrapping the functions of :data:`_PARTS`.

    Only the trial loop's calls count (the wrappers time nothing while the controller
    is built: the cascade's model building runs the base policy in rollouts).  Per
    part: calls per tick, median per call and total per tick [µs]; plus the whole
    loop's CPU and wall time per tick and the 1-minute load average before and after.
    Parts nest (the task policy includes its features, observer and RHC solve; the base
    pose policy its inflation and lean dynamics)."""
    import importlib
    import time

    acc: dict[str, list[int]] = {}
    looping = [False]  # set from just before the trial loop to just after it
    restore = []
    for mod_name, attr, label in _PARTS:
        mod = importlib.import_module(mod_name)
        owner_name, _, fn_name = attr.rpartition(".")
        owner = getattr(mod, owner_name) if owner_name else mod
        fn = getattr(owner, fn_name)
        restore.append((owner, fn_name, fn))
        acc[label] = []

        def timed(*a: Any, _fn: Any = fn, _out: list[int] = acc[label], **k: Any) -> Any:
            if not looping[0]:
                return _fn(*a, **k)
            t0 = time.thread_time_ns()
            r = _fn(*a, **k)
            _out.append(time.thread_time_ns() - t0)
            return r

        setattr(owner, fn_name, timed)
    # the loop's own CPU time: from the progress bar's creation (just before the loop)
    # to the trace's assembly (just after it)
    runner = importlib.import_module("ipcontrol.sim.runner")
    trace_mod = importlib.import_module("ipcontrol.sim.trace")
    marks: dict[str, float] = {}
    bar, assemble = runner.tqdm, trace_mod.TraceRecorder.trace

    def bar_marked(*a: Any, **k: Any) -> Any:
        looping[0] = True
        marks["start"] = time.thread_time()
        return bar(*a, **k)

    def trace_marked(self: Any) -> Any:
        marks["end"] = time.thread_time()
        looping[0] = False
        return assemble(self)

    runner.tqdm, trace_mod.TraceRecorder.trace = bar_marked, trace_marked
    restore += [(runner, "tqdm", bar), (trace_mod.TraceRecorder, "trace", assemble)]
    try:
        cfg = TrialConfig(task=task, plant=plant, controller=controller, duration_s=duration)
        run_trial(cfg.replace(duration_s=0.2))
        for v in acc.values():
            v.clear()
        load_before = os.getloadavg()[0]
        result = run_trial(cfg)
        cpu = marks["end"] - marks["start"]
    finally:
        for owner, name, fn in restore:
            setattr(owner, name, fn)
    ticks = len(result.trace)
    rows = {}
    for label, ns in acc.items():
        if ns:
            rows[label] = {
                "calls_per_tick": len(ns) / ticks,
                "median_us": float(np.median(ns)) * 1e-3,
                "total_per_tick_us": float(np.sum(ns)) * 1e-3 / ticks,
            }
    return {
        "task": task,
        "plant": plant,
        "controller": controller,
        "simulated_s": result.summary["simulated_s"],
        "loop_cpu_per_tick_us": cpu / ticks * 1e6,
        "loop_wall_per_tick_us": result.summary["wall_s"] / ticks * 1e6,
        "realtime_factor": result.summary["realtime_factor"],
        "control_tick_us_median": result.summary["control_tick_us_median"],
        "load_average_1min": os.getloadavg()[0],
        "load_average_1min_before": load_before,
        "parts": rows,
        "repeat_probe": repeat_probe(cfg),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per trial")
    parser.add_argument("--controllers", default="pd", help=f"comma-separated, from {', '.join(controller_names())}")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--breakdown",
        metavar="TASK/PLANT/CONTROLLER",
        help="instead: CPU time of each part of the tick in one trial (e.g. bongo/ideal/rhc), "
        f"written to {BREAKDOWN.name}",
    )
    parser.add_argument("--one", metavar="TASK/PLANT/CONTROLLER", help="instead: one trial, its row as JSON on stdout")
    parser.add_argument(
        "--ab",
        metavar="SRC",
        type=Path,
        help="instead: back-to-back rounds of --case on the source tree SRC (before) and this one (after), "
        f"written to {AB.name}",
    )
    parser.add_argument("--case", default="bongo/ideal/rhc", help="--ab: TASK/PLANT/CONTROLLER")
    parser.add_argument("--rounds", type=int, default=3, help="--ab: rounds (each runs before, then after)")
    args = parser.parse_args(argv)
    if args.one:
        row = bench(*args.one.split("/"), args.duration)  # type: ignore[call-arg]
        print(json.dumps(row))
        return 0
    if args.ab:
        res = {"benchmark": "trial_ab", "machine": machine_info(), **ab(args.ab, args.case, args.duration, args.rounds)}
        out = AB if args.out == RESULTS else args.out
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=2) + "\n")
        print(json.dumps(res["median"], indent=1))
        print(f"wrote {out}")
        return 0
    if args.breakdown:
        task, plant, controller = args.breakdown.split("/")
        res = {
            "benchmark": "trial_breakdown",
            "machine": machine_info(),
            **breakdown(task, plant, controller, args.duration),
        }
        out = BREAKDOWN if args.out == RESULTS else args.out
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=2) + "\n")
        for label, r in res["parts"].items():
            print(
                f"{label:48s} {r['calls_per_tick']:5.2f}/tick  median {r['median_us']:7.1f} µs  per tick {r['total_per_tick_us']:7.1f} µs"
            )
        for label, r in res["repeat_probe"].items():
            if r["calls"]:
                print(
                    f"{label:48s} in the tick {r['first_median_us']:7.1f} µs, repeated at once {r['repeat_median_us']:7.1f} µs"
                )
        print(
            f"loop CPU per tick {res['loop_cpu_per_tick_us']:.0f} µs, wall {res['loop_wall_per_tick_us']:.0f} µs, "
            f"real-time factor {res['realtime_factor']:.2f}; wrote {out}"
        )
        return 0
    rows = []
    for controller in args.controllers.split(","):
        for task in ("stand", "seesaw", "bongo"):
            for plant in ("ideal", "contact"):
                row = bench(task, plant, controller, args.duration)
                if row is None:
                    print(f"{controller:>6} {task:>6} {plant:>7}: not supported, skipped")
                    continue
                rows.append(row)
                print(
                    f"{controller:>6} {task:>6} {plant:>7}: tick median {row['control_tick_us_median']:7.1f} µs, "
                    f"p99 {row['control_tick_us_p99']:7.1f} µs, real-time factor {row['realtime_factor']:.2f}"
                    f" ({row['simulated_s']:.2f} s simulated)"
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"benchmark": "trial", "machine": machine_info(), "duration_s": args.duration, "trials": rows}, indent=2
        )
        + "\n"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
