"""The condensed receding-horizon QP (thesis §4.10, eqs. 4.2–4.5).

Node ``k = 0 … N−1`` of the horizon applies ``u_k`` over one interval with its affine model
``x_{k+1} = A_k x_k + B_k u_k + c_k`` (:class:`~ipcontrol.policies.rhc.model.NodeModel`,
``c_k = x_next − A_k x_ref``).  Stacking ``X = [x_1 … x_N]`` and ``U = [u_0 … u_{N−1}]``:

    X = Φ x_0 + G U + d                                  (eq. 4.4: G is the thesis's 𝐁)

with ``G`` block lower-triangular, ``G[k, j] = A_k ⋯ A_{j+1} B_j``.  Along a trajectory
``(X_old, U_old)`` of a nonlinear model, linearized per node, ``X_new = X_old + G ΔU``, so
the same matrices give the SQP sub-problem of eq. 4.5 (solved directly in ``U_new``).

The cost (eq. 4.2 with the penalties of §4.10 and the decay of §6.2.1), with node weights
``w_k = decay^k`` on ``u_k`` and ``x_{k+1}``::

    J = Σ_k w_k [ (x_{k+1} − x*)ᵀ Q_k (x_{k+1} − x*) + u_kᵀ R u_k
                  + ρ_x (x_{k+1} − x_k)ᵀ Q (x_{k+1} − x_k) + ρ_u (u_k − u_{k−1})ᵀ R (u_k − u_{k−1}) ]

with ``Q_k = Q`` except ``Q_{N−1} = terminal_weight · Q``, ``x_0`` the current state and
``u_{−1}`` the last applied action.  In ``U`` alone: ``J = ½ Uᵀ H U + fᵀ U + const`` with
``f = L_x x_0 + L_u u_{−1} + f_0`` — ``H``, ``L_x``, ``L_u``, ``f_0`` depend only on the node
models, so a single linear model builds them once.  Constraints: ``|u_k| ≤ ū`` (simple
bounds) and ``|x_{k+1} − x*| ≤ x̄`` for the features with a finite bound (rows of ``G``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ipcontrol import _compiled
from ipcontrol.policies.rhc.model import NodeModel

FloatArray = np.ndarray

_numba: Any = _compiled._numba

COMPILED: bool = _numba is not None
"""Whether the compiled per-tick cost (:func:`trajectory_cost_compiled`) is available
(numba installed)."""


@dataclass(frozen=True)
class CostSpec:
    """The cost and bounds of one horizon (weights before stacking).

    Attributes:
        Q: (n, n) state cost; R: (m, m) action cost.
        decay: per-node factor of future costs, in (0, 1].
        terminal_weight: multiplier of ``Q`` on the last state.
        state_rate_weight, action_rate_weight: ρ_x, ρ_u (scaled by ``Q``, ``R``).
        x_target: (n,) the state the cost pulls towards (``x*``).
        state_bound: (n,) ``|x − x*|`` bounds (inf: none).
        action_bound: (m,) ``|u|`` bounds (inf: none).
    """

    Q: FloatArray
    R: FloatArray
    decay: float
    terminal_weight: float
    state_rate_weight: float
    action_rate_weight: float
    x_target: FloatArray
    state_bound: FloatArray
    action_bound: FloatArray


@dataclass(frozen=True)
class Prediction:
    """``X = Φ x_0 + G U + d`` (stacked, ``X`` of length ``N n``)."""

    Phi: FloatArray  # (N n, n)
    G: FloatArray  # (N n, N m)
    d: FloatArray  # (N n,)


def predict_matrices(models: Sequence[NodeModel]) -> Prediction:
    """Φ, G (eq. 4.4) and d from one node model per node (time-varying allowed)."""
    N = len(models)
    n, m = models[0].n, models[0].m
    Phi = np.zeros((N * n, n))
    G = np.zeros((N * n, N * m))
    d = np.zeros(N * n)
    prev = np.zeros((n, 1 + n + N * m))  # [d | Φ | G] of the previous node
    prev[:, 1 : 1 + n] = np.eye(n)
    blocks = np.empty((N * n, 1 + n + N * m))
    for k, mod in enumerate(models):
        cur = blocks[k * n : (k + 1) * n]
        w = 1 + n + k * m  # only the columns that can be nonzero
        np.matmul(mod.A, prev[:, :w], out=cur[:, :w])
        cur[:, 0] += mod.x_next - mod.A @ mod.x_ref
        cur[:, w : w + m] = mod.B
        cur[:, w + m :] = 0.0
        prev = cur
    d[:] = blocks[:, 0]
    Phi[:] = blocks[:, 1 : 1 + n]
    G[:] = blocks[:, 1 + n :]
    return Prediction(Phi, G, d)


def node_weights(N: int, decay: float) -> FloatArray:
    """``w_k = decay^k``, k = 0 … N−1."""
    return decay ** np.arange(N, dtype=float)


@dataclass(frozen=True)
class CondensedQP:
    """``min ½ Uᵀ H U + fᵀ U`` s.t. ``|U| ≤ ū``, ``lo ≤ G_s U ≤ hi`` — the QP in ``U`` only.

    ``f = L_x x_0 + L_u u_prev + f_0``; state-bound rows ``lo = lo_0 − Φ_s x_0`` (resp. hi).
    """

    H: FloatArray
    L_x: FloatArray
    L_u: FloatArray
    f_0: FloatArray
    prediction: Prediction
    G_s: FloatArray  # (rows, N m) state-bound rows of G (node-major)
    Phi_s: FloatArray
    lo_0: FloatArray
    hi_0: FloatArray
    u_lo: FloatArray  # (N m,)
    u_hi: FloatArray
    rows_per_node: int

    def linear_term(self, x0: FloatArray, u_prev: FloatArray) -> FloatArray:
        return self.L_x @ x0 + self.L_u @ u_prev + self.f_0

    def state_rows(self, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
        shift = self.Phi_s @ x0
        return self.lo_0 - shift, self.hi_0 - shift

    def states(self, x0: FloatArray, U: FloatArray) -> FloatArray:
        """Stacked predicted states ``[x_1 … x_N]`` (N n,)."""
        p = self.prediction
        return p.Phi @ x0 + p.G @ U + p.d


@dataclass(frozen=True)
class StackedCost:
    """The parts of the condensed QP that depend only on the cost and the horizon (built
    once per controller; the node models enter only through ``Φ``, ``G``, ``d``)."""

    Px: FloatArray  # (N n, N n) state-side quadratic form
    Pu: FloatArray  # (N m, N m) action-side quadratic form
    Sx0: FloatArray  # (N n, n): the x_0 coupling of the state-rate penalty
    Su0: FloatArray  # (N m, m): the u_{-1} coupling of the action-rate penalty
    WxXt: FloatArray  # (N n,)
    rows: np.ndarray  # state-bound rows of X
    lo_t: FloatArray  # (Xt − x̄)[rows]
    hi_t: FloatArray
    u_hi: FloatArray  # (N m,)
    rows_per_node: int


def stack_cost(cost: CostSpec, N: int) -> StackedCost:
    """:class:`StackedCost` of ``cost`` over ``N`` nodes."""
    n, m = cost.Q.shape[0], cost.R.shape[0]
    w = node_weights(N, cost.decay)
    wq = w.copy()
    wq[-1] *= cost.terminal_weight
    Wx = np.kron(np.diag(wq), cost.Q)
    Wu = np.kron(np.diag(w), cost.R)
    # consecutive differences: D X − E x0 (states), D U − E u_prev (actions)
    Dn = np.eye(N * n) - np.eye(N * n, k=-n)
    Dm = np.eye(N * m) - np.eye(N * m, k=-m)
    Wdx = cost.state_rate_weight * np.kron(np.diag(w), cost.Q)
    Wdu = cost.action_rate_weight * np.kron(np.diag(w), cost.R)
    En = np.zeros((N * n, n))
    En[:n] = np.eye(n)
    Em = np.zeros((N * m, m))
    Em[:m] = np.eye(m)
    Xt = np.tile(cost.x_target, N)
    bounded = np.flatnonzero(np.isfinite(cost.state_bound))
    rows = (np.arange(N)[:, None] * n + bounded[None, :]).ravel()
    sb = np.tile(cost.state_bound, N)[rows]
    u_hi = np.tile(np.where(np.isfinite(cost.action_bound), cost.action_bound, 1e30), N)
    return StackedCost(
        Px=Wx + Dn.T @ Wdx @ Dn,
        Pu=Wu + Dm.T @ Wdu @ Dm,
        Sx0=Dn.T @ Wdx @ En,
        Su0=Dm.T @ Wdu @ Em,
        WxXt=Wx @ Xt,
        rows=rows,
        lo_t=Xt[rows] - sb,
        hi_t=Xt[rows] + sb,
        u_hi=u_hi,
        rows_per_node=len(bounded),
    )


def condense(models: Sequence[NodeModel], cost: CostSpec, stacked: StackedCost | None = None) -> CondensedQP:
    """Build the condensed QP (eq. 4.5) of the horizon ``models`` under ``cost``
    (``stacked``: :func:`stack_cost` of ``cost``, to reuse across calls)."""
    sc = stack_cost(cost, len(models)) if stacked is None else stacked
    pred = predict_matrices(models)
    G, Phi, d = pred.G, pred.Phi, pred.d
    GtPx = G.T @ sc.Px
    H = 2.0 * (GtPx @ G + sc.Pu)
    H = 0.5 * (H + H.T)
    rows = sc.rows
    return CondensedQP(
        H=H,
        L_x=2.0 * (GtPx @ Phi - G.T @ sc.Sx0),
        L_u=-2.0 * sc.Su0,
        f_0=2.0 * (GtPx @ d - G.T @ sc.WxXt),
        prediction=pred,
        G_s=np.ascontiguousarray(G[rows]),
        Phi_s=np.ascontiguousarray(Phi[rows]),
        lo_0=sc.lo_t - d[rows],
        hi_0=sc.hi_t - d[rows],
        u_lo=-sc.u_hi,
        u_hi=sc.u_hi,
        rows_per_node=sc.rows_per_node,
    )


def cost_weights(N: int, cost: CostSpec) -> tuple[FloatArray, FloatArray]:
    """The node weights of :func:`horizon_cost`: ``w_k`` on the actions and rates, and
    ``w_k`` with the terminal weight on the last state."""
    w = node_weights(N, cost.decay)
    wq = w.copy()
    wq[-1] *= cost.terminal_weight
    return w, wq


def horizon_cost(x0: FloatArray, X: FloatArray, U: FloatArray, u_prev: FloatArray, cost: CostSpec) -> float:
    """The cost ``J`` of states ``X`` (N, n) and actions ``U`` (N, m) from ``x_0`` (eq. 4.2)."""
    N = U.shape[0]
    w, wq = cost_weights(N, cost)
    return trajectory_cost(np.vstack([x0, X]), U, u_prev, cost, w, wq)


def trajectory_cost(
    X: FloatArray, U: FloatArray, u_prev: FloatArray, cost: CostSpec, w: FloatArray, wq: FloatArray
) -> float:
    """:func:`horizon_cost` of the trajectory ``X`` (N+1, n) *with* ``x_0`` as its first
    row, with the node weights given (:func:`cost_weights`): the same operations, without
    re-stacking ``x_0`` and re-computing the weights (the per-tick path of a fixed model)."""
    e = X[1:] - cost.x_target
    dx = X[1:] - X[:-1]  # np.diff's own subtraction
    du = np.empty(U.shape)
    np.subtract(U[:1], u_prev, out=du[:1])
    np.subtract(U[1:], U[:-1], out=du[1:])
    qe = ((e @ cost.Q) * e).sum(axis=1)
    ru = ((U @ cost.R) * U).sum(axis=1)
    qd = ((dx @ cost.Q) * dx).sum(axis=1)
    rd = ((du @ cost.R) * du).sum(axis=1)
    return float(wq @ qe + w @ ru + cost.state_rate_weight * (w @ qd) + cost.action_rate_weight * (w @ rd))


def _trajectory_cost_loops(
    X: Any, U: Any, u_prev: Any, offset: Any, Q: Any, R: Any, xt: Any, w: Any, wq: Any, srw: float, arw: float
) -> float:
    """:func:`trajectory_cost` of the plan ``U + offset`` (previous action
    ``u_prev + offset``) written out in loops (compiled by numba)."""
    N, n = U.shape[0], X.shape[1]
    m = U.shape[1]
    total_qe = 0.0
    total_ru = 0.0
    total_qd = 0.0
    total_rd = 0.0
    e = np.empty(n)
    dx = np.empty(n)
    v = np.empty(m)
    du = np.empty(m)
    for k in range(N):
        for i in range(n):
            e[i] = X[k + 1, i] - xt[i]
            dx[i] = X[k + 1, i] - X[k, i]
        for j in range(m):
            v[j] = U[k, j] + offset[j]
            prev = (U[k - 1, j] + offset[j]) if k > 0 else (u_prev[j] + offset[j])
            du[j] = v[j] - prev
        qe = 0.0
        qd = 0.0
        for i in range(n):
            se = 0.0
            sd = 0.0
            for j in range(n):
                se += e[j] * Q[j, i]
                sd += dx[j] * Q[j, i]
            qe += se * e[i]
            qd += sd * dx[i]
        ru = 0.0
        rd = 0.0
        for i in range(m):
            su = 0.0
            sr = 0.0
            for j in range(m):
                su += v[j] * R[j, i]
                sr += du[j] * R[j, i]
            ru += su * v[i]
            rd += sr * du[i]
        total_qe += wq[k] * qe
        total_ru += w[k] * ru
        total_qd += w[k] * qd
        total_rd += w[k] * rd
    return total_qe + total_ru + srw * total_qd + arw * total_rd


_cost_kernel: Any = _compiled.njit(_trajectory_cost_loops) if _numba is not None else None


def trajectory_cost_compiled(
    X: FloatArray,
    U: FloatArray,
    u_prev: FloatArray,
    offset: FloatArray,
    cost: CostSpec,
    w: FloatArray,
    wq: FloatArray,
) -> float:
    """``trajectory_cost(X, U + offset, u_prev + offset, cost, w, wq)`` in one compiled
    call (≈ 1 µs instead of ≈ 25 small NumPy operations).  Equal to round-off (the sums
    run in another order than NumPy's: ``tests/test_rhc_fast_paths.py``); only the
    logged cost comes from it, nothing the controller acts on.  Without numba: the
    NumPy :func:`trajectory_cost`."""
    if _cost_kernel is None:  # pragma: no cover - numba missing
        return trajectory_cost(X, U + offset, u_prev + offset, cost, w, wq)
    return float(
        _cost_kernel(
            X,
            U,
            u_prev,
            offset,
            cost.Q,
            cost.R,
            cost.x_target,
            w,
            wq,
            float(cost.state_rate_weight),
            float(cost.action_rate_weight),
        )
    )


def _plan_loops(
    U_qp: Any,
    x0: Any,
    Phi: Any,
    G: Any,
    d: Any,
    offset: Any,
    bound: Any,
    u_prev: Any,
    Q: Any,
    R: Any,
    xt: Any,
    w: Any,
    wq: Any,
    srw: float,
    arw: float,
    X: Any,
    U: Any,
) -> float:
    """The fixed model's plan from the QP's solution ``U_qp`` (N m,) in ``v = u + d``:
    ``U = clip(U_qp − offset, ±bound)`` (N, m; elementwise, the same values as NumPy's),
    the predicted states ``X = [x_0; Φ x_0 + G U_qp + d]`` (N+1, n) and its cost
    (:func:`_trajectory_cost_loops`), in one compiled call."""
    N, m = U.shape[0], U.shape[1]
    n = X.shape[1]
    for k in range(N):
        for j in range(m):
            u = U_qp[k * m + j] - offset[j]
            U[k, j] = u if u != u else min(max(u, -bound[j]), bound[j])  # NaN passes, as in NumPy
    for i in range(n):
        X[0, i] = x0[i]
    for r in range(N * n):
        s = 0.0
        for c in range(n):
            s += Phi[r, c] * x0[c]
        t = 0.0
        for c in range(N * m):
            t += G[r, c] * U_qp[c]
        X[1 + r // n, r % n] = s + t + d[r]
    return _cost_kernel(X, U, u_prev, offset, Q, R, xt, w, wq, srw, arw)  # type: ignore[no-any-return]


_plan_kernel: Any = _compiled.njit(_plan_loops) if _numba is not None else None


def fixed_plan(
    qp: CondensedQP,
    U_qp: FloatArray,
    x0: FloatArray,
    offset: FloatArray,
    u_prev: FloatArray,
    cost: CostSpec,
    w: FloatArray,
    wq: FloatArray,
) -> tuple[FloatArray, FloatArray, float] | None:
    """``(U, X, J)`` of a fixed model's QP solution ``U_qp`` in one compiled call
    (:func:`_plan_loops`): the plan ``U`` bit for bit as
    ``clip(U_qp.reshape(N, m) − offset, ±action_bound)``; the predicted states ``X``
    and the cost ``J`` equal to round-off (``tests/test_rhc_fast_paths.py``).  ``None``
    without numba (the caller takes the NumPy path)."""
    if _plan_kernel is None:  # pragma: no cover - numba missing
        return None
    m = offset.shape[0]
    N = U_qp.shape[0] // m
    X = np.empty((N + 1, x0.shape[0]))
    U = np.empty((N, m))
    p = qp.prediction
    J = _plan_kernel(
        U_qp,
        x0,
        p.Phi,
        p.G,
        p.d,
        offset,
        cost.action_bound,
        u_prev,
        cost.Q,
        cost.R,
        cost.x_target,
        w,
        wq,
        float(cost.state_rate_weight),
        float(cost.action_rate_weight),
        X,
        U,
    )
    return U, X, float(J)


def _interior_loops(
    L: Any,
    L_x: Any,
    L_u: Any,
    f_0: Any,
    x0: Any,
    u_prev: Any,
    u_lo: Any,
    u_hi: Any,
    offset: Any,
    G_s: Any,
    Phi_s: Any,
    lo_0: Any,
    hi_0: Any,
    U: Any,
) -> bool:
    """The unconstrained minimiser ``U = −H⁻¹ f`` of the condensed QP (``L``: the lower
    Cholesky factor of ``H``; ``f = L_x x_0 + L_u u_prev + f_0``) into ``U``, and whether
    it lies strictly inside every bound: ``u_lo + d < U < u_hi + d`` (``d`` = ``offset``
    per node) and ``lo_0 − Φ_s x_0 < G_s U < hi_0 − Φ_s x_0``.  A convex QP whose
    unconstrained minimiser is feasible has it as its solution, with no active
    constraint (:meth:`CondensedQP.interior_solution`)."""
    nU = U.shape[0]
    n = x0.shape[0]
    m = offset.shape[0]
    mu = u_prev.shape[0]
    y = np.empty(nU)
    for i in range(nU):  # forward: L y = −f
        s = 0.0
        for c in range(n):
            s += L_x[i, c] * x0[c]
        for c in range(mu):
            s += L_u[i, c] * u_prev[c]
        t = -(s + f_0[i])
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(nU - 1, -1, -1):  # backward: Lᵀ U = y
        t = y[i]
        for k in range(i + 1, nU):
            t -= L[k, i] * U[k]
        U[i] = t / L[i, i]
    for i in range(nU):
        d = offset[i % m]
        if not (u_lo[i] + d < U[i] < u_hi[i] + d):
            return False
    for r in range(G_s.shape[0]):
        shift = 0.0
        for c in range(n):
            shift += Phi_s[r, c] * x0[c]
        g = 0.0
        for c in range(nU):
            g += G_s[r, c] * U[c]
        if not (lo_0[r] - shift < g < hi_0[r] - shift):
            return False
    return True


_interior_kernel: Any = _compiled.njit(_interior_loops) if _numba is not None else None


def interior_solution(
    qp: CondensedQP, chol: FloatArray, x0: FloatArray, u_prev: FloatArray, offset: FloatArray
) -> FloatArray | None:
    """The QP's solution when no constraint is active, else None (the caller then runs
    the active-set solver).

    ``chol``: the lower Cholesky factor of ``qp.H``; ``u_prev``: the previous action in
    the QP's variable (``u_{−1} + d``); ``offset``: ``d`` (m,), which shifts the action
    bounds as in :meth:`RecedingHorizonController.solve`.  The unconstrained minimiser
    of a convex QP that satisfies every bound strictly is the QP's solution with every
    multiplier zero, so daqp would return it too, to round-off (its own factorisation of
    ``H``; ``tests/test_rhc_fast_paths.py``).  While balancing, ≈ 97 % of ticks have no
    active bound.  One compiled call; None without numba."""
    if _interior_kernel is None:  # pragma: no cover - numba missing
        return None
    U = np.empty(qp.H.shape[0])
    inside = _interior_kernel(
        chol, qp.L_x, qp.L_u, qp.f_0, x0, u_prev, qp.u_lo, qp.u_hi, offset, qp.G_s, qp.Phi_s, qp.lo_0, qp.hi_0, U
    )
    return U if inside else None


def _interior_plan_loops(
    L: Any,
    qp_L_x: Any,
    qp_L_u: Any,
    qp_f_0: Any,
    x0: Any,
    u_prev_v: Any,
    u_lo: Any,
    u_hi: Any,
    offset: Any,
    G_s: Any,
    Phi_s: Any,
    lo_0: Any,
    hi_0: Any,
    Phi: Any,
    G: Any,
    d: Any,
    bound: Any,
    u_prev: Any,
    Q: Any,
    R: Any,
    xt: Any,
    w: Any,
    wq: Any,
    srw: float,
    arw: float,
    U_qp: Any,
    X: Any,
    U: Any,
) -> Any:
    """:func:`_interior_loops` and, when its minimiser is inside the bounds,
    :func:`_plan_loops` on it -- the two kernels of :func:`interior_solution` and
    :func:`fixed_plan` in one compiled call.  Returns ``(inside, J)`` (J = 0 when not
    inside: the caller then runs daqp)."""
    inside = _interior_kernel(L, qp_L_x, qp_L_u, qp_f_0, x0, u_prev_v, u_lo, u_hi, offset, G_s, Phi_s, lo_0, hi_0, U_qp)
    if not inside:
        return False, 0.0
    J = _plan_kernel(U_qp, x0, Phi, G, d, offset, bound, u_prev, Q, R, xt, w, wq, srw, arw, X, U)
    return True, J


_interior_plan_kernel: Any = _compiled.njit(_interior_plan_loops) if _numba is not None else None


def interior_plan(
    qp: CondensedQP,
    chol: FloatArray,
    x0: FloatArray,
    offset: FloatArray,
    u_prev: FloatArray,
    cost: CostSpec,
    w: FloatArray,
    wq: FloatArray,
) -> tuple[FloatArray, FloatArray, float] | None:
    """``fixed_plan(qp, interior_solution(qp, chol, x0, u_prev + offset, offset), ...)``
    in one compiled call: the plan ``(U, X, J)`` of the QP's unconstrained minimiser
    when no bound is active (the same kernels, so the same values), else None (also
    without numba)."""
    if _interior_plan_kernel is None:  # pragma: no cover - numba missing
        return None
    m = offset.shape[0]
    n_u = qp.H.shape[0]
    U_qp = np.empty(n_u)
    X = np.empty((n_u // m + 1, x0.shape[0]))
    U = np.empty((n_u // m, m))
    p = qp.prediction
    inside, J = _interior_plan_kernel(
        chol,
        qp.L_x,
        qp.L_u,
        qp.f_0,
        x0,
        u_prev + offset,
        qp.u_lo,
        qp.u_hi,
        offset,
        qp.G_s,
        qp.Phi_s,
        qp.lo_0,
        qp.hi_0,
        p.Phi,
        p.G,
        p.d,
        cost.action_bound,
        u_prev,
        cost.Q,
        cost.R,
        cost.x_target,
        w,
        wq,
        float(cost.state_rate_weight),
        float(cost.action_rate_weight),
        U_qp,
        X,
        U,
    )
    return (U, X, float(J)) if inside else None
