"""Solving the mixing problem: the thesis's weighted least squares by QR with the
dynamics rows heavily weighted (§4.3.3, §4.4.4), or an equality-constrained QP
with the CoP-inside-support inequalities (§4.3.2, "can be solved as a quadratic
programming problem")."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.errors import InvalidChoice, SimulationError
from ipcontrol.policies.mixing.problem import MixingProblem

FloatArray = NDArray[np.float64]
_dgeqrf = scipy.linalg.lapack.dgeqrf

SOLVE_MODES: tuple[str, ...] = ("qr", "qp")
"""``qr``: weighted least squares, dynamics rows weighted by ``dynamics_weight``
(§4.3.3); ``qp``: dynamics as equalities, CoP/friction/torque limits as inequalities."""


class MixingSolution(NamedTuple):
    """The solved x = [q̈, λ, τ] and how well it satisfies each part.

    Attributes:
        x: the solution vector.
        qacc, lam, tau: its blocks.
        mode: the solve mode.
        dynamics_residual: ``A_eq x - b_eq`` (max abs) [N, N·m, m/s²].
        action_errors: each sub-policy's ``U_err``.
        iterations: solver iterations (QP; 0 for QR).
    """

    x: FloatArray
    qacc: FloatArray
    lam: FloatArray
    tau: FloatArray
    mode: str
    dynamics_residual: float
    action_errors: dict[str, FloatArray]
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


def _finish(problem: MixingProblem, x: FloatArray, mode: str, iterations: int) -> MixingSolution:
    L = problem.layout
    return MixingSolution(
        x=x,
        qacc=x[L.qacc],
        lam=x[L.lam],
        tau=x[L.tau],
        mode=mode,
        dynamics_residual=float(np.max(np.abs(problem.dynamics_residual(x)))) if len(problem.equality[1]) else 0.0,
        action_errors=problem.action_errors(x),
        iterations=iterations,
    )


def _torque_rows(problem: MixingProblem) -> FloatArray | None:
    """Indices of the equality rows ``... - τ_j = b`` (one per torque, in torque order)
    when S is a selection of actuated dofs, else None."""
    A, _ = problem.equality
    T = A[:, problem.layout.tau]
    nz = T != 0.0
    if not (np.all(nz.sum(axis=0) == 1) and np.all(nz.sum(axis=1) <= 1)):
        return None
    rows = np.argmax(nz, axis=0)
    if not np.all(T[rows, np.arange(T.shape[1])] == -1.0):
        return None
    return rows


def solve_qr(problem: MixingProblem, dynamics_weight: float = 1e4, eliminate_torques: bool = False) -> MixingSolution:
    """Weighted least squares ``min Σ w² |J x - U|² + w_d² |A_eq x - b_eq|² + ρ² |x|²`` by
    a QR decomposition of the stacked rows (§4.3.3).

    With ``eliminate_torques`` (and S a selection of the actuated dofs, as here) the
    actuated dynamics rows are satisfied exactly by substituting
    ``τ = M_a q̈ - Jc_aᵀ λ - rhs_a`` into every other row -- the limit of an infinite
    weight on those rows -- and the QR runs over [q̈, λ] only (53 instead of 87
    unknowns on the seesaw); the unactuated dynamics and constraint rows keep the
    weight ``dynamics_weight``.  (Not the default: on this model the smaller QR is
    outweighed by the substitution's cost, ``benchmarks/bench_mixing.py``.)"""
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
    equalities and ``G x <= h``.  (ProxQP was tried first: on these problems it
    reported spurious primal infeasibility and, with some settings, crashed.)

    Args:
        eps: primal feasibility tolerance.
        max_iter: iteration limit.
    """

    def __init__(self, eps: float = 1e-8, max_iter: int = 1000) -> None:
        self.eps = eps
        self.max_iter = max_iter

    def solve(self, problem: MixingProblem) -> MixingSolution:
        from ctypes import c_int

        import daqp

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
        C = np.vstack([A, G])
        upper = np.concatenate([b, h])
        lower = np.concatenate([b, np.full(len(h), -1e30)])
        sense = np.concatenate([np.full(len(b), 5), np.zeros(len(h))]).astype(c_int)  # 5: equality
        x, _, flag, info = daqp.solve(H, g, C, upper, lower, sense, primal_tol=self.eps, iter_limit=self.max_iter)
        if flag != 1:
            raise NoSolutionFound(problem, f"daqp exit flag {flag}")
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        return _finish(problem, np.asarray(x, dtype=float), "qp", iters)


def check_mode(mode: str) -> str:
    if mode not in SOLVE_MODES:
        raise InvalidChoice("mixing solve mode", mode, SOLVE_MODES)
    return mode
