"""Named reproduction experiments: ``ipcontrol reproduce NAME``.

Each experiment regenerates one thesis result (or one of our own checks) from
scratch: it runs its trials, writes ``results.json`` (and any figures) into an
output folder, and returns a short human-readable table.  ``docs/reproduction.md``
cites these commands next to the numbers they produced.

Experiments register themselves with :func:`experiment`; modules that define them
are listed in :data:`EXPERIMENT_MODULES` and imported on first use.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidChoice

EXPERIMENT_MODULES: tuple[str, ...] = (
    "ipcontrol.experiments.reproduce",
    "ipcontrol.experiments.talos",
    "ipcontrol.experiments.calibration_loop",
    "ipcontrol.experiments.fault_survival",
    "ipcontrol.experiments.seesaw_reproduce",
    "ipcontrol.experiments.failure_analysis",
    "ipcontrol.experiments.action_transient",
    "ipcontrol.experiments.push_envelope",
    "ipcontrol.experiments.observation_model",
)
"""Modules whose import registers experiments."""


@dataclass(frozen=True)
class Experiment:
    """A registered experiment.

    Attributes:
        name: command-line name.
        thesis: the section or figure it reproduces.
        description: one line.
        run: ``run(out_dir, quick) -> (results, table)``; ``quick`` shortens it (tests).
    """

    name: str
    thesis: str
    description: str
    run: Callable[[Path, bool], tuple[dict[str, Any], str]]


_REGISTRY: dict[str, Experiment] = {}


def experiment(name: str, thesis: str, description: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator registering ``fn(out_dir, quick)`` as experiment ``name``."""

    def wrap(
        fn: Callable[[Path, bool], tuple[dict[str, Any], str]],
    ) -> Callable[[Path, bool], tuple[dict[str, Any], str]]:
        _REGISTRY[name] = Experiment(name, thesis, description, fn)
        return fn

    return wrap


def experiments() -> dict[str, Experiment]:
    """All registered experiments, by name."""
    for module in EXPERIMENT_MODULES:
        importlib.import_module(module)
    return dict(sorted(_REGISTRY.items()))


def get_experiment(name: str) -> Experiment:
    """Look up an experiment; the error lists the valid names."""
    table = experiments()
    if name not in table:
        raise InvalidChoice("experiment", name, tuple(table))
    return table[name]


def run_experiment(
    name: str, out_dir: Path, quick: bool = False, workers: int | None = None
) -> tuple[dict[str, Any], str]:
    """Run ``name``, writing ``results.json`` into ``out_dir``; returns (results, table).

    ``workers``: the experiments that run many trials run them on this many local
    worker processes (:func:`ipcontrol.experiments.sweep_backends.map_items`); None
    keeps each experiment's own default (one, or two for the ``bongo-*`` items)."""
    from ipcontrol.experiments.sweep_backends import ExecutionSettings, execution

    exp = get_experiment(name)
    out_dir.mkdir(parents=True, exist_ok=True)
    if workers is None:
        results, table = exp.run(out_dir, quick)
    else:
        with execution(ExecutionSettings(workers=workers)):
            results, table = exp.run(out_dir, quick)
    payload = {"experiment": name, "thesis": exp.thesis, "quick": quick, **results}
    tmp = out_dir / "results.json.tmp"
    tmp.write_text(json.dumps(payload, indent=2, default=_jsonable) + "\n")
    tmp.replace(out_dir / "results.json")
    return results, table


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# ---------------------------------------------------------------------- foundation
def _umbilical_row(job: tuple[float, str, bool]) -> dict[str, Any]:
    """One trial of ``umbilical`` (a worker's job: the row, not the trace)."""
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.sim import TrialConfig
    from ipcontrol.world.robot import load_robot
    from ipcontrol.world.robot_mjcf import robot_summary

    force, plant, quick = job
    res = run_trial(TrialConfig(task="stand", plant=plant, duration_s=2.0 if not quick else 0.3, umbilical_n=force))
    t = res.trace
    fl, fr = t["force.left.z"], t["force.right.z"]
    cop = (t["cop.left.x"] * fl + t["cop.right.x"] * fr) / (fl + fr)
    k = slice(max(0, len(t) - 200), len(t))
    com_h = float(t["com.z"][0])
    return {
        "umbilical_n": force,
        "plant": plant,
        "balanced": res.summary["balanced"],
        "failure": res.summary["failure"],
        "failure_time_s": res.summary["failure_time_s"],
        "cop_minus_com_x_m": float(np.mean(cop[k] - t["com.x"][k])),
        "static_estimate_m": force * com_h / (robot_summary(load_robot())[1] * 9.81),  # F h / (m g)
    }


@experiment("umbilical", "§6.1.3", "CoP displacement produced by a lateral umbilical force (stand, PD)")
def _umbilical(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.experiments.sweep_backends import map_items

    forces = (10.0, 25.0, 40.0) if not quick else (25.0,)
    jobs = [(force, plant, quick) for force in forces for plant in ("ideal", "contact")]
    rows = map_items(_umbilical_row, jobs, desc="umbilical")
    lines = ["umbilical [N]  plant    balanced  CoP-CoM [cm]  F·h/W [cm]  failure"]
    for r in rows:
        lines.append(
            f"{r['umbilical_n']:>12.0f}  {r['plant']:<7}  {r['balanced']!s:<8}  {100 * r['cop_minus_com_x_m']:>12.2f}"
            f"  {100 * r['static_estimate_m']:>10.2f}  {r['failure'] or '-'}"
        )
    return {"rows": rows}, "\n".join(lines)


_PD_KEYS = ("balanced", "failure", "failure_time_s", "max_abs_board_angle_rad")


def _pd_balance_summary(config: Any) -> dict[str, Any]:
    """One trial of ``pd-balance`` (a worker's job): its summary's keys of the table."""
    from ipcontrol.experiments.trial import run_trial

    s = run_trial(config).summary
    return {k: s[k] for k in _PD_KEYS}


@experiment("pd-balance", "§1.1, §6.1.1", "the stiff joint PD: stand through a 30 N push; bongo falls")
def _pd_balance(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.experiments.sweep_backends import map_items
    from ipcontrol.sim import Push, TrialConfig

    duration = 10.0 if not quick else 0.5
    seeds = range(5) if not quick else range(1)
    jobs: list[tuple[str, str, int, TrialConfig]] = []
    for plant in ("ideal", "contact"):
        for seed in seeds:
            stand = TrialConfig(
                task="stand",
                plant=plant,
                seed=seed,
                duration_s=duration,
                pushes=(Push("pelvis", 30.0, 0.2 if quick else 2.0, 0.2),),
            )
            bongo = TrialConfig(task="bongo", plant=plant, seed=seed, duration_s=duration)
            jobs += [("stand+30N", plant, seed, stand), ("bongo", plant, seed, bongo)]
    summaries = map_items(_pd_balance_summary, [cfg for *_, cfg in jobs], desc="pd-balance")
    rows = [
        {"trial": name, "plant": plant, "seed": seed, **summary}
        for (name, plant, seed, _), summary in zip(jobs, summaries, strict=True)
    ]
    lines = ["trial      plant    seed  balanced  failure               at [s]"]
    for r in rows:
        at = f"{r['failure_time_s']:.3f}" if r["failure_time_s"] is not None else "-"
        lines.append(
            f"{r['trial']:<10} {r['plant']:<7}  {r['seed']:>4}  {r['balanced']!s:<8}  {r['failure'] or '-':<20}  {at}"
        )
    return {"rows": rows}, "\n".join(lines)


# ---------------------------------------------------------------------- delegations
def _delegate(module: str, argv: list[str]) -> Callable[[Path, bool], tuple[dict[str, Any], str]]:
    """An experiment that runs ``module.main(argv + output folders)``; the files it
    writes into the output folder are listed as its results."""

    def run(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
        main = importlib.import_module(module).main
        before = set(out_dir.rglob("*"))
        status = main([*argv_for(out_dir)])
        written = sorted(str(p.relative_to(out_dir)) for p in set(out_dir.rglob("*")) - before if p.is_file())
        table = "\n".join([f"{module} {' '.join(argv)}: exit status {status}", *(f"  wrote {w}" for w in written)])
        return {"module": module, "argv": argv, "exit_status": status, "files": written}, table

    def argv_for(out_dir: Path) -> list[str]:
        out = str(out_dir)
        if module.endswith((".bongo", ".switching")):
            return [*argv, "--out", out, "--figures", out]
        if module.endswith(".seesaw"):
            return [*argv, "--results", out, "--figures", out]
        return [*argv, "--out", out]

    return run


_BONGO_ITEMS = {
    "a": ("§6.3, Fig. 6.4", "rhc on the bongo-board: 50 N roller push with a 1 cm CoM-estimate offset"),
    "b": ("§6.3, Fig. 6.5", "rhc: base-policy stiffness and damping doubled and halved, models rebuilt"),
    "c": ("§6.3, Fig. 6.6", "rhc: 20 trials with every link mass perturbed within ±25 %"),
    "d": ("§3.7, Table 3.1", "rhc with each of the three reduced models"),
    "e": ("§6.3 (contact)", "items a–d on the contact plant"),
}
for _item, (_thesis, _text) in _BONGO_ITEMS.items():
    experiment(f"bongo-{_item}", _thesis, _text)(_delegate("ipcontrol.experiments.bongo", [_item]))

experiment(
    "switch-robustness",
    "§6.3, §6.3.1",
    "switch on the bongo-board: nominal, push, items a–c, contact, pose-loop variants",
)(_delegate("ipcontrol.experiments.switching", []))
experiment(
    "switch-plane-search",
    "§6.3.1, Table 6.1",
    "switch: direct search of the decision plane and start fraction on the plant (trial survival)",
)(_delegate("ipcontrol.experiments.switching_search", []))
experiment(
    "switch-plane-search-es",
    "§6.3.1, Table 6.1",
    "switch: the same search by a seeded evolution strategy, 80 points",
)(_delegate("ipcontrol.experiments.switching_search", ["--method", "es", "--evals", "80"]))

_SEESAW = {
    "S1": ("§6.1.2", "mixing on the seesaw: the desired CoM crosses the pivot, the plank tips over"),
    "S2": ("§6.1.2", "mixing: a press on the plank's end, held"),
    "S3": ("§6.1.2", "mixing: a press on the plank's end, released at once"),
    "S4": ("§6.1.2", "mixing: each model adaptation removed in turn (ablation table)"),
    "S5": ("§6.1.3, Fig. 6.1", "mixing: policy dominance, desired vs achieved action per sub-policy"),
}
for _name, (_thesis, _text) in _SEESAW.items():
    experiment(f"seesaw-{_name}", _thesis, _text)(_delegate("ipcontrol.experiments.seesaw", [_name]))

experiment("base-step-response", "§6.4, Figs. 6.15–6.17", "base pose policy: board-tilt step over a (Kp, Ks) grid")(
    _delegate("ipcontrol.experiments.step_response", [])
)
experiment(
    "base-ks-task-sweep", "§6.4, Figs. 6.16–6.17", "rhc on the bongo-board: Ks sweep at Kp = 10 with the task policy"
)(_delegate("ipcontrol.experiments.ks_task_sweep", []))
experiment(
    "base-ks-task-sweep-delay",
    "§6.4, Figs. 6.16–6.17, 6.20",
    "the same Ks sweep with a 20 ms joint-velocity delay",
)(_delegate("ipcontrol.experiments.ks_task_sweep", ["--joint-vel-delay-ms", "20"]))
