"""The optional second action of the bongo-board controller ``rhc`` (thesis §6.2.1: "We
limited the available action space to one or two dimensions, depending on the trial"):
the least-inertia CoM shift ``com_shift_basis`` and ``task_model.second_action=com_shift``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.cache import ModelCache
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.base_pose import ACTION_BASES, BasePolicyOptions, board_tilt_basis, com_shift_basis
from ipcontrol.tasks.bongo import BongoController, BongoOptions
from ipcontrol.tasks.bongo.options import DEFAULT_DAMPER_GAIN
from ipcontrol.world import World
from ipcontrol.world.worlds import world_xml

SHIFT = {"task_model": {"second_action": "com_shift"}}
SHARED = ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate", "pose.board_tilt")


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


@pytest.fixture(scope="module")
def cache() -> ModelCache:
    return ModelCache()


@pytest.fixture(scope="module")
def one(world: World, cache: ModelCache) -> BongoController:
    return BongoController(world, cache=cache)  # no option passed


@pytest.fixture(scope="module")
def two(world: World, cache: ModelCache) -> BongoController:
    return BongoController(world, from_dict(BongoOptions, SHIFT), cache=cache)


def _constraint_rows(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """``(M, Jc, J_com,x, tilt dof, roller dof)`` at the stance of ``world``."""
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    m = world.model
    tilt = int(m.jnt_dofadr[m.joint("board_tilt").id])
    roller = int(m.jnt_dofadr[m.joint("roller_x").id])
    return st.mass_matrix, st.jc, st.com_jacobian[0], tilt, roller


def test_com_shift_basis_meets_its_constraints_and_is_least_inertia(world: World) -> None:
    U = com_shift_basis(world)
    assert U.shape == (world.nv, 1)
    dq = U[:, 0]
    M, Jc, jcom, tilt, roller = _constraint_rows(world)
    assert abs(dq[tilt]) < 1e-9 and abs(dq[roller]) < 1e-9
    assert jcom @ dq == pytest.approx(1.0, abs=1e-9)
    scale = max(1.0, float(np.max(np.abs(Jc))) * float(np.linalg.norm(dq)))
    assert np.max(np.abs(Jc @ dq)) < 1e-9 * scale
    # independent solve: a particular solution plus the null space of the constraints,
    # minimising the inertia norm over the null-space coordinates
    C = np.vstack([Jc, np.eye(world.nv)[[tilt, roller]], jcom[None, :]])
    d = np.zeros(C.shape[0])
    d[-1] = 1.0
    x_p = np.linalg.lstsq(C, d, rcond=None)[0]
    _, s, Vt = np.linalg.svd(C)
    N = Vt[int(np.sum(s > 1e-10 * s[0])) :].T
    z = np.linalg.solve(N.T @ M @ N, -N.T @ M @ x_p)
    ref = x_p + N @ z
    assert np.allclose(dq, ref, rtol=0, atol=1e-7 * np.linalg.norm(ref))
    assert dq @ M @ dq <= ref @ M @ ref * (1 + 1e-9)
    # a tangent move along any constraint-keeping direction costs more inertia
    rng = np.random.default_rng(0)
    for _ in range(3):
        e = N @ rng.standard_normal(N.shape[1])
        e *= 1e-3 / np.linalg.norm(e)
        assert (dq + e) @ M @ (dq + e) > dq @ M @ dq


def test_com_shift_basis_on_the_locked_board_keeps_the_joint_part(world: World) -> None:
    phys = dataclasses.replace(world.description.physics, board_locked=True)
    locked = World(world_xml("bongo", "ideal", phys))
    assert locked.nv != world.nv  # the board's and the roller's joints are gone
    Uf, Ul = com_shift_basis(world), com_shift_basis(locked)
    assert np.array_equal(Ul[locked.actuated_dofs, 0], Uf[world.actuated_dofs, 0])
    st = DynamicsModel(locked).state(locked.stance_qpos(), np.zeros(locked.nv))
    assert np.max(np.abs(st.jc @ Ul[:, 0])) < 1e-8


def test_the_two_axis_controller_model_and_levels(world: World, one: BongoController, two: BongoController) -> None:
    m1, m2 = one.model, two.model
    assert (m1.n_actions, m1.n_states) == (1, 6)
    assert (m2.n_actions, m2.n_states) == (2, 8)  # fixed-body 4 + 2 pose axes x (position, rate)
    assert m2.features == (*m1.features, "pose.com_shift", "pose.com_shift_rate")
    # the base policy has the two-column basis [board_tilt, com_shift]
    base = two.cascade.base
    assert np.array_equal(base.basis, np.hstack([board_tilt_basis(world), com_shift_basis(world)]))
    # a CoM-shift command moves the CoM towards +x relative to the roller, and the body's
    # pose along its own axis, within one node
    B = m2.B
    col = B[:, 1]
    assert col[m2.features.index("com_rel_roller.x")] > 0
    assert col[m2.features.index("com_rel_roller.x_rate")] > 0
    assert col[m2.features.index("pose.com_shift")] > 0
    # command.0 on the features both models have: the same column to the identification's
    # accuracy.  Not bit for bit: the two-axis base policy's kinematic correction is a 2-D
    # locally weighted fit over a 13 x 13 action grid (the one-axis one a 1-D fit over 13
    # points), evaluated at (a, 0); the loops differ at second order in the action and so
    # do their rollouts (measured: 0.4 % of the column's norm, ≤ 1.1 % per entry).
    rows = [m2.features.index(f) for f in m1.features]
    b1 = m1.B[:, 0]
    assert np.linalg.norm(B[rows, 0] - b1) <= 0.03 * np.linalg.norm(b1)
    # the damper acts through board_tilt only: K = [[c], [0]] (the 2 x 1 path, not the 1 x 1 one)
    damper = two.cascade.policies[1]
    assert damper.gain.shape == (2, 1) and not damper._scalar
    assert np.array_equal(damper.gain, [[DEFAULT_DAMPER_GAIN], [0.0]])
    damper.set_command(np.array([0.03, 0.01]))
    v = np.zeros(world.nv)
    v[world.model.jnt_dofadr[world.model.joint("roller_x").id]] = 0.2
    u = damper.compute(EstimatedState(0.0, world.stance_qpos(), v, None))
    assert u == pytest.approx([0.03 - DEFAULT_DAMPER_GAIN * 0.2, 0.01], abs=1e-12)
    # the RHC: per-action bounds, weights so that both actions at their bounds cost the same
    cost = two.task.solver.cost
    opt = two.options.rhc
    assert np.array_equal(cost.action_bound, [opt.action_bound, opt.second_action_bound])
    R = np.diag(cost.R)
    assert R[0] * opt.action_bound**2 == pytest.approx(R[1] * opt.second_action_bound**2, rel=1e-12)
    # the observer's input disturbance covers both actions; the trace keys get u1
    assert two.task.observer is not None and two.task.observer.n_input == 2
    keys = list(two.internals())
    assert keys[keys.index("u0") + 1] == "u1" and "input_disturbance_1" in keys
    assert "u1" not in one.internals() and "input_disturbance_1" not in one.internals()


def test_with_the_option_off_the_task_model_is_the_one_action_model(world: World, one: BongoController) -> None:
    off = BongoController(
        world,
        from_dict(BongoOptions, {"task_model": {"second_action": "none"}, "rhc": {"second_action_bound": 0.05}}),
        cache=ModelCache(),
    )
    assert off.model is not one.model  # built again, not served from the same cache
    assert off.model.features == one.model.features
    assert np.array_equal(off.model.A, one.model.A)
    assert np.array_equal(off.model.B, one.model.B)
    assert list(off.internals()) == list(one.internals())
    assert off.cascade.policies[1]._scalar  # the one-action damper keeps its fast path


def test_bad_second_action_options_give_clear_errors() -> None:
    cases: list[tuple[dict[str, object], str]] = [
        ({"task_model": {"second_action": "tilt_and_shift"}}, "task_model.second_action"),
        ({"task_model": {"second_action": "both"}}, "task_model.second_action"),
        *(
            ({**SHIFT, "rhc": {"second_action_bound": bad}}, "rhc.second_action_bound")
            for bad in (0.0, -0.01, math.nan, math.inf, "0.02")
        ),
        ({**SHIFT, "base": {"command": {"action_basis": "board_tilt"}}}, "base.command.action_basis"),
        ({"base": {"command": {"action_basis": "board_tilt+com_shift"}}}, "base.command.action_basis"),
    ]
    for data, key in cases:
        with pytest.raises(InvalidOption) as err:
            from_dict(BongoOptions, data)
        assert err.value.key == key, data
    with pytest.raises(InvalidOption, match="com_shift"):
        from_dict(BongoOptions, {"task_model": {"second_action": "tilt_and_shift"}})
    ok = from_dict(BongoOptions, {**SHIFT, "base": {"command": {"action_basis": "board_tilt+com_shift"}}})
    assert ok.base_options(None).command.action_basis == "board_tilt+com_shift"
    assert BongoOptions().base_options(None).command.action_basis == "board_tilt"
    assert "board_tilt+com_shift" in ACTION_BASES
    with pytest.raises(InvalidOption, match=r"board_tilt\+com_shift"):
        from_dict(BasePolicyOptions, {"command": {"action_basis": "com_shift+board_tilt"}})


def test_a_short_ideal_trial_with_two_actions_balances() -> None:
    from ipcontrol.experiments import run_trial
    from ipcontrol.sim import TrialConfig

    cfg = TrialConfig(task="bongo", controller="rhc", duration_s=3, controller_options=SHIFT)
    result = run_trial(cfg)
    assert result.summary["balanced"], result.summary
    names = result.trace.names
    assert "ctrl.u0" in names and "ctrl.u1" in names and "ctrl.input_disturbance_1" in names
    u1 = result.trace["ctrl.u1"]
    assert np.all(np.isfinite(u1)) and np.max(np.abs(u1)) <= 0.02 + 1e-9
