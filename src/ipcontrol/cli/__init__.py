"""The ``ipcontrol`` command line (see docs/cli.md).

Commands:

``ipcontrol run TASK [options]``
    Simulate one trial and write its folder: ``config.toml``, ``trace.parquet``,
    ``summary.json``, ``plots/*.png`` and, with ``--video``, ``video.mp4``.
``ipcontrol view TASK [--plant P]``
    Open MuJoCo's interactive viewer on a task world.
``ipcontrol options CONTROLLER [--json]``
    List every option of a controller (the keys of ``run --set``).
``ipcontrol model ...``, ``ipcontrol reproduce ...``
    A reduced linear model of a task; a named reproduction experiment.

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
import importlib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ipcontrol.cli.args import (
    EXIT_INTERNAL as EXIT_INTERNAL,
)
from ipcontrol.cli.args import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    UsageError,
    _delay,
    _fault,
    _gain_scale,
    _hold,
    _joint_offset,
    _number,
    _one_line,
    _Parser,
    _push,
    _rock,
    _seed,
    add_robot_argument,
)
from ipcontrol.cli.env import RENDERING_COMMANDS as RENDERING_COMMANDS
from ipcontrol.cli.env import _check_leading_options, _choose_gl_backend
from ipcontrol.cli.env import check_display as check_display
from ipcontrol.cli.env import command_of as command_of
from ipcontrol.cli.env import renders as renders
from ipcontrol.cli.run import PROGRESS_MIN_DURATION_S as PROGRESS_MIN_DURATION_S
from ipcontrol.cli.run import RunTrial, _cmd_run
from ipcontrol.cli.run import check_world as check_world
from ipcontrol.cli.run import format_summary as format_summary
from ipcontrol.cli.run import resolve_config as resolve_config
from ipcontrol.cli.sweep import _positive_int as _workers


# ---------------------------------------------------------------------- parser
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
        "--fault",
        metavar="SIGNAL:KIND:START_S:DURATION_S[:CHANNEL[:MAGNITUDE]]",
        type=_fault,
        action="append",
        help="inject a fault (repeatable; docs/faults.md): SIGNAL a sensor signal group (as for --delay) with "
        "KIND nan, freeze, spike or dropout (reads zero), or actuator with KIND half_limit (the joint's torque "
        "limit halved); from START_S [s] for DURATION_S [s] (0: one tick); CHANNEL a joint name or a channel "
        "index (default: every channel; required for actuator); MAGNITUDE a spike's size in the signal's unit; "
        "e.g. plate_force:dropout:2:0.05, imu_orientation:freeze:2:0.02, joint_pos:nan:2:0.01:left_knee",
    )
    run.add_argument(
        "--control-deadline",
        metavar="SECONDS",
        type=_number("a time in seconds"),
        help="the control tick's deadline (estimate + controller, monotonic clock): ticks past it are counted "
        "as faults deadline_overrun; in [0, 3600] (default: the control period)",
    )
    run.add_argument(
        "--torque-scale-error",
        metavar="FRACTION",
        type=_number("a fraction"),
        help="every joint's torque output scaled by a seeded uniform factor in [1-FRACTION, 1+FRACTION] "
        "drawn per joint (like --mass-error), FRACTION in [0, 0.5] (default: 0)",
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
        "--rock",
        metavar="N",
        type=_rock,
        help="seesaw, mixing controller: rock the plank from stop to stop N times (1..50): the desired CoM over "
        "the pivot and back at a pace the controller sets (docs/policy_mixing.md, Rocking)",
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
        help="shorthand for the base policy's gains, for every controller with gains.Kp or base.gains.Kp "
        "(base, rhc): Kp times X, Ks times Y/sqrt(X) (the modal damping 2·Ks·sqrt(k m) times Y; Fig. 6.5), "
        "applied after --set",
    )
    run.add_argument(
        "--model",
        choices=("linear", "relinearize", "library"),
        default=None,
        help="shorthand for --set task_model.kind=K, for every controller with task_model.kind (rhc): linear "
        "(one reduced model), relinearize (SQP over relinearizations at the predicted states), library (SQP over "
        "an LWR library of models)",
    )
    run.add_argument(
        "--com-offset",
        metavar="M",
        type=_number("a distance in metres"),
        help=f"lateral offset added to the controller's CoM estimate [m], in [-0.2, 0.2] (default: {d.com_offset_m:g})",
    )
    run.add_argument(
        "--roller-sensing-error",
        metavar="C",
        type=_number("a number in s²"),
        help="force-plate roller-position error per unit of roller lateral acceleration [s²], in [-1, 1] "
        f"(bongo; §6.4: the plate's CoP x reads x + C·ẍ, sampled at 200 Hz) (default: {d.roller_sensing_error_s2:g})",
    )
    run.add_argument(
        "--joint-velocity-cutoff",
        metavar="HZ",
        type=_number("a frequency in Hz"),
        help="first-order low-pass on the measured joint velocities in the estimator, its cutoff [Hz], "
        f"in (0, 10000]; 0: off (default: {d.joint_velocity_cutoff_hz:g})",
    )
    run.add_argument(
        "--model-from",
        metavar="DIR",
        help="the controller's model takes the link inertias identified in DIR "
        "('ipcontrol calibrate inertial --out DIR') instead of the true or perturbed ones",
    )
    run.add_argument(
        "--calibration-from",
        metavar="DIR|nominal",
        help="the leg and foot load cells carry the seed's drawn errors (§5.2) and the controller reads them "
        "through the fits in DIR ('ipcontrol calibrate joint-load|foot-load --seed N --out DIR', N the trial's "
        "--seed), or uncalibrated "
        "('nominal'); default: readings in calibrated units",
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
        "--set",
        metavar="KEY=VALUE",
        action="append",
        dest="set",
        help="set one option of the controller (repeatable): KEY a dotted key of 'ipcontrol options "
        "CONTROLLER' (e.g. balance.kp=10 for mixing, gains.Kp=20 for base, rhc.horizon=8 for rhc), VALUE "
        "a TOML value (12, 0.5, true, [1, 2], \"text\") or a bare word. 'run seesaw --controller mixing' "
        "takes the settings of scenario S1 of thesis §6.1 (S2/S3's with --hold or a push on the plank) "
        "and the hardware's troubles, unless --config is given",
    )
    run.add_argument(
        "--estimator",
        metavar="NAME",
        help=f"state estimator: {', '.join(ESTIMATORS)} (default: {d.estimator}); learned: the plate's roller "
        "reading through a learned observation model (--observation-model), no-roller-sensor: the roller from "
        "the foot loads and the plank's inertia (§6.4.1)",
    )
    run.add_argument(
        "--observation-model",
        metavar="DIR",
        help="the observation model folder of --estimator learned ('ipcontrol observation-model --out DIR')",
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
    run.add_argument(
        "--trace-rate",
        metavar="HZ",
        type=_number("a rate in hertz"),
        help="record the trace at HZ rows per simulated second (every control_rate/HZ-th tick, and the "
        f"last one); HZ must divide the control rate (default: every tick, {d.control_rate_hz:g} Hz)",
    )
    run.add_argument("--no-plots", action="store_true", help="do not write plots/*.png")
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar and no summary: print only the output folder",
    )
    add_robot_argument(run)
    run.set_defaults(handler=_cmd_run)

    view = sub.add_parser(
        "view",
        help="open MuJoCo's interactive viewer on a task world, or replay a trial folder in it",
        description=_text(
            "Open MuJoCo's interactive viewer on a task world at its stance. The humanoid is "
            "unactuated there (no controller), so it sags once the simulation is unpaused.",
            "With a trial folder (RUN_DIR, written by 'ipcontrol run') it replays the recorded trial: "
            "Space plays / pauses, Right / Left step one recorded row, Page Down / Page Up skip a "
            "second, Home / End jump to the ends, '.' / ',' play faster / slower.",
            "Needs a display (DISPLAY or WAYLAND_DISPLAY); without one the command prints one line "
            "and exits with status 2.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    view.add_argument(
        "task",
        metavar="TASK|RUN_DIR",
        help=f"task world ({', '.join(TASKS)}), or a trial folder to replay (play, pause, scrub)",
    )
    view.add_argument(
        "--plant", metavar="PLANT", default="ideal", help=f"plant fidelity: {', '.join(PLANTS)} (default: ideal)"
    )
    add_robot_argument(view)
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
    __import__("ipcontrol.cli.switching", fromlist=["add_parser"]).add_parser(sub)

    reproduce = sub.add_parser(
        "reproduce",
        help="regenerate a thesis result (long experiments; see docs/reproduction.md)",
        description=_text(
            "Run a named reproduction experiment: it runs its trials, writes results.json (every number "
            "it reports, and the files it wrote) and the figures and tables it makes into the output folder, "
            "and prints a table. docs/reproduction.md cites these commands.",
            "Output folder: created if missing; a non-empty one is refused unless --overwrite.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    reproduce.add_argument("name", nargs="?", metavar="NAME", help="experiment name (see --list)")
    reproduce.add_argument("--list", action="store_true", help="list the experiments and exit")
    reproduce.add_argument(
        "--all", action="store_true", help="run every experiment, each into OUT/NAME (default OUT: runs/reproduce)"
    )
    reproduce.add_argument(
        "--out", metavar="DIR", help="output folder (default: runs/reproduce/<NAME> in the current directory)"
    )
    reproduce.add_argument(
        "--quick",
        action="store_true",
        help="a short version (seconds, not minutes) for smoke tests where the experiment has one (fewer, "
        "shorter trials; the same results.json keys, not the documented numbers); the others run in full",
    )
    reproduce.add_argument(
        "--overwrite", action="store_true", help="allow a non-empty output folder (its results.json is replaced)"
    )
    reproduce.add_argument(
        "--workers",
        metavar="N",
        type=_workers,
        help="run an experiment's trials on N local worker processes (default: 1; the bongo items 2)",
    )
    reproduce.set_defaults(handler=_cmd_reproduce)

    options = sub.add_parser(
        "options",
        help="list every option of a controller (the keys of 'run --set')",
        description=_text(
            "List every option of a controller: its dotted key (as 'ipcontrol run --set KEY=VALUE' takes it), "
            "type, default, unit, valid range and one line of documentation, as an aligned table or, with "
            "--json, a JSON list of objects.",
            f"Controllers: {controllers}.",
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    options.add_argument("controller", metavar="CONTROLLER", help=f"controller: {controllers}")
    options.add_argument("--json", action="store_true", help="print a JSON list of objects instead of a table")
    options.set_defaults(handler=_cmd_options)
    importlib.import_module("ipcontrol.cli.plot").add_parser(sub)
    importlib.import_module("ipcontrol.cli.render").add_parser(sub)
    importlib.import_module("ipcontrol.cli.compare").add_parser(sub)
    importlib.import_module("ipcontrol.cli.report").add_parser(sub)
    importlib.import_module("ipcontrol.cli.sweep").add_parser(sub)
    importlib.import_module("ipcontrol.cli.robots").add_parser(sub)
    importlib.import_module("ipcontrol.cli.calibrate").add_parser(sub)
    importlib.import_module("ipcontrol.cli.observation").add_parser(sub)
    return parser


def _cmd_options(args: argparse.Namespace) -> int:
    from ipcontrol.cli.controller_options import format_options, options_class, options_json
    from ipcontrol.options import describe

    infos = describe(options_class(args.controller))
    print(options_json(infos) if args.json else format_options(infos))
    return EXIT_OK


def _cmd_reproduce(args: argparse.Namespace) -> int:

    from ipcontrol.cli.run import check_out_arg
    from ipcontrol.experiments.output import check_out_dir
    from ipcontrol.experiments.reproduce import experiments, get_experiment, run_experiment

    if getattr(args, "all", False) and not args.list:
        return importlib.import_module("ipcontrol.cli.reproduce_all").run_all(args)
    if args.list:
        if args.name is not None:
            raise UsageError(
                f"ipcontrol reproduce: error: --list takes no NAME (got {args.name!r}); "
                "run 'ipcontrol reproduce --list' or 'ipcontrol reproduce NAME'"
            )
        for exp in experiments().values():
            print(f"{exp.name:<20} {exp.thesis:<14} {exp.description}")
        return 0
    if args.name is None:
        raise UsageError(
            "ipcontrol reproduce: error: give an experiment NAME (see 'ipcontrol reproduce --list'): "
            + ", ".join(experiments())
        )
    exp = get_experiment(args.name)
    check_out_arg(args.out)
    out = Path(args.out) if args.out is not None else Path("runs") / "reproduce" / exp.name
    check_out_dir(out, getattr(args, "overwrite", False))
    _, table = run_experiment(exp.name, out, quick=args.quick, workers=args.workers)
    print(table)
    print(f"wrote {out / 'results.json'}")
    return 0


def _controller_names() -> tuple[str, ...]:
    from ipcontrol.controllers import controller_names

    return tuple(controller_names())


# ---------------------------------------------------------------------- view
def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is reachable (always assumed on macOS and Windows)."""
    env = os.environ if environ is None else environ
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def _launch_viewer(model: Any, data: Any) -> None:
    check_display()
    import mujoco.viewer

    mujoco.viewer.launch(model, data)


def _cmd_view(args: argparse.Namespace, launch: Callable[[Any, Any], None] | None = None) -> int:
    from ipcontrol.cli.view_run import is_run_argument, view_run
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.world.world import World
    from ipcontrol.world.worlds import PLANTS, TASKS

    if is_run_argument(args.task):
        return view_run(args, has_display)
    if args.task not in TASKS:
        raise InvalidChoice("task", args.task, TASKS)
    if args.plant not in PLANTS:
        raise InvalidChoice("plant", args.plant, PLANTS)
    if not has_display():
        raise UsageError(
            "ipcontrol view: error: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); run it in a "
            "graphical session, or use 'ipcontrol run --video' for an offscreen rendering"
        )
    world = World.load(args.task, args.plant, robot=getattr(args, "robot", None))
    try:
        (launch or _launch_viewer)(world.model, world.new_data())
    except UsageError:
        raise
    except Exception as err:  # GLFW / display failures surface as assorted exceptions
        raise UsageError(f"ipcontrol view: error: cannot open the viewer: {_one_line(err)}") from None
    return EXIT_OK


# ---------------------------------------------------------------------- entry point
def main(argv: Sequence[str] | None = None, *, run_trial: RunTrial | None = None) -> int:
    """Run the command line; returns the exit status.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).
        run_trial: replaces :func:`ipcontrol.run_trial` (tests).
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    try:
        _check_leading_options(args_list)
        _choose_gl_backend(args_list)
    except UsageError as err:
        _error(str(err))
        return EXIT_USAGE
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
