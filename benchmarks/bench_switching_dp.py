"""The switching controller's grid computations (thesis §4.11) on one core.

Goal (issue 16): the minimax DP on a 4-D grid of at least 21⁴ cells in under 60 s on one
core; 41⁴ as the aim.

Model: the hybrid model of the ``switch`` controller's default build on the ideal
bongo-board (the flow at P+ over 0.01 s, the 0.3 s transition fitted to 30 rollouts,
the mirror), built once through the controller's cascade; the grid is centred on its
periodic orbit as the controller's is (``dp.margin`` = 4), waits up to 0.6 s (60 steps).
Per grid size, timed (wall ``seconds`` and this process's ``cpu_s``: on a shared machine
the CPU time is the one-core cost) after a warm-up that compiles the kernels:

- ``viability``: the thesis's pessimistic viability (16 vertices per cell), from the
  whole box to the fixed point;
- ``dp_vertices``: the time-coupled minimax DP with the vertex uncertainty over every
  cell (value iteration to a relative change of 1e-6, or until the finite cells stop
  changing when none stays finite);
- ``dp_decoupled``: the decoupled form (p. 90), likewise;
- ``dp_centre``: the DP the plane is fitted to: the cells' centres alone, on their own
  viable set.

Run: ``.venv/bin/python benchmarks/bench_switching_dp.py [--cells 21 41]`` (writes
``benchmarks/results/switching_dp.json``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.machine import machine_info
from ipcontrol.options import from_dict
from ipcontrol.policies.switching.grid import Grid, minimax_dp, viable_cells
from ipcontrol.tasks.bongo.switch import build_switching_model
from ipcontrol.tasks.bongo.switch_model import orbit_grid
from ipcontrol.tasks.bongo.switch_options import SwitchOptions
from ipcontrol.world import World


def run(cells: list[int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    opt = SwitchOptions()
    model = build_switching_model(World.load("bongo", "ideal"), opt)
    build_s = time.perf_counter() - t0
    ah = model.hybrid.affine()
    waits = round(opt.dp.max_wait_s / opt.hybrid.flow_dt)
    Q, r, beta = model.Q, model.r, opt.dp.beta
    warm = Grid.symmetric([0.01, 0.01, 0.1, 0.1], 3)  # compile every kernel path once
    for vertices in (True, False):
        viable_cells(ah, warm, 5, vertices=vertices)
        for coupled in (True, False):
            minimax_dp(ah, warm, 5, Q, r, beta, coupled=coupled, vertices=vertices, max_sweeps=2)
    out: dict[str, Any] = {"machine": machine_info(), "model_build_s": build_s, "waits": waits, "grids": {}}
    for n in cells:
        grid = orbit_grid(model.hybrid, model.orbit, from_dict(SwitchOptions, {"dp": {"cells": n}}))
        row: dict[str, Any] = {"cells": grid.size}
        c = time.process_time()
        v = viable_cells(ah, grid, waits)
        row["viability"] = {
            "seconds": v.seconds,
            "cpu_s": time.process_time() - c,
            "sweeps": v.iterations,
            "viable_cells": v.count,
        }
        for name, kw in (("dp_vertices", {"coupled": True}), ("dp_decoupled", {"coupled": False})):
            c = time.process_time()
            d = minimax_dp(ah, grid, waits, Q, r, beta, tol=1e-6, **kw)
            row[name] = {
                "seconds": d.seconds,
                "cpu_s": time.process_time() - c,
                "iterations": d.iterations,
                "finite_cells": int(np.isfinite(d.V).sum()),
            }
        t, c = time.perf_counter(), time.process_time()
        vc = viable_cells(ah, grid, waits, vertices=False)
        d = minimax_dp(ah, grid, waits, Q, r, beta, viable=vc.viable, tol=1e-6, vertices=False)
        row["dp_centre"] = {
            "seconds": time.perf_counter() - t,
            "cpu_s": time.process_time() - c,
            "iterations": d.iterations,
            "viable_cells": vc.count,
            "switch_cells": int(np.sum(d.wait[np.isfinite(d.V)] == 0)),
        }
        out["grids"][f"{n}^4"] = row
        print(
            f"{n}^4 = {grid.size} cells: " + "; ".join(f"{k} {v}" for k, v in row.items() if k != "cells"), flush=True
        )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cells", type=int, nargs="+", default=[21, 31, 41])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/switching_dp.json"))
    args = parser.parse_args()
    res = run(args.cells)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
