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
        ("--duration", "duration_s", args.duration),
        ("--seed", "seed", args.seed),
        ("--umbilical", "umbilical_n", args.umbilical),
        ("--mass-error", "mass_error", args.mass_error),
        ("--com-offset", "com_offset_m", args.com_offset),
        ("--model-from", "model_from", getattr(args, "model_from", None)),
        ("--calibration-from", "calibration_from", getattr(args, "calibration_from", None)),
        ("--initial-board-angle", "initial_board_angle_rad", args.initial_board_angle),
        ("--roller-sensing-error", "roller_sensing_error_s2", getattr(args, "roller_sensing_error", None)),
        ("--joint-velocity-cutoff", "joint_velocity_cutoff_hz", getattr(args, "joint_velocity_cutoff", None)),
        ("--robot", "robot", _robot_key(getattr(args, "robot", None))),
        ("--torque-scale-error", "torque_scale_error", getattr(args, "torque_scale_error", None)),
        ("--control-deadline", "control_deadline_s", getattr(args, "control_deadline", None)),
    )
    for option, field, value in simple:
        if value is not None:
            config = _override(config, option, **{field: value})
    # the estimator and its observation model together (each alone may be refused)
    estimator = {
        field: value
        for field, value in (
            ("estimator", args.estimator),
            ("observation_model", getattr(args, "observation_model", None)),
        )
        if value is not None
    }
    if estimator:
        option = " ".join(
            o for o, f in (("--estimator", "estimator"), ("--observation-model", "observation_model")) if f in estimator
        )
        config = _override(config, option, **estimator)
    if args.push:
        config = _override(config, "--push", pushes=tuple(args.push))
    if getattr(args, "fault", None):
        config = _override(config, "--fault", faults=tuple(args.fault))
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
    config = config.validate(_controller_names())
    from_file = f"{args.config}: " if args.config else ""
    check_events(
        config,
        push_source="--push " if args.push else from_file + "push ",
        hold_source="--hold " if getattr(args, "hold", None) else from_file + "hold ",
    )
    return config


def check_events(config: TrialConfig, push_source: str = "push ", hold_source: str = "hold ") -> None:
    """Every push and hold must start within the trial (one that starts at or after its
    end would silently do nothing); ``*_source`` starts the message."""
    from ipcontrol.errors import InvalidValue

    end = config.duration_s
    events = [(push_source, p.target, p.start_s) for p in config.pushes]
    events += [(hold_source, h.target, h.start_s) for h in config.holds]
    for source, target, start in events:
        if start >= end:
            raise InvalidValue(
                f"{source}{target}: starts at {start:g} s, not before the trial ends at {end:g} s "
                f"(START_S must be in [0, {end:g}); or give a longer --duration)"
            )


def trace_step(config: TrialConfig, rate_hz: float | None) -> int:
    """Control ticks per recorded trace row for ``--trace-rate`` (1: every tick).

    Raises:
        InvalidValue: the rate is not positive and finite, exceeds the control rate, or
            does not divide it.
    """
    import math

    from ipcontrol.errors import InvalidValue

    if rate_hz is None:
        return 1
    control = config.control_rate_hz
    lowest = 1.0 / config.duration_s  # one row per trial, besides the last
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= control):
        raise InvalidValue(f"--trace-rate must be a rate in (0, {control:g}] Hz (the control rate), got {rate_hz!r}")
    if rate_hz < lowest * (1 - 1e-9):
        raise InvalidValue(
            f"--trace-rate {rate_hz:g} Hz is below one row per trial of {config.duration_s:g} s; "
            f"valid: [{lowest:g}, {control:g}] Hz"
        )
    step = round(control / rate_hz)
    if abs(control / step - rate_hz) > 1e-9 * control:
        raise InvalidValue(
            f"--trace-rate {rate_hz:g} Hz does not divide the control rate {control:g} Hz; "
            f"e.g. {control / max(step, 1):g} or {control / (step + 1):g}"
        )
    return step


def check_out_arg(out: str | None, option: str = "--out") -> None:
    """An explicitly given output path must not be empty (it would mean the default)."""
    from ipcontrol.errors import InvalidValue

    if out is not None and not out.strip():
        raise InvalidValue(f"{option} is empty; give a path, or leave {option} out for the default")


def _robot_key(robot: str | None) -> str | None:
    """``--robot``: a shipped name as given, a description file as its absolute path
    (so the written config.toml re-runs from any folder)."""
    from pathlib import Path

    if robot is None or ("/" not in robot and not robot.endswith(".toml")):
        return robot
    return str(Path(robot).resolve())


def check_world(config: TrialConfig, video: bool) -> None:
    """Load the trial's world: checks the physics options, every push target and (for
    ``video``) that an offscreen renderer can be created."""
    from ipcontrol.errors import InvalidValue, IPControlError
    from ipcontrol.experiments.io import with_source
    from ipcontrol.world.world import World

    try:
        world = World.load(config.task, config.plant, config.physics, robot=config.robot)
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


def _seconds(value: float) -> str:
    """``3.0 s``, ``12.5 s``, ``0.05 s``: one decimal from a second up, three digits below."""
    return f"{value:.1f} s" if abs(value) >= 1 else f"{value:.3g} s"


def outcome_line(summary: dict[str, Any]) -> str:
    """What was simulated and how it ended: ``balanced for 3.0 s`` (it had not fallen
    when the trial ended), or ``failed: foot_slipped at 0.002 s of 2 s``."""
    g = summary.get
    raw = g("duration_s")
    duration = float(raw) if isinstance(raw, int | float) and not isinstance(raw, bool) else None
    failure = g("failure")
    if g("balanced", failure is None) and not failure:
        return f"balanced for {_seconds(duration)}" if duration is not None else "balanced"
    t = g("failure_time_s")
    text = f"failed: {failure or 'failure'}"
    if isinstance(t, int | float) and not isinstance(t, bool):
        text += f" at {float(t):.3f} s"
    if duration is not None:
        text += f" of {duration:g} s"
    return text


def format_summary(summary: dict[str, Any]) -> str:
    """A compact, human-readable summary (three lines): the trial and
    :func:`outcome_line` (ending with the non-zero fault counts when there are any),
    the largest excursions, the margins and timing."""
    import math

    g = summary.get
    angle = g("max_abs_board_angle_rad")
    deg = f" ({math.degrees(angle):.2f}°)" if isinstance(angle, int | float) and math.isfinite(angle) else ""
    parts = [str(summary[k]) for k in ("task", "controller", "plant") if g(k) is not None]
    if g("seed") is not None:
        parts.append(f"seed {g('seed')}")
    head = f"{' · '.join(parts) or 'trial'} — {outcome_line(summary)}"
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
    faults = {k: v for k, v in (g("faults") or {}).items() if v}
    if faults:  # the first line says so when any fault count is non-zero
        head += "   faults: " + ", ".join(f"{k} {v}" for k, v in sorted(faults.items()))
    return "\n".join((head, motion, timing))


def _cmd_run(args: argparse.Namespace, run_trial: RunTrial | None = None) -> int:
    from ipcontrol.experiments.output import check_out_dir, default_out_dir, save_trial

    check_out_arg(args.out)
    config = resolve_config(args)
    step = trace_step(config, getattr(args, "trace_rate", None))
    check_world(config, args.video)
    out = Path(args.out) if args.out is not None else default_out_dir(config)
    check_out_dir(out, args.overwrite)
    if run_trial is None:
        from ipcontrol.experiments.trial import run_trial as default_run_trial

        run_trial = default_run_trial
    from ipcontrol.tasks.known_limits import known_limit

    limit = known_limit(config.controller, config.task)
    if limit is not None and not args.quiet:
        print(f"note: {limit}", flush=True)
    progress = not args.quiet and sys.stderr.isatty() and config.duration_s >= PROGRESS_MIN_DURATION_S
    result = run_trial(config, progress=progress)
    if step > 1:
        import dataclasses

        summary = {**result.summary, "trace_rate_hz": config.control_rate_hz / step}
        result = dataclasses.replace(result, trace=result.trace.decimated(step), summary=summary)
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
