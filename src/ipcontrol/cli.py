"""The ``ipcontrol`` command line (see docs/cli.md).

Commands:

``ipcontrol run TASK [options]``
    Simulate one trial and write its folder: ``config.toml``, ``trace.parquet``,
    ``summary.json``, ``plots/*.png`` and, with ``--video``, ``video.mp4``.
``ipcontrol view TASK [--plant P]``
    Open MuJoCo's interactive viewer on a task world.

Exit status: 0 success (whether or not the robot kept its balance: the outcome is in
``summary.json``); 2 bad input or an environment that cannot do what was asked (no
display, no offscreen OpenGL) -- one line on stderr, nothing written; 130 interrupted
(nothing written); 1 an unexpected internal error (a traceback).

Everything is validated -- options, the ``--config`` file, push targets against the
world's bodies, the output folder, offscreen rendering for ``--video`` -- before the
trial runs, and the output folder is only touched once every file is complete.

This module imports nothing heavy at import time: MuJoCo's OpenGL backend
(``MUJOCO_GL``) must be chosen before ``mujoco`` is first imported.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from ipcontrol.sim.config import Hold, Push, TrialConfig
    from ipcontrol.sim.result import TrialResult

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

PROGRESS_MIN_DURATION_S = 2.0
"""Trials at least this long (simulated; the loop runs at about real time) get a
progress bar, when stderr is a terminal."""

RunTrial = Callable[..., "TrialResult"]


class UsageError(Exception):
    """Bad command line input: reported as one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports an error as one line (raised, not printed + exit)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message} (see '{self.prog} --help')")


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------- option types
def _number(what: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None

    parse.__name__ = what
    return parse


def _seed(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _push(text: str) -> Push:
    from ipcontrol.sim.config import PUSH_AXES, Push

    parts = text.split(":")
    if not 4 <= len(parts) <= 6 or not parts[0].strip():
        raise argparse.ArgumentTypeError(
            f"expected TARGET:FORCE_N:START_S:DURATION_S[:AXIS[:OFFSET_M]] (e.g. roller:50:2:0.2), got {text!r}"
        )
    values = []
    for label, part in zip(("FORCE_N", "START_S", "DURATION_S"), parts[1:4], strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label} in {text!r} is not a number: {part!r}") from None
    axis = parts[4].strip() if len(parts) > 4 else "x"
    if axis not in PUSH_AXES:
        raise argparse.ArgumentTypeError(f"AXIS in {text!r} must be one of {', '.join(PUSH_AXES)}, got {axis!r}")
    offset = 0.0
    if len(parts) > 5:
        try:
            offset = float(parts[5])
        except ValueError:
            raise argparse.ArgumentTypeError(f"OFFSET_M in {text!r} is not a number: {parts[5]!r}") from None
    return Push(parts[0].strip(), values[0], values[1], values[2], axis, offset)


def _hold(text: str) -> Hold:
    from ipcontrol.sim.config import Hold

    parts = text.split(":")
    if len(parts) != 5 or not parts[0].strip():
        raise argparse.ArgumentTypeError(
            f"expected TARGET:ANGLE_RAD:START_S:MOVE_S:HOLD_S (e.g. board:-0.09:5:0.5:1.5), got {text!r}"
        )
    values = []
    for label, part in zip(("ANGLE_RAD", "START_S", "MOVE_S", "HOLD_S"), parts[1:], strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label} in {text!r} is not a number: {part!r}") from None
    return Hold(parts[0].strip(), values[0], values[1], values[2], values[3])


def _delay(text: str) -> tuple[str, float]:
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.sim.config import SIGNALS

    name, sep, ms = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected SIGNAL=MS (e.g. {SIGNALS[0]}=5), got {text!r}")
    if name not in SIGNALS:
        raise argparse.ArgumentTypeError(str(InvalidChoice("signal", name, SIGNALS)))
    try:
        return name, float(ms)
    except ValueError:
        raise argparse.ArgumentTypeError(f"delay in {text!r} is not a number of milliseconds: {ms!r}") from None


def _controller_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` for ``--controller-option``; VALUE is read as a TOML value (number,
    true/false, [list], "string"), a bare word as a string."""
    import tomllib

    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. Ks=0.5), got {text!r}")
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


def _gain_scale(text: str) -> dict[str, float]:
    """``kp=X,kd=Y`` (either or both) for ``--gain-scale``."""
    out: dict[str, float] = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("kp", "kd"):
            raise argparse.ArgumentTypeError(f"expected kp=X,kd=Y (keys kp, kd), got {text!r}")
        try:
            v = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"gain scale {key} is not a number: {value!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"gain scale {key} must be a positive number, got {value!r}")
        out[key] = v
    return out


# ---------------------------------------------------------------------- parser
def _joint_offset(text: str) -> tuple[str, float]:
    """``JOINT=RAD`` for ``--zero-offset``."""
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.world.humanoid import ACTUATED_JOINTS

    joint, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected JOINT=RAD, got {text!r}")
    if joint not in ACTUATED_JOINTS:
        raise argparse.ArgumentTypeError(str(InvalidChoice("joint", joint, ACTUATED_JOINTS)))
    return joint, _number("an angle in radians")(value)


def _text(*paragraphs: str) -> str:
    """Paragraphs wrapped to 79 columns, blank lines between them."""
    import textwrap

    return "\n\n".join(textwrap.fill(p, 79) for p in paragraphs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (imports the task, plant and signal names)."""
    from ipcontrol import __version__
    from ipcontrol.sim.config import ESTIMATORS, SIGNALS, TrialConfig
    from ipcontrol.world.world import BODY_ALIASES
    from ipcontrol.world.worlds import PLANTS, TASKS

    d = TrialConfig()
    controllers = ", ".join(_controller_names())
    fmt = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog="ipcontrol",
        description=_text(
            "Informed Priority Control for a simulated force-controlled humanoid "
            "(after S. O. Anderson, CMU-RI-TR-13-14)."
        ),
        epilog=_text(
            "Run 'ipcontrol COMMAND --help' for a command's options.",
            "Exit status: 0 success, 2 bad input or unusable environment (one line on stderr, nothing "
            "written), 130 interrupted, 1 internal error.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="version", version=f"ipcontrol {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser(
        "run",
        help="simulate one trial and write its results folder",
        description=_text(
            "Simulate one trial and write config.toml, trace.parquet, summary.json and "
            "plots/*.png (and video.mp4 with --video) into the output folder, then print a summary."
        ),
        epilog=_text(
            "Without --config every unset option takes the default shown; with --config FILE the file's "
            "values are the defaults and the options given override them (--push and --delay replace "
            "the file's pushes / set that signal's delay).",
            "Output folder: created if missing. If it exists and is not empty the command is refused "
            "unless --overwrite, which replaces the trial's own files (config.toml, trace.parquet, "
            "summary.json, plots/, video.mp4) and leaves other files alone. Files are written to a "
            "staging folder first and moved into place only when all are complete.",
            "Exit status: 0 the trial ran (balanced or not; see summary.json), 2 bad input / unusable "
            "environment (one line on stderr, nothing written), 130 interrupted, 1 internal error.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    run.add_argument(
        "task",
        nargs="?",
        metavar="TASK",
        help=f"task world: {', '.join(TASKS)} (optional with --config: taken from the file)",
    )
    run.add_argument(
        "--config",
        metavar="FILE",
        help="re-run a written config.toml (or a trial folder holding one) exactly; other options override it",
    )
    run.add_argument("--controller", metavar="NAME", help=f"controller: {controllers} (default: {d.controller})")
    run.add_argument("--plant", metavar="PLANT", help=f"plant fidelity: {', '.join(PLANTS)} (default: {d.plant})")
    run.add_argument(
        "--duration",
        metavar="S",
        type=_number("a number of seconds"),
        help=f"simulated time [s], in (0, 3600] (default: {d.duration_s:g})",
    )
    run.add_argument(
        "--seed",
        metavar="N",
        type=_seed,
        help=f"seed of every random draw (sensor noise, model errors), a non-negative integer (default: {d.seed})",
    )
    run.add_argument(
        "--push",
        metavar="TARGET:FORCE_N:START_S:DURATION_S[:AXIS[:OFFSET_M]]",
        type=_push,
        action="append",
        help="push a body (repeatable): TARGET a body name or alias "
        f"({', '.join(sorted(BODY_ALIASES))}), FORCE_N the signed force [N] (|F| <= 5000) along AXIS "
        "(x lateral, the robot's right is +, the default; y forward; z up), START_S its start [s], "
        "DURATION_S its duration [s], OFFSET_M the point of application along the body's x axis from its "
        "centre of mass [m] (default 0); e.g. roller:50:2:0.2, or board:-55:5:1.5:z:0.4 to press the "
        "seesaw's +x end down",
    )
    run.add_argument(
        "--hold",
        metavar="TARGET:ANGLE_RAD:START_S:MOVE_S:HOLD_S",
        type=_hold,
        action="append",
        help="a hand on the seesaw's plank (repeatable; TARGET board or plank): from START_S it moves "
        "the plank to ANGLE_RAD in MOVE_S seconds, holds it there for HOLD_S seconds and lets go "
        "(a servo of 3000 N·m/rad, 150 N·m·s/rad, at most 300 N at 0.4 m from the pivot); e.g. "
        "board:-0.09:5:0.5:1.5 (S2) or board:-0.09:5:0.5:0 (S3)",
    )
    run.add_argument(
        "--umbilical",
        metavar="N",
        type=_number("a force in newtons"),
        help=f"constant lateral force at the pelvis [N], in [-500, 500] (default: {d.umbilical_n:g})",
    )
    run.add_argument(
        "--mass-error",
        metavar="FRACTION",
        type=_number("a fraction"),
        help="controller model error: every link mass scaled by a seeded uniform factor in "
        f"[1-FRACTION, 1+FRACTION], FRACTION in [0, 0.9] (default: {d.mass_error:g})",
    )
    run.add_argument(
        "--mass-error-scope",
        choices=("models", "controller"),
        default=None,
        help="who sees --mass-error: models (only the model building of a model-building controller, rhc: "
        "the models handed to the task policy) or controller (its whole model) (default: models)",
    )
    run.add_argument(
        "--gain-scale",
        metavar="kp=X,kd=Y",
        type=_gain_scale,
        default=None,
        help="rhc: scale the base policy's stiffness by X and damping by Y (the task model is rebuilt)",
    )
    run.add_argument("--horizon", metavar="N", type=int, default=None, help="rhc: receding-horizon nodes (default 12)")
    run.add_argument(
        "--node-dt",
        metavar="S",
        type=_number("a time in seconds"),
        default=None,
        help="rhc: node spacing [s] (default 0.2)",
    )
    run.add_argument(
        "--model",
        choices=("linear", "relinearize", "library"),
        default=None,
        help="rhc: task-policy model: linear (default), relinearize (SQP over relinearizations at the predicted "
        "states), library (SQP over an LWR library of models at several roller/board states)",
    )
    run.add_argument(
        "--reduced-model",
        choices=("fixed-body", "free-body", "two-link"),
        default=None,
        help="rhc: reduced model (feature set of thesis Table 3.1) (default fixed-body)",
    )
    run.add_argument(
        "--com-offset",
        metavar="M",
        type=_number("a distance in metres"),
        help=f"lateral offset added to the controller's CoM estimate [m], in [-0.2, 0.2] (default: {d.com_offset_m:g})",
    )
    run.add_argument(
        "--delay",
        metavar="SIGNAL=MS",
        type=_delay,
        action="append",
        help=f"transport delay of a sensor signal [ms], in [0, 1000], rounded to control ticks (repeatable); "
        f"SIGNAL one of {', '.join(SIGNALS)}; e.g. {SIGNALS[0]}=5",
    )
    run.add_argument(
        "--initial-board-angle",
        metavar="RAD",
        type=_number("an angle in radians"),
        help="plank tilt at the start [rad], in [-0.6, 0.6] (seesaw: -0.1745 puts its -x end on the floor); "
        f"the robot is re-posed so its soles keep their places (default: {d.initial_board_angle_rad:g})",
    )
    run.add_argument(
        "--zero-offset",
        metavar="JOINT=RAD",
        type=_joint_offset,
        action="append",
        help="encoder zero-offset error of one joint [rad], in [-0.5, 0.5] (repeatable); "
        "e.g. left_ankle_roll=0.02 (§6.1.3)",
    )
    run.add_argument(
        "--controller-option",
        metavar="KEY=VALUE",
        type=_controller_option,
        action="append",
        help="set one option of the controller (repeatable; TOML value), e.g. Ks=0.5 or "
        "action_basis=board_tilt for --controller base (keys: docs/base_policy.md)",
    )
    run.add_argument(
        "--disable-adaptation",
        metavar="NAME",
        action="append",
        help="mixing controller: switch off one model adaptation of thesis §5.4 (repeatable); NAME one of "
        "rhs_offset, inertia_offset, offdiag_scale, contact_integrator, com_offset, com_error_model, com_kalman. "
        "'run seesaw --controller mixing' runs scenario S1 of §6.1 (umbilical, ankle offset, mass error, "
        "plank on its left stop, desired CoM shifted to its mirror image) unless --config is given",
    )
    run.add_argument(
        "--estimator",
        metavar="NAME",
        help=f"state estimator: {', '.join(ESTIMATORS)} (default: {d.estimator})",
    )
    run.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: runs/<task>-<controller>-<plant>-seed<N> in the current directory)",
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="allow a non-empty output folder: replace its trial files (other files are kept)",
    )
    run.add_argument(
        "--video",
        action="store_true",
        help="also render video.mp4 offscreen (640x360, 30 fps, camera 'front'; needs EGL or OSMesa)",
    )
    run.add_argument("--no-plots", action="store_true", help="do not write plots/*.png")
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar and no summary: print only the output folder",
    )
    run.set_defaults(handler=_cmd_run)

    view = sub.add_parser(
        "view",
        help="open MuJoCo's interactive viewer on a task world",
        description=_text(
            "Open MuJoCo's interactive viewer on a task world at its stance. The humanoid is "
            "unactuated there (no controller), so it sags once the simulation is unpaused.",
            "Needs a display (DISPLAY or WAYLAND_DISPLAY); without one the command prints one line "
            "and exits with status 2.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    view.add_argument("task", metavar="TASK", help=f"task world: {', '.join(TASKS)}")
    view.add_argument(
        "--plant", metavar="PLANT", default="ideal", help=f"plant fidelity: {', '.join(PLANTS)} (default: ideal)"
    )
    view.set_defaults(handler=_cmd_view)

    from ipcontrol.experiments.model_command import configure_parser as configure_model_parser

    model = sub.add_parser(
        "model",
        help="build a reduced linear model of a task and print A, B and its modes",
        description=_text(
            "Build a reduced linear model (thesis §3.6.1) of a task world closed by a base policy: "
            "features of the state, an action basis in full-model actions, an interval. Prints A, B, "
            "the eigenvalues and eigenvectors (or one JSON object with --json). Defaults: the fixed-body "
            "bongo-board model with the board_tilt action (Table 3.2).",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    configure_model_parser(model)

    reproduce = sub.add_parser(
        "reproduce",
        help="regenerate a thesis result (long experiments; see docs/reproduction.md)",
        description=_text(
            "Run a named reproduction experiment: its trials, results.json and figures go into the "
            "output folder, and a table is printed. docs/reproduction.md cites these commands.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    reproduce.add_argument("name", nargs="?", metavar="NAME", help="experiment name (see --list)")
    reproduce.add_argument("--list", action="store_true", help="list the experiments and exit")
    reproduce.add_argument(
        "--out", metavar="DIR", help="output folder (default: runs/reproduce/<NAME> in the current directory)"
    )
    reproduce.add_argument(
        "--quick", action="store_true", help="a short version (seconds, not minutes) for smoke tests"
    )
    reproduce.set_defaults(handler=_cmd_reproduce)
    return parser


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ipcontrol.experiments.reproduce import experiments, get_experiment, run_experiment

    if args.list or not args.name:
        for exp in experiments().values():
            print(f"{exp.name:<20} {exp.thesis:<14} {exp.description}")
        return 0
    exp = get_experiment(args.name)
    out = Path(args.out) if args.out else Path("runs") / "reproduce" / exp.name
    _, table = run_experiment(exp.name, out, quick=args.quick)
    print(table)
    print(f"wrote {out / 'results.json'}")
    return 0


def _controller_names() -> tuple[str, ...]:
    from ipcontrol.controllers import controller_names

    return tuple(controller_names())


# ---------------------------------------------------------------------- run: configuration
def _override(config: TrialConfig, option: str, **changes: Any) -> TrialConfig:
    """Apply one option's changes and validate, naming the option in any error."""
    from ipcontrol.errors import InvalidChoice, InvalidValue

    new = config.replace(**changes)
    try:
        new.validate()
    except InvalidChoice:
        raise
    except InvalidValue as err:
        raise InvalidValue(f"{option}: {_one_line(err)}") from None
    return new


def resolve_config(args: argparse.Namespace) -> TrialConfig:
    """The trial configuration from the parsed ``run`` options (validated; no world loaded)."""
    import dataclasses

    from ipcontrol.errors import InvalidChoice
    from ipcontrol.experiments.io import read_config
    from ipcontrol.sim.config import SignalNoise, default_config
    from ipcontrol.world.worlds import TASKS

    base = read_config(args.config) if args.config else None
    task = args.task if args.task is not None else (base.task if base is not None else None)
    if task is None:
        raise UsageError(f"ipcontrol run: error: give a TASK ({', '.join(TASKS)}) or --config FILE")
    if task not in TASKS:
        raise InvalidChoice("task", task, TASKS)
    config = base.replace(task=task) if base is not None else default_config(task)
    simple = (
        ("--plant", "plant", args.plant),
        ("--controller", "controller", args.controller),
        ("--estimator", "estimator", args.estimator),
        ("--duration", "duration_s", args.duration),
        ("--seed", "seed", args.seed),
        ("--umbilical", "umbilical_n", args.umbilical),
        ("--mass-error", "mass_error", args.mass_error),
        ("--com-offset", "com_offset_m", args.com_offset),
        ("--initial-board-angle", "initial_board_angle_rad", args.initial_board_angle),
    )
    for option, field, value in simple:
        if value is not None:
            config = _override(config, option, **{field: value})
    if args.push:
        config = _override(config, "--push", pushes=tuple(args.push))
    if getattr(args, "hold", None):
        config = _override(config, "--hold", holds=tuple(args.hold))
    if config.controller == "mixing" and config.task == "seesaw" and base is None:
        from ipcontrol.experiments.seesaw import s1_defaults

        config = s1_defaults(config)
    if getattr(args, "controller_option", None):
        opts = dict(config.controller_options)
        opts.update(dict(args.controller_option))
        config = config.replace(controller_options=opts)
        if config.controller == "base":
            from ipcontrol.options import from_dict
            from ipcontrol.policies.base_pose.policy import BasePolicyOptions

            from_dict(BasePolicyOptions, opts)
    if getattr(args, "mass_error_scope", None):
        config = _override(config, "--mass-error-scope", mass_error_scope=args.mass_error_scope)
    rhc_flags = {
        "gain_scale_kp": (getattr(args, "gain_scale", None) or {}).get("kp"),
        "gain_scale_kd": (getattr(args, "gain_scale", None) or {}).get("kd"),
        "horizon": getattr(args, "horizon", None),
        "node_dt": getattr(args, "node_dt", None),
        "model": getattr(args, "model", None),
        "reduced_model": getattr(args, "reduced_model", None),
    }
    if any(v is not None for v in rhc_flags.values()):
        if config.controller != "rhc":
            raise UsageError(
                "ipcontrol run: error: --gain-scale, --horizon, --node-dt, --model, --reduced-model need --controller rhc"
            )
        from ipcontrol.options import from_dict
        from ipcontrol.tasks.bongo import BongoOptions

        opts = dict(config.controller_options)
        opts.update({k: v for k, v in rhc_flags.items() if v is not None})
        from_dict(BongoOptions, opts)
        config = config.replace(controller_options=opts)
    if getattr(args, "disable_adaptation", None):
        from ipcontrol.adaptation import check_adaptation_names

        if config.controller != "mixing":
            raise UsageError("ipcontrol run: error: --disable-adaptation needs --controller mixing")
        opts = dict(config.controller_options)
        opts["disable_adaptation"] = list(check_adaptation_names(args.disable_adaptation))
        config = config.replace(controller_options=opts)
    if args.zero_offset:
        offsets = dict(config.joint_zero_offsets_rad)
        offsets.update(dict(args.zero_offset))
        config = _override(config, "--zero-offset", joint_zero_offsets_rad=offsets)
    for name, ms in args.delay or ():
        signals = dict(config.signals)
        signals[name] = dataclasses.replace(signals.get(name, SignalNoise()), delay_ms=ms)
        config = _override(config, f"--delay {name}={ms:g}", signals=signals)
    return config.validate(_controller_names())


def check_world(config: TrialConfig, video: bool) -> None:
    """Load the trial's world: checks the physics options, every push target and (for
    ``video``) that an offscreen renderer can be created."""
    from ipcontrol.errors import InvalidValue, IPControlError
    from ipcontrol.experiments.io import with_source
    from ipcontrol.world.world import World

    try:
        world = World.load(config.task, config.plant, config.physics)
    except IPControlError:
        raise
    except (ValueError, TypeError) as err:  # MuJoCo rejected the compiled physics options
        raise InvalidValue(f"physics options rejected by MuJoCo: {_one_line(err)}") from None
    for push in config.pushes:
        try:
            world.body_id(push.target)  # InvalidChoice lists the world's bodies and aliases
        except IPControlError as err:
            raise with_source(err, f"push target in {config.task}") from None
    if video:
        from ipcontrol.reports.video import check_rendering

        check_rendering(world)


# ---------------------------------------------------------------------- run: output
def _fmt(value: Any, spec: str, unit: str = "") -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return "n/a"
    return f"{value:{spec}}{unit}"


def format_summary(summary: dict[str, Any]) -> str:
    """A compact, human-readable summary (three lines)."""
    import math

    from ipcontrol.reports.figures import title_of

    g = summary.get
    angle = g("max_abs_board_angle_rad")
    deg = f" ({math.degrees(angle):.2f}°)" if isinstance(angle, int | float) and math.isfinite(angle) else ""
    head = title_of(summary)
    if g("duration_s") is not None:
        head += f" after {_fmt(g('duration_s'), '.3f', ' s')}"
    motion = (
        f"  max |board angle| {_fmt(angle, '.4f', ' rad')}{deg}"
        f"   max |roller x| {_fmt(g('max_abs_roller_x_m'), '.4f', ' m')}"
        f"   max |CoM x| {_fmt(g('max_abs_com_x_m'), '.4f', ' m')}"
    )
    timing = (
        f"  min CoP margin {_fmt(g('min_cop_margin_m'), '.4f', ' m')}"
        f"   control tick median {_fmt(g('control_tick_us_median'), '.0f', ' µs')}"
        f", p99 {_fmt(g('control_tick_us_p99'), '.0f', ' µs')}"
        f"   realtime factor {_fmt(g('realtime_factor'), '.2f')}"
    )
    return "\n".join((head, motion, timing))


def _cmd_run(args: argparse.Namespace, run_trial: RunTrial | None = None) -> int:
    from ipcontrol.experiments.output import check_out_dir, default_out_dir, save_trial

    config = resolve_config(args)
    check_world(config, args.video)
    out = Path(args.out) if args.out else default_out_dir(config)
    check_out_dir(out, args.overwrite)
    if run_trial is None:
        from ipcontrol.experiments.trial import run_trial as default_run_trial

        run_trial = default_run_trial
    progress = not args.quiet and sys.stderr.isatty() and config.duration_s >= PROGRESS_MIN_DURATION_S
    result = run_trial(config, progress=progress)
    try:
        files = save_trial(
            result, out, plots=not args.no_plots, video=args.video, overwrite=args.overwrite, progress=progress
        )
    except OSError as err:  # full disk, permissions: nothing was moved into the folder
        from ipcontrol.errors import InvalidValue

        where = f" {err.filename!r}" if err.filename else ""
        raise InvalidValue(f"cannot write the trial into {str(out)!r}:{where} {err.strerror or err}") from None
    if args.quiet:
        print(out)
    else:
        print(format_summary(dict(result.summary)))
        names = [str(f.relative_to(out)) for f in files]
        print(f"wrote {out}{os.sep}: {', '.join(names)}")
    return EXIT_OK


# ---------------------------------------------------------------------- view
def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is reachable (always assumed on macOS and Windows)."""
    env = os.environ if environ is None else environ
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def _launch_viewer(model: Any, data: Any) -> None:
    import mujoco.viewer

    mujoco.viewer.launch(model, data)


def _cmd_view(args: argparse.Namespace, launch: Callable[[Any, Any], None] | None = None) -> int:
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.world.world import World
    from ipcontrol.world.worlds import PLANTS, TASKS

    if args.task not in TASKS:
        raise InvalidChoice("task", args.task, TASKS)
    if args.plant not in PLANTS:
        raise InvalidChoice("plant", args.plant, PLANTS)
    if not has_display():
        raise UsageError(
            "ipcontrol view: error: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); run it in a "
            "graphical session, or use 'ipcontrol run --video' for an offscreen rendering"
        )
    world = World.load(args.task, args.plant)
    try:
        (launch or _launch_viewer)(world.model, world.new_data())
    except Exception as err:  # GLFW / display failures surface as assorted exceptions
        raise UsageError(f"ipcontrol view: error: cannot open the viewer: {_one_line(err)}") from None
    return EXIT_OK


# ---------------------------------------------------------------------- entry point
def _command_of(argv: Sequence[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None, *, run_trial: RunTrial | None = None) -> int:
    """Run the command line; returns the exit status.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).
        run_trial: replaces :func:`ipcontrol.sim.run_trial` (tests).
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    if _command_of(args_list) != "view":  # the viewer uses GLFW; everything else renders offscreen
        from ipcontrol.reports.gl import configure_gl_backend

        configure_gl_backend()
    from ipcontrol.errors import IPControlError

    args: argparse.Namespace | None = None
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(args_list)
        except SystemExit as done:  # --help, --version
            return int(done.code or 0) if not isinstance(done.code, str) else EXIT_USAGE
        if args.handler is _cmd_run:
            return _cmd_run(args, run_trial=run_trial)
        return int(args.handler(args))
    except UsageError as err:
        _error(str(err))
        return EXIT_USAGE
    except IPControlError as err:
        command = getattr(args, "command", None)
        _error(f"ipcontrol{' ' + command if command else ''}: error: {err}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        command = getattr(args, "command", None)
        _error("ipcontrol: interrupted" + ("; nothing was written" if command == "run" else ""))
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `ipcontrol run ... | head -1`: the files are already written
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _error(message: str) -> None:
    print(_one_line(message), file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
