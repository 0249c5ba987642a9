"""Alternating A/B of the model-build times: this tree against a baseline tree.

The figures of the model-build goals (issue 20), each measured in a fresh subprocess
with ``PYTHONPATH`` on one tree's ``src``, alternately baseline (A) and this tree (B)
in the order A B B A A B ... for ``--rounds`` pairs, so that a drift of the shared
machine's load falls on both sides alike:

- ``rebuild_parallel`` / ``rebuild_serial``: the bongo ``rhc`` controller's task model
  rebuilt after a base-gain change (``benchmarks/bench_ipc.py``'s ``rebuilds``: one
  warm-up change, then distinct changes, each a cache miss), wall time of
  ``set_gain_scale`` with two rollout processes and with one (``IPCONTROL_WORKERS``);
- ``cold_build``: ``benchmarks/bench_models.py``'s cold build with the system
  constructed (``pd_closed_loop`` + ``board_tilt`` + a fresh cache: what ``ipcontrol
  model bongo`` does after loading the world), in a warm process, serial;
- ``cli_process``: the whole ``ipcontrol model bongo --json`` process (interpreter
  start, imports, world compile, numba cache loads, the build, the output), wall,
  ``IPCONTROL_WORKERS`` unset (the library's default: one process per idle CPU).

Each figure also as CPU seconds (``<figure>_cpu``: user + system of the process and of
its reaped children -- the forked rollout workers, the CLI subprocess): on a machine
shared with jobs of a higher priority the wall times measure the scheduler as much as
the code, the CPU times less so.  Every run of every side is kept (``runs``); per side the median and p99 over all its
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
FIGURES = tuple(
    f"{f}{k}" for f in ("rebuild_parallel", "rebuild_serial", "cold_build", "cli_process") for k in ("", "_cpu")
)
CLI = "import sys; from ipcontrol.cli import main; sys.exit(main(sys.argv[1:]))"


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (forked rollout workers,
    subprocesses), user + system."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _timed(fn: Any) -> tuple[float, float]:
    """Wall and CPU (:func:`_cpu`) seconds of ``fn()``."""
    w0, c0 = time.perf_counter(), _cpu()
    fn()
    return time.perf_counter() - w0, _cpu() - c0


def _one_side(rebuilds: int, repeats: int, cli_runs: int) -> dict[str, list[float]]:
    """The figures of the tree on ``sys.path`` (runs in the subprocess): per figure the
    wall seconds of every sample, and under ``<figure>_cpu`` their CPU seconds."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_ipc
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.cache import ModelCache
    from ipcontrol.models.features import resolve_features
    from ipcontrol.policies.pd import pd_closed_loop
    from ipcontrol.systems.parallel import WORKERS_ENV
    from ipcontrol.tasks.bongo import BongoController
    from ipcontrol.world import World

    out: dict[str, list[float]] = {f: [] for f in FIGURES}

    def rebuild(figure: str, workers: int) -> None:
        os.environ[WORKERS_ENV] = str(workers)
        ctrl = BongoController(World.load("bongo", "ideal"))
        ctrl.set_gain_scale(1.5, 1.5)  # warm-up
        for kp, kd in bench_ipc.GAIN_CHANGES[:rebuilds]:
            events: list[Any] = []
            w, c = _timed(lambda kp=kp, kd=kd, ev=events: ev.extend(ctrl.set_gain_scale(kp, kd)))
            if sum(e.event == "build" for e in events) != 1:
                raise RuntimeError(f"gain change {kp}, {kd}: expected one model build, got {events}")
            out[figure].append(w)
            out[f"{figure}_cpu"].append(c)

    rebuild("rebuild_parallel", 2)
    rebuild("rebuild_serial", 1)
    os.environ[WORKERS_ENV] = "1"
    world = World.load("bongo", "ideal")
    feats = resolve_features(world, ["fixed_body"])

    def cold() -> None:
        loop = pd_closed_loop(world)
        ModelCache().get(loop, feats, resolve_actions(world, ["board_tilt"], "pose"), interval=0.2)

    cold()  # warm-up
    for _ in range(repeats):
        w, c = _timed(cold)
        out["cold_build"].append(w)
        out["cold_build_cpu"].append(c)
    del os.environ[WORKERS_ENV]
    cmd = [sys.executable, "-c", CLI, "model", "bongo", "--json"]
    for _ in range(cli_runs):
        w, c = _timed(lambda: subprocess.run(cmd, check=True, capture_output=True))
        out["cli_process"].append(w)
        out["cli_process_cpu"].append(c)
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
