"""``ipcontrol reproduce --all``: every registered experiment in turn, each into its own
folder ``OUT/NAME`` (default ``runs/reproduce/NAME``, the folders ``ipcontrol report``
links), with a line per experiment as it starts and ends."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ipcontrol.cli.args import EXIT_OK, UsageError

DEFAULT_ROOT = "runs/reproduce"
"""Parent of the experiments' folders when ``--out`` is not given."""


def run_all(args: argparse.Namespace) -> int:
    from ipcontrol.errors import IPControlError
    from ipcontrol.experiments.output import check_out_dir
    from ipcontrol.experiments.reproduce import experiments, run_experiment

    if args.name:
        raise UsageError("ipcontrol reproduce: error: give a NAME or --all, not both")
    if args.out is not None and not args.out.strip():
        raise UsageError("ipcontrol reproduce: error: --out is empty; give a folder or leave --out out")
    root = Path(args.out) if args.out else Path(DEFAULT_ROOT)
    table = experiments()
    overwrite = bool(getattr(args, "overwrite", False))
    for name in table:  # every folder is checked before the first experiment runs
        check_out_dir(root / name, overwrite)
    failed: list[str] = []
    for i, (name, exp) in enumerate(table.items(), 1):
        print(f"[{i}/{len(table)}] {name} ({exp.thesis}) ...", file=sys.stderr, flush=True)
        start = time.monotonic()
        try:
            _, text = run_experiment(name, root / name, quick=args.quick)
        except IPControlError as err:
            failed.append(name)
            print(f"[{i}/{len(table)}] {name}: error: {' '.join(str(err).split())}", file=sys.stderr, flush=True)
            continue
        print(text)
        print(f"[{i}/{len(table)}] {name}: wrote {root / name} in {time.monotonic() - start:.0f} s", flush=True)
    if failed:
        raise IPControlError(f"{len(failed)} of {len(table)} experiments failed: {', '.join(failed)}")
    return EXIT_OK
