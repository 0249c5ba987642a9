"""State estimation from the robot's sensors.

:class:`KinematicEstimator` rebuilds the full generalized state (q, v) of the
controller's model from one :class:`~ipcontrol.sensors.Measurement`:

1. joint angles and rates from the encoders (zero-offset errors pass through, §5.1);
2. prop state: plank tilt and rate from the board IMU; roller position from the
   force plate's centre of pressure (§6.2), its velocity by a filtered finite
   difference; rolling without slip fills in the rest;
3. pelvis orientation from the chest IMU through the trunk joints, pelvis angular
   velocity from the gyro (least squares through the torso's rotational Jacobian);
4. pelvis position and linear velocity from the assumption that each sole sits
   where the stance put it on its support (least squares over both feet).

:class:`TruthEstimator` hands the controller the simulator's own state, for
comparisons.  Both write into a preallocated :class:`EstimatedState`.

The kinematics of the estimator's last pass are kept: :attr:`EstimatedState.kinematics`
is the tick's :class:`~ipcontrol.dynamics.kinematics.StateKinematics` (positions,
centre of mass and body velocities at exactly the estimate), which the task features
read instead of recomputing them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ipcontrol import _compiled
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.errors import InvalidValue
from ipcontrol.sensors.measurement import Measurement
from ipcontrol.world.world import World


@dataclass
class EstimatedState:
    """The controller's view of the state.

    Attributes:
        time: time of the measurement [s].
        qpos: generalized positions in the controller model's coordinates.
        qvel: generalized velocities.
        measurement: the measurement it was built from (``None`` for truth).
        kinematics: the tick's shared kinematics at this state (set by the
            estimator; ``None`` when nobody computed them).  Read them through
            :meth:`StateKinematics.matches` (e.g. :meth:`FeatureMap.at
            <ipcontrol.models.features.FeatureMap.at>`), which checks that they
            describe exactly ``(qpos, qvel)``.
        held: the estimate rests on a held reading: a sensor group the estimator
            reads was stale or not finite and holds its last good reading
            (``Measurement.held``); an observer predicts only on such a tick (the
            fault policy, :mod:`ipcontrol.faults`).
    """

    time: float
    qpos: np.ndarray
    qvel: np.ndarray
    measurement: Measurement | None
    kinematics: StateKinematics | None = None
    held: bool = False


def _root_position_loops(qpos: Any, r0: int, hp: Any, hm: Any, p_support: Any, site_xpos: Any, sites: Any) -> None:
    """Step 2 of :meth:`KinematicEstimator.estimate` (the closed form): the root
    position that puts the soles where the stance put them on their support, the mean
    of ``hp + hm p − x_site`` over the soles -- the NumPy code's operations in its
    order (``hm @ p`` a ``np.dot``, which calls the same BLAS routine)."""
    n = sites.shape[0]
    shift = np.zeros(3)
    for i in range(n):
        target = hp + np.dot(hm, p_support[i])
        shift += target - site_xpos[sites[i]]
    pos = shift / n
    for k in range(3):
        qpos[r0 + k] = pos[k]


def _root_velocity_loops(
    qvel: Any,
    lin0: int,
    ang0: int,
    torso_xmat: Any,
    gyro: Any,
    pelvis_xmat: Any,
    jacr: Any,
    jac_sole: Any,
    jac_support: Any,
    has_support: bool,
) -> None:
    """Step 3 of :meth:`KinematicEstimator.estimate` (the closed form): the pelvis
    angular velocity ``R_pelvisᵀ (R_torso ω_gyro − J_r q̇)``, then the linear velocity,
    the mean over the soles of ``J_support q̇ − J_sole q̇`` -- the NumPy code's
    operations in its order (the mat-vecs ``np.dot``, the same BLAS routine)."""
    omega_world = np.dot(torso_xmat, gyro)
    ang = np.dot(pelvis_xmat.T, omega_world - np.dot(jacr, qvel))
    for k in range(3):
        qvel[ang0 + k] = ang[k]
    n = jac_sole.shape[0]
    total = np.zeros(3)
    for i in range(n):
        total -= np.dot(jac_sole[i], qvel)
        if has_support:
            total += np.dot(jac_support[i], qvel)
    lin = total / n
    for k in range(3):
        qvel[lin0 + k] = lin[k]


def _reset_loops(qpos: Any, qvel: Any, q0: Any, aq: Any, joint_pos: Any, av: Any, joint_vel: Any) -> bool:
    """Step 0 of :meth:`KinematicEstimator.estimate`: ``qpos = q0``, ``qvel = 0``, then
    the encoders into the actuated joints (the contiguous ranges ``aq``, ``av``:
    start, stop); False (nothing written) when the sizes disagree."""
    aq0, av0 = aq[0], av[0]
    if joint_pos.shape[0] != aq[1] - aq0 or joint_vel.shape[0] != av[1] - av0 or q0.shape[0] != qpos.shape[0]:
        return False
    for i in range(qpos.shape[0]):
        qpos[i] = q0[i]
    for i in range(qvel.shape[0]):
        qvel[i] = 0.0
    for i in range(joint_pos.shape[0]):
        qpos[aq0 + i] = joint_pos[i]
    for i in range(joint_vel.shape[0]):
        qvel[av0 + i] = joint_vel[i]
    return True


_reset_kernel: Any = _compiled.njit_or_none(_reset_loops)
_position_kernel: Any = _compiled.njit_or_none(_root_position_loops)
_velocity_kernel: Any = _compiled.njit_or_none(_root_velocity_loops)


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is a contiguous ascending range (cheaper to index with)."""
    idx = np.asarray(index, dtype=int)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


JOINT_VELOCITY_CUTOFF_MAX_HZ = 10000.0
"""The largest joint-velocity cutoff accepted [Hz]."""


def check_joint_velocity_cutoff(hz: float) -> None:
    """Refuse a joint-velocity cutoff that is not 0 (off) or a finite frequency in
    (0, :data:`JOINT_VELOCITY_CUTOFF_MAX_HZ`] Hz.

    Raises:
        InvalidValue: naming the value and the valid range.
    """
    ok = isinstance(hz, (int, float)) and not isinstance(hz, bool) and np.isfinite(hz)
    if not ok or not 0.0 <= hz <= JOINT_VELOCITY_CUTOFF_MAX_HZ:
        raise InvalidValue(
            f"joint_velocity_cutoff_hz must be 0 (off) or a cutoff frequency in (0, "
            f"{JOINT_VELOCITY_CUTOFF_MAX_HZ:g}] Hz, got {hz!r}"
        )


class KinematicEstimator:
    """Reconstructs (q, v) from sensors; see the module docstring.

    Args:
        world: the controller's model instance (its MjData is private to this object).
        roller_velocity_cutoff_hz: first-order low-pass cutoff on the differentiated
            force-plate CoP [Hz].
        joint_velocity_cutoff_hz: first-order low-pass cutoff on the measured joint
            velocities [Hz] (``v̂ += α (v_meas − v̂)``, ``α = 1 − exp(−2π f_c Δt)``
            with Δt the time since the last measurement; the first measurement
            starts the filter); 0 (default): the encoder rates pass unfiltered.

    With the closed form, the reset, the root position and the root velocity steps run
    in three compiled calls (numba; the same operations in the same order, the
    mat-vecs through the same BLAS routine: bit for bit the NumPy code, which
    ``tests/test_sim_tick_kernels.py`` compares through the private
    :class:`_NumPyEstimator`); without numba the NumPy code runs.
    """

    _use_compiled = True
    READS: frozenset[str] = frozenset(
        ("joint_pos", "joint_vel", "imu_orientation", "imu_gyro", "board_orientation", "board_gyro", "plate_cop")
    )
    """The signal groups (``ipcontrol.sim.config.SIGNALS`` names) the estimate is built
    from: a held one makes the estimate ``held``."""

    def __init__(
        self, world: World, roller_velocity_cutoff_hz: float = 10.0, *, joint_velocity_cutoff_hz: float = 0.0
    ) -> None:
        check_joint_velocity_cutoff(joint_velocity_cutoff_hz)
        self.world = world
        self.kinematics = StateKinematics(world)
        self.data = self.kinematics.data
        m = world.model
        self._root_q = int(m.jnt_qposadr[m.joint("root").id])
        self._root_v = int(m.jnt_dofadr[m.joint("root").id])
        self._torso = int(m.site_bodyid[m.site("imu").id])  # the IMU's body (the chest)
        self._q0 = world.stance_qpos()
        self._cutoff = roller_velocity_cutoff_hz
        self._roller_prev: tuple[float, float] | None = None
        self._roller_xdot = 0.0
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._aq = _as_slice(world.actuated_qpos)
        self._av = _as_slice(world.actuated_dofs)
        self._q0_root = self._q0.copy()  # the stance with the pelvis at the origin, unrotated
        self._q0_root[self._root_q : self._root_q + 7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        self._soles = [
            (int(sid), np.asarray(world.sole_in_support[side][0], dtype=float))
            for side, sid in world.sole_sites.items()
        ]
        self._flat = np.zeros(9)
        self._inv_trunk = np.zeros(4)
        self._pelvis = int(m.jnt_bodyid[m.joint("root").id])
        self._closed_form = self._free_root_blocks()
        # persistent views of the per-tick inputs and outputs on the kinematics' MjData
        # (MjData's attributes make a new array wrapper on every access)
        d = self.data
        self._qpos, self._qvel = self.kinematics.qpos, self.kinematics.qvel
        self._torso_xquat = d.xquat[self._torso]
        self._torso_xmat = d.xmat[self._torso].reshape(3, 3)
        self._pelvis_xmat = d.xmat[self._pelvis].reshape(3, 3)
        self._support_xpos = d.xpos[world.support_body]
        self._support_xmat = d.xmat[world.support_body].reshape(3, 3)
        self._sole_xpos = [d.site_xpos[sid] for sid, _ in self._soles]
        # the per-tick loops' operands, looked up once
        self._flat_mat = self._flat.reshape(3, 3)
        self._shift_terms = [(p, x) for (_sid, p), x in zip(self._soles, self._sole_xpos, strict=True)]
        self._vel_terms = [(sid, x) for (sid, _), x in zip(self._soles, self._sole_xpos, strict=True)]
        self._n_soles = len(self._soles)
        rq, rv = self._root_q, self._root_v
        self._root_pos, self._root_quat = slice(rq, rq + 3), slice(rq + 3, rq + 7)
        self._lin, self._ang = slice(rv, rv + 3), slice(rv + 3, rv + 6)
        self._qpos_root_quat = self._qpos[self._root_quat]
        self._has_board, self._has_roller = bool(world.has_board), bool(world.has_roller)
        self._alpha_rate = 2 * np.pi * self._cutoff
        # the filters' factors ``1 − exp(−rate·dt)`` of the last dt (the same dt every
        # control tick: computed once, the same value bit for bit)
        self._xdot_dt, self._xdot_alpha = float("nan"), 0.0
        self._jv_dt, self._jv_alpha = float("nan"), 0.0
        self.joint_velocity_cutoff_hz = float(joint_velocity_cutoff_hz)
        self._jv_rate = 2 * np.pi * self.joint_velocity_cutoff_hz
        self._jv: np.ndarray | None = None  # the filtered joint velocities (None: not started)
        self._jv_time = 0.0
        # the compiled steps' operands: the sole sites, their stance positions on the
        # support and one Jacobian buffer per sole and term
        self.compiled = self._use_compiled and _position_kernel is not None and self._closed_form
        self._sites = np.array([sid for sid, _ in self._soles], dtype=np.int64)
        self._p_support = np.array([p for _, p in self._soles], dtype=float).reshape(-1, 3)
        self._site_xpos = d.site_xpos
        self._jac_sole = np.zeros((self._n_soles, 3, m.nv))
        self._jac_support = np.zeros((self._n_soles, 3, m.nv))
        self._jac_terms = [
            (sid, x, self._jac_sole[i], self._jac_support[i]) for i, (sid, x) in enumerate(self._vel_terms)
        ]
        self._support = int(world.support_body)
        contiguous = isinstance(self._aq, slice) and isinstance(self._av, slice)
        self._reset = _reset_kernel if self.compiled and contiguous else None
        self._ranges = tuple(
            np.array([sl.start, sl.stop] if isinstance(sl, slice) else [0, 0], dtype=np.int64)
            for sl in (self._aq, self._av)
        )

    def _free_root_blocks(self) -> bool:
        """Whether the root's Jacobian blocks have the free joint's closed form:
        translational columns = identity at every site, rotational columns = the
        pelvis frame's axes (its ``xmat``).  Then the angular velocity is
        ``R_pelvisᵀ·(...)`` and the least-squares linear velocity over the soles is
        their mean -- the exact solutions of the systems ``np.linalg.solve`` and
        ``lstsq`` solve in general (which differ from them by rounding only)."""
        m, d = self.world.model, mujoco.MjData(self.world.model)
        m_type = m.jnt_type[m.joint("root").id]
        if m_type != mujoco.mjtJoint.mjJNT_FREE:
            return False
        d.qpos[:] = self._q0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rv = self._root_v
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacBody(m, d, None, jacr, self._torso)
        ok = bool(np.array_equal(jacr[:, rv + 3 : rv + 6], d.xmat[self._pelvis].reshape(3, 3)))
        for sid, _ in self._soles:
            mujoco.mj_jacSite(m, d, jacp, None, sid)
            ok = ok and bool(np.array_equal(jacp[:, rv : rv + 3], np.eye(3)))
        return ok

    def reset(self) -> None:
        self._roller_prev = None
        self._roller_xdot = 0.0
        self._jv = None

    def _joint_velocities(self, meas: Measurement) -> np.ndarray:
        """The joint velocities low-passed at ``joint_velocity_cutoff_hz`` (the class
        docstring); a measurement at or before the last one leaves the filter as it is."""
        raw = np.asarray(meas.joint_vel, dtype=float)
        if self._jv is None or self._jv.shape != raw.shape:
            self._jv = raw.copy()
        else:
            dt = meas.time - self._jv_time
            if dt > 0:
                if dt != self._jv_dt:  # the factor of the last step again for the same dt
                    self._jv_dt, self._jv_alpha = dt, 1.0 - np.exp(-self._jv_rate * dt)
                self._jv += self._jv_alpha * (raw - self._jv)
            else:
                return self._jv
        self._jv_time = meas.time
        return self._jv

    def _prop(self, meas: Measurement) -> tuple[float, float, float, float]:
        if not self._has_board:
            return 0.0, 0.0, 0.0, 0.0
        flat = self._flat
        mujoco.mju_quat2Mat(flat, meas.board_quat)
        mat = self._flat_mat
        angle = float(np.arctan2(-flat[6], flat[0]))
        rate = float((mat @ meas.board_gyro)[1])
        if not self._has_roller:
            return 0.0, 0.0, angle, rate
        x = self._roller_position(meas, angle, rate)
        if self._roller_prev is not None:
            t0, x0 = self._roller_prev
            dt = meas.time - t0
            if dt > 0 and x != x0:
                raw = (x - x0) / dt
                if dt != self._xdot_dt:  # the factor of the last step again for the same dt
                    self._xdot_dt, self._xdot_alpha = dt, 1.0 - np.exp(-self._alpha_rate * dt)
                alpha = self._xdot_alpha
                self._roller_xdot += alpha * (raw - self._roller_xdot)
                self._roller_prev = (meas.time, x)
        else:
            self._roller_prev = (meas.time, x)
        return x, self._roller_xdot, angle, rate

    def _roller_position(self, meas: Measurement, angle: float, rate: float) -> float:
        """The roller's lateral position this tick [m]: the force plate's CoP x (§6.2).
        Subclasses read it otherwise (:mod:`ipcontrol.estimation.roller`); ``angle``,
        ``rate``: the plank's tilt and rate this tick (the plank IMU's rotation matrix
        is in ``self._flat``)."""
        return float(meas.plate_cop[0])

    def estimate(self, meas: Measurement, out: EstimatedState) -> EstimatedState:
        """Fill ``out`` with the state reconstructed from ``meas`` (and
        ``out.kinematics`` with the kinematics at it)."""
        w, m, d = self.world, self.world.model, self.data
        self.kinematics.invalidate()
        # built in place on the kinematics' MjData, copied to ``out`` at the end
        qpos, qvel = self._qpos, self._qvel
        if self._reset is not None:
            if not self._reset(
                qpos, qvel, self._q0_root, self._ranges[0], meas.joint_pos, self._ranges[1], meas.joint_vel
            ):
                raise ValueError(
                    f"the measurement has {len(meas.joint_pos)} joint positions and {len(meas.joint_vel)} "
                    f"velocities; the model actuates {self._ranges[0][1] - self._ranges[0][0]} joints"
                )
        else:
            qpos[:] = self._q0_root
            qvel[:] = 0.0
            qpos[self._aq] = meas.joint_pos
            qvel[self._av] = meas.joint_vel
        if self._jv_rate > 0:
            qvel[self._av] = self._joint_velocities(meas)
        x, xd, th, thd = self._prop(meas)
        w.set_prop_coordinates(qpos, qvel, x, xd, th, thd)
        # 1) orientation: torso orientation = pelvis orientation * trunk rotation
        #    (kinematics with the pelvis at the origin, unrotated: the torso's ``xquat``
        #    is the trunk rotation; the pelvis orientation is built in place in ``qpos``)
        mujoco.mj_kinematics(m, d)
        inv, pelvis = self._inv_trunk, self._qpos_root_quat
        mujoco.mju_negQuat(inv, self._torso_xquat)
        mujoco.mju_mulQuat(pelvis, meas.imu_quat, inv)
        mujoco.mju_normalize4(pelvis)
        # 2) position: soles where the stance put them on their (estimated) support
        mujoco.mj_kinematics(m, d)
        hp, hm = self._support_xpos, self._support_xmat
        if self.compiled:
            _position_kernel(qpos, self._root_pos.start, hp, hm, self._p_support, self._site_xpos, self._sites)
        else:
            shift = np.zeros(3)
            for p_support, site_xpos in self._shift_terms:
                target = hp + hm @ p_support
                shift += target - site_xpos
            qpos[self._root_pos] = shift / self._n_soles
        # 3) velocities: gyro through the torso Jacobian; soles move with the support
        #    (the root's velocity is still zero here)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp, jacr = self._jacp, self._jacr
        mujoco.mj_jacBody(m, d, None, jacr, self._torso)
        ang, lin = self._ang, self._lin
        if self.compiled:
            support = self._support
            for sid, site_xpos, j_sole, j_support in self._jac_terms:
                mujoco.mj_jacSite(m, d, j_sole, None, sid)
                if support:
                    mujoco.mj_jac(m, d, j_support, None, site_xpos, support)
            _velocity_kernel(
                qvel,
                lin.start,
                ang.start,
                self._torso_xmat,
                meas.imu_gyro,
                self._pelvis_xmat,
                jacr,
                self._jac_sole,
                self._jac_support,
                bool(support),
            )
        else:
            omega_world = self._torso_xmat @ meas.imu_gyro
            if self._closed_form:
                # jacr[:, ang] is the pelvis rotation R: its inverse is Rᵀ
                qvel[ang] = self._pelvis_xmat.T @ (omega_world - jacr @ qvel)
                # jacp[:, lin] is the identity for every sole: least squares = the mean
                total = np.zeros(3)
                support = w.support_body
                for sid, site_xpos in self._vel_terms:
                    mujoco.mj_jacSite(m, d, jacp, None, sid)
                    total -= jacp @ qvel
                    if support:
                        mujoco.mj_jac(m, d, jacp, None, site_xpos, support)
                        total += jacp @ qvel
                qvel[lin] = total / self._n_soles
            else:
                rest = jacr @ qvel - jacr[:, ang] @ qvel[ang]
                qvel[ang] = np.linalg.solve(jacr[:, ang], omega_world - rest)
                rows, rhs = [], []
                for sid, _ in self._soles:
                    mujoco.mj_jacSite(m, d, jacp, None, sid)
                    sole_vel = jacp @ qvel - jacp[:, lin] @ qvel[lin]
                    support_vel = np.zeros(3)
                    if w.support_body:
                        mujoco.mj_jac(m, d, jacp, None, d.site_xpos[sid], w.support_body)
                        support_vel = jacp @ qvel
                        mujoco.mj_jacSite(m, d, jacp, None, sid)
                    rows.append(jacp[:, lin].copy())
                    rhs.append(support_vel - sole_vel)
                qvel[lin] = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        out.qpos[:] = qpos
        out.qvel[:] = qvel
        out.time = meas.time
        out.measurement = meas
        out.kinematics = self.kinematics.finish(qvel)
        out.held = bool(meas.held) and not self.READS.isdisjoint(meas.held)
        return out


class TruthEstimator:
    """Passes the simulator's state through unchanged (for comparisons)."""

    def estimate_truth(self, time: float, qpos: np.ndarray, qvel: np.ndarray, out: EstimatedState) -> EstimatedState:
        out.time = time
        out.qpos[:] = qpos
        out.qvel[:] = qvel
        out.measurement = None
        out.kinematics = None
        return out


class _NumPyEstimator(KinematicEstimator):
    """The estimator with its NumPy steps only (the reference the compiled steps are
    tested against)."""

    _use_compiled = False
