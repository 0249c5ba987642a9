"""``ipcontrol sweep FILE.toml``: many trials from one sweep file (see docs/cli.md).

Each run of the file (:func:`ipcontrol.experiments.sweep_spec.expand`) becomes the
argument list of ``ipcontrol run`` -- ``duration = 3.0`` is ``--duration=3.0``,
``push = [...]`` one ``--push`` per string, ``set.gains.Kp = 20`` is
``--set=gains.Kp=20`` -- and is resolved exactly as ``ipcontrol run`` resolves its
options (:func:`ipcontrol.cli.run.resolve_config`), world checks included.  Every run
is checked before the first one starts: a bad value anywhere is one line naming the
file, the run and the option, exit status 2, nothing written.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ipcontrol.cli.args import EXIT_INTERRUPTED, EXIT_OK, UsageError, _one_line

if TYPE_CHECKING:
    from ipcontrol.experiments.sweep import SweepRun
    from ipcontrol.experiments.sweep_spec import Point, SweepSpec

EXIT_INCOMPLETE = 3
"""Exit status of a sweep some of whose runs were lost (their workers died)."""

_NOT_IN_SWEEP = {
    "out": "the sweep's folder is 'ipcontrol sweep --out'",
    "overwrite": "a sweep never overwrites; use --resume",
    "video": "a sweep renders no videos; 'ipcontrol run --config RUN/config.toml --video' renders one",
    "no_plots": "each run's plots are '[sweep] run_plots = true|false'",
    "quiet": "use 'ipcontrol sweep --quiet'",
    "handler": "",
    "help": "",
}


def _positive_int(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if not 1 <= value <= 1024:
        raise argparse.ArgumentTypeError(f"expected an integer in [1, 1024], got {text!r}")
    return value


def add_parser(sub: Any) -> None:
    """Register ``ipcontrol sweep``."""
    import textwrap

    fmt = argparse.RawDescriptionHelpFormatter
    text = "\n\n".join(
        textwrap.fill(p, 79)
        for p in (
            "Run every trial of a sweep file: a TOML file whose top-level keys are 'ipcontrol run' options "
            "(task, controller, duration, push, ...; 'set.KEY' the controller's options), 'seeds' a list of "
            "seeds, each [grid] key a list of values crossed with the others, and [random] keys drawn "
            "'draws' times (uniform, loguniform, integers, choice). See docs/cli.md.",
            "The output folder gets sweep.json (the runs), sweep.log, runs/<id>/ (each trial's folder), "
            "results.parquet (one row per run) and plots/ (success rate, envelope). Run folders appear "
            "complete or not at all; --resume runs exactly the runs without one.",
        )
    )
    parser = sub.add_parser(
        "sweep",
        help="run a grid / random sweep of trials (seeds × options) and tabulate them",
        description=text,
        epilog=textwrap.fill(
            "Exit status: 0 every run has its folder (balanced or not, or its trial raised: see error.json), "
            f"{EXIT_INCOMPLETE} some runs were lost (a worker died; --resume runs them), 2 bad input (one line, "
            "nothing written), 130 interrupted (the finished runs are kept; --resume runs the rest).",
            79,
        ),
        formatter_class=fmt,
        allow_abbrev=False,
    )
    parser.add_argument("file", metavar="FILE.toml", help="the sweep file")
    parser.add_argument(
        "--workers", metavar="N", type=_positive_int, default=1, help="parallel workers, in [1, 1024] (default: 1)"
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a pool of worker processes on this machine (default); ray: Ray tasks",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="--backend ray: the cluster to connect to (ray.init(address=ADDR), e.g. 'auto' or host:6379); "
        "without it a local Ray of --workers CPUs is started",
    )
    parser.add_argument(
        "--resume", action="store_true", help="finish the sweep in --out: run the runs without a folder"
    )
    parser.add_argument("--out", metavar="DIR", help="output folder (default: runs/sweep-<FILE's stem>)")
    parser.add_argument("--dry-run", action="store_true", help="check every run and list them; run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary: print only the folder")
    parser.set_defaults(handler=_cmd_sweep, run_parser=sub.choices["run"])


# ---------------------------------------------------------------------- points to configs
def _run_actions(run_parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in run_parser._actions}


def _toml_value(value: Any) -> str:
    """One TOML value on one line (what ``--set KEY=VALUE`` reads)."""
    import json
    import math

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return json.dumps(str(value), ensure_ascii=False)


def _flag_value(key: str, value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    raise UsageError(f"{key}: expected one value (a number or a string), got {value!r}")


def point_argv(
    options: Mapping[str, Any], seed: int, actions: Mapping[str, argparse.Action], base_dir: str
) -> list[str]:
    """The ``ipcontrol run`` arguments of one run's options (see the module docstring).

    Raises:
        UsageError: a key that is not a run option, or a value of the wrong shape.
    """
    argv: list[str] = []
    sets: list[str] = []
    valid = sorted(k for k in actions if k not in _NOT_IN_SWEEP and k not in ("seed",))
    for key, value in options.items():
        if key.startswith("set."):
            sets.append(f"--set={key[4:]}={_toml_value(value)}")
            continue
        if _NOT_IN_SWEEP.get(key):
            raise UsageError(f"{key} is not a sweep key: {_NOT_IN_SWEEP[key]}")
        action = actions.get(key)
        if action is None or key in _NOT_IN_SWEEP:
            raise UsageError(f"unknown key {key!r}; valid keys: seeds, set.KEY, {', '.join(valid)}")
        if key == "task":
            argv.insert(0, _flag_value(key, value))
            continue
        flag = max(action.option_strings, key=len)
        if key == "config":
            path = Path(_flag_value(key, value))
            argv.append(f"{flag}={path if path.is_absolute() else Path(base_dir) / path}")
        elif isinstance(action, argparse._AppendAction):
            values = value if isinstance(value, list) else [value]
            if isinstance(value, dict):
                values = [f"{k}={v}" for k, v in value.items()]
            argv += [f"{flag}={_flag_value(key, v)}" for v in values]
        else:
            argv.append(f"{flag}={_flag_value(key, value)}")
    return [*argv, *sets, f"--seed={seed}"]


def _describe(point: Point) -> str:
    shown = ", ".join(f"{k}={v!r}" for k, v in point.swept.items())
    return f"run {point.run_id} (seed {point.seed}{', ' + shown if shown else ''})"


def sweep_runs(
    spec: SweepSpec, run_parser: argparse.ArgumentParser, points: list[Point] | None = None
) -> list[SweepRun]:
    """The runs of a sweep file, each resolved as ``ipcontrol run`` would resolve it
    (``run_parser``: the ``ipcontrol run`` parser) and its world checked (push targets,
    physics options).

    Raises:
        UsageError, IPControlError: a bad run; the message names the file and the run.
    """
    from ipcontrol.cli.run import check_world, resolve_config
    from ipcontrol.errors import InvalidValue, IPControlError
    from ipcontrol.experiments.sweep import SweepRun
    from ipcontrol.experiments.sweep_spec import expand

    actions = _run_actions(run_parser)
    checked: set[tuple[Any, ...]] = set()
    runs = []
    for point in points if points is not None else expand(spec):
        where = f"{spec.source}: {_describe(point)}"
        try:
            args = run_parser.parse_args([*point_argv(point.options, point.seed, actions, spec.base_dir)])
            config = resolve_config(args)
            world_key = (config.task, config.plant, repr(config.physics), tuple(p.target for p in config.pushes))
            if world_key not in checked:
                check_world(config, video=False)
                checked.add(world_key)
        except UsageError as err:
            message = str(err).removeprefix("ipcontrol run: error: ").replace(" (see 'ipcontrol run --help')", "")
            raise UsageError(f"ipcontrol sweep: error: {where}: {message}") from None
        except IPControlError as err:
            raise InvalidValue(f"{where}: {_one_line(err)}") from None
        runs.append(SweepRun(point.run_id, config, point.swept))
    return runs


# ---------------------------------------------------------------------- the command
def _cmd_sweep(args: argparse.Namespace) -> int:
    from ipcontrol.experiments.output import check_out_dir
    from ipcontrol.experiments.sweep import run_sweep
    from ipcontrol.experiments.sweep_backends import ExecutionSettings
    from ipcontrol.experiments.sweep_spec import expand, load_spec

    if args.address is not None and args.backend != "ray":
        raise UsageError("ipcontrol sweep: error: --address applies to --backend ray")
    if args.out is not None and not args.out.strip():
        raise UsageError("ipcontrol sweep: error: --out is empty; give a folder")
    settings = ExecutionSettings(
        workers=args.workers, backend=args.backend, address=args.address, progress=False if args.quiet else None
    )
    spec = load_spec(args.file)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{Path(args.file).stem}"
    if not args.resume and not args.dry_run:
        check_out_dir(out)  # refused before the runs are resolved (one line, nothing written)
    points = expand(spec)
    runs = sweep_runs(spec, args.run_parser, points)
    if args.dry_run:
        for point in points:
            print(_describe(point))
        print(f"{len(runs)} runs; nothing was run")
        return EXIT_OK
    source = Path(args.file)
    try:
        report = run_sweep(
            runs,
            out,
            settings=settings,
            resume=args.resume,
            options=spec.options,
            plot_axes=spec.plot_axes,
            manifest={"source": str(source), "spec": source.read_text(encoding="utf-8")},
        )
    except KeyboardInterrupt:
        print(
            f"ipcontrol sweep: interrupted; the finished runs are in {out}{os.sep}{'runs'}; "
            f"'ipcontrol sweep {args.file} --resume --out {out}' runs the rest",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if args.quiet:
        print(out)
    else:
        print(format_report(report, settings))
    if report.lost:
        print(
            f"ipcontrol sweep: {len(report.lost)} runs lost (their workers died): {', '.join(report.lost[:10])}"
            f"{' ...' if len(report.lost) > 10 else ''}; 'ipcontrol sweep {args.file} --resume --out {out}' "
            "runs them",
            file=sys.stderr,
        )
        return EXIT_INCOMPLETE
    return EXIT_OK


def format_report(report: Any, settings: Any) -> str:
    """Two lines: the counts and the files written."""
    from ipcontrol.experiments.sweep import read_table

    table = read_table(report.out_dir).to_pydict()
    ok = [i for i, s in enumerate(table["status"]) if s == "ok"]
    balanced = sum(1 for i in ok if table.get("balanced", [None] * len(table["status"]))[i])
    head = (
        f"sweep: {report.total} runs ({report.ran} ran now, {report.skipped} already done): {balanced} balanced, "
        f"{len(ok) - balanced} fell, {len(report.failed)} raised, {len(report.lost)} lost; "
        f"{report.wall_s:.1f} s on {settings.workers} {settings.backend} worker{'s' if settings.workers > 1 else ''}"
    )
    plots = ", ".join(str(p.relative_to(report.out_dir)) for p in report.plots)
    files = f"wrote {report.out_dir}{os.sep}: results.parquet, sweep.json, sweep.log, runs/ ({len(ok)} with results)"
    return "\n".join((head, files + (f", {plots}" if plots else "")))
