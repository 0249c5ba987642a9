"""``ipcontrol report``: one HTML (and Markdown) report of the committed results
(:mod:`ipcontrol.reports.report`)."""

from __future__ import annotations

import argparse

from ipcontrol.cli.args import EXIT_OK

DEFAULT_OUT = "runs/report"
"""Output folder when ``--out`` is not given (relative to the current directory)."""
DEFAULT_RUNS = "runs/reproduce"
"""Where ``ipcontrol reproduce`` writes its folders (linked from the report where they exist)."""


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "report",
        help="build report.html and report.md of the committed results (every thesis claim beside ours)",
        description="Build report.html and report.md from the committed results: every table row of "
        "docs/reproduction.md (the thesis's claim, our number, the verdict, the command), the figures of "
        "docs/figures each row names, links to the benchmarks/results files and, where they exist, to the "
        "'ipcontrol reproduce' run folders (--runs, default runs/reproduce). The figures are copied next to "
        "the report. A non-empty --out needs --overwrite, which replaces the report's own files and keeps "
        "others.",
        allow_abbrev=False,
    )
    p.add_argument("--out", metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty output folder")
    p.add_argument(
        "--root",
        metavar="DIR",
        help="the repository (holding docs/reproduction.md; default: the current folder or a parent, "
        "else this package's checkout)",
    )
    p.add_argument(
        "--runs", metavar="DIR", help=f"the folder of 'ipcontrol reproduce' run folders (default: {DEFAULT_RUNS})"
    )
    p.add_argument(
        "--figures-from-runs",
        action="store_true",
        help="show a figure regenerated into a --runs folder (by 'ipcontrol reproduce') instead of the committed one",
    )
    p.set_defaults(handler=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ipcontrol.cli._runs import out_path, write_errors
    from ipcontrol.errors import InvalidValue
    from ipcontrol.experiments.output import check_out_dir, staged_output
    from ipcontrol.experiments.reproduce import experiments
    from ipcontrol.reports.report import REPRODUCTION, find_root, load_report, write_report

    out = out_path("report", args.out) or Path(DEFAULT_OUT)
    check_out_dir(out, args.overwrite)
    if args.root is not None:
        root = Path(args.root)
        if not (root / REPRODUCTION).is_file():
            raise InvalidValue(f"--root {args.root!r}: no {REPRODUCTION} there")
    else:
        root = find_root()
    listed = [(e.name, e.thesis, e.description) for e in experiments().values()]
    report = load_report(root, known=[name for name, _, _ in listed])
    runs = Path(args.runs) if args.runs else Path(DEFAULT_RUNS)
    with write_errors(out), staged_output(out, args.overwrite) as stage:
        write_report(
            report,
            root,
            stage,
            runs_dir=runs,
            final_dir=out,
            experiments=listed,
            figures_from_runs=args.figures_from_runs,
        )
    print(
        f"wrote {out / 'report.html'} and report.md: {len(report.claims)} claims in {sum(1 for s in report.sections if s.claims)} "
        f"sections, {len(report.figures) + len(report.unreferenced)} figures"
    )
    return EXIT_OK
