"""The estimator's per-tick code against a frozen copy of the code it replaced
(:class:`_ReferenceEstimator`, the committed ``_prop``/``estimate`` verbatim): the same
estimated q and v and the same shared kinematics, bit for bit, over a trial's worth of
sensor readings on the ideal and contact plants with every sensor error on."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.sim import TrialConfig
from ipcontrol.sim.config import SignalNoise
from ipcontrol.sim.sensors import Measurement, SensorSuite
from ipcontrol.world import World

_ERRORS = {
    "joint_pos": SignalNoise(noise_std=1e-3, bias=0.01, scale_error_std=0.05, delay_ms=3.0),
    "joint_vel": SignalNoise(noise_std=5e-3, scale_error_std=0.02),
    "imu_orientation": SignalNoise(noise_std=1e-3, bias=0.01, delay_ms=2.0),
    "imu_gyro": SignalNoise(noise_std=2e-3, bias=1e-3, delay_ms=1.0),
    "board_orientation": SignalNoise(noise_std=2e-3, bias=-0.02),
    "board_gyro": SignalNoise(noise_std=2e-3, scale_error_std=0.02),
    "plate_cop": SignalNoise(noise_std=5e-4, delay_ms=4.0),
}

_KINEMATICS = ("qpos", "qvel", "xpos", "xquat", "xmat", "site_xpos", "subtree_com", "cvel", "subtree_linvel")


class _ReferenceEstimator(KinematicEstimator):
    """The committed per-tick code (before the lookups were hoisted), verbatim."""

    def _prop(self, meas: Measurement) -> tuple[float, float, float, float]:
        w = self.world
        if not w.has_board:
            return 0.0, 0.0, 0.0, 0.0
        flat = self._flat
        mujoco.mju_quat2Mat(flat, meas.board_quat)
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
        rq, rv = self._root_q, self._root_v
        # 1) orientation: torso orientation = pelvis orientation * trunk rotation
        #    (kinematics with the pelvis at the origin, unrotated)
        mujoco.mj_kinematics(m, d)
        trunk, inv, pelvis = np.zeros((3, 4))  # the estimator's scratch rows of the time
        trunk[:] = self._torso_xquat  # torso orientation relative to pelvis
        mujoco.mju_negQuat(inv, trunk)
        mujoco.mju_mulQuat(pelvis, meas.imu_quat, inv)
        mujoco.mju_normalize4(pelvis)
        qpos[rq + 3 : rq + 7] = pelvis
        # 2) position: soles where the stance put them on their (estimated) support
        mujoco.mj_kinematics(m, d)
        hp, hm = self._support_xpos, self._support_xmat
        shift = np.zeros(3)
        for (_sid, p_support), site_xpos in zip(self._soles, self._sole_xpos, strict=True):
            target = hp + hm @ p_support
            shift += target - site_xpos
        qpos[rq : rq + 3] = shift / len(self._soles)
        # 3) velocities: gyro through the torso Jacobian; soles move with the support
        #    (the root's velocity is still zero here)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp, jacr = self._jacp, self._jacr
        mujoco.mj_jacBody(m, d, None, jacr, self._torso)
        omega_world = self._torso_xmat @ meas.imu_gyro
        ang = slice(rv + 3, rv + 6)
        lin = slice(rv, rv + 3)
        if self._closed_form:
            # jacr[:, ang] is the pelvis rotation R: its inverse is Rᵀ
            qvel[ang] = self._pelvis_xmat.T @ (omega_world - jacr @ qvel)
            # jacp[:, lin] is the identity for every sole: least squares = the mean
            total = np.zeros(3)
            support = w.support_body
            for (sid, _), site_xpos in zip(self._soles, self._sole_xpos, strict=True):
                mujoco.mj_jacSite(m, d, jacp, None, sid)
                total -= jacp @ qvel
                if support:
                    mujoco.mj_jac(m, d, jacp, None, site_xpos, support)
                    total += jacp @ qvel
            qvel[lin] = total / len(self._soles)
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


def _readings(task: str, plant: str, ticks: int) -> tuple[World, list[Measurement]]:
    world = World.load(task, plant)
    config = TrialConfig(task=task, plant=plant, signals=_ERRORS, joint_zero_offset_std_rad=0.01)
    sensors = SensorSuite(world, config, np.random.default_rng(7))
    m, data = world.model, world.new_data()
    rng = np.random.default_rng(3)
    data.qpos[:] = world.stance_qpos()
    out = []
    for k in range(ticks):
        data.ctrl[:] = 5.0 * rng.standard_normal(m.nu)
        if k % 50 == 0:
            data.qvel[:] += 0.2 * rng.standard_normal(m.nv)
        mujoco.mj_step(m, data)
        mujoco.mj_forward(m, data)
        out.append(sensors.read(data))
    return world, out


@pytest.mark.parametrize(("task", "plant"), [("bongo", "ideal"), ("bongo", "contact"), ("stand", "contact")])
def test_estimate_is_bit_identical_to_the_reference(task: str, plant: str) -> None:
    _, readings = _readings(task, plant, 1000)  # one simulated second
    new, ref = KinematicEstimator(World.load(task, plant)), _ReferenceEstimator(World.load(task, plant))
    nq, nv = new.world.model.nq, new.world.model.nv
    a = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    b = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    for k, meas in enumerate(readings):
        new.estimate(meas, a)
        ref.estimate(meas, b)
        assert a.time == b.time
        assert a.qpos.tobytes() == b.qpos.tobytes(), k
        assert a.qvel.tobytes() == b.qvel.tobytes(), k
        assert a.kinematics is not None and b.kinematics is not None
        assert a.kinematics.stamp == b.kinematics.stamp
        for name in _KINEMATICS:
            assert getattr(a.kinematics.data, name).tobytes() == getattr(b.kinematics.data, name).tobytes(), (k, name)
    assert new._roller_xdot == ref._roller_xdot


def test_filter_factor_kept_for_a_repeated_dt_equals_the_reference_at_irregular_times() -> None:
    """The roller filter's factor, computed once per distinct dt, gives the
    reference's estimates bit for bit when the readings come at irregular times (dt
    repeating, changing, changing by one ulp)."""
    import dataclasses

    _, readings = _readings("bongo", "ideal", 300)
    rng = np.random.default_rng(8)
    steps = rng.choice([1e-3, 1e-3, 1.5e-3, np.nextafter(1e-3, 1.0), 2e-4], size=len(readings))
    times = np.cumsum(steps)
    new, ref = KinematicEstimator(World.load("bongo", "ideal")), _ReferenceEstimator(World.load("bongo", "ideal"))
    nq, nv = new.world.model.nq, new.world.model.nv
    a = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    b = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    moved = 0
    for k, (meas, t) in enumerate(zip(readings, times, strict=True)):
        m = dataclasses.replace(meas, time=float(t))
        new.estimate(m, a)
        ref.estimate(m, b)
        assert a.qvel.tobytes() == b.qvel.tobytes(), k
        moved += new._roller_xdot != 0.0
    assert new._roller_xdot == ref._roller_xdot and moved > 100


def test_reference_comparison_can_fail() -> None:
    """A perturbed filter state shows up in the estimate (the comparison is live)."""
    _, readings = _readings("bongo", "ideal", 40)
    new, ref = KinematicEstimator(World.load("bongo", "ideal")), _ReferenceEstimator(World.load("bongo", "ideal"))
    nq, nv = new.world.model.nq, new.world.model.nv
    a = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    b = EstimatedState(0.0, np.zeros(nq), np.zeros(nv), None)
    new._cutoff = ref._cutoff = 10.0
    new._alpha_rate *= 1.0 + 1e-9
    differs = False
    for meas in readings:
        new.estimate(meas, a)
        ref.estimate(meas, b)
        differs = differs or a.qvel.tobytes() != b.qvel.tobytes()
    assert differs
