"""The trial loop's fast paths against reference code, bit
for bit: the sensors' orientation errors (:func:`ipcontrol.sim.sensors._noise_rotation_loops`
plus MuJoCo's ``mju_mulQuat``) against :meth:`SensorSuite._quat`; the estimator's
in-place pelvis quaternion and :meth:`StateKinematics.finish` without the self-copy
against the reference code; :meth:`World.set_prop_coordinates`' unrolled ideal-plant branch
against its reference loop."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.sim import TrialConfig
from ipcontrol.sim import sensors as S
from ipcontrol.sim.config import SignalNoise
from ipcontrol.world import World
from ipcontrol.world import props as P

pytestmark = pytest.mark.skipif(not S.COMPILED, reason="numba not installed")

_ORIENTATION_ERRORS = {
    "imu_orientation": SignalNoise(noise_std=1e-3, bias=0.01, delay_ms=2.0),
    "board_orientation": SignalNoise(noise_std=2e-3),
}


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _reference_noise_rotation(rotvec: np.ndarray) -> np.ndarray:
    """:meth:`SensorSuite._quat`'s noise rotation (NumPy and MuJoCo), verbatim."""
    angle = math.sqrt(float(rotvec.dot(rotvec)))
    dq = np.zeros(4)
    mujoco.mju_axisAngle2Quat(dq, rotvec / angle, angle)
    return dq


@pytest.mark.parametrize("std", [1e-3, 2e-3, 0.7])
def test_noise_rotation_kernel_matches_axis_angle(std: float) -> None:
    rng = np.random.default_rng(11)
    z = rng.standard_normal(3 * 4000)
    out = np.zeros((1, 4))
    stds, bad = np.array([std]), 0
    for k in range(4000):
        z0 = np.array([3 * k], dtype=np.intp)
        assert S._noise_rotation_kernel(stds, z, z0, out)
        bad += _bits(out[0]) != _bits(_reference_noise_rotation(std * z[3 * k : 3 * k + 3]))
    assert bad == 0


def test_noise_rotation_kernel_zero_angle_and_silent_groups() -> None:
    out = np.full((2, 4), 7.0)
    z = np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.3])
    z0 = np.array([0, 3], dtype=np.intp)
    # a zero angle: the caller's NumPy path handles it
    assert not S._noise_rotation_kernel(np.array([1e-3, 1e-3]), z, z0, out)
    # a group without noise: its row is left alone
    out[:] = 7.0
    assert S._noise_rotation_kernel(np.array([0.0, 1e-3]), z, z0, out)
    assert np.all(out[0] == 7.0) and _bits(out[1]) == _bits(_reference_noise_rotation(1e-3 * z[3:]))


@pytest.mark.parametrize("errors", [True, False])
def test_orientations_match_quat(errors: bool) -> None:
    world = World.load("bongo", "ideal")
    config = TrialConfig(task="bongo", plant="ideal", signals=_ORIENTATION_ERRORS if errors else {})
    fast = S.SensorSuite(world, config, np.random.default_rng(7))
    slow = S._NumPySensorSuite(world, config, np.random.default_rng(7))
    data = world.new_data()
    rng = np.random.default_rng(5)
    imu, board = fast._imu[0], fast._board[0]
    for k in range(300):
        for sl in (imu, board):  # random unit quaternions in the sensor slots
            q = rng.standard_normal(4)
            data.sensordata[sl] = q / np.linalg.norm(q)
        z = fast._draws()
        assert _bits(z) == _bits(slow._draws())
        rotations = S._noise_rotation_kernel(fast._k_quat_std, z, fast._k_quat_z0, fast._k_quat_rot)
        assert rotations
        a = fast._orientations(fast._views(data), z, rotations)
        b = slow._orientations(slow._views(data), z, False)
        assert _bits(a[0]) == _bits(b[0]) and _bits(a[1]) == _bits(b[1]), k
        assert not np.shares_memory(a[0], data.sensordata) and not np.shares_memory(a[1], a[0])


def test_orientation_comparison_can_fail() -> None:
    world = World.load("bongo", "ideal")
    config = TrialConfig(task="bongo", plant="ideal", signals=_ORIENTATION_ERRORS)
    fast = S.SensorSuite(world, config, np.random.default_rng(7))
    slow = S._NumPySensorSuite(world, config, np.random.default_rng(7))
    fast._k_quat_std[1] *= 1.0 + 1e-12  # a board noise one part in 10¹² larger
    data = world.new_data()
    z = fast._draws()
    slow._draws()
    assert S._noise_rotation_kernel(fast._k_quat_std, z, fast._k_quat_z0, fast._k_quat_rot)
    a, b = fast._orientations(fast._views(data), z, True), slow._orientations(slow._views(data), z, False)
    assert _bits(a[0]) == _bits(b[0]) and _bits(a[1]) != _bits(b[1])


def test_pelvis_quaternion_in_place_matches_reference_code() -> None:
    """Step 1 of the estimate (negate the trunk rotation, compose with the IMU,
    normalise) in place in ``qpos`` against the reference copies."""
    world = World.load("bongo", "ideal")
    est = KinematicEstimator(world)
    rng = np.random.default_rng(2)
    for _ in range(200):
        trunk, imu = rng.standard_normal(4), rng.standard_normal(4)
        est._torso_xquat[:] = trunk / np.linalg.norm(trunk)
        imu /= np.linalg.norm(imu)
        ref_trunk, ref_inv, ref_pelvis = np.zeros((3, 4))
        ref_trunk[:] = est._torso_xquat
        mujoco.mju_negQuat(ref_inv, ref_trunk)
        mujoco.mju_mulQuat(ref_pelvis, imu, ref_inv)
        mujoco.mju_normalize4(ref_pelvis)
        inv, pelvis = est._inv_trunk, est._qpos_root_quat
        mujoco.mju_negQuat(inv, est._torso_xquat)
        mujoco.mju_mulQuat(pelvis, imu, inv)
        mujoco.mju_normalize4(pelvis)
        assert _bits(est.data.qpos[est._root_quat]) == _bits(ref_pelvis)


def test_finish_without_self_copy_matches_a_copy() -> None:
    world = World.load("bongo", "ideal")
    a, b = StateKinematics(world), StateKinematics(world)
    rng = np.random.default_rng(4)
    q = world.stance_qpos()
    q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
    v = 0.1 * rng.standard_normal(world.nv)
    for k in (a, b):
        k.data.qpos[:] = q
        mujoco.mj_kinematics(world.model, k.data)
        mujoco.mj_comPos(world.model, k.data)
    a.qvel[:] = v
    a.finish(a.qvel)  # the estimator's call: qvel is the data's own
    b.finish(v.copy())  # another array: copied in
    assert a.matches(world.model, q, v) and b.matches(world.model, q, v)
    for name in ("qvel", "cvel", "subtree_linvel", "subtree_angmom"):
        assert _bits(getattr(a.data, name)) == _bits(getattr(b.data, name)), name
    assert not b.matches(world.model, q, v + 1e-12)


def test_estimate_stamps_its_own_state() -> None:
    world = World.load("bongo", "ideal")
    est = KinematicEstimator(world)
    sensors = S.SensorSuite(world, TrialConfig(task="bongo", plant="ideal"), np.random.default_rng(1))
    state = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    data = world.new_data()
    est.estimate(sensors.read(data), state)
    assert state.kinematics is not None and state.kinematics.matches(world.model, state.qpos, state.qvel)


def _reference_set_prop(
    world: World, qpos: np.ndarray, qvel: np.ndarray, x: float, xd: float, th: float, thd: float
) -> None:
    """The ideal plant's branch of :meth:`World.set_prop_coordinates` in its straightforward reference form."""
    pj = world._prop_joints
    R = P.ROLLER_RADIUS_M
    s, sd = x - R * th, xd - R * thd
    for name, q, v in (
        ("roller_x", x, xd),
        ("roller_spin", x / R, xd / R),
        ("board_tilt", th, thd),
        ("board_slide", s, sd),
    ):
        qa, da = pj[name]
        qpos[qa], qvel[da] = q, v


def test_set_prop_coordinates_ideal_matches_reference_loop() -> None:
    world = World.load("bongo", "ideal")
    rng = np.random.default_rng(9)
    for _ in range(100):
        x, xd, th, thd = (float(u) for u in rng.standard_normal(4) * (0.1, 0.5, 0.2, 1.0))
        base = rng.standard_normal(world.nq), rng.standard_normal(world.nv)
        q1, v1 = base[0].copy(), base[1].copy()
        q2, v2 = base[0].copy(), base[1].copy()
        world.set_prop_coordinates(q1, v1, x, xd, th, thd)
        _reference_set_prop(world, q2, v2, x, xd, th, thd)
        assert _bits(q1) == _bits(q2) and _bits(v1) == _bits(v2)
        _reference_set_prop(world, q2, v2, x, xd, th + 1e-9, thd)
        assert _bits(q1) != _bits(q2)


def test_read_with_a_zero_noise_rotation_takes_the_numpy_orientations() -> None:
    """A tick whose orientation draws are all zero (the kernel's flag is False): the
    compiled read still gives the NumPy read's measurement."""
    world = World.load("bongo", "ideal")
    config = TrialConfig(task="bongo", plant="ideal", signals=_ORIENTATION_ERRORS)
    fast = S.SensorSuite(world, config, np.random.default_rng(7))
    slow = S._NumPySensorSuite(world, config, np.random.default_rng(7))
    data = world.new_data()
    for suite in (fast, slow):
        block = np.random.default_rng(1).standard_normal((2, suite._n_draws))
        block[:, suite._quat_draws["board_orientation"]] = 0.0
        suite._block, suite._block_next = block, 0
    for _ in range(2):
        a, b = fast.read(data), slow.read(data)
        for name in ("imu_quat", "board_quat", "joint_pos", "imu_gyro", "plate_cop"):
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
    assert _bits(a.board_quat) == _bits(data.sensordata[fast._board[0]])
