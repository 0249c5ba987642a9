"""``ipcontrol calibrate PROCEDURE``: run a calibration procedure of thesis ch. 5 on its
simulated rig and print recovered vs true per parameter group."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ipcontrol.cli.args import EXIT_OK, UsageError


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register the ``calibrate`` subcommand."""
    p = sub.add_parser(
        "calibrate",
        help="run a calibration procedure of ch. 5 against its simulated rig",
        description=(
            "Run a calibration or identification procedure of thesis §5.1-5.3 against a simulated "
            "rig whose truth is known (kinematic, recalibrate, joint-load, foot-load, inertial, all) "
            "and print recovered vs true per parameter group. Options of the procedure: "
            "--set KEY=VALUE (with 'all': PROCEDURE.KEY=VALUE); docs/calibration.md lists them."
        ),
        allow_abbrev=False,
    )
    p.add_argument(
        "procedure", metavar="PROCEDURE", help="kinematic, recalibrate, joint-load, foot-load, inertial, all"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every draw (default 0)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[], help="a procedure option")
    p.add_argument("--out", metavar="DIR", help="write the data (Parquet), the fit (JSON) and figures here")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(handler=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from ipcontrol.experiments.calibration import ALL, PROCEDURES, procedure_options, run_calibration, write_outputs

    if args.procedure != ALL and args.procedure not in PROCEDURES:
        raise UsageError(
            f"ipcontrol calibrate: error: unknown procedure {args.procedure!r}; "
            f"valid choices: {', '.join((*PROCEDURES, ALL))}"
        )
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise UsageError(f"ipcontrol calibrate: error: --out {args.out!r} is not a folder")
    if args.procedure != ALL:
        procedure_options(args.procedure, args.set)  # bad options: exit 2 before anything runs
    results = run_calibration(args.procedure, seed=args.seed, assignments=args.set)
    if args.out is not None:
        for result, opts in results:
            write_outputs(result, Path(args.out), opts, args.seed)
    if args.json:
        print(json.dumps({r.procedure: r.to_dict() for r, _ in results}, indent=2, default=float))
    else:
        for r, _ in results:
            print(r.table())
    return EXIT_OK
