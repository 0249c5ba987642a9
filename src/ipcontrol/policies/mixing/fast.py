"""The fast path of the thesis's weighted least squares (§4.3.3): the same optimum
as the stacked QR, with the heavily weighted rows eliminated analytically.

The problem (``solve_qr``) is

    min  w_d² |A_eq x - b_eq|²  +  Σ w_i² |J_i x - U_i|²  +  ρ² |x|²,   x = [q̈, λ, τ].

Two eliminations make it small:

1. **τ.**  S is a selection of the actuated dofs, so each actuated dynamics row is
   ``T y - t0 - τ = 0`` with y = [q̈, λ] (T = [M_a, -Jc_aᵀ]).  When no sub-policy acts
   on τ, minimizing over τ is exact: ``τ = κ (T y - t0)``, κ = w_d²/(w_d² + ρ²), and those
   rows plus τ's regularization leave ``ρ_e² |T y - t0|²`` (ρ_e² = w_d² ρ²/(w_d² + ρ²)).
   When a sub-policy acts on τ (torque-mode posture) τ = T y - t0 is substituted --
   the limit of an infinite weight on the actuated rows; it differs from the weighted
   optimum by O(w_i²/w_d²) (1e-8 relative at the defaults).
2. **The remaining heavily weighted rows** (unactuated dynamics and contact
   constraints, C y = d, 20 rows on the seesaw) are kept *exactly*, with their finite
   weight, through the regularized KKT system

       [ H   Cᵀ        ] [y]   [g]
       [ C   -I / w_d² ] [μ] = [d],     μ = w_d² (C y - d),

   with H = Σ w_i² J_iᵀJ_i + ρ² I + ρ_e² TᵀT (positive definite), solved by one
   LU factorization with partial pivoting (LAPACK ``dgesv``).

So the one factorization is 74 × 74 (seesaw; 70 × 70 on stand) instead of the
181 × 88 QR, and the stiff rows never enter a normal matrix (whose condition would
be ≈ (w_d/ρ)²).  (A Cholesky of H plus a Cholesky of the Schur complement
``C H⁻¹ Cᵀ + I/w_d²`` is 30 % slower, as several small LAPACK calls, and only ≈ 2e-7
accurate, H's condition being ≈ 1e9-1e10; the symmetric indefinite ``dsysv`` is as
accurate as ``dgesv`` and 25 % slower.)  :func:`solve_kkt` is
checked against the stacked QR and an SVD least-squares reference on seeded states
(``tests/test_mixing_solve.py``).

Per tick the arithmetic runs in one compiled call when numba is installed
(:func:`ipcontrol.policies.mixing._kernels.kkt_solve`, :data:`USE_COMPILED`; else the
NumPy version below, with preallocated buffers), and the τ rows come with the problem
(:attr:`MixingProblem.torque_rows`, the controller checks S once) instead of being
re-detected (``tests/test_mixing_lean.py`` compares the two versions).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.errors import SimulationError
from ipcontrol.policies.mixing import _kernels
from ipcontrol.policies.mixing.problem import ActionRows, Layout, MixingProblem

FloatArray = NDArray[np.float64]

_dgesv = scipy.linalg.lapack.dgesv

USE_COMPILED: bool = _kernels.AVAILABLE
"""Run :func:`solve_kkt`'s arithmetic in the compiled kernel
(:func:`ipcontrol.policies.mixing._kernels.kkt_solve`) when numba is installed; False:
its NumPy version (the same operations; tests compare the two)."""


class _Structure:
    """Which equality rows carry -τ (one per torque) and which do not, for one
    layout; re-derived when a problem's τ columns do not match."""

    def __init__(self, layout: Layout, rows: NDArray[np.intp], n_eq: int) -> None:
        self.layout = layout
        self.rows = rows
        self.keep = np.setdiff1d(np.arange(n_eq), rows)
        self.n_eq = n_eq
        self.tcols = np.arange(layout.nu)

    def matches(self, A: FloatArray) -> bool:
        if A.shape[0] != self.n_eq:
            return False
        T = A[:, self.layout.nv + self.layout.nc :]
        return bool((T[self.rows, self.tcols] == -1.0).all() and np.count_nonzero(T) == len(self.rows))


_cache: dict[Layout, _Structure] = {}


def torque_rows(problem: MixingProblem) -> NDArray[np.intp] | None:
    """Indices of the equality rows ``... - τ_j = b`` (one per torque, in torque order)
    when S is a selection of actuated dofs, else None (cached per layout)."""
    L = problem.layout
    A, _ = problem.equality
    s = _cache.get(L)
    given = problem.torque_rows
    if given is not None:
        # the builder's own structure (it checked once that S is a selection)
        if s is None or s.n_eq != A.shape[0] or (s.rows is not given and not np.array_equal(s.rows, given)):
            _cache[L] = _Structure(L, given, A.shape[0])
        return given
    if s is not None and s.matches(A):
        return s.rows
    T = A[:, L.tau]
    nz = T != 0.0
    if not (np.all(nz.sum(axis=0) == 1) and np.all(nz.sum(axis=1) <= 1)):
        return None
    rows = np.argmax(nz, axis=0)
    if not np.all(T[rows, np.arange(T.shape[1])] == -1.0):
        return None
    _cache[L] = _Structure(L, rows, A.shape[0])
    return rows


class Reduced(NamedTuple):
    """The problem over y = [q̈, λ] after τ is eliminated (``τ = κ (T y - t0)``).

    Attributes:
        T, t0: the actuated dynamics rows' map from y to τ.
        C, d: the other equality rows (unactuated dynamics, contact constraints).
        B, u: the weighted sub-policy rows over y (``w (J_y + J_τ T)``, ``w (U + J_τ t0)``).
        kappa: τ = κ (T y - t0).
        rho_e2: weight² of ``|T y - t0|²`` in the cost (τ's regularization).
    """

    T: FloatArray
    t0: FloatArray
    C: FloatArray
    d: FloatArray
    B: FloatArray
    u: FloatArray
    kappa: float
    rho_e2: float


def reduce_torques(problem: MixingProblem, dynamics_weight: float | None) -> Reduced | None:
    """Eliminate τ (see the module docstring); ``dynamics_weight`` None: the actuated
    rows are exact equalities (QP mode: τ = T y - t0 exactly).  None when the
    equality rows lack the τ-selection structure."""
    rows = torque_rows(problem)
    if rows is None:
        return None
    L = problem.layout
    keep = _cache[L].keep
    nr = L.nv + L.nc
    A, b = problem.equality
    T = A[rows, :nr]
    t0 = b[rows]
    rho = problem.regularization
    active = [p for p in problem.policies if p.weight > 0]
    if active:
        Bf = np.concatenate([p.weight * p.jacobian for p in active])
        uf = np.concatenate([p.weight * p.desired for p in active])
    else:
        Bf, uf = np.zeros((0, L.n)), np.zeros(0)
    Jt = Bf[:, nr:]
    torque_policy = bool(Jt.any())
    if torque_policy:
        B = Bf[:, :nr] + Jt @ T
        u = uf + Jt @ t0
    else:
        B, u = Bf[:, :nr], uf
    if dynamics_weight is None or torque_policy:
        kappa, rho_e2 = 1.0, rho * rho
    else:
        wd2 = dynamics_weight * dynamics_weight
        kappa = wd2 / (wd2 + rho * rho)
        rho_e2 = wd2 * rho * rho / (wd2 + rho * rho)
    return Reduced(T, t0, A[keep, :nr], b[keep], B, u, kappa, rho_e2)


def normal_matrix(r: Reduced, rho: float, out: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """(H, g): H = BᵀB + ρ_e² TᵀT + ρ² I and g = Bᵀu + ρ_e² Tᵀ t0, the cost
    ``|B y - u|² + ρ_e² |T y - t0|² + ρ² |y|²`` being ``yᵀHy - 2 gᵀy + const``.
    ``out``: an (nr × nr) view to write H into."""
    nr = r.T.shape[1]
    Z = np.concatenate([r.B, math.sqrt(r.rho_e2) * r.T])
    H = np.matmul(Z.T, Z, out=out)
    H.flat[:: nr + 1] += rho * rho  # type: ignore[misc]
    g = r.B.T @ r.u + r.rho_e2 * (r.T.T @ r.t0)
    return H, g


class _Workspace:
    """Buffers of :func:`solve_kkt` for one problem shape (refilled every solve)."""

    def __init__(self, nr: int, k: int, nu: int, m: int) -> None:
        self.Z = np.empty((k + nu, nr))  # [w_i J_i,y ; ρ_e T]
        self.z = np.empty(k + nu)  # [w_i U_i ; ρ_e t0]
        n = nr + m
        self.K = K = np.zeros((n, n))  # [H Cᵀ; C -I/w_d²]
        self.rhs = np.empty(n)
        self.T = np.empty((nu, nr))
        step = (n + 1) * K.itemsize
        # strided views of K's diagonal (H's part, the multipliers' part) and C's block
        self.h_diag = np.lib.stride_tricks.as_strided(K, shape=(nr,), strides=(step,))
        self.m_diag = np.lib.stride_tricks.as_strided(K[nr:, nr:], shape=(m,), strides=(step,))
        self.H = K[:nr, :nr]
        self.C = K[nr:, :nr]
        self.Ct = K[:nr, nr:]
        self.M0 = K[nr:, nr:]


_workspaces: dict[tuple[int, int, int, int], _Workspace] = {}


def solve_kkt(problem: MixingProblem, dynamics_weight: float = 1e4) -> FloatArray | None:
    """x minimizing the weighted least squares of ``solve_qr`` (see the module
    docstring), or None when the equality rows do not have the τ-selection structure
    (the caller then uses the stacked QR)."""
    out = solve_kkt_residual(problem, dynamics_weight)
    return None if out is None else out[0]


def solve_kkt_residual(problem: MixingProblem, dynamics_weight: float = 1e4) -> tuple[FloatArray, float | None] | None:
    """:func:`solve_kkt`'s x and, from the compiled kernel, the dynamics residual
    ``max |A x - b|`` (None: not computed).

    The weighted rows over y and ``ρ_e T`` are written into one preallocated buffer
    Z, so H = ZᵀZ + ρ² I and g = Zᵀz are one product each, and the KKT matrix is
    refilled in place (no per-tick concatenation)."""
    rows = torque_rows(problem)
    if rows is None:
        return None
    L = problem.layout
    nr = L.nv + L.nc
    active = [p for p in problem.policies if p.weight > 0]
    for p in active:
        if p.acts_on_torque or (p.acts_on_torque is None and p.jacobian[:, nr:].any()):
            x = _solve_kkt_reduced(problem, dynamics_weight)  # a sub-policy acts on τ
            return None if x is None else (x, None)
    rho = problem.regularization
    wd2 = dynamics_weight * dynamics_weight
    kappa = wd2 / (wd2 + rho * rho)
    rho_e = math.sqrt(wd2 * rho * rho / (wd2 + rho * rho))
    return _kkt(problem, rows, active, rho_e, kappa, wd2)


def solve_equality_constrained(problem: MixingProblem) -> tuple[FloatArray, float | None] | None:
    """x of the QP mode's cost with the dynamics and constraint rows as *exact*
    equalities and no inequality -- ``min |B y - u|² + ρ² |T y - t0|² + ρ² |y|²``
    s.t. ``C y = d``, τ = T y - t0 (the QP over [q̈, λ] of ``QPSolver``, its
    inequalities dropped) -- and the dynamics residual (None: not computed).

    The same regularized KKT system as :func:`solve_kkt_residual` in the limit
    w_d → ∞: the multipliers' block ``-I/w_d²`` is 0 (LU with partial pivoting
    handles the saddle point), κ = 1, ρ_e = ρ.  None when the equality rows lack the
    τ-selection structure or a sub-policy acts on τ (the caller then runs DAQP)."""
    rows = torque_rows(problem)
    if rows is None:
        return None
    nr = problem.layout.nv + problem.layout.nc
    active = [p for p in problem.policies if p.weight > 0]
    for p in active:
        if p.acts_on_torque or (p.acts_on_torque is None and p.jacobian[:, nr:].any()):
            return None
    return _kkt(problem, rows, active, problem.regularization, 1.0, math.inf)


def _kkt(
    problem: MixingProblem,
    rows: NDArray[np.intp],
    active: list[ActionRows],
    rho_e: float,
    kappa: float,
    wd2: float,
) -> tuple[FloatArray, float | None]:
    """The regularized KKT solve (no sub-policy acting on τ); wd2 = ∞: exact equalities."""
    L = problem.layout
    nr = L.nv + L.nc
    keep = _cache[L].keep
    A, b = problem.equality
    rho = problem.regularization
    if USE_COMPILED and active:
        Js = tuple(np.ascontiguousarray(p.jacobian, dtype=float) for p in active)
        Us = tuple(np.ascontiguousarray(p.desired, dtype=float) for p in active)
        w = np.array([p.weight for p in active])
        try:
            x, res = _kernels.kkt_solve(Js, Us, w, A, b, rows, keep, rho, rho_e, kappa, wd2)
            return x, float(res)
        except np.linalg.LinAlgError as exc:
            raise SimulationError(f"the mixing KKT system is singular ({exc})") from exc
    k = sum(len(p.desired) for p in active)
    m = len(keep)
    key = (nr, k, L.nu, m)
    ws = _workspaces.get(key)
    if ws is None:
        ws = _workspaces[key] = _Workspace(nr, k, L.nu, m)
    Z, z, K, rhs = ws.Z, ws.z, ws.K, ws.rhs
    r = 0
    for p in active:
        kk = len(p.desired)
        np.multiply(p.jacobian[:, :nr], p.weight, out=Z[r : r + kk])
        np.multiply(p.desired, p.weight, out=z[r : r + kk])
        r += kk
    Ay = A[:, :nr]
    T = np.take(Ay, rows, axis=0, out=ws.T)
    t0 = b[rows]
    np.multiply(T, rho_e, out=Z[r:])
    np.multiply(t0, rho_e, out=z[r:])
    np.matmul(Z.T, Z, out=ws.H)
    ws.h_diag += rho * rho
    C = np.take(Ay, keep, axis=0, out=ws.C)
    ws.Ct[...] = C.T
    ws.M0[...] = 0.0  # (dgesv overwrites K with its LU factors)
    ws.m_diag[...] = -1.0 / wd2
    np.matmul(Z.T, z, out=rhs[:nr])
    rhs[nr:] = b[keep]
    # LU with partial pivoting; K is symmetric, so K.T is the Fortran-ordered K
    _lu, _piv, sol, info = _dgesv(K.T, rhs, overwrite_a=1, overwrite_b=1)
    if info != 0:
        raise SimulationError(f"the mixing KKT system is singular (LAPACK dgesv info={info})")
    x = np.empty(L.n)
    y = x[:nr]
    y[:] = sol[:nr]
    np.matmul(T, y, out=x[nr:])
    x[nr:] -= t0
    x[nr:] *= kappa
    return x, None


def _solve_kkt_reduced(problem: MixingProblem, dynamics_weight: float) -> FloatArray | None:
    """:func:`solve_kkt` through :func:`reduce_torques` (also when a sub-policy acts on τ)."""
    r = reduce_torques(problem, dynamics_weight)
    if r is None:
        return None
    L = problem.layout
    nr = L.nv + L.nc
    m = len(r.d)
    # the regularized KKT matrix [H Cᵀ; C -I/w_d²] (symmetric), H written in place
    K = np.empty((nr + m, nr + m))
    _, g = normal_matrix(r, problem.regularization, out=K[:nr, :nr])
    K[:nr, nr:] = r.C.T
    K[nr:, :nr] = r.C
    K[nr:, nr:] = 0.0
    K.flat[nr * (nr + m + 1) :: nr + m + 1] = -1.0 / (dynamics_weight * dynamics_weight)
    rhs = np.concatenate([g, r.d])
    # LU with partial pivoting (OpenBLAS's blocked dgetrf is faster here than the
    # symmetric indefinite dsysv); K is symmetric, so K.T is the Fortran-ordered K
    _lu, _piv, sol, info = _dgesv(K.T, rhs, overwrite_a=1, overwrite_b=1)
    if info != 0:
        raise SimulationError(f"the mixing KKT system is singular (LAPACK dgesv info={info})")
    y = sol[:nr]
    x = np.empty(L.n)
    x[:nr] = y
    x[nr:] = r.kappa * (r.T @ y - r.t0)
    return x
