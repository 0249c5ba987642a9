"""Policy Mixing (thesis §4.3–4.4): the stacked solve against independent
references, the sub-policies' rows, J̇c both ways, the mirror map and bad input."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from _mixing_cases import mixing_options
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments import run_trial
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.mixing import (
    MixingController,
    MixingOptions,
    QPSolver,
    jdot_v_finite_difference,
    mirror_map,
    solve_qr,
)
from ipcontrol.policies.mixing.subpolicies import LumpedMassBalance
from ipcontrol.sim import Push, TrialConfig
from ipcontrol.world import World

QR_FORWARD_RTOL = 1e-3
"""Relative agreement of the QR solution's q̈ and λ with the constrained forward
dynamics of its own torques (the dynamics rows are weighted, not exact)."""


@pytest.fixture(scope="module")
def seesaw() -> World:
    return World.load("seesaw", "ideal")


@pytest.fixture(scope="module")
def stand() -> World:
    return World.load("stand", "ideal")


def _problem(world: World, seed: int = 0, options: MixingOptions | None = None, board: float = 0.0):
    ctrl = MixingController(world, options)
    rng = np.random.default_rng(seed)
    q = world.stance_qpos_at(board) if board else world.stance_qpos()
    q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
    v = np.zeros(world.nv)
    v[world.actuated_dofs] = 0.1 * rng.standard_normal(world.nu)
    est = EstimatedState(1.0, q, v, None)
    ctrl._switch(est, ctrl.dynamics.state(q, v), board)
    dyn = ctrl.dynamics.state(q, v, 1.0)
    com = dyn.com[:2] + np.array([0.01, 0.0])  # off target: the balance row is not trivial
    return ctrl, dyn, ctrl.build_problem(dyn, est, com, dyn.com_vel[:2], board)


@pytest.mark.parametrize("task", ["stand", "seesaw"])
def test_qr_solution_is_the_weighted_least_squares_optimum(task: str) -> None:
    world = World.load(task, "ideal")
    _ctrl, _dyn, problem = _problem(world)
    sol = solve_qr(problem, dynamics_weight=1e4)
    # independent reference: the same weighted rows stacked here, solved by SVD
    A, b = problem.equality
    rows, rhs = [1e4 * A], [1e4 * b]
    for p in problem.policies:
        rows.append(p.weight * p.jacobian)
        rhs.append(p.weight * p.desired)
    rows.append(problem.regularization * np.eye(problem.layout.n))
    rhs.append(np.zeros(problem.layout.n))
    x_ref = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    assert np.allclose(sol.x, x_ref, rtol=1e-6, atol=1e-7 * np.max(np.abs(x_ref)))


@pytest.mark.parametrize("task", ["stand", "seesaw"])
def test_qr_torques_reproduce_their_accelerations_in_forward_dynamics(task: str) -> None:
    world = World.load(task, "ideal")
    _ctrl, dyn, problem = _problem(world, options=mixing_options({"adaptation.disable": ("inertia_offset",)}))
    sol = solve_qr(problem, dynamics_weight=1e4)
    nc = dyn.nc
    fwd = dyn.forward(sol.tau)  # the free plank (no end stop at the level start)
    assert np.allclose(fwd.qacc, sol.qacc, rtol=QR_FORWARD_RTOL, atol=QR_FORWARD_RTOL * np.max(np.abs(sol.qacc)))
    assert np.allclose(fwd.lam, sol.lam[:nc], rtol=QR_FORWARD_RTOL, atol=QR_FORWARD_RTOL * np.max(np.abs(sol.lam)))


def test_qp_satisfies_dynamics_and_cop_constraints(stand: World) -> None:
    ctrl, dyn, _ = _problem(stand, options=mixing_options({"solve.mode": "qp"}))
    q, v = dyn.qpos, dyn.qvel
    est = EstimatedState(1.0, np.array(q), np.array(v), None)
    # a desired CoM far outside the feet: the CoP constraints must bind
    problem = ctrl.build_problem(dyn, est, dyn.com[:2] + np.array([0.5, 0.0]), np.zeros(2), 0.0)
    sol = QPSolver().solve(problem)
    assert np.max(np.abs(problem.dynamics_residual(sol.x))) < 1e-6
    G, h = problem.inequality
    assert np.all(G @ sol.x <= h + 1e-6)
    for side in ("left", "right"):
        w = dyn.foot_wrench(sol.lam, side)
        hx, hy = stand.sole_half_size
        assert abs(w.cop_sole[0]) <= hx - 0.01 + 1e-6 and abs(w.cop_sole[1]) <= hy - 0.01 + 1e-6
    assert np.all(np.abs(sol.tau) <= stand.torque_limits + 1e-6)
    fwd = dyn.forward(sol.tau)
    ctrl_plain = ctrl.inertia.apply(dyn.mass_matrix)  # the QP used the modified inertia
    assert np.allclose(
        ctrl_plain @ sol.qacc - dyn.jc.T @ sol.lam - dyn.actuation @ sol.tau,
        dyn.passive - ctrl.adapted_bias(dyn),
        atol=1e-5,
    )
    assert np.all(np.isfinite(fwd.qacc))


def test_qp_and_qr_agree_when_no_inequality_binds(stand: World) -> None:
    opts = mixing_options({"solve.mode": "qp"})
    _ctrl, _dyn, problem = _problem(stand, options=opts)
    G, h = problem.inequality
    qp = QPSolver().solve(problem)
    qr = solve_qr(problem, dynamics_weight=1e5)
    assert np.all(G @ qr.x < h)  # none binds at this state
    assert np.allclose(qp.tau, qr.tau, atol=1e-2 * np.max(np.abs(qr.tau)))


def test_balance_rows_put_the_cop_at_the_desired_point(stand: World) -> None:
    ctrl, dyn, _ = _problem(
        stand, options=mixing_options({"weights.balance": 1e3, "weights.posture": 1.0, "weights.contact": 1.0})
    )
    est = EstimatedState(1.0, np.array(dyn.qpos), np.array(dyn.qvel), None)
    problem = ctrl.build_problem(dyn, est, dyn.com[:2] + np.array([0.02, 0.0]), np.zeros(2), 0.0)
    sol = solve_qr(problem)
    cop = dyn.center_of_pressure(sol.lam)  # independent: DynamicsState's CoP of λ
    assert np.allclose(cop[:2], ctrl.balance.last_cop_des[:2], atol=1e-4)


def test_higher_weight_means_smaller_action_error(stand: World) -> None:
    errors = []
    for w in (1.0, 10.0, 100.0):
        opts = mixing_options({"weights.balance": 30.0, "weights.posture": 1.0, "weights.contact": w})
        _ctrl, _dyn, problem = _problem(stand, options=opts)
        errors.append(float(np.linalg.norm(solve_qr(problem).action_errors["contact"])))
    assert errors[0] > errors[1] > errors[2]


@pytest.mark.parametrize("task", ["stand", "seesaw"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jdot_finite_difference_agrees_with_analytic(task: str, seed: int) -> None:
    world = World.load(task, "ideal")
    dm = DynamicsModel(world)
    rng = np.random.default_rng(seed)
    q = world.stance_qpos()
    q[world.actuated_qpos] += 0.05 * rng.standard_normal(world.nu)
    v = rng.standard_normal(world.nv)
    analytic = dm.state(q, v).jdot_v
    fd = jdot_v_finite_difference(dm, q, v, dt=1e-7)
    assert np.linalg.norm(fd - analytic) <= 1e-4 * max(1.0, np.linalg.norm(analytic))
    # the thesis's 1e-8 s step also agrees, with more rounding error
    fd8 = jdot_v_finite_difference(dm, q, v, dt=1e-8)
    assert np.linalg.norm(fd8 - analytic) <= 1e-2 * max(1.0, np.linalg.norm(analytic))


def test_mirror_map_is_an_involution_and_mirrors_the_tilted_stance(seesaw: World) -> None:
    idx, sign = mirror_map(seesaw)
    q = np.random.default_rng(0).standard_normal(seesaw.nu)
    assert np.allclose(sign * (sign * q[idx])[idx], q)
    stance = seesaw.stance_joint_angles()
    assert np.allclose(sign * stance[idx], stance)
    # independent reference: the stance re-posed on the plank tilted the other way
    left = seesaw.stance_qpos_at(-0.15)[seesaw.actuated_qpos]
    right = seesaw.stance_qpos_at(0.15)[seesaw.actuated_qpos]
    assert np.allclose(sign * left[idx], right, atol=1e-6)


def test_posture_reference_interpolates_to_the_mirror(seesaw: World) -> None:
    ctrl, _dyn, _ = _problem(seesaw, board=-0.15)
    p = ctrl.posture
    assert p.reference == "mirror"
    idx, sign = ctrl.mirror
    assert np.allclose(p.reference_pose(-0.15), p.q_init)
    assert np.allclose(p.reference_pose(0.15), sign * p.q_init[idx])
    assert p.reference_pose(0.0) == pytest.approx(0.5 * (p.q_init + sign * p.q_init[idx]))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"weights": {"balance": -1.0}}, r"option weights\.balance: -1\.0 is out of range; valid: >= 0"),
        ({"weights": {"posture": float("nan")}}, r"option weights\.posture: nan is out of range"),
        ({"weights": {"posture": float("inf")}}, r"option weights\.posture: inf is out of range"),
        (
            {"weights": {"walking": 1.0}},
            r"option weights\.walking: unknown option; valid keys here: balance, posture, contact, board",
        ),
        ({"solve": {"mode": "svd"}}, r"option solve\.mode: 'svd' is not valid; valid: qr, qp"),
        (
            {"seesaw": {"plank": {"free_weights": {"board": -2.0}}}},
            r"option seesaw\.plank\.free_weights\.board: -2\.0 is out of range; valid: >= 0",
        ),
        (
            {"adaptation": {"disable": ["magic"]}},
            r"option adaptation\.disable: 'magic' is not valid; valid: rhs_offset",
        ),
        ({"balance": {"mode": "zmp"}}, r"option balance\.mode: 'zmp' is not valid; valid: cop, load"),
        ({"adaptation": {"com_error_model": [[1.0, 0.0]]}}, r"option adaptation\.com_error_model: must be"),
        ({"adaptation": {"kalman_response_s": 0.0}}, r"option adaptation\.kalman_response_s: 0\.0 is out of range"),
    ],
)
def test_bad_options_name_the_key_value_and_the_valid_ones(options: dict, message: str) -> None:
    with pytest.raises(InvalidOption, match=message):
        from_dict(MixingOptions, options)


@pytest.mark.parametrize(
    "options",
    [{"posture": {"joints": ["left_knee", "left_toe"]}}, {"sensing": {"joint_zero_offsets": {"left_toe": 0.02}}}],
)
def test_a_joint_the_robot_lacks_is_refused_before_the_trial(options: dict) -> None:
    """Joint names are the robot's: the world checks them when the controller is built."""
    from ipcontrol import run_trial
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.sim.config import TrialConfig

    config = TrialConfig(task="stand", controller="mixing", duration_s=0.01, controller_options=options)
    with pytest.raises(InvalidChoice, match=r"unknown joint 'left_toe'; valid choices: torso_yaw"):
        run_trial(config)


def test_unknown_option_through_the_trial_config() -> None:
    with pytest.raises(InvalidOption, match=r"option gain: unknown option; valid keys here: solve, weights"):
        run_trial(TrialConfig(task="stand", controller="mixing", duration_s=0.01, controller_options={"gain": 1}))


def test_load_mode_rows_ask_for_the_lipm_force(stand: World) -> None:
    ctrl, dyn, problem = _problem(stand, options=mixing_options({"balance.mode": "load"}))
    rows = next(p for p in problem.policies if p.name == "balance")
    assert rows.jacobian.shape[0] == 6
    assert rows.desired[2] == pytest.approx(dyn.humanoid_mass * 9.81, rel=1e-6)
    assert isinstance(ctrl.balance, LumpedMassBalance)


def test_failed_solve_falls_back_to_the_stance_pd(stand: World, monkeypatch: pytest.MonkeyPatch) -> None:
    import ipcontrol.policies.mixing.controller as mod

    def broken(problem, dynamics_weight=1e4):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(mod, "solve_qr", broken)
    r = run_trial(TrialConfig(task="stand", controller="mixing", duration_s=0.3))
    assert np.asarray(r.trace["ctrl.fallbacks"])[-1] == pytest.approx(0.1 / 0.001, abs=2)
    for name in stand.actuated_joints:
        assert np.all(np.isfinite(np.asarray(r.trace[f"tau.{name}"])))


@pytest.mark.parametrize("mode", ["qr", "qp"])
def test_stand_with_umbilical_and_push_stays_balanced(mode: str) -> None:
    config = TrialConfig(
        task="stand",
        plant="ideal",
        controller="mixing",
        duration_s=2.5,
        umbilical_n=40.0,
        pushes=(Push("pelvis", 30.0, 1.5, 0.2),),
        controller_options={"solve": {"mode": mode}},
    )
    r = run_trial(config)
    assert r.summary["balanced"], r.summary
    assert np.asarray(r.trace["ctrl.fallbacks"])[-1] == 0


def test_mujoco_model_untouched_by_the_controller(stand: World) -> None:
    before = np.array(stand.model.body_mass)
    MixingController(stand)
    assert np.array_equal(before, stand.model.body_mass)
    assert isinstance(stand.model, mujoco.MjModel)


def test_qr_with_and_without_torque_elimination_agree(seesaw: World) -> None:
    _, _, problem = _problem(seesaw)
    a = solve_qr(problem, dynamics_weight=1e4, eliminate_torques=True)
    b = solve_qr(problem, dynamics_weight=1e4, eliminate_torques=False)
    assert np.allclose(a.tau, b.tau, rtol=1e-5, atol=1e-5 * np.max(np.abs(b.tau)))
    assert np.allclose(a.qacc, b.qacc, rtol=1e-5, atol=1e-5 * np.max(np.abs(b.qacc)))
