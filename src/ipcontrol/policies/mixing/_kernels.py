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

_numba: Any
try:  # pragma: no cover - exercised when numba is installed
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

AVAILABLE: bool = _numba is not None
"""Whether numba is installed (the compiled kernel is used by default then)."""


def _njit(fn: Any) -> Any:
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, error_model="numpy")(fn)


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
