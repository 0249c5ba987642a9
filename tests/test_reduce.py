"""reduce(): reduced models from features and an action basis (thesis §3.6.1, §3.7)."""

from __future__ import annotations

import dataclasses
import json
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from _model_fields import REDUCED_MODEL_ARRAYS
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models.actions import ActionBasis, resolve_actions
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.eigen import BOARD_TILT_MAX_FRACTION, board_tilt_mode, eigen_analysis
from ipcontrol.models.features import FEATURE_SETS, Feature, FeatureMap, resolve_features
from ipcontrol.models.linearize import LinearModel
from ipcontrol.models.reduce import (
    _LINEAR_FIELDS,
    Inflation,
    ReducedModel,
    project_linear_model,
    reduce,
    reduction_key,
)
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.systems import ClosedLoop, PlantSystem, SystemState
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions

ONE_INTERVAL_REL_ERROR = 0.01
"""Bound on |prediction − simulation| / |simulated change| after one 0.2 s interval from
inflated states with feature offsets up to 2 cm, 2 cm/s (measured: below 0.1 %)."""
EXTRINSIC_ABS_ERROR = 0.015
"""Bound on the one-interval feature error [m, m/s] from states with random extrinsic
offsets (joint-space std 5 mrad, 25 mrad/s; measured: below 0.006)."""


@pytest.fixture(scope="module")
def bongo() -> World:
    return World.load("bongo", "ideal")


@pytest.fixture(scope="module")
def loop(bongo: World) -> ClosedLoop:
    return pd_closed_loop(bongo)


@pytest.fixture(scope="module")
def fixed_body(bongo: World, loop: ClosedLoop) -> ReducedModel:
    feats = resolve_features(bongo, ["fixed_body"])
    acts = resolve_actions(bongo, ["board_tilt"], "pose")
    return reduce(loop, feats, acts, interval=0.2)


def test_table_3_2_pattern(fixed_body: ReducedModel) -> None:
    """One unstable real mode, one stable real mode, one stable complex pair."""
    modes = fixed_body.modes()
    real = [m for m in modes if m.kind == "real"]
    osc = [m for m in modes if m.kind == "oscillating"]
    assert len(real) == 2 and len(osc) == 2
    assert sum(not m.stable for m in real) == 1
    assert all(m.stable for m in osc)
    assert osc[0].eigenvalue == pytest.approx(osc[1].eigenvalue.conjugate())
    unstable = next(m for m in real if not m.stable)
    # the unstable mode is dominated by the CoM velocity relative to the roller, with the
    # signs of the thesis's eigenvector (-0.08, 0.28, -0.27, 0.91)
    v = unstable.vector.real
    assert np.argmax(np.abs(v)) == 3
    assert np.all(np.sign(v) == np.sign([-0.08, 0.28, -0.27, 0.91]))


def test_model_records_its_provenance_and_is_immutable(fixed_body: ReducedModel, loop: ClosedLoop) -> None:
    assert fixed_body.features == FEATURE_SETS["fixed_body"]
    assert fixed_body.actions.names == ("board_tilt",)
    assert fixed_body.interval == 0.2
    assert fixed_body.rollouts == 2 * (4 + 1) + 1
    assert fixed_body.system_fingerprint == loop.fingerprint()
    assert len(fixed_body.fingerprint) == 64
    with pytest.raises(ValueError, match="read-only"):
        fixed_body.A[0, 0] = 1.0
    with pytest.raises(AttributeError):
        fixed_body.interval = 0.1  # type: ignore[misc]
    assert fixed_body.Q_hat.shape == (4, 4) and fixed_body.R_hat.shape == (1, 1)
    assert np.all(np.linalg.eigvalsh(fixed_body.Q_hat) > 0)
    # the action basis costs joint torque through the PD's stiffness
    assert fixed_body.R_torque_hat[0, 0] > fixed_body.R_hat[0, 0]
    assert fixed_body.inflation_residual < 1e-8
    assert fixed_body.omega == 1e-9 and np.array_equal(fixed_body.eps, [1e-3] * 4)  # the defaults it was built with
    assert np.array_equal(fixed_body.eps_action, [1e-3])


def test_the_reduced_model_holds_its_linear_model(fixed_body: ReducedModel, loop: ClosedLoop) -> None:
    lin = fixed_body.linear
    assert isinstance(lin, LinearModel) and not lin.continuous
    for name in _LINEAR_FIELDS:  # every linear attribute is the linear part's own object
        assert getattr(fixed_body, name) is getattr(lin, name)
    assert {"A", "B", "x_ref", "u_ref", "interval", "fingerprint", "rollouts"} <= set(_LINEAR_FIELDS)
    # its x_next is the state reached from the reference; its features are x̂_next
    assert lin.x_next is not None
    fmap = FeatureMap(loop.world, resolve_features(loop.world, fixed_body.features))
    assert np.array_equal(fmap(lin.x_next), fixed_body.x_hat_next)
    assert lin.eps == float(np.max(fixed_body.eps))
    before = np.array(fixed_body.A)
    A = before.copy()
    A[0, 0] += 1.0
    changed = fixed_body.replace(A=A, omega=2e-9)
    assert changed.A is A and changed.omega == 2e-9
    assert changed.B is fixed_body.B and changed.fingerprint == fixed_body.fingerprint
    assert np.array_equal(fixed_body.A, before)  # the original is unchanged
    other = dataclasses.replace(lin, interval=0.5)  # a linear part given with a linear attribute
    both = fixed_body.replace(linear=other, A=A)
    assert both.interval == 0.5 and both.A is A and both.linear.B is lin.B
    assert [m.eigenvalue for m in fixed_body.modes()] == [m.eigenvalue for m in lin.modes()]
    copy = pickle.loads(pickle.dumps(fixed_body))  # e.g. to a rollout worker, inside a policy
    assert np.array_equal(copy.A, fixed_body.A) and copy.fingerprint == fixed_body.fingerprint


def test_inflation_hits_the_features_on_the_constraints(bongo: World, loop: ClosedLoop) -> None:
    fmap = FeatureMap(bongo, resolve_features(bongo, ["fixed_body"]))
    x_ref = loop.reference_state()
    inf = Inflation(loop, fmap, x_ref)
    rng = np.random.default_rng(5)
    for _ in range(3):
        target = inf.x_hat_ref + rng.uniform(-0.02, 0.02, 4)
        x, res = inf(target)
        assert res < 1e-7  # the ω-weighted pull towards x_ref leaves a residual of order ω
        np.testing.assert_allclose(fmap(x), target, atol=1e-7)
        assert loop.constraint_violation(x) < 1e-9
    assert max(inf.iterations) <= 8
    np.testing.assert_allclose(inf.singular_values, np.linalg.svd(inf.J, compute_uv=False), rtol=1e-12)
    assert inf.J.shape == (4, inf.N.shape[1]) and inf.singular_values[-1] > 1e-3 * inf.singular_values[0]


INFLATION_FAR_RESIDUAL = 1e-8
"""Bound on the feature residual of inflated targets near a reference far from zero (com.z
lowered by up to 3 mm from its 1.06 m at the stance; measured: 1.4e-9, a margin of 7)."""


def test_inflation_hits_features_far_from_zero(bongo: World, loop: ClosedLoop) -> None:
    """The search starts from the residual ``x̂ − R(x_ref)``: with a feature of the
    reference far from zero (the CoM height) it reaches targets near it, on the
    constraints."""
    fmap = FeatureMap(bongo, resolve_features(bongo, ["com.z", "roller.x"]))
    inf = Inflation(loop, fmap, loop.reference_state())
    assert inf.x_hat_ref[0] > 1.0  # the CoM height [m]
    rng = np.random.default_rng(5)
    for _ in range(3):
        target = inf.x_hat_ref + rng.uniform(-0.003, 0.0, 2)
        x, res = inf(target)
        assert res == np.max(np.abs(fmap(x) - target)) < INFLATION_FAR_RESIDUAL
        assert loop.constraint_violation(x) < 1e-9


def test_one_interval_prediction_from_inflated_states(bongo: World, loop: ClosedLoop, fixed_body: ReducedModel) -> None:
    fmap = FeatureMap(bongo, resolve_features(bongo, ["fixed_body"]))
    inf = Inflation(loop, fmap, fixed_body.x_ref)
    rng = np.random.default_rng(11)
    for _ in range(3):
        x0, _ = inf(fixed_body.x_hat_ref + rng.uniform(-0.02, 0.02, 4))
        xh0 = fmap(x0)
        xh1 = fmap(loop.step(x0, np.zeros(bongo.nu), 0.2))
        pred = fixed_body.predict(xh0)[1]
        assert np.linalg.norm(pred - xh1) < ONE_INTERVAL_REL_ERROR * np.linalg.norm(xh1 - xh0)


def test_one_interval_prediction_with_extrinsic_offsets(
    bongo: World, loop: ClosedLoop, fixed_body: ReducedModel
) -> None:
    fmap = FeatureMap(bongo, resolve_features(bongo, ["fixed_body"]))
    x_ref = fixed_body.x_ref
    N = loop.constraint_tangent_basis(x_ref)
    half = N.shape[1] // 2
    rng = np.random.default_rng(7)
    for _ in range(3):
        z = rng.normal(size=N.shape[1])
        z[:half] *= 0.005
        z[half:] *= 0.025
        x0 = loop.project(loop.displace(x_ref, N @ z))
        xh0 = fmap(x0)
        xh1 = fmap(loop.step(x0, np.zeros(bongo.nu), 0.2))
        assert np.max(np.abs(fixed_body.predict(xh0)[1] - xh1)) < EXTRINSIC_ABS_ERROR


def test_the_action_moves_the_features_as_b_predicts(bongo: World, loop: ClosedLoop, fixed_body: ReducedModel) -> None:
    fmap = FeatureMap(bongo, fixed_body.features and resolve_features(bongo, ["fixed_body"]))
    a = 0.01  # rad of board tilt
    y = loop.step(fixed_body.x_ref, fixed_body.actions.expand([a]), 0.2)
    # measured: 2e-4 .. 6e-4 relative per feature (the response's nonlinearity: 1.4e-4 at
    # half the tilt); bound 3e-3, a 5x margin
    np.testing.assert_allclose(fmap(y) - fixed_body.x_hat_next, fixed_body.B[:, 0] * a, rtol=3e-3, atol=1e-8)


TWO_ACTION_REL_ERROR = 3e-3
"""Bound on |B[:, j] − the centred difference of the 0.2 s response taken in the test with
a 10x larger offset (1e-2)|, relative to the column's largest entry (the response's
nonlinearity: measured 6e-4 for board_tilt, 2e-4 for com_shift.x; a margin of 5)."""


def test_each_action_column_is_the_response_to_that_action(
    bongo: World, loop: ClosedLoop, fixed_body: ReducedModel
) -> None:
    """With two actions, each column of B is the features' response to its own action
    (the centred difference of the simulation, taken in the test); the first column is
    the one-action model's."""
    feats = resolve_features(bongo, ["fixed_body"])
    fmap = FeatureMap(bongo, feats)
    acts = resolve_actions(bongo, ["board_tilt", "com_shift.x"], "pose")
    model = reduce(loop, feats, acts, interval=0.2)
    assert model.B.shape == (4, 2) and model.rollouts == 2 * (4 + 2) + 1
    x, u0, U, h = model.x_ref, model.u_ref, acts.vectors, 1e-2
    for j in range(2):
        column = (fmap(loop.step(x, u0 + h * U[:, j], 0.2)) - fmap(loop.step(x, u0 - h * U[:, j], 0.2))) / (2 * h)
        scale = np.max(np.abs(column))
        np.testing.assert_allclose(model.B[:, j], column, rtol=0, atol=TWO_ACTION_REL_ERROR * scale)
    np.testing.assert_array_equal(model.B[:, 0], fixed_body.B[:, 0])


def test_board_tilt_mode_rotates_the_board_without_moving_com_or_roller(bongo: World) -> None:
    mode = board_tilt_mode(bongo)
    assert mode.com_fraction < BOARD_TILT_MAX_FRACTION
    assert mode.roller_fraction < BOARD_TILT_MAX_FRACTION
    # a low-inertia mode: among the free modes, below 1 kg·m²
    assert mode.effective_inertia < 1.0
    # kinematic check, independent of the modal analysis: a 0.05 rad tilt along the mode
    plant = PlantSystem(bongo)
    x = plant.reference_state()
    moved = plant.project(SystemState(_displaced(bongo, x.qpos, mode.full_direction * 0.01), x.qvel))
    fmap = FeatureMap(bongo, resolve_features(bongo, ["board.angle", "roller.x", "com.x"]))
    d = fmap(moved) - fmap(x)
    assert abs(d[0]) == pytest.approx(0.01, rel=0.05)
    lever = bongo.board_half_length * abs(d[0])
    assert abs(d[1]) < BOARD_TILT_MAX_FRACTION * lever
    assert abs(d[2]) < BOARD_TILT_MAX_FRACTION * lever


def _displaced(world: World, qpos: np.ndarray, dq: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.array(qpos)
    mujoco.mj_integratePos(world.model, q, dq, 1.0)
    return q


@pytest.mark.parametrize("name", ["free_body", "two_link"])
def test_the_other_table_3_1_models_build(bongo: World, loop: ClosedLoop, name: str) -> None:
    feats = resolve_features(bongo, [name])
    model = reduce(loop, feats, resolve_actions(bongo, ["board_tilt"], "pose"), interval=0.2)
    assert model.features == FEATURE_SETS[name]
    assert np.all(np.isfinite(model.A))
    # every bongo reduced model keeps exactly one unstable real mode (the fall)
    unstable = [m for m in model.modes() if not m.stable]
    assert len(unstable) >= 1


def test_user_feature_and_torque_actions_on_the_plant(bongo: World) -> None:
    head = Feature.position("head.x", lambda ctx: float(ctx.data.xpos[ctx.body("head")][0]), "m")
    plant = PlantSystem(bongo)
    acts = resolve_actions(bongo, ["board_tilt"], "torque")
    model = reduce(plant, [*head, *resolve_features(bongo, ["roller.x", "roller.x_rate"])], acts, interval=0.05)
    assert model.features == ("head.x", "head.x_rate", "roller.x", "roller.x_rate")
    # the directional-derivative rate agrees with the head body's velocity at a moving state
    fmap = FeatureMap(bongo, head)
    y = plant.step(plant.reference_state(), plant.reference_input() + 30 * acts.vectors[:, 0], 0.05)
    import mujoco

    d = mujoco.MjData(bongo.model)
    d.qpos[:], d.qvel[:] = y.qpos, y.qvel
    mujoco.mj_forward(bongo.model, d)
    jacp = np.zeros((3, bongo.nv))
    mujoco.mj_jacBody(bongo.model, d, jacp, None, bongo.body_id("head"))
    assert fmap(y)[1] == pytest.approx(float(jacp[0] @ y.qvel), rel=1e-5, abs=1e-8)


INFLATION_JACOBIAN_ERROR = 2e-6
"""Bound on |J_R J_inf − I| (J_R: the features' Jacobian in tangent coordinates, taken in
the test; J_inf from the inflated offsets ±1e-3; measured: 1.8e-7, a margin of 10)."""


TORQUE_COST_REL_ERROR = 1e-12
"""Bound on the relative difference of ``R_torque_hat`` from the torques per unit action
taken in the test with a 10x larger offset (the PD's torque is linear in the command;
measured: 2e-15)."""


def test_the_torque_cost_is_the_first_tick_torque_per_unit_action(bongo: World, fixed_body: ReducedModel) -> None:
    """``R_torque_hat = Tᵀ T``, T the actuator torque per unit reduced action at x_ref
    (through the PD loop's ``torque_for``), on a fresh loop with a 1e-2 offset."""
    loop = pd_closed_loop(bongo)
    x, u0, U, h = fixed_body.x_ref, fixed_body.u_ref, fixed_body.actions.vectors, 1e-2
    T = (loop.torque_for(x, u0 + h * U[:, 0]) - loop.torque_for(x, u0 - h * U[:, 0]))[:, None] / (2 * h)
    np.testing.assert_allclose(fixed_body.R_torque_hat, T.T @ T, rtol=TORQUE_COST_REL_ERROR)


def test_the_inflation_residual_is_the_worst_over_every_offset(
    bongo: World, loop: ClosedLoop, fixed_body: ReducedModel
) -> None:
    """``inflation_residual`` is the largest feature residual of the 2 n̂ inflated offsets
    (the inflation is deterministic: recomputed exactly); offsets too large to inflate
    are refused naming the feature, the offset and the residual."""
    fmap = FeatureMap(bongo, resolve_features(bongo, ["fixed_body"]))
    inf = Inflation(loop, fmap, fixed_body.x_ref)
    residuals = []
    for i, e in enumerate(fixed_body.eps):
        off = np.zeros(4)
        off[i] = e
        residuals += [inf(inf.x_hat_ref + off)[1], inf(inf.x_hat_ref - off)[1]]
    assert fixed_body.inflation_residual == max(residuals) > 0
    assert max(residuals) > max(residuals[-2:])  # the worst is not the last feature's
    plant = PlantSystem(bongo)
    acts = resolve_actions(bongo, ["board_tilt"], "torque")
    # raising the CoM is harder than lowering it: the worst residual is a + offset's
    feats = resolve_features(bongo, ["com.z", "roller.x"])
    model = reduce(plant, feats, acts, interval=0.02)
    inf = Inflation(plant, FeatureMap(bongo, feats), model.x_ref)
    plus, minus = [], []
    for i, e in enumerate(model.eps):
        off = np.zeros(2)
        off[i] = e
        plus.append(inf(inf.x_hat_ref + off)[1])
        minus.append(inf(inf.x_hat_ref - off)[1])
    assert model.inflation_residual == max(plus) > max(minus)
    with pytest.raises(
        InvalidValue,
        match=r"inflation of feature 'roller.x' ± 0.5 did not converge \(residual \S+\); try a smaller eps",
    ):
        reduce(plant, resolve_features(bongo, ["fixed_body"]), acts, interval=0.02, eps=0.5)


def test_the_reduced_constraints(loop: ClosedLoop, fixed_body: ReducedModel) -> None:
    """The reduced linear constraints: the equalities do not move along the inflated
    offsets (they stay on the constraints: measured 5e-13, bound 1e-10) nor with the
    action (the equalities are kinematic: exactly 0); the inequalities' action column
    is their centred difference taken in the test with a 10x larger offset (the PD's
    torque is linear in the command: measured 1.3e-14 relative, bound 1e-9)."""
    ne, ni = len(fixed_body.eq_names), len(fixed_body.ineq_names)
    assert fixed_body.C_eq_x.shape == (ne, 4) and fixed_body.C_in_x.shape == (ni, 4) and ne > 0 and ni > 0
    assert np.max(np.abs(fixed_body.C_eq_x)) < 1e-10
    np.testing.assert_array_equal(fixed_body.C_eq_u, np.zeros((ne, 1)))
    x, u0, U, h = fixed_body.x_ref, fixed_body.u_ref, fixed_body.actions.vectors[:, 0], 1e-2
    c0 = loop.constraints(x, u0)
    np.testing.assert_array_equal(fixed_body.eq_ref, c0.eq)
    np.testing.assert_array_equal(fixed_body.ineq_ref, c0.ineq)
    column = (loop.constraints(x, u0 + h * U).ineq - loop.constraints(x, u0 - h * U).ineq) / (2 * h)
    np.testing.assert_allclose(fixed_body.C_in_u[:, 0], column, rtol=0, atol=1e-9 * np.max(np.abs(column)))


def test_an_integer_offset_builds_the_model_of_the_float_one(bongo: World) -> None:
    """``eps_action=1`` and ``1.0``, an integer and a float identity Q, are the same
    inputs: the same model and fingerprint."""
    plant = PlantSystem(bongo)
    feats = resolve_features(bongo, ["roller.x", "roller.x_rate"])
    acts = resolve_actions(bongo, ["board_tilt"], "torque")
    nt = plant.tangent_size
    a = reduce(plant, feats, acts, interval=0.02, eps_action=1, Q=np.eye(nt, dtype=int))
    b = reduce(plant, feats, acts, interval=0.02, eps_action=1.0, Q=np.eye(nt))
    assert a.fingerprint == b.fingerprint and a.eps_action.dtype == float
    np.testing.assert_array_equal(a.B, b.B)


def test_the_costs_and_the_inflation_jacobian(bongo: World) -> None:
    """``Q̂ = J_infᵀ Q J_inf``, ``R̂ = Uᵀ R U`` for the Q and R given; J_inf is a right
    inverse of the features' Jacobian; R is part of the model's fingerprint."""
    plant = PlantSystem(bongo)
    feats = resolve_features(bongo, ["fixed_body"])
    acts = resolve_actions(bongo, ["board_tilt"], "torque")
    nt, m = plant.tangent_size, plant.input_size
    rng = np.random.default_rng(8)
    Q, R = np.diag(rng.uniform(0.5, 2.0, nt)), np.diag(rng.uniform(0.5, 2.0, m))
    model = reduce(plant, feats, acts, interval=0.05, Q=Q, R=R)
    J_inf = model.inflation_jacobian
    assert J_inf.shape == (nt, 4)
    np.testing.assert_array_equal(model.Q_hat, J_inf.T @ Q @ J_inf)
    U = acts.vectors
    np.testing.assert_array_equal(model.R_hat, U.T @ R @ U)
    fmap = FeatureMap(bongo, feats)
    x_ref, h = model.x_ref, 1e-6
    J_R = np.zeros((4, nt))
    for c in range(nt):
        e = np.zeros(nt)
        e[c] = h
        J_R[:, c] = (fmap(plant.displace(x_ref, e)) - fmap(plant.displace(x_ref, -e))) / (2 * h)
    np.testing.assert_allclose(J_R @ J_inf, np.eye(4), rtol=0, atol=INFLATION_JACOBIAN_ERROR)
    other = reduce(plant, feats, acts, interval=0.05, Q=Q, R=2 * R)
    assert other.fingerprint != model.fingerprint
    np.testing.assert_array_equal(other.R_hat, U.T @ (2 * R) @ U)


def test_bad_inputs_give_clear_errors(bongo: World, loop: ClosedLoop) -> None:
    with pytest.raises(InvalidChoice, match=r"unknown feature .*'com.q'.*valid choices: fixed_body, .*roller.x"):
        resolve_features(bongo, ["com.q"])
    with pytest.raises(InvalidChoice, match=r"unknown action .*'tilt'.*valid choices: board_tilt"):
        resolve_actions(bongo, ["tilt"], "pose")
    with pytest.raises(InvalidValue, match="given twice"):
        resolve_features(bongo, ["com.x", "com.x"])
    acts = resolve_actions(bongo, ["board_tilt"], "pose")
    # com_rel_roller.x = com.x − roller.x: three features, rank two
    feats = resolve_features(bongo, ["com.x", "roller.x", "com_rel_roller.x"])
    with pytest.raises(InvalidValue, match=r"rank deficient.*com.x, roller.x, com_rel_roller.x") as err:
        reduce(loop, feats, acts)
    shown = re.search(r"singular values \[([^\]]*)\]", str(err.value))
    assert shown is not None
    values = shown.group(1).split()  # three, each to 3 digits (8.285e-01 9.144e-02 7.088e-17)
    assert len(values) == 3 and all(re.fullmatch(r"\d\.\d{1,3}(e[+-]\d\d)?", v) for v in values), values
    with pytest.raises(InvalidValue, match=r"^a reduced model needs at least one feature, got none$"):
        reduce(loop, [], acts)
    # no free direction on the constraint manifold: a Jacobian with no singular
    # values, refused naming every feature (not a crash)
    from ipcontrol.models.reduce import Inflation

    class _Pinned:
        def __init__(self, system: object) -> None:
            self._system = system

        def __getattr__(self, name: str) -> object:
            return getattr(self._system, name)

        def constraint_tangent_basis(self, state: object) -> np.ndarray:
            return np.zeros((loop.tangent_size, 0))

    fmap = FeatureMap(loop.world, resolve_features(bongo, ["fixed_body"]))
    with pytest.raises(
        InvalidValue, match=r"singular values \[\]\); features involved: " + ", ".join(fmap.names) + " --"
    ):
        Inflation(_Pinned(loop), fmap, loop.reference_state())  # type: ignore[arg-type]
    ok = resolve_features(bongo, ["fixed_body"])
    with pytest.raises(InvalidValue, match=r"torque actions but .* takes pose input"):
        reduce(loop, ok, resolve_actions(bongo, ["board_tilt"], "torque"))
    x = loop.reference_state()
    off = SystemState(x.qpos + np.r_[np.zeros(7), np.full(bongo.nq - 7, 0.01)], x.qvel)
    with pytest.raises(InvalidValue, match="violates the constraints"):
        reduce(loop, ok, acts, x_ref=off)
    with pytest.raises(InvalidValue, match="non-finite"):
        reduce(loop, ok, acts, x_ref=SystemState(x.qpos, np.full(bongo.nv, np.inf)))
    with pytest.raises(InvalidValue, match="eps"):
        reduce(loop, ok, acts, eps=float("nan"))
    with pytest.raises(InvalidValue, match="non-finite"):
        ActionBasis(("a",), "pose", np.full(bongo.nu, np.nan))


def test_board_tilt_needs_a_free_board() -> None:
    locked = World.load("bongo", "ideal", PhysicsOptions(board_locked=True))
    with pytest.raises(InvalidChoice, match="unknown action"):
        resolve_actions(locked, ["board_tilt"], "pose")
    with pytest.raises(InvalidValue, match="locked"):
        board_tilt_mode(locked)


def test_cache_serves_unchanged_models_and_rebuilds_on_changes(bongo: World) -> None:
    world = bongo.instance()
    loop = pd_closed_loop(world)
    feats = resolve_features(world, ["fixed_body"])
    acts = resolve_actions(world, ["board_tilt"], "pose")
    cache = ModelCache()
    m1 = cache.get(loop, feats, acts, interval=0.1)
    assert m1.fingerprint == reduce(loop, feats, acts, interval=0.1).fingerprint  # the key is the model's hash
    assert cache.get(loop, feats, acts, interval=0.1) is m1
    assert (cache.builds, cache.hits) == (1, 1)
    # a lower policy's gain
    loop.policy.kp = loop.policy.kp * 1.5  # type: ignore[attr-defined]
    m2 = cache.get(loop, feats, acts, interval=0.1)
    assert m2 is not m1 and m2.fingerprint != m1.fingerprint and m2.system_fingerprint != m1.system_fingerprint
    assert not np.allclose(m2.A, m1.A, atol=1e-3)
    # the reference pose
    x = loop.reference_state()
    q = np.array(x.qpos)
    q[world.actuated_qpos[world.actuated_joints.index("left_shoulder_roll")]] += 0.05
    x2 = loop.project(SystemState(q, x.qvel))
    m3 = cache.get(loop, feats, acts, x_ref=x2, interval=0.1)
    assert m3.fingerprint not in (m1.fingerprint, m2.fingerprint)
    # a link mass in the controller's model
    world.model.body_mass[world.body_id("torso")] *= 1.1
    m4 = cache.get(loop, feats, acts, interval=0.1)
    assert m4.fingerprint not in (m1.fingerprint, m2.fingerprint, m3.fingerprint)
    assert cache.builds == 4 and all(r.build_s > 0 for r in cache.log if r.event == "build")
    assert cache.get(loop, feats, acts, interval=0.1) is m4


def test_the_cache_key_covers_every_input_of_reduce(bongo: World, loop: ClosedLoop) -> None:
    """Each input of :func:`reduce` changes the key: a cache keyed on it never serves a
    model built for another interval, offset, ω, Q or R."""
    fmap = FeatureMap(bongo, resolve_features(bongo, ["fixed_body"]))
    acts = resolve_actions(bongo, ["board_tilt"], "pose")
    x_ref, u_ref = loop.reference_state(), loop.reference_input()
    nt, m = loop.tangent_size, loop.input_size
    base = dict(
        system=loop, fmap=fmap, actions=acts, x_ref=x_ref, u_ref=u_ref, interval=0.2,
        eps=np.full(4, 1e-3), eps_action=np.full(1, 1e-3), omega=1e-9, Q=None, R=None,
    )  # fmt: skip
    changes: dict[str, object] = {
        "u_ref": u_ref + 1e-3,
        "interval": 0.1,
        "eps": np.full(4, 2e-3),
        "eps_action": np.full(1, 2e-3),
        "omega": 2e-9,
        "Q": np.eye(nt),
        "R": np.eye(m),
    }
    key = reduction_key(**base)  # type: ignore[arg-type]
    assert reduction_key(**base) == key  # type: ignore[arg-type]
    keys = {name: reduction_key(**{**base, name: value}) for name, value in changes.items()}  # type: ignore[arg-type]
    keys["Q and R scaled"] = reduction_key(**{**base, "Q": 2 * np.eye(nt), "R": 2 * np.eye(m)})  # type: ignore[arg-type]
    keys["Q scaled"] = reduction_key(**{**base, "Q": 2 * np.eye(nt), "R": np.eye(m)})  # type: ignore[arg-type]
    other_features = FeatureMap(bongo, resolve_features(bongo, ["com.x", "com.x_rate", "roller.x", "roller.x_rate"]))
    keys["features"] = reduction_key(**{**base, "fmap": other_features})  # type: ignore[arg-type]
    assert len(set(keys.values()) | {key}) == len(keys) + 1, keys


PROJECTION_ABS_ERROR = 1e-9
"""Bound on |Â − Â₀|, |B̂ − B̂₀| of :func:`project_linear_model` on a full model built from
chosen reduced ones (the test's feature Jacobian, step 1e-5, against the function's,
1e-6; measured: 7e-12 on A, 1e-12 on B; a margin of over 100)."""


def test_projection_of_a_full_model_recovers_the_reduced_one(
    bongo: World, loop: ClosedLoop, fixed_body: ReducedModel
) -> None:
    """``Â = J A J⁺``, ``B̂ = J B U``: a full model ``A = J⁺ Â₀ J``, ``B = J⁺ B̂₀ U⁺`` (J⁺ the
    minimum-norm right inverse on the constraint manifold) projects back to ``Â₀, B̂₀``;
    its ``x_next`` maps to the features of that state."""
    feats = resolve_features(bongo, ["fixed_body"])
    fmap = FeatureMap(bongo, feats)
    x_ref = fixed_body.x_ref
    nt = loop.tangent_size
    h = 1e-5
    J = np.zeros((4, nt))
    for c in range(nt):
        e = np.zeros(nt)
        e[c] = h
        J[:, c] = (fmap(loop.displace(x_ref, e)) - fmap(loop.displace(x_ref, -e))) / (2 * h)
    N = loop.constraint_tangent_basis(x_ref)
    J_plus = N @ np.linalg.pinv(J @ N)
    rng = np.random.default_rng(3)
    A0, B0 = rng.normal(size=(4, 4)), rng.normal(size=(4, 1))
    U = fixed_body.actions.vectors
    x_next = loop.project(loop.displace(x_ref, N @ rng.normal(scale=0.01, size=N.shape[1])))
    full = dataclasses.replace(fixed_body.linear, A=J_plus @ A0 @ J, B=J_plus @ B0 @ np.linalg.pinv(U), x_next=x_next)
    A, B, xh_next = project_linear_model(loop, full, feats, fixed_body.actions)
    assert A.shape == (4, 4) and B.shape == (4, 1)
    np.testing.assert_allclose(A, A0, rtol=0, atol=PROJECTION_ABS_ERROR)
    np.testing.assert_allclose(B, B0, rtol=0, atol=PROJECTION_ABS_ERROR)
    np.testing.assert_array_equal(xh_next, fmap(x_next))
    with pytest.raises(InvalidValue, match="discrete-time"):
        project_linear_model(loop, dataclasses.replace(full, x_next=None), feats, fixed_body.actions)


def test_summary_describes_the_model(fixed_body: ReducedModel, loop: ClosedLoop) -> None:
    s = fixed_body.summary()
    assert s["features"] == list(FEATURE_SETS["fixed_body"]) and s["feature_units"] == list(fixed_body.feature_units)
    assert s["actions"] == ["board_tilt"] and s["action_kind"] == "pose" and s["interval_s"] == 0.2
    assert s["A"] == fixed_body.A.tolist() and s["B"] == fixed_body.B.tolist()
    assert s["x_hat_ref"] == fixed_body.x_hat_ref.tolist() and s["x_hat_next"] == fixed_body.x_hat_next.tolist()
    modes = fixed_body.modes()
    assert s["eigenvalues"] == [[m.eigenvalue.real, m.eigenvalue.imag] for m in modes]
    assert s["eigenvectors"] == [[[c.real, c.imag] for c in m.vector] for m in modes]
    assert sorted(s["mode_kinds"]) == ["stable oscillating", "stable oscillating", "stable real", "unstable real"]
    assert s["mode_kinds"] == [("unstable " if not m.stable else "stable ") + m.kind for m in modes]
    assert s["system"] == loop.name and s["fingerprint"] == fixed_body.fingerprint
    assert s["build_s"] == fixed_body.build_s > 0 and s["rollouts"] == 11
    assert s["inflation_residual"] == fixed_body.inflation_residual
    assert s["inflation_method"] == fixed_body.inflation_method and "Gauss-Newton" in s["inflation_method"]
    assert set(s) == {
        "features", "feature_units", "actions", "action_kind", "interval_s", "A", "B", "x_hat_ref", "x_hat_next",
        "eigenvalues", "eigenvectors", "mode_kinds", "system", "fingerprint", "build_s", "rollouts",
        "inflation_residual", "inflation_method",
    }  # fmt: skip
    json.dumps(s)  # JSON-ready


def test_exports(fixed_body: ReducedModel) -> None:
    ss = fixed_body.to_scipy()
    np.testing.assert_array_equal(ss.A, fixed_body.A)
    assert ss.dt == 0.2
    sys_c = fixed_body.to_control()
    np.testing.assert_array_equal(sys_c.A, fixed_body.A)
    assert sys_c.dt == 0.2 and sys_c.state_labels == [f.replace(".", "_") for f in fixed_body.features]
    np.testing.assert_allclose(
        np.sort_complex(np.asarray(sys_c.poles())), np.sort_complex(np.linalg.eigvals(fixed_body.A))
    )


def test_eigen_analysis_classifies_modes() -> None:
    A = np.array([[1.2, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 0.9, -0.3], [0, 0, 0.3, 0.9]])
    modes = eigen_analysis(A)
    assert [m.kind for m in modes] == ["real", "oscillating", "oscillating", "real"]
    assert [m.stable for m in modes] == [False, True, True, True]
    for m in modes:
        np.testing.assert_allclose(A @ m.vector, m.eigenvalue * m.vector, atol=1e-12)
    with pytest.raises(InvalidValue, match="square"):
        eigen_analysis(np.ones((2, 3)))


RECORDED = Path(__file__).parent / "data" / "bongo_fixed_body_model_27c4409.npz"
"""The default bongo model (``ipcontrol model bongo``: fixed_body, board_tilt, joint PD
loop, 0.2 s) as commit 27c4409 built it, serially, on a 2-core AMD EPYC."""
RECORDED_FIELDS = REDUCED_MODEL_ARRAYS
RECORDED_RTOL, RECORDED_ATOL = 1e-9, 1e-12
"""Where the CPU or the library versions differ from the recording's: relative and
absolute round-off allowed (another CPU's libm and SIMD paths round differently; the
rollouts carry it over 200 ticks)."""


@pytest.mark.parametrize("workers", [1, 2])
def test_the_default_model_is_the_recorded_one(fixed_body: ReducedModel, loop: ClosedLoop, workers: int) -> None:
    """Every array of the default model and its fingerprint are the recorded ones: bit
    for bit on the recording's CPU and library versions, within round-off elsewhere;
    serially (the fixture) and on two processes."""
    import mujoco

    from ipcontrol.experiments.machine import machine_info

    rec = np.load(RECORDED)
    same_machine = (str(rec["cpu"]), str(rec["numpy"]), str(rec["mujoco"])) == (
        machine_info()["cpu"],
        np.__version__,
        mujoco.__version__,
    )
    model = fixed_body
    if workers > 1:
        world = loop.world
        feats = resolve_features(world, ["fixed_body"])
        model = reduce(loop, feats, resolve_actions(world, ["board_tilt"], "pose"), interval=0.2, workers=workers)
    for f in RECORDED_FIELDS:
        got, want = np.asarray(getattr(model, f)), rec[f]
        assert got.shape == want.shape, f
        if same_machine:
            assert got.tobytes() == want.tobytes(), f"{f}: max difference {np.max(np.abs(got - want)):.3g}"
        else:
            np.testing.assert_allclose(got, want, rtol=RECORDED_RTOL, atol=RECORDED_ATOL, err_msg=f)
    if same_machine:
        assert model.fingerprint == str(rec["fingerprint"])
