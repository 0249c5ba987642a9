"""Linear models of any System by centred finite differences (thesis §3.5).

``linearize(system, x_ref, u_ref, interval)`` returns the discrete-time model

    δx' = A δx + B δu,        x' = f(x_ref, u_ref) ⊕ δx'

over an interval that may span many physics steps, with δx in the system's tangent
space (``mj_differentiatePos`` for positions, so the floating base is handled in its
tangent space).  Every state offset ``x_ref ⊕ ε e_i`` is corrected onto the
constraint manifold by the minimum-norm change before it is simulated
(``system.project``: mass-weighted Gauss-Newton on the holonomic rows, mass-
orthogonal velocity projection); a direction the constraints remove therefore gives
the column of its projection.  The equality and inequality constraints are
linearized at the start of the interval from the *unprojected* offsets, so
``C_eq`` is the constraint Jacobian in tangent coordinates.

``linearize_continuous`` differentiates the instantaneous derivative
``ẋ = F(x, u)`` the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.systems.base import FloatArray, System, SystemState
from ipcontrol.systems.fingerprint import combine
from ipcontrol.systems.parallel import step_many

if TYPE_CHECKING:
    from ipcontrol.models.eigen import Mode


def _ro(a: object) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A linearization of a System about ``(x_ref, u_ref)``; immutable.

    The linear part of a :class:`~ipcontrol.models.reduce.ReducedModel` is one too, in
    feature coordinates and reduced actions (its ``A``, ``B`` and constraint matrices;
    ``x_ref``, ``u_ref`` and ``x_next`` stay full states and inputs; ``eps`` is the largest
    feature offset).

    Attributes:
        A: state matrix (n x n) in tangent coordinates (discrete: per interval;
            continuous: per second).
        B: input matrix (n x m).
        x_ref, u_ref: the linearization point.
        x_next: ``f(x_ref, u_ref)`` (discrete) — the affine term; None for continuous.
        xdot_ref: ``F(x_ref, u_ref)`` in tangent coordinates (continuous only).
        interval: the interval [s]; 0 for a continuous-time model.
        C_eq_x, C_eq_u, eq_ref: linearized equality constraints
            ``C_eq_x δx + C_eq_u δu + eq_ref = 0``.
        C_in_x, C_in_u, ineq_ref: linearized inequality constraints (``≥ 0``).
        eq_names, ineq_names: names of the constraint rows.
        eps: finite-difference step in tangent/input coordinates.
        system_name, system_fingerprint: what was linearized.
        fingerprint: content hash of everything that built the model.
        build_s: wall time of the build [s].
        rollouts: number of simulated intervals (or derivative evaluations).
    """

    A: FloatArray
    B: FloatArray
    x_ref: SystemState
    u_ref: FloatArray
    x_next: SystemState | None
    xdot_ref: FloatArray | None
    interval: float
    C_eq_x: FloatArray
    C_eq_u: FloatArray
    eq_ref: FloatArray
    C_in_x: FloatArray
    C_in_u: FloatArray
    ineq_ref: FloatArray
    eq_names: tuple[str, ...]
    ineq_names: tuple[str, ...]
    eps: float
    system_name: str
    system_fingerprint: str
    fingerprint: str
    build_s: float
    rollouts: int

    @property
    def continuous(self) -> bool:
        return self.interval == 0.0

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.asarray(np.linalg.eigvals(self.A))  # complex in general

    def modes(self) -> tuple[Mode, ...]:
        """Eigenmodes of A (discrete: per interval; continuous: per second)."""
        from ipcontrol.models.eigen import eigen_analysis

        return eigen_analysis(self.A, discrete=not self.continuous)


def check_reference(system: System, x_ref: SystemState, u_ref: FloatArray, tol: float) -> FloatArray:
    """Validate a linearization point: finite, right shapes, on the constraints."""
    if not isinstance(x_ref, SystemState):
        raise InvalidValue(f"x_ref must be a SystemState, got {type(x_ref).__name__}")
    nq, nv = system.world.nq, system.world.nv
    if x_ref.qpos.shape != (nq,) or x_ref.qvel.shape != (nv,):
        raise InvalidValue(f"x_ref must have qpos ({nq},) and qvel ({nv},), got {x_ref.qpos.shape}, {x_ref.qvel.shape}")
    if not x_ref.is_finite():
        raise InvalidValue("x_ref has non-finite entries")
    u = np.asarray(u_ref, dtype=float)
    if u.shape != (system.input_size,):
        raise InvalidValue(f"u_ref must have shape ({system.input_size},), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise InvalidValue("u_ref has non-finite entries")
    viol = system.constraint_violation(x_ref)
    if viol > tol:
        raise InvalidValue(
            f"x_ref violates the constraints by {viol:.3g} (tolerance {tol:.3g}); "
            "move it onto the constraint manifold first with system.project(x_ref)"
        )
    return u


def _constraints_fd(
    system: System, x_ref: SystemState, u: FloatArray, eps: float, n_x: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, tuple[str, ...], tuple[str, ...]]:
    c0 = system.constraints(x_ref, u)
    ne, ni = c0.eq.shape[0], c0.ineq.shape[0]
    m = u.shape[0]
    Cex, Cix = np.zeros((ne, n_x)), np.zeros((ni, n_x))
    Ceu, Ciu = np.zeros((ne, m)), np.zeros((ni, m))
    for i in range(n_x):
        e = np.zeros(n_x)
        e[i] = eps
        cp = system.constraints(system.displace(x_ref, e), u)
        cm = system.constraints(system.displace(x_ref, -e), u)
        Cex[:, i] = (cp.eq - cm.eq) / (2 * eps)
        Cix[:, i] = (cp.ineq - cm.ineq) / (2 * eps)
    for j in range(m):
        e = np.zeros(m)
        e[j] = eps
        cp, cm = system.constraints(x_ref, u + e), system.constraints(x_ref, u - e)
        Ceu[:, j] = (cp.eq - cm.eq) / (2 * eps)
        Ciu[:, j] = (cp.ineq - cm.ineq) / (2 * eps)
    return Cex, Ceu, c0.eq, Cix, Ciu, c0.ineq, c0.eq_names, c0.ineq_names


def _centred_jacobians(
    system: System,
    x_ref: SystemState,
    u: FloatArray,
    eps: float,
    project: bool,
    batch: Callable[[list[tuple[SystemState, FloatArray]]], list[FloatArray]],
) -> tuple[FloatArray, FloatArray]:
    """Centred differences of a response of (x, u) in the tangent coordinates of x
    (offsets projected onto the constraints when ``project``) and in u.

    ``batch`` evaluates the responses of all the offset (state, input) pairs at once
    (e.g. the rollouts in parallel, :func:`~ipcontrol.systems.parallel.step_many`).

    For a projected offset the column is the change per unit of the *requested*
    offset: dividing by the actual offset's norm would be wrong."""
    if not (np.isfinite(eps) and eps > 0):
        raise InvalidValue(f"eps must be a positive number, got {eps!r}")
    n, m = system.tangent_size, system.input_size
    A, B = np.zeros((n, n)), np.zeros((n, m))
    jobs: list[tuple[SystemState, FloatArray]] = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        xp, xm = system.displace(x_ref, e), system.displace(x_ref, -e)
        if project:
            xp, xm = system.project(xp), system.project(xm)
        jobs += [(xp, u), (xm, u)]
    for j in range(m):
        e = np.zeros(m)
        e[j] = eps
        jobs += [(x_ref, u + e), (x_ref, u - e)]
    out = batch(jobs)
    for i in range(n):
        A[:, i] = (out[2 * i] - out[2 * i + 1]) / (2 * eps)
    for j in range(m):
        B[:, j] = (out[2 * n + 2 * j] - out[2 * n + 2 * j + 1]) / (2 * eps)
    return A, B


def _linear_model(
    system: System,
    A: FloatArray,
    B: FloatArray,
    x_ref: SystemState,
    u: FloatArray,
    eps: float,
    constraints: bool,
    kind: str,
    settings: tuple[object, ...],
    t0: float,
    **variant: Any,
) -> LinearModel:
    """Assemble a :class:`LinearModel` (shared by the discrete and continuous forms);
    ``settings`` enter the fingerprint, ``variant`` the form-specific fields."""
    n, m = system.tangent_size, system.input_size
    cons = _constraints_fd(system, x_ref, u, eps, n) if constraints else _no_constraints(n, m)
    fp = combine(kind, system.fingerprint(), x_ref.digest_bytes(), u.tobytes(), repr(settings))
    return LinearModel(
        A=_ro(A),
        B=_ro(B),
        x_ref=x_ref,
        u_ref=_ro(u),
        C_eq_x=_ro(cons[0]),
        C_eq_u=_ro(cons[1]),
        eq_ref=_ro(cons[2]),
        C_in_x=_ro(cons[3]),
        C_in_u=_ro(cons[4]),
        ineq_ref=_ro(cons[5]),
        eq_names=cons[6],
        ineq_names=cons[7],
        eps=float(eps),
        system_name=system.name,
        system_fingerprint=system.fingerprint(),
        fingerprint=fp,
        build_s=time.perf_counter() - t0,
        rollouts=2 * (n + m) + 1,
        **variant,
    )


def linearize(
    system: System,
    x_ref: SystemState | None = None,
    u_ref: FloatArray | None = None,
    interval: float = 0.2,
    eps: float = 1e-5,
    project: bool = True,
    constraints: bool = True,
    tol: float = 1e-6,
    workers: int | None = None,
) -> LinearModel:
    """Discrete-time A, B of ``system`` over ``interval`` [s] by centred differences.

    Args:
        system: any System.
        x_ref: linearization state (default: the system's reference state); must be
            on the constraints within ``tol``.
        u_ref: input (default: the system's reference input).
        interval: the interval [s]; a whole number of the system's control periods
            (or physics steps for a plant).
        eps: offset in tangent and input coordinates.
        project: correct each state offset onto the constraints (minimum norm).
        constraints: also linearize the equality and inequality constraints.
        tol: constraint violation allowed at ``x_ref``.
        workers: processes for the ``2 (n + m) + 1`` independent rollouts
            (:func:`~ipcontrol.systems.parallel.step_many`; default: one per CPU,
            ``IPCONTROL_WORKERS``; 1: serial).  The model does not depend on it.
    """
    t0 = time.perf_counter()
    x_ref = system.reference_state() if x_ref is None else x_ref
    u = check_reference(system, x_ref, system.reference_input() if u_ref is None else u_ref, tol)
    x_next = system.step(x_ref, u, interval)

    def batch(jobs: list[tuple[SystemState, FloatArray]]) -> list[FloatArray]:
        return [system.difference(s, x_next) for s in step_many(system, jobs, interval, workers)]

    A, B = _centred_jacobians(system, x_ref, u, eps, project, batch)
    return _linear_model(
        system,
        A,
        B,
        x_ref,
        u,
        eps,
        constraints,
        "linearize",
        (interval, eps, project),
        t0,
        x_next=x_next,
        xdot_ref=None,
        interval=float(interval),
    )


def _no_constraints(
    n: int, m: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, tuple[str, ...], tuple[str, ...]]:
    z = np.zeros((0, n))
    return z, np.zeros((0, m)), np.zeros(0), z, np.zeros((0, m)), np.zeros(0), (), ()


def linearize_continuous(
    system: System,
    x_ref: SystemState | None = None,
    u_ref: FloatArray | None = None,
    eps: float = 1e-6,
    project: bool = True,
    constraints: bool = True,
    tol: float = 1e-6,
) -> LinearModel:
    """Continuous-time A, B: centred differences of ``ẋ = F(x, u)`` (tangent
    coordinates), with the same projected offsets as :func:`linearize`."""
    t0 = time.perf_counter()
    x_ref = system.reference_state() if x_ref is None else x_ref
    u = check_reference(system, x_ref, system.reference_input() if u_ref is None else u_ref, tol)

    def batch(jobs: list[tuple[SystemState, FloatArray]]) -> list[FloatArray]:
        return [system.derivative(x, uu) for x, uu in jobs]

    A, B = _centred_jacobians(system, x_ref, u, eps, project, batch)
    return _linear_model(
        system,
        A,
        B,
        x_ref,
        u,
        eps,
        constraints,
        "linearize_continuous",
        (eps, project),
        t0,
        x_next=None,
        xdot_ref=_ro(system.derivative(x_ref, u)),
        interval=0.0,
    )
