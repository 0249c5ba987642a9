"""Sweep speed-up: the same sweep on 1 and 2 workers, local process pool and Ray.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--runs 8] [--duration 3] [--repeats 1]``;
writes ``benchmarks/results/sweep.json``.  The sweep is ``--runs`` trials of the ``pd``
controller on ``stand`` (``--duration`` s each, seeds 0..runs-1, a 20 N pelvis push),
each run's folder written in full (config, summary, trace), through
:func:`ipcontrol.experiments.sweep.run_sweep`.  Wall time of the whole call: for
``local`` it includes starting the worker processes (spawn, imports, the compiled-kernel
cache); for ``ray`` the Ray instance (``num_cpus`` = workers) is started before the
clock starts, each of its workers is warmed up by one tiny trial (imports and the
kernel cache), and both are recorded apart (``ray_init_s``, ``ray_warmup_s``).  Ray's
workers run at the benchmark's niceness (``RAY_worker_niceness=0``; Ray's default is
15), as the local workers do.  The order of the four cases alternates between repeats; the speed-up is the median wall time on one
worker over the median on two.  BLAS is pinned to one thread.  The machine's 1-minute
load average and the CPU count are recorded before and after each case: on a shared
machine a speed-up below the number of workers mostly means that other processes held
the cores; with Linux's scheduler autogroups (``sched_autogroup``, recorded) the CPU is
shared between sessions first, so beside other busy sessions the workers of one sweep
share a single session's part of the CPU and two cannot run faster than one (``cpu_s``: the CPU time the workers used, from ``getrusage`` of the children,
local backend only).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("RAY_worker_niceness", "0")  # Ray's default, 15, would starve its workers beside ours

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.experiments.sweep import SweepRun, run_sweep  # noqa: E402
from ipcontrol.experiments.sweep_backends import ExecutionSettings, ray_map, ray_session  # noqa: E402
from ipcontrol.sim import Push, TrialConfig  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "sweep.json"
GOAL = 1.8
"""The speed-up asked of two workers."""


def _runs(n: int, duration_s: float) -> list[SweepRun]:
    push = (Push("pelvis", 20.0, 0.5, 0.2),)
    return [
        SweepRun(f"{i:04d}", TrialConfig(task="stand", controller="pd", duration_s=duration_s, seed=i, pushes=push))
        for i in range(n)
    ]


def _warm(_: int) -> int:
    """Import ipcontrol and load the compiled kernels in a Ray worker (one tiny trial)."""
    from ipcontrol.experiments.trial import run_trial

    run_trial(TrialConfig(task="stand", controller="pd", duration_s=0.01))
    return os.getpid()


def _autogroup() -> str | None:
    """Linux's ``sched_autogroup_enabled`` ("1": the CPU is shared between sessions
    first, so all of a session's workers share one session's part of it)."""
    try:
        return Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip()
    except OSError:
        return None


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _case(backend: str, workers: int, runs: list[SweepRun]) -> dict[str, Any]:
    settings = ExecutionSettings(workers=workers, backend=backend, progress=False)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        extra: dict[str, Any] = {}
        if backend == "ray":
            t0 = time.perf_counter()
            with ray_session(workers, None):
                extra["ray_init_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                pids = [o.value for o in ray_map(_warm, list(range(workers)), workers)]
                extra["ray_warmup_s"] = time.perf_counter() - t0
                extra["ray_warm_workers"] = len(set(pids))
                t1 = time.perf_counter()
                report = run_sweep(runs, Path(tmp) / "sweep", settings=settings)
                wall = time.perf_counter() - t1
        else:
            cpu0 = _children_cpu_s()
            t1 = time.perf_counter()
            report = run_sweep(runs, Path(tmp) / "sweep", settings=settings)
            wall = time.perf_counter() - t1
            extra["cpu_s"] = _children_cpu_s() - cpu0
    if report.lost or report.failed or report.ran != len(runs):
        raise RuntimeError(f"{backend} x{workers}: {report}")
    return {
        "backend": backend,
        "workers": workers,
        "wall_s": wall,
        "load_1min_before": load0,
        "load_1min_after": os.getloadavg()[0],
        **extra,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--backends", default="local,ray")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    runs = _runs(args.runs, args.duration)
    backends = [b for b in args.backends.split(",") if b]
    cases = [(b, w) for b in backends for w in (1, 2)]
    rows: list[dict[str, Any]] = []
    for rep in range(args.repeats):
        for backend, workers in cases if rep % 2 == 0 else cases[::-1]:
            row = _case(backend, workers, runs)
            rows.append({"repeat": rep, **row})
            print(
                f"{backend:<5} x{workers}: {row['wall_s']:6.1f} s  (load {row['load_1min_before']:.2f} -> "
                f"{row['load_1min_after']:.2f})",
                flush=True,
            )
    speedups = {}
    for backend in backends:
        one = statistics.median(r["wall_s"] for r in rows if r["backend"] == backend and r["workers"] == 1)
        two = statistics.median(r["wall_s"] for r in rows if r["backend"] == backend and r["workers"] == 2)
        speedups[backend] = {"wall_s_1": one, "wall_s_2": two, "speedup": one / two, "goal_met": one / two >= GOAL}
        print(f"{backend}: speed-up on 2 workers {one / two:.2f}x (goal {GOAL}x)")
    result = {
        "benchmark": "sweep",
        "machine": machine_info(),
        "sched_autogroup": _autogroup(),
        "settings": {"runs": args.runs, "duration_s": args.duration, "repeats": args.repeats, "task": "stand"},
        "goal_speedup": GOAL,
        "speedups": speedups,
        "cases": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
