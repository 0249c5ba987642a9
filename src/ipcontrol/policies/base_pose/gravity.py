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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models.modes import constrained_forward_dynamics

FloatArray = NDArray[np.float64]

GRAVITY_METHODS: tuple[str, ...] = ("min_variance", "min_norm", "none")
"""Redundancy resolutions of :class:`GravityCompensator` (``none``: no compensation)."""

_REG = 1e-10
"""Relative Tikhonov regularisation of the KKT solves (primal on λ and q̈_u, dual on
redundant equality rows); its effect on the torques is below 1e-6 N·m (tested)."""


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
            self.support_failures += 1
            return None
        return np.asarray(x, dtype=float)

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


@dataclass(frozen=True)
class ChainExample:
    """Thesis Fig. 4.8 as a two-body system with three actuators.

    A heavy body B (mass ``heavy_kg``) and a light body C (``light_kg``) move
    vertically.  Actuator ``a`` pushes B up from the ground, ``b`` pushes B up from C
    (and C down), ``c`` pushes C up from the ground.  Gravity compensation needs
    ``a + b = m_B g`` and ``c − b = m_C g`` (10 g and 1 g for the defaults): one free
    internal force ``t·(1, −1, −1)``.

    Attributes:
        mass_matrix: diag(m_B, m_C) [kg].
        actuation: S (2 x 3).
        bias: the gravity load c = (m_B g, m_C g) [N].
        forward: A = M⁻¹ S: accelerations per unit actuator force [1/kg].
    """

    heavy_kg: float = 10.0
    light_kg: float = 1.0
    g: float = 9.81

    @property
    def mass_matrix(self) -> FloatArray:
        return np.diag([self.heavy_kg, self.light_kg])

    @property
    def actuation(self) -> FloatArray:
        return np.array([[1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])

    @property
    def bias(self) -> FloatArray:
        return np.array([self.heavy_kg, self.light_kg]) * self.g

    @property
    def forward(self) -> FloatArray:
        out: FloatArray = np.asarray(np.linalg.solve(self.mass_matrix, self.actuation), dtype=np.float64)
        return out

    def solve(self, method: str) -> GravityQPSolution:
        """The compensation torques for ``min_norm`` or ``min_variance``."""
        if method not in ("min_norm", "min_variance"):
            raise InvalidChoice("gravity compensation method", method, ("min_norm", "min_variance"))
        w = np.ones(3) if method == "min_norm" else variance_weights(self.forward)
        return solve_gravity_qp(self.mass_matrix, self.bias, self.actuation, w)
