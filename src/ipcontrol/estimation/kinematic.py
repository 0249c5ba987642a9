"""State estimation from the robot's sensors.

:class:`KinematicEstimator` rebuilds the full generalized state (q, v) of the
controller's model from one :class:`~ipcontrol.sim.sensors.Measurement`:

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
is the tick's :class:`~ipcontrol.estimation.kinematics.StateKinematics` (positions,
centre of mass and body velocities at exactly the estimate), which the task features
read instead of recomputing them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ipcontrol.estimation.kinematics import StateKinematics
from ipcontrol.world.world import World

if TYPE_CHECKING:  # the sensors live in the simulation layer, which imports this one
    from ipcontrol.sim.sensors import Measurement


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
    """

    time: float
    qpos: np.ndarray
    qvel: np.ndarray
    measurement: Measurement | None
    kinematics: StateKinematics | None = None


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is a contiguous ascending range (cheaper to index with)."""
    idx = np.asarray(index, dtype=int)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class KinematicEstimator:
    """Reconstructs (q, v) from sensors; see the module docstring.

    Args:
        world: the controller's model instance (its MjData is private to this object).
        roller_velocity_cutoff_hz: first-order low-pass cutoff on the differentiated
            force-plate CoP [Hz].
    """

    def __init__(self, world: World, roller_velocity_cutoff_hz: float = 10.0) -> None:
        self.world = world
        self.kinematics = StateKinematics(world)
        self.data = self.kinematics.data
        m = world.model
        self._root_q = int(m.jnt_qposadr[m.joint("root").id])
        self._root_v = int(m.jnt_dofadr[m.joint("root").id])
        self._torso = m.body("torso").id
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
        self._quats = np.zeros((3, 4))
        self._pelvis = int(m.jnt_bodyid[m.joint("root").id])
        self._closed_form = self._free_root_blocks()
        # persistent views of the per-tick inputs and outputs on the kinematics' MjData
        # (MjData's attributes make a new array wrapper on every access)
        d = self.data
        self._qpos, self._qvel = d.qpos, d.qvel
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
        self._has_board, self._has_roller = bool(world.has_board), bool(world.has_roller)
        self._alpha_rate = 2 * np.pi * self._cutoff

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
        x = float(meas.plate_cop[0])
        if self._roller_prev is not None:
            t0, x0 = self._roller_prev
            dt = meas.time - t0
            if dt > 0 and x != x0:
                raw = (x - x0) / dt
                alpha = 1.0 - np.exp(-self._alpha_rate * dt)
                self._roller_xdot += alpha * (raw - self._roller_xdot)
                self._roller_prev = (meas.time, x)
        else:
            self._roller_prev = (meas.time, x)
        return x, self._roller_xdot, angle, rate

    def estimate(self, meas: Measurement, out: EstimatedState) -> EstimatedState:
        """Fill ``out`` with the state reconstructed from ``meas`` (and
        ``out.kinematics`` with the kinematics at it)."""
        w, m, d = self.world, self.world.model, self.data
        self.kinematics.invalidate()
        # built in place on the kinematics' MjData, copied to ``out`` at the end
        qpos, qvel = self._qpos, self._qvel
        qpos[:] = self._q0_root
        qvel[:] = 0.0
        qpos[self._aq] = meas.joint_pos
        qvel[self._av] = meas.joint_vel
        x, xd, th, thd = self._prop(meas)
        w.set_prop_coordinates(qpos, qvel, x, xd, th, thd)
        # 1) orientation: torso orientation = pelvis orientation * trunk rotation
        #    (kinematics with the pelvis at the origin, unrotated)
        mujoco.mj_kinematics(m, d)
        trunk, inv, pelvis = self._quats
        trunk[:] = self._torso_xquat  # torso orientation relative to pelvis
        mujoco.mju_negQuat(inv, trunk)
        mujoco.mju_mulQuat(pelvis, meas.imu_quat, inv)
        mujoco.mju_normalize4(pelvis)
        qpos[self._root_quat] = pelvis
        # 2) position: soles where the stance put them on their (estimated) support
        mujoco.mj_kinematics(m, d)
        hp, hm = self._support_xpos, self._support_xmat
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
        omega_world = self._torso_xmat @ meas.imu_gyro
        ang, lin = self._ang, self._lin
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
