"""Alternating A/B of the model-build times: this tree against a baseline tree.

The figures of the model-build goals (issue 20), each measured in a fresh subprocess
with ``PYTHONPATH`` on one tree's ``src``, alternately baseline (A) and this tree (B)
in the order A B B A A B ... for ``--rounds`` pairs, so that a drift of the shared
machine's load falls on both sides alike:

- ``rebuild_parallel`` / ``rebuild_serial``: the bongo ``rhc`` controller's task model
  rebuilt after a base-gain change (``benchmarks/bench_ipc.py``'s ``rebuilds``: one
  warm-up change, then distinct changes, each a cache miss), wall time of
  ``set_gain_scale`` with two rollout processes and with one (``IPCONTROL_WORKERS``);
  the serial case also the process CPU time of each change;
- ``cold_build``: ``benchmarks/bench_models.py``'s cold build with the system
  constructed (``pd_closed_loop`` + ``board_tilt`` + a fresh cache: what ``ipcontrol
  model bongo`` does after loading the world), in a warm process, serial;
- ``cli_process``: the whole ``ipcontrol model bongo --json`` process (interpreter
  start, imports, world compile, numba cache loads, the build, the output), wall,
  ``IPCONTROL_WORKERS`` unset (the library's default: one process per idle CPU).

Every run of every side is kept (``runs``); per side the median and p99 over all its
samples of a figure, and per round the ratio B / A of the medians.  The 1-minute load
average before and after each run is recorded.  BLAS is pinned to one thread.

    mkdir /tmp/base && git -C . archive HEAD | tar -x -C /tmp/base
    .venv/bin/python benchmarks/model_build_ab.py --baseline-src /tmp/base/src

Writes ``benchmarks/results/model_build_ab.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "model_build_ab.json"
FIGURES = ("rebuild_parallel", "rebuild_serial", "rebuild_serial_cpu", "cold_build", "cli_process")
CLI = "import sys; from ipcontrol.cli import main; sys.exit(main(sys.argv[1:]))"


def _one_side(rebuilds: int, repeats: int, cli_runs: int) -> dict[str, list[float]]:
    """The figures of the tree on ``sys.path`` (runs in the subprocess)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_ipc
    import bench_models
    from ipcontrol.systems.parallel import WORKERS_ENV
    from ipcontrol.tasks.bongo import BongoController
    from ipcontrol.world import World

    out: dict[str, list[float]] = {}
    par = bench_ipc.rebuilds(rebuilds, 2)
    out["rebuild_parallel"] = [r["wall_s"] for r in par["runs"]]
    os.environ[WORKERS_ENV] = "1"
    ctrl = BongoController(World.load("bongo", "ideal"))
    ctrl.set_gain_scale(1.5, 1.5)
    walls, cpus = [], []
    for kp, kd in bench_ipc.GAIN_CHANGES[:rebuilds]:
        w0, c0 = time.perf_counter(), time.process_time()
        ctrl.set_gain_scale(kp, kd)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    out["rebuild_serial"], out["rebuild_serial_cpu"] = walls, cpus
    build = bench_models.build_times(repeats)
    out["cold_build"] = build["cold_with_system_s"]
    del os.environ[WORKERS_ENV]
    cli = []
    for _ in range(cli_runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", CLI, "model", "bongo", "--json"], check=True, capture_output=True)
        cli.append(time.perf_counter() - t0)
    out["cli_process"] = cli
    return out


def run_side(src: Path, args: argparse.Namespace) -> dict[str, Any]:
    """One subprocess measuring every figure with ``src`` first on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("IPCONTROL_WORKERS", None)
    code = (
        f"import json, sys; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import model_build_ab as m; "
        f"print(json.dumps(m._one_side({args.rebuilds}, {args.repeats}, {args.cli_runs})))"
    )
    load0 = os.getloadavg()[0]
    proc = subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env=env, capture_output=True, text=True)
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"src": str(src), "load_1min": [load0, os.getloadavg()[0]], "figures": figures}


def _stats(x: list[float]) -> dict[str, float]:
    a = np.asarray(x)
    return {"median_s": float(np.median(a)), "p99_s": float(np.percentile(a, 99)), "n": int(a.size)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-src", type=Path, required=True, help="the baseline tree's src folder")
    parser.add_argument("--baseline-name", default="baseline", help="what the baseline is (e.g. its commit)")
    parser.add_argument("--rounds", type=int, default=2, help="A/B pairs (default 2: A B B A)")
    parser.add_argument("--rebuilds", type=int, default=6, help="gain changes per worker setting per run (<= 7)")
    parser.add_argument("--repeats", type=int, default=5, help="cold builds per run")
    parser.add_argument("--cli-runs", type=int, default=3, help="whole 'ipcontrol model bongo' processes per run")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.rounds < 1:
        raise SystemExit(f"--rounds must be at least 1, got {args.rounds}")
    sides = {"A": args.baseline_src.resolve(), "B": (ROOT / "src").resolve()}
    runs: list[dict[str, Any]] = []
    for r in range(args.rounds):
        order = ("A", "B") if r % 2 == 0 else ("B", "A")
        for side in order:
            res = run_side(sides[side], args)
            res.update(side=side, round=r)
            runs.append(res)
            med = {k: round(float(np.median(v)), 3) for k, v in res["figures"].items()}
            print(f"round {r} {side}: {med} load {res['load_1min']}", flush=True)
    from ipcontrol.experiments.machine import machine_info

    per_side = {
        s: {f: _stats([x for run in runs if run["side"] == s for x in run["figures"][f]]) for f in FIGURES}
        for s in sides
    }
    ratios = {
        f: [
            float(
                np.median(next(x for x in runs if x["round"] == r and x["side"] == "B")["figures"][f])
                / np.median(next(x for x in runs if x["round"] == r and x["side"] == "A")["figures"][f])
            )
            for r in range(args.rounds)
        ]
        for f in FIGURES
    }
    doc = {
        "benchmark": "model_build_ab",
        "machine": machine_info(),
        "baseline": args.baseline_name,
        "sides": {k: str(v) for k, v in sides.items()},
        "loads_1min": [run["load_1min"] for run in runs],
        "per_side": per_side,
        "ratio_B_over_A_per_round": ratios,
        "goals_s": {"rebuild_parallel": 0.25, "cold_build": 0.5},
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({"per_side": per_side, "ratio_B_over_A_per_round": ratios}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
