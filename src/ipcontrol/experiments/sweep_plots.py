"""A sweep's plots, from its table (:func:`ipcontrol.experiments.sweep.build_table`).

- ``success_rate.png``: for each swept key, the balanced fraction of the runs at each of
  its values (over the seeds and every other key; binned for many numeric values),
  annotated ``k/n``.
- ``envelope.png`` (two or more swept keys): the balanced fraction over two swept keys
  (x, y; e.g. push impulse × mass error): a grid of cells annotated ``k/n`` when both
  keys take at most :data:`MAX_CELLS` values, else one marker per run (balanced ○, fell ×).

A swept key whose values are numbers is plotted on a numeric axis; ``push`` on the
first push's impulse [N·s] (``push.impulse_ns``); any other key by its values' labels.
Runs that raised or are missing are left out (their count is in the title).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.io import save_figure

__all__ = ["MAX_CELLS", "SweepAxis", "plot_sweep", "sweep_axis"]

MAX_CELLS = 15
"""Most values per key for the envelope's grid of cells (and the success rate's bars;
more numeric values are put in :data:`BINS` bins)."""
BINS = 8
"""Bins of the success rate over a key with many numeric values (random draws)."""


class SweepAxis:
    """One swept key's values per run, as numbers (``numeric``) or labels."""

    def __init__(self, key: str, label: str, values: list[Any], numeric: bool) -> None:
        self.key = key
        self.label = label
        self.values = values
        self.numeric = numeric

    def levels(self) -> list[Any]:
        """The distinct values, sorted (numbers by value, labels by first appearance)."""
        distinct = list(dict.fromkeys(self.values))
        return sorted(distinct) if self.numeric else distinct


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def sweep_axis(columns: dict[str, list[Any]], key: str) -> SweepAxis:
    """The axis of swept key ``key`` from the table's columns (see the module docstring)."""
    values = columns[f"param.{key}"]
    if all(_is_number(v) for v in values):
        return SweepAxis(key, key, [float(v) for v in values], True)
    if key == "push" and "push.impulse_ns" in columns and all(_is_number(v) for v in columns["push.impulse_ns"]):
        return SweepAxis(key, "push impulse [N·s]", [float(v) for v in columns["push.impulse_ns"]], True)
    return SweepAxis(key, key, ["-" if v is None else str(v) for v in values], False)


def _ok_columns(table: Any) -> tuple[dict[str, list[Any]], int]:
    columns = table.to_pydict()
    keep = [i for i, s in enumerate(columns["status"]) if s == "ok"]
    dropped = len(columns["status"]) - len(keep)
    return {k: [v[i] for i in keep] for k, v in columns.items()}, dropped


def _rates(axis: SweepAxis, balanced: list[bool]) -> tuple[list[Any], np.ndarray, np.ndarray]:
    """Per value (or, for more than :data:`MAX_CELLS` numbers, per one of
    :data:`BINS` equal bins): its label, the balanced runs and the runs."""
    levels = axis.levels()
    if axis.numeric and len(levels) > MAX_CELLS:
        edges = np.linspace(levels[0], levels[-1], BINS + 1)
        which = np.clip(np.searchsorted(edges, axis.values, side="right") - 1, 0, BINS - 1)
        b = np.asarray(balanced)
        k = np.array([int(b[which == i].sum()) for i in range(BINS)])
        n = np.array([int((which == i).sum()) for i in range(BINS)])
        labels = [f"{edges[i]:.3g}–{edges[i + 1]:.3g}" for i in range(BINS)]
        keep = n > 0
        return [lb for lb, kp in zip(labels, keep, strict=True) if kp], k[keep], n[keep]
    k = np.array([sum(b for v, b in zip(axis.values, balanced, strict=True) if v == lv) for lv in levels])
    n = np.array([sum(1 for v in axis.values if v == lv) for lv in levels])
    return levels, k, n


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_sweep(table: Any, out_dir: str | Path, axes: Sequence[str] = ()) -> list[Path]:
    """Draw the sweep's plots into ``out_dir``; returns the files written (none when no
    run has a result)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns, dropped = _ok_columns(table)
    if not columns["status"]:
        return []
    balanced = [bool(b) for b in columns.get("balanced", [False] * len(columns["status"]))]
    keys = [name[len("param.") :] for name in columns if name.startswith("param.")]
    if not axes:
        meta = (table.schema.metadata or {}).get(b"ipcontrol.plot_axes")
        axes = tuple(json.loads(meta)) if meta else ()
    note = f" ({dropped} runs without a result left out)" if dropped else ""
    total = f"{sum(balanced)}/{len(balanced)} balanced{note}"
    out = Path(out_dir)
    written: list[Path] = []

    shown = keys[:4] or [""]
    fig, panels = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.6), squeeze=False)
    for ax, key in zip(panels[0], shown, strict=True):
        if key:
            axis = sweep_axis(columns, key)
            levels, k, n = _rates(axis, balanced)
        else:
            axis, levels, k, n = None, ["all runs"], np.array([sum(balanced)]), np.array([len(balanced)])
        x = np.arange(len(levels))
        ax.bar(x, k / n, color="tab:green", alpha=0.8)
        for xi, ki, ni in zip(x, k, n, strict=True):
            ax.annotate(f"{ki}/{ni}", (xi, ki / ni), ha="center", va="bottom", fontsize=8)
        ax.set_xticks(x, [_fmt(v) for v in levels], rotation=30 if len(levels) > 4 else 0, ha="right", fontsize=8)
        ax.set_ylim(0, 1.12)
        ax.set_xlabel(axis.label if axis else "")
        ax.set_ylabel("balanced fraction")
    fig.suptitle(f"Success rate per swept value: {total}", fontsize=10)
    fig.tight_layout()
    written.append(save_figure(fig, out / "success_rate.png"))

    pair = list(axes) + [k for k in keys if k not in axes]
    if len(pair) >= 2:
        ax_x, ax_y = sweep_axis(columns, pair[0]), sweep_axis(columns, pair[1])
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        xl, yl = ax_x.levels(), ax_y.levels()
        if len(xl) <= MAX_CELLS and len(yl) <= MAX_CELLS:
            frac = np.full((len(yl), len(xl)), np.nan)
            for j, yv in enumerate(yl):
                for i, xv in enumerate(xl):
                    cell = [
                        b for a, c, b in zip(ax_x.values, ax_y.values, balanced, strict=True) if a == xv and c == yv
                    ]
                    if cell:
                        frac[j, i] = sum(cell) / len(cell)
                        ax.text(i, j, f"{sum(cell)}/{len(cell)}", ha="center", va="center", fontsize=9)
            image = ax.imshow(frac, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
            ax.set_xticks(range(len(xl)), [_fmt(v) for v in xl], fontsize=8)
            ax.set_yticks(range(len(yl)), [_fmt(v) for v in yl], fontsize=8)
            fig.colorbar(image, ax=ax, label="balanced fraction")
        else:
            xs = ax_x.values if ax_x.numeric else [xl.index(v) for v in ax_x.values]
            ys = ax_y.values if ax_y.numeric else [yl.index(v) for v in ax_y.values]
            ok = np.array(balanced)
            ax.scatter(
                np.array(xs)[ok], np.array(ys)[ok], marker="o", facecolors="none", color="tab:green", label="balanced"
            )
            ax.scatter(np.array(xs)[~ok], np.array(ys)[~ok], marker="x", color="tab:red", label="fell")
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        ax.set_xlabel(ax_x.label)
        ax.set_ylabel(ax_y.label)
        ax.set_title(f"Balanced fraction over {ax_x.key} × {ax_y.key}\n{total}", fontsize=10)
        fig.tight_layout()
        written.append(save_figure(fig, out / "envelope.png"))
    return written
