"""The per-tick pose inflation (:meth:`PoseInflation.joints`, the closed-form
one-action LWR, compiled and NumPy) against the full-pose reference
:meth:`PoseInflation.inflate` (``np.linalg.solve`` of the weighted normal equations,
then ``mj_integratePos``) over the whole command range and beyond the grid."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.policies.base_pose import _kernels
from ipcontrol.policies.base_pose.inflation import PoseInflation
from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy, CommandOptions, InflationOptions
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions

BOUND_RAD = 1e-12
"""Largest accepted difference from the reference on the grid (|a| ≤ 0.15) [rad]
(rounding: the two solve the same 2 x 2 system in different orders)."""
BOUND_OUTSIDE_RAD = 1e-10
"""The same beyond the grid, where the far grid points' weights make the 2 x 2 system
less well conditioned (measured: 3e-12 rad at |a| = 0.2)."""


@pytest.fixture(scope="module")
def inflation() -> PoseInflation:
    world = World.load("bongo", "ideal", PhysicsOptions(board_locked=True))
    policy = BasePosePolicy(world, BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))
    assert policy.inflation is not None
    return policy.inflation


def _reference(inf: PoseInflation, a: float) -> np.ndarray:
    return inf.inflate(np.array([a]))[inf._joint_qpos]


@pytest.mark.parametrize("compiled", [False, True] if _kernels.AVAILABLE else [False])
def test_joints_equal_the_full_pose_inflation(inflation: PoseInflation, compiled: bool) -> None:
    inflation.compiled = compiled
    assert inflation._closed_form
    # the grid covers ±0.15; the task policy's command is bounded by 0.1; beyond the
    # grid the fit extrapolates (both ways alike)
    commands = np.concatenate([np.linspace(-0.2, 0.2, 401), [0.0, 1e-9, -0.0731, 0.15, 0.3]])
    worst = {True: 0.0, False: 0.0}
    for a in commands:
        got = inflation.joints(np.array([a]))
        inside = abs(a) <= 0.15
        worst[inside] = max(worst[inside], float(np.max(np.abs(got - _reference(inflation, float(a))))))
    assert worst[True] <= BOUND_RAD, worst
    assert worst[False] <= BOUND_OUTSIDE_RAD, worst
    # the correction is not trivially zero: the test would see a missing correction
    lin = inflation.linear(np.array([0.1]))[inflation._joint_qpos]
    assert np.max(np.abs(inflation.joints(np.array([0.1])) - lin)) > 1e-5


def test_joints_at_zero_is_the_reference_pose(inflation: PoseInflation) -> None:
    np.testing.assert_allclose(inflation.joints(np.zeros(1)), inflation.q_ref[inflation._joint_qpos], atol=1e-14)


def test_joints_repeat_and_fresh_results(inflation: PoseInflation) -> None:
    q1 = inflation.joints(np.array([0.05]))
    assert inflation.joints(np.array([0.05])) is q1  # cached for the same command
    q2 = inflation.joints(np.array([0.06]))
    assert q2 is not q1 and not np.array_equal(q1, q2)


def test_joints_without_correction_are_linear() -> None:
    world = World.load("bongo", "ideal", PhysicsOptions(board_locked=True))
    policy = BasePosePolicy(
        world,
        BasePolicyOptions(
            command=CommandOptions(action_basis="board_tilt"), inflation=InflationOptions(correction=False)
        ),
    )
    inf = policy.inflation
    assert inf is not None
    for a in (-0.1, 0.03, 0.12):
        np.testing.assert_allclose(inf.joints(np.array([a])), _reference(inf, a), atol=BOUND_RAD, rtol=0)
