"""``ipcontrol model``: build a reduced model of a task and print A, B and its modes.

Registered in :mod:`ipcontrol.cli`; the parser is built with light imports and the
model code is imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, TextIO

DEFAULT_FEATURES: dict[str, str] = {
    "bongo": "fixed_body",
    "seesaw": "board.angle,board.angle_rate",
    "stand": "com.x,com.x_rate",
}
DEFAULT_ACTIONS: dict[str, str] = {"bongo": "board_tilt", "seesaw": "mode.0", "stand": "mode.0"}
POLICIES: tuple[str, ...] = ("pd", "base", "none")


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``model`` command's arguments to ``parser``."""
    parser.add_argument("task", metavar="TASK", help="task world: stand, seesaw, bongo")
    parser.add_argument(
        "--features",
        metavar="F1,F2,...",
        default=None,
        help="features (state of the reduced model) or a feature set: fixed_body, free_body, two_link "
        "(thesis Table 3.1); see --list (default: fixed_body on bongo, com.x,com.x_rate on stand, "
        "board.angle,board.angle_rate on seesaw)",
    )
    parser.add_argument(
        "--actions",
        metavar="A1,...",
        default=None,
        help="action basis in full-model actions: board_tilt, mode.<k>, joint.<name>; see --list "
        "(default: board_tilt on bongo, mode.0 elsewhere)",
    )
    parser.add_argument(
        "--plant", metavar="PLANT", default="ideal", help="plant fidelity of the model: ideal, contact (default: ideal)"
    )
    parser.add_argument(
        "--policy",
        metavar="POLICY",
        default="pd",
        help="base policy closing the loop: pd (joint PD with gravity compensation; actions are pose "
        "displacements), base (the base pose policy with its board_tilt action basis, bongo only; the "
        "action is its command, command.0), or none (the open plant; actions are torques) (default: pd)",
    )
    parser.add_argument(
        "--interval", metavar="S", type=float, default=0.2, help="model time step [s] (default: 0.2, §6.2.1)"
    )
    parser.add_argument(
        "--robot",
        metavar="NAME|FILE",
        default=None,
        help="the robot: a known name ('ipcontrol robots') or a robot description file (default: the generated humanoid)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    parser.add_argument("--list", action="store_true", help="list the available features and actions and exit")
    parser.set_defaults(handler=run)


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def run(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Run ``ipcontrol model``; returns the exit status (errors raise IPControlError)."""
    import time

    from ipcontrol.errors import InvalidChoice, InvalidValue
    from ipcontrol.world.world import World
    from ipcontrol.world.worlds import PLANTS, TASKS

    stream = out or sys.stdout
    if args.task not in TASKS:
        raise InvalidChoice("task", args.task, TASKS)
    if args.plant not in PLANTS:
        raise InvalidChoice("plant", args.plant, PLANTS)
    if args.policy not in POLICIES:
        raise InvalidChoice("policy", args.policy, POLICIES)
    world = World.load(args.task, args.plant, robot=getattr(args, "robot", None))
    if args.list:
        _print_list(world, stream)
        return 0
    import numpy as np

    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.pd import pd_closed_loop
    from ipcontrol.systems import PlantSystem

    if not np.isfinite(args.interval) or args.interval <= 0:
        raise InvalidValue(f"--interval must be a positive number of seconds, got {args.interval}")
    features = resolve_features(world, _split(args.features or DEFAULT_FEATURES[args.task]))
    t0 = time.perf_counter()
    system: Any
    if args.policy == "pd":
        system = pd_closed_loop(world)
    elif args.policy == "base":
        system = _base_closed_loop(world)
    else:
        system = PlantSystem(world)
    default_actions = "command.0" if args.policy == "base" else DEFAULT_ACTIONS[args.task]
    actions = resolve_actions(world, _split(args.actions or default_actions), system.input_kind, system.input_size)
    model = reduce(system, features, actions, interval=args.interval)
    build_s = time.perf_counter() - t0
    summary = model.summary()
    summary.update(
        {"task": args.task, "plant": args.plant, "policy": args.policy, "build_s": build_s, "reduce_s": model.build_s}
    )
    if args.json:
        print(json.dumps(summary), file=stream)
    else:
        _print_tables(summary, stream)
    return 0


def _base_closed_loop(world: Any) -> Any:
    """The plant closed by the base pose policy with its board_tilt basis."""
    from ipcontrol.errors import InvalidValue
    from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy, CommandOptions
    from ipcontrol.systems import ClosedLoop, PlantSystem

    if not world.has_roller:
        raise InvalidValue(
            f"--policy base needs a command basis; its board_tilt basis exists on bongo, not {world.task}"
        )
    return ClosedLoop(
        PlantSystem(world), BasePosePolicy(world, BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))
    )


def _print_list(world: Any, stream: TextIO) -> None:
    from ipcontrol.models.actions import action_choices
    from ipcontrol.models.features import FEATURE_SETS, builtin_features

    table = builtin_features(world)
    print(f"features ({world.task}, {world.plant}):", file=stream)
    for name, spec in FEATURE_SETS.items():
        if all(n in table for n in spec):
            print(f"  {name:<28} set: {', '.join(spec)}", file=stream)
    for name, f in table.items():
        if not name.startswith("joint."):
            print(f"  {name:<28} [{f.unit}] {f.description}", file=stream)
    print("  joint.<name>, joint.<name>_rate  any actuated joint angle [rad] and rate [rad/s]:", file=stream)
    print("    " + ", ".join(world.actuated_joints), file=stream)
    print("actions:", file=stream)
    for a in action_choices(world):
        if not a.startswith("joint."):
            print(f"  {a}", file=stream)
    print("  joint.<name>  one actuated joint (1 rad of pose command, or 1 N·m with --policy none)", file=stream)


def _fmt_matrix(rows: list[list[float]], names: list[str], cols: list[str], stream: TextIO) -> None:
    width = max(len(c) for c in cols) if cols else 8
    width = max(width, 10)
    lead = max(len(n) for n in names)
    print(" " * (lead + 2) + "".join(f"{c:>{width + 2}}" for c in cols), file=stream)
    for n, r in zip(names, rows, strict=True):
        print(f"  {n:<{lead}}" + "".join(f"{v:>{width + 2}.4g}" for v in r), file=stream)


def _print_tables(s: dict[str, Any], stream: TextIO) -> None:
    feats, acts = s["features"], s["actions"]
    print(
        f"reduced model of {s['task']} ({s['plant']} plant, {s['system']}), interval {s['interval_s']} s, "
        f"built in {s['build_s']:.2f} s ({s['rollouts']} rollouts)",
        file=stream,
    )
    print("A (x̂' − x̂_next = A (x̂ − x̂_ref) + B û):", file=stream)
    _fmt_matrix(s["A"], feats, feats, stream)
    print("B:", file=stream)
    _fmt_matrix(s["B"], feats, acts, stream)
    print("modes (discrete eigenvalues per interval; eigenvectors in feature order):", file=stream)
    header = f"  {'#':>2}  {'eigenvalue':>22}  {'|λ|':>6}  {'kind':<20}" + "".join(f"{f:>22}" for f in feats)
    print(header, file=stream)
    for i, (ev, vec, kind) in enumerate(zip(s["eigenvalues"], s["eigenvectors"], s["mode_kinds"], strict=True)):
        lam = complex(ev[0], ev[1])
        lam_s = f"{lam.real:.3f}" + (f" {'+' if lam.imag >= 0 else '-'} {abs(lam.imag):.3f}i" if lam.imag else "")
        comps = "".join(f"{_c(c):>22}" for c in vec)
        print(f"  {i:>2}  {lam_s:>22}  {abs(lam):6.3f}  {kind:<20}{comps}", file=stream)


def _c(c: list[float]) -> str:
    re, im = c
    return f"{re:.3f}" if abs(im) < 5e-4 else f"{re:.3f}{'+' if im >= 0 else '-'}{abs(im):.3f}i"
