"""Trace fingerprints of a fixed set of short trials: a refactor that claims to change
no behaviour must leave every one of them the same, bit for bit.

Each case runs ``ipcontrol run`` in a subprocess and hashes every trace column except
the wall-clock ``ctrl.*_solve_us`` ones (SHA-256 of the column names and float64
bytes).  ``--syntax old`` gives the command-line options in the form of the tree before
the options became nested groups (``--controller-option``, ``--reduced-model``), so the
same table runs on both sides of that change::

    git worktree add /tmp/before 353343a
    PYTHONPATH=/tmp/before/src .venv/bin/python benchmarks/trace_hashes.py --syntax old --out /tmp/a.json
    .venv/bin/python benchmarks/trace_hashes.py --out /tmp/b.json
    diff /tmp/a.json /tmp/b.json

Writes ``benchmarks/results/trace_hashes.json`` by default.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
RUN = "import sys; from ipcontrol.cli import main; sys.exit(main(sys.argv[1:]))"

# name: (arguments in the nested-options syntax, the same in the flat syntax)
CASES: dict[str, tuple[str, str]] = {
    "stand_pd": ("stand --duration 2", "stand --duration 2"),
    "stand_base_push": ("stand --controller base --push pelvis:40:0.5:0.2 --duration 2",) * 2,
    "stand_mixing": ("stand --controller mixing --duration 1.5",) * 2,
    "seesaw_mixing": ("seesaw --controller mixing --duration 1.5",) * 2,
    "bongo_rhc_push_offset": ("bongo --controller rhc --duration 3 --push roller:50:1:0.2 --com-offset 0.01",) * 2,
    "bongo_rhc_kp2": ("bongo --controller rhc --duration 2 --gain-scale kp=2",) * 2,
    "bongo_rhc_mass101_models": ("bongo --controller rhc --duration 2 --mass-error 0.25 --seed 101",) * 2,
    "bongo_rhc_mass101_controller": (
        "bongo --controller rhc --duration 2 --mass-error 0.25 --seed 101 --mass-error-scope controller",
    )
    * 2,
    "bongo_rhc_relinearize": ("bongo --controller rhc --duration 1 --model relinearize",) * 2,
    "bongo_rhc_library": ("bongo --controller rhc --duration 1 --model library",) * 2,
    "bongo_rhc_full_state": (
        "bongo --controller rhc --duration 1 --set task_model.task_state=full",
        'bongo --controller rhc --duration 1 --controller-option task_state="full"',
    ),
    "bongo_rhc_two_link": (
        "bongo --controller rhc --duration 2 --set task_model.reduced_model=two-link",
        "bongo --controller rhc --duration 2 --reduced-model two-link",
    ),
    "bongo_rhc_contact": ("bongo --controller rhc --duration 2 --plant contact",) * 2,
    "bongo_rhc_com_shift": (
        "bongo --controller rhc --duration 2 --set task_model.second_action=com_shift",
        'bongo --controller rhc --duration 2 --controller-option second_action="com_shift"',
    ),
    "bongo_base": ("bongo --controller base --duration 1.5",) * 2,
}


def trace_hash(path: Path) -> tuple[str, int]:
    table = pq.read_table(path)
    cols = [c for c in table.column_names if not c.endswith("_solve_us")]
    h = hashlib.sha256()
    for c in cols:
        h.update(c.encode())
        h.update(np.asarray(table.column(c).to_numpy(), dtype=np.float64).tobytes())
    return h.hexdigest()[:16], len(cols)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--syntax", choices=("new", "old"), default="new")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "trace_hashes.json")
    parser.add_argument("cases", nargs="*", help=f"a subset of: {', '.join(CASES)}")
    args = parser.parse_args()
    which = 0 if args.syntax == "new" else 1
    results: dict[str, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, forms in CASES.items():
            if args.cases and name not in args.cases:
                continue
            out = Path(tmp) / name
            cmd = [sys.executable, "-c", RUN, "run", *forms[which].split(), "--out", str(out)]
            proc = subprocess.run([*cmd, "--quiet", "--no-plots"], capture_output=True, text=True)
            if proc.returncode != 0:
                raise SystemExit(f"{name}: {proc.stderr.strip()}")
            digest, ncols = trace_hash(out / "trace.parquet")
            summary = json.loads((out / "summary.json").read_text())
            results[name] = {"args": forms[which], "hash": digest, "columns": ncols, "balanced": summary["balanced"]}
            print(f"{name:32s} {digest} {ncols} columns, balanced={summary['balanced']}", flush=True)
    from ipcontrol.experiments.machine import machine_info

    doc = {"machine": machine_info()}
    args.out.write_text(json.dumps({**doc, "cases": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
