"""Features from the tick's shared kinematics (the estimator's) against the evaluation
on the feature map's own data, and the estimator's closed-form velocities against
the general least-squares solution."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.models.features import FeatureContext, FeatureMap, builtin_features, pose_features
from ipcontrol.policies.base_pose.inflation import board_tilt_basis
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.sensors import SensorSuite
from ipcontrol.systems.base import SystemState
from ipcontrol.world import World


def _measurements(world: World, n: int, seed: int) -> list:
    """Sensor readings (realistic noise) along a swaying motion of the joints and props."""
    sensors = SensorSuite(world, TrialConfig(task=world.task), np.random.default_rng(seed))
    data = world.new_data()
    rng = np.random.default_rng(seed + 1)
    q0 = world.stance_qpos()
    out = []
    for k in range(n):
        t = 1e-3 * k
        q = q0.copy()
        q[world.actuated_qpos] += 0.05 * np.sin(40 * t + np.arange(len(world.actuated_qpos)))
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.3 * rng.standard_normal(len(world.actuated_dofs))
        if world.has_board:
            world.set_prop_coordinates(q, v, 0.01 * np.sin(20 * t), 0.05, 0.02 * np.cos(30 * t), -0.1)
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        out.append(sensors.read(data))
    return out


def _all_features(world: World) -> list:
    feats = list(builtin_features(world).values())
    if world.has_roller:
        feats += pose_features(world, board_tilt_basis(world), world.stance_qpos())
    return feats


@pytest.mark.parametrize("task", ["bongo", "seesaw", "stand"])
def test_features_from_shared_kinematics_equal_own_evaluation(task: str) -> None:
    world = World.load(task, "ideal")
    est = KinematicEstimator(world)
    fmap = FeatureMap(world, _all_features(world))
    state = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    for meas in _measurements(world, 25, 3):
        est.estimate(meas, state)
        assert state.kinematics is est.kinematics
        assert state.kinematics.matches(world.model, state.qpos, state.qvel)
        shared = fmap.at(state)
        own = fmap(SystemState(state.qpos, state.qvel))  # kinematics on the map's own data
        np.testing.assert_array_equal(shared, own)
        # the kinematics the estimator left are those a fresh computation gives
        fresh = StateKinematics(world).compute(state.qpos, state.qvel)
        for name in ("xpos", "xmat", "subtree_com", "subtree_linvel", "cvel", "site_xpos"):
            np.testing.assert_array_equal(getattr(fresh.data, name), getattr(state.kinematics.data, name), name)


def test_shared_kinematics_are_not_read_for_another_state_or_model() -> None:
    world = World.load("bongo", "ideal")
    est = KinematicEstimator(world)
    fmap = FeatureMap(world, _all_features(world))
    state = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    est.estimate(_measurements(world, 3, 5)[-1], state)
    before = fmap.at(state)
    state.qvel[world.actuated_dofs[0]] += 0.5  # edited after the estimate: stale kinematics
    assert not state.kinematics.matches(world.model, state.qpos, state.qvel)
    after = fmap.at(state)
    np.testing.assert_array_equal(after, fmap(SystemState(state.qpos, state.qvel)))
    assert not np.array_equal(after, before)
    other = World.load("bongo", "ideal")  # same description, another model object
    assert not est.kinematics.matches(other.model, state.qpos, state.qvel)
    est.kinematics.invalidate()
    assert not est.kinematics.valid


def test_context_prop_equals_world_prop_state() -> None:
    for task in ("bongo", "seesaw"):
        world = World.load(task, "ideal")
        data = world.new_data()
        for meas in _measurements(world, 4, 7):
            est = KinematicEstimator(world)
            st = est.estimate(meas, EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None))
            data.qpos[:], data.qvel[:] = st.qpos, st.qvel
            mujoco.mj_forward(world.model, data)
            p = world.prop_state(data)
            assert FeatureContext(world, data).prop() == (p.board_angle, p.board_rate, p.roller_x, p.roller_xdot)


@pytest.mark.parametrize("task", ["bongo", "stand"])
def test_closed_form_velocities_equal_least_squares(task: str) -> None:
    world = World.load(task, "ideal")
    fast, general = KinematicEstimator(world), KinematicEstimator(world)
    assert fast._closed_form
    general._closed_form = False  # np.linalg.solve and lstsq on the Jacobian blocks
    for meas in _measurements(world, 20, 9):
        a = fast.estimate(meas, EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None))
        b = general.estimate(meas, EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None))
        np.testing.assert_array_equal(a.qpos, b.qpos)
        np.testing.assert_allclose(a.qvel, b.qvel, rtol=0, atol=1e-13)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_feature_that_is_not_finite_is_named(bad: float) -> None:
    """The finiteness check (compiled when numba is there) names the bad feature."""
    from ipcontrol.errors import InvalidValue
    from ipcontrol.models.features import Feature
    from ipcontrol.world import World

    world = World.load("bongo", "ideal")
    table = builtin_features(world)
    broken = Feature("broken", lambda c: bad, "m", "always bad")
    fmap = FeatureMap(world, [table["roller.x"], broken])
    data = world.new_data()
    data.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(world.model, data)
    ctx = FeatureContext(world, data, computed=True)
    with pytest.raises(InvalidValue, match="broken"):
        fmap.evaluate(ctx, data.qpos, data.qvel)
    ok = FeatureMap(world, [table["roller.x"]])
    assert np.isfinite(ok.evaluate(ctx, data.qpos, data.qvel)).all()
