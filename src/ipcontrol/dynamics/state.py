"""The per-tick state of the constrained rigid-body dynamics (thesis §3.2, eq. 3.1).

:class:`~ipcontrol.dynamics.model.DynamicsModel` is built once per
:class:`~ipcontrol.world.World` (the controller's model instance);
:meth:`DynamicsModel.state <ipcontrol.dynamics.model.DynamicsModel.state>` starts a
tick at one ``(q, v)`` and returns its :class:`DynamicsState`.  The state runs
MuJoCo's position and velocity stages once (kinematics, CoM, the composite rigid
body mass matrix and its factorization, passive and bias forces) and computes every
other quantity -- dense mass matrix, constraint rows, CoM and momentum, support
polygon, KKT solves -- on first access, then keeps it for the tick.  A policy reads
what it needs from that one object and never recomputes it (STYLE.md, "One state
object that guarantees freshness").  A state stays valid after later ticks: a
quantity first read then is computed from the state's own ``(q, v)`` (the same
MuJoCo calls on the same inputs, so the same values).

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

Two evaluations of the constraints are kept, equal to rounding (≈ 1e-16,
``tests/test_dynamics_state.py``): :attr:`DynamicsState.jc`/:attr:`DynamicsState.jdot_v`,
the rows written straight from ``mj_jac``/``mj_jacDot`` (what the controllers read each
tick), and :attr:`DynamicsState.constraints`, :meth:`ConstraintSet.evaluate
<ipcontrol.dynamics.constraints.ConstraintSet.evaluate>` with the position residual
(what the KKT solves, the integrators and the models use).  Likewise
:meth:`DynamicsState.mass_solve` (dense Cholesky factor, KKT solves) and
:meth:`DynamicsState.mass_solve_rows` (MuJoCo's sparse factor, the controllers).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.dynamics.constraints import SIDES, ConstraintValues, cross3
from ipcontrol.dynamics.records import (
    Baumgarte,
    FootWrench,
    InverseSolution,
    KKTSolution,
    StaleStateError,
    _lazy,
    convex_hull_2d,
)
from ipcontrol.errors import InvalidValue, SimulationError

if TYPE_CHECKING:
    from ipcontrol.dynamics.kinematics import StateKinematics
    from ipcontrol.dynamics.model import DynamicsModel, _Views

FloatArray = NDArray[np.float64]

__all__ = [
    "Baumgarte",
    "DynamicsState",
    "FootWrench",
    "InverseSolution",
    "KKTSolution",
    "StaleStateError",
    "convex_hull_2d",
]

_F64 = np.dtype(np.float64)


def _frozen(a: FloatArray) -> FloatArray:
    """``a`` itself, made read-only (a fresh array the state owns)."""
    a.setflags(write=False)
    return a


def _ro(a: np.ndarray) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


class DynamicsState:
    """Dynamics quantities at one ``(q, v)`` (thesis §3.2): one control tick.

    Built by :meth:`DynamicsModel.state <ipcontrol.dynamics.model.DynamicsModel.state>`
    (or ``state_from``).  Every quantity below is computed on first access and kept
    (see the module docstring); none may be written.  The arrays every controller reads
    each tick (:attr:`qpos`, :attr:`qvel`, :attr:`mass_matrix`, :attr:`bias`,
    :attr:`passive`, :attr:`jc`, :attr:`jdot_v`, :attr:`sole_positions`,
    :attr:`sole_frames`) are fresh arrays the state owns, not flagged read-only (the
    flag costs ≈ 7 µs a tick, mostly in numba's argument checks of the compiled
    kernels they are handed to); the others are read-only.

    All vectors are in the world frame (x lateral, towards the robot's right; y
    forward; z up) unless named otherwise; generalized coordinates follow MuJoCo's
    ``qpos``/``qvel`` layout (the free joint's angular velocity is in its body frame).

    Attributes:
        time: simulation time the state was computed for [s].
        qpos: generalized positions (nq,) [m, rad, quaternion].
        qvel: generalized velocities (nv,) [m/s, rad/s].
        tick: serial number of the tick in its model.
        model: the :class:`~ipcontrol.dynamics.model.DynamicsModel` that built it.
        actuation: S (nv x nu): generalized force per unit actuator torque.
        foot_rows: the rows of each foot in the constraint set.
        holonomic: which constraint rows are position-level (nc,).
        humanoid_mass, system_mass: masses [kg] (the humanoid, everything that moves).
        gravity: gravity vector [m/s²].

    Computed on first access (properties): :attr:`mass_matrix`, :attr:`bias`,
    :attr:`passive`, :attr:`jc`, :attr:`jdot_v`, :attr:`constraints`,
    :attr:`sole_pos`/:attr:`sole_mat` (and their arrays :attr:`sole_positions`,
    :attr:`sole_frames`), :attr:`support_corners`, :attr:`com`, :attr:`com_vel`,
    :attr:`com_jacobian`, :attr:`com_jdot_v`, :attr:`system_com`,
    :attr:`system_com_vel`, :attr:`system_com_jacobian`, :attr:`momentum_matrix`,
    :attr:`momentum`, :attr:`kinetic_energy`, :attr:`potential_energy`.
    """

    def __init__(
        self,
        model: DynamicsModel,
        time: float,
        qpos: FloatArray,
        qvel: FloatArray,
        tick: int,
        views: _Views,
        kinematics: StateKinematics | None = None,
    ) -> None:
        self.model = model
        self.time = time
        self.qpos = qpos
        self.qvel = qvel
        self.tick = tick
        self._views = views
        self._kinematics = kinematics
        self._stamp = None if kinematics is None else kinematics.stamp
        self.actuation = model.actuation
        self.foot_rows = model.foot_rows
        self.holonomic = model.constraints.holonomic
        self.humanoid_mass = model.humanoid_mass
        self.system_mass = model.system_mass
        self.gravity = model.gravity

    def __repr__(self) -> str:
        return f"DynamicsState(time={self.time!r}, tick={self.tick}, nv={self.nv}, nc={self.nc})"

    # ------------------------------------------------------------------ the tick's MjData
    def _v(self) -> _Views:
        """The views of an ``MjData`` whose position and velocity stages are this state's: the
        tick's own while no later tick has been computed (and, on the estimator's
        shared kinematics, while those are unchanged), else the model's spare data
        with the stages rerun at this state's ``(q, v)``."""
        model = self.model
        if model._tick == self.tick and (self._kinematics is None or self._kinematics.stamp is self._stamp):
            return self._views
        return model._restage(self)

    def is_current(self) -> bool:
        """Whether this is its model's latest tick (and, on the estimator's shared
        kinematics, those have not been rewritten since): :attr:`data` is then the
        tick's own ``MjData``; otherwise quantities first read now are recomputed
        from ``(q, v)``."""
        return self.model._tick == self.tick and (self._kinematics is None or self._kinematics.stamp is self._stamp)

    @property
    def data(self) -> mujoco.MjData:
        """An ``MjData`` holding this state's kinematics, ``cvel``, ``qM`` and its
        factor, ``qfrc_bias`` and ``qfrc_passive`` (the tick's own while
        :meth:`is_current`), for consumers that reuse them (e.g. feature
        evaluation).  Read-only for consumers; valid until the next tick."""
        return self._v().data

    # ------------------------------------------------------------------ stages
    def _stage_outputs(self) -> None:
        """M, c, f_passive and the sole frames: read out of the stages together, on
        the first access of any of them (every controller reads them all)."""
        views = self._v()
        M = np.empty(self.model._mshape)
        mujoco.mj_fullM(self.model.model, views.data, M)
        sites = self.model._sites
        bias = views.qfrc_bias.copy()
        passive = views.qfrc_passive.copy()
        pos = views.site_xpos.take(sites, 0)
        mat = views.site_xmat.take(sites, 0)
        d = self.__dict__
        d["mass_matrix"], d["bias"], d["passive"], d["sole_positions"], d["sole_frames"] = M, bias, passive, pos, mat

    @_lazy
    def mass_matrix(self) -> FloatArray:
        """M (nv x nv) [kg, kg·m, kg·m²], armature included (``mj_fullM``)."""
        self._stage_outputs()
        return self.__dict__["mass_matrix"]  # type: ignore[no-any-return]

    @_lazy
    def bias(self) -> FloatArray:
        """c = ``qfrc_bias`` (nv,): Coriolis, centrifugal and gravity forces [N, N·m]."""
        self._stage_outputs()
        return self.__dict__["bias"]  # type: ignore[no-any-return]

    @_lazy
    def passive(self) -> FloatArray:
        """``qfrc_passive`` (nv,): joint damping forces [N, N·m]."""
        self._stage_outputs()
        return self.__dict__["passive"]  # type: ignore[no-any-return]

    def mass_solve_rows(self, rows: FloatArray) -> FloatArray:
        """``M⁻¹ x`` for each row ``x`` of ``rows`` (k x nv, or one vector (nv,)) with
        MuJoCo's sparse factorization of M (``mj_solveM``): ``(M⁻¹ rowsᵀ)ᵀ``."""
        d = self._v().data
        if rows.ndim == 2 and rows.dtype is _F64 and rows.flags.c_contiguous:
            out = np.empty(rows.shape)
            mujoco.mj_solveM(self.model.model, d, out, rows)
            return out
        x = np.ascontiguousarray(rows, dtype=float)
        out = np.empty_like(x)
        mujoco.mj_solveM(self.model.model, d, out.reshape(-1, x.shape[-1]), x.reshape(-1, x.shape[-1]))
        return out

    # ------------------------------------------------------------------ constraints
    @_lazy
    def jc(self) -> FloatArray:
        """``Jc`` (nc x nv), rows as :attr:`constraint_names` (written straight from
        ``mj_jac``; the same values as ``constraints.jacobian``)."""
        self.model._rows(self)
        return self.__dict__["jc"]  # type: ignore[no-any-return]

    @_lazy
    def jdot_v(self) -> FloatArray:
        """``J̇c·v`` (nc,) [m/s², rad/s²] (from ``mj_jacDot``; equal to
        ``constraints.jdot_v`` to rounding)."""
        self.model._rows(self)
        return self.__dict__["jdot_v"]  # type: ignore[no-any-return]

    @_lazy
    def constraints(self) -> ConstraintValues:
        """``Jc``, ``J̇c·v``, residual and row names by :meth:`ConstraintSet.evaluate
        <ipcontrol.dynamics.constraints.ConstraintSet.evaluate>` (the KKT solves use it)."""
        return self.model.constraints.evaluate(self.model.model, self._v().data)

    # ------------------------------------------------------------------ soles and support
    @_lazy
    def sole_positions(self) -> FloatArray:
        """Sole site positions, ``(2, 3)``, left then right [m]."""
        self._stage_outputs()
        return self.__dict__["sole_positions"]  # type: ignore[no-any-return]

    @_lazy
    def sole_frames(self) -> FloatArray:
        """Sole frames, ``(2, 3, 3)``, left then right (columns: sole x, y, z in world)."""
        self._stage_outputs()
        return self.__dict__["sole_frames"]  # type: ignore[no-any-return]

    @_lazy
    def sole_pos(self) -> dict[str, FloatArray]:
        """Sole site positions [m] (side → (3,))."""
        p = self.sole_positions
        return {"left": p[0], "right": p[1]}

    @_lazy
    def sole_mat(self) -> dict[str, FloatArray]:
        """Sole frames (side → 3x3, columns = sole x, y, z in world)."""
        R = self.sole_frames
        return {"left": R[0], "right": R[1]}

    @_lazy
    def support_corners(self) -> FloatArray:
        """Corners of the two sole rectangles (8 x 3) [m], left first, each foot
        counter-clockwise seen from above the sole: ``p + R [cx, cy, 0]``."""
        corners = np.matmul(self.model._corner_offsets, self.sole_frames.transpose(0, 2, 1))
        corners += self.sole_positions[:, None, :]
        return _frozen(corners.reshape(8, 3))

    @_lazy
    def support_plane(self) -> tuple[FloatArray, FloatArray]:
        """A point [m] and unit normal of the plane of the soles (their mean)."""
        sp, sm = self.sole_positions, self.sole_frames
        point = 0.5 * (sp[0] + sp[1])
        normal = sm[0][:, 2] + sm[1][:, 2]
        n0, n1, n2 = normal.tolist()
        return _frozen(point), _frozen(normal / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2))

    @property
    def support_hull_xy(self) -> FloatArray:
        """Support polygon: convex hull of both soles' corners projected on the
        horizontal plane (k x 2, counter-clockwise) [m]."""
        return convex_hull_2d(self.support_corners[:, :2])

    # ------------------------------------------------------------------ centre of mass, momentum
    @_lazy
    def com(self) -> FloatArray:
        """Humanoid (pelvis subtree) centre of mass [m]."""
        return _frozen(self._v().subtree_com[self.model.pelvis].copy())

    @_lazy
    def com_jacobian(self) -> FloatArray:
        """d com / d v (3 x nv) [m per unit of v]."""
        jac = np.zeros((3, self.nv))
        mujoco.mj_jacSubtreeCom(self.model.model, self._v().data, jac, self.model.pelvis)
        return _frozen(jac)

    @_lazy
    def com_vel(self) -> FloatArray:
        """Velocity of :attr:`com` [m/s]."""
        return _frozen(self.com_jacobian @ self.qvel)

    @_lazy
    def com_jdot_v(self) -> FloatArray:
        """``J̇_com·v`` (3,) [m/s²]: the CoM acceleration is ``com_jacobian @ q̈ +
        com_jdot_v`` (one ``mj_jacDot`` per humanoid body)."""
        m, d = self.model.model, self._v().data
        jdot = np.zeros((3, m.nv))
        out = np.zeros(3)
        qvel = self.qvel
        for b in self.model.humanoid_bodies:
            mujoco.mj_jacDot(m, d, jdot, None, d.xipos[b], int(b))
            out += m.body_mass[b] * (jdot @ qvel)
        return _frozen(out / self.humanoid_mass)

    @_lazy
    def system_com(self) -> FloatArray:
        """Centre of mass of everything that moves (robot and props) [m]."""
        return _ro(self._v().subtree_com[0])

    @_lazy
    def system_com_jacobian(self) -> FloatArray:
        """Jacobian of :attr:`system_com` (3 x nv)."""
        jac = np.zeros((3, self.nv))
        mujoco.mj_jacSubtreeCom(self.model.model, self._v().data, jac, 0)
        return _frozen(jac)

    @_lazy
    def system_com_vel(self) -> FloatArray:
        """Velocity of :attr:`system_com` [m/s]."""
        return _frozen(self.system_com_jacobian @ self.qvel)

    @_lazy
    def momentum_matrix(self) -> FloatArray:
        """Centroidal momentum matrix of the humanoid (6 x nv): rows 0-2 give its
        linear momentum [kg·m/s] (``m·J_com``), rows 3-5 its angular momentum about
        its centre of mass [kg·m²/s] (``mj_angmomMat``), both with world-frame axes."""
        A = np.empty((6, self.nv))
        A[:3] = self.humanoid_mass * self.com_jacobian
        mujoco.mj_angmomMat(self.model.model, self._v().data, A[3:], self.model.pelvis)
        return _frozen(A)

    @_lazy
    def momentum(self) -> FloatArray:
        """``momentum_matrix @ qvel`` (6,)."""
        return _frozen(self.momentum_matrix @ self.qvel)

    @_lazy
    def kinetic_energy(self) -> float:
        """½ vᵀ M v [J]."""
        return 0.5 * float(self.qvel @ self.mass_matrix @ self.qvel)

    @_lazy
    def potential_energy(self) -> float:
        """Gravitational potential energy, -Σ mᵢ g·xᵢ [J]."""
        model = self.model
        b = model._moving_bodies
        xipos = self._v().data.xipos
        return -float(np.sum(model.model.body_mass[b] * (xipos[b] @ self.gravity)))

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
        return self.model.nc

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return self.model.constraints.names

    @property
    def constraint_velocity(self) -> FloatArray:
        """``Jc·v`` (nc,) [m/s, rad/s]."""
        return self.constraints.jacobian @ self.qvel  # type: ignore[no-any-return]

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
    @_lazy
    def _mass_cho(self) -> tuple[FloatArray, bool]:
        return scipy.linalg.cho_factor(self.mass_matrix, lower=True, check_finite=False)  # type: ignore[no-any-return]

    @_lazy
    def _minv_jt(self) -> FloatArray:
        """M⁻¹ Jcᵀ (nv x nc)."""
        return scipy.linalg.cho_solve(self._mass_cho, self.constraints.jacobian.T, check_finite=False)  # type: ignore[no-any-return]

    @_lazy
    def constraint_inverse_inertia(self) -> FloatArray:
        """``Jc M⁻¹ Jcᵀ`` (nc x nc): the inverse inertia seen by the constraints."""
        A = self.constraints.jacobian @ self._minv_jt
        return 0.5 * (A + A.T)  # type: ignore[no-any-return]

    @_lazy
    def _delassus_cho(self) -> tuple[FloatArray, bool]:
        try:
            return scipy.linalg.cho_factor(self.constraint_inverse_inertia, lower=True, check_finite=False)  # type: ignore[no-any-return]
        except np.linalg.LinAlgError as exc:
            raise SimulationError(
                f"the constraint Jacobian is rank deficient at t={self.time:.6g} s (Jc M⁻¹ Jcᵀ is singular); "
                "the configuration is kinematically singular for the task's constraints"
            ) from exc

    def mass_solve(self, rhs: FloatArray) -> FloatArray:
        """``M⁻¹ rhs`` (rhs (nv,) or (nv x k)) with the dense Cholesky factor of M
        that the KKT solves use (see also :meth:`mass_solve_rows`)."""
        return scipy.linalg.cho_solve(self._mass_cho, np.asarray(rhs, dtype=float), check_finite=False)  # type: ignore[no-any-return]

    def generalized_force(self, tau: FloatArray) -> FloatArray:
        """``S τ + f_passive - c`` (nv,) [N, N·m] for actuator torques ``tau`` [N·m]."""
        tau = self._check_tau(tau)
        return self.actuation @ tau + self.passive - self.bias  # type: ignore[no-any-return]

    def solve_kkt(self, force: FloatArray, constraint_accel: FloatArray) -> KKTSolution:
        """Solve ``[[M, -Jcᵀ], [Jc, 0]] [q̈; λ] = [force; constraint_accel]`` (``Jc`` of :attr:`constraints`).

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
            scipy.linalg.cho_solve(self._delassus_cho, ac - self.constraints.jacobian @ a0, check_finite=False)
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
        accel = -self.constraints.jdot_v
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
        return self.mass_matrix @ qacc + self.bias - self.passive - self.constraints.jacobian.T @ lam  # type: ignore[no-any-return]

    @_lazy
    def _inverse_basis(self) -> tuple[FloatArray, FloatArray]:
        A = np.hstack([self.actuation, self.constraints.jacobian.T])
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
            constraint_residual=self.constraints.jacobian @ qacc + self.constraints.jdot_v,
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

    def center_of_pressure(self, lam: FloatArray) -> FloatArray:
        """Centre of pressure of both feet together on the soles' plane (world) [m].

        The point of the plane (:attr:`support_plane`) about which the total foot
        wrench has no moment parallel to the plane; NaN when the total normal force
        is not positive."""
        lam = np.asarray(lam, dtype=float)
        if lam.shape != (self.nc,):
            raise InvalidValue(f"expected lam ({self.nc},), got {lam.shape}")
        o, n = self.support_plane
        rows = self.foot_rows
        sole_pos = self.sole_positions
        total_f = np.zeros(3)
        total_m = np.zeros(3)
        for i, side in enumerate(SIDES):
            w = lam[rows[side]]
            f = w[:3]
            total_f += f
            total_m += w[3:6] + cross3(sole_pos[i] - o, f)
        fn = float(total_f @ n)
        if fn <= 0:
            return np.full(3, np.nan)
        return o + cross3(n, total_m) / fn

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

    # ------------------------------------------------------------------ checks
    def _check_tau(self, tau: FloatArray) -> FloatArray:
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.nu,):
            raise InvalidValue(f"expected tau of shape ({self.nu},), got {tau.shape}")
        return tau
