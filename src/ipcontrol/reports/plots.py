"""PNG plots of a trial, drawn with Matplotlib's Agg canvas (no display, no pyplot state)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ipcontrol._files import atomic_path
from ipcontrol.reports.figures import FigureSpec, trial_figures
from ipcontrol.sim.trace import Trace


def render_figure(spec: FigureSpec, path: str | os.PathLike[str], dpi: int = 100) -> Path:
    """Draw one :class:`FigureSpec` into a PNG file (atomically)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(spec.panels)
    fig = Figure(figsize=(10.0, 1.0 + 2.4 * n), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for ax, panel in zip(axes, spec.panels, strict=True):
        many = len(panel.series) > 6
        for i, s in enumerate(panel.series):
            style = ("-", "--", ":")[(i // 10) % 3]  # the colour cycle has 10 colours
            ax.plot(s.x, s.y, label=s.label, linewidth=0.8 if many else 1.2, linestyle=style)
        for y in panel.hlines:
            ax.axhline(y, color="0.4", linewidth=0.8, linestyle=":")
        for t, label in spec.markers:
            ax.axvline(t, color="tab:red", linewidth=1.0, linestyle="--", label=f"failure: {label}")
        ax.set_ylabel(panel.ylabel)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, linewidth=0.4, alpha=0.6)
        if panel.legend or spec.markers:
            ax.legend(loc="upper left", fontsize="x-small" if many else "small", ncols=3 if many else 1)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(spec.title)
    dest = Path(path)
    with atomic_path(dest) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return dest


def plot_trial(trace: Trace, summary: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write PNG plots of the main signals into ``out_dir`` (created if needed).

    Files (each only if the trace has at least one of its columns): ``board.png``
    (board angle and rate), ``positions.png`` (roller and CoM lateral positions, roller
    velocity, CoM fore-aft position and height change),
    ``cop.png`` (CoP margins and foot normal forces), ``torques.png`` (joint torques by
    limb).  A failure is marked by a dashed vertical line.

    Returns:
        The paths written, in that order.
    """
    specs = trial_figures(trace, summary)
    if not specs:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [render_figure(spec, out / f"{spec.name}.png") for spec in specs]
