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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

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
    """

    time: float
    qpos: np.ndarray
    qvel: np.ndarray
    measurement: Measurement | None


class KinematicEstimator:
    """Reconstructs (q, v) from sensors; see the module docstring.

    Args:
        world: the controller's model instance (its MjData is private to this object).
        roller_velocity_cutoff_hz: first-order low-pass cutoff on the differentiated
            force-plate CoP [Hz].
    """

    def __init__(self, world: World, roller_velocity_cutoff_hz: float = 10.0) -> None:
        self.world = world
        self.data = mujoco.MjData(world.model)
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

    def reset(self) -> None:
        self._roller_prev = None
        self._roller_xdot = 0.0

    def _prop(self, meas: Measurement) -> tuple[float, float, float, float]:
        w = self.world
        if not w.has_board:
            return 0.0, 0.0, 0.0, 0.0
        bq = meas.board_quat
        flat = np.zeros(9)
        mujoco.mju_quat2Mat(flat, bq)
        mat = flat.reshape(3, 3)
        angle = float(np.arctan2(-mat[2, 0], mat[0, 0]))
        rate = float((mat @ meas.board_gyro)[1])
        if not w.has_roller:
            return 0.0, 0.0, angle, rate
        x = float(meas.plate_cop[0])
        if self._roller_prev is not None:
            t0, x0 = self._roller_prev
            dt = meas.time - t0
            if dt > 0 and x != x0:
                raw = (x - x0) / dt
                alpha = 1.0 - np.exp(-2 * np.pi * self._cutoff * dt)
                self._roller_xdot += alpha * (raw - self._roller_xdot)
                self._roller_prev = (meas.time, x)
        else:
            self._roller_prev = (meas.time, x)
        return x, self._roller_xdot, angle, rate

    def estimate(self, meas: Measurement, out: EstimatedState) -> EstimatedState:
        """Fill ``out`` with the state reconstructed from ``meas``."""
        w, m, d = self.world, self.world.model, self.data
        qpos, qvel = out.qpos, out.qvel
        qpos[:] = self._q0
        qvel[:] = 0.0
        qpos[w.actuated_qpos] = meas.joint_pos
        qvel[w.actuated_dofs] = meas.joint_vel
        x, xd, th, thd = self._prop(meas)
        w.set_prop_coordinates(qpos, qvel, x, xd, th, thd)
        rq, rv = self._root_q, self._root_v
        # 1) orientation: torso orientation = pelvis orientation * trunk rotation
        qpos[rq : rq + 3] = 0.0
        qpos[rq + 3 : rq + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        trunk = d.xquat[self._torso].copy()  # torso orientation relative to pelvis
        inv = np.zeros(4)
        mujoco.mju_negQuat(inv, trunk)
        pelvis = np.zeros(4)
        mujoco.mju_mulQuat(pelvis, meas.imu_quat, inv)
        mujoco.mju_normalize4(pelvis)
        qpos[rq + 3 : rq + 7] = pelvis
        # 2) position: soles where the stance put them on their (estimated) support
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        hp, hm = d.xpos[w.support_body], d.xmat[w.support_body].reshape(3, 3)
        shift = np.zeros(3)
        for side, sid in w.sole_sites.items():
            target = hp + hm @ w.sole_in_support[side][0]
            shift += target - d.site_xpos[sid]
        qpos[rq : rq + 3] = shift / len(w.sole_sites)
        # 3) velocities: gyro through the torso Jacobian; soles move with the support
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp, jacr = self._jacp, self._jacr
        mujoco.mj_jacBody(m, d, None, jacr, self._torso)
        omega_world = d.xmat[self._torso].reshape(3, 3) @ meas.imu_gyro
        ang = slice(rv + 3, rv + 6)
        rest = jacr @ qvel - jacr[:, ang] @ qvel[ang]
        qvel[ang] = np.linalg.solve(jacr[:, ang], omega_world - rest)
        lin = slice(rv, rv + 3)
        rows, rhs = [], []
        for sid in w.sole_sites.values():
            mujoco.mj_jacSite(m, d, jacp, None, sid)
            sole_vel = jacp @ qvel - jacp[:, lin] @ qvel[lin]
            support_vel = np.zeros(3)
            if w.support_body:
                mujoco.mj_jac(m, d, jacp, None, d.site_xpos[sid], w.support_body)
                support_vel = jacp @ qvel
                mujoco.mj_jacSite(m, d, jacp, None, sid)
            rows.append(jacp[:, lin].copy())
            rhs.append(support_vel - sole_vel)
        A, b = np.vstack(rows), np.concatenate(rhs)
        qvel[lin] = np.linalg.lstsq(A, b, rcond=None)[0]
        out.time = meas.time
        out.measurement = meas
        return out


class TruthEstimator:
    """Passes the simulator's state through unchanged (for comparisons)."""

    def estimate_truth(self, time: float, qpos: np.ndarray, qvel: np.ndarray, out: EstimatedState) -> EstimatedState:
        out.time = time
        out.qpos[:] = qpos
        out.qvel[:] = qvel
        out.measurement = None
        return out
