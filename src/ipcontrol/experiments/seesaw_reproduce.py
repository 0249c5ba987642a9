"""``ipcontrol reproduce seesaw-rock`` and ``seesaw-S4-budget``: the seesaw as the
thesis ran it (§1.1, §6.1).

``seesaw-rock``      rocking N = 6 times on both plants and seeds 0-4
                     (``rock_trials.png``); pushes on the pelvis (40 N, 0.2 s) and the
                     plank (20 N, 0.3 s) at 10 phases of the first switch
                     (``rock_push_phases.png``); the thesis's lower-body configuration
                     (§6.1.1) against the whole-body controller on S1 and rocking.
``seesaw-S4-budget`` S4's ablations under the hardware's error budget, both plants,
                     seeds 0-2, unperturbed and perturbed (``s4_budget.png``).

Both write ``results.json`` and their figures into the output folder and run their
trials on the sweep pool (``--workers N``; default 2).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.reproduce import experiment
from ipcontrol.sim.config import TrialConfig

__all__ = ["run_configs"]

TRACE_KEYS = ("time", "board.angle", "com.x", "ctrl.com_des.x", "ctrl.com_est.x", "ctrl.phase", "ctrl.fallbacks")
"""The trace columns a worker sends back."""


def _run_one(config: TrialConfig) -> tuple[TrialConfig, dict[str, Any], dict[str, np.ndarray]]:
    from ipcontrol.experiments.trial import run_trial

    r = run_trial(config)
    summary = {k: v for k, v in r.summary.items() if k != "models"}
    return r.config, summary, {k: np.asarray(r.trace[k]) for k in TRACE_KEYS}


def run_configs(configs: Sequence[TrialConfig]) -> list[Any]:
    """Run every trial on the sweep pool (``ipcontrol reproduce --workers N``; default
    two local workers): (config, summary, selected trace columns) in the order given."""
    from ipcontrol.experiments.sweep_backends import map_items

    return map_items(_run_one, list(configs), desc="seesaw trials", default_workers=2)


def _table(rows: Sequence[dict[str, Any]], cols: Sequence[tuple[str, str, Callable[[Any], str]]]) -> str:
    lines = ["  ".join(h for h, _, _ in cols)]
    for r in rows:
        lines.append("  ".join(f(r[k]).rjust(len(h)) for h, k, f in cols))
    return "\n".join(lines)


def _s(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


@experiment("seesaw-rock", "§1.1, §6.1.1-6.1.2", "mixing: rock the plank 6 times, pushes at 10 phases, lower body only")
def _seesaw_rock(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.experiments import seesaw_rock as R
    from ipcontrol.experiments.seesaw import scenario_config

    plants = ("ideal", "contact") if not quick else ("ideal",)
    seeds = range(5) if not quick else range(1)
    switches = 6 if not quick else 1
    duration = None if not quick else 9.0
    # 1. rocking, both plants, every seed
    cfgs = [R.rock_config(p, s, switches, duration_s=duration) for p in plants for s in seeds]
    done = run_configs(cfgs)
    rock_rows = [asdict(R.outcome_of(c, s, t)) for c, s, t in done]
    refs = {c.plant: t for c, s, t in done if c.seed == 0}
    R.plot_rocking({f"{p} plant, seed 0": refs[p] for p in plants}, out_dir / "rock_trials.png", "Rocking the seesaw")
    # 2. pushes at 10 phases of the first switch (seed 0's reference trace)
    phases = R.PHASES if not quick else 2
    push_cfgs = [c for p in plants for c in R.push_trials(p, 0, refs[p], switches, phases)]
    push_rows = []
    for c, s, _ in run_configs(push_cfgs):
        ref = refs[c.plant]
        starts = R.leg_starts(ref)
        t0, t1 = starts[0], starts[1] if len(starts) > 1 else float(ref["time"][-1])
        i = min(int(np.searchsorted(ref["time"], c.pushes[0].start_s)), len(ref["time"]) - 1)
        push_rows.append(R.push_outcome(c, s, t0, t1, float(ref["board.angle"][i])))
    R.plot_phase_survival(push_rows, out_dir / "rock_push_phases.png")
    # 3. the thesis's configuration (§6.1.1): the legs mixed, the upper body on the PD servo
    lower = {"posture.upper_body": "servo"}
    cmp_cfgs = []
    for p in plants:
        s1 = scenario_config("S1", p, seed=0, duration_s=None if not quick else 2.0)
        for name, overrides in (("whole body", None), ("lower body", lower)):
            cfg = s1 if overrides is None else _with_options(s1, overrides)
            cmp_cfgs.append(("S1", name, cfg))
            cmp_cfgs.append(("rock", name, R.rock_config(p, 0, switches, duration_s=duration, overrides=overrides)))
    cmp_rows = []
    for (trial, name, _), (c, s, _t) in zip(cmp_cfgs, run_configs([c for _, _, c in cmp_cfgs]), strict=True):
        if trial == "rock" and name == "whole body":
            s = next(ss for cc, ss, _ in done if cc.plant == c.plant and cc.seed == 0)  # the same trial
        cmp_rows.append(
            {
                "trial": trial,
                "controller": name,
                "plant": c.plant,
                "balanced": s["balanced"],
                "failure": s["failure"],
                "failure_time_s": s["failure_time_s"],
                "board_end_switches": s["board_end_switches"],
                "board_rock_backs": s["board_rock_backs"],
                "control_tick_us_median": s["control_tick_us_median"],
            }
        )
    results = {
        "switches_asked": switches,
        "rocking": rock_rows,
        "pushes": [asdict(r) for r in push_rows],
        "lower_body": cmp_rows,
        "figures": ["rock_trials.png", "rock_push_phases.png"],
    }
    table = "\n\n".join(
        [
            _table(
                rock_rows,
                [
                    ("plant  ", "plant", str),
                    ("seed", "seed", str),
                    ("balanced", "balanced", str),
                    ("switches", "board_end_switches", str),
                    ("rock-backs", "board_rock_backs", str),
                    ("failure         ", "failure", _s),
                    ("at [s]", "failure_time_s", _s),
                ],
            ),
            _table(
                [asdict(r) for r in push_rows],
                [
                    ("plant  ", "plant", str),
                    ("push  ", "kind", str),
                    ("phase", "phase", _s),
                    ("t [s]", "time_s", _s),
                    ("balanced", "balanced", str),
                    ("failure         ", "failure", _s),
                ],
            ),
            _table(
                cmp_rows,
                [
                    ("trial", "trial", str),
                    ("controller", "controller", str),
                    ("plant  ", "plant", str),
                    ("balanced", "balanced", str),
                    ("switches", "board_end_switches", str),
                    ("failure         ", "failure", _s),
                    ("at [s]", "failure_time_s", _s),
                ],
            ),
        ]
    )
    return results, table


def _start_offset(t: dict[str, np.ndarray]) -> float | None:
    """The CoM estimate minus the true CoM over 0.25-0.3 s, world x [m] (None: the
    trial ended before)."""
    sel = (t["time"] > 0.25) & (t["time"] < 0.3)
    return float(np.mean((t["ctrl.com_est.x"] - t["com.x"])[sel])) if np.any(sel) else None


def _with_options(config: TrialConfig, overrides: dict[str, Any]) -> TrialConfig:
    from ipcontrol.options import apply_overrides, from_dict, to_dict
    from ipcontrol.policies.mixing.options import MixingOptions

    opts = apply_overrides(from_dict(MixingOptions, config.controller_options), overrides)
    return config.replace(controller_options=to_dict(opts))


@experiment("seesaw-S4-budget", "§6.1.2-6.1.3", "mixing: S4's ablations under the hardware's error budget")
def _seesaw_s4_budget(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.experiments.seesaw import ABLATED, scenario_config
    from ipcontrol.experiments.seesaw_budget import apply_budget, budget_parts, com_model_error_m, plot_budget_ablation

    plants = ("ideal", "contact") if not quick else ("ideal",)
    seeds = range(3) if not quick else range(1)
    removals = ((), *((a,) for a in ABLATED)) if not quick else ((), ("rhs_offset",))
    duration = None if not quick else 0.5
    jobs = []
    for p in plants:
        for seed in seeds:
            for removed in removals:
                for perturbed in (False, True):
                    cfg = scenario_config("S4", p, seed=seed, duration_s=duration, disable=removed, perturbed=perturbed)
                    jobs.append((removed, perturbed, apply_budget(cfg)))
    rows = []
    for (removed, perturbed, _), (c, s, t) in zip(jobs, run_configs([j[2] for j in jobs]), strict=True):
        rows.append(
            {
                "plant": c.plant,
                "seed": c.seed,
                "disabled": list(removed),
                "perturbed": perturbed,
                "balanced": s["balanced"],
                "failure": s["failure"],
                "failure_time_s": s["failure_time_s"],
                "fallbacks": int(t["ctrl.fallbacks"][-1]),
                "com_model_error_m": com_model_error_m(c),
                "start_offset_m": _start_offset(t),
            }
        )
    plot_budget_ablation(rows, out_dir / "s4_budget.png")
    results = {"budget": budget_parts(), "rows": rows, "figures": ["s4_budget.png"]}
    table = _table(
        rows,
        [
            ("plant  ", "plant", str),
            ("seed", "seed", str),
            ("removed           ", "disabled", lambda v: ",".join(v) or "none"),
            ("perturbed", "perturbed", str),
            ("balanced", "balanced", str),
            ("failure         ", "failure", _s),
            ("at [s]", "failure_time_s", _s),
        ],
    )
    return results, table
