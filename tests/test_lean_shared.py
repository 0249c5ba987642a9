"""The lean dynamics on the estimator's shared kinematics
(``LeanDynamics.state(..., kinematics)``): the same values bit for bit as on its own
``MjData``, staleness when the kinematics are rewritten, the fallback for kinematics of
another state, and the base policy's tick using them with unchanged torques."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel, StaleStateError
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.dynamics.lean import LeanDynamics, LeanState
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy
from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

CASES = [("stand", "ideal", False), ("bongo", "ideal", True), ("bongo", "ideal", False), ("bongo", "contact", False)]


def _world(task: str, plant: str, locked: bool) -> World:
    return World(world_xml(task, plant, PhysicsOptions(board_locked=locked)))


def _state(world: World, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = world.stance_qpos()
    q[world.actuated_qpos] += 0.03 * rng.standard_normal(world.nu)
    v = 0.1 * rng.standard_normal(world.nv)
    return q, v


FIELDS = ("qpos", "qvel", "mass_matrix", "bias", "passive", "jc", "jdot_v", "sole_pos", "sole_mat")


@pytest.mark.parametrize(("task", "plant", "locked"), CASES)
def test_shared_kinematics_give_the_same_state_bit_for_bit(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    dyn = DynamicsModel(world)
    own, shared = LeanDynamics(dyn), LeanDynamics(dyn)
    kin = StateKinematics(world)
    for seed in range(3):
        q, v = _state(world, seed)
        a = own.state(q, v, 0.1)
        b = shared.state(q, v, 0.1, kin.compute(q, v))
        assert a.mjdata is None and b.mjdata is kin.data and b.kinematics is kin
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
        rhs = np.ascontiguousarray(a.jc)
        np.testing.assert_array_equal(b.mass_solve(rhs), a.mass_solve(rhs))


def test_shared_state_goes_stale_when_the_kinematics_are_rewritten() -> None:
    world = _world("bongo", "ideal", False)
    lean = LeanDynamics(DynamicsModel(world))
    kin = StateKinematics(world)
    q, v = _state(world, 0)
    ls = lean.state(q, v, 0.0, kin.compute(q, v))
    assert ls.is_current()
    kin.compute(q, v)  # the same state, recomputed: a new estimate
    assert not ls.is_current()
    with pytest.raises(StaleStateError, match="shared kinematics"):
        ls.mass_solve(np.ascontiguousarray(ls.jc))
    with pytest.raises(StaleStateError):
        _ = ls.data


def test_kinematics_of_another_state_are_not_used() -> None:
    world = _world("bongo", "ideal", False)
    lean = LeanDynamics(DynamicsModel(world))
    kin = StateKinematics(world)
    q, v = _state(world, 0)
    q2, _ = _state(world, 1)
    ls = lean.state(q, v, 0.0, kin.compute(q2, v))
    assert ls.mjdata is None and ls.kinematics is None
    kin.invalidate()
    assert lean.state(q, v, 0.0, kin).mjdata is None
    other = StateKinematics(_world("bongo", "ideal", False))  # another model object
    assert lean.state(q, v, 0.0, other.compute(q, v)).mjdata is None


def test_base_policy_tick_on_shared_kinematics_gives_the_same_torques() -> None:
    world = _world("bongo", "ideal", False)
    opts = BasePolicyOptions(command=CommandOptions(action_basis="board_tilt", action=(0.02,)))
    a, b = BasePosePolicy(world, opts), BasePosePolicy(world, opts)
    kin = StateKinematics(world)
    for seed in range(3):
        q, v = _state(world, seed)
        tau_a = a.compute(EstimatedState(0.01 * seed, q.copy(), v.copy(), None))
        tau_b = b.compute(EstimatedState(0.01 * seed, q.copy(), v.copy(), None, kinematics=kin.compute(q, v)))
        np.testing.assert_array_equal(tau_b, tau_a)
        ls = b.last_state
        assert isinstance(ls, LeanState) and ls.mjdata is kin.data
