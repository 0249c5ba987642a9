"""A second humanoid: TALOS (``--robot talos``) with the same controllers, unchanged.

``ipcontrol reproduce talos-*`` runs the checks of docs/reproduction.md's section "A
second humanoid": the base controller standing through a pelvis push on both plants,
the mixing controller with the umbilical and a push, the fixed-body reduced model of
the bongo-board (Table 3.2's structure) beside the generated humanoid's, and the
receding-horizon controller on the bongo-board nominal and with the thesis's roller
push plus a CoM-estimate offset (§6.3, Fig. 6.4).  Every trial is the generated
humanoid's trial with ``robot="talos"``: no gain or cost is changed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.reproduce import experiment

ROBOT = "talos"


def _trial(quick: bool, robot: str = ROBOT, **fields: Any) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.sim import TrialConfig

    config = TrialConfig(robot=robot, **fields)
    result = run_trial(config)
    s = result.summary
    return {
        "robot": robot,
        "task": config.task,
        "controller": config.controller,
        "plant": config.plant,
        "duration_s": config.duration_s,
        "pushes": [[p.target, p.force_n, p.start_s, p.duration_s] for p in config.pushes],
        "umbilical_n": config.umbilical_n,
        "controller_options": fields.get("controller_options", {}),
        "com_offset_m": config.com_offset_m,
        "balanced": s["balanced"],
        "failure": s["failure"],
        "failure_time_s": s["failure_time_s"],
        "max_abs_com_x_m": s["max_abs_com_x_m"],
        "max_abs_board_angle_rad": s["max_abs_board_angle_rad"],
        "max_abs_roller_x_m": s["max_abs_roller_x_m"],
        "min_cop_margin_m": s["min_cop_margin_m"],
    }


def _table(rows: list[dict[str, Any]], label: Any = None) -> str:
    """One line per trial; ``label(row)``, when given, heads each line."""
    head = "task    controller plant    balanced  failure            max|CoM x| [cm]  min CoP margin [cm]"
    lines = [(f"{'':<34} " if label else "") + head]
    for r in rows:
        fail = f"{r['failure']} at {r['failure_time_s']:.3f} s" if r["failure"] else "-"
        lines.append(
            (f"{label(r):<34} " if label else "")
            + f"{r['task']:<7} {r['controller']:<10} {r['plant']:<8} {r['balanced']!s:<9} {fail:<18} "
            f"{100 * r['max_abs_com_x_m']:>15.2f}  {100 * r['min_cop_margin_m']:>19.2f}"
        )
    return "\n".join(lines)


@experiment("talos-stand", "§6.1 (Talos)", "TALOS, base controller on stand: 10 s through a 40 N, 0.2 s pelvis push")
def _stand(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.sim import Push

    duration, start = (1.5, 0.5) if quick else (10.0, 2.0)
    rows = [
        _trial(
            quick,
            task="stand",
            plant=plant,
            controller="base",
            duration_s=duration,
            pushes=(Push("pelvis", 40.0, start, 0.2),),
        )
        for plant in ("ideal", "contact")
    ]
    return {"robot": ROBOT, "trials": rows}, _table(rows)


def umbilical_lever(robot: str) -> dict[str, float]:
    """How hard a lateral umbilical force at the pelvis loads ``robot``'s stance:
    the pelvis's centre of mass above the soles ``h`` (the umbilical acts there), the
    weight ``W``, half the distance between the sole centres ``d``, and the static CoP
    shift per newton as a fraction of ``d``, ``h / (W d)`` [1/N] (docs/robots.md)."""
    from ipcontrol.world.world import World

    world = World.load("stand", "ideal", robot=robot)
    model, data = world.model, world.new_data()
    soles = [np.asarray(data.site_xpos[s]) for s in world.sole_sites.values()]
    h = float(data.xipos[world.body_id("pelvis")][2] - np.mean([s[2] for s in soles]))
    weight = float(model.body_mass[world.humanoid_body_ids()].sum() * -model.opt.gravity[2])
    d = float(abs(soles[0][0] - soles[1][0]) / 2)
    return {"height_m": h, "weight_n": weight, "half_stance_m": d, "shift_per_n": h / (weight * d)}


MIXING_RULE: dict[str, Any] = {
    "start": {"hold_umbilical": True},
    "contact": {"share": "load"},
    "adaptation": {"disable": ["inertia_offset"]},
}
"""The mixing controller's options for a trial with the umbilical, the same for every
robot (docs/robots.md, "The 40 N umbilical"): the stance phase holds the trial's
known umbilical, so that the mixer starts at rest under it (§5.4.1); the static
contact load policy shares the balance moment and the shear between the feet in
proportion to their loads (§4.4.3); no inertia offset, whose solve's contact forces
are those of the offset model, not of the robot."""


@experiment("talos-mixing", "§6.1 (Talos)", "TALOS, mixing controller on stand: the umbilical and a pelvis push")
def _mixing(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.sim import Push

    def stand(
        umbilical_n: float, options: dict[str, Any], duration: float, push_s: float, **extra: Any
    ) -> dict[str, Any]:
        """One mixing trial on stand with the umbilical and a 30 N, 0.2 s pelvis push."""
        return _trial(
            quick,
            task="stand",
            controller="mixing",
            duration_s=duration,
            umbilical_n=umbilical_n,
            pushes=(Push("pelvis", 30.0, push_s, 0.2),),
            controller_options=options,
            **extra,
        )

    def without(key: str) -> dict[str, Any]:
        return {k: v for k, v in MIXING_RULE.items() if k != key}

    short = 1.0 if quick else 2.5
    labels: list[str] = []
    rows: list[dict[str, Any]] = []

    def add(label: str, row: dict[str, Any]) -> None:
        labels.append(label)
        rows.append(row)

    # the rule: 10 s, both plants (quick: 1 s, the push at 0.5 s, ideal)
    for plant in ("ideal",) if quick else ("ideal", "contact"):
        add("rule, 40 N", stand(40.0, MIXING_RULE, 1.0 if quick else 10.0, 0.5 if quick else 1.5, plant=plant))
    if not quick:
        add("rule, 40 N, push at 0.5 s", stand(40.0, MIXING_RULE, short, 0.5))
        add("rule, 40 N (generated humanoid)", stand(40.0, MIXING_RULE, short, 1.5, robot="humanoid"))
        for umbilical in (0.0, 20.0, 40.0):  # the defaults
            add(f"defaults, {umbilical:g} N", stand(umbilical, {}, short, 1.5))
        add("rule without hold_umbilical", stand(40.0, without("start"), short, 0.5))
        add("rule without contact.share", stand(40.0, without("contact"), short, 1.5))
        add("rule with the inertia offset", stand(40.0, without("adaptation"), short, 1.5))
    for label, row in zip(labels, rows, strict=True):
        row["label"] = label
    levers = {name: umbilical_lever(name) for name in ("humanoid", ROBOT)}
    table = _table(rows, label=lambda r: r["label"])
    table += "\n  umbilical lever: " + ", ".join(
        f"{name} h {v['height_m']:.3f} m, W {v['weight_n']:.0f} N, d {v['half_stance_m']:.4f} m, "
        f"40 N shifts the CoP {100 * 40 * v['height_m'] / v['weight_n']:.2f} cm = {40 * v['shift_per_n']:.3f} d"
        for name, v in levers.items()
    )
    return {"robot": ROBOT, "rule": MIXING_RULE, "trials": rows, "umbilical_lever": levers}, table


def _modes(robot: str) -> dict[str, Any]:
    """The fixed-body bongo-board model (PD base policy, board_tilt action, 0.2 s) of
    ``robot``: ``ipcontrol model bongo --robot ROBOT``'s summary."""
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.pd import pd_closed_loop
    from ipcontrol.world.world import World

    world = World.load("bongo", "ideal", robot=robot)
    system = pd_closed_loop(world)
    features = resolve_features(world, ["fixed_body"])
    actions = resolve_actions(world, ["board_tilt"], system.input_kind, system.input_size)
    summary = reduce(system, features, actions, interval=0.2).summary()
    keys = ("features", "actions", "A", "B", "eigenvalues", "eigenvectors", "mode_kinds")
    return {k: summary[k] for k in keys}


@experiment("talos-model", "§3.7, Table 3.2 (Talos)", "TALOS, the fixed-body bongo-board model's eigen-structure")
def _model(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    results = {name: _modes(name) for name in ("humanoid", ROBOT)}
    lines = ["robot      eigenvalues of A (interval 0.2 s)"]
    for name, r in results.items():
        vals = []
        for re_, im in r["eigenvalues"]:
            vals.append(f"{re_:.3f}{im:+.3f}i" if abs(im) > 1e-9 else f"{re_:.3f}")
        lines.append(f"{name:<10} " + ", ".join(vals))
    return results, "\n".join(lines)


@experiment(
    "talos-rhc", "§6.3, Fig. 6.4 (Talos)", "TALOS, rhc on the bongo-board: nominal; 50 N roller push + 1 cm CoM offset"
)
def _rhc(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.sim import Push

    duration, start = (1.5, 0.5) if quick else (10.0, 2.0)
    rows = [_trial(quick, task="bongo", plant="ideal", controller="rhc", duration_s=duration)]
    if not quick:
        rows.append(
            _trial(
                quick,
                task="bongo",
                plant="ideal",
                controller="rhc",
                duration_s=duration,
                pushes=(Push("roller", 50.0, start, 0.2),),
                com_offset_m=0.01,
            )
        )
    table = (
        _table(rows)
        + "\n"
        + "\n".join(
            f"  max |board angle| {np.degrees(r['max_abs_board_angle_rad']):.2f}°, max |roller x| "
            f"{100 * r['max_abs_roller_x_m']:.2f} cm" + (" (push + offset)" if r["pushes"] else " (nominal)")
            for r in rows
        )
    )
    return {"robot": ROBOT, "trials": rows}, table
