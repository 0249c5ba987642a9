"""Action bases by the minimum-inertia rule on any world (models/actions.py,
policies/base_pose/inflation.py).

``tests/data/bongo_action_bases.npz`` holds ``board_tilt_basis`` and
``com_shift_basis`` of the bongo worlds (free board, locked board, contact plant) as
computed by their dedicated bongo-only construction; the generic rule must give them
again."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models import actions as actions_module
from ipcontrol.models.actions import (
    action_choices,
    builtin_action,
    complete_displacement,
    condition_choices,
    design_world,
    min_inertia_basis,
    prop_coordinates,
    resolve_actions,
)
from ipcontrol.models.features import resolve_features
from ipcontrol.models.reduce import reduce
from ipcontrol.policies.base_pose.inflation import board_tilt_basis, com_shift_basis, design_basis
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.world.world import World
from ipcontrol.world.worlds import world_xml

REFERENCE = Path(__file__).parent / "data" / "bongo_action_bases.npz"


def _bongo_worlds() -> dict[str, World]:
    free = World.load("bongo", "ideal")
    phys = dataclasses.replace(free.description.physics, board_locked=True)
    return {
        "free": free,
        "locked": World(world_xml("bongo", "ideal", phys)),
        "contact": World.load("bongo", "contact"),
    }


@pytest.fixture(scope="module")
def bongo_worlds() -> dict[str, World]:
    return _bongo_worlds()


@pytest.mark.parametrize("variant", ["free", "locked", "contact"])
def test_bongo_bases_are_the_generic_rule_with_their_conditions(bongo_worlds: dict[str, World], variant: str) -> None:
    ref = np.load(REFERENCE)
    world = bongo_worlds[variant]
    for name, fn in (("board_tilt", board_tilt_basis), ("com_shift", com_shift_basis)):
        U = fn(world)
        expected = ref[f"{name}_{variant}"]
        assert U.shape == expected.shape == (world.nv, 1)
        assert np.max(np.abs(U - expected)) <= 1e-12


def test_the_bongo_bases_are_thin_specialisations(bongo_worlds: dict[str, World]) -> None:
    free = bongo_worlds["free"]
    assert prop_coordinates(free) == ("board_tilt", "roller_x")
    tilt = min_inertia_basis(free, {"board_tilt": 1.0, "com.x": 0.0}, hold=("roller_x",))
    shift = min_inertia_basis(free, {"com.x": 1.0}, hold=("board_tilt", "roller_x"))
    assert np.array_equal(tilt, board_tilt_basis(free))
    assert np.array_equal(shift, com_shift_basis(free))


def _check_min_inertia(world: World, dq: np.ndarray, rows: np.ndarray, d: np.ndarray) -> None:
    """``dq`` meets ``Jc dq = 0``, ``rows dq = d`` and has the least inertia among those
    (an independent solve: particular solution plus a null-space minimisation)."""
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    M = st.mass_matrix
    C = np.vstack([st.jc, rows])
    rhs = np.concatenate([np.zeros(st.nc), d])
    assert np.max(np.abs(C @ dq - rhs)) < 1e-8 * max(1.0, float(np.linalg.norm(dq)))
    x_p = np.linalg.lstsq(C, rhs, rcond=None)[0]
    _, s, Vt = np.linalg.svd(C)
    N = Vt[int(np.sum(s > 1e-10 * s[0])) :].T
    ref = x_p + N @ np.linalg.solve(N.T @ M @ N, -N.T @ M @ x_p)
    assert np.allclose(dq, ref, rtol=0, atol=1e-7 * np.linalg.norm(ref))


@pytest.mark.parametrize("task", ["stand", "seesaw"])
def test_com_shift_on_stand_and_seesaw_meets_its_conditions_with_least_inertia(task: str) -> None:
    world = World.load(task, "ideal")
    U = com_shift_basis(world)
    assert U.shape == (world.nv, 1)
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    m = world.model
    held = [int(m.jnt_dofadr[m.joint(j).id]) for j in prop_coordinates(world)]
    assert prop_coordinates(world) == (() if task == "stand" else ("board_tilt",))
    rows = np.vstack([np.eye(world.nv)[held], st.com_jacobian[[0]]]) if held else st.com_jacobian[[0]]
    d = np.zeros(rows.shape[0])
    d[-1] = 1.0
    _check_min_inertia(world, U[:, 0], rows, d)
    # the contact plant shares the action (its joint part)
    contact = World.load(task, "contact")
    Uc = com_shift_basis(contact)
    assert np.allclose(Uc[contact.actuated_dofs, 0], U[world.actuated_dofs, 0], rtol=0, atol=1e-12)


def test_com_shift_along_y_and_the_seesaw_board_tilt() -> None:
    stand = World.load("stand", "ideal")
    Uy = com_shift_basis(stand, axis="y")
    st = DynamicsModel(stand).state(stand.stance_qpos(), np.zeros(stand.nv))
    assert st.com_jacobian[1] @ Uy[:, 0] == pytest.approx(1.0, abs=1e-9)
    assert st.com_jacobian[0] @ Uy[:, 0] == pytest.approx(0.0, abs=1e-6)
    seesaw = World.load("seesaw", "ideal")
    Ut = board_tilt_basis(seesaw)
    tilt = int(seesaw.model.jnt_dofadr[seesaw.model.joint("board_tilt").id])
    assert Ut[tilt, 0] == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(InvalidValue, match="needs a board"):
        board_tilt_basis(stand)
    with pytest.raises(InvalidChoice, match="axis"):
        com_shift_basis(stand, axis="w")


def test_conditions_are_checked_and_name_the_valid_ones() -> None:
    stand = World.load("stand", "ideal")
    valid = condition_choices(stand)
    assert valid[:3] == ("com.x", "com.y", "com.z") and "left_knee" in " ".join(valid)
    with pytest.raises(InvalidChoice, match=r"board_tilt.*valid choices: com\.x"):
        min_inertia_basis(stand, {"board_tilt": 1.0})
    with pytest.raises(InvalidValue, match="twice"):
        min_inertia_basis(stand, {"com.x": 1.0}, hold=("com.x",))
    with pytest.raises(InvalidValue, match="at least one condition"):
        min_inertia_basis(stand, {})
    with pytest.raises(InvalidValue, match="not finite"):
        min_inertia_basis(stand, {"com.x": float("nan")})
    # a joint condition plus a held joint: met exactly
    joint = next(j for j in valid if j.endswith("knee"))
    dq = min_inertia_basis(stand, {"com.x": 0.01}, hold=(joint,))
    assert abs(dq[int(stand.model.jnt_dofadr[stand.model.joint(joint).id]), 0]) < 1e-12


def test_conditions_the_constraints_forbid_are_an_error() -> None:
    # with every actuated joint held nothing can move the CoM: unreachable
    stand = World.load("stand", "ideal")
    with pytest.raises(InvalidValue, match="cannot all be met"):
        min_inertia_basis(stand, {"com.x": 1.0}, hold=stand.actuated_joints)


def test_design_basis_completes_a_locked_board(bongo_worlds: dict[str, World]) -> None:
    locked = bongo_worlds["locked"]
    U = design_basis(locked, {"com.x": 1.0}, ("board_tilt", "roller_x"))
    st = DynamicsModel(locked).state(locked.stance_qpos(), np.zeros(locked.nv))
    assert np.max(np.abs(st.jc @ U[:, 0])) < 1e-8


def test_design_basis_is_solved_once_and_equals_the_direct_solution(
    bongo_worlds: dict[str, World], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The remembered design-model solution is the design model solved afresh, bit for
    bit; the caller gets its own copy; another world, target or hold is solved anew."""
    monkeypatch.setattr(actions_module, "_DESIGN_BASES", {})
    free, locked = bongo_worlds["free"], bongo_worlds["locked"]
    targets = {"board_tilt": 1.0, "com.x": 0.0}
    direct = min_inertia_basis(design_world(free), targets, ("roller_x",))
    first = design_basis(free, targets)
    assert np.array_equal(first, direct) and first.flags.writeable
    first[:] = 0.0  # the caller's copy
    assert np.array_equal(design_basis(free, targets), direct)
    assert len(actions_module._DESIGN_BASES) == 1
    # a locked board: the design model's solution, completed for its size
    completed = complete_displacement(locked, locked.stance_qpos(), direct[design_world(free).actuated_dofs, 0])
    assert np.array_equal(design_basis(locked, targets)[:, 0], completed)
    held = design_basis(free, {"com.x": 1.0}, ("board_tilt", "roller_x"))
    assert np.array_equal(held, min_inertia_basis(design_world(free), {"com.x": 1.0}, ("board_tilt", "roller_x")))
    assert len(actions_module._DESIGN_BASES) == 3


def test_com_shift_is_a_builtin_pose_action_on_every_task() -> None:
    stand = World.load("stand", "ideal")
    acts = resolve_actions(stand, ["com_shift.x"], "pose")
    assert acts.names == ("com_shift.x",)
    assert np.array_equal(acts.vectors[:, 0], com_shift_basis(stand)[stand.actuated_dofs, 0])
    for task in ("seesaw", "bongo"):
        world = World.load(task, "ideal")
        assert "com_shift.x" in action_choices(world)
        vec = builtin_action(world, "com_shift.y", "pose").vectors[:, 0]
        assert np.array_equal(vec, com_shift_basis(world, axis="y")[world.actuated_dofs, 0])
    with pytest.raises(InvalidValue, match="pose action"):
        builtin_action(stand, "com_shift.x", "torque")
    # a PD loop on stand commanded along it moves the CoM sideways: the reduced model's B
    loop = pd_closed_loop(stand)
    model = reduce(loop, resolve_features(stand, ["lateral_com"]), acts, interval=0.2, workers=1)
    assert model.B[0, 0] > 0.1
    assert design_world(stand).nv == stand.nv
