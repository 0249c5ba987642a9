"""Reduced linear models from features and an action basis (thesis §3.6.1).

Given features R(x) (:mod:`ipcontrol.models.features`), an action basis U in
full-model actions (:mod:`ipcontrol.models.actions`) and a reference state x_ref,
:func:`reduce` builds

    x̂' = x̂_next + Â (x̂ − x̂_ref) + B̂ û,     x̂_ref = R(x_ref),  x̂_next = R(f(x_ref, u_ref))

by centred differences *in feature coordinates*: each offset x̂_ref ± ε e_i is
inflated to a full state ``inf(x̂) = argmin |x̂ − R(x)|² + ω |x ⊖ x_ref|²`` on the
constraint manifold, simulated for one interval with the reference input, and
reduced again; each action offset ``u_ref ± U ε e_j`` is simulated from x_ref.  The
same offsets give the reduced linear constraints and the reduced quadratic costs
``Q̂ = J_infᵀ Q J_inf``, ``R̂ = Uᵀ R U`` (J_inf: the inflation's Jacobian, the
full-state displacement per unit feature offset).  The number of rollouts is
``2 (n̂ + k) + 1``, independent of the full model's size.

Inflation (the thesis used a simplex search) is a damped Gauss-Newton
(Levenberg-Marquardt with the fixed damping ω) in an orthonormal basis of the
constraint manifold's tangent space at x_ref, each iterate projected back onto the
manifold (minimum-norm correction); the feature Jacobian is computed once at x_ref.
It converges in 2-4 iterations for the built-in features and reports its residual.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import ActionBasis
from ipcontrol.models.eigen import Mode, eigen_analysis
from ipcontrol.models.features import Feature, FeatureMap
from ipcontrol.models.linearize import LinearModel, check_reference
from ipcontrol.systems.base import FloatArray, System, SystemState
from ipcontrol.systems.fingerprint import combine
from ipcontrol.systems.parallel import start_rollouts


def _ro(a: object) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


INFLATION_METHOD = "damped Gauss-Newton on the constraint manifold's tangent space, projected each iteration"


class Inflation:
    """``inf(x̂)``: full states on the constraints with ``R(x) ≈ x̂``, near x_ref.

    Args:
        system: the system (tangent space, projection, constraint basis).
        fmap: the features.
        x_ref: the reference state.
        omega: weight ω of ``|x ⊖ x_ref|²`` (ω ≪ 1).
        tol: feature residual at which the search stops.
        max_iter: iterations allowed.

    Raises:
        InvalidValue: the features' Jacobian on the constraint manifold is rank
            deficient at x_ref (the message names the features involved).
    """

    def __init__(
        self,
        system: System,
        fmap: FeatureMap,
        x_ref: SystemState,
        omega: float = 1e-9,
        tol: float = 1e-10,
        max_iter: int = 12,
        jacobian_step: float = 1e-6,
    ) -> None:
        if not (np.isfinite(omega) and omega > 0):
            raise InvalidValue(f"omega must be a positive number, got {omega!r}")
        if len(fmap) == 0:
            raise InvalidValue("a reduced model needs at least one feature, got none")
        self.system, self.fmap, self.x_ref = system, fmap, x_ref
        self.omega, self.tol, self.max_iter = float(omega), float(tol), int(max_iter)
        self.x_hat_ref = fmap(x_ref)
        self.N = system.constraint_tangent_basis(x_ref)
        h = jacobian_step
        J = np.zeros((len(fmap), self.N.shape[1]))
        for k in range(self.N.shape[1]):
            xp = system.displace(x_ref, h * self.N[:, k])
            xm = system.displace(x_ref, -h * self.N[:, k])
            J[:, k] = (fmap(xp) - fmap(xm)) / (2 * h)
        self.J = J
        U, s, _ = np.linalg.svd(J, full_matrices=False)
        self.singular_values = s
        if s.size == 0 or s[-1] <= 1e-7 * max(s[0], 1e-300) or s[-1] < 1e-9:
            null = U[:, -1] if s.size else np.ones(len(fmap))
            involved = [n for n, c in zip(fmap.names, null, strict=True) if abs(c) > 0.1]
            raise InvalidValue(
                f"the features' Jacobian is rank deficient at x_ref (singular values {np.array2string(s, precision=3)}); "
                f"features involved: {', '.join(involved)} -- remove one, or pick features that can vary "
                "independently on the constraint manifold"
            )
        self.iterations: list[int] = []

    def __call__(self, x_hat: FloatArray) -> tuple[SystemState, float]:
        """The inflated state and its feature residual ``max |x̂ − R(x)|``."""
        target = np.asarray(x_hat, dtype=float)
        sysm, N, J, w = self.system, self.N, self.J, self.omega
        lhs = J.T @ J + w * np.eye(J.shape[1])
        x = self.x_ref
        r = target - self.fmap(x)
        res = float(np.max(np.abs(r)))
        best, best_res, stalls = x, res, 0
        for it in range(self.max_iter):
            if res <= self.tol:
                self.iterations.append(it)
                return x, res
            d = sysm.difference(x, self.x_ref)
            z = np.linalg.solve(lhs, J.T @ r - w * (N.T @ d))
            x = sysm.project(sysm.displace(x, N @ z))
            r = target - self.fmap(x)
            res_new = float(np.max(np.abs(r)))
            # two steps in a row without halving the residual: at the ω-weighted minimum
            stalls = stalls + 1 if res_new > 0.5 * res else 0
            res = res_new
            if res < best_res:
                best, best_res = x, res
            if stalls >= 2:
                self.iterations.append(it + 1)
                return best, best_res
        self.iterations.append(self.max_iter)
        return best, best_res


_LINEAR_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(LinearModel) if f.name not in ("x_next", "xdot_ref", "eps")
)
"""The attributes of a :class:`ReducedModel` that are its :class:`LinearModel`'s."""

T = TypeVar("T")


class _Linear(Generic[T]):
    """A read-only attribute of a :class:`ReducedModel` that is its linear part's."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: ReducedModel | None, objtype: type | None = None) -> T:
        if obj is None:
            return self  # type: ignore[return-value]
        return getattr(obj.linear, self.name)  # type: ignore[no-any-return]


@dataclass(frozen=True, eq=False)
class ReducedModel:
    """A reduced linear model in feature coordinates; immutable.

    Discrete time over ``interval``: ``x̂' = x̂_next + A (x̂ − x̂_ref) + B û`` with the
    full-model input ``u = u_ref + U û``.

    The linear part is a :class:`~ipcontrol.models.linearize.LinearModel` (:attr:`linear`)
    in feature coordinates and reduced actions: its ``A``, ``B``, the reduced linear
    constraints, the full reference ``x_ref``, ``u_ref`` and the state ``x_next``
    reached from them, and the provenance; the model reads them from it (``model.A`` is
    ``model.linear.A``; likewise ``B``, ``x_ref``, ``u_ref``, ``interval``, the constraint
    attributes, ``system_name``, ``system_fingerprint``, ``fingerprint``, ``build_s`` and
    ``rollouts``).

    Attributes:
        linear: the linear part (above).
        A (n̂ x n̂), B (n̂ x k): reduced dynamics.
        x_hat_ref: R(x_ref); x_hat_next: R(f(x_ref, u_ref)) (equal at an equilibrium).
        features: feature names (state order); feature_units: their units.
        actions: the action basis (names, kind, U).
        x_ref, u_ref: the full reference state and input.
        interval: [s].
        C_eq_x, C_eq_u, eq_ref, C_in_x, C_in_u, ineq_ref, eq_names, ineq_names: the
            reduced linear constraints ``C_x δx̂ + C_u û + c_ref`` (= 0, resp. ≥ 0).
        Q_hat, R_hat: reduced quadratic costs from the full-model Q (tangent space) and R
            (system input).
        R_torque_hat: ``Tᵀ T`` with T the first-tick actuator torque per unit reduced
            action (the joint-torque cost of the actions, §3.3.3).
        inflation_jacobian: J_inf (tangent_size x n̂): full-state offset per feature offset.
        inflation_residual: largest feature residual of the inflated offsets.
        eps, eps_action, omega: finite-difference offsets (per feature, per action) and ω.
        system_name, system_fingerprint: what was reduced.
        fingerprint: content hash of everything that built the model.
        build_s: build wall time [s]; rollouts: intervals simulated.
        inflation_method: how inf() was solved.
    """

    linear: LinearModel
    x_hat_ref: FloatArray
    x_hat_next: FloatArray
    features: tuple[str, ...]
    feature_units: tuple[str, ...]
    actions: ActionBasis
    Q_hat: FloatArray
    R_hat: FloatArray
    R_torque_hat: FloatArray
    inflation_jacobian: FloatArray
    inflation_residual: float
    eps: FloatArray
    eps_action: FloatArray
    omega: float
    inflation_method: str = INFLATION_METHOD

    # the linear part's attributes, read from it
    A = _Linear[FloatArray]()
    B = _Linear[FloatArray]()
    x_ref = _Linear[SystemState]()
    u_ref = _Linear[FloatArray]()
    interval = _Linear[float]()
    C_eq_x = _Linear[FloatArray]()
    C_eq_u = _Linear[FloatArray]()
    eq_ref = _Linear[FloatArray]()
    C_in_x = _Linear[FloatArray]()
    C_in_u = _Linear[FloatArray]()
    ineq_ref = _Linear[FloatArray]()
    eq_names = _Linear[tuple[str, ...]]()
    ineq_names = _Linear[tuple[str, ...]]()
    system_name = _Linear[str]()
    system_fingerprint = _Linear[str]()
    fingerprint = _Linear[str]()
    build_s = _Linear[float]()
    rollouts = _Linear[int]()

    def replace(self, **changes: Any) -> ReducedModel:
        """A copy with ``changes`` (attributes of the model or of its linear part, e.g.
        ``model.replace(A=A)``)."""
        linear = {k: changes.pop(k) for k in list(changes) if k in _LINEAR_FIELDS}
        if linear:
            changes["linear"] = dataclasses.replace(changes.get("linear", self.linear), **linear)
        return dataclasses.replace(self, **changes)

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.B.shape[1])

    def predict(self, x_hat: FloatArray, u_hat: FloatArray | None = None, steps: int = 1) -> FloatArray:
        """R(x) after ``steps`` intervals from reduced state ``x_hat`` with reduced
        action ``u_hat`` held (zeros by default); returns (steps+1, n̂), row 0 = x_hat."""
        x = np.asarray(x_hat, dtype=float)
        u = np.zeros(self.n_actions) if u_hat is None else np.asarray(u_hat, dtype=float)
        out = [x]
        for _ in range(steps):
            x = self.x_hat_next + self.A @ (x - self.x_hat_ref) + self.B @ u
            out.append(x)
        return np.array(out)

    def modes(self) -> tuple[Mode, ...]:
        """Eigenmodes of A (discrete: per interval)."""
        return eigen_analysis(self.A, discrete=True)

    def to_scipy(self) -> Any:
        """``scipy.signal.StateSpace`` (discrete, dt = interval) in deviation
        coordinates (δx̂ = x̂ − x̂_ref; output = δx̂)."""
        from ipcontrol.models.export import to_scipy

        return to_scipy(self)

    def to_control(self) -> Any:
        """``control.StateSpace`` (python-control, discrete, dt = interval)."""
        from ipcontrol.models.export import to_control

        return to_control(self)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description (features, actions, matrices, modes, provenance)."""
        modes = self.modes()
        return {
            "features": list(self.features),
            "feature_units": list(self.feature_units),
            "actions": list(self.actions.names),
            "action_kind": self.actions.kind,
            "interval_s": self.interval,
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "x_hat_ref": self.x_hat_ref.tolist(),
            "x_hat_next": self.x_hat_next.tolist(),
            "eigenvalues": [[m.eigenvalue.real, m.eigenvalue.imag] for m in modes],
            "eigenvectors": [[[c.real, c.imag] for c in m.vector] for m in modes],
            "mode_kinds": [("unstable " if not m.stable else "stable ") + m.kind for m in modes],
            "system": self.system_name,
            "fingerprint": self.fingerprint,
            "build_s": self.build_s,
            "rollouts": self.rollouts,
            "inflation_residual": self.inflation_residual,
            "inflation_method": self.inflation_method,
        }


def _as_offsets(value: float | Sequence[float] | FloatArray, n: int, what: str) -> FloatArray:
    arr = (
        np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if np.ndim(value) == 0
        else np.asarray(value, dtype=float)
    )
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InvalidValue(f"{what} must be a positive number or {n} positive numbers, got {value!r}")
    return arr


def reduction_key(
    system: System,
    fmap: FeatureMap,
    actions: ActionBasis,
    x_ref: SystemState,
    u_ref: FloatArray,
    interval: float,
    eps: FloatArray,
    eps_action: FloatArray,
    omega: float,
    Q: FloatArray | None,
    R: FloatArray | None,
) -> str:
    """Content hash of every input of :func:`reduce` (the cache key)."""
    return combine(
        "reduce/1",
        system.fingerprint(),
        fmap.digest(),
        actions.digest(),
        x_ref.digest_bytes(),
        np.asarray(u_ref, dtype=float).tobytes(),
        repr(float(interval)),
        eps.tobytes(),
        eps_action.tobytes(),
        repr(float(omega)),
        b"" if Q is None else np.asarray(Q, dtype=float).tobytes(),
        b"" if R is None else np.asarray(R, dtype=float).tobytes(),
    )


def _torque_of(system: System, state: SystemState, u: FloatArray) -> FloatArray:
    torque_for = getattr(system, "torque_for", None)
    if callable(torque_for):
        from ipcontrol.systems.closed_loop import _command_of

        policy = system.policy  # type: ignore[attr-defined]
        saved = _command_of(policy)
        try:
            return np.asarray(torque_for(state, u), dtype=float)
        finally:
            policy.set_command(saved)
    return np.asarray(u, dtype=float)


def reduce(
    system: System,
    features: Sequence[Feature],
    actions: ActionBasis,
    x_ref: SystemState | None = None,
    u_ref: FloatArray | None = None,
    interval: float = 0.2,
    eps: float | Sequence[float] = 1e-3,
    eps_action: float | Sequence[float] = 1e-3,
    omega: float = 1e-9,
    Q: FloatArray | None = None,
    R: FloatArray | None = None,
    tol: float = 1e-6,
    workers: int | None = None,
) -> ReducedModel:
    """Build the reduced linear model of ``system`` (see the module docstring).

    Args:
        system: any System (a plant, or a plant closed by a policy).
        features: the features R(x), in state order.
        actions: the action basis, of the system's input kind.
        x_ref: reference state (default: the system's reference, the stance at rest);
            must satisfy the constraints within ``tol``.
        u_ref: reference input (default: the system's reference input).
        interval: the model's time step [s] (e.g. 0.2 s, the node spacing of §6.2.1).
        eps: feature offsets (one number or one per feature, in feature units).
        eps_action: reduced-action offsets.
        omega: ω of the inflation.
        Q: full-model state cost (tangent_size square; default identity).
        R: full-model input cost (input_size square; default identity).
        workers: processes for the ``2 (n̂ + k) + 1`` independent rollouts
            (:func:`~ipcontrol.systems.parallel.start_rollouts`, the caller included;
            default: one per idle CPU, ``IPCONTROL_WORKERS``; 1: serial).  The model
            does not depend on it.

    Raises:
        InvalidValue: non-finite or mis-shaped inputs, a reference off the
            constraints, a rank-deficient feature Jacobian, an action basis of the
            wrong kind or size, an inflation that does not converge.
    """
    t0 = time.perf_counter()
    x_ref = system.reference_state() if x_ref is None else x_ref
    u0 = check_reference(system, x_ref, system.reference_input() if u_ref is None else u_ref, tol)
    if actions.kind != system.input_kind:
        raise InvalidValue(
            f"the action basis is {actions.kind} actions but {system.name} takes {system.input_kind} input"
        )
    if actions.vectors.shape[0] != system.input_size:
        raise InvalidValue(f"action vectors must have {system.input_size} rows, got {actions.vectors.shape[0]}")
    fmap = features if isinstance(features, FeatureMap) else FeatureMap(system.world, features)
    n, k = len(fmap), actions.size
    e_x = _as_offsets(eps, n, "eps")
    e_u = _as_offsets(eps_action, k, "eps_action")
    nt, m = system.tangent_size, system.input_size
    Qf = np.eye(nt) if Q is None else np.asarray(Q, dtype=float)
    Rf = np.eye(m) if R is None else np.asarray(R, dtype=float)
    if Qf.shape != (nt, nt) or Rf.shape != (m, m) or not (np.all(np.isfinite(Qf)) and np.all(np.isfinite(Rf))):
        raise InvalidValue(f"Q must be finite ({nt}, {nt}) and R finite ({m}, {m}), got {Qf.shape}, {Rf.shape}")
    key = reduction_key(system, fmap, actions, x_ref, u0, interval, e_x, e_u, omega, Q, R)

    infl = Inflation(system, fmap, x_ref, omega=omega)
    xh_ref = infl.x_hat_ref
    A, B = np.zeros((n, n)), np.zeros((n, k))
    J_inf = np.zeros((nt, n))
    c0 = system.constraints(x_ref, u0)
    ne, ni = c0.eq.shape[0], c0.ineq.shape[0]
    Cex, Cix, Ceu, Ciu = np.zeros((ne, n)), np.zeros((ni, n)), np.zeros((ne, k)), np.zeros((ni, k))
    worst = 0.0
    # the start states and inputs of every rollout: the reference, each feature offset
    # inflated (±), each action offset (±) -- independent, so started together on the
    # workers (start_rollouts) before the constraints' differences, computed meanwhile
    jobs: list[tuple[SystemState, FloatArray]] = [(x_ref, u0)]
    inflated: list[tuple[SystemState, SystemState]] = []
    for i in range(n):
        off = np.zeros(n)
        off[i] = e_x[i]
        xp, rp = infl(xh_ref + off)
        xm, rm = infl(xh_ref - off)
        worst = max(worst, rp, rm)
        if max(rp, rm) > 1e-3 * e_x[i]:
            raise InvalidValue(
                f"inflation of feature {fmap.names[i]!r} ± {e_x[i]:g} did not converge "
                f"(residual {max(rp, rm):.3g}); try a smaller eps"
            )
        jobs += [(xp, u0), (xm, u0)]
        inflated.append((xp, xm))
    U = actions.vectors
    for j in range(k):
        du = U[:, j] * e_u[j]
        jobs += [(x_ref, u0 + du), (x_ref, u0 - du)]
    rollouts = start_rollouts(system, jobs, interval, workers)
    try:
        for i, (xp, xm) in enumerate(inflated):
            J_inf[:, i] = (system.difference(xp, x_ref) - system.difference(xm, x_ref)) / (2 * e_x[i])
            cp, cm = system.constraints(xp, u0), system.constraints(xm, u0)
            Cex[:, i] = (cp.eq - cm.eq) / (2 * e_x[i])
            Cix[:, i] = (cp.ineq - cm.ineq) / (2 * e_x[i])
        T = np.zeros((system.world.nu, k))
        for j in range(k):
            up, um = jobs[1 + 2 * n + 2 * j][1], jobs[2 + 2 * n + 2 * j][1]
            cp, cm = system.constraints(x_ref, up), system.constraints(x_ref, um)
            Ceu[:, j] = (cp.eq - cm.eq) / (2 * e_u[j])
            Ciu[:, j] = (cp.ineq - cm.ineq) / (2 * e_u[j])
            T[:, j] = (_torque_of(system, x_ref, up) - _torque_of(system, x_ref, um)) / (2 * e_u[j])
        finals = rollouts.finish()
    finally:
        rollouts.close()
    ends = [fmap(s) for s in finals]
    xh_next = ends[0]
    for i in range(n):
        A[:, i] = (ends[1 + 2 * i] - ends[2 + 2 * i]) / (2 * e_x[i])
    for j in range(k):
        B[:, j] = (ends[1 + 2 * n + 2 * j] - ends[2 + 2 * n + 2 * j]) / (2 * e_u[j])
    units = tuple(f.unit for f in fmap.features)
    linear = LinearModel(
        A=_ro(A),
        B=_ro(B),
        x_ref=x_ref,
        u_ref=_ro(u0),
        x_next=finals[0],
        xdot_ref=None,
        interval=float(interval),
        C_eq_x=_ro(Cex),
        C_eq_u=_ro(Ceu),
        eq_ref=_ro(c0.eq),
        C_in_x=_ro(Cix),
        C_in_u=_ro(Ciu),
        ineq_ref=_ro(c0.ineq),
        eq_names=c0.eq_names,
        ineq_names=c0.ineq_names,
        eps=float(np.max(e_x)),
        system_name=system.name,
        system_fingerprint=system.fingerprint(),
        fingerprint=key,
        build_s=time.perf_counter() - t0,
        rollouts=2 * (n + k) + 1,
    )
    return ReducedModel(
        linear=linear,
        x_hat_ref=_ro(xh_ref),
        x_hat_next=_ro(xh_next),
        features=fmap.names,
        feature_units=units,
        actions=actions,
        Q_hat=_ro(J_inf.T @ Qf @ J_inf),
        R_hat=_ro(U.T @ Rf @ U),
        R_torque_hat=_ro(T.T @ T),
        inflation_jacobian=_ro(J_inf),
        inflation_residual=float(worst),
        eps=_ro(e_x),
        eps_action=_ro(e_u),
        omega=float(omega),
    )


def project_linear_model(
    system: System, linear: LinearModel, features: Sequence[Feature], actions: ActionBasis
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The alternative of §3.6.1: reduce a *full* linearization through the feature
    Jacobian, ``Â = J_R A J_R⁺``, ``B̂ = J_R B U``, where J_R is the features'
    Jacobian in tangent coordinates and ``J_R⁺ = N (J_R N)⁺`` its minimum-norm
    right inverse on the constraint manifold (N: orthonormal tangent basis).
    Returns ``(Â, B̂, x̂_next)`` for comparison with :func:`reduce`."""
    fmap = features if isinstance(features, FeatureMap) else FeatureMap(system.world, features)
    x_ref = linear.x_ref
    N = system.constraint_tangent_basis(x_ref)
    nt = system.tangent_size
    h = 1e-6
    J = np.zeros((len(fmap), nt))
    for c in range(nt):
        e = np.zeros(nt)
        e[c] = h
        J[:, c] = (fmap(system.displace(x_ref, e)) - fmap(system.displace(x_ref, -e))) / (2 * h)
    right = N @ np.linalg.pinv(J @ N)
    if linear.x_next is None:
        raise InvalidValue("project_linear_model needs a discrete-time linear model")
    return J @ linear.A @ right, J @ linear.B @ actions.vectors, fmap(linear.x_next)
