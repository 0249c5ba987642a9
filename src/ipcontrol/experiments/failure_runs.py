"""The long §6.4 runs one trial at a time: every trial's row is appended to a
JSON-lines file as the trial ends, so that a run cut short keeps what it did and a
rerun with the same ``--rows`` file skips the trials already in it; ``merge`` joins
the files into one ``results.json``, a table and the figures.

``python -m ipcontrol.experiments.failure_runs``

- ``sensing --c C.. [--damper NAME..] [--seeds S..] [--duration T] --rows FILE``: the
  roller-sensing trials of :func:`~ipcontrol.experiments.failure_analysis.sensing_sweep`;
- ``c-limit [--damper NAME..] [--seeds S..] [--start C] [--hi C] --rows FILE``: per
  damper setting and seed, the largest roller-sensing coefficient that balances
  (:func:`~ipcontrol.experiments.failure_analysis.bisect_limit`: ``start`` first,
  doubled while it balances up to ``hi``, then bisection to
  ``max(abs_tol, rel_tol · lo)``);
- ``delays [--group NAME..] [--seeds S..] [--start MS] [--hi MS] [--tol MS]
  [--rel-tol R] --rows FILE``: per signal group the largest delay that balances on
  every seed, by the search of ``reproduce sensor-delays``
  (:func:`~ipcontrol.experiments.failure_analysis.bisect_delays`, the same delays
  tried); the seeds run in order and a delay is marked failing at its first failing
  seed, so it skips the trials that cannot change the answer;
- ``cop [--seeds S..] [--duration T] --rows FILE``: the contact-plant trials of
  ``reproduce cop-regression``
  (:func:`~ipcontrol.experiments.failure_analysis.cop_regression`), one per seed;
- ``merge --rows FILE.. --out DIR``: everything above in one ``results.json`` (per
  group and per damper the limits, the 8.5 fit and the CoM-velocity gain of the
  ``c = 0`` runs, the CoP-regression rows), ``roller_sensing.png``,
  ``sensor_delays.png`` and ``cop_regression.png``.

A slice rerun with the same ``--rows`` file skips the trials already in it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments import failure_analysis as fa

__all__ = ["main", "merge_rows"]


def _jsonable(row: dict[str, Any]) -> dict[str, Any]:
    out = dict(row)
    tr = out.pop("_trace", None)
    if tr is not None:
        out["_trace"] = {k: np.asarray(v, float).tolist() for k, v in tr.items()}
    series = out.pop("_series", None)
    if series is not None:
        out["_series"] = [np.asarray(v, float).tolist() for v in series]
    return out


class RowFile:
    """A JSON-lines file of trial rows, read back on start so that a rerun skips them."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        if path.exists():
            self.rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def find(self, **labels: Any) -> dict[str, Any] | None:
        """The first row whose labels equal ``labels``."""
        return next((r for r in self.rows if all(r.get(k) == v for k, v in labels.items())), None)

    def add(self, row: dict[str, Any]) -> dict[str, Any]:
        """Append ``row`` (its trace as lists) to the file and to :attr:`rows`."""
        row = _jsonable(row)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json.dumps(row, default=float) + "\n")
        self.rows.append(row)
        return row


def run_sensing(args: argparse.Namespace) -> None:
    """The ``sensing`` slice: every (c, damper, seed), c outermost."""
    rows = RowFile(args.rows)
    for c in args.c:
        for damper in args.damper:
            for seed in args.seeds:
                if rows.find(c_s2=c, damper=damper, seed=seed) is None:
                    rows.add(fa._sensing_job((c, damper, seed, args.duration)))


def run_c_limit(args: argparse.Namespace) -> None:
    """The ``c-limit`` slice, per damper setting and seed."""
    rows = RowFile(args.rows)
    for damper in args.damper:
        for seed in args.seeds:

            def balances(c: float, damper: str = damper, seed: int = seed) -> bool:
                c = float(round(c, 6))
                row = rows.find(c_s2=c, damper=damper, seed=seed)
                if row is None:
                    row = rows.add(fa._sensing_job((c, damper, seed, args.duration)))
                return bool(row["balanced"])

            lo, fail = fa.bisect_limit(
                balances,
                args.start,
                args.hi,
                lambda lo: max(args.abs_tol, args.rel_tol * lo),
                snap=lambda c: float(round(c, 6)),
            )
            rows.add({"limit": True, "damper": damper, "seed": seed, "balances_s2": lo, "fails_s2": fail})


COP_ITEM = "cop-regression"
"""The ``item`` label of the ``cop`` slice's rows."""


def run_cop(args: argparse.Namespace) -> None:
    """The ``cop`` slice: one contact-plant trial per seed."""
    rows = RowFile(args.rows)
    for seed in args.seeds:
        if rows.find(item=COP_ITEM, seed=seed, duration_s=args.duration) is None:
            rows.add({"item": COP_ITEM, "duration_s": args.duration, **fa._cop_job((seed, args.duration))})


def run_delays(args: argparse.Namespace) -> None:
    """The ``delays`` slice: per signal group the largest delay that balances on every
    seed (the seeds run in order and a delay fails at its first failing seed):
    :func:`~ipcontrol.experiments.failure_analysis.bisect_limit` from ``start``
    doubling up to ``hi``, on whole milliseconds, to ``max(tol, rel_tol · lo)``."""
    rows = RowFile(args.rows)
    for group in args.group:

        def trial(d: float, seed: int, group: str = group) -> bool:
            row = rows.find(signal=group, delay_ms=d, seed=seed)
            if row is None:
                row = rows.add(fa._delay_job((group, d, seed, args.duration)))
            return bool(row["balanced"])

        def balances(d: float) -> bool:
            return all(trial(d, seed) for seed in args.seeds)

        lo, fail = fa.bisect_limit(
            balances,
            args.start,
            args.hi,
            lambda lo: max(args.tol, args.rel_tol * lo),
            snap=lambda d: float(round(d)),
        )
        rows.add({"limit": True, "signal": group, "seeds": list(args.seeds), "balances_ms": lo, "fails_ms": fail})


def merge_rows(files: list[Path]) -> dict[str, Any]:
    """Every row of ``files``, the per-seed limits and their minimum over the seeds."""
    rows = [r for f in files for r in RowFile(f).rows]
    cop = [r for r in rows if r.get("item") == COP_ITEM]
    trials = [r for r in rows if not r.get("limit") and r.get("item") != COP_ITEM]
    limits = [r for r in rows if r.get("limit")]
    out: dict[str, Any] = {"trials": trials}
    if cop:
        out["cop_regression"] = {
            "durations_s": sorted({r["duration_s"] for r in cop}),
            "push": dataclasses.asdict(fa.ROLLER_PUSH),
            "rows": sorted(cop, key=lambda r: (r["duration_s"], r["seed"])),
            "thesis_rms_mm": {"before": 4.7, "after": 1.8},
        }
    c_lim = [r for r in limits if "balances_s2" in r]
    if c_lim:
        out["c_limits"] = {
            d: {
                "per_seed": {str(r["seed"]): [r["balances_s2"], r["fails_s2"]] for r in c_lim if r["damper"] == d},
                "balances_s2": min(r["balances_s2"] for r in c_lim if r["damper"] == d),
            }
            for d in sorted({r["damper"] for r in c_lim})
        }
    d_lim = [r for r in limits if "balances_ms" in r]
    if d_lim:
        groups: dict[str, Any] = {}
        for r in d_lim:
            g = r["signal"]
            mine = [t for t in trials if t.get("signal") == g]
            groups[g] = {
                "seeds": r["seeds"],
                "balances_ms": r["balances_ms"],
                "fails_ms": r["fails_ms"],
                "thesis_ms": fa.THESIS_DELAYS_MS[g],
                "trials": sorted(
                    ([t["delay_ms"], t["seed"], t["balanced"], t["mode"], t["failure_time_s"]] for t in mine),
                    key=lambda x: (x[0], x[1]),
                ),
                "failure_modes": sorted({t["mode"] for t in mine if not t["balanced"]}),
            }
        out["delay_limits"] = groups
    if any("excitation_fit" in t for t in trials):
        out["relation"] = fa.relation_summary([t for t in trials if "c_s2" in t])
    return out


def table(merged: dict[str, Any]) -> str:
    """The merged results as text."""
    lines = []
    sensing = sorted((t for t in merged["trials"] if "c_s2" in t), key=lambda t: (t["c_s2"], t["damper"], t["seed"]))
    if sensing:
        lines.append("c [s²]   damper      seed  balanced  fail t [s]  mode (patterns; limit share, switch Hz)")
        for r in sensing:
            ev = r["evidence"]
            ft = r["failure_time_s"]
            lines.append(
                f"{r['c_s2']:<8g} {r['damper']:<11} {r['seed']:>4}  {r['balanced']!s:<8}  "
                f"{'-' if ft is None else f'{ft:.2f}':>10}  {r['mode']} ({'+'.join(r['patterns']) or '-'}; "
                f"{ev['limit_share']:.2f}, {ev['limit_switch_hz']:.1f})"
            )
    for d, lim in merged.get("c_limits", {}).items():
        lines.append(
            f"largest c balanced, {d}: {lim['balances_s2']:g} s² (per seed [balances, fails]: {lim['per_seed']})"
        )
    for g, lim in merged.get("delay_limits", {}).items():
        lines.append(
            f"{g:<16} balances {lim['balances_ms']:g} ms, fails {lim['fails_ms']} ms (thesis {lim['thesis_ms']:g}); "
            f"failures {', '.join(lim['failure_modes']) or '-'}; trials [ms, seed, balanced, mode, t] {lim['trials']}"
        )
    if "relation" in merged:
        lines.extend(fa.relation_lines(merged["relation"]))
    if "cop_regression" in merged:
        lines.append(fa.cop_regression_table(merged["cop_regression"]["rows"]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring)."""
    parser = argparse.ArgumentParser(description="the long §6.4 runs, one slice per process, and their merge")
    sub = parser.add_subparsers(dest="item", required=True)
    s = sub.add_parser("sensing")
    s.add_argument("--c", type=float, nargs="+", required=True)
    c = sub.add_parser("c-limit")
    c.add_argument("--start", type=float, default=0.01)
    c.add_argument("--hi", type=float, default=0.32)
    c.add_argument("--abs-tol", type=float, default=0.0005)
    c.add_argument("--rel-tol", type=float, default=0.1)
    for p in (s, c):
        p.add_argument("--damper", choices=tuple(fa.DAMPER_SETTINGS), nargs="+", default=list(fa.DAMPER_SETTINGS))
    cp = sub.add_parser("cop")
    d = sub.add_parser("delays")
    d.add_argument("--group", choices=tuple(fa.DELAY_SIGNALS), nargs="+", default=list(fa.DELAY_SIGNALS))
    search = fa.DelaySearch()
    d.add_argument("--start", type=float, default=search.start_ms)
    d.add_argument("--hi", type=float, default=search.hi_ms)
    d.add_argument("--tol", type=float, default=search.tol_ms)
    d.add_argument("--rel-tol", type=float, default=search.rel_tol)
    for p in (s, c, d, cp):
        p.add_argument("--seeds", type=int, nargs="+", default=list(fa.SEEDS))
        p.add_argument("--duration", type=float, default=6.0)
        p.add_argument("--rows", type=Path, required=True)
    m = sub.add_parser("merge")
    m.add_argument("--rows", type=Path, nargs="+", required=True)
    m.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if args.item == "sensing":
        run_sensing(args)
    elif args.item == "c-limit":
        run_c_limit(args)
    elif args.item == "delays":
        run_delays(args)
    elif args.item == "cop":
        run_cop(args)
    else:
        merged = merge_rows(args.rows)
        traces = [
            {**{k: t[k] for k in ("c_s2", "damper", "seed")}, **{k: np.asarray(v) for k, v in t.pop("_trace").items()}}
            for t in merged["trials"]
            if "_trace" in t
        ]
        args.out.mkdir(parents=True, exist_ok=True)
        if traces:
            fa._plot_sensing(traces, args.out / "roller_sensing.png")
        if "delay_limits" in merged:
            fa._plot_delays(merged["delay_limits"], args.out / "sensor_delays.png")
        series = [r.pop("_series") for r in merged.get("cop_regression", {}).get("rows", []) if "_series" in r]
        if series:
            fa.plot_cop_regression(series[0], args.out / "cop_regression.png")
        (args.out / "results.json").write_text(json.dumps(merged, indent=1, default=float) + "\n")
        print(table(merged))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
