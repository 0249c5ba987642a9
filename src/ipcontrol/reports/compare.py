"""Several recorded trials overlaid: one figure per plot of :func:`trial_figures`
(the torques excepted: 34 joints per run would hide each other), each panel holding
every run's series, one colour per run; and their summaries side by side."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ipcontrol.reports.figures import FigureSpec, Panel, Series, outcome_of, trial_figures
from ipcontrol.sim.trace import Trace

RUN_COLOURS: tuple[str, ...] = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)
"""One colour per run, in order (repeated past ten runs, then with dashes)."""
LINESTYLES: tuple[str, ...] = ("-", "--", ":", "-.")
"""Line style of a panel's k-th series within a run."""
SKIPPED = ("torques",)
"""Figures not overlaid."""

SUMMARY_ROWS: tuple[tuple[str, str, float, str], ...] = (
    ("duration_s", "duration", 1.0, ".3f s"),
    ("max_abs_board_angle_rad", "max |board angle|", 1.0, ".4f rad"),
    ("max_abs_roller_x_m", "max |roller x|", 1000.0, ".1f mm"),
    ("max_abs_com_x_m", "max |CoM x|", 1000.0, ".1f mm"),
    ("min_cop_margin_m", "min CoP margin", 1000.0, ".1f mm"),
    ("control_tick_us_median", "control tick median", 1.0, ".0f µs"),
)
"""(summary key, row name, scale, format and unit) of :func:`summary_table`."""


@dataclass(frozen=True)
class ComparedRun:
    """One run of a comparison: its name in legends, its trace and summary."""

    label: str
    trace: Trace
    summary: Mapping[str, Any]


def compare_figures(runs: Sequence[ComparedRun]) -> list[FigureSpec]:
    """The overlay figures of ``runs`` (at least one), in the order of :func:`trial_figures`.

    A panel holds, for each run that has it, that run's series labelled
    ``<run>: <series>`` in the run's colour; each run's failure is a vertical line.
    """
    per_run = [{f.name: f for f in trial_figures(r.trace, r.summary)} for r in runs]
    names: list[str] = []
    for figs in per_run:
        names += [n for n in figs if n not in names and n not in SKIPPED]
    title = "compare: " + " · ".join(f"{r.label} ({outcome_of(r.summary)})" for r in runs)
    out = []
    for name in names:
        ylabels: list[str] = []
        for figs in per_run:
            if name in figs:
                ylabels += [p.ylabel for p in figs[name].panels if p.ylabel not in ylabels]
        panels = []
        for ylabel in ylabels:
            series: list[Series] = []
            hlines: tuple[float, ...] = ()
            for i, (run, figs) in enumerate(zip(runs, per_run, strict=True)):
                panel = next((p for p in figs[name].panels if p.ylabel == ylabel), None) if name in figs else None
                if panel is None:
                    continue
                hlines = hlines or panel.hlines
                colour = RUN_COLOURS[i % len(RUN_COLOURS)]
                for k, s in enumerate(panel.series):
                    style = LINESTYLES[(k + i // len(RUN_COLOURS)) % len(LINESTYLES)]
                    series.append(Series(f"{run.label}: {s.label}", s.x, s.y, colour, style))
            panels.append(Panel(ylabel, tuple(series), hlines, legend=True))
        markers = tuple(
            (float(r.summary["failure_time_s"]), f"{r.label} {r.summary.get('failure') or 'failure'}")
            for r in runs
            if isinstance(r.summary.get("failure_time_s"), int | float) and math.isfinite(r.summary["failure_time_s"])
        )
        out.append(FigureSpec(name, title, tuple(panels), markers))
    return out


def _cell(value: Any, scale: float, fmt: str) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "n/a"
    spec, _, unit = fmt.partition(" ")
    return f"{value * scale:{spec}} {unit}".strip()


def summary_table(runs: Sequence[ComparedRun]) -> list[list[str]]:
    """Rows (the first a header) of the runs' summaries side by side: what was run,
    the outcome and the metrics of :data:`SUMMARY_ROWS`."""
    rows = [["", *(r.label for r in runs)]]
    for key in ("task", "controller", "plant", "seed"):
        rows.append([key, *(str(r.summary.get(key, "n/a")) for r in runs)])
    rows.append(["outcome", *(outcome_of(r.summary) for r in runs)])
    for key, name, scale, fmt in SUMMARY_ROWS:
        rows.append([name, *(_cell(r.summary.get(key), scale, fmt) for r in runs)])
    return rows


def format_table(rows: Sequence[Sequence[str]]) -> str:
    """Aligned plain-text columns."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)


def write_comparison(runs: Sequence[ComparedRun], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the overlay PNGs (``<figure>.png``) and ``compare.md`` (the summary table
    and the figures) into ``out_dir``; returns the files written."""
    from ipcontrol._files import atomic_path
    from ipcontrol.reports.plots import render_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [render_figure(spec, out / f"{spec.name}.png") for spec in compare_figures(runs)]
    rows = summary_table(runs)
    md = ["# " + " vs ".join(r.label for r in runs), ""]
    md.append("| " + " | ".join(rows[0]) + " |")
    md.append("|" + "---|" * len(rows[0]))
    md += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    md.append("")
    md += [f"![{f.stem}]({f.name})" for f in files]
    dest = out / "compare.md"
    with atomic_path(dest) as tmp:
        Path(tmp).write_text("\n".join(md) + "\n", encoding="utf-8")
    return [*files, dest]
