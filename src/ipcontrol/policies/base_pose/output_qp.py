"""Output constraints of the base policy (thesis §4.9).

The final torques are the ones closest to the unconstrained torques ``τ_d`` (the sum
of the feedback and gravity terms) such that every foot's centre of pressure stays
inside its sole and every torque inside its limit::

    min ½ (τ − τ_d)ᵀ H (τ − τ_d)   s.t.   G τ ≤ h,   −τ_max ≤ τ ≤ τ_max.

The thesis does not say in which norm the "difference" is measured.  ``H = I`` (the
plain torque distance) is available; the default measures it by the change of the
joint accelerations it causes, ``H = FᵀF/‖F‖² + ε I`` (``F`` the constrained forward
dynamics at the reference pose, ε = 1e-3): torque changes along null(F) -- internal
forces between the feet, which move nothing -- are almost free, so the QP moves a
CoP by redistributing the load between the feet before it gives up tracking.

The CoP rows are linear in the constraint forces λ, and λ is affine in τ through the
forward dynamics (``λ = Λ τ + λ₀``, :func:`constraint_force_map`).  With a foot's
wrench ``(f, m)`` about its sole site expressed in the sole frame (x forward, y left,
z the sole normal), CoP ``= (−m_y/f_z, m_x/f_z)``; keeping it in the rectangle shrunk
by ``margin_m`` and keeping ``f_z ≥ min_normal_force_n`` is five linear rows per foot::

    ±m_y − (hx − margin) f_z ≤ 0,   ±m_x − (hy − margin) f_z ≤ 0,   −f_z ≤ −f_min.

Solvers (:data:`QP_SOLVERS`): ``daqp`` (dual active set, warm-started from the last
tick's active set; the default, chosen by ``benchmarks/bench_qp_solvers.py``) and
``proxsuite`` (dense proximal ALM, eps 1e-9, warm-started from the last solution).
When ``τ_d`` already satisfies every row the QP is skipped (its solution is ``τ_d``).

Failure handling (never a NaN torque): a solver that reports failure, or returns a
non-finite or infeasible point, makes :meth:`OutputQP.solve` solve the QP again with
soft CoP rows (``G τ ≤ h + s``, ``s ≥ 0``, ``½ ρ |s|²`` added to the cost with
``ρ = 10⁴ max H``: the torque bounds stay hard, the CoP rows are violated as little as
the torque bounds allow) and return it with ``status="soft"``; only when that fails too
(or the data are not finite) is ``τ_d`` clipped to the torque limits returned, with
``status="fallback"`` and a warning in the ``ipcontrol`` logger (rate-limited); the
caller counts both.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import daqp
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from ipcontrol.dynamics import SIDES, DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue, SimulationError
from ipcontrol.policies.base_pose import _kernels

FloatArray = NDArray[np.float64]

QP_SOLVERS: tuple[str, ...] = ("daqp", "proxsuite")
"""Dense QP solvers for :class:`OutputQP`."""

log = logging.getLogger("ipcontrol.policies.base_pose")

_FEAS_TOL = 1e-6


@dataclass(frozen=True)
class CopConstraints:
    """Linear output constraints ``G τ ≤ h``.

    Attributes:
        G: (m x nu).
        h: (m,).
        names: row names (``<side>.cop_x_max``, ...).
    """

    G: FloatArray
    h: FloatArray
    names: tuple[str, ...]

    def margin(self, tau: FloatArray) -> FloatArray:
        """``h − G τ`` per row (≥ 0 when satisfied)."""
        return self.h - self.G @ np.asarray(tau, dtype=float)  # type: ignore[no-any-return]


def constraint_force_map(state: DynamicsState) -> tuple[FloatArray, FloatArray]:
    """``(Λ, λ₀)`` with ``λ(τ) = Λ τ + λ₀`` from the KKT forward dynamics at ``state``.

    ``λ = (Jc M⁻¹ Jcᵀ)⁻¹ (−J̇c v − Jc M⁻¹ (S τ + f_passive − c))``."""
    J = state.jc
    # one solve with nc right-hand sides: Jc M⁻¹ X = (M⁻¹ Jcᵀ)ᵀ X since M is symmetric
    minv_jt = state.mass_solve(J.T)
    delassus = J @ minv_jt
    rhs = np.empty((J.shape[0], state.nu + 1))
    rhs[:, : state.nu] = -(minv_jt.T @ state.actuation)
    rhs[:, state.nu] = -state.jdot_v - minv_jt.T @ (state.passive - state.bias)
    sol: FloatArray = np.asarray(np.linalg.solve(delassus, rhs), dtype=np.float64)
    return sol[:, : state.nu], sol[:, state.nu]


def acceleration_metric(forward: FloatArray, epsilon: float = 1e-3) -> FloatArray:
    """``FᵀF/‖F‖² + ε I``: the QP metric that weighs a torque change by the joint
    accelerations it causes (see the module docstring)."""
    F = np.asarray(forward, dtype=float)
    H = F.T @ F
    return H / float(np.linalg.norm(H, 2)) + epsilon * np.eye(F.shape[1])  # type: ignore[no-any-return]


def cop_constraints(
    state: DynamicsState,
    half_size: tuple[float, float],
    margin_m: float = 0.01,
    min_normal_force_n: float = 20.0,
    force_map: tuple[FloatArray, FloatArray] | None = None,
) -> CopConstraints:
    """The CoP and unilateral-load rows of both feet as ``G τ ≤ h`` (module docstring).

    Args:
        state: the current dynamics state.
        half_size: sole half length and half width (hx, hy) [m].
        margin_m: distance the CoP must keep from the sole's edges [m].
        min_normal_force_n: least normal force per foot [N].
        force_map: ``(Λ, λ₀)`` if already computed.
    """
    hx, hy = half_size[0] - margin_m, half_size[1] - margin_m
    if hx <= 0 or hy <= 0:
        raise InvalidValue(f"cop margin {margin_m} m leaves no sole area (half size {half_size})")
    Lam, lam0 = force_map if force_map is not None else constraint_force_map(state)
    rows: list[FloatArray] = []
    offs: list[float] = []
    names: list[str] = []
    for side in SIDES:
        sl = state.foot_rows[side]
        R = state.sole_mat[side]
        Lf, Lm = R.T @ Lam[sl][:3], R.T @ Lam[sl][3:]
        f0, m0 = R.T @ lam0[sl][:3], R.T @ lam0[sl][3:]
        # (coefficients on m_sole, on f_sole_z), bound
        for name, cm, cf in (
            ("cop_x_max", np.array([0.0, -1.0, 0.0]), -hx),
            ("cop_x_min", np.array([0.0, 1.0, 0.0]), -hx),
            ("cop_y_max", np.array([1.0, 0.0, 0.0]), -hy),
            ("cop_y_min", np.array([-1.0, 0.0, 0.0]), -hy),
        ):
            rows.append(cm @ Lm + cf * Lf[2])
            offs.append(-(cm @ m0 + cf * f0[2]))
            names.append(f"{side}.{name}")
        rows.append(-Lf[2])
        offs.append(f0[2] - min_normal_force_n)
        names.append(f"{side}.normal_force_min")
    return CopConstraints(np.array(rows), np.array(offs), tuple(names))


@dataclass(frozen=True)
class OutputQPResult:
    """The output QP's answer.

    Attributes:
        tau: final torques (nu,) [N·m] (always finite).
        status: ``"unconstrained"`` (τ_d was feasible), ``"solved"``, ``"soft"`` (the CoP
            rows made soft) or ``"fallback"``.
        n_active: number of active rows and bounds at the solution.
        correction_norm: ``|τ − τ_d|`` [N·m].
        constraints: the rows the answer was checked against.
    """

    tau: FloatArray
    status: str
    n_active: int
    correction_norm: float
    constraints: CopConstraints | WrenchRows = field(repr=False)

    @property
    def min_margin(self) -> float:
        """Smallest ``h − G τ`` of the CoP rows, each scaled by its row norm (a
        diagnostic, computed on first use: the control tick does not need it)."""
        rows = self.constraints.as_cop_constraints() if isinstance(self.constraints, WrenchRows) else self.constraints
        return _min_margin(rows, self.tau)


@dataclass(frozen=True)
class WrenchRows:
    """The output constraints in wrench form (the fast path): ``C w ≤ d`` on the soles'
    ``w = (m_x, m_y, f_z)`` per foot (sole frames), with ``w = Ω τ + w₀``.

    ``G = C Ω`` and ``h = d − C w₀`` are the :class:`CopConstraints` of the same rows
    (:meth:`as_cop_constraints`).

    Attributes:
        omega: Ω (6 x nu) [N·m, N per N·m of torque].
        w0: w₀ (6,) [N·m, N].
        rows: C (10 x 6), constant.
        bound: d (10,) [N].
        names: the row names (as :func:`cop_constraints`).
    """

    omega: FloatArray
    w0: FloatArray
    rows: FloatArray
    bound: FloatArray
    names: tuple[str, ...]

    def wrench(self, tau: FloatArray) -> FloatArray:
        """``w = Ω τ + w₀`` (6,)."""
        return self.omega @ tau + self.w0  # type: ignore[no-any-return]

    def as_cop_constraints(self) -> CopConstraints:
        return CopConstraints(self.rows @ self.omega, self.bound - self.rows @ self.w0, self.names)


def cop_row_names() -> tuple[str, ...]:
    """Names of the ten CoP rows, in the order of :func:`cop_constraints`."""
    parts = ("cop_x_max", "cop_x_min", "cop_y_max", "cop_y_min", "normal_force_min")
    return tuple(f"{side}.{p}" for side in SIDES for p in parts)


def cop_wrench_rows(hx: float, hy: float, min_normal_force_n: float) -> tuple[FloatArray, FloatArray]:
    """The CoP rows of :func:`cop_constraints` on the soles' wrench
    ``w = (m_x, m_y, f_z)`` per foot (sole frame): ``(C (10 x 6), d (10,))`` with
    ``C w ≤ d``, for the half sizes already shrunk by the margin [m]."""
    foot = np.array([[0.0, -1.0, -hx], [0.0, 1.0, -hx], [1.0, 0.0, -hy], [-1.0, 0.0, -hy], [0.0, 0.0, -1.0]])
    C = np.zeros((10, 6))
    C[:5, :3] = foot
    C[5:, 3:] = foot
    d = np.zeros(10)
    d[4] = d[9] = -min_normal_force_n
    return C, d


_SEL_ROWS = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5])


def sole_wrench_selector(state: DynamicsState) -> FloatArray:
    """The (6 x nc) map from the constraint forces λ to each sole's wrench
    ``(m_x, m_y, f_z)`` in its sole frame (left then right): ``m_sole = Rᵀ m``,
    ``f_sole = Rᵀ f`` of the foot's six rows."""
    nc = state.jc.shape[0]
    rows = state.foot_rows
    key = (nc, rows["left"].start, rows["right"].start)
    cols = _SEL_COLS.get(key)
    if cols is None:
        idx: list[int] = []
        for side in SIDES:
            s = rows[side].start
            idx += [s + 3, s + 4, s + 5, s + 3, s + 4, s + 5, s, s + 1, s + 2]
        cols = _SEL_COLS[key] = np.array(idx)
    mats = state.sole_frames
    out = np.zeros((6, nc))
    out[_SEL_ROWS, cols] = mats.transpose(0, 2, 1).ravel()
    return out


_SEL_COLS: dict[tuple[int, int, int], NDArray[np.int_]] = {}


def wrench_map(
    state: DynamicsState, selector: FloatArray, actuated: slice | NDArray[np.int_]
) -> tuple[FloatArray, FloatArray]:
    """``(Ω, w₀)``: the soles' wrench ``w = selector·λ(τ) = Ω τ + w₀`` through the KKT
    forward dynamics (:func:`constraint_force_map` projected on the six sole-wrench
    components, without forming Λ): with ``Y = M⁻¹ Jcᵀ`` (``mj_solveM`` on MuJoCo's
    factor) and ``D = Jc Y``, ``Z = D⁻¹ selectorᵀ``, ``Ω = −Zᵀ Yᵀ S`` and
    ``w₀ = Zᵀ (−J̇c v − Yᵀ (f_passive − c))`` (``S`` selects the actuated dofs).

    Raises:
        SimulationError: ``Jc M⁻¹ Jcᵀ`` is singular.
    """
    J = state.jc
    Yt = state.mass_solve_rows(J)
    D = J @ Yt.T
    L, info = lapack.dpotrf(D, lower=1, clean=0)
    if info:
        raise SimulationError(
            f"the constraint Jacobian is rank deficient at t={state.time:.6g} s (Jc M⁻¹ Jcᵀ is singular)"
        )
    Z, _ = lapack.dpotrs(L, selector.T, lower=1)
    omega = -(Z.T @ Yt[:, actuated])
    w0 = Z.T @ (-state.jdot_v - Yt @ (state.passive - state.bias))
    return omega, w0


class OutputQP:
    """Warm-started dense QP ``min ½|τ − τ_d|²`` under CoP rows and torque limits.

    Args:
        torque_limits: symmetric limits (nu,) [N·m], positive.
        solver: one of :data:`QP_SOLVERS`.
        warm_start: reuse the last tick's active set / solution.
        hessian: H (nu x nu, symmetric positive definite); default identity.
    """

    def __init__(
        self,
        torque_limits: FloatArray,
        solver: str = "daqp",
        warm_start: bool = True,
        hessian: FloatArray | None = None,
    ) -> None:
        lim = np.asarray(torque_limits, dtype=float)
        if lim.ndim != 1 or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
            raise InvalidValue(f"torque limits must be positive finite numbers, got {lim!r}")
        if solver not in QP_SOLVERS:
            raise InvalidChoice("QP solver", solver, QP_SOLVERS)
        self.limits = lim
        self.solver = solver
        self.warm_start = warm_start
        self.nu = lim.shape[0]
        H = np.eye(self.nu) if hessian is None else np.array(hessian, dtype=float)
        if H.shape != (self.nu, self.nu) or not np.all(np.isfinite(H)):
            raise InvalidValue(f"QP hessian must be a finite {self.nu}x{self.nu} matrix")
        H = 0.5 * (H + H.T)
        if float(np.min(np.linalg.eigvalsh(H))) <= 0:
            raise InvalidValue("QP hessian must be positive definite")
        self._H = H
        Hinv = np.linalg.inv(H)
        self._Hinv = 0.5 * (Hinv + Hinv.T)
        self.use_kernels = _kernels.AVAILABLE
        """Finish the six-variable QP with the compiled kernel (numba) when available."""
        self._lim_max = max(1.0, float(np.max(lim)))
        self._zeros6 = np.zeros(6)
        self._lower6 = np.full(10, -1e30)
        self._sense6 = np.zeros(10, dtype=np.int32)
        self._sense: NDArray[np.int32] | None = None
        self._x_prev: FloatArray | None = None
        self._prox: Any = None
        self._prox_m = -1
        self._warned = 0
        if solver == "daqp":
            import daqp  # noqa: F401  (fail at configuration time if missing)
        else:
            import proxsuite  # noqa: F401

    def solve(self, tau_des: FloatArray, constraints: CopConstraints) -> OutputQPResult:
        """The constrained torques for ``tau_des`` (see the class docstring)."""
        td = np.asarray(tau_des, dtype=float)
        G, h = constraints.G, constraints.h
        lim = self.limits
        if not np.all(np.isfinite(td)) or not (np.all(np.isfinite(G)) and np.all(np.isfinite(h))):
            return self._fallback(td, constraints, "non-finite QP data")
        if np.all(np.abs(td) <= lim) and np.all(G @ td <= h):
            self._sense = None
            return OutputQPResult(td.copy(), "unconstrained", 0, 0.0, constraints)
        try:
            x, n_active, ok = self._daqp(td, G, h) if self.solver == "daqp" else self._proxsuite(td, G, h)
        except Exception as exc:  # solver-internal errors become a logged fallback
            return self._fallback(td, constraints, f"{self.solver} raised {type(exc).__name__}: {exc}")
        if not ok or not np.all(np.isfinite(x)):
            return self._soft(td, constraints, f"{self.solver} reported failure")
        viol = max(float(np.max(G @ x - h, initial=0.0)), float(np.max(np.abs(x) - lim, initial=0.0)))
        if viol > _FEAS_TOL * max(1.0, float(np.max(np.abs(h), initial=1.0))):
            return self._soft(td, constraints, f"{self.solver} returned an infeasible point (violation {viol:.3g})")
        x = np.clip(x, -lim, lim)
        self._x_prev = x
        return OutputQPResult(x, "solved", n_active, float(np.linalg.norm(x - td)), constraints)

    def solve_wrench(self, tau_des: FloatArray, rows: WrenchRows) -> tuple[OutputQPResult, FloatArray]:
        """The same QP as :meth:`solve` with the CoP rows in wrench form (the fast path);
        returns the result and the soles' wrench ``w = Ω τ + w₀`` at its torques (on
        non-finite data: the fallback's clipped torques and ``w₀``, the wrench at zero
        torque, since ``Ω`` cannot be trusted).

        The CoP rows see ``τ`` only through the six wrench components ``w``, so the QP
        without the torque bounds is solved exactly in six variables: a correction
        ``δ = τ − τ_d`` that changes the wrench by ``s = Ω δ`` costs at least
        ``½ sᵀ (Ω H⁻¹ Ωᵀ)⁻¹ s``, reached by ``δ = H⁻¹ Ωᵀ ν`` with ``s = Ω H⁻¹ Ωᵀ ν``, so
        ``min ½ νᵀ P ν  s.t.  C (w_d + P ν) ≤ d``, ``P = Ω H⁻¹ Ωᵀ`` (daqp, 6 variables,
        10 rows).  If that answer also satisfies the torque bounds it is the answer of
        the full QP (it solves a relaxation and is feasible); otherwise the full QP of
        :meth:`solve` runs on ``G = C Ω``, ``h = d − C w₀``.
        """
        td = np.asarray(tau_des, dtype=float)
        w_d = rows.omega @ td + rows.w0
        viol = rows.rows @ w_d - rows.bound
        excess = float((np.abs(td) - self.limits).max())
        return self.solve_prepared(td, rows, w_d, viol, excess)

    def solve_prepared(
        self,
        td: FloatArray,
        rows: WrenchRows,
        w_d: FloatArray,
        viol: FloatArray,
        excess: float,
        OH: FloatArray | None = None,
        P: FloatArray | None = None,
        A: FloatArray | None = None,
        *,
        viol_sq: float | None = None,
        viol_max: float | None = None,
    ) -> tuple[OutputQPResult, FloatArray]:
        """:meth:`solve_wrench` from its precomputed pieces (the compiled tick computes
        them in one kernel): ``w_d = Ω τ_d + w₀``, ``viol = C w_d − d``,
        ``excess = max(|τ_d| − τ_max)`` and optionally ``OH = Ω H⁻¹``, ``P = OH Ωᵀ``,
        ``A = C P``, ``viol_sq = violᵀviol`` and ``viol_max = max(viol)`` (NaN if any
        is NaN)."""
        lim = self.limits
        C, d = rows.rows, rows.bound
        vv = float(viol @ viol) if viol_sq is None else viol_sq
        if not math.isfinite(excess + vv):
            return self._fallback(td, rows.as_cop_constraints(), "non-finite QP data"), rows.wrench(np.zeros(self.nu))
        if excess <= 0.0 and (float(viol.max()) if viol_max is None else viol_max) <= 0.0:
            self._sense = None
            return OutputQPResult(td.copy(), "unconstrained", 0, 0.0, rows), w_d
        if excess <= 0.0:
            if OH is None or P is None or A is None or OH.shape[0] == 0:
                OH = rows.omega @ self._Hinv
                P = OH @ rows.omega.T
                A = C @ P
            nu_, _f, flag, _info = daqp.solve(P, self._zeros6, A, -viol, self._lower6, self._sense6)
            if flag >= 1:
                if self.use_kernels:
                    x, w, within, n_active, dxn = _kernels.output_finish(
                        td, nu_, OH, rows.omega, rows.w0, lim, C, d, self._lim_max
                    )
                else:
                    x = td + nu_ @ OH
                    within = float((np.abs(x) - lim).max()) <= 0.0
                    w = rows.omega @ x + rows.w0
                    # active rows as OutputQP._daqp counts them (tolerance relative to the bounds)
                    tol = 1e-9 * max(self._lim_max, float(np.abs(d - C @ rows.w0).max()))
                    n_active = int(np.count_nonzero(C @ w >= d - tol)) + int(np.count_nonzero(np.abs(x) >= lim - tol))
                    dx = x - td
                    dxn = math.sqrt(float(dx @ dx))
                if within and math.isfinite(dxn):
                    self._sense = None
                    self._x_prev = x
                    return OutputQPResult(x, "solved", int(n_active), float(dxn), rows), w
        res = self.solve(td, rows.as_cop_constraints())
        return res, rows.wrench(res.tau)

    # ------------------------------------------------------------------ solvers
    def _daqp(self, td: FloatArray, G: FloatArray, h: FloatArray) -> tuple[FloatArray, int, bool]:
        import daqp

        nu, m = self.nu, G.shape[0]
        bu = np.concatenate([self.limits, h])
        bl = np.concatenate([-self.limits, np.full(m, -1e30)])
        sense = np.zeros(nu + m, dtype=np.int32)
        if self.warm_start and self._sense is not None and self._sense.shape == sense.shape:
            sense[:] = self._sense
        x, _fval, exitflag, _info = daqp.solve(self._H, -(self._H @ td), G, bu, bl, sense)
        ok = exitflag >= 1
        if ok:
            x = np.asarray(x, dtype=float)
            active = np.zeros(nu + m, dtype=np.int32)
            ax = np.concatenate([x, G @ x])
            tol = 1e-9 * max(1.0, float(np.max(np.abs(bu))))
            active[(ax >= bu - tol) | (ax <= bl + tol)] = 1
            self._sense = active
            return x, int(active.sum()), True
        self._sense = None
        return np.asarray(x, dtype=float), 0, False

    def _proxsuite(self, td: FloatArray, G: FloatArray, h: FloatArray) -> tuple[FloatArray, int, bool]:
        import proxsuite

        nu, m = self.nu, G.shape[0]
        C = np.vstack([np.eye(nu), G])
        u = np.concatenate([self.limits, h])
        lo = np.concatenate([-self.limits, np.full(m, -1e20)])
        if self._prox is None or self._prox_m != m:
            qp = proxsuite.proxqp.dense.QP(nu, 0, nu + m)
            qp.settings.eps_abs = 1e-9
            qp.settings.eps_rel = 0.0
            qp.settings.verbose = False
            qp.init(self._H, -(self._H @ td), None, None, C, lo, u)
            self._prox, self._prox_m = qp, m
            qp.solve()
        else:
            qp = self._prox
            qp.update(g=-(self._H @ td), C=C, l=lo, u=u)
            if self.warm_start and self._x_prev is not None:
                qp.solve(self._x_prev, None, qp.results.z)
            else:
                qp.solve()
        status = qp.results.info.status
        ok = status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        x = np.array(qp.results.x, dtype=float)
        z = np.asarray(qp.results.z)
        return x, int(np.count_nonzero(np.abs(z) > 1e-9)), bool(ok)

    # ------------------------------------------------------------------ fallback
    def _soft(self, td: FloatArray, constraints: CopConstraints, why: str) -> OutputQPResult:
        """The QP with soft CoP rows (module docstring), else :meth:`_fallback`."""
        import daqp

        G, h = constraints.G, constraints.h
        nu, m = self.nu, G.shape[0]
        rho = 1e4 * float(np.max(np.diag(self._H)))
        H = np.zeros((nu + m, nu + m))
        H[:nu, :nu] = self._H
        H[nu:, nu:] = rho * np.eye(m)
        f = np.concatenate([-(self._H @ td), np.zeros(m)])
        A = np.hstack([G, -np.eye(m)])
        bu = np.concatenate([self.limits, np.full(m, 1e30), h])
        bl = np.concatenate([-self.limits, np.zeros(m), np.full(m, -1e30)])
        self._sense = None
        try:
            x, _fval, flag, _info = daqp.solve(H, f, A, bu, bl, np.zeros(nu + 2 * m, dtype=np.int32))
        except Exception as exc:  # pragma: no cover - daqp-internal errors
            return self._fallback(td, constraints, f"{why}; soft QP raised {type(exc).__name__}: {exc}")
        tau = np.asarray(x, dtype=float)[:nu]
        if flag < 1 or not np.all(np.isfinite(tau)):
            return self._fallback(td, constraints, f"{why}; soft QP exit flag {flag}")
        tau = np.clip(tau, -self.limits, self.limits)
        self._warned += 1
        if self._warned <= 10 or self._warned % 1000 == 0:
            log.warning("output QP #%d (%s): the CoP rows made soft", self._warned, why)
        return OutputQPResult(tau, "soft", 0, float(np.linalg.norm(tau - td)), constraints)

    def _fallback(self, td: FloatArray, constraints: CopConstraints, why: str) -> OutputQPResult:
        self._sense = None
        safe = np.where(np.isfinite(td), td, 0.0)
        tau = np.clip(safe, -self.limits, self.limits)
        self._warned += 1
        if self._warned <= 10 or self._warned % 1000 == 0:
            log.warning(
                "output QP fallback #%d (%s): sending the unconstrained torques clipped to limits", self._warned, why
            )
        return OutputQPResult(tau, "fallback", 0, float(np.linalg.norm(tau - safe)), constraints)


def _min_margin(constraints: CopConstraints, tau: FloatArray) -> float:
    marg = constraints.margin(tau)
    if not np.all(np.isfinite(marg)):
        return float("nan")
    norms = np.linalg.norm(constraints.G, axis=1)
    return float(np.min(marg / np.maximum(norms, 1e-12)))
