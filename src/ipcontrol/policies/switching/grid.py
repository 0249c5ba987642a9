"""Minimax dynamic programming and viability over a grid of cells (thesis §4.11).

The system is a *hybrid affine model* on ``n`` states (:class:`AffineHybrid`): between
decisions it flows, ``x_{j+1} = F x_j + f`` per step ``dt``; a decision made after
``j`` steps applies the transition ``x⁺ = G x_j + g`` (for the bongo-board: the 0.3 s
pose switch followed by the mirror ``x → −x``, so one model serves both sides).

The state space is a box cut into cells (:class:`Grid`); a cell has ``2ⁿ`` vertices.
Under the thesis's pessimistic uncertainty the state after a transition may be
anywhere in the cell its prediction falls into, so a decision taken in a cell is
judged by the trajectories from all of the cell's vertices:

- **viability** (:func:`viable_cells`): a cell is viable if some wait ``j`` keeps the
  flow of every vertex inside the box up to ``j`` and puts every vertex's successor in
  a viable cell; iterated from the whole box down to the largest fixed point.
- **time-coupled minimax DP** (:func:`minimax_dp`, ``coupled=True``)::

      V(k) = min_j { C(k, j) + β max_i V(succ_i(k, j)) }

  one wait for all vertices (the thesis's eq. of §4.11); ``coupled=False`` gives the
  decoupled form of p. 90, ``V(k) = max_i min_j { C(k, j) + β V(succ_i(k, j)) }``.
  ``C(k, j)`` is the cost of the cell centre's flow for ``j`` steps
  (``Σ x_sᵀ Q x_s dt``) plus the transition's cost
  (``τ/2 (x_jᵀ Q x_j + x⁺ᵀ Q x⁺) + r``).

The sweeps are numba kernels (NumPy-free loops over cells, waits and vertices; one
core).  The successor of vertex ``s`` of cell ``k`` after ``j`` steps is affine in the
integer cell index, ``floor(H_j (k + s) + e_j)``, so each wait's maps are computed
once per sweep (:func:`_wait_maps`) and a cell costs ``O(2ⁿ n)`` per wait.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ipcontrol import _compiled
from ipcontrol.errors import InvalidValue
from ipcontrol.systems.base import FloatArray

INF = math.inf


@dataclass(frozen=True)
class AffineHybrid:
    """A hybrid affine system: flow ``x' = F x + f`` per ``dt`` [s], transition ``x⁺ = G x + g``.

    Attributes:
        F, f: the flow over one step (n x n, n).
        G, g: the transition (n x n, n), mirror included where the system has one.
        dt: the flow step [s] (the decision period).
        transition_s: the duration of the transition [s] (its cost's weight τ).
    """

    F: FloatArray
    f: FloatArray
    G: FloatArray
    g: FloatArray
    dt: float
    transition_s: float

    def __post_init__(self) -> None:
        n = np.asarray(self.F).shape[0]
        for name, a, shape in (("F", self.F, (n, n)), ("f", self.f, (n,)), ("G", self.G, (n, n)), ("g", self.g, (n,))):
            arr = np.asarray(a, dtype=float)
            if arr.shape != shape or not np.all(np.isfinite(arr)):
                raise InvalidValue(f"hybrid model: {name} must be finite of shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        if not (self.dt > 0 and self.transition_s >= 0):
            raise InvalidValue(
                f"hybrid model: dt must be > 0 and transition_s >= 0, got {self.dt}, {self.transition_s}"
            )

    @property
    def n(self) -> int:
        return int(self.F.shape[0])

    def flow(self, x: FloatArray, steps: int) -> FloatArray:
        """The flow's states from ``x`` for ``steps`` steps ((steps+1) x n, row 0 = x)."""
        out = [np.asarray(x, dtype=float)]
        for _ in range(steps):
            out.append(self.F @ out[-1] + self.f)
        return np.array(out)

    def transition(self, x: FloatArray) -> FloatArray:
        return self.G @ np.asarray(x, dtype=float) + self.g


@dataclass(frozen=True)
class Grid:
    """A box ``[lo, hi]`` cut into ``cells[d]`` equal cells per state ``d``.

    Attributes:
        lo, hi: the box's corners (n,).
        cells: cells per state (n,).
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    cells: tuple[int, ...]

    def __post_init__(self) -> None:
        if not (len(self.lo) == len(self.hi) == len(self.cells)) or not self.cells:
            raise InvalidValue("grid: lo, hi and cells need one entry per state")
        if any(c < 1 for c in self.cells) or any(not b > a for a, b in zip(self.lo, self.hi, strict=True)):
            raise InvalidValue(f"grid: cells must be >= 1 and hi > lo, got {self.cells}, {self.lo}, {self.hi}")

    @classmethod
    def symmetric(cls, half_width: tuple[float, ...] | list[float], cells: int | tuple[int, ...]) -> Grid:
        """The box ``[-half_width, half_width]`` with ``cells`` cells per state."""
        hw = tuple(float(x) for x in half_width)
        c = (int(cells),) * len(hw) if isinstance(cells, int) else tuple(int(x) for x in cells)
        return cls(tuple(-x for x in hw), hw, c)

    @property
    def n(self) -> int:
        return len(self.cells)

    @property
    def size(self) -> int:
        return int(np.prod(self.cells))

    @property
    def h(self) -> FloatArray:
        """Cell widths (n,)."""
        return (np.array(self.hi) - np.array(self.lo)) / np.array(self.cells)

    def centers(self) -> FloatArray:
        """Every cell's centre (size x n), in C order of the cell index."""
        axes = [np.array(self.lo[d]) + (np.arange(self.cells[d]) + 0.5) * self.h[d] for d in range(self.n)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def index_of(self, x: FloatArray) -> int:
        """The flat index of the cell containing ``x``, or -1 outside the (closed) box."""
        p = (np.asarray(x, dtype=float) - np.array(self.lo)) / self.h
        n = np.array(self.cells)
        if np.any(p < 0) or np.any(p > n):
            return -1
        k = np.minimum(np.floor(p).astype(int), n - 1)
        return int(np.ravel_multi_index(tuple(k), self.cells))

    def vertex_signs(self) -> FloatArray:
        """The ``2ⁿ`` vertex offsets in cell units (0 or 1 per state)."""
        return np.array(np.meshgrid(*([[0.0, 1.0]] * self.n), indexing="ij")).reshape(self.n, -1).T


def _wait_maps(
    model: AffineHybrid, grid: Grid, waits: int, vertices: bool = True, uncertainty: float = 1.0
) -> tuple[FloatArray, ...]:
    """Per wait ``j``: flow and successor maps in cell-index coordinates, with each
    vertex offset added (``flow_off[j, i] = P_j s_i + m_j``, ``succ_off[j, i] = H_j s_i + e_j``),
    the flow of the cell's centre and the half-extent of its image (``flow_ctr``,
    ``flow_ext``), the index-coordinate matrices ``P_j``, ``H_j``, and the centre's flow
    ``Φ_j``, ``d_j``."""
    n = grid.n
    lo, h = np.array(grid.lo), grid.h
    D, Dinv = np.diag(h), np.diag(1.0 / h)
    if not 0.0 <= uncertainty <= 1.0:
        raise InvalidValue(f"the vertex uncertainty must be a fraction of a cell in [0, 1], got {uncertainty}")
    S = 0.5 + uncertainty * (grid.vertex_signs() - 0.5) if vertices else np.full((1, n), 0.5)
    nv = S.shape[0]
    Pm, Hm = np.zeros((waits, n, n)), np.zeros((waits, n, n))
    flow_off, succ_off = np.zeros((waits, nv, n)), np.zeros((waits, nv, n))
    flow_ctr, flow_ext = np.zeros((waits, n)), np.zeros((waits, n))
    Phi, dvec = np.zeros((waits, n, n)), np.zeros((waits, n))
    Pj, dj = np.eye(n), np.zeros(n)
    for j in range(waits):
        Phi[j], dvec[j] = Pj, dj
        P = Dinv @ Pj @ D
        m = Dinv @ (Pj @ lo + dj - lo)
        Gt = model.G @ Pj
        H = Dinv @ Gt @ D
        e = Dinv @ (Gt @ lo + model.G @ dj + model.g - lo)
        Pm[j], Hm[j] = P, H
        flow_off[j] = S @ P.T + m
        succ_off[j] = S @ H.T + e
        flow_ctr[j] = P @ (S.mean(axis=0) if vertices else S[0]) + m
        flow_ext[j] = 0.5 * uncertainty * np.abs(P).sum(axis=1) if vertices else 0.0
        Pj, dj = model.F @ Pj, model.F @ dj + model.f
    return Pm, Hm, flow_off, succ_off, flow_ctr, flow_ext, Phi, dvec


def _sweep_py(
    mode: int,
    V: np.ndarray,
    viable: np.ndarray,
    cells: np.ndarray,
    Pm: np.ndarray,
    Hm: np.ndarray,
    flow_off: np.ndarray,
    succ_off: np.ndarray,
    flow_ctr: np.ndarray,
    flow_ext: np.ndarray,
    Phi: np.ndarray,
    dvec: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    Q: np.ndarray,
    centers_lo: np.ndarray,
    h: np.ndarray,
    dt: float,
    tau: float,
    r: float,
    beta: float,
    V_out: np.ndarray,
    wait_out: np.ndarray,
) -> int:
    """One sweep over the cells (numba-compiled below; the loops are plain so it compiles).

    ``mode`` 0: viability, in place on ``viable`` (returns the number of cells removed);
    1: time-coupled minimax value update into ``V_out``/``wait_out``; 2: the decoupled
    form.  Cells not viable get ``V_out = inf`` and wait -1."""
    n = cells.shape[0]
    waits, nvert = flow_off.shape[0], flow_off.shape[1]
    size = viable.shape[0]
    strides = np.empty(n, dtype=np.int64)
    s = 1
    for d in range(n - 1, -1, -1):
        strides[d] = s
        s *= cells[d]
    k = np.empty(n, dtype=np.float64)
    base_f = np.empty(n)
    base_s = np.empty(n)
    xc = np.empty(n)
    y = np.empty(n)
    worst = 0.0
    best_i = np.empty(nvert)
    alive = np.empty(nvert, dtype=np.bool_)
    removed = 0
    for c in range(size):
        if not viable[c]:
            if mode != 0:
                V_out[c] = np.inf
                wait_out[c] = -1
            continue
        rem = c
        for d in range(n):
            k[d] = rem // strides[d]
            rem = rem % strides[d]
        found = False
        best = np.inf
        best_j = -1
        for i in range(nvert):
            best_i[i] = np.inf
            alive[i] = True
        running = 0.0
        for j in range(waits):
            cost = 0.0
            if mode != 0:
                # the centre's state after j steps and the transition's cost
                for a in range(n):
                    acc = dvec[j, a]
                    for b in range(n):
                        acc += Phi[j, a, b] * (centers_lo[b] + (k[b] + 0.5) * h[b])
                    xc[a] = acc
                for a in range(n):
                    acc = g[a]
                    for b in range(n):
                        acc += G[a, b] * xc[b]
                    y[a] = acc
                qx = 0.0
                qy = 0.0
                for a in range(n):
                    for b in range(n):
                        qx += xc[a] * Q[a, b] * xc[b]
                        qy += y[a] * Q[a, b] * y[b]
                cost = running + 0.5 * tau * (qx + qy) + r
                running += qx * dt
            for a in range(n):
                sf = 0.0
                ss = 0.0
                for b in range(n):
                    sf += Pm[j, a, b] * k[b]
                    ss += Hm[j, a, b] * k[b]
                base_f[a] = sf
                base_s[a] = ss
            # which vertices' flows are still inside the box after j steps (one wait for
            # all: the cell's image, a parallelotope, is inside iff its centre ± extent is)
            left = False
            any_alive = False
            if mode != 2:
                for a in range(n):
                    p = base_f[a] + flow_ctr[j, a]
                    if p - flow_ext[j, a] < 0.0 or p + flow_ext[j, a] > cells[a]:
                        left = True
                        break
                if left:
                    break
                any_alive = True
            for i in range(nvert if mode == 2 else 0):
                if not alive[i]:
                    continue
                for a in range(n):
                    p = base_f[a] + flow_off[j, i, a]
                    if p < 0.0 or p > cells[a]:
                        alive[i] = False
                        left = True
                        break
                if alive[i]:
                    any_alive = True
            if (mode != 2 and left) or not any_alive:
                break  # a flow has left the box: no later wait (for the decoupled form: for that vertex)
            worst = -np.inf
            ok = True
            for i in range(nvert):
                if not alive[i]:
                    continue
                idx = 0
                for a in range(n):
                    p = base_s[a] + succ_off[j, i, a]
                    if p < 0.0 or p > cells[a]:
                        idx = -1
                        break
                    q = min(math.floor(p), cells[a] - 1)  # the box is closed: its upper face is in the last cell
                    idx += int(q) * strides[a]
                if mode == 0:
                    if idx < 0 or not viable[idx]:
                        ok = False
                        break
                elif mode == 1:
                    v = np.inf if idx < 0 else V[idx]
                    if v > worst:
                        worst = v
                    if worst == np.inf:
                        ok = False
                        break
                else:
                    v = np.inf if idx < 0 else V[idx]
                    tot = cost + beta * v
                    if tot < best_i[i]:
                        best_i[i] = tot
            if mode == 0:
                if ok:
                    found = True
                    break
            elif mode == 1 and ok:
                tot = cost + beta * worst
                if tot < best:
                    best = tot
                    best_j = j
        if mode == 0:
            if not found:
                viable[c] = False
                removed += 1
        elif mode == 1:
            V_out[c] = best
            wait_out[c] = best_j
        else:
            worst_i = -np.inf
            for i in range(nvert):
                if best_i[i] > worst_i:
                    worst_i = best_i[i]
            V_out[c] = worst_i
            wait_out[c] = 0
    return removed


_sweep = _compiled.njit(_sweep_py)


@dataclass(frozen=True)
class ViabilityResult:
    """The viable cells of a grid.

    Attributes:
        viable: flags per cell (C order of the cell index).
        iterations: sweeps until no cell was removed.
        removed: cells removed per sweep.
        seconds: wall time [s].
    """

    viable: np.ndarray
    iterations: int
    removed: tuple[int, ...]
    seconds: float

    @property
    def count(self) -> int:
        return int(self.viable.sum())

    @property
    def fraction(self) -> float:
        return float(self.viable.mean())


def viable_cells(
    model: AffineHybrid,
    grid: Grid,
    waits: int,
    start: np.ndarray | None = None,
    max_sweeps: int = 10_000,
    vertices: bool = True,
    uncertainty: float = 1.0,
) -> ViabilityResult:
    """The largest set of cells in which some wait keeps every vertex's flow in the box
    and sends every vertex's successor into the set (module docstring).

    Args:
        model: the hybrid model.
        grid: the cells.
        waits: the waits considered, ``j = 0 … waits-1`` steps of ``model.dt``.
        start: the cells to start from (default: all).
        max_sweeps: a bound on the iteration.
        vertices: judge a cell by its ``2ⁿ`` vertices (the thesis's pessimistic
            uncertainty) or, False, by its centre alone (a deterministic grid model).
        uncertainty: the vertices' box as a fraction of the cell about its centre
            (1: the cell's own vertices, the thesis's; 0: the centre alone), to measure
            how much of the thesis's uncertainty a model can take.
    """
    t0 = time.perf_counter()
    if model.n != grid.n:
        raise InvalidValue(f"the model has {model.n} states, the grid {grid.n}")
    viable = np.ones(grid.size, dtype=np.bool_) if start is None else np.array(start, dtype=np.bool_)
    maps = _wait_maps(model, grid, waits, vertices, uncertainty)
    args = _kernel_args(model, grid, maps)
    removed: list[int] = []
    dummy_v, dummy_w = np.zeros(1), np.zeros(1, dtype=np.int64)
    for _ in range(max_sweeps):
        zq, lo, h = np.zeros((grid.n, grid.n)), np.array(grid.lo, dtype=float), grid.h
        r = int(_sweep(0, dummy_v, viable, *args, zq, lo, h, model.dt, 0.0, 0.0, 0.5, dummy_v, dummy_w))
        removed.append(r)
        if r == 0:
            break
    return ViabilityResult(viable, len(removed), tuple(removed), time.perf_counter() - t0)


def _kernel_args(model: AffineHybrid, grid: Grid, maps: tuple[FloatArray, ...]) -> tuple[object, ...]:
    Pm, Hm, flow_off, succ_off, flow_ctr, flow_ext, Phi, dvec = maps
    cells = np.array(grid.cells, dtype=np.int64)
    return (cells, Pm, Hm, flow_off, succ_off, flow_ctr, flow_ext, Phi, dvec, model.G, model.g)


@dataclass(frozen=True)
class DPResult:
    """The minimax value and the wait per cell.

    Attributes:
        V: value per cell (inf outside the viable set).
        wait: the minimizing wait per cell in steps (-1 outside; the coupled form only,
            0 for the decoupled form).
        iterations: value-iteration sweeps.
        residual: the last sweep's largest change (relative to the largest value).
        seconds: wall time [s].
        coupled: the time-coupled form (True) or the decoupled one.
    """

    V: np.ndarray
    wait: np.ndarray
    iterations: int
    residual: float
    seconds: float
    coupled: bool = True
    history: tuple[float, ...] = field(default=())


def minimax_dp(
    model: AffineHybrid,
    grid: Grid,
    waits: int,
    Q: FloatArray,
    r: float,
    beta: float,
    viable: np.ndarray | None = None,
    coupled: bool = True,
    tol: float = 1e-6,
    max_sweeps: int = 2000,
    vertices: bool = True,
    uncertainty: float = 1.0,
) -> DPResult:
    """Value iteration of the minimax DP over the viable cells (module docstring).

    Args:
        model, grid, waits: as :func:`viable_cells`.
        Q: the state cost (n x n) per second of flow and of transition.
        r: the cost of one transition.
        beta: the discount per transition (0 < β < 1).
        viable: the cells the DP runs on (default: all; cells outside get inf).
        coupled: one wait for all vertices (the thesis's form) or one per vertex.
        tol: stop when the largest change is below ``tol`` times the largest finite value.
        max_sweeps: a bound on the iteration.
        vertices, uncertainty: as :func:`viable_cells`.
    """
    t0 = time.perf_counter()
    if not 0 < beta < 1:
        raise InvalidValue(f"the discount beta must be in (0, 1), got {beta}")
    Qm = np.asarray(Q, dtype=float)
    if Qm.shape != (grid.n, grid.n):
        raise InvalidValue(f"Q must be ({grid.n}, {grid.n}), got {Qm.shape}")
    ok = np.ones(grid.size, dtype=np.bool_) if viable is None else np.asarray(viable, dtype=np.bool_)
    maps = _wait_maps(model, grid, waits, vertices, uncertainty)
    args = _kernel_args(model, grid, maps)
    V = np.where(ok, 0.0, INF)
    V_new = np.empty_like(V)
    wait = np.full(grid.size, -1, dtype=np.int64)
    mode = 1 if coupled else 2
    lo, h = np.array(grid.lo, dtype=float), grid.h
    res, history = INF, []
    for _ in range(max_sweeps):
        _sweep(mode, V, ok, *args, Qm, lo, h, model.dt, model.transition_s, float(r), float(beta), V_new, wait)
        fin = np.isfinite(V_new) & np.isfinite(V)
        scale = max(float(np.max(V_new[np.isfinite(V_new)], initial=0.0)), 1e-300)
        changed = np.isfinite(V_new) != np.isfinite(V)
        res = INF if changed.any() else (float(np.max(np.abs(V_new[fin] - V[fin]), initial=0.0)) / scale)
        history.append(res)
        V, V_new = V_new, V
        if res < tol:
            break
    return DPResult(V.copy(), wait.copy(), len(history), res, time.perf_counter() - t0, coupled, tuple(history))


def cycles_survived(
    model: AffineHybrid,
    decide: object,
    x0: FloatArray,
    cycles: int,
    max_wait: int,
    noise: FloatArray | None = None,
    seed: int = 0,
    bound: FloatArray | None = None,
) -> int:
    """Run the hybrid model closed by ``decide(z) -> bool`` (e.g. a decision plane's
    ``switch``) from ``x0``: per step the rule sees the state plus seeded Gaussian
    ``noise`` (std per state) and switches or flows on.  Returns the number of
    transitions made before a wait exceeded ``max_wait`` steps or the state left
    ``|x| <= bound`` (default: unbounded), at most ``cycles``."""
    rng = np.random.default_rng(seed)
    sd = np.zeros(model.n) if noise is None else np.asarray(noise, dtype=float)
    lim = np.full(model.n, np.inf) if bound is None else np.asarray(bound, dtype=float)
    x = np.asarray(x0, dtype=float)
    rule = decide  # a callable
    for c in range(cycles):
        j = 0
        while not rule(x + sd * rng.standard_normal(model.n)):  # type: ignore[operator]
            x = model.F @ x + model.f
            j += 1
            if j > max_wait or np.any(np.abs(x) > lim):
                return c
        x = model.G @ x + model.g
        if np.any(np.abs(x) > lim):
            return c
    return cycles
