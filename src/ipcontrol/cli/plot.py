"""``ipcontrol plot RUN_DIR``: the plots of a recorded trial, from its folder, without
simulating again."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from ipcontrol.cli.args import EXIT_OK

if TYPE_CHECKING:
    from ipcontrol.experiments.run_folder import RunFolder


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "plot",
        help="redraw the plots of a recorded trial folder (no simulation)",
        description="Redraw the PNG plots of a trial folder written by 'ipcontrol run' from its trace.parquet, "
        "summary.json and config.toml (pushes and holds shaded, the failure marked), without simulating. "
        "By default they replace RUN_DIR/plots/ as a whole; with --out DIR they go there instead (a non-empty "
        "DIR needs --overwrite, which replaces the PNGs of the same names and keeps other files).",
        allow_abbrev=False,
    )
    p.add_argument(
        "run_dir", metavar="RUN_DIR", help="a trial folder (holding config.toml, trace.parquet, summary.json)"
    )
    p.add_argument("--out", metavar="DIR", help="write the PNGs into DIR instead of RUN_DIR/plots")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty --out DIR")
    p.set_defaults(handler=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from ipcontrol.cli._runs import out_path, write_errors
    from ipcontrol.experiments.output import PLOTS_DIR, check_out_dir
    from ipcontrol.experiments.run_folder import read_run

    out = out_path("plot", args.out)
    if out is not None:
        check_out_dir(out, args.overwrite)
    run = read_run(args.run_dir)
    dest = out if out is not None else run.path / PLOTS_DIR
    with write_errors(dest):
        written = _write(run, dest, out is None, args.overwrite)
    if not written:
        print(f"{run.path}: nothing to plot (the trace has none of the plotted columns)")
        return EXIT_OK
    print(f"wrote {dest}: {', '.join(p.name for p in written)}")
    return EXIT_OK


def _write(run: RunFolder, dest: Path, whole: bool, overwrite: bool) -> list[Path]:
    """Plot ``run`` into ``dest``: replacing the folder ``whole``, or file by file."""
    from ipcontrol.cli._runs import replaced_folder
    from ipcontrol.experiments.output import staged_output
    from ipcontrol.reports.figures import events_of
    from ipcontrol.reports.plots import plot_trial

    with replaced_folder(dest) if whole else staged_output(dest, overwrite) as stage:
        written = plot_trial(run.trace, run.summary, stage, events_of(run.config))
    return [dest / p.name for p in written]
