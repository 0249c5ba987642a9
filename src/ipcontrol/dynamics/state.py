"""One state object per tick: the constrained rigid-body dynamics of thesis §3.2.

:class:`DynamicsModel` is built once per :class:`~ipcontrol.world.World` (the
controller's model instance); :meth:`DynamicsModel.state` computes, for one
``(q, v)``, everything a policy needs -- mass matrix, bias forces, actuation map,
constraint Jacobian, centre of mass and momentum, support polygon -- and returns an
immutable :class:`DynamicsState`.  Policies receive that object and never recompute
these quantities (STYLE.md, "One state object that guarantees freshness").

Equations of motion (MuJoCo's sign convention, used throughout)::

    M(q) q̈ + c(q, v) = S τ + f_passive(q, v) + Jcᵀ λ        (generalized forces)
    Jc(q) q̈ = -J̇c(q, v) v                                    (constraints)

``c`` is ``qfrc_bias`` (Coriolis, centrifugal and gravity), ``f_passive`` is
``qfrc_passive`` (joint damping; no springs in these worlds), ``S`` (nv x nu) maps
actuator torques to generalized forces, ``λ`` are the constraint forces *exerted on
the robot by its supports* (for a foot: the force [N] and the moment about the sole
site [N·m] that the support applies to the sole, world frame).  Thesis eq. 3.1,
``M q̈ + Jcᵀ λ₃.₁ + S τ₃.₁ = RHS``, is the same equation with
``RHS = -c + f_passive``, ``λ₃.₁ = -λ`` and ``S τ₃.₁ = -S τ``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import mujoco
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.dynamics.constraints import SIDES, ConstraintSet, ConstraintValues
from ipcontrol.errors import InvalidValue, IPControlError, SimulationError
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]


class StaleStateError(IPControlError, RuntimeError):
    """A :class:`DynamicsState` was used with a ``data`` it was not computed from."""


def _ro(a: np.ndarray) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


class KKTSolution(NamedTuple):
    """Constrained accelerations and constraint forces.

    Attributes:
        qacc: generalized accelerations q̈ (nv,) [m/s², rad/s²].
        lam: constraint forces λ (nc,), ordered as :attr:`DynamicsState.constraint_names`
            [N, N·m] (exerted on the robot by its supports).
    """

    qacc: FloatArray
    lam: FloatArray


class InverseSolution(NamedTuple):
    """Torques and constraint forces that produce a given q̈ (least-torque solution).

    Attributes:
        tau: actuator torques (nu,) [N·m].
        lam: constraint forces (nc,) [N, N·m].
        force_residual: ``S τ + Jcᵀ λ - (M q̈ + c - f_passive)`` (nv,) [N, N·m]; zero
            when q̈ is achievable (the unactuated rows can be balanced by λ).
        constraint_residual: ``Jc q̈ + J̇c v`` (nc,) [m/s², rad/s²]; zero when q̈ is
            consistent with the constraints.
    """

    tau: FloatArray
    lam: FloatArray
    force_residual: FloatArray
    constraint_residual: FloatArray


@dataclass(frozen=True)
class Baumgarte:
    """Baumgarte stabilisation of the constraints: ``Jc q̈ = -J̇c v - d·Jc v - k·r``.

    Attributes:
        stiffness: k [1/s²], acting on the residual r [m, rad].
        damping: d [1/s], acting on the constraint velocity Jc v.
    """

    stiffness: float = 0.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.stiffness) and np.isfinite(self.damping)) or self.stiffness < 0 or self.damping < 0:
            raise InvalidValue(f"Baumgarte gains must be finite and >= 0, got {self.stiffness}, {self.damping}")


@dataclass(frozen=True)
class FootWrench:
    """The wrench a support applies to one sole.

    Attributes:
        side: ``"left"`` or ``"right"``.
        force_world: force [N], world frame.
        moment_world: moment about the sole site [N·m], world frame.
        force_sole: the force in the sole frame (x forward along the foot, y to its
            left, z up out of the sole) [N].
        moment_sole: the moment about the sole site in the sole frame [N·m].
        cop_sole: centre of pressure in the sole frame, on the sole's underside
            (x forward, y left) [m]; NaN where the normal force is not positive.
        cop_world: the same point in the world frame [m] (NaN likewise).
    """

    side: str
    force_world: FloatArray
    moment_world: FloatArray
    force_sole: FloatArray
    moment_sole: FloatArray
    cop_sole: FloatArray
    cop_world: FloatArray

    @property
    def normal_force(self) -> float:
        """Force along the sole normal [N] (positive when the support pushes up)."""
        return float(self.force_sole[2])


def convex_hull_2d(points: FloatArray) -> FloatArray:
    """Convex hull of planar points, counter-clockwise, without repeated end point.

    Andrew's monotone chain; collinear points are dropped."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[FloatArray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[FloatArray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


@dataclass(frozen=True, eq=False)
class DynamicsState:
    """Dynamics quantities at one ``(q, v)`` (thesis §3.2); immutable.

    All vectors are in the world frame (x lateral, towards the robot's right; y
    forward; z up) unless named otherwise; generalized coordinates follow MuJoCo's
    ``qpos``/``qvel`` layout (the free joint's angular velocity is in its body frame).
    Build with :meth:`DynamicsModel.state` or :meth:`DynamicsModel.state_from`.

    Attributes:
        time: simulation time the state was computed for [s].
        qpos: generalized positions (nq,) [m, rad, quaternion].
        qvel: generalized velocities (nv,) [m/s, rad/s].
        mass_matrix: M (nv x nv) [kg, kg·m, kg·m²], armature included.
        bias: c = ``qfrc_bias`` (nv,): Coriolis, centrifugal and gravity forces [N, N·m].
        passive: ``qfrc_passive`` (nv,): joint damping forces [N, N·m].
        actuation: S (nv x nu): generalized force per unit actuator torque.
        constraints: ``Jc``, ``J̇c·v``, residual and row names (:class:`ConstraintValues`).
        foot_rows: the rows of each foot in the constraint set.
        com: humanoid (pelvis subtree) centre of mass [m].
        com_vel: its velocity [m/s].
        com_jacobian: d com / d v (3 x nv) [m per unit of v].
        com_jdot_v: ``J̇_com·v`` (3,) [m/s²]: the CoM acceleration is
            ``com_jacobian @ q̈ + com_jdot_v``.
        system_com: centre of mass of everything that moves (robot and props) [m].
        system_com_vel: its velocity [m/s].
        system_com_jacobian: its Jacobian (3 x nv).
        humanoid_mass, system_mass: masses [kg].
        momentum_matrix: centroidal momentum matrix of the humanoid (6 x nv): rows
            0-2 give its linear momentum [kg·m/s], rows 3-5 its angular momentum about
            its centre of mass [kg·m²/s], both with world-frame axes.
        momentum: ``momentum_matrix @ qvel`` (6,).
        sole_pos: sole site positions [m] (side → (3,)).
        sole_mat: sole frames (side → 3x3, columns = sole x, y, z in world).
        support_corners: corners of the two sole rectangles (8 x 3) [m], left first,
            each foot counter-clockwise seen from above the sole.
        kinetic_energy: ½ vᵀ M v [J].
        potential_energy: gravitational potential energy, -Σ mᵢ g·xᵢ [J].
        gravity: gravity vector [m/s²].
    """

    time: float
    qpos: FloatArray
    qvel: FloatArray
    mass_matrix: FloatArray
    bias: FloatArray
    passive: FloatArray
    actuation: FloatArray
    constraints: ConstraintValues
    foot_rows: dict[str, slice]
    com: FloatArray
    com_vel: FloatArray
    com_jacobian: FloatArray
    system_com: FloatArray
    system_com_vel: FloatArray
    system_com_jacobian: FloatArray
    humanoid_mass: float
    system_mass: float
    momentum_matrix: FloatArray
    momentum: FloatArray
    sole_pos: dict[str, FloatArray]
    sole_mat: dict[str, FloatArray]
    support_corners: FloatArray
    kinetic_energy: float
    potential_energy: float
    gravity: FloatArray
    holonomic: NDArray[np.bool_] = field(repr=False)
    _model: DynamicsModel | None = field(default=None, repr=False, compare=False)
    _cache: dict[str, FloatArray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def com_jdot_v(self) -> FloatArray:
        """``J̇_com·v`` (3,) [m/s²]: the CoM acceleration is
        ``com_jacobian @ q̈ + com_jdot_v``.  Computed on first use (it costs one
        ``mj_jacDot`` per body), then cached with the state."""
        if "com_jdot_v" not in self._cache:
            if self._model is None:
                raise InvalidValue("this DynamicsState was built without its model; com_jdot_v is unavailable")
            self._cache["com_jdot_v"] = _ro(self._model.com_jdot_v(self.qpos, self.qvel))
        return self._cache["com_jdot_v"]

    # ------------------------------------------------------------------ shapes
    @property
    def nv(self) -> int:
        return int(self.qvel.shape[0])

    @property
    def nu(self) -> int:
        return int(self.actuation.shape[1])

    @property
    def nc(self) -> int:
        """Number of constraint rows."""
        return int(self.constraints.jacobian.shape[0])

    @property
    def jc(self) -> FloatArray:
        """``Jc`` (nc x nv)."""
        return self.constraints.jacobian

    @property
    def jdot_v(self) -> FloatArray:
        """``J̇c·v`` (nc,) [m/s², rad/s²]."""
        return self.constraints.jdot_v

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return self.constraints.names

    @property
    def constraint_velocity(self) -> FloatArray:
        """``Jc·v`` (nc,) [m/s, rad/s]."""
        return self.constraints.jacobian @ self.qvel

    @property
    def total_energy(self) -> float:
        """Kinetic plus gravitational potential energy [J]."""
        return self.kinetic_energy + self.potential_energy

    # ------------------------------------------------------------------ freshness
    def is_fresh(self, data: mujoco.MjData) -> bool:
        """Whether ``data`` holds the time, qpos and qvel this state was computed from."""
        return (
            float(data.time) == self.time
            and np.array_equal(data.qpos, self.qpos)
            and np.array_equal(data.qvel, self.qvel)
        )

    def require_fresh(self, data: mujoco.MjData) -> None:
        """Raise :class:`StaleStateError` unless :meth:`is_fresh`."""
        if self.is_fresh(data):
            return
        stale = [
            name
            for name, same in (
                ("time", float(data.time) == self.time),
                ("qpos", np.array_equal(data.qpos, self.qpos)),
                ("qvel", np.array_equal(data.qvel, self.qvel)),
            )
            if not same
        ]
        raise StaleStateError(
            f"DynamicsState computed at t={self.time:.6g} s is stale for data at t={float(data.time):.6g} s "
            f"({', '.join(stale)} differ); compute a new one with DynamicsModel.state_from(data)"
        )

    # ------------------------------------------------------------------ KKT system
    @cached_property
    def _mass_cho(self) -> tuple[FloatArray, bool]:
        return scipy.linalg.cho_factor(self.mass_matrix, lower=True, check_finite=False)  # type: ignore[no-any-return]

    @cached_property
    def _minv_jt(self) -> FloatArray:
        """M⁻¹ Jcᵀ (nv x nc)."""
        return scipy.linalg.cho_solve(self._mass_cho, self.jc.T, check_finite=False)  # type: ignore[no-any-return]

    @cached_property
    def constraint_inverse_inertia(self) -> FloatArray:
        """``Jc M⁻¹ Jcᵀ`` (nc x nc): the inverse inertia seen by the constraints."""
        A = self.jc @ self._minv_jt
        return 0.5 * (A + A.T)  # type: ignore[no-any-return]

    @cached_property
    def _delassus_cho(self) -> tuple[FloatArray, bool]:
        try:
            return scipy.linalg.cho_factor(self.constraint_inverse_inertia, lower=True, check_finite=False)  # type: ignore[no-any-return]
        except np.linalg.LinAlgError as exc:
            raise SimulationError(
                f"the constraint Jacobian is rank deficient at t={self.time:.6g} s (Jc M⁻¹ Jcᵀ is singular); "
                "the configuration is kinematically singular for the task's constraints"
            ) from exc

    def mass_solve(self, rhs: FloatArray) -> FloatArray:
        """``M⁻¹ rhs`` using the cached Cholesky factor of M."""
        return scipy.linalg.cho_solve(self._mass_cho, np.asarray(rhs, dtype=float), check_finite=False)  # type: ignore[no-any-return]

    def generalized_force(self, tau: FloatArray) -> FloatArray:
        """``S τ + f_passive - c`` (nv,) [N, N·m] for actuator torques ``tau`` [N·m]."""
        tau = self._check_tau(tau)
        return self.actuation @ tau + self.passive - self.bias  # type: ignore[no-any-return]

    def solve_kkt(self, force: FloatArray, constraint_accel: FloatArray) -> KKTSolution:
        """Solve ``[[M, -Jcᵀ], [Jc, 0]] [q̈; λ] = [force; constraint_accel]``.

        Schur complement on the cached Cholesky factors of M and ``Jc M⁻¹ Jcᵀ``:
        ``λ = (Jc M⁻¹ Jcᵀ)⁻¹ (a_c - Jc M⁻¹ f)``, ``q̈ = M⁻¹ (f + Jcᵀ λ)``.

        Args:
            force: generalized force f (nv,) [N, N·m].
            constraint_accel: prescribed ``Jc q̈`` (nc,) [m/s², rad/s²].
        """
        f = np.asarray(force, dtype=float)
        ac = np.asarray(constraint_accel, dtype=float)
        if f.shape != (self.nv,) or ac.shape != (self.nc,):
            raise InvalidValue(
                f"expected force ({self.nv},) and constraint_accel ({self.nc},), got {f.shape}, {ac.shape}"
            )
        a0 = self.mass_solve(f)
        lam = (
            scipy.linalg.cho_solve(self._delassus_cho, ac - self.jc @ a0, check_finite=False)
            if self.nc
            else np.zeros(0)
        )
        qacc = a0 + self._minv_jt @ lam
        return KKTSolution(qacc, lam)

    def forward(self, tau: FloatArray, baumgarte: Baumgarte | None = None) -> KKTSolution:
        """Constrained forward dynamics (eq. 3.1): q̈ and λ for actuator torques ``tau``.

        Args:
            tau: actuator torques (nu,) [N·m].
            baumgarte: optional drift stabilisation (default: none, ``Jc q̈ = -J̇c v``).
        """
        accel = -self.jdot_v
        if baumgarte is not None:
            accel = (
                accel - baumgarte.damping * self.constraint_velocity - baumgarte.stiffness * self.constraints.residual
            )
        return self.solve_kkt(self.generalized_force(tau), accel)

    def inverse(self, qacc: FloatArray, lam: FloatArray) -> FloatArray:
        """Inverse dynamics: the actuation force ``S τ = M q̈ + c - f_passive - Jcᵀ λ`` (nv,)."""
        qacc = np.asarray(qacc, dtype=float)
        lam = np.asarray(lam, dtype=float)
        if qacc.shape != (self.nv,) or lam.shape != (self.nc,):
            raise InvalidValue(f"expected qacc ({self.nv},) and lam ({self.nc},), got {qacc.shape}, {lam.shape}")
        return self.mass_matrix @ qacc + self.bias - self.passive - self.jc.T @ lam  # type: ignore[no-any-return]

    @cached_property
    def _inverse_basis(self) -> tuple[FloatArray, FloatArray]:
        A = np.hstack([self.actuation, self.jc.T])
        return A, scipy.linalg.null_space(A)

    def solve_inverse(self, qacc: FloatArray) -> InverseSolution:
        """Torques and constraint forces producing ``qacc``: the least-squares solution
        of ``S τ + Jcᵀ λ = M q̈ + c - f_passive`` with the smallest ``‖τ‖``.

        The residuals report how far ``qacc`` is from achievable and from consistent
        with the constraints (both zero for a ``qacc`` from :meth:`forward`)."""
        qacc = np.asarray(qacc, dtype=float)
        if qacc.shape != (self.nv,):
            raise InvalidValue(f"expected qacc ({self.nv},), got {qacc.shape}")
        b = self.mass_matrix @ qacc + self.bias - self.passive
        A, N = self._inverse_basis
        x0 = np.linalg.lstsq(A, b, rcond=None)[0]
        nu = self.nu
        if N.shape[1]:
            z = np.linalg.lstsq(N[:nu], -x0[:nu], rcond=None)[0]
            x = x0 + N @ z
        else:
            x = x0
        return InverseSolution(
            tau=x[:nu],
            lam=x[nu:],
            force_residual=A @ x - b,
            constraint_residual=self.jc @ qacc + self.jdot_v,
        )

    # ------------------------------------------------------------------ contact wrenches
    def foot_wrench(self, lam: FloatArray, side: str) -> FootWrench:
        """The wrench the support applies to one sole, from constraint forces ``lam``."""
        lam = np.asarray(lam, dtype=float)
        if lam.shape != (self.nc,):
            raise InvalidValue(f"expected lam ({self.nc},), got {lam.shape}")
        if side not in self.foot_rows:
            raise InvalidValue(f"unknown side {side!r}; valid choices: {', '.join(self.foot_rows)}")
        w = lam[self.foot_rows[side]]
        f, m = w[:3].copy(), w[3:].copy()
        R = self.sole_mat[side]
        fs, ms = R.T @ f, R.T @ m
        if fs[2] > 0:
            cop_sole = np.array([-ms[1] / fs[2], ms[0] / fs[2]])
            cop_world = self.sole_pos[side] + R[:, :2] @ cop_sole
        else:
            cop_sole = np.full(2, np.nan)
            cop_world = np.full(3, np.nan)
        return FootWrench(side, _ro(f), _ro(m), _ro(fs), _ro(ms), _ro(cop_sole), _ro(cop_world))

    def foot_wrenches(self, lam: FloatArray) -> dict[str, FootWrench]:
        """Both feet's wrenches (see :meth:`foot_wrench`)."""
        return {side: self.foot_wrench(lam, side) for side in SIDES}

    @property
    def support_plane(self) -> tuple[FloatArray, FloatArray]:
        """A point [m] and unit normal of the plane of the soles (their mean)."""
        point = 0.5 * (self.sole_pos["left"] + self.sole_pos["right"])
        normal = self.sole_mat["left"][:, 2] + self.sole_mat["right"][:, 2]
        return point, normal / np.linalg.norm(normal)

    def center_of_pressure(self, lam: FloatArray) -> FloatArray:
        """Centre of pressure of both feet together on the soles' plane (world) [m].

        The point of the plane (:attr:`support_plane`) about which the total foot
        wrench has no moment parallel to the plane; NaN when the total normal force
        is not positive."""
        o, n = self.support_plane
        total_f = np.zeros(3)
        total_m = np.zeros(3)
        for side in SIDES:
            w = self.foot_wrench(lam, side)
            total_f += w.force_world
            total_m += w.moment_world + np.cross(self.sole_pos[side] - o, w.force_world)
        fn = float(total_f @ n)
        if fn <= 0:
            return np.full(3, np.nan)
        return o + np.cross(n, total_m) / fn  # type: ignore[no-any-return]

    def momentum_rate(self, lam: FloatArray) -> FloatArray:
        """Rate of change of the humanoid's centroidal momentum (6,) [N, N·m] caused by
        gravity and the foot wrenches in ``lam`` (its only external forces):
        ``[m g + Σ fᵢ ; Σ (pᵢ - com) × fᵢ + mᵢ]``; equals ``d/dt momentum`` for the
        ``lam`` of :meth:`forward`."""
        out = np.zeros(6)
        out[:3] = self.humanoid_mass * self.gravity
        for side in SIDES:
            w = self.foot_wrench(lam, side)
            out[:3] += w.force_world
            out[3:] += w.moment_world + np.cross(self.sole_pos[side] - self.com, w.force_world)
        return out

    @property
    def support_hull_xy(self) -> FloatArray:
        """Support polygon: convex hull of both soles' corners projected on the
        horizontal plane (k x 2, counter-clockwise) [m]."""
        return convex_hull_2d(self.support_corners[:, :2])

    # ------------------------------------------------------------------ checks
    def _check_tau(self, tau: FloatArray) -> FloatArray:
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.nu,):
            raise InvalidValue(f"expected tau of shape ({self.nu},), got {tau.shape}")
        return tau


class DynamicsModel:
    """The dynamics of one world instance; builds a :class:`DynamicsState` per tick.

    Owns a scratch ``MjData``: :meth:`state` writes ``(q, v)`` into it and runs
    MuJoCo's position and velocity stages there, so the caller's data (e.g. the
    plant's) is never touched.

    Args:
        world: the world whose model is the controller's model of the robot.
        constraints: the constraint set; default :meth:`ConstraintSet.for_world`.
    """

    def __init__(self, world: World, constraints: ConstraintSet | None = None) -> None:
        self.world = world
        self.model = world.model
        self.constraints = constraints if constraints is not None else ConstraintSet.for_world(world)
        if self.constraints.nv != self.model.nv:
            raise InvalidValue(f"constraint set has nv={self.constraints.nv}, the world nv={self.model.nv}")
        self.data = mujoco.MjData(self.model)
        self._lazy_data = mujoco.MjData(self.model)
        m = self.model
        self.pelvis = int(m.body("pelvis").id)
        self.humanoid_bodies = world.humanoid_body_ids()
        self.sole_half_size = world.sole_half_size
        # S from the actuator transmissions (joint motors: constant).
        self.data.qpos[:] = world.stance_qpos()
        mujoco.mj_fwdPosition(m, self.data)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment, self.data.actuator_moment, self.data.moment_rownnz, self.data.moment_rowadr, self.data.moment_colind
        )
        self.actuation = _ro(moment.T)
        self._moving_bodies = np.array([b for b in range(1, m.nbody) if m.body_mass[b] > 0], dtype=int)

    def state_from(self, data: mujoco.MjData) -> DynamicsState:
        """The state at ``data``'s time, qpos and qvel (``data`` is only read)."""
        return self.state(np.asarray(data.qpos), np.asarray(data.qvel), float(data.time))

    def state(self, qpos: FloatArray, qvel: FloatArray, time: float = 0.0) -> DynamicsState:
        """Compute the dynamics quantities at ``(qpos, qvel)``.

        Args:
            qpos: generalized positions (nq,).
            qvel: generalized velocities (nv,).
            time: the time to record [s] (for :meth:`DynamicsState.is_fresh`).
        """
        m, d = self.model, self.data
        qpos = np.asarray(qpos, dtype=float)
        qvel = np.asarray(qvel, dtype=float)
        if qpos.shape != (m.nq,) or qvel.shape != (m.nv,):
            raise InvalidValue(f"expected qpos ({m.nq},) and qvel ({m.nv},), got {qpos.shape}, {qvel.shape}")
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
            raise InvalidValue("qpos and qvel must be finite")
        d.time = time
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        nv = m.nv
        M = np.zeros((nv, nv))
        mujoco.mj_fullM(m, d, M)
        cv = self.constraints.evaluate(m, d)

        com_jac = np.zeros((3, nv))
        mujoco.mj_jacSubtreeCom(m, d, com_jac, self.pelvis)
        sys_jac = np.zeros((3, nv))
        mujoco.mj_jacSubtreeCom(m, d, sys_jac, 0)
        com = d.subtree_com[self.pelvis].copy()
        humanoid_mass = float(m.body_subtreemass[self.pelvis])
        system_mass = float(m.body_subtreemass[0])

        # Centroidal momentum matrix of the humanoid: linear rows m·J_com, angular
        # rows MuJoCo's subtree angular-momentum matrix about the subtree CoM.
        A = np.empty((6, nv))
        A[:3] = humanoid_mass * com_jac
        mujoco.mj_angmomMat(m, d, A[3:], self.pelvis)

        g = np.array(m.opt.gravity, dtype=float)
        potential = -float(np.sum(m.body_mass[self._moving_bodies] * (d.xipos[self._moving_bodies] @ g)))
        kinetic = 0.5 * float(qvel @ M @ qvel)

        sole_pos: dict[str, FloatArray] = {}
        sole_mat: dict[str, FloatArray] = {}
        corners = []
        hx, hy = self.sole_half_size
        for side in SIDES:
            site = self.world.sole_sites[side]
            p = d.site_xpos[site].copy()
            R = d.site_xmat[site].reshape(3, 3).copy()
            sole_pos[side] = _ro(p)
            sole_mat[side] = _ro(R)
            for cx, cy in ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)):
                corners.append(p + R @ np.array([cx, cy, 0.0]))

        return DynamicsState(
            time=float(time),
            qpos=_ro(qpos),
            qvel=_ro(qvel),
            mass_matrix=_ro(M),
            bias=_ro(d.qfrc_bias),
            passive=_ro(d.qfrc_passive),
            actuation=self.actuation,
            constraints=cv,
            foot_rows=dict(self.constraints.foot_rows),
            com=_ro(com),
            com_vel=_ro(com_jac @ qvel),
            com_jacobian=_ro(com_jac),
            system_com=_ro(d.subtree_com[0]),
            system_com_vel=_ro(sys_jac @ qvel),
            system_com_jacobian=_ro(sys_jac),
            humanoid_mass=humanoid_mass,
            system_mass=system_mass,
            momentum_matrix=_ro(A),
            momentum=_ro(A @ qvel),
            sole_pos=sole_pos,
            sole_mat=sole_mat,
            support_corners=_ro(np.array(corners)),
            kinetic_energy=kinetic,
            potential_energy=potential,
            gravity=_ro(g),
            holonomic=self.constraints.holonomic,
            _model=self,
        )

    def com_jdot_v(self, qpos: FloatArray, qvel: FloatArray) -> FloatArray:
        """``J̇_com·v`` of the humanoid at ``(qpos, qvel)`` [m/s²] (a second scratch
        MjData, so a state's lazy evaluation never disturbs the main one)."""
        m = self.model
        d = self._lazy_data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        jdot = np.zeros((3, m.nv))
        out = np.zeros(3)
        for b in self.humanoid_bodies:
            mujoco.mj_jacDot(m, d, jdot, None, d.xipos[b], int(b))
            out += m.body_mass[b] * (jdot @ qvel)
        return out / float(m.body_subtreemass[self.pelvis])
