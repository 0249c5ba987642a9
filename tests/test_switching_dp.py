"""The minimax DP and the viability iteration against brute force (thesis §4.11)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.switching.grid import AffineHybrid, Grid, minimax_dp, viable_cells


def _brute(
    model: AffineHybrid, grid: Grid, waits: int, Q, r, beta, viable, coupled, sweeps=200, pattern=False, frac=1.0
):
    """The DP in physical coordinates, cell by cell, vertex by vertex (no index maps);
    ``frac``: the vertices' box as a fraction of the cell about its centre."""
    lo, h, cells = np.array(grid.lo), grid.h, np.array(grid.cells)
    centres = grid.centers()
    S = list(itertools.product([0.0, 1.0], repeat=grid.n))

    def inside(x):
        p = (x - lo) / h
        return bool(np.all(p >= 0) and np.all(p <= cells))

    def cell_of(x):
        if not inside(x):
            return -1
        k = np.minimum(np.floor((x - lo) / h).astype(int), cells - 1)
        return int(np.ravel_multi_index(tuple(k), grid.cells))

    V = np.where(viable, 0.0, math.inf)
    for _ in range(sweeps):
        new = np.full_like(V, math.inf)
        for c in range(grid.size):
            if not viable[c]:
                continue
            kk = np.array(np.unravel_index(c, grid.cells), dtype=float)
            verts = [lo + (kk + 0.5 + frac * (np.array(s) - 0.5)) * h for s in S]
            xc = centres[c]
            per_vertex = [math.inf] * len(verts)
            best = math.inf
            run = 0.0
            alive = [True] * len(verts)
            for _j in range(waits):
                y = model.G @ xc + model.g
                cost = run + 0.5 * model.transition_s * (xc @ Q @ xc + y @ Q @ y) + r
                run += (xc @ Q @ xc) * model.dt
                for i, v in enumerate(verts):
                    if alive[i] and not inside(v):
                        alive[i] = False
                if (coupled and not all(alive)) or not any(alive):
                    break
                vals = []
                for i, v in enumerate(verts):
                    if not alive[i]:
                        continue
                    idx = cell_of(model.G @ v + model.g)
                    val = math.inf if idx < 0 else V[idx]
                    vals.append(val)
                    per_vertex[i] = min(per_vertex[i], cost + beta * val)
                if coupled and max(vals) < math.inf:
                    best = min(best, cost + beta * max(vals))
                verts = [model.F @ v + model.f for v in verts]
                xc = model.F @ xc + model.f
            new[c] = best if coupled else max(per_vertex)
        same = np.array_equal(np.isfinite(new), np.isfinite(V))
        if same and (pattern or np.allclose(new, V, rtol=1e-12, atol=0)):
            V = new
            break
        V = new
    return V


def _rotation_model(n: int, seed: int) -> AffineHybrid:
    rng = np.random.default_rng(seed)
    F = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    G = -0.5 * (np.eye(n) + 0.2 * rng.standard_normal((n, n)))
    return AffineHybrid(F, 0.01 * rng.standard_normal(n), G, 0.05 * rng.standard_normal(n), dt=0.01, transition_s=0.3)


@pytest.mark.parametrize(("n", "cells", "seed"), [(1, 9, 0), (1, 12, 1), (2, 5, 2), (2, 6, 3)])
@pytest.mark.parametrize("coupled", [True, False])
def test_dp_equals_brute_force(n: int, cells: int, seed: int, coupled: bool) -> None:
    model = _rotation_model(n, seed)
    grid = Grid.symmetric([1.0] * n, cells)
    Q = np.eye(n)
    ok = np.ones(grid.size, dtype=bool)
    res = minimax_dp(model, grid, 12, Q, 0.1, 0.5, viable=ok, coupled=coupled, tol=1e-14, max_sweeps=200)
    ref = _brute(model, grid, 12, Q, 0.1, 0.5, ok, coupled)
    assert np.array_equal(np.isfinite(res.V), np.isfinite(ref))
    fin = np.isfinite(ref)
    assert fin.any()
    np.testing.assert_allclose(res.V[fin], ref[fin], rtol=1e-9)


def test_coupled_never_below_decoupled() -> None:
    """One wait for all vertices can only cost more than one wait per vertex."""
    model = _rotation_model(2, 5)
    grid = Grid.symmetric([1.0, 1.0], 9)
    ok = np.ones(grid.size, dtype=bool)
    a = minimax_dp(model, grid, 25, np.eye(2), 0.1, 0.8, viable=ok, coupled=True, tol=1e-12)
    b = minimax_dp(model, grid, 25, np.eye(2), 0.1, 0.8, viable=ok, coupled=False, tol=1e-12)
    fin = np.isfinite(a.V)
    assert fin.any()
    assert np.all(a.V[fin] >= b.V[fin] - 1e-12)


def test_closed_form_transition_cost_only() -> None:
    """No state cost, every successor in the box: V = r / (1 - β) everywhere, wait 0."""
    n = 2
    model = AffineHybrid(np.eye(n), np.zeros(n), 0.5 * np.eye(n), np.zeros(n), dt=0.01, transition_s=0.3)
    grid = Grid.symmetric([1.0, 1.0], 6)
    res = minimax_dp(model, grid, 10, np.zeros((n, n)), 2.0, 0.9, tol=1e-12, max_sweeps=5000)
    np.testing.assert_allclose(res.V, 2.0 / (1 - 0.9), rtol=1e-9)
    assert np.all(res.wait == 0)


def test_closed_form_1d_decay_wait() -> None:
    """1-D: a stable flow x' = λx towards 0, a transition x⁺ = x with a cost r and the
    flow cost q x²: waiting is free of transitions but costs Σ qx² dt; brute-force over
    the wait on the continuous model and the DP agree on the optimal wait for a cell
    whose vertices share a cell after any wait (a fine grid, cells of equal value)."""
    lam = 0.9
    model = AffineHybrid(np.array([[lam]]), np.zeros(1), np.array([[0.0]]), np.zeros(1), dt=0.1, transition_s=0.0)
    grid = Grid.symmetric([1.0], 10)
    # the successor is always the cell [0, 0.2): V(succ) = V0; C(x, j) = Σ_{s<j} x_s² dt + r
    res = minimax_dp(model, grid, 30, np.eye(1), 0.5, 0.5, tol=1e-14, max_sweeps=2000)
    c0 = grid.index_of(np.zeros(1))
    centres = grid.centers()[:, 0]
    V0 = res.V[c0]
    for c, x in enumerate(centres):
        costs = [sum((x * lam**s) ** 2 * 0.1 for s in range(j)) + 0.5 + 0.5 * V0 for j in range(30)]
        # waits while every vertex's flow is in the box: all here (|λ| < 1)
        assert res.V[c] == pytest.approx(min(costs), rel=1e-9)
        assert res.wait[c] == int(np.argmin(costs))


def test_viability_fixed_point_and_brute_force() -> None:
    """The viable set is a fixed point (every viable cell has a wait that keeps all
    vertices viable, every other cell has none) and is the largest: it equals the
    brute-force iteration from the whole box."""
    partial = 0
    for seed in (0, 1):  # transitions that expand (x1.6) and push off-centre: a part of the box is viable
        model = _rotation_model(2, 10 + seed)
        model = AffineHybrid(model.F, model.f, model.G * 1.6, model.g + 0.3, model.dt, model.transition_s)
        grid = Grid.symmetric([1.0, 1.0], 7)
        res = viable_cells(model, grid, 15)
        partial += 0 < res.count < grid.size and len(res.removed) > 1
        # brute force: the DP's finiteness pattern from all cells is the same iteration
        ref = _brute(model, grid, 15, np.zeros((2, 2)), 1.0, 0.5, np.ones(grid.size, dtype=bool), True, pattern=True)
        assert np.array_equal(res.viable, np.isfinite(ref))
        again = viable_cells(model, grid, 30, start=res.viable)
        assert again.iterations == 1 and np.array_equal(again.viable, res.viable)
        assert res.removed[-1] == 0
    assert partial == 2  # neither all nor none viable, reached in more than one sweep


def test_viability_with_a_fraction_of_the_cell_as_uncertainty() -> None:
    """``uncertainty`` shrinks the vertices' box about the cell centre: the viable set
    equals the brute-force iteration with the shrunk vertices, 0 is the centre alone and
    1 the thesis's full cell."""
    model = _rotation_model(2, 10)
    model = AffineHybrid(model.F, model.f, model.G * 1.6, model.g + 0.3, model.dt, model.transition_s)
    grid = Grid.symmetric([1.0, 1.0], 7)
    counts = []
    for frac in (0.0, 0.4, 1.0):
        res = viable_cells(model, grid, 15, uncertainty=frac)
        ref = _brute(
            model, grid, 15, np.zeros((2, 2)), 1.0, 0.5, np.ones(grid.size, dtype=bool), True, pattern=True, frac=frac
        )
        assert np.array_equal(res.viable, np.isfinite(ref)), frac
        counts.append(res.count)
    assert np.array_equal(
        viable_cells(model, grid, 15, uncertainty=0.0).viable, viable_cells(model, grid, 15, vertices=False).viable
    )
    assert np.array_equal(viable_cells(model, grid, 15, uncertainty=1.0).viable, viable_cells(model, grid, 15).viable)
    assert counts[0] > counts[2]  # less uncertainty, more viable cells (here)
    with pytest.raises(InvalidValue, match="fraction of a cell"):
        viable_cells(model, grid, 15, uncertainty=1.5)


def test_docs_snippet_runs() -> None:
    """The example at the top of docs/switching.md runs and its asserts hold."""
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "switching.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "docs/switching.md", "exec"), {})
