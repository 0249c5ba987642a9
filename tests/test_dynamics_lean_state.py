"""The base policy's per-tick glue against its straightforward reference form, bit
for bit: the lean state's sole frames gathered with ``take`` from views
kept per ``MjData`` (instead of fancy indexing ``site_xpos``/``site_xmat`` each tick),
its input check as one compiled call (:func:`~ipcontrol.dynamics.lean._finite_state`),
the shared path's cached ``qfrc_bias``/``qfrc_passive`` views, the mass solve's
dtype test, and the base policy's kept reference-joint view and torque check."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ipcontrol import _compiled
from ipcontrol.dynamics import DynamicsModel, StaleStateError
from ipcontrol.dynamics import lean as LEAN
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.dynamics.lean import LeanDynamics, LeanState
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy
from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.world import World
from test_lean_shared import FIELDS, _state, _world

CASES = [("stand", "ideal", False), ("bongo", "ideal", True), ("bongo", "ideal", False)]


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _reference_state_shared(
    lean: LeanDynamics, q: np.ndarray, v: np.ndarray, time: float, kin: StateKinematics
) -> tuple[np.ndarray, ...]:
    """``LeanDynamics._state_shared`` in its straightforward reference form (its arrays; the
    MuJoCo stages rerun on the same inputs, so the same values)."""
    m, d = lean.model, kin.data
    sole_calls, support_calls = lean._calls(d)
    mujoco.mj_crb(m, d)
    mujoco.mj_factorM(m, d)
    mujoco.mj_passive(m, d)
    bias = np.empty(lean._vshape)
    mujoco.mj_rne(m, d, 0, bias)
    d.qfrc_bias[:] = bias
    M = np.empty(lean._mshape)
    mujoco.mj_fullM(m, d, M)
    J, jdot_v = lean._feet_rows(v, sole_calls, support_calls, d)
    return (
        q,
        v,
        M,
        bias,
        d.qfrc_passive.copy(),
        J,
        jdot_v,
        d.site_xpos[lean._sites],
        d.site_xmat[lean._sites].reshape(-1, 3, 3),
    )


def _assert_fresh(ls: LeanState, d: mujoco.MjData) -> None:
    """The arrays handed out are the tick's own: none is a view of the scratch data
    or of the Jacobian buffers."""
    lean = ls.source
    bufs = (d.qpos, d.qvel, d.site_xpos, d.site_xmat, d.qfrc_bias, d.qfrc_passive, lean._J, lean._Jd, lean._Js)
    for name in FIELDS:
        arr = getattr(ls, name)
        for buf in bufs:
            assert not np.shares_memory(arr, buf), name


@pytest.mark.parametrize(("task", "plant", "locked"), CASES)
def test_shared_state_equals_the_previous_construction_bit_for_bit(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    lean = LeanDynamics(DynamicsModel(world))
    kin = StateKinematics(world)
    for seed in range(3):
        q, v = _state(world, seed)
        ls = lean.state(q, v, 0.1, kin.compute(q, v))
        assert ls.mjdata is kin.data
        got = tuple(getattr(ls, name) for name in FIELDS)
        before = [a.copy() for a in got]
        ref = _reference_state_shared(lean, ls.qpos, ls.qvel, 0.1, kin)
        for name, a, r in zip(FIELDS, got, ref, strict=True):
            assert a.shape == r.shape and a.flags.c_contiguous, name
            assert _bits(a) == _bits(r), name
        np.testing.assert_array_equal(kin.data.qfrc_bias, ls.bias)
        _assert_fresh(ls, kin.data)
        # a later tick (another state) leaves this tick's arrays alone
        q2, v2 = _state(world, seed + 10)
        lean.state(q2, v2, 0.2, kin.compute(q2, v2))
        for name, a, b in zip(FIELDS, got, before, strict=True):
            assert _bits(a) == _bits(b), name


@pytest.mark.parametrize(("task", "plant", "locked"), [*CASES, ("bongo", "contact", False)])
def test_own_state_sole_frames_equal_fancy_indexing(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    lean = LeanDynamics(DynamicsModel(world))
    d = lean.data
    for seed in range(3):
        q, v = _state(world, seed)
        ls = lean.state(q, v, 0.1)
        assert ls.mjdata is None
        pos, mat = d.site_xpos[lean._sites], d.site_xmat[lean._sites].reshape(-1, 3, 3)
        assert ls.sole_pos.shape == pos.shape and ls.sole_mat.shape == mat.shape
        assert _bits(ls.sole_pos) == _bits(pos) and _bits(ls.sole_mat) == _bits(mat)
        _assert_fresh(ls, d)


def _old_check(q: np.ndarray, v: np.ndarray) -> bool:
    return math.isfinite(float(q @ q) + float(v @ v))


def test_finite_state_check_matches_the_expression_it_replaces() -> None:
    rng = np.random.default_rng(0)
    q, v = rng.standard_normal(45), rng.standard_normal(44)
    cases = [(q, v)]
    for arr, i, bad in ((0, 3, math.nan), (1, 7, math.inf), (1, 0, -math.inf), (0, 44, 1e200)):
        qq, vv = q.copy(), v.copy()
        (qq, vv)[arr][i] = bad
        cases.append((qq, vv))
    expected = [True, False, False, False, False]
    py = getattr(LEAN._finite_state, "py_func", LEAN._finite_state)
    with np.errstate(over="ignore", invalid="ignore"):
        for (qq, vv), want in zip(cases, expected, strict=True):
            assert _old_check(qq, vv) is want
            assert bool(py(qq, vv)) is want
            assert bool(LEAN._finite_state(qq, vv)) is want


def test_lean_state_rejects_non_finite_input() -> None:
    world = _world("bongo", "ideal", False)
    lean = LeanDynamics(DynamicsModel(world))
    q, v = _state(world, 0)
    v[5] = math.nan
    with pytest.raises(InvalidValue, match="finite"):
        lean.state(q, v)


def test_mass_solve_fast_path_equals_the_converting_path() -> None:
    world = _world("bongo", "ideal", False)
    lean = LeanDynamics(DynamicsModel(world))
    kin = StateKinematics(world)
    q, v = _state(world, 1)
    ls = lean.state(q, v, 0.0, kin.compute(q, v))
    rhs = np.ascontiguousarray(ls.jc)
    fast = ls.mass_solve(rhs)
    for other in (np.asfortranarray(rhs), rhs.astype(">f8"), rhs.astype(np.float32).astype(np.float64)):
        slow = ls.mass_solve(other)
        ref = ls.mass_solve(np.ascontiguousarray(other, dtype=float))
        assert _bits(slow) == _bits(ref)
    assert _bits(ls.mass_solve(np.asfortranarray(rhs))) == _bits(fast)
    assert _bits(ls.mass_solve(rhs.astype(">f8"))) == _bits(fast)
    assert _bits(ls.mass_solve(rhs[2])) == _bits(fast[2])
    # still stale once the shared kinematics are rewritten, or after a later tick
    kin.compute(q, v)
    with pytest.raises(StaleStateError, match="shared kinematics"):
        ls.mass_solve(rhs)
    own = lean.state(q, v, 0.0)
    lean.state(q, v, 0.0)
    with pytest.raises(StaleStateError, match="stale"):
        own.mass_solve(rhs)


@pytest.mark.skipif(_compiled._numba is None, reason="numba not installed")
def test_compiled_helpers_are_compiled() -> None:
    assert hasattr(LEAN._finite_state, "py_func")


def _policy() -> tuple[World, BasePosePolicy]:
    world = _world("bongo", "ideal", False)
    return world, BasePosePolicy(world, BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))


def test_policy_reference_joints_view() -> None:
    policy = _policy()[1]
    assert _bits(policy._q_ref_aq) == _bits(policy.q_ref[policy._aq])
    assert isinstance(policy._aq, slice) and np.shares_memory(policy._q_ref_aq, policy.q_ref)


def test_policy_non_finite_torques_fall_back() -> None:
    world, policy = _policy()
    q, v = _state(world, 2)
    good = policy.compute(EstimatedState(0.0, q, v, None))
    assert np.all(np.isfinite(good))
    n = policy.internal("fallbacks")
    policy._torques_compiled = lambda ls, a: (np.full(world.nu, math.nan), None)  # type: ignore[method-assign]
    policy._torques_fast = policy._torques_compiled  # type: ignore[method-assign]
    held = policy.compute(EstimatedState(0.001, q, v, None))
    assert _bits(held) == _bits(good) and held is not good
    assert policy.internal("fallbacks") == n + 1
