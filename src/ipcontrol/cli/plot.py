"""``ipcontrol plot RUN_DIR``: the plots of a recorded trial, from its folder, without
simulating again."""

from __future__ import annotations

import argparse

from ipcontrol.cli.args import EXIT_OK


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
    from ipcontrol.cli._runs import out_path, replaced_folder
    from ipcontrol.experiments.output import PLOTS_DIR, check_out_dir, staged_output
    from ipcontrol.experiments.run_folder import read_run
    from ipcontrol.reports.figures import events_of
    from ipcontrol.reports.plots import plot_trial

    out = out_path("plot", args.out)
    if out is not None:
        check_out_dir(out, args.overwrite)
    run = read_run(args.run_dir)
    dest = out if out is not None else run.path / PLOTS_DIR
    if out is None:
        with replaced_folder(dest) as stage:
            written = plot_trial(run.trace, run.summary, stage, events_of(run.config))
    else:
        with staged_output(dest, args.overwrite) as stage:
            written = plot_trial(run.trace, run.summary, stage, events_of(run.config))
    if not written:
        print(f"{run.path}: nothing to plot (the trace has none of the plotted columns)")
        return EXIT_OK
    print(f"wrote {dest}: {', '.join(p.name for p in written)}")
    return EXIT_OK
