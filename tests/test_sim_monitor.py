"""The trial loop's compiled monitoring (``ipcontrol.sim._monitor``) against the NumPy
code it replaced: :func:`~ipcontrol.sim.failures.foot_status` with the world-CoP
transform the runner used to write per sole, and :meth:`World.prop_state`.  Equal to
round-off (the 3 x 3 products are written out in another order than BLAS's)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.sim import TrialConfig
from ipcontrol.sim._monitor import COMPILED, FootMonitor, PropMonitor
from ipcontrol.sim.failures import foot_status
from ipcontrol.sim.sensors import SensorSuite
from ipcontrol.world import World

pytestmark = pytest.mark.skipif(not COMPILED, reason="numba not installed")


def _states(world: World, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses off the stance (joints, prop and root perturbed) with random velocities."""
    rng = np.random.default_rng(seed)
    q0 = world.stance_qpos()
    out = []
    for _ in range(n):
        q = q0.copy()
        q[world.actuated_qpos] += 0.05 * rng.standard_normal(len(world.actuated_qpos))
        v = 0.3 * rng.standard_normal(world.nv)
        out.append((q, v))
    return out


def _reference_block(world: World, data: mujoco.MjData, forces: np.ndarray, moments: np.ndarray) -> np.ndarray:
    """The runner's per-sole trace columns before the monitor (copied from it)."""
    feet = foot_status(world, data, forces, moments)
    cops = np.empty((2, 7))
    for i, sid in enumerate(world.sole_sites[s] for s in ("left", "right")):
        world_cop = data.site_xpos[sid] + data.site_xmat[sid].reshape(3, 3) @ np.array([*feet.cop[i], 0.0])
        cops[i] = (
            world_cop[0],
            world_cop[1],
            feet.cop_margin[i],
            feet.normal_force[i],
            feet.slip[i],
            feet.lift[i],
            feet.tilt[i],
        )
    return cops


@pytest.mark.parametrize(
    ("task", "plant"), [("bongo", "ideal"), ("bongo", "contact"), ("seesaw", "ideal"), ("stand", "contact")]
)
def test_foot_monitor_equals_foot_status(task: str, plant: str) -> None:
    world = World.load(task, plant)
    sensors = SensorSuite(world, TrialConfig(task=task, plant=plant), np.random.default_rng(0))
    monitor = FootMonitor(world)
    assert monitor.compiled
    data = world.new_data()
    rng = np.random.default_rng(1)
    checked = 0
    for q, v in _states(world, 6, 4):
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(world.model, data)
        forces, moments = sensors.true_foot_wrenches(data)
        nan = forces.copy()
        nan[1] = np.nan
        cases = [
            (forces, moments),
            (forces * 0.0, moments),  # unloaded: the 1e-9 guard
            (forces + 1e3 * rng.standard_normal((2, 3)), moments + 50.0 * rng.standard_normal((2, 3))),
            (nan, moments),
        ]
        for f, m in cases:
            block = np.full((2, 7), -7.0)
            got = monitor.status(data, f, m, block)
            want = foot_status(world, data, f, m)
            # the wrench-only values are the same operations: bit for bit
            for name in ("normal_force", "cop", "cop_margin", "tangential_ratio"):
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
            for name in ("slip", "lift"):
                np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12, atol=1e-14)
            # arccos near 0 amplifies the cosine's round-off (d tilt = d cos / sin tilt)
            np.testing.assert_allclose(got.tilt, want.tilt, rtol=1e-9, atol=1e-8)
            ref = _reference_block(world, data, f, m)
            np.testing.assert_allclose(block[:, :6], ref[:, :6], rtol=1e-12, atol=1e-14)
            np.testing.assert_array_equal(block[:, 6], got.tilt)
            checked += 1
    assert checked == 24


def test_foot_monitor_sees_the_soles_move() -> None:
    """Not a constant: lifting the pelvis lifts both soles by the same amount."""
    world = World.load("bongo", "ideal")
    monitor, data = FootMonitor(world), world.new_data()
    data.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(world.model, data)
    f, m = np.tile([0.0, 0.0, 400.0], (2, 1)), np.zeros((2, 3))
    before = monitor.status(data, f, m)
    data.qpos[2] += 0.01
    mujoco.mj_forward(world.model, data)
    after = monitor.status(data, f, m)
    np.testing.assert_allclose(after.lift - before.lift, 0.01, atol=1e-9)
    np.testing.assert_array_equal(after.cop_margin, min(world.sole_half_size))


def test_foot_monitor_without_the_kernel_is_foot_status() -> None:
    world = World.load("seesaw", "ideal")
    monitor, data = FootMonitor(world, compiled=False), world.new_data()
    data.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(world.model, data)
    f, m = np.array([[1.0, 2.0, 300.0], [-1.0, 0.5, 250.0]]), np.array([[1.0, -2.0, 0.0], [0.5, 0.5, 0.0]])
    block = np.empty((2, 7))
    got, want = monitor.status(data, f, m, block), foot_status(world, data, f, m)
    np.testing.assert_array_equal(got.tilt, want.tilt)
    np.testing.assert_array_equal(block, _reference_block(world, data, f, m))


@pytest.mark.parametrize(
    ("task", "plant"), [("bongo", "ideal"), ("bongo", "contact"), ("seesaw", "ideal"), ("stand", "ideal")]
)
def test_prop_monitor_equals_world_prop_state(task: str, plant: str) -> None:
    world = World.load(task, plant)
    props, data = PropMonitor(world), world.new_data()
    assert props.compiled  # with or without a plank
    for q, v in _states(world, 8, 5):
        data.qpos[:], data.qvel[:] = q, v
        if world.has_roller:
            world.set_prop_coordinates(data.qpos, data.qvel, 0.03, 0.2, -0.05, 0.4)
        mujoco.mj_forward(world.model, data)
        out = np.full(6, -7.0)
        got, want = props.state(data, out), world.prop_state(data)
        g, w = np.array(list(vars(got).values())), np.array(list(vars(want).values()))
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(out, g)
        if world.has_roller:
            assert abs(got.roller_xdot) > 1e-3 and abs(got.board_rate) > 1e-3  # moving: the velocity terms count
