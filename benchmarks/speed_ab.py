"""Alternating A/B of the in-trial speed figures: this tree against a baseline tree.

Runs ``benchmarks/bench_speed.py`` (this tree's script) in subprocesses, alternately
with ``PYTHONPATH`` on this tree's ``src`` (B) and on a baseline's ``src`` (A), in the
order A B B A A B ... for ``--rounds`` pairs, so that a drift of the machine's load
falls on both sides alike.  Per case and round it takes the ratio B / A of the control
tick's median (wall and thread CPU) and of the real-time factor (wall and CPU), and
reports the median of each over the rounds, with the load averages of every run.

A baseline tree, e.g. of commit 515740f::

    mkdir /tmp/base && git archive 515740f | tar -x -C /tmp/base
    .venv/bin/python benchmarks/speed_ab.py --baseline-src /tmp/base/src

Writes ``benchmarks/results/speed_ab.json``.  The TSID side is skipped in these runs
(``bench_speed.py`` alone runs it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_speed.py"
RESULTS = ROOT / "benchmarks" / "results" / "speed_ab.json"

FIGURES = {
    "tick_wall_median": lambda r: r["tick_wall"]["median_us"],
    "tick_cpu_median": lambda r: r["tick_cpu"]["median_us"],
    "realtime_factor_wall": lambda r: r["realtime_factor_wall"],
    "realtime_factor_cpu": lambda r: r["realtime_factor_cpu"],
}
"""Figure name → how to read it from a ``bench_speed.py`` case row."""


def run_side(src: Path, args: list[str], out: Path) -> dict[str, Any]:
    """One ``bench_speed.py`` run with ``src`` first on ``PYTHONPATH``."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, str(BENCH), *args, "--tsid-python", "/nonexistent", "--out", str(out)]
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)
    return json.loads(out.read_text())  # type: ignore[no-any-return]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-src", type=Path, required=True, help="the baseline tree's src folder")
    parser.add_argument("--baseline-name", default="baseline", help="what the baseline is (e.g. its commit)")
    parser.add_argument("--rounds", type=int, default=2, help="A/B pairs (default 2: A B B A)")
    parser.add_argument("--duration", type=float, help="simulated seconds of every case (bench_speed.py's)")
    parser.add_argument("--cases", nargs="*", help="a subset of bench_speed.py's cases")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if not (args.baseline_src / "ipcontrol").is_dir():
        parser.error(f"--baseline-src {args.baseline_src} holds no ipcontrol package (give a tree's src folder)")
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    bench_args = []
    if args.duration is not None:
        bench_args += ["--duration", str(args.duration)]
    if args.cases:
        bench_args += ["--cases", *args.cases]
    sides = {"A": args.baseline_src.resolve(), "B": (ROOT / "src").resolve()}
    order = "".join("AB" if i % 2 == 0 else "BA" for i in range(args.rounds))
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, side in enumerate(order):
            print(f"run {i + 1}/{len(order)}: {side} ({sides[side]})", flush=True)
            doc = run_side(sides[side], bench_args, Path(tmp) / f"{i}.json")
            runs.append({"side": side, **doc})
    machine = runs[0]["machine"]
    cases = [row["case"] for row in runs[0]["cases"]]
    summary: dict[str, Any] = {}
    for case in cases:
        per = {}
        for name, read in FIGURES.items():
            a = [read(r) for run in runs if run["side"] == "A" for r in run["cases"] if r["case"] == case]
            b = [read(r) for run in runs if run["side"] == "B" for r in run["cases"] if r["case"] == case]
            # pair the k-th A run with the k-th B run (same round)
            ratio = [bb / aa for aa, bb in zip(a, b, strict=True)]
            per[name] = {"A": a, "B": b, "ratio_B_over_A": ratio, "median_ratio": float(np.median(ratio))}
        summary[case] = per
        print(
            f"{case:22s} tick median B/A {per['tick_wall_median']['median_ratio']:.3f} "
            f"(CPU {per['tick_cpu_median']['median_ratio']:.3f}); real-time factor B/A "
            f"{per['realtime_factor_wall']['median_ratio']:.3f} (CPU {per['realtime_factor_cpu']['median_ratio']:.3f})"
        )
    doc = {
        "benchmark": "speed_ab",
        "machine": machine,
        "A": {"name": args.baseline_name, "src": str(sides["A"])},
        "B": {"name": "this tree", "src": str(sides["B"])},
        "order": order,
        "load_average_1min": [
            [row["load_average_1min_before"] for row in run["cases"]] + [run["load_average_end"][0]] for run in runs
        ],
        "cases": summary,
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
