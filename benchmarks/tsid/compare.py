"""Run the mixing benchmark (main ``.venv``) and the TSID benchmark (``.venv-tsid``)
back to back, alternating for ``--rounds`` rounds on the same machine, and merge them
into ``benchmarks/results/mixing_vs_tsid.json``.

Two comparisons, both per control tick, median and p99 over all rounds:

* **solve step** -- problem assembly + solve, each side's rigid-body dynamics
  excluded: our ``mixing.qr`` (and ``mixing.qp``) on ``stand`` vs TSID's
  ``computeProblemData`` + ``solve`` minus its ``computeAllTerms``
  (``tsid.step - tsid.dynamics``, medians);
* **whole step** -- with the dynamics, (q, v) → τ: our ``step.qr`` (the controller's
  tick after the settle phase: lean dynamics, problem, compiled KKT solve; and
  ``step.qp``, the QP mode's default ``equality_first``, with ``step.qp_daqp``, DAQP
  every tick, and ``step.qp_binding`` / ``step.qp_daqp_binding``, the desired CoM
  0.5 m away so that inequality rows bind) vs ``tsid.step``; also the previous sum ``state + mixing.qr`` (the full
  ``DynamicsState`` and the problem built on it) and ``step_reference.qr`` (the
  ``fast=False`` path).  The goal is met when ``step.qr`` (stand) ≤ ``tsid.step``.

``stand`` is the comparable task (a humanoid standing on two flat feet; 40 dofs,
34 actuated, 12 contact rows vs Talos's 38 dofs, 32 actuated, 2 × 4 contact points).
Run ``make bench-tsid`` (which first creates ``.venv-tsid`` by
``benchmarks/tsid/setup_env.sh``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results"
MIXING_KEYS = (
    "mixing.qr",
    "mixing.qr_householder",
    "mixing.qp",
    "mixing.qp_full",
    "solve.qr",
    "solve.qr_householder",
    "solve.qp",
    "tsid_style",
    "state",
    "lean_state",
    "step.qr",
    "step.qp",
    "step_reference.qr",
    "step.qp_daqp",
    "step.qp_binding",
    "step.qp_daqp_binding",
)
TSID_KEYS = ("tsid.step", "tsid.dynamics", "tsid.solve")


def _run(cmd: list[str]) -> None:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--ticks", type=int, default=1000, help="timed calls per benchmark per round")
    parser.add_argument("--main-python", default=str(ROOT / ".venv" / "bin" / "python"))
    parser.add_argument("--tsid-python", default=str(ROOT / ".venv-tsid" / "bin" / "python"))
    parser.add_argument("--out", type=Path, default=RESULTS / "mixing_vs_tsid.json")
    args = parser.parse_args()
    rounds: list[dict[str, Any]] = []
    for r in range(args.rounds):
        # the last round writes the committed per-benchmark files
        last = r == args.rounds - 1
        mix_out = RESULTS / "mixing.json" if last else Path(f"/tmp/ipcontrol_mixing_round{r}.json")
        tsid_out = RESULTS / "tsid.json" if last else Path(f"/tmp/ipcontrol_tsid_round{r}.json")
        mix_ticks = args.ticks * (3 if last else 1)  # the committed mixing.json: 3 interleaved rounds
        _run(
            [
                args.main_python,
                "benchmarks/bench_mixing.py",
                "--ticks",
                str(mix_ticks),
                "--rounds",
                "3" if last else "1",
                "--out",
                str(mix_out),
            ]
        )
        _run([args.tsid_python, "benchmarks/bench_tsid.py", "--ticks", str(args.ticks), "--out", str(tsid_out)])
        mix = json.loads(mix_out.read_text())
        tsid = json.loads(tsid_out.read_text())
        stand = next(t for t in mix["tasks"] if t["task"] == "stand")
        seesaw = next(t for t in mix["tasks"] if t["task"] == "seesaw")
        rounds.append(
            {
                "load_average": mix.get("load_average"),
                "load_average_after_tsid": list(os.getloadavg()),
                "stand": {k: {m: stand[k][m] for m in ("median_us", "p90_us", "p99_us")} for k in MIXING_KEYS},
                "seesaw": {k: {m: seesaw[k][m] for m in ("median_us", "p90_us", "p99_us")} for k in MIXING_KEYS},
                "tsid": {k: {m: tsid["talos"][k][m] for m in ("median_us", "p90_us", "p99_us")} for k in TSID_KEYS},
                "tsid_machine": tsid["machine"],
            }
        )

    def med(path: tuple[str, str], stat: str = "median_us") -> float:
        return float(np.median([rd[path[0]][path[1]][stat] for rd in rounds]))

    ours_solve = med(("stand", "mixing.qr"))
    ours_qp = med(("stand", "mixing.qp"))
    tsid_step = med(("tsid", "tsid.step"))
    tsid_dyn = med(("tsid", "tsid.dynamics"))
    state = med(("stand", "state"))
    step = med(("stand", "step.qr"))
    summary = {
        "solve_step_us": {
            "mixing.qr (stand)": ours_solve,
            "mixing.qp (stand)": ours_qp,
            "mixing.qr (seesaw)": med(("seesaw", "mixing.qr")),
            "mixing.qr_householder (stand, the previous default)": med(("stand", "mixing.qr_householder")),
            "tsid.step - tsid.dynamics (Talos)": tsid_step - tsid_dyn,
        },
        "solve_alone_us": {
            "solve.qr (stand)": med(("stand", "solve.qr")),
            "solve.qr_householder (stand)": med(("stand", "solve.qr_householder")),
            "solve.qp (stand)": med(("stand", "solve.qp")),
            "tsid.solve (Talos)": med(("tsid", "tsid.solve")),
        },
        "p90_us": {
            "mixing.qr (stand)": med(("stand", "mixing.qr"), "p90_us"),
            "mixing.qp (stand)": med(("stand", "mixing.qp"), "p90_us"),
            "mixing.qr (seesaw)": med(("seesaw", "mixing.qr"), "p90_us"),
            "tsid.step (Talos)": med(("tsid", "tsid.step"), "p90_us"),
            "tsid.dynamics (Talos)": med(("tsid", "tsid.dynamics"), "p90_us"),
        },
        "p99_note": "p99 on this shared 2-core machine (load average 3-7) is dominated by preemption (ms-scale outliers)",
        "whole_step_us": {
            "step.qr (stand; lean dynamics + build + solve, the controller's tick)": step,
            "step.qr (seesaw)": med(("seesaw", "step.qr")),
            "step.qp (stand)": med(("stand", "step.qp")),
            "step.qp (seesaw)": med(("seesaw", "step.qp")),
            "step.qp_daqp (stand; DAQP every tick, the previous QP mode)": med(("stand", "step.qp_daqp")),
            "step.qp_daqp (seesaw)": med(("seesaw", "step.qp_daqp")),
            "step.qp_binding (stand; CoM estimate 0.5 m off, rows bind, DAQP fallback)": med(
                ("stand", "step.qp_binding")
            ),
            "step.qp_daqp_binding (stand)": med(("stand", "step.qp_daqp_binding")),
            "step_reference.qr (stand; fast=False)": med(("stand", "step_reference.qr")),
            "state + mixing.qr (stand; DynamicsState + build + solve, timed apart)": state + ours_solve,
            "lean_state (stand)": med(("stand", "lean_state")),
            "tsid.step (Talos)": tsid_step,
        },
        "whole_step_p90_us": {
            "step.qr (stand)": med(("stand", "step.qr"), "p90_us"),
            "step.qr (seesaw)": med(("seesaw", "step.qr"), "p90_us"),
            "step.qp (stand)": med(("stand", "step.qp"), "p90_us"),
            "step.qp (seesaw)": med(("seesaw", "step.qp"), "p90_us"),
            "tsid.step (Talos)": med(("tsid", "tsid.step"), "p90_us"),
        },
        "whole_step_p99_us": {
            "step.qr (stand)": med(("stand", "step.qr"), "p99_us"),
            "step.qp (stand)": med(("stand", "step.qp"), "p99_us"),
            "tsid.step (Talos)": med(("tsid", "tsid.step"), "p99_us"),
        },
        "goal_solve_step_met": ours_solve <= tsid_step - tsid_dyn,
        "goal_whole_step_met": step <= tsid_step,
        "goal_whole_step_met_seesaw": med(("seesaw", "step.qr")) <= tsid_step,
        "goal_whole_step_qp_met": med(("stand", "step.qp")) <= tsid_step,
        "goal_whole_step_qp_met_seesaw": med(("seesaw", "step.qp")) <= tsid_step,
        "goal_whole_step_qp_binding_met": med(("stand", "step.qp_binding")) <= tsid_step,
        "load_average_per_round": [rd["load_average"] for rd in rounds],
        "note": "medians over rounds of each round's median; same machine, benchmarks alternated",
    }
    out = {"rounds": rounds, "summary": summary, "python": sys.version.split()[0]}
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
