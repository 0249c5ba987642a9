"""Whole-trial benchmark: control tick (estimation + controller) and real-time factor
(simulation + controller + failure checks + logging), per task, plant and controller.

Run: ``.venv/bin/python benchmarks/bench_trial.py [--duration S] [--controllers pd,...]``;
writes ``benchmarks/results/trial.json``.  A short warm-up trial precedes each
measured one.  Median and p99 of the control tick come from the trial's own
per-tick timer (``summary.json``'s ``control_tick_us_*``).  A controller that does not
support a task (``rhc``: the bongo-board only) is skipped there.  BLAS is pinned to one
thread; the 1-minute load average is recorded with each trial (the machine is shared).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from ipcontrol.errors import InvalidValue  # noqa: E402
from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.policies import controller_names  # noqa: E402
from ipcontrol.sim import TrialConfig, run_trial  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "trial.json"
BREAKDOWN = Path(__file__).parent / "results" / "trial_breakdown.json"

# (module, attribute, label) of the per-tick parts timed by --breakdown
_PARTS = (
    ("ipcontrol.sim.plant", "Plant.refresh", "plant.refresh (mj_forward)"),
    ("ipcontrol.sim.plant", "Plant.step", "plant.step (2 physics steps)"),
    ("ipcontrol.sim.sensors", "SensorSuite.read", "sensors.read"),
    ("ipcontrol.estimation.kinematic", "KinematicEstimator.estimate", "estimator"),
    ("ipcontrol.cascade.bongo", "TaskPolicy.features", "task features"),
    ("ipcontrol.cascade.bongo", "TaskPolicy.compute", "task policy (features + observer/filter + RHC)"),
    ("ipcontrol.policies.base_pose.policy", "BasePosePolicy.compute", "base pose policy"),
    ("ipcontrol.sim.runner", "foot_status", "foot status (trace, failures)"),
    ("ipcontrol.world.world", "World.prop_state", "prop state (trace, failures)"),
    ("ipcontrol.sim.failures", "FailureDetector.check", "failure checks"),
)


def bench(task: str, plant: str, controller: str, duration: float) -> dict[str, Any] | None:
    """One measured trial (None: the controller does not support the task)."""
    base = TrialConfig(task=task, plant=plant, controller=controller)
    try:
        run_trial(base.replace(duration_s=0.2))  # warm-up: imports, caches, allocations
    except InvalidValue:
        return None
    result = run_trial(base.replace(duration_s=duration))
    s = result.summary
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
        "load_average_1min": os.getloadavg()[0],
    }


def breakdown(task: str, plant: str, controller: str, duration: float) -> dict[str, Any]:
    """CPU time (this thread's, so other processes' load does not count) of each part
    of the tick inside a whole trial, by wrapping the functions of :data:`_PARTS`.

    Per part: calls per tick, median per call and total per tick [µs]; plus the whole
    loop's CPU time per tick.  Parts nest (the task policy includes its features)."""
    import importlib
    import time

    acc: dict[str, list[int]] = {}
    restore = []
    for mod_name, attr, label in _PARTS:
        mod = importlib.import_module(mod_name)
        owner_name, _, fn_name = attr.rpartition(".")
        owner = getattr(mod, owner_name) if owner_name else mod
        fn = getattr(owner, fn_name)
        restore.append((owner, fn_name, fn))
        acc[label] = []

        def timed(*a: Any, _fn: Any = fn, _out: list[int] = acc[label], **k: Any) -> Any:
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
        marks["start"] = time.thread_time()
        return bar(*a, **k)

    def trace_marked(self: Any) -> Any:
        marks["end"] = time.thread_time()
        return assemble(self)

    runner.tqdm, trace_mod.TraceRecorder.trace = bar_marked, trace_marked
    restore += [(runner, "tqdm", bar), (trace_mod.TraceRecorder, "trace", assemble)]
    try:
        cfg = TrialConfig(task=task, plant=plant, controller=controller, duration_s=duration)
        run_trial(cfg.replace(duration_s=0.2))
        for v in acc.values():
            v.clear()
        result = run_trial(cfg)
        cpu = marks["end"] - marks["start"]
    finally:
        for owner, name, fn in restore:
            setattr(owner, name, fn)
    ticks = len(result.trace)
    rows = {}
    for label, ns in acc.items():
        if ns:
            # the model building at construction also calls some parts: count the loop's calls
            loop = ns[-ticks:] if len(ns) > ticks else ns
            rows[label] = {
                "calls_per_tick": len(ns) / ticks,
                "median_us": float(np.median(loop)) * 1e-3,
                "total_per_tick_us": float(np.sum(loop)) * 1e-3 / ticks,
            }
    return {
        "task": task,
        "plant": plant,
        "controller": controller,
        "simulated_s": result.summary["simulated_s"],
        "loop_cpu_per_tick_us": cpu / ticks * 1e6,
        "loop_wall_per_tick_us": result.summary["wall_s"] / ticks * 1e6,
        "realtime_factor": result.summary["realtime_factor"],
        "load_average_1min": os.getloadavg()[0],
        "parts": rows,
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
    args = parser.parse_args(argv)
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
