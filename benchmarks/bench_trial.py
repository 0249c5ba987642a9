"""Whole-trial benchmark: control tick (estimation + controller) and real-time factor
(simulation + controller + failure checks + logging), per task, plant and controller.

Run: ``.venv/bin/python benchmarks/bench_trial.py [--duration S] [--controllers pd,...]``;
writes ``benchmarks/results/trial.json``.  A short warm-up trial precedes each
measured one.  Median and p99 of the control tick come from the trial's own
per-tick timer (``summary.json``'s ``control_tick_us_*``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ipcontrol.experiments.machine import machine_info
from ipcontrol.policies import controller_names
from ipcontrol.sim import TrialConfig, run_trial

RESULTS = Path(__file__).parent / "results" / "trial.json"


def bench(task: str, plant: str, controller: str, duration: float) -> dict[str, Any]:
    base = TrialConfig(task=task, plant=plant, controller=controller)
    run_trial(base.replace(duration_s=0.2))  # warm-up: imports, caches, allocations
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
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per trial")
    parser.add_argument("--controllers", default="pd", help=f"comma-separated, from {', '.join(controller_names())}")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    rows = []
    for controller in args.controllers.split(","):
        for task in ("stand", "seesaw", "bongo"):
            for plant in ("ideal", "contact"):
                row = bench(task, plant, controller, args.duration)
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
