"""PNG plots of a trial, drawn with Matplotlib's Agg canvas (no display, no pyplot state)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ipcontrol._files import atomic_path
from ipcontrol.reports.figures import Event, FigureSpec, trial_figures
from ipcontrol.sim.trace import Trace

EVENT_COLOURS = {"push": "tab:orange", "hold": "tab:green"}
"""Shading of the event spans, by kind."""


def render_figure(spec: FigureSpec, path: str | os.PathLike[str], dpi: int = 100) -> Path:
    """Draw one :class:`FigureSpec` into a PNG file (atomically).

    Legends sit outside the axes, on the right, so they never cover a trace; the
    events (pushes, holds) are shaded spans and the failure a dashed red line in every
    panel, named in the top panel's legend.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(spec.panels)
    fig = Figure(figsize=(12.0, 1.0 + 2.4 * n), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, panel) in enumerate(zip(axes, spec.panels, strict=True)):
        many = len(panel.series) > 6
        for i, s in enumerate(panel.series):
            style = s.linestyle or ("-", "--", ":")[(i // 10) % 3]  # the colour cycle has 10 colours
            ax.plot(s.x, s.y, label=s.label, linewidth=0.8 if many else 1.2, linestyle=style, color=s.color)
        for y in panel.hlines:
            ax.axhline(y, color="0.4", linewidth=0.8, linestyle=":")
        named = k == 0  # events and the failure are named once, in the top panel's legend
        for e in spec.events:
            colour = EVENT_COLOURS.get(e.kind, "tab:purple")
            ax.axvspan(
                e.start_s,
                max(e.end_s, e.start_s),
                color=colour,
                alpha=0.18,
                linewidth=0,
                label=e.label if named else None,
            )
        for t, label in spec.markers:
            ax.axvline(t, color="tab:red", linewidth=1.0, linestyle="--", label=f"failure: {label}" if named else None)
        ax.set_ylabel(panel.ylabel)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, linewidth=0.4, alpha=0.6)
        if panel.legend or (named and (spec.markers or spec.events)):
            ax.legend(
                loc="upper left",
                bbox_to_anchor=(1.01, 1.0),
                borderaxespad=0.0,
                fontsize="x-small" if many else "small",
                ncols=2 if len(panel.series) > 12 else 1,
            )
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(spec.title)
    dest = Path(path)
    with atomic_path(dest) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return dest


def plot_trial(
    trace: Trace, summary: Mapping[str, Any], out_dir: str | os.PathLike[str], events: tuple[Event, ...] = ()
) -> list[Path]:
    """Write PNG plots of the main signals into ``out_dir`` (created if needed).

    Files (each only if the trace has at least one of its columns): ``board.png``
    (board angle and rate), ``positions.png`` (roller and CoM lateral positions, roller
    velocity, CoM fore-aft position and height change),
    ``cop.png`` (CoP margins and foot normal forces), ``torques.png`` (joint torques by
    limb).  A failure is marked by a dashed vertical line, each of ``events`` (the
    trial's pushes and holds, :func:`~ipcontrol.reports.figures.events_of`) by a shaded
    span.

    Returns:
        The paths written, in that order.
    """
    specs = trial_figures(trace, summary, events)
    if not specs:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [render_figure(spec, out / f"{spec.name}.png") for spec in specs]
