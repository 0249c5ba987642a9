"""``ipcontrol run``: the trial configuration from the options, the checks made
before the trial, the trial and its folder, and the printed summary."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ipcontrol.cli.args import EXIT_OK, UsageError, _one_line

if TYPE_CHECKING:
    from ipcontrol.sim.config import TrialConfig
    from ipcontrol.sim.result import TrialResult

PROGRESS_MIN_DURATION_S = 2.0
"""Trials at least this long (simulated; the loop runs at about real time) get a
progress bar, when stderr is a terminal."""

RunTrial = Callable[..., "TrialResult"]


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
    """The trial configuration from the parsed ``run`` options (validated; no world loaded).

    The controller's options are resolved here (``--set``, ``--gain-scale``, ``--model``
    against its options class: :func:`~ipcontrol.cli.controller_options.resolve_controller_options`)
    and written back in full; ``run seesaw --controller mixing`` without ``--config``
    starts from the seesaw task's scenario settings
    (:func:`ipcontrol.experiments.seesaw.mixing_defaults`)."""
    import dataclasses

    from ipcontrol.cli.controller_options import resolve_controller_options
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
    if getattr(args, "mass_error_scope", None):
        config = _override(config, "--mass-error-scope", mass_error_scope=args.mass_error_scope)
    if config.controller not in _controller_names():
        raise InvalidChoice("controller", config.controller, _controller_names())
    if base is not None and config.controller != base.controller:
        # the file's controller options are another controller's: this one's defaults
        config = config.replace(controller_options={})
    rock = getattr(args, "rock", None)
    if rock is not None and (config.task != "seesaw" or config.controller != "mixing"):
        raise UsageError(
            "ipcontrol run: error: --rock needs the seesaw and the mixing controller (run seesaw --controller mixing --rock N)"
        )
    if config.controller == "mixing" and config.task == "seesaw" and (base is None or rock is not None):
        from ipcontrol.experiments.seesaw import mixing_defaults
        from ipcontrol.experiments.seesaw_rock import rocking_config

        config = mixing_defaults(config, rock=rock) if base is None else config
        if rock is not None:
            config = rocking_config(config, rock, duration_s=args.duration)
    config = resolve_controller_options(
        config, args.set or (), gain_scale=getattr(args, "gain_scale", None), model=getattr(args, "model", None)
    )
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
