"""A compiled kernel of the mixing solve's fast path (optional: numba).

:func:`kkt_solve` is :func:`~ipcontrol.policies.mixing.fast.solve_kkt`'s arithmetic
(no sub-policy acting on τ) in one compiled call instead of ≈ 25 small NumPy calls
(each ≈ 1 µs of Python overhead): the weighted rows over y = [q̈, λ] and ρ_e T
written into Z, H = ZᵀZ + ρ² I and g = Zᵀz by BLAS, the regularized KKT matrix
``[H Cᵀ; C -I/w_d²]`` filled in place and solved by LAPACK's LU (``dgesv``, through
numba's ``np.linalg.solve``), τ = κ (T y - t0).  Without numba :data:`AVAILABLE` is
False and ``solve_kkt`` runs its NumPy version.  Compiled code is cached next to
this file (``cache=True``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ipcontrol import _compiled

_numba: Any = _compiled._numba

AVAILABLE: bool = _numba is not None
"""Whether numba is installed (the compiled kernel is used by default then)."""


_njit = _compiled.njit


@_njit
def kkt_solve(
    Js: Any,
    Us: Any,
    ws: Any,
    A: Any,
    b: Any,
    rows: Any,
    keep: Any,
    rho: float,
    rho_e: float,
    kappa: float,
    wd2: float,
) -> Any:  # pragma: no cover - compiled
    """x = [y, τ] of the weighted least squares (see ``fast.solve_kkt``) and the
    dynamics residual ``max |A x - b|``.

    Args:
        Js, Us, ws: the active sub-policies' Jacobians (k_i x n), desired actions
            and weights (tuples / array).
        A, b: the equality rows (nv + nc) x n.
        rows: the actuated rows (one per torque); keep: the others.
        rho, rho_e, kappa, wd2: ρ, ρ_e, κ and w_d² of the module ``fast``."""
    nr = A.shape[0]
    n = A.shape[1]
    nu = rows.shape[0]
    m = keep.shape[0]
    k = 0
    for p in range(len(Js)):
        k += Js[p].shape[0]
    Z = np.empty((k + nu, nr))
    z = np.empty(k + nu)
    i = 0
    for p in range(len(Js)):
        J = Js[p]
        U = Us[p]
        w = ws[p]
        for a in range(J.shape[0]):
            for c in range(nr):
                Z[i, c] = w * J[a, c]
            z[i] = w * U[a]
            i += 1
    T = np.empty((nu, nr))
    t0 = np.empty(nu)
    for a in range(nu):
        ra = rows[a]
        for c in range(nr):
            v = A[ra, c]
            T[a, c] = v
            Z[i, c] = rho_e * v
        t0[a] = b[ra]
        z[i] = rho_e * b[ra]
        i += 1
    H = np.dot(Z.T, Z)
    g = np.dot(Z.T, z)
    N = nr + m
    K = np.zeros((N, N))
    rhs = np.empty(N)
    for a in range(nr):
        for c in range(nr):
            K[a, c] = H[a, c]
        K[a, a] += rho * rho
        rhs[a] = g[a]
    for a in range(m):
        ka = keep[a]
        for c in range(nr):
            v = A[ka, c]
            K[nr + a, c] = v
            K[c, nr + a] = v
        K[nr + a, nr + a] = -1.0 / wd2
        rhs[nr + a] = b[ka]
    sol = np.linalg.solve(K, rhs)
    x = np.empty(n)
    y = np.ascontiguousarray(sol[:nr])
    x[:nr] = y
    Ty = np.dot(T, y)
    for a in range(nu):
        x[nr + a] = kappa * (Ty[a] - t0[a])
    # the dynamics residual max |A x - b|
    r = np.dot(A, x)
    res = 0.0
    for a in range(nr):
        v = abs(r[a] - b[a])
        if v > res:
            res = v
    return x, res


@_njit
def posture_mirror_rows(
    q0: Any,
    dq: Any,
    m0: Any,
    mdq: Any,
    shift: float,
    has_shift: bool,
    alpha: float,
    board_init: float,
    follow: bool,
    kp: Any,
    kd: Any,
    jp: Any,
    jv: Any,
    rate: float,
) -> Any:  # pragma: no cover - compiled
    """The mirrored posture rows' desired action and reference slope, all joints
    (``posture.BodyPosture.rows``), element by element in the same operations and
    order as the NumPy expressions there (bit for bit; ``tests/test_mixing_qp_fast.py``):
    left = q0 + s dq, right = m0 + (2 - s) mdq (m0, mdq the mirror images of q0, dq),
    q_des = (1 - α) left + α right, slope = (right - left) / (-2 θ_init) (0 without
    ``follow``), u = -kp (q - q_des) - kd (q̇ - slope θ̇)."""
    n = q0.shape[0]
    u = np.empty(n)
    slope = np.empty(n)
    den = -2.0 * board_init
    a1 = 1 - alpha
    s2 = 2.0 - shift
    for i in range(n):
        if has_shift:
            left = q0[i] + shift * dq[i]
            right = m0[i] + s2 * mdq[i]
        else:
            left = q0[i]
            right = m0[i]
        qd = a1 * left + alpha * right
        s = (right - left) / den if follow else 0.0
        slope[i] = s
        u[i] = -kp[i] * (jp[i] - qd) - kd[i] * (jv[i] - s * rate)
    return u, slope


@_njit
def foot_rows(G0: Any, coef: Any, R: Any, r0: Any, c0: Any) -> Any:  # pragma: no cover - compiled
    """A copy of the template ``G0`` with each foot k's two 9 × 3 blocks (``R``: a
    tuple of the soles' 3 × 3 frames)
    (rows r0[k]..+9, λ columns c0[k]..+6) set to ``coef[0] @ R[k].T`` (force) and
    ``coef[1] @ R[k].T`` (moment) (``problem.FootInequalities``)."""
    G = G0.copy()
    for k in range(len(R)):
        Rk = R[k]
        for blk in range(2):
            for r in range(9):
                for c in range(3):
                    v = 0.0
                    for j in range(3):
                        v += coef[blk, r, j] * Rk[c, j]
                    G[r0[k] + r, c0[k] + 3 * blk + c] = v
    return G


@_njit
def max_violation(G: Any, x: Any, h: Any) -> float:  # pragma: no cover - compiled
    """``max(G x - h)`` (-inf without rows; NaN if x has a non-finite entry or a row
    is NaN); G x by BLAS (``dgemv``)."""
    for c in range(x.shape[0]):
        if not np.isfinite(x[c]):
            return np.nan
    out = -np.inf
    if G.shape[0] == 0:
        return out
    r = np.dot(G, x)
    for i in range(r.shape[0]):
        v = r[i] - h[i]
        if v != v:
            return v
        if v > out:
            out = v
    return out
