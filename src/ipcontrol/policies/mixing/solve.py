"""Solving the mixing problem: the thesis's weighted least squares by QR with the
dynamics rows heavily weighted (§4.3.3, §4.4.4), or an equality-constrained QP
with the CoP-inside-support inequalities (§4.3.2, "can be solved as a quadratic
programming problem")."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.errors import InvalidChoice, SimulationError
from ipcontrol.policies.mixing import _kernels
from ipcontrol.policies.mixing.fast import reduce_torques, solve_equality_constrained, solve_kkt_residual, torque_rows
from ipcontrol.policies.mixing.problem import ActionRows, MixingProblem

FloatArray = NDArray[np.float64]
_dgeqrf = scipy.linalg.lapack.dgeqrf

QR_METHODS: tuple[str, ...] = ("kkt", "householder")
"""How :func:`solve_qr` finds the weighted least-squares optimum: ``kkt`` (fast path,
default), ``householder`` (the thesis's stacked QR, the reference)."""

QP_METHODS: tuple[str, ...] = ("equality_first", "daqp")
"""How :class:`QPSolver` finds the QP optimum: ``equality_first`` (default: the
equality-constrained optimum, returned when it satisfies every inequality, else
DAQP), ``daqp`` (DAQP on every tick, the reference)."""

SOLVE_MODES: tuple[str, ...] = ("qr", "qp")
"""``qr``: weighted least squares, dynamics rows weighted by ``dynamics_weight``
(§4.3.3); ``qp``: dynamics as equalities, CoP/friction/torque limits as inequalities."""


class ActionErrors(Mapping[str, FloatArray]):
    """Each sub-policy's ``U_err = J x - U`` at a solution, by name; each is computed
    on first access and kept (the controller's trace reads three of them a tick)."""

    __slots__ = ("_done", "_policies", "_x")

    def __init__(self, policies: tuple[ActionRows, ...], x: FloatArray) -> None:
        self._policies = policies
        self._x = x
        self._done: dict[str, FloatArray] = {}

    def __getitem__(self, name: str) -> FloatArray:
        out = self._done.get(name)
        if out is None:
            for p in self._policies:
                if p.name == name:
                    out = self._done[name] = p.error(self._x)
                    break
            else:
                raise KeyError(name)
        return out

    def __iter__(self) -> Iterator[str]:
        return iter([p.name for p in self._policies])

    def __len__(self) -> int:
        return len(self._policies)


class MixingSolution(NamedTuple):
    """The solved x = [q̈, λ, τ] and how well it satisfies each part.

    Attributes:
        x: the solution vector.
        qacc, lam, tau: its blocks.
        mode: the solve mode.
        dynamics_residual: ``A_eq x - b_eq`` (max abs) [N, N·m, m/s²].
        action_errors: each sub-policy's ``U_err`` (:class:`ActionErrors`, computed on access).
        iterations: solver iterations (QP; 0 for QR).
    """

    x: FloatArray
    qacc: FloatArray
    lam: FloatArray
    tau: FloatArray
    mode: str
    dynamics_residual: float
    action_errors: Mapping[str, FloatArray]
    iterations: int


class NoSolutionFound(SimulationError):
    """The QP solver did not converge; carries the problem and the solver's status."""

    def __init__(self, problem: MixingProblem, status: str) -> None:
        self.problem = problem
        self.status = status
        super().__init__(f"policy-mixing QP not solved (solver status {status})")


def _stack(problem: MixingProblem, dynamics_weight: float) -> tuple[FloatArray, FloatArray]:
    A_eq, b_eq = problem.equality
    n = problem.layout.n
    blocks = [dynamics_weight * A_eq]
    rhs = [dynamics_weight * b_eq]
    for p in problem.policies:
        if p.weight > 0:
            blocks.append(p.weight * p.jacobian)
            rhs.append(p.weight * p.desired)
    blocks.append(problem.regularization * np.eye(n))
    rhs.append(np.zeros(n))
    return np.vstack(blocks), np.concatenate(rhs)


def _finish(
    problem: MixingProblem, x: FloatArray, mode: str, iterations: int, residual: float | None = None
) -> MixingSolution:
    L = problem.layout
    if residual is None:
        residual = float(np.max(np.abs(problem.dynamics_residual(x)))) if len(problem.equality[1]) else 0.0
    return MixingSolution(
        x=x,
        qacc=x[L.qacc],
        lam=x[L.lam],
        tau=x[L.tau],
        mode=mode,
        dynamics_residual=residual,
        action_errors=ActionErrors(problem.policies, x),
        iterations=iterations,
    )


def _torque_rows(problem: MixingProblem) -> NDArray[np.intp] | None:
    """Indices of the equality rows ``... - τ_j = b`` (one per torque, in torque order)
    when S is a selection of actuated dofs, else None."""
    return torque_rows(problem)


def solve_qr(
    problem: MixingProblem,
    dynamics_weight: float = 1e4,
    eliminate_torques: bool | None = None,
    method: str | None = None,
) -> MixingSolution:
    """Weighted least squares ``min Σ w² |J x - U|² + w_d² |A_eq x - b_eq|² + ρ² |x|²`` (§4.3.3).

    ``method`` (:data:`QR_METHODS`):

    * ``householder`` -- the thesis's way and the reference: a QR decomposition
      (LAPACK ``dgeqrf``) of all the stacked weighted rows, 87 unknowns on the seesaw.
      With ``eliminate_torques`` (S a selection of the actuated dofs, as here) the
      actuated dynamics rows are satisfied exactly by substituting
      ``τ = M_a q̈ - Jc_aᵀ λ - rhs_a`` into every other row (the limit of an infinite
      weight on those rows) and the QR runs over [q̈, λ] only (53 unknowns).
    * ``kkt`` (the default) -- the same optimum with τ eliminated and the remaining
      heavily weighted rows kept, with their finite weight, through a regularized KKT
      system over [q̈, λ] and 20 multipliers, one LU factorization
      (:mod:`~ipcontrol.policies.mixing.fast`); equal to the ``householder`` solution to
      ≈ 1e-8 relative (``tests/test_mixing_solve.py``).  Falls back to ``householder``
      when S is not a selection.

    Passing ``eliminate_torques`` (True or False) without a method selects
    ``householder``.

    Raises:
        InvalidChoice: an unknown method."""
    if method is None:
        method = "kkt" if eliminate_torques is None else "householder"
    if method not in QR_METHODS:
        raise InvalidChoice("QR solve method", method, QR_METHODS)
    if method == "kkt":
        out = solve_kkt_residual(problem, dynamics_weight)
        if out is not None:
            return _finish(problem, out[0], "qr", 0, out[1])
    rows = _torque_rows(problem) if eliminate_torques else None
    if rows is None:
        A, b = _stack(problem, dynamics_weight)
        x = _qr_lstsq(A, b)
        return _finish(problem, x, "qr", 0)
    L = problem.layout
    nr = L.nv + L.nc
    A_eq, b_eq = problem.equality
    keep = np.setdiff1d(np.arange(len(b_eq)), rows)
    Tm = A_eq[rows, :nr]  # τ = Tm x' - t0
    t0 = b_eq[rows]

    def reduce(J: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        Jt = J[:, L.tau]
        if not np.any(Jt):
            return J[:, :nr], U
        return J[:, :nr] + Jt @ Tm, U + Jt @ t0

    blocks = [dynamics_weight * A_eq[keep, :nr]]
    rhs = [dynamics_weight * b_eq[keep]]
    for p in problem.policies:
        if p.weight > 0:
            J, U = reduce(p.jacobian, p.desired)
            blocks.append(p.weight * J)
            rhs.append(p.weight * U)
    rho = problem.regularization
    blocks += [rho * np.eye(nr), rho * Tm]
    rhs += [np.zeros(nr), rho * t0]
    xr = _qr_lstsq(np.vstack(blocks), np.concatenate(rhs))
    x = np.concatenate([xr, Tm @ xr - t0])
    return _finish(problem, x, "qr", 0)


def _qr_lstsq(A: FloatArray, b: FloatArray) -> FloatArray:
    n = A.shape[1]
    # QR of the augmented matrix [A b]: R's last column holds Qᵀb, so Q is never formed
    (qr, _tau, _work, info) = _dgeqrf(np.asfortranarray(np.column_stack([A, b])), overwrite_a=True)
    if info != 0:
        raise SimulationError(f"QR factorization failed (LAPACK dgeqrf info={info})")
    return scipy.linalg.solve_triangular(qr[:n, :n], qr[:n, n], check_finite=False)  # type: ignore[no-any-return]


class QPSolver:
    """The equality-constrained QP, solved by DAQP (a dual active-set solver for
    dense QPs): ``min ½ xᵀHx + gᵀx`` s.t. the dynamics and constraint rows as
    equalities and ``G x <= h``.  (ProxQP, on these problems, reports spurious primal
    infeasibility and, with some settings, crashes.)

    With ``eliminate_torques`` (default; S a selection of the actuated dofs) the
    actuated dynamics rows -- equalities here -- give τ = T y - t0 exactly, so the QP
    is posed over y = [q̈, λ] only (54 instead of 88 unknowns on the seesaw), the
    torque limits becoming rows on y; the optimum is the same
    (``tests/test_mixing_solve.py``).

    ``method`` (:data:`QP_METHODS`):

    * ``equality_first`` (default) -- what a dual (Goldfarb–Idnani) active-set method
      does first: the optimum with the equalities only
      (:func:`~ipcontrol.policies.mixing.fast.solve_equality_constrained`, the QR
      mode's compiled KKT kernel with the heavy rows made exact), then every
      inequality is checked at it; if none is violated by more than ``eps`` that
      point *is* the QP's optimum (the problem is strictly convex) and is returned
      (``iterations`` 0).  Otherwise, or when the equality rows lack the τ-selection
      structure or a sub-policy acts on τ, DAQP solves the QP.  With ``sticky``
      (default) a solver whose last DAQP solve ended with an inequality active goes
      to DAQP directly until a DAQP optimum has none active again (consecutive ticks
      are alike: a binding phase then costs one DAQP solve a tick, not an equality
      solve plus DAQP; the optimum is the same either way).
    * ``daqp`` -- DAQP on every tick (the reference).

    With ``warm_start`` (off by default) DAQP starts from the inequality rows active
    at the previous DAQP solve of this solver (DAQP's ``sense`` flag 1), when the
    problem has the same number of rows.  Measured on ``stand`` with the desired CoM
    0.5 m away (every tick binding): no faster (184 µs either way) and more
    iterations (median 11 instead of 8: the remembered set has to be partly undone),
    hence off.  ``tests/test_mixing_qp_fast.py`` checks both methods and both starts
    against a cold DAQP solve.  :attr:`last_path` says which path the
    last solve took (``"equality"`` or ``"daqp"``).

    Args:
        eps: primal feasibility tolerance (DAQP's, and the equality-first check's).
        max_iter: iteration limit.
        eliminate_torques: pose the QP over [q̈, λ] (falls back to the full x when S
            is not a selection; ``False`` also disables ``equality_first``).
        method: one of :data:`QP_METHODS`.
        warm_start: start DAQP from the previous solve's active set (off by default).
        sticky: after a binding DAQP solve, skip the equality attempt until DAQP's
            optimum is interior again.

    Raises:
        InvalidChoice: an unknown method.
    """

    def __init__(
        self,
        eps: float = 1e-8,
        max_iter: int = 1000,
        eliminate_torques: bool = True,
        method: str = "equality_first",
        warm_start: bool = False,
        sticky: bool = True,
    ) -> None:
        if method not in QP_METHODS:
            raise InvalidChoice("QP solve method", method, QP_METHODS)
        self.eps = eps
        self.max_iter = max_iter
        self.eliminate_torques = eliminate_torques
        self.method = method
        self.warm_start = warm_start
        self.sticky = sticky
        self._binding = False  # the last DAQP optimum had an inequality active
        self.last_path = ""
        self._active: NDArray[np.bool_] | None = None  # the last DAQP solve's active inequality rows
        self._active_shape = (0, 0)

    def solve(self, problem: MixingProblem) -> MixingSolution:
        if self.method == "equality_first" and self.eliminate_torques and not (self.sticky and self._binding):
            out = solve_equality_constrained(problem)
            if out is not None:
                x, residual = out
                G, h = problem.inequality
                # (a NaN anywhere fails the check and goes to DAQP)
                if not len(h) or _max_violation(G, x, h) <= self.eps:
                    self.last_path = "equality"
                    return _finish(problem, x, "qp", 0, residual)
        self.last_path = "daqp"
        r = reduce_torques(problem, None) if self.eliminate_torques else None
        if r is None:
            return self._solve_full(problem)
        L = problem.layout
        nr = L.nv + L.nc
        rho2 = problem.regularization**2
        H = r.B.T @ r.B
        H += rho2 * (r.T.T @ r.T)
        H.flat[:: nr + 1] += rho2
        g = -(r.B.T @ r.u + rho2 * (r.T.T @ r.t0))
        G, h = problem.inequality
        Gt = G[:, L.tau]
        with_tau = np.flatnonzero(Gt.any(axis=1))
        Gy = G[:, :nr].copy()
        hy = h.copy()
        if len(with_tau):
            Gy[with_tau] += Gt[with_tau] @ r.T
            hy[with_tau] += Gt[with_tau] @ r.t0
        y, iters = self._daqp(problem, H, g, r.C, r.d, Gy, hy)
        x = np.empty(L.n)
        x[:nr] = y
        x[nr:] = r.T @ y - r.t0
        return _finish(problem, x, "qp", iters)

    def _solve_full(self, problem: MixingProblem) -> MixingSolution:
        n = problem.layout.n
        H = problem.regularization**2 * np.eye(n)
        g = np.zeros(n)
        for p in problem.policies:
            if p.weight > 0:
                w2 = p.weight**2
                H += w2 * (p.jacobian.T @ p.jacobian)
                g -= w2 * (p.jacobian.T @ p.desired)
        A, b = problem.equality
        G, h = problem.inequality
        x, iters = self._daqp(problem, H, g, A, b, G, h)
        return _finish(problem, x, "qp", iters)

    def _daqp(
        self,
        problem: MixingProblem,
        H: FloatArray,
        g: FloatArray,
        A: FloatArray,
        b: FloatArray,
        G: FloatArray,
        h: FloatArray,
    ) -> tuple[FloatArray, int]:
        from ctypes import c_int

        import daqp

        C = np.vstack([A, G])
        upper = np.concatenate([b, h])
        lower = np.concatenate([b, np.full(len(h), -1e30)])
        sense = np.zeros(len(b) + len(h), dtype=c_int)
        sense[: len(b)] = 5  # 5: equality
        shape = (len(b), len(h))
        if self.warm_start and self._active is not None and self._active_shape == shape:
            sense[len(b) :][self._active] = 1  # 1: active at the start (warm start)
        x, _, flag, info = daqp.solve(H, g, C, upper, lower, sense, primal_tol=self.eps, iter_limit=self.max_iter)
        if flag != 1:
            self._active = None
            self._binding = False
            raise NoSolutionFound(problem, f"daqp exit flag {flag}")
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        lam = info.get("lam") if isinstance(info, dict) else None
        if lam is not None and len(lam) == len(b) + len(h):
            self._active = np.asarray(lam)[len(b) :] != 0.0
            self._active_shape = shape
            self._binding = bool(self._active.any())
        else:
            self._active = None
            self._binding = False
        return np.asarray(x, dtype=float), iters


def _max_violation(G: FloatArray, x: FloatArray, h: FloatArray) -> float:
    """``max(G x - h)`` (NaN if x is not finite or any row is NaN): compiled when
    numba is installed."""
    if _kernels.AVAILABLE:
        return float(_kernels.max_violation(G, x, h))
    r = G @ x - h
    return float("nan") if not np.all(np.isfinite(x)) or np.isnan(r).any() else float(np.max(r))
