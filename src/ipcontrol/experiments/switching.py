"""The §6.3 bongo-board items with the mode-switching controller ``switch`` (thesis §6.3.1).

Item ``n``: nominal and with the 50 N roller push, seeds 0-2.  Items a–c: the trials of
:mod:`ipcontrol.experiments.bongo`'s items, each with ``controller="switch"`` in place of
``rhc`` and the controller options that the ``switch`` controller has (the base
policy's gains of item b); the rhc-only options (item a's run without the offset-free
observer, item c's observer variants) are dropped and the duplicates they leave run
once; item c runs the first 5 of the 20 seeds in each scope (:data:`C_SEEDS`: each
needs a model build of its own); item d (the three reduced models) does not apply: the
switching level's model is the fixed-body one.  Item ``e`` is item n on the
``contact`` plant.  Item ``w``: the nominal trial, seed 0, with each pose-loop variant of
:data:`WINDOW_VARIANTS` that opens the switch window at rest on the hybrid model; item
``t``: the same with each design of :data:`DESIGN_VARIANTS`.

Run ``python -m ipcontrol.experiments.switching [a|b|c|e ...] [--jobs 2]``; each item's
result goes to ``benchmarks/results/switch_<item>_<plant>.json`` and its figure to
``docs/figures/switch_<item>_<plant>.png`` (the same layout as the rhc items).

``python -m ipcontrol.experiments.switching --window`` builds the hybrid model for each of
:data:`WINDOW_VARIANTS` and writes where a transition from rest lands on the flow's
unstable coordinate, and the switch window it leaves, to
``benchmarks/results/switching_window.json`` (:func:`window_scan`);
``--viability`` counts the viable cells of the default model's grid variants
(:data:`VIABILITY_GRIDS`, :func:`viability_variants`) into
``benchmarks/results/switching_viability.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments import bongo
from ipcontrol.sim.config import TrialConfig

ITEMS: tuple[str, ...] = ("n", "a", "b", "c", "e", "w", "t")
C_SEEDS: tuple[int, ...] = bongo.MC_SEEDS[:5]
"""Item c: the first 5 of the §6.3 trial seeds in each scope (a model build per seed)."""


def nominal_configs(plant: str = "ideal") -> list[tuple[str, TrialConfig]]:
    """Item ``n``: 10 s nominal and with the 50 N, 0.2 s roller push at 2 s, seeds 0-2."""
    out = []
    for s in bongo.A_SEEDS:
        out.append((f"nominal, seed {s}", bongo.config(plant, s)))
        out.append((f"push 50 N, seed {s}", bongo.config(plant, s, pushes=(bongo.PUSH,))))
    return out


def switch_configs(item: str, plant: str = "ideal") -> list[tuple[str, TrialConfig]]:
    """Item ``item``'s trials (:func:`ipcontrol.experiments.bongo.item_configs`, or
    :func:`nominal_configs` for ``n``) with the ``switch`` controller: the controller
    options it has (the base policy's) kept, the rest dropped, each configuration once."""
    if item in ("w", "t"):
        variants = [(sets, "sensors") for sets in WINDOW_VARIANTS[1:]] if item == "w" else list(DESIGN_VARIANTS)
        return [
            (
                " ".join((*sets, *(() if est == "sensors" else (f"--estimator {est}",)))),
                dataclasses.replace(
                    bongo.config(plant, 0), controller="switch", controller_options=_nest(sets), estimator=est
                ),
            )
            for sets, est in variants
        ]
    out, seen = [], set()
    for label, cfg in nominal_configs(plant) if item == "n" else bongo.item_configs(item, plant):
        opts = {k: v for k, v in dict(cfg.controller_options or {}).items() if k == "base"}
        key = (cfg.seed, cfg.com_offset_m, cfg.pushes, cfg.mass_error_scope, json.dumps(opts, sort_keys=True))
        if key in seen:
            continue
        seen.add(key)
        out.append((label, dataclasses.replace(cfg, controller="switch", controller_options=opts)))
    return out


def _nest(sets: Sequence[str]) -> dict[str, Any]:
    """``--set`` overrides (``group.key=value``, numbers) as nested controller options."""
    out: dict[str, Any] = {}
    for item in sets:
        key, value = item.split("=", 1)
        *groups, leaf = key.split(".")
        node = out
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = float(value)
    return out


def run_item(item: str, plant: str = "ideal", jobs: int = 1) -> dict[str, Any]:
    """One item's trials; the JSON-ready result (as :func:`ipcontrol.experiments.bongo.run_item`)."""
    runs = switch_configs(item, plant)
    if item == "c":
        runs = [r for r in runs if int(r[1].seed) in C_SEEDS]
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        results = list(pool.map(bongo._run, runs))
    out: dict[str, Any] = {"item": item, "plant": plant, "controller": "switch", "runs": results}
    out["balanced"] = sum(r["balanced"] for r in results)
    out["trials"] = len(results)
    out["failure_times_s"] = {r["label"]: r.get("summary", {}).get("failure_time_s") for r in results}
    return out


WINDOW_VARIANTS: tuple[tuple[str, ...], ...] = (
    (),
    ("base.gains.Ks=0.83",),
    ("base.gains.Ks=0.67",),
    ("base.gains.Kp=20",),
    ("switch.ramp_s=0.05",),
)
"""The ``--set`` overrides :func:`window_scan` builds: the defaults, a less damped and a
stiffer pose loop, a faster command ramp."""


DESIGN_VARIANTS: tuple[tuple[tuple[str, ...], str], ...] = (
    ((), "truth"),
    (("switch.transition_s=0.15", "switch.ramp_s=0.05"), "sensors"),
    (("switch.transition_s=0.15", "switch.ramp_s=0.05", "base.gains.Kp=20"), "truth"),
    (("switch.amplitude=0.15",), "sensors"),
)
"""Item ``t``: designs other than the defaults, as (``--set`` overrides, estimator): the
exact state; 0.15 s transitions with a 0.05 s ramp; the same with the exact state and a
stiffer pose loop; a three times larger pose amplitude."""


def switch_window(u: dict[str, float]) -> dict[str, Any]:
    """The switch window on the unstable coordinate alone, from
    :meth:`~ipcontrol.tasks.bongo.switch_model.SwitchingModel.unstable_coordinate`.

    A transition from rest lands at ``(E − 1) u*``, so the growth over a transition's lag
    is ``E = 1 + u_rest / u*``; a switch at ``u_s`` lands (mirrored) at
    ``E u_s + (E − 1) u*``.  The orbit needs the landing below ``u*`` (``u_s < (2 − E) u* / E``)
    and beyond ``−u_s`` for the next switch (``u_s > −(E − 1) u* / (E + 1)``).  Returns
    ``E``, the landing from rest and the window's ends in units of ``u*``, and whether
    the window contains 0 (a switch from rest works)."""
    landing = u["u_after_transition_from_rest"] / u["u_star"]
    growth = 1.0 + landing
    lo, hi = -(growth - 1.0) / (growth + 1.0), (2.0 - growth) / growth
    return {
        "growth": growth,
        "landing_from_rest_over_u_star": landing,
        "window_over_u_star": [lo, hi],
        "window_contains_rest": bool(lo < 0.0 < hi),
    }


def window_scan(variants: Sequence[Sequence[str]] = WINDOW_VARIANTS, plant: str = "ideal") -> dict[str, Any]:
    """For each variant (a list of ``--set`` overrides of the ``switch`` controller), the
    hybrid model's unstable coordinate and :func:`switch_window`; JSON-ready, with the
    machine and each build's wall time (``build_s``)."""
    import os

    from ipcontrol.experiments.machine import machine_info
    from ipcontrol.options import apply_overrides
    from ipcontrol.tasks.bongo.switch import build_switching_model
    from ipcontrol.tasks.bongo.switch_options import SwitchOptions
    from ipcontrol.world import World

    rows = []
    for sets in variants:
        model = build_switching_model(World.load("bongo", plant), apply_overrides(SwitchOptions(), list(sets)))
        u = model.unstable_coordinate()
        rows.append({"set": list(sets), **u, **switch_window(u), "build_s": sum(model.seconds.values())})
    return {"machine": machine_info(), "load_average": list(os.getloadavg()), "plant": plant, "variants": rows}


VIABILITY_GRIDS: tuple[tuple[int, float, float, float], ...] = (
    (21, 4.0, 0.6, 0.01),
    (21, 2.0, 0.6, 0.01),
    (21, 1.0, 0.6, 0.01),
    (21, 4.0, 1.2, 0.01),
    (21, 4.0, 0.6, 0.005),
    (41, 4.0, 0.6, 0.01),
    (41, 2.0, 0.6, 0.01),
    (41, 1.0, 0.6, 0.01),
)
""":func:`viability_variants`' grids: (cells per state, ``dp.margin``, ``dp.max_wait_s``,
``hybrid.flow_dt``, the wait step)."""
VIABILITY_FRACTIONS: tuple[float, ...] = (1.0, 0.25, 0.1, 0.06, 0.045)
"""The vertex uncertainties (fractions of a cell) :func:`viability_variants` counts at."""


def viability_variants(
    grids: Sequence[tuple[int, float, float, float]] = VIABILITY_GRIDS,
    fractions: Sequence[float] = VIABILITY_FRACTIONS,
    plant: str = "ideal",
) -> dict[str, Any]:
    """Viable cells of the default ``switch`` model (a model build per wait step) on each
    grid of ``grids``, centred on the model's orbit as the controller's grid is, per vertex
    uncertainty of ``fractions``; JSON-ready, with the machine."""
    import os

    from ipcontrol.experiments.machine import machine_info
    from ipcontrol.options import from_dict
    from ipcontrol.policies.switching.grid import viable_cells
    from ipcontrol.tasks.bongo.switch import build_switching_model
    from ipcontrol.tasks.bongo.switch_model import orbit_grid
    from ipcontrol.tasks.bongo.switch_options import SwitchOptions
    from ipcontrol.world import World

    models: dict[float, Any] = {}
    rows = []
    for cells, margin, max_wait_s, flow_dt in grids:
        if flow_dt not in models:
            opt = from_dict(SwitchOptions, {"hybrid": {"flow_dt": flow_dt}})
            models[flow_dt] = build_switching_model(World.load("bongo", plant), opt)
        model = models[flow_dt]
        grid = orbit_grid(
            model.hybrid, model.orbit, from_dict(SwitchOptions, {"dp": {"cells": cells, "margin": margin}})
        )
        ah, waits = model.hybrid.affine(), max(1, round(max_wait_s / flow_dt))
        counts = {f"{u:g}": viable_cells(ah, grid, waits, uncertainty=u).count for u in fractions}
        cell = [float(h) for h in (np.array(grid.hi) - np.array(grid.lo)) / cells]
        rows.append(
            {
                "cells": cells,
                "margin": margin,
                "max_wait_s": max_wait_s,
                "flow_dt": flow_dt,
                "cell_size": cell,
                "viable_by_uncertainty": counts,
            }
        )
        print(f"{cells}^4, margin {margin:g}, waits to {max_wait_s:g} s by {flow_dt:g} s: {counts}", flush=True)
    return {"machine": machine_info(), "load_average": list(os.getloadavg()), "plant": plant, "grids": rows}


TITLES: dict[str, str] = {
    "n": "switch: nominal and a 50 N roller push at 2 s",
    "a": "switch, Fig. 6.4: 50 N roller push at 2 s + 1 cm CoM-estimate offset",
    "b": "switch, Fig. 6.5: base-policy gains doubled / halved (models rebuilt)",
    "c": "switch, Fig. 6.6: link masses ±25 %",
    "w": "switch: pose-loop variants that open the switch window at rest (seed 0)",
    "t": "switch: other designs (exact state, faster transitions, larger poses; seed 0)",
}


def plot_runs(result: dict[str, Any], path: Path) -> None:
    """Board angle and roller position of an item's runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ipcontrol.experiments.io import save_figure

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r in result["runs"]:
        s = r.get("series")
        if not s:
            continue
        lab = None if result["item"] == "c" else r["label"] + ("" if r["balanced"] else " (fell)")
        axes[0].plot(s["time"], s["board.angle"], lw=0.8, label=lab)
        axes[1].plot(s["time"], s["roller.x"], lw=0.8, label=lab)
    axes[0].set_ylabel("board angle [rad]")
    axes[1].set_ylabel("roller x [m]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(
        f"{TITLES[result['item']]} ({result['plant']}; {result['balanced']}/{result['trials']} balanced)", fontsize=9
    )
    if result["item"] != "c":
        axes[1].legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ipcontrol.experiments.switching", description=__doc__.split("\n")[0]
    )
    parser.add_argument("items", nargs="*", metavar="ITEM", help=f"items: {', '.join(ITEMS)} (default: all)")
    parser.add_argument("--window", action="store_true", help="the switch-window scan (window_scan), no trials")
    parser.add_argument("--viability", action="store_true", help="viable cells per grid (viability_variants)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--figures", type=Path, default=Path("docs/figures"))
    args = parser.parse_args(argv)
    bad = [i for i in args.items if i not in ITEMS]
    if bad:
        parser.error(f"unknown item {bad[0]!r} (valid: {', '.join(ITEMS)})")
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.window:
        res = window_scan()
        (args.out / "switching_window.json").write_text(json.dumps(res, indent=1, default=float))
        for r in res["variants"]:
            lo, hi = r["window_over_u_star"]
            print(
                f"{' '.join(r['set']) or 'defaults'}: rate {r['rate_per_s']:.2f}/s, from rest lands at "
                f"{r['landing_from_rest_over_u_star']:.3f} u*, window ({lo:.3f}, {hi:.3f}) u*",
                flush=True,
            )
    if args.viability:
        res = viability_variants()
        (args.out / "switching_viability.json").write_text(json.dumps(res, indent=1, default=float))
    for item in args.items or ([] if args.window or args.viability else list(ITEMS)):
        subs = [("n", "contact")] if item == "e" else [(item, "ideal")]
        for sub, plant in subs:
            res = run_item(sub, plant, args.jobs)
            stem = f"switch_{sub}_{plant}"
            (args.out / f"{stem}.json").write_text(json.dumps(res, indent=1, default=float))
            plot_runs(res, args.figures / f"{stem}.png")
            times = [t for t in res["failure_times_s"].values() if t is not None]
            span = f"; falls at {min(times):.2f}-{max(times):.2f} s" if times else ""
            print(f"switch {sub} ({plant}): {res['balanced']}/{res['trials']} balanced{span}", flush=True)
    print(f"done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def plot_switching(model: Any, path: Path) -> None:
    """The switching model's cells in the plane of the flow's unstable eigenvector and the
    decision plane's normal orthogonal to it (scaled coordinates, about the DP cells' mean):
    the DP's switch and wait cells, the viable cells under the vertex uncertainty, and
    the decision plane's trace."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ipcontrol.experiments.io import save_figure

    half = model.half_widths
    X = model.grid.centers() / half
    fin = np.isfinite(model.dp.V)
    u = model.hybrid.unstable_direction() / half
    u = u / np.linalg.norm(u)
    m = X[fin].mean(axis=0) if fin.any() else X.mean(axis=0)
    if model.plane is not None:  # the plane's normal, orthogonal to u
        v = model.plane.w - (model.plane.w @ u) * u
    else:  # the DP cells' main axis orthogonal to u
        Xc = X[fin] - m
        Xo = Xc - np.outer(Xc @ u, u)
        v = np.linalg.svd(Xo, full_matrices=False)[2][0] if fin.sum() > 1 else np.roll(u, 1)
    v = v / np.linalg.norm(v)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    sw = model.dp.wait == 0
    for mask, colour, label in ((fin & ~sw, "0.7", "DP: wait"), (fin & sw, "tab:red", "DP: switch")):
        P = X[mask] - m
        ax.scatter(P @ u, P @ v, s=4, c=colour, label=f"{label} ({int(mask.sum())} cells)")
    viab = model.viability.viable
    if viab.any():
        P = X[viab] - m
        ax.scatter(P @ u, P @ v, s=12, facecolors="none", edgecolors="k", label="viable, 16 vertices")
    p = model.plane
    if p is not None:
        a, b, c = float(p.w @ u), float(p.w @ v), float(p.rho - p.w @ m)
        lim = np.array(ax.get_xlim())
        if abs(b) > 1e-12:
            ax.plot(lim, (c - a * lim) / b, "b-", lw=1.2, label="SVM plane")
        ax.set_xlim(float(lim[0]), float(lim[1]))
    ax.set_xlabel("along the flow's unstable eigenvector (scaled)")
    ax.set_ylabel("the plane's normal orthogonal to it (scaled)")
    ax.set_title(
        f"switching model: {model.grid.cells[0]}⁴ grid, viable (vertices) {model.viability.count}, "
        f"DP ({model.labels}) {int(fin.sum())} cells",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
