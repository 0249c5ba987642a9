"""``ipcontrol model``: build a reduced model of a task and print A, B and its modes.

Registered in :mod:`ipcontrol.cli`; the parser is built with light imports and the
model code is imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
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
        "--interval",
        metavar="S",
        type=_seconds,
        default=0.2,
        help=f"model time step [s], in [{INTERVAL_RANGE_S[0]:g}, {INTERVAL_RANGE_S[1]:g}] (default: 0.2, §6.2.1)",
    )
    parser.add_argument(
        "--robot",
        metavar="NAME|FILE",
        default=None,
        help="the robot: a known name ('ipcontrol robots') or a robot description file (default: the generated humanoid)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    parser.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="also write the model to FILE: .npz (NumPy) or .mat (MATLAB), arrays A, B, x_hat_ref, "
        "x_hat_next, interval_s, eigenvalues and the feature and action names and units",
    )
    parser.add_argument("--overwrite", action="store_true", help="allow --out to replace an existing file")
    parser.add_argument("--list", action="store_true", help="list the available features and actions and exit")
    parser.set_defaults(handler=run)


INTERVAL_RANGE_S: tuple[float, float] = (0.001, 2.0)
"""Valid ``--interval`` [s]: at least two physics steps, at most a few model horizons
(each rollout simulates one interval)."""
EXPORT_FORMATS: tuple[str, ...] = (".npz", ".mat")
"""File types ``--out`` writes."""
ACTION_UNITS: dict[str, str] = {"pose": "rad", "torque": "N·m", "command": "1"}
"""The unit of one reduced action, by action kind."""


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    lo, hi = INTERVAL_RANGE_S
    if not lo <= value <= hi:  # also rejects nan
        raise argparse.ArgumentTypeError(f"must be in [{lo:g}, {hi:g}] s, got {text!r}")
    return value


def _check_out(path: str | None, overwrite: bool) -> Path | None:
    """The export file, checked before any model is built (nothing is written here)."""
    from ipcontrol.experiments.output import check_out_file

    return None if path is None else check_out_file(path, EXPORT_FORMATS, overwrite)


def export_model(summary: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write a reduced model's arrays to ``path`` (``.npz`` or ``.mat``), atomically.

    Arrays: ``A``, ``B``, ``x_hat_ref``, ``x_hat_next``, ``interval_s``,
    ``eigenvalues`` (complex), and the string arrays ``features``,
    ``feature_units``, ``actions``, ``action_units``, ``task``, ``plant``, ``policy``.
    """
    import numpy as np

    from ipcontrol._files import atomic_path

    dest = Path(path)
    arrays: dict[str, Any] = {
        "A": np.asarray(summary["A"], dtype=float),
        "B": np.asarray(summary["B"], dtype=float),
        "x_hat_ref": np.asarray(summary["x_hat_ref"], dtype=float),
        "x_hat_next": np.asarray(summary["x_hat_next"], dtype=float),
        "interval_s": np.float64(summary["interval_s"]),
        "eigenvalues": np.array([complex(re, im) for re, im in summary["eigenvalues"]], dtype=complex),
        "features": np.array(summary["features"], dtype=str),
        "feature_units": np.array(summary["feature_units"], dtype=str),
        "actions": np.array(summary["actions"], dtype=str),
        "action_units": np.array([summary["action_unit"]] * len(summary["actions"]), dtype=str),
        "task": np.array(summary["task"]),
        "plant": np.array(summary["plant"]),
        "policy": np.array(summary["policy"]),
    }
    with atomic_path(dest) as tmp:
        if dest.suffix.lower() == ".mat":
            import scipy.io

            with open(tmp, "wb") as f:
                scipy.io.savemat(f, arrays)
        else:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
    return dest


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
    lo, hi = INTERVAL_RANGE_S
    if not lo <= args.interval <= hi:
        raise InvalidValue(f"--interval must be in [{lo:g}, {hi:g}] s, got {args.interval!r}")
    from ipcontrol.models.features import split_names

    feature_names = split_names(args.features, "feature") if args.features is not None else None
    action_names = split_names(args.actions, "action") if args.actions is not None else None
    out_file = _check_out(getattr(args, "out", None), getattr(args, "overwrite", False))
    world = World.load(args.task, args.plant, robot=getattr(args, "robot", None))
    if args.list:
        _print_list(world, stream)
        return 0
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.pd import pd_closed_loop
    from ipcontrol.systems import PlantSystem

    features = resolve_features(world, feature_names or split_names(DEFAULT_FEATURES[args.task], "feature"))
    t0 = time.perf_counter()
    system: Any
    if args.policy == "pd":
        system = pd_closed_loop(world)
    elif args.policy == "base":
        system = _base_closed_loop(world)
    else:
        system = PlantSystem(world)
    default_actions = "command.0" if args.policy == "base" else DEFAULT_ACTIONS[args.task]
    actions = resolve_actions(
        world, action_names or split_names(default_actions, "action"), system.input_kind, system.input_size
    )
    model = reduce(system, features, actions, interval=args.interval)
    build_s = time.perf_counter() - t0
    summary = model.summary()
    summary.update(
        {
            "task": args.task,
            "plant": args.plant,
            "policy": args.policy,
            "build_s": build_s,
            "reduce_s": model.build_s,
            "action_unit": ACTION_UNITS.get(summary["action_kind"], "1"),
        }
    )
    if out_file is not None:
        try:
            export_model(summary, out_file)
        except OSError as err:
            raise InvalidValue(f"cannot write {str(out_file)!r}: {err.strerror or err}") from None
    if args.json:
        print(json.dumps(summary), file=stream)
    else:
        _print_tables(summary, stream)
    if out_file is not None and not args.json:
        print(f"wrote {out_file}", file=stream)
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


def _labelled(names: list[str], units: list[str]) -> list[str]:
    return [f"{n} [{u or '1'}]" for n, u in zip(names, units, strict=True)]


def _print_tables(s: dict[str, Any], stream: TextIO) -> None:
    units = list(s.get("feature_units") or [""] * len(s["features"]))
    action_unit = s.get("action_unit", "1")
    feats = _labelled(s["features"], units)
    acts = _labelled(s["actions"], [action_unit] * len(s["actions"]))
    print(
        f"reduced model of {s['task']} ({s['plant']} plant, {s['system']}), interval {s['interval_s']} s, "
        f"built in {s['build_s']:.2f} s ({s['rollouts']} rollouts)",
        file=stream,
    )
    print(
        f"A (x̂' − x̂_next = A (x̂ − x̂_ref) + B û, one step of {s['interval_s']} s; entry (i, j) in "
        "[unit of row i / unit of column j]):",
        file=stream,
    )
    _fmt_matrix(s["A"], feats, feats, stream)
    print(f"B ({s['action_kind']} actions; entry (i, j) in [unit of row i / {action_unit}]):", file=stream)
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
