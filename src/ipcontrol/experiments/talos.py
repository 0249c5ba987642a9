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


def _trial(quick: bool, **fields: Any) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.sim import TrialConfig

    config = TrialConfig(robot=ROBOT, **fields)
    result = run_trial(config)
    s = result.summary
    return {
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


def _table(rows: list[dict[str, Any]]) -> str:
    lines = ["task    controller plant    balanced  failure            max|CoM x| [cm]  min CoP margin [cm]"]
    for r in rows:
        fail = f"{r['failure']} at {r['failure_time_s']:.3f} s" if r["failure"] else "-"
        lines.append(
            f"{r['task']:<7} {r['controller']:<10} {r['plant']:<8} {r['balanced']!s:<9} {fail:<18} "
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


@experiment("talos-mixing", "§6.1 (Talos)", "TALOS, mixing controller on stand: the umbilical and a pelvis push")
def _mixing(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    from ipcontrol.sim import Push

    duration = 1.0 if quick else 2.5

    def stand(umbilical_n: float, push_start_s: float, **extra: Any) -> dict[str, Any]:
        """One mixing trial on stand with the umbilical and a 30 N, 0.2 s pelvis push."""
        return _trial(
            quick,
            task="stand",
            plant="ideal",
            controller="mixing",
            duration_s=duration,
            umbilical_n=umbilical_n,
            pushes=(Push("pelvis", 30.0, push_start_s, 0.2),),
            **extra,
        )

    rows = []
    for umbilical in (0.0, 20.0, 40.0):
        rows.append(stand(umbilical, min(1.5, duration / 2)))
        if quick:
            break
    if not quick:  # diagnostic, not a setting: a shorter stance-PD phase before the mixer
        rows.append(stand(40.0, 1.5, controller_options={"start": {"settle_s": 0.05}}))
    levers = {name: umbilical_lever(name) for name in ("humanoid", ROBOT)}
    # the umbilical that shifts TALOS's static CoP by the same fraction of its half
    # stance as 40 N does the generated humanoid's (a diagnostic, not a setting)
    equivalent = 40.0 * levers["humanoid"]["shift_per_n"] / levers[ROBOT]["shift_per_n"]
    if not quick:
        rows.append(stand(round(equivalent, 1), 1.5))
    table = _table(rows)
    table += "\n  umbilical lever: " + ", ".join(
        f"{name} h {v['height_m']:.3f} m, W {v['weight_n']:.0f} N, d {v['half_stance_m']:.4f} m, "
        f"40 N shifts the CoP {100 * 40 * v['height_m'] / v['weight_n']:.2f} cm = {40 * v['shift_per_n']:.3f} d"
        for name, v in levers.items()
    )
    if not quick:
        table += "\n  (row 4: start.settle_s = 0.05 instead of 0.2; row 5: the umbilical that loads TALOS as 40 N"
        table += f" loads the generated humanoid, {equivalent:.1f} N; both diagnostics)"
    return {"robot": ROBOT, "trials": rows, "umbilical_lever": levers, "equivalent_umbilical_n": equivalent}, table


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
