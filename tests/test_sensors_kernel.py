"""The compiled sensor read (:func:`ipcontrol.sim.sensors._read_loops`) against the
NumPy path it replaces: the same measurement, true loads and generator stream, bit for
bit, over a trial's worth of ticks on the ideal and contact plants with every sensor
error on (noise, biases, scale errors, zero offsets, delays)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.sim import TrialConfig
from ipcontrol.sim import sensors as S
from ipcontrol.sim.config import SignalNoise
from ipcontrol.world import World

pytestmark = pytest.mark.skipif(not S.COMPILED, reason="numba not installed")

_ERRORS = {
    "joint_pos": SignalNoise(noise_std=1e-3, bias=0.01, scale_error_std=0.05, delay_ms=3.0),
    "joint_vel": SignalNoise(noise_std=5e-3, scale_error_std=0.02),
    "joint_torque": SignalNoise(noise_std=0.5, scale_error_std=0.1, delay_ms=1.0),
    "foot_force": SignalNoise(noise_std=2.0, bias=1.0, scale_error_std=0.03, delay_ms=2.0),
    "foot_moment": SignalNoise(noise_std=0.2, bias=-0.1),
    "imu_orientation": SignalNoise(noise_std=1e-3, bias=0.01, delay_ms=2.0),
    "imu_gyro": SignalNoise(noise_std=2e-3, bias=1e-3, delay_ms=1.0),
    "imu_accel": SignalNoise(bias=0.3, scale_error_std=0.01),
    "board_orientation": SignalNoise(noise_std=2e-3, bias=-0.02),
    "board_gyro": SignalNoise(noise_std=2e-3, scale_error_std=0.02),
    "plate_force": SignalNoise(noise_std=2.0, bias=3.0),
    "plate_cop": SignalNoise(noise_std=5e-4, delay_ms=4.0),
}

_FIELDS = (
    "time",
    "joint_pos",
    "joint_vel",
    "joint_torque",
    "foot_force",
    "foot_moment",
    "imu_quat",
    "imu_gyro",
    "imu_accel",
    "board_quat",
    "board_gyro",
    "plate_force_z",
    "plate_cop",
)


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


@pytest.mark.parametrize(
    ("task", "plant", "errors"),
    [
        ("bongo", "ideal", True),
        ("bongo", "contact", True),
        ("bongo", "ideal", False),  # the defaults: white noise only
        ("stand", "contact", True),  # no board, no plate
    ],
)
def test_compiled_read_is_bit_identical_to_numpy(task: str, plant: str, errors: bool) -> None:
    world = World.load(task, plant)
    config = TrialConfig(task=task, plant=plant)
    if errors:
        config = TrialConfig(task=task, plant=plant, signals=_ERRORS, joint_zero_offset_std_rad=0.01)
    fast = S.SensorSuite(world, config, np.random.default_rng(7))
    slow = S._NumPySensorSuite(world, config, np.random.default_rng(7))
    assert fast.compiled and not slow.compiled
    m, data = world.model, world.new_data()
    rng = np.random.default_rng(3)
    data.qpos[:] = world.stance_qpos()
    ticks = round(1.0 / config.control_dt)  # one simulated second: a trial's worth
    for k in range(ticks):
        # a falling, kicked robot: contacts make and break, the plate's CoP moves
        data.ctrl[:] = 5.0 * rng.standard_normal(m.nu)
        if k % 50 == 0:
            data.qvel[:] += 0.2 * rng.standard_normal(m.nv)
        mujoco.mj_step(m, data)
        mujoco.mj_forward(m, data)
        a, b = fast.read(data), slow.read(data)
        for name in _FIELDS:
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), (k, name)
        ta, tb = fast.last_truth, slow.last_truth
        assert ta is not None and tb is not None
        for name in ("time", "foot_force", "foot_moment", "plate_force_z", "plate_cop"):
            assert _bits(getattr(ta, name)) == _bits(getattr(tb, name)), (k, name)
    # the generators are in the same place (same draws in the same order)
    assert fast.rng.standard_normal() == slow.rng.standard_normal()


def test_compiled_read_detects_a_changed_input() -> None:
    """The comparison above can fail: a changed scale factor shows up in the reading."""
    world = World.load("bongo", "ideal")
    config = TrialConfig(task="bongo")
    fast = S.SensorSuite(world, config, np.random.default_rng(7))
    slow = S._NumPySensorSuite(world, config, np.random.default_rng(7))
    fast._scale[fast._slices["joint_vel"].start + 4] += 1e-12
    data = world.new_data()
    data.qpos[:] = world.stance_qpos()
    data.qvel[:] = 0.1
    mujoco.mj_forward(world.model, data)
    a, b = fast.read(data), slow.read(data)
    assert _bits(a.joint_pos) == _bits(b.joint_pos)
    assert _bits(a.joint_vel) != _bits(b.joint_vel)
