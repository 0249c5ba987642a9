"""``ipcontrol compare RUN_DIR...``: recorded trials overlaid (plots and a summary
table), from their folders, without simulating again."""

from __future__ import annotations

import argparse

from ipcontrol.cli.args import EXIT_OK, UsageError

DEFAULT_OUT = "runs/compare"
"""Output folder when ``--out`` is not given (relative to the current directory)."""


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "compare",
        help="overlay recorded trial folders: plots and a summary table (no simulation)",
        description="Overlay two or more trial folders written by 'ipcontrol run': one PNG per plot "
        "(board, positions, cop; one colour per run, each run's failure marked) and compare.md with "
        "the summaries side by side, written into --out (default runs/compare; a non-empty folder needs "
        "--overwrite, which replaces the files of the same names and keeps others). The table is also "
        "printed.",
        allow_abbrev=False,
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="trial folders (at least two)")
    p.add_argument("--out", metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty output folder")
    p.set_defaults(handler=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ipcontrol.cli._runs import out_path, write_errors
    from ipcontrol.experiments.output import check_out_dir, staged_output
    from ipcontrol.experiments.run_folder import read_run
    from ipcontrol.reports.compare import ComparedRun, format_table, summary_table, write_comparison

    if len(args.run_dirs) < 2:
        raise UsageError("ipcontrol compare: error: give at least two RUN_DIRs to compare")
    out = out_path("compare", args.out) or Path(DEFAULT_OUT)
    check_out_dir(out, args.overwrite)
    folders = [read_run(d) for d in args.run_dirs]
    labels = [f.label for f in folders]
    if len(set(labels)) < len(labels):  # same folder names under different parents: use the paths given
        labels = [str(d) for d in args.run_dirs]
    runs = [ComparedRun(label, f.trace, f.summary) for label, f in zip(labels, folders, strict=True)]
    with write_errors(out), staged_output(out, args.overwrite) as stage:
        written = write_comparison(runs, stage)
    print(format_table(summary_table(runs)))
    print(f"wrote {out}: {', '.join(p.name for p in written)}")
    return EXIT_OK
