"""The identified model in the loop (thesis §5.3 closed with §6.3 item (c)).

For each trial seed of §6.3 item (c) (:data:`ipcontrol.experiments.bongo.MC_SEEDS`),
the prior is the bongo trial's perturbed model (every link mass within ±25 %, drawn
from the trial's seed); the inertial identification of §5.3
(:func:`ipcontrol.calibration.inertial.identify_inertia`) starts from it and writes
an identified model; the ``rhc`` bongo trial then runs twice, once with the perturbed
model and once with ``model_from`` the identified one, in the same mass-error scope.

``ipcontrol reproduce calibration-loop`` runs it in the ``controller`` scope
(:data:`REPRODUCE_SCOPES`; ``--quick``: 2 seeds, 3 s trials).  A seed takes under a
minute of CPU (each row records its ``wall_s`` and ``cpu_s``); to spread the 20 seeds
over processes::

    nice -n 10 python -m ipcontrol.experiments.calibration_loop --seeds 100-106 --out D/a &
    nice -n 10 python -m ipcontrol.experiments.calibration_loop --seeds 107-113 --out D/b &
    nice -n 10 python -m ipcontrol.experiments.calibration_loop --seeds 114-119 --out D/c &
    python -m ipcontrol.experiments.calibration_loop --merge D/a D/b D/c --out D

(each writes ``rows.jsonl``; the merge writes ``calibration_loop.json`` with the
summary :func:`summarize` computes and the machine it ran on, the file
``benchmarks/results/`` keeps).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.machine import machine_info
from ipcontrol.experiments.reproduce import experiment

SCOPES: tuple[str, ...] = ("models", "controller")
REPRODUCE_SCOPES: tuple[str, ...] = ("controller",)
"""The scope ``reproduce calibration-loop`` runs: the whole controller's model carries
the perturbed (or identified) masses, where the model matters most."""


def identify_for_seed(seed: int, out_dir: Path, mass_error: float = 0.25) -> dict[str, Any]:
    """Identify the model for trial ``seed`` (prior: its perturbed model); writes
    ``out_dir/identified_model.json``; returns the identification's numbers."""
    from ipcontrol.calibration.inertial import InertialOptions, identify_inertia
    from ipcontrol.experiments.calibration import write_outputs
    from ipcontrol.world.world import World

    opts = InertialOptions(mass_error=mass_error)
    result = identify_inertia(World.load("stand"), opts, seed=seed)
    write_outputs(result, out_dir, opts, seed)
    m = result.metrics
    return {
        "mass_error_prior_mean_abs_rel": m["mass_error_prior_mean_abs_rel"],
        "mass_error_identified_mean_abs_rel": m["mass_error_identified_mean_abs_rel"],
        "total_mass_error_prior_kg": result.group("total_mass").prior_error,
        "total_mass_error_identified_kg": result.group("total_mass").error,
        "com_error_prior_m": m["com_error_prior_m"],
        "com_error_identified_m": m["com_error_identified_m"],
        "umbilical_recovered_n": m["umbilical_recovered_n"],
    }


def closed_loop(
    out_dir: Path,
    seeds: tuple[int, ...],
    scopes: tuple[str, ...] = SCOPES,
    duration_s: float = 10.0,
    plant: str = "ideal",
) -> dict[str, Any]:
    """Identify per seed, then the perturbed and the identified trial in each scope."""
    from ipcontrol.experiments.bongo import config
    from ipcontrol.experiments.trial import run_trial

    rows = []
    for s in seeds:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        model_dir = out_dir / f"seed_{s}"
        ident = identify_for_seed(s, model_dir)
        for scope in scopes:
            base = config(plant, s, duration_s=duration_s, mass_error=0.25, mass_error_scope=scope)
            out = {"seed": s, "scope": scope, **ident}
            for label, cfg in (("perturbed", base), ("identified", base.replace(model_from=str(model_dir)))):
                res = run_trial(cfg)
                out[f"{label}_balanced"] = bool(res.summary["balanced"])
                out[f"{label}_max_roller_mm"] = float(1e3 * np.max(np.abs(res.trace["roller.x"])))
            out["wall_s"] = time.perf_counter() - wall0  # the identification and the trials so far
            out["cpu_s"] = time.process_time() - cpu0
            rows.append(out)
            with (out_dir / "rows.jsonl").open("a") as f:  # progress, one trial pair a line
                f.write(json.dumps(out) + "\n")
    summary: dict[str, Any] = {}
    for scope in scopes:
        r = [x for x in rows if x["scope"] == scope]
        summary[scope] = {
            "trials": len(r),
            "balanced_perturbed": sum(x["perturbed_balanced"] for x in r),
            "balanced_identified": sum(x["identified_balanced"] for x in r),
        }
    ids = {x["seed"]: x for x in rows}.values()
    summary["mass_error_prior_mean_abs_rel"] = float(np.mean([x["mass_error_prior_mean_abs_rel"] for x in ids]))
    summary["mass_error_identified_mean_abs_rel"] = float(
        np.mean([x["mass_error_identified_mean_abs_rel"] for x in ids])
    )
    summary["total_mass_error_prior_kg_mean"] = float(np.mean([x["total_mass_error_prior_kg"] for x in ids]))
    summary["total_mass_error_identified_kg_mean"] = float(np.mean([x["total_mass_error_identified_kg"] for x in ids]))
    summary["com_error_prior_m_mean"] = float(np.mean([x["com_error_prior_m"] for x in ids]))
    summary["com_error_identified_m_mean"] = float(np.mean([x["com_error_identified_m"] for x in ids]))
    return {"seeds": list(seeds), "plant": plant, "duration_s": duration_s, "summary": summary, "rows": rows}


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary over one scope's rows (one row per seed): trials balanced with either
    model, the failing seeds, and the means of the identification's and the trials'
    numbers."""
    ok_p = [x["seed"] for x in rows if not x["perturbed_balanced"]]
    ok_i = [x["seed"] for x in rows if not x["identified_balanced"]]
    mean = lambda key: float(np.mean([x[key] for x in rows]))  # noqa: E731
    umb = [x["umbilical_recovered_n"][0] for x in rows]
    return {
        "trials": len(rows),
        "balanced_perturbed": len(rows) - len(ok_p),
        "balanced_identified": len(rows) - len(ok_i),
        "failed_perturbed_seeds": ok_p,
        "failed_identified_seeds": ok_i,
        "mass_error_prior_mean_abs_rel_mean": mean("mass_error_prior_mean_abs_rel"),
        "mass_error_identified_mean_abs_rel_mean": mean("mass_error_identified_mean_abs_rel"),
        "total_mass_error_prior_kg_mean": mean("total_mass_error_prior_kg"),
        "total_mass_error_identified_kg_mean": mean("total_mass_error_identified_kg"),
        "com_error_prior_m_mean": mean("com_error_prior_m"),
        "com_error_identified_m_mean": mean("com_error_identified_m"),
        "perturbed_max_roller_mm_mean": mean("perturbed_max_roller_mm"),
        "identified_max_roller_mm_mean": mean("identified_max_roller_mm"),
        "umbilical_x_n_range": [float(min(umb)), float(max(umb))],
    }


def merge(parts: list[Path], duration_s: float = 10.0, plant: str = "ideal") -> dict[str, Any]:
    """The benchmark record from the ``rows.jsonl`` of seed-subset runs (``__main__``)."""
    rows = [json.loads(line) for p in parts for line in (p / "rows.jsonl").read_text().splitlines() if line.strip()]
    rows = sorted({x["seed"]: x for x in rows if x["scope"] == "controller"}.values(), key=lambda x: x["seed"])
    return {
        "experiment": "calibration-loop",
        "thesis": "§5.3 + §6.3 (c)",
        "scope": "controller",
        "plant": plant,
        "duration_s": duration_s,
        "design": "defaults (rhc)",
        "mass_error": 0.25,
        "command": "ipcontrol reproduce calibration-loop",
        "summary": summarize(rows),
        "rows": rows,
        "machine": {**machine_info(), "load_average_at_merge": list(os.getloadavg())},
    }


def table(result: dict[str, Any]) -> str:
    s = result["summary"]
    lines = ["scope        balanced (perturbed model)  balanced (identified model)"]
    for scope in SCOPES:
        if scope in s:
            v = s[scope]
            lines.append(
                f"{scope:<12} {v['balanced_perturbed']:>3} / {v['trials']:<22} {v['balanced_identified']:>3} / {v['trials']}"
            )
    lines.append(
        f"link-mass error (mean |m/m_true - 1|): {s['mass_error_prior_mean_abs_rel']:.3f} -> "
        f"{s['mass_error_identified_mean_abs_rel']:.3f}; total mass {s['total_mass_error_prior_kg_mean']:.2f} -> "
        f"{s['total_mass_error_identified_kg_mean']:.3f} kg; CoM {1e3 * s['com_error_prior_m_mean']:.1f} -> "
        f"{1e3 * s['com_error_identified_m_mean']:.1f} mm"
    )
    return "\n".join(lines)


@experiment(
    "calibration-loop",
    "§5.3 + §6.3 (c)",
    "identify each ±25 % mass-error draw's model, then balance the bongo-board with it (20 draws)",
)
def _calibration_loop(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.experiments.bongo import MC_SEEDS

    seeds = MC_SEEDS[:2] if quick else MC_SEEDS
    result = closed_loop(out_dir, seeds, REPRODUCE_SCOPES, duration_s=3.0 if quick else 10.0)
    (out_dir / "calibration_loop.json").write_text(json.dumps(result, indent=2) + "\n")
    return result, table(result)


def _seed_list(text: str) -> tuple[int, ...]:
    lo, _, hi = text.partition("-")
    return tuple(range(int(lo), int(hi or lo) + 1))


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="calibration-loop over a subset of the seeds, or merge subsets")
    ap.add_argument("--seeds", type=_seed_list, help="A-B, inclusive")
    ap.add_argument("--merge", nargs="+", type=Path, help="folders holding rows.jsonl")
    ap.add_argument("--out", type=Path, required=True)
    ns = ap.parse_args()
    ns.out.mkdir(parents=True, exist_ok=True)
    if ns.merge:
        (ns.out / "calibration_loop.json").write_text(json.dumps(merge(ns.merge), indent=2) + "\n")
    else:
        closed_loop(ns.out, ns.seeds, REPRODUCE_SCOPES)
