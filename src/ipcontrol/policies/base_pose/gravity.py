"""Gravity compensation with redundancy resolved by minimum acceleration variance
(thesis §4.8), the minimum-norm comparison, and the learned at-rest torque-error
correction (§5.4.2, §7).

The torques ``τ_g`` cancel the bias forces ``c`` (gravity and velocity products; the
passive joint damping is left to act) at the actuated joints: the actuated joints'
accelerations are zero while the unactuated coordinates (floating base, board,
roller) keep whatever acceleration the constraints give them.  With MuJoCo's sign
convention (``M q̈ + c = S τ + f_passive + Jcᵀ λ``, ``Jc q̈ = -J̇c v``) and
``q̈ = [q̈_u; 0]`` the unknowns ``x = (τ, λ, q̈_u)`` satisfy the linear equalities::

    S τ + Jcᵀ λ − M[:, u] q̈_u = c          (all nv rows)
    Jc[:, u] q̈_u            = −J̇c v        (nc rows)

With both feet on their supports the solution is not unique: internal forces between
the feet (a 6-D family on ``stand``) change ``τ`` without changing any acceleration.
The redundancy is resolved by the quadratic cost ``τᵀ W τ``:

``min_norm``      ``W = I`` (least torque);
``min_variance``  ``W = diag(A_nᵀ A_n)`` with ``A`` the constrained forward dynamics
                  (joint accelerations per unit torque, :func:`constrained_forward_dynamics`):
                  if each actuator's torque has an independent scale error of variance
                  σ², the joint-acceleration error has expected squared norm
                  ``σ² Σ_n |A_n|² τ_n² = σ² τᵀ W τ`` (§4.8).

:func:`solve_gravity_qp` solves the equality-constrained QP in the general form above
(any ``S``: the thesis's Fig. 4.8 chain has more actuators than coordinates);
:class:`GravityCompensator` solves the same problem per control tick in a reduced form
(``S`` square on the actuated rows, so ``τ`` is eliminated: a 24-variable KKT solve
on the bongo-board instead of 58), and tests check both give the same torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from ipcontrol.dynamics import DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue, SimulationError
from ipcontrol.faults import log as _fault_log
from ipcontrol.models.modes import constrained_forward_dynamics
from ipcontrol.policies.base_pose import _kernels
from ipcontrol.policies.base_pose.output_qp import cop_wrench_rows, sole_wrench_selector

FloatArray = NDArray[np.float64]

GRAVITY_METHODS: tuple[str, ...] = ("min_variance", "min_norm", "none")
"""Redundancy resolutions of :class:`GravityCompensator` (``none``: no compensation)."""

_REG = 1e-10
"""Relative Tikhonov regularisation of the reference KKT solves (primal on λ and q̈_u,
dual on redundant equality rows).  Its effect on the torques, measured against an
exact (SVD null-space, unregularised) solution: up to 3e-5 N·m on ``stand`` and
1.7e-4 N·m on the locked bongo-board (tests/test_base_fast.py); the per-tick path
(:meth:`GravityCompensator.solve_lean`) needs no regularisation and agrees with the
exact solution to < 1e-8 N·m."""


@dataclass(frozen=True)
class GravityQPSolution:
    """A solution of the gravity-compensation QP.

    Attributes:
        tau: actuator torques (nu,) [N·m].
        lam: constraint forces (nc,) [N, N·m].
        qacc_unactuated: accelerations of the unactuated coordinates (n_u,).
        residual: largest violation of the equality rows [N, N·m, m/s²].
        cost: ``τᵀ W τ``.
    """

    tau: FloatArray
    lam: FloatArray
    qacc_unactuated: FloatArray
    residual: float
    cost: float


def variance_weights(forward: FloatArray) -> FloatArray:
    """``diag(A_nᵀ A_n)``: squared norm of each column of the forward-dynamics matrix
    ``A`` (rows: accelerations, columns: actuators) — the §4.8 cost weights."""
    A = np.asarray(forward, dtype=float)
    return np.einsum("ij,ij->j", A, A)  # type: ignore[no-any-return]


def acceleration_variance(forward: FloatArray, tau: FloatArray, sigma: float = 1.0) -> float:
    """Expected squared norm of the acceleration error ``A (ε ∘ τ)`` for independent
    per-actuator scale errors ``ε ~ (0, σ²)``: ``σ² τᵀ diag(AᵀA) τ``."""
    tau = np.asarray(tau, dtype=float)
    return float(sigma**2 * variance_weights(forward) @ (tau * tau))


def solve_gravity_qp(
    mass_matrix: FloatArray,
    bias: FloatArray,
    actuation: FloatArray,
    weights: FloatArray,
    jc: FloatArray | None = None,
    jdot_v: FloatArray | None = None,
    unactuated: NDArray[np.int_] | None = None,
) -> GravityQPSolution:
    """The general gravity-compensation QP: ``min τᵀ diag(weights) τ`` subject to
    ``S τ + Jcᵀ λ − M[:, u] q̈_u = c`` and ``Jc[:, u] q̈_u = −J̇c v``.

    Solved through its KKT system (dense, all unknowns); the reference for
    :class:`GravityCompensator`.  With no constraints and no unactuated coordinates
    it is the plain ``min τᵀWτ s.t. S τ = c`` of the Fig. 4.8 example.

    Args:
        mass_matrix: M (nv x nv).
        bias: c (nv,) [N, N·m] (the forces to cancel).
        actuation: S (nv x nu).
        weights: diagonal of W (nu,), positive.
        jc, jdot_v: constraint Jacobian (nc x nv) and ``J̇c·v`` (nc,); default none.
        unactuated: indices of the unactuated coordinates; default none.
    """
    M = np.asarray(mass_matrix, dtype=float)
    c = np.asarray(bias, dtype=float)
    S = np.asarray(actuation, dtype=float)
    w = np.asarray(weights, dtype=float)
    nv, nu = S.shape
    if w.shape != (nu,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InvalidValue(f"weights must be {nu} positive finite numbers, got {w!r}")
    J = np.zeros((0, nv)) if jc is None else np.asarray(jc, dtype=float)
    a = np.zeros(J.shape[0]) if jdot_v is None else np.asarray(jdot_v, dtype=float)
    u = np.zeros(0, dtype=int) if unactuated is None else np.asarray(unactuated, dtype=int)
    nc, nun = J.shape[0], u.shape[0]
    n = nu + nc + nun
    C = np.zeros((nv + nc, n))
    C[:nv, :nu] = S
    C[:nv, nu : nu + nc] = J.T
    C[:nv, nu + nc :] = -M[:, u]
    C[nv:, nu + nc :] = J[:, u]
    d = np.concatenate([c, -a])
    scale = max(1.0, float(np.max(w)))
    H = np.zeros((n, n))
    H[np.arange(nu), np.arange(nu)] = 2.0 * w
    H[np.arange(nu, n), np.arange(nu, n)] = 2.0 * _REG * scale
    m = C.shape[0]
    K = np.block([[H, C.T], [C, -_REG * scale * np.eye(m)]])
    sol = np.linalg.solve(K, np.concatenate([np.zeros(n), d]))
    x = sol[:n]
    tau = x[:nu]
    return GravityQPSolution(
        tau=tau,
        lam=x[nu : nu + nc],
        qacc_unactuated=x[nu + nc :],
        residual=float(np.max(np.abs(C @ x - d))) if m else 0.0,
        cost=float(w @ (tau * tau)),
    )


def _as_slice(idx: NDArray[np.int_]) -> slice | NDArray[np.int_]:
    """``idx`` as a slice when it is a contiguous increasing range (cheaper indexing)."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + int(idx.size))
    return idx


class GravityCompensator:
    """Per-tick gravity compensation ``G(x)`` of the base policy (§4.8).

    The cost weights are fixed at construction from the constrained forward dynamics
    at a reference state (the thesis computed its gains at a reference pose; near it
    ``A`` changes little), so a tick costs one small KKT solve: with ``S`` square on
    the actuated rows, ``τ = S_a⁻¹ (c_a + M[a, u] q̈_u − Jc_aᵀ λ)`` and only
    ``y = (λ, q̈_u)`` remain, under the unactuated dynamics rows and the constraints
    (solved through its KKT system, or with daqp when ``support`` rows are given).

    Args:
        reference: the state whose forward dynamics define W (``min_variance``).
        unactuated: indices of the unactuated coordinates.
        method: one of :data:`GRAVITY_METHODS`.
        variance_rows: ``"joints"`` (the thesis: joint accelerations, ``A = F``) or
            ``"all"`` (every coordinate's acceleration, base and props included).
        correction: optional learned at-rest torque-error model (§5.4.2), added to
            the torques.
        support: ``((hx, hy), margin_m, min_normal_force_n)``: add the inequality rows
            that keep each foot's centre of pressure inside its sole (half sizes hx, hy
            shrunk by the margin) [m] and its normal force above the minimum [N].  The
            rows are linear in λ, which is a variable of the QP.  The variance cost is
            almost flat along the feet's internal roll moment (at the bongo-board
            stance the unconstrained minimiser puts both CoPs 3.8 cm off centre, 1.2 cm from the
            sole edge, for a cost lower by < 1e-6 relative), so these rows cost nothing
            in variance and keep the rest CoP central.  Solved with daqp (equality
            rows as ``sense=5``); if it fails, the equality-only KKT solution is used
            and :attr:`support_failures` counts it.

    Raises:
        InvalidChoice: unknown ``method`` or ``variance_rows``.
        InvalidValue: ``S`` is not square and invertible on the actuated rows.
    """

    def __init__(
        self,
        reference: DynamicsState,
        unactuated: NDArray[np.int_],
        method: str = "min_variance",
        variance_rows: str = "joints",
        correction: TorqueErrorModel | None = None,
        support: tuple[tuple[float, float], float, float] | None = None,
    ) -> None:
        if method not in GRAVITY_METHODS:
            raise InvalidChoice("gravity compensation method", method, GRAVITY_METHODS)
        if variance_rows not in ("joints", "all"):
            raise InvalidChoice("variance_rows", variance_rows, ("joints", "all"))
        self.method = method
        self.correction = correction
        self.support = support
        self.support_failures = 0
        S = np.asarray(reference.actuation)
        nv, nu = S.shape
        self.unactuated = np.asarray(unactuated, dtype=int)
        self.actuated = np.setdiff1d(np.arange(nv), self.unactuated)
        Sa = S[self.actuated]
        if Sa.shape != (nu, nu) or np.linalg.matrix_rank(Sa) < nu or np.any(S[self.unactuated] != 0):
            raise InvalidValue(
                "GravityCompensator needs one actuator per actuated coordinate and none on the unactuated ones; "
                "use solve_gravity_qp for other actuation maps"
            )
        self._Sa_inv = np.linalg.inv(Sa)
        self._Sa_identity = bool(np.array_equal(Sa, np.eye(nu)))
        self.weights = self._weights(reference, method, variance_rows)
        self._lean_setup(reference)

    @staticmethod
    def _weights(reference: DynamicsState, method: str, rows: str) -> FloatArray:
        nu = reference.nu
        if method != "min_variance":
            return np.ones(nu)
        if rows == "joints":
            A = constrained_forward_dynamics(reference)
        else:
            A = np.column_stack([reference.forward(e).qacc - reference.forward(np.zeros(nu)).qacc for e in np.eye(nu)])
        w = variance_weights(A)
        w = np.maximum(w, 1e-12 * float(np.max(w)))
        return w / float(np.mean(w))  # the minimiser does not depend on the cost's scale

    def _support_failed(self) -> None:
        """Count a failed CoP-constrained QP (its caller uses the unconstrained
        solution); the first is logged (:mod:`ipcontrol.faults`)."""
        if self.support_failures == 0:
            _fault_log.warning(
                "gravity compensation: the CoP-constrained internal-wrench QP failed; the unconstrained "
                "solution is used (counted in support_failures, logged once)"
            )
        self.support_failures += 1

    def solve(self, state: DynamicsState) -> GravityQPSolution:
        """The QP's solution at ``state`` (reduced form; see the class docstring)."""
        a, u = self.actuated, self.unactuated
        M, c, J = state.mass_matrix, state.bias, state.jc
        nc, nun = J.shape[0], u.shape[0]
        ny = nc + nun
        Mu = M[u]
        # τ = τ0 + B y, y = (λ, q̈_u)
        tau0 = c[a]
        B = np.empty((a.shape[0], ny))
        B[:, :nc] = -J[:, a].T
        B[:, nc:] = Mu[:, a].T
        if not self._Sa_identity:
            tau0 = self._Sa_inv @ tau0
            B = self._Sa_inv @ B
        # equalities E y = e: the unactuated dynamics rows and the constraint rows.
        # A measured velocity violates Jc v = 0 slightly, which makes the constraint
        # rows inconsistent (12 rows, 6 unknowns on ``stand``): their right-hand side
        # is replaced by its least-squares-consistent part (projection on range Jc_u).
        m_eq = nun + nc
        E = np.zeros((m_eq, ny))
        Ju = J[:, u]
        E[:nun, :nc] = Ju.T
        E[:nun, nc:] = -Mu[:, u]
        E[nun:, nc:] = Ju
        JtJ = Ju.T @ Ju
        JtJ[np.diag_indices_from(JtJ)] += 1e-12 * max(1.0, float(np.trace(JtJ)))
        ac = Ju @ np.linalg.solve(JtJ, Ju.T @ -state.jdot_v)
        e = np.concatenate([c[u], ac])
        w = self.weights
        BW = B.T * w
        H = 2.0 * (BW @ B)
        H.flat[:: ny + 1] += 2.0 * _REG * max(1.0, float(H.diagonal().max()))
        g = 2.0 * (BW @ tau0)
        y = None
        if self.support is not None:
            y = self._solve_with_support(state, H, g, E, e, ny)
        if y is None:
            K = np.zeros((ny + m_eq, ny + m_eq))
            K[:ny, :ny] = H
            K[:ny, ny:] = E.T
            K[ny:, :ny] = E
            K[np.arange(ny, ny + m_eq), np.arange(ny, ny + m_eq)] = -_REG
            y = np.linalg.solve(K, np.concatenate([-g, e]))[:ny]
        tau = tau0 + B @ y
        resid = float(np.max(np.abs(E @ y - e)))
        return GravityQPSolution(
            tau=tau,
            lam=y[:nc],
            qacc_unactuated=y[nc:],
            residual=resid,
            cost=float(w @ (tau * tau)),
        )

    def _solve_with_support(
        self, state: DynamicsState, H: FloatArray, g: FloatArray, E: FloatArray, e: FloatArray, ny: int
    ) -> FloatArray | None:
        """The QP with the feet's CoP rows as inequalities (daqp); None if it fails."""
        import daqp

        assert self.support is not None
        (hx, hy), margin, fmin = self.support
        hx, hy = hx - margin, hy - margin
        rows = np.zeros((10, ny))
        bound = np.zeros(10)
        r = 0
        for side in ("left", "right"):
            sl = state.foot_rows[side]
            R = state.sole_mat[side]
            Lf = np.zeros((3, ny))
            Lm = np.zeros((3, ny))
            Lf[:, sl.start : sl.start + 3] = R.T
            Lm[:, sl.start + 3 : sl.start + 6] = R.T
            rows[r] = -Lm[1] - hx * Lf[2]
            rows[r + 1] = Lm[1] - hx * Lf[2]
            rows[r + 2] = Lm[0] - hy * Lf[2]
            rows[r + 3] = -Lm[0] - hy * Lf[2]
            rows[r + 4] = -Lf[2]
            bound[r + 4] = -fmin
            r += 5
        A = np.vstack([E, rows])
        bu = np.concatenate([e, bound])
        bl = np.concatenate([e, np.full(10, -1e30)])
        sense = np.zeros(A.shape[0], dtype=np.int32)
        sense[: E.shape[0]] = 5
        x, _f, flag, _info = daqp.solve(H, g, A, bu, bl, sense)
        if flag < 1 or not np.all(np.isfinite(x)):
            self._support_failed()
            return None
        return np.asarray(x, dtype=float)

    # ------------------------------------------------------------------ lean per-tick path
    def _lean_setup(self, reference: DynamicsState) -> None:
        """Constants of :meth:`solve_lean` (index sets, the rank of ``Jc_u``, CoP rows)."""
        a, u = self.actuated, self.unactuated
        self._a_sel = _as_slice(a)
        self._u_sel = _as_slice(u)
        Ju = reference.jc[:, u]
        nun = Ju.shape[1]
        if nun:
            diag = np.abs(np.diag(lapack.dgeqp3(np.array(Ju))[0]))
            self._rank = int(np.sum(diag > 1e-9 * max(float(diag[0]), 1e-300)))
        else:
            self._rank = 0
        self._w_col = self.weights[:, None]
        self._u_idx = np.ascontiguousarray(u, dtype=np.int64)
        self._ws: tuple[Any, ...] | None = None
        self._sense = np.zeros(10, dtype=np.int32)
        self._lower = np.full(10, -1e30)
        self._cop_rows, self._cop_bound = np.zeros((10, 6)), np.zeros(10)
        if self.support is not None:
            (hx, hy), margin, fmin = self.support
            self._cop_rows, self._cop_bound = cop_wrench_rows(hx - margin, hy - margin, fmin)

    def solve_lean(
        self, state: DynamicsState, wrench_selector: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """The same QP as :meth:`solve`, on a :class:`~ipcontrol.dynamics.DynamicsState`,
        by the null-space method; returns ``(τ, λ)`` (``τ`` without the learned correction).

        With ``q̈_a = 0`` the unactuated rows give ``q̈_u = M_uu⁻¹ (Jc_uᵀ λ − c_u)`` and the
        constraint rows ``Jc_u q̈_u = a_c``.  A rank-revealing QR of ``Jc_u`` (``Q = [Q₁ N]``,
        ``Q₁`` spanning its range) splits ``λ = Q₁ α + N z``: ``α`` (and with it ``q̈_u``) is
        fixed by the projected constraint rows ``(Ĵ M_uu⁻¹ Ĵᵀ) α = Q₁ᵀ a_c + Ĵ M_uu⁻¹ c_u``
        (``Ĵ = Q₁ᵀ Jc_u``; the projection is the least-squares-consistent part of ``a_c``,
        as in :meth:`solve`), and ``z`` -- the internal wrench between the supports, which
        moves nothing -- is the only freedom: ``τ = τ_p − Jc_aᵀ N z``.  The cost
        ``τᵀWτ`` is then a k-variable QP (k = 6 on ``stand``, 5 on the free bongo-board),
        with the CoP rows on ``λ`` as its inequalities (daqp) or solved in closed form
        without them.

        Args:
            state: the tick's state.
            wrench_selector: the (6 x nc) map from λ to the soles' ``(m_x, m_y, f_z)``
                (:func:`~ipcontrol.policies.base_pose.output_qp.sole_wrench_selector`);
                computed here when not given.

        Raises:
            SimulationError: ``M_uu`` or the projected constraint matrix is singular.
        """
        nu = self.weights.shape[0]
        if self.method == "none":
            return np.zeros(nu), np.zeros(state.nc)
        u = self._u_sel
        a = self._a_sel
        M, c, J = state.mass_matrix, state.bias, state.jc
        nc = J.shape[0]
        r = self._rank
        Ja = J[:, a]
        if self.unactuated.size:
            Ju = J[:, u]
            Mu = M[u]
            cu = c[u]
            qr, _piv, tq, _work, info = lapack.dgeqp3(Ju)
            Qf = np.zeros((nc, nc), order="F")
            Qf[:, : self.unactuated.size] = qr
            Q, _work, info2 = lapack.dorgqr(Qf, tq)
            Q1 = Q[:, :r]
            N = Q[:, r:]
            L, info3 = lapack.dpotrf(Mu[:, u], lower=1, clean=1)
            if info or info2 or info3:
                raise SimulationError(
                    f"gravity compensation: factorization failed at t={state.time:.6g} s "
                    f"(Jc_u QR info {info}/{info2}, M_uu Cholesky info {info3})"
                )
            X, _ = lapack.dtrtrs(L, Ju.T @ Q1, lower=1)
            y, _ = lapack.dtrtrs(L, cu, lower=1)
            _, alpha, info4 = lapack.dposv(X.T @ X, X.T @ y - state.jdot_v @ Q1, lower=1)
            if info4:
                raise SimulationError(
                    f"gravity compensation: the projected constraint matrix is singular at t={state.time:.6g} s"
                )
            qdd_u, _ = lapack.dtrtrs(L, X @ alpha - y, lower=1, trans=1)
            lam_p = Q1 @ alpha
            tau_p = c[a] + qdd_u @ Mu[:, a] - lam_p @ Ja
        else:  # no unactuated coordinates: λ is all internal
            N = np.eye(nc)
            lam_p = np.zeros(nc)
            tau_p = c[a].copy()
        if N.shape[1] == 0:
            return tau_p, lam_p
        P = Ja.T @ N
        WP = P * self._w_col
        H = P.T @ WP
        g = WP.T @ tau_p  # min ½ zᵀHz − gᵀz  ⇔  min (τ_p − P z)ᵀ W (τ_p − P z)
        z = None
        if self.support is not None:
            Rsel = sole_wrench_selector(state) if wrench_selector is None else wrench_selector
            A = self._cop_rows @ (Rsel @ N)
            b = self._cop_bound - self._cop_rows @ (Rsel @ lam_p)
            x, _f, flag, _info = daqp.solve(H, -g, A, b, self._lower, self._sense)
            if flag >= 1 and math.isfinite(float(x @ x)):
                z = np.asarray(x, dtype=float)
            else:
                self._support_failed()
        if z is None:
            _, z, info5 = lapack.dposv(H, g, lower=1)
            if info5:
                raise SimulationError(f"gravity compensation: singular internal-wrench cost at t={state.time:.6g} s")
        return tau_p - P @ z, lam_p + N @ z

    def solve_lean_compiled(self, state: DynamicsState) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`solve_lean` with the reduction in one compiled kernel
        (:func:`~ipcontrol.policies.base_pose._kernels.gravity_prep`); returns
        ``(τ_p, P, z, selector)`` with ``τ = τ_p − P z`` (the arrays are workspace
        buffers, overwritten by the next call).  Needs numba and contiguous actuated dofs."""
        a = self.compiled_slice()
        ws = self.compiled_workspace(state)
        starts, H, g, A, b, tau_p, P, z, sel = ws
        free_ok, ok = _kernels.gravity_prep(
            state.mass_matrix,
            state.bias,
            state.jc,
            state.jdot_v,
            self._u_idx,
            a.start,
            a.stop - a.start,
            self._rank,
            self.weights,
            state.sole_frames,
            starts,
            self._cop_rows,
            self._cop_bound,
            H,
            g,
            A,
            b,
            tau_p,
            P,
            z,
            sel,
        )
        if not ok:
            raise self.factorization_error(state)
        if self.needs_support_qp(z, free_ok):
            z = self.support_qp(ws)
        return tau_p, P, z, sel

    def compiled_slice(self) -> slice:
        """The actuated dofs as a slice (the compiled kernels need them contiguous)."""
        a = self._a_sel
        if not isinstance(a, slice):
            raise InvalidValue("the compiled gravity kernel needs contiguous actuated dofs; use solve_lean")
        return a

    def compiled_workspace(self, state: DynamicsState) -> tuple[Any, ...]:
        """The compiled kernel's buffers for ``state``'s constraint count:
        ``(starts, H, g, A, b, τ_p, P, z, selector)`` (made once per count)."""
        ws = self._ws
        if ws is None or ws[0] != state.nc:
            a = self.compiled_slice()
            nc, k, na = state.nc, state.nc - self._rank, a.stop - a.start
            starts = np.array([state.foot_rows[side].start for side in ("left", "right")], dtype=np.int64)
            ws = self._ws = (
                nc,
                starts,
                np.empty((k, k)),
                np.empty(k),
                np.empty((10, k)),
                np.empty(10),
                np.empty(na),
                np.empty((na, k)),
                np.empty(k),
                np.empty((6, nc)),
            )
        return ws[1:]  # type: ignore[no-any-return]

    def needs_support_qp(self, z: FloatArray, free_ok: bool) -> bool:
        """Whether the kernel's unconstrained minimiser ``z`` violates the CoP rows, so
        that the internal-wrench QP must be solved (:meth:`support_qp`)."""
        return self.support is not None and bool(z.shape[0]) and not free_ok

    def support_qp(self, ws: tuple[Any, ...]) -> FloatArray:
        """The internal-wrench QP on the kernel's ``H, g, A, b`` (``ws``:
        :meth:`compiled_workspace`); its answer, or the kernel's ``z`` when daqp fails
        (counted in :attr:`support_failures`)."""
        _starts, H, g, A, b, _tau_p, _P, z, _sel = ws
        x, _f, flag, _info = daqp.solve(H, -g, A, b, self._lower, self._sense)
        if flag >= 1 and math.isfinite(float(x @ x)):
            return x  # type: ignore[no-any-return]
        self._support_failed()
        return z

    def factorization_error(self, state: DynamicsState) -> SimulationError:
        """The error of a failed factorization in the compiled kernel."""
        return SimulationError(
            f"gravity compensation: a factorization failed at t={state.time:.6g} s (M_uu, the projected "
            "constraint matrix or the internal-wrench cost is singular)"
        )

    def __call__(self, state: DynamicsState) -> FloatArray:
        """Gravity-compensation torques at ``state`` [N·m] (plus the learned correction)."""
        tau = np.zeros(state.nu) if self.method == "none" else self.solve(state).tau
        if self.correction is not None:
            tau = tau + self.correction.predict(state.qpos[self.correction.qpos_index])
        return tau


@dataclass(frozen=True)
class TorqueErrorModel:
    """A linear model of the at-rest joint-torque error of the rigid-body model (§5.4.2, §7):
    ``e(q) ≈ B [q − q_ref; 1]``, fitted offline by ridge regression to quasi-static
    samples of (measured torque − model gravity torque).

    Attributes:
        coefficients: B (nu x (n_features + 1)) [N·m/rad, N·m].
        q_ref: the feature origin (n_features,) [rad].
        qpos_index: which qpos entries are the features (the actuated joints).
        ridge: the regularisation used in the fit.
    """

    coefficients: FloatArray
    q_ref: FloatArray
    qpos_index: NDArray[np.int_]
    ridge: float

    @classmethod
    def fit(
        cls,
        joint_angles: FloatArray,
        torque_errors: FloatArray,
        q_ref: FloatArray,
        qpos_index: NDArray[np.int_],
        ridge: float = 1e-3,
    ) -> TorqueErrorModel:
        """Least squares with ridge ``ridge`` (on the slopes, not the offsets).

        Args:
            joint_angles: samples (N x n_features) [rad].
            torque_errors: measured minus modelled torque at rest (N x nu) [N·m].
            q_ref: feature origin (n_features,) [rad].
            qpos_index: qpos entries of the features.
            ridge: ≥ 0.
        """
        X = np.asarray(joint_angles, dtype=float) - np.asarray(q_ref, dtype=float)
        Y = np.asarray(torque_errors, dtype=float)
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
            raise InvalidValue(f"need matching sample arrays (N x n), got {X.shape} and {Y.shape}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))) or not np.isfinite(ridge) or ridge < 0:
            raise InvalidValue("samples must be finite and ridge a finite non-negative number")
        Phi = np.hstack([X, np.ones((X.shape[0], 1))])
        reg = ridge * np.eye(Phi.shape[1])
        reg[-1, -1] = 0.0
        coef = np.linalg.solve(Phi.T @ Phi + reg, Phi.T @ Y).T
        return cls(coef, np.array(q_ref, dtype=float), np.asarray(qpos_index, dtype=int), float(ridge))

    def predict(self, joint_angles: FloatArray) -> FloatArray:
        """Predicted torque error at ``joint_angles`` [N·m]."""
        x = np.asarray(joint_angles, dtype=float) - self.q_ref
        out: FloatArray = self.coefficients[:, :-1] @ x + self.coefficients[:, -1]
        return out
