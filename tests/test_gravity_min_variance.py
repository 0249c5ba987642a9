"""Minimum-variance gravity compensation (thesis §4.8): the Fig. 4.8 chain, the
per-tick reduced QP against the general one and against the KKT forward dynamics,
the Monte Carlo over actuator scale errors, and the learned at-rest correction."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel, DynamicsState, project_position
from ipcontrol.models.modes import constrained_forward_dynamics
from ipcontrol.policies.base_pose import (
    ChainExample,
    GravityCompensator,
    TorqueErrorModel,
    acceleration_variance,
    solve_gravity_qp,
    variance_weights,
)
from ipcontrol.policies.pd import gravity_compensation
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

SCALE_ERROR_STD = 0.05
"""σ of the per-actuator torque scale errors in the Monte Carlo (5 %)."""
N_DRAWS = 200

WORLDS = [("stand", False), ("bongo", True), ("bongo", False)]


def _stance(task: str, locked: bool) -> tuple[World, DynamicsState, np.ndarray]:
    world = World(world_xml(task, "ideal", PhysicsOptions(board_locked=locked)))
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    return world, st, np.setdiff1d(np.arange(world.nv), world.actuated_dofs)


# ---------------------------------------------------------------------- Fig. 4.8
def test_fig_4_8_minimum_norm_is_7_3_4_and_the_printed_solution_is_a_typo() -> None:
    chain = ChainExample()
    tau = chain.solve("min_norm").tau / chain.g
    np.testing.assert_allclose(tau, [7.0, 3.0, 4.0], atol=1e-6)
    # both gravity equations hold: a + b = 10 g, c - b = 1 g
    assert tau[0] + tau[1] == pytest.approx(10.0)
    assert tau[2] - tau[1] == pytest.approx(1.0)
    # (the thesis prints [7, 4, 3] g, which violates a + b = 10 g.)  Independent of the
    # QP: the minimum-norm solution of S τ = c is pinv(S) c (measured agreement 1.2e-8
    # N·m; bound 1e-6)
    np.testing.assert_allclose(chain.solve("min_norm").tau, np.linalg.pinv(chain.actuation) @ chain.bias, atol=1e-6)


def test_fig_4_8_minimum_variance_differs_and_has_lower_acceleration_variance() -> None:
    chain = ChainExample()
    mn, mv = chain.solve("min_norm"), chain.solve("min_variance")
    tau = mv.tau / chain.g
    # same gravity equations, a different internal force
    assert tau[0] + tau[1] == pytest.approx(10.0)
    assert tau[2] - tau[1] == pytest.approx(1.0)
    # the thesis prints [10.42, -0.42, 0.57] g; our chain (10 kg and 1 kg) gives [10.446, -0.446, 0.554] g
    np.testing.assert_allclose(tau, [10.446, -0.446, 0.554], atol=2e-3)
    np.testing.assert_allclose(tau, [10.42, -0.42, 0.57], atol=0.03)
    assert acceleration_variance(chain.forward, mv.tau) < 0.1 * acceleration_variance(chain.forward, mn.tau)
    # independent of the QP: min τᵀWτ s.t. S τ = c is W⁻¹Sᵀ(S W⁻¹ Sᵀ)⁻¹ c, W the
    # variance weights (measured agreement 7.5e-10 N·m; bound 1e-6)
    S, Wi = chain.actuation, np.diag(1.0 / variance_weights(chain.forward))
    np.testing.assert_allclose(mv.tau, Wi @ S.T @ np.linalg.solve(S @ Wi @ S.T, chain.bias), atol=1e-6)


def test_fig_4_8_monte_carlo_by_direct_simulation() -> None:
    """Independent of the variance formula: apply (1 + ε) τ to the chain's equations of motion."""
    chain = ChainExample()
    rng = np.random.default_rng(48)
    eps = SCALE_ERROR_STD * rng.standard_normal((N_DRAWS, 3))
    M, S, c = chain.mass_matrix, chain.actuation, chain.bias
    ms = {}
    for method in ("min_norm", "min_variance"):
        tau = chain.solve(method).tau
        force = ((1.0 + eps) * tau) @ S.T - c  # (draws, 2) net generalized force
        acc = np.linalg.solve(M, force.T).T
        ms[method] = float(np.mean(np.sum(acc**2, axis=1)))
    assert ms["min_variance"] < 0.1 * ms["min_norm"]
    # the formula predicts the sample value within sampling error
    predicted = acceleration_variance(chain.forward, chain.solve("min_norm").tau, SCALE_ERROR_STD)
    assert ms["min_norm"] == pytest.approx(predicted, rel=0.25)


# ---------------------------------------------------------------------- the humanoid
@pytest.mark.parametrize(("task", "locked"), WORLDS)
@pytest.mark.parametrize("method", ["min_norm", "min_variance"])
def test_reduced_qp_matches_the_general_qp_and_stops_the_joints(task: str, locked: bool, method: str) -> None:
    world, st, un = _stance(task, locked)
    comp = GravityCompensator(st, un, method)
    sol = comp.solve(st)
    ref = solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, comp.weights, st.jc, st.jdot_v, un)
    np.testing.assert_allclose(sol.tau, ref.tau, atol=5e-3)
    assert sol.cost == pytest.approx(ref.cost, rel=1e-6)
    # independent reference: the KKT forward dynamics give zero joint accelerations
    qacc = st.forward(sol.tau).qacc
    assert np.max(np.abs(qacc[world.actuated_dofs])) < 1e-6


@pytest.mark.parametrize(("task", "locked"), WORLDS)
def test_minimum_norm_equals_the_pd_controllers_gravity_compensation(task: str, locked: bool) -> None:
    _, st, un = _stance(task, locked)
    np.testing.assert_allclose(GravityCompensator(st, un, "min_norm")(st), gravity_compensation(st, un), atol=1e-4)


def test_support_rows_centre_the_cops_at_almost_no_variance_cost() -> None:
    world, st, un = _stance("bongo", True)
    free = GravityCompensator(st, un, "min_variance")
    held = GravityCompensator(st, un, "min_variance", support=(world.sole_half_size, 0.03, 100.0))
    hy = world.sole_half_size[1]
    cop_free = st.foot_wrench(st.forward(free(st)).lam, "left").cop_sole
    cop_held = st.foot_wrench(st.forward(held(st)).lam, "left").cop_sole
    assert abs(cop_free[1]) > hy - 0.03  # the unconstrained minimiser sits near the sole edge
    assert abs(cop_held[1]) <= hy - 0.03 + 1e-6
    assert held.solve(st).cost < 1.01 * free.solve(st).cost
    assert held.support_failures == 0


def _monte_carlo(task: str, locked: bool, support: bool, seed: int = 48) -> tuple[float, float]:
    """(Monte Carlo ratio, predicted ratio) of min-variance to min-norm mean-square
    joint acceleration under per-actuator scale errors of σ = 5 %."""
    world, st, un = _stance(task, locked)
    sup = (world.sole_half_size, 0.03, 100.0) if support else None
    rng = np.random.default_rng(seed)
    eps = SCALE_ERROR_STD * rng.standard_normal((N_DRAWS, world.nu))
    F = constrained_forward_dynamics(st)
    sample, predicted = {}, {}
    for method in ("min_norm", "min_variance"):
        tau = GravityCompensator(st, un, method, support=sup)(st)
        # independent of the variance formula: the KKT forward dynamics with scaled torques
        acc = np.array([st.forward((1.0 + e) * tau).qacc[world.actuated_dofs] for e in eps])
        sample[method] = float(np.mean(np.sum(acc**2, axis=1)))
        predicted[method] = acceleration_variance(F, tau, SCALE_ERROR_STD)
    return (
        sample["min_variance"] / sample["min_norm"],
        predicted["min_variance"] / predicted["min_norm"],
    )


@pytest.mark.parametrize("support", [False, True])
def test_monte_carlo_bongo_locked_minimum_variance_lowers_mean_square_joint_acceleration(support: bool) -> None:
    """200 seeded draws; measured ratio 0.92 (predicted 0.933); over seeds 0-7 it
    ranged 0.91-0.95 (docs/base_policy.md)."""
    sample, predicted = _monte_carlo("bongo", True, support)
    assert sample < 0.97
    assert predicted < 0.97
    assert sample == pytest.approx(predicted, abs=0.03)


def test_monte_carlo_stand_gain_is_below_the_monte_carlo_resolution() -> None:
    """A documented negative result: on ``stand`` the minimum-norm internal wrench is
    already nearly variance-minimal (predicted ratio 0.9996); 200 draws cannot
    resolve the 0.04 % (seeds 0-7 gave 0.9988-1.0004)."""
    sample, predicted = _monte_carlo("stand", False, False)
    assert predicted <= 1.0
    assert predicted > 0.99
    assert sample == pytest.approx(1.0, abs=0.005)


def test_variance_weights_are_column_norms() -> None:
    _, st, _ = _stance("stand", False)
    F = constrained_forward_dynamics(st)
    np.testing.assert_allclose(variance_weights(F), [F[:, j] @ F[:, j] for j in range(F.shape[1])])


# ---------------------------------------------------------------------- learned correction
def _random_rest_poses(world: World, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    dyn = DynamicsModel(world)
    poses = []
    for _ in range(n):
        q = world.stance_qpos()
        q[world.actuated_qpos] += 0.03 * rng.standard_normal(world.nu)
        poses.append(project_position(dyn, q, tol=1e-10, max_iter=40))
    return poses


def test_learned_torque_error_model_reduces_the_at_rest_error() -> None:
    """The controller's model has masses off by up to 20 %; 'measured' rest torques come
    from the true model.  A linear model fitted on 40 poses predicts the error on 20
    other poses (§5.4.2)."""
    true_world = World.load("stand", "ideal")
    model_world = true_world.instance()
    rng = np.random.default_rng(542)
    factors = np.ones(model_world.model.nbody)
    ids = model_world.humanoid_body_ids()
    factors[ids] = rng.uniform(0.8, 1.2, size=len(ids))
    model_world.scale_masses(factors)
    true_dyn, model_dyn = DynamicsModel(true_world), DynamicsModel(model_world)
    un = np.setdiff1d(np.arange(true_world.nv), true_world.actuated_dofs)
    zero = np.zeros(true_world.nv)
    ref_true = true_dyn.state(true_world.stance_qpos(), zero)
    ref_model = model_dyn.state(model_world.stance_qpos(), zero)
    g_true = GravityCompensator(ref_true, un, "min_norm")
    g_model = GravityCompensator(ref_model, un, "min_norm")
    poses = _random_rest_poses(true_world, 60, rng)
    Q = np.array([q[true_world.actuated_qpos] for q in poses])
    err = np.array([g_true(true_dyn.state(q, zero)) - g_model(model_dyn.state(q, zero)) for q in poses])
    model = TorqueErrorModel.fit(Q[:40], err[:40], true_world.stance_joint_angles(), true_world.actuated_qpos)
    before = np.sqrt(np.mean(err[40:] ** 2))
    after = np.sqrt(np.mean((err[40:] - np.array([model.predict(q) for q in Q[40:]])) ** 2))
    assert after < 0.3 * before
    corrected = GravityCompensator(ref_model, un, "min_norm", correction=model)
    q = poses[45]
    resid = g_true(true_dyn.state(q, zero)) - corrected(model_dyn.state(q, zero))
    assert np.linalg.norm(resid) < 0.3 * np.linalg.norm(err[45])


def test_torque_error_model_rejects_bad_samples() -> None:
    with pytest.raises(ValueError, match="matching sample arrays"):
        TorqueErrorModel.fit(np.zeros((3, 2)), np.zeros((4, 2)), np.zeros(2), np.arange(2))
    with pytest.raises(ValueError, match="finite"):
        TorqueErrorModel.fit(np.full((3, 2), np.nan), np.zeros((3, 2)), np.zeros(2), np.arange(2))
