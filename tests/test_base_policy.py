"""The base pose policy: the output QP (§4.9), pose inflation (§4.6), configuration
errors and run-time fallbacks, and the closed-loop linear model (§4.6)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from ipcontrol.controllers import controller_names
from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.step_response import closed_loop_modes, closed_loop_policy
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.base_pose import (
    BasePolicyOptions,
    BasePosePolicy,
    CopConstraints,
    OutputQP,
    board_tilt_basis,
    constraint_force_map,
    cop_constraints,
)
from ipcontrol.policies.base_pose.policy import CommandOptions, OutputQPOptions
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml


def _locked_bongo() -> World:
    return World(world_xml("bongo", "ideal", PhysicsOptions(board_locked=True)))


def _cop_margins(st: DynamicsState, tau: np.ndarray, half: tuple[float, float]) -> list[float]:
    """Independent check: CoPs from the KKT forward dynamics' λ and foot_wrench."""
    lam = st.forward(tau).lam
    out = []
    for side in ("left", "right"):
        cop = st.foot_wrench(lam, side).cop_sole
        out.append(float(min(half[0] - abs(cop[0]), half[1] - abs(cop[1]))))
    return out


# ---------------------------------------------------------------------- the output QP
def test_force_map_reproduces_the_kkt_constraint_forces() -> None:
    world = World.load("stand", "ideal")
    rng = np.random.default_rng(1)
    v = 0.1 * rng.standard_normal(world.nv)
    st = DynamicsModel(world).state(world.stance_qpos(), v)
    Lam, lam0 = constraint_force_map(st)
    tau = 5.0 * rng.standard_normal(world.nu)
    np.testing.assert_allclose(Lam @ tau + lam0, st.forward(tau).lam, atol=1e-6)


@pytest.mark.parametrize("solver", ["daqp", "proxsuite"])
def test_qp_keeps_every_cop_inside_for_a_command_that_would_push_one_off(solver: str) -> None:
    world = _locked_bongo()
    policy = BasePosePolicy(world)
    st = policy.dynamics.state(world.stance_qpos(), np.zeros(world.nv))
    # an ankle-roll torque pair that rolls both feet: unconstrained it puts a CoP off its sole
    tau_d = policy.gravity(st).copy()
    for side in ("left", "right"):
        tau_d[world.actuated_joints.index(f"{side}_ankle_roll")] += 60.0
    half = world.sole_half_size
    assert min(_cop_margins(st, tau_d, half)) < 0
    cons = cop_constraints(st, half, margin_m=0.02, min_normal_force_n=100.0)
    res = OutputQP(world.torque_limits, solver).solve(tau_d, cons)
    assert res.status == "solved"
    assert min(_cop_margins(st, res.tau, half)) >= 0.02 - 1e-6
    assert np.all(np.abs(res.tau) <= world.torque_limits)


def test_daqp_and_proxsuite_agree_and_warm_start_does_not_change_the_answer() -> None:
    world = World.load("stand", "ideal")
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0)
    rng = np.random.default_rng(3)
    qps = {s: OutputQP(world.torque_limits, s) for s in ("daqp", "proxsuite")}
    cold = OutputQP(world.torque_limits, "daqp", warm_start=False)
    base = np.zeros(world.nu)
    for _ in range(20):
        tau_d = base + 40.0 * rng.standard_normal(world.nu)
        a, b, c = (q.solve(tau_d, cons) for q in (qps["daqp"], qps["proxsuite"], cold))
        assert a.status in ("solved", "unconstrained")
        np.testing.assert_allclose(a.tau, b.tau, atol=1e-4)
        np.testing.assert_allclose(a.tau, c.tau, atol=1e-8)


def test_an_infeasible_qp_softens_its_cop_rows_and_logs(caplog: pytest.LogCaptureFixture) -> None:
    """x ≤ -1 and x ≥ 1 cannot both hold: the soft rows (ρ = 10⁴) split the violation,
    x = 20 / (1 + 2ρ) from min ½(x − 20)² + ½ρ((x + 1)² + (1 − x)²); non-finite data
    still fall back to the clipped torques."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]), ("a", "b"))  # x ≤ -1, x ≥ 1
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        res = qp.solve(np.array([20.0, -3.0]), cons)
    assert res.status == "soft"
    np.testing.assert_allclose(res.tau, [20.0 / (1.0 + 2e4), -3.0], rtol=1e-6, atol=1e-9)
    assert "the CoP rows made soft" in caplog.text
    res = qp.solve(np.array([np.nan, 1.0]), cons)
    assert res.status == "fallback" and np.all(np.isfinite(res.tau))
    np.testing.assert_allclose(res.tau, [0.0, 1.0])
    assert "output QP fallback" in caplog.text


# ---------------------------------------------------------------------- inflation and the basis
def test_board_tilt_basis_tilts_the_board_and_keeps_the_feet_roller_and_com() -> None:
    free = World.load("bongo", "ideal")
    U = board_tilt_basis(free)[:, 0]
    st = DynamicsModel(free).state(free.stance_qpos(), np.zeros(free.nv))
    m = free.model
    assert U[m.jnt_dofadr[m.joint("board_tilt").id]] == pytest.approx(1.0)
    assert U[m.jnt_dofadr[m.joint("roller_x").id]] == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.abs(st.jc @ U)) < 1e-8
    assert abs(st.com_jacobian[0] @ U) < 1e-8
    locked = _locked_bongo()
    UL = board_tilt_basis(locked)[:, 0]
    np.testing.assert_allclose(UL[locked.actuated_dofs], U[free.actuated_dofs])
    stl = DynamicsModel(locked).state(locked.stance_qpos(), np.zeros(locked.nv))
    assert np.max(np.abs(stl.jc @ UL)) < 1e-6


def test_inflation_correction_reduces_the_foot_constraint_violation() -> None:
    policy = BasePosePolicy(_locked_bongo(), BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))
    inf = policy.inflation
    assert inf is not None
    np.testing.assert_allclose(inf.inflate(np.zeros(1)), policy.q_ref, atol=1e-12)
    for a in (0.03, 0.05, 0.08):  # between grid points as well as on them
        linear = inf.constraint_residual(inf.linear(np.array([a])))
        corrected = inf.constraint_residual(inf.inflate(np.array([a])))
        assert corrected < 0.25 * linear, (a, linear, corrected)


# ---------------------------------------------------------------------- configuration errors
def test_base_is_registered_and_rejects_unknown_options() -> None:
    assert "base" in controller_names()
    with pytest.raises(InvalidOption, match="option kp: unknown option; valid keys here: gains, gravity, output_qp"):
        from_dict(BasePolicyOptions, {"kp": 3.0})


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"gains": {"Kp": -3.0}}, r"option gains\.Kp: -3\.0 is out of range; valid: > 0"),
        ({"gains": {"Ks": float("nan")}}, r"option gains\.Ks: nan is out of range"),
        ({"gravity": {"method": "exact"}}, r"option gravity\.method: 'exact' is not valid; valid: min_variance"),
        ({"output_qp": {"solver": "osqp"}}, r"option output_qp\.solver: 'osqp' is not valid; valid: daqp, proxsuite"),
        ({"command": {"action_basis": "lean"}}, r"'lean' is not valid; valid: none, board_tilt"),
        ({"output_qp": {"cop_margin_m": -0.01}}, r"option output_qp\.cop_margin_m: -0\.01 is out of range"),
    ],
)
def test_bad_options_raise_at_configuration_time(options: dict[str, object], message: str) -> None:
    with pytest.raises(InvalidOption, match=message):
        from_dict(BasePolicyOptions, options)


def test_a_reference_pose_that_violates_the_constraints_is_rejected() -> None:
    world = World.load("stand", "ideal")
    q = world.stance_qpos()
    q[world.actuated_qpos[world.actuated_joints.index("left_knee")]] += 0.2
    with pytest.raises(ValueError, match=r"reference pose violates the constraints by .* \(row 'left_foot"):
        BasePosePolicy(world, BasePolicyOptions(reference_qpos=tuple(q)))


def test_an_output_qp_infeasible_at_the_reference_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"output QP is infeasible at the reference pose.*normal_force_min"):
        BasePosePolicy(
            World.load("stand", "ideal"), BasePolicyOptions(output_qp=OutputQPOptions(min_normal_force_n=2000.0))
        )


# ---------------------------------------------------------------------- run-time fallbacks
def test_a_non_finite_state_gives_the_last_good_torques_and_is_logged(caplog: pytest.LogCaptureFixture) -> None:
    world = World.load("stand", "ideal")
    policy = BasePosePolicy(world)
    state = EstimatedState(0.0, world.stance_qpos(), np.zeros(world.nv), None)
    good = policy.compute(state)
    assert np.all(np.isfinite(good))
    state.qvel[world.actuated_dofs[3]] = np.nan
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        tau = policy.compute(state)
    np.testing.assert_array_equal(tau, good)
    assert policy.internals()["fallbacks"] == 1.0
    assert "base policy fallback #1" in caplog.text


def test_set_command_validates_and_overrides_the_schedule() -> None:
    policy = BasePosePolicy(
        _locked_bongo(),
        BasePolicyOptions(command=CommandOptions(action_basis="board_tilt", step=(0.02,), step_time_s=1.0)),
    )
    assert policy.command_at(0.5)[0] == 0.0 and policy.command_at(1.5)[0] == 0.02
    policy.set_command(np.array([0.01]))
    assert policy.command_at(1.5)[0] == 0.01
    with pytest.raises(ValueError, match="command must be 1 finite values"):
        policy.set_command(np.array([np.inf]))
    policy.set_command(None)
    assert policy.command_at(1.5)[0] == 0.02


# ---------------------------------------------------------------------- closed-loop linear model
def test_closed_loop_joint_coordinates_are_stable_and_only_the_bongo_is_unstable() -> None:
    """§4.6: with the board locked every mode of the closed loop decays; with the board
    free the unstable modes are motions of the bongo-board with the joints nearly still."""
    locked = closed_loop_modes(closed_loop_policy(board_locked=True))
    assert locked.n_unstable == 0
    assert np.max(locked.eigenvalues.real) < -0.5
    free = closed_loop_modes(closed_loop_policy(board_locked=False))
    assert 1 <= free.n_unstable <= 2
    assert np.all(free.unstable_joint_ratio < 1e-3)
    # the joint-dominated modes of the free-board loop decay as in the locked loop
    assert free.max_real_stable < 1e-6


# ---------------------------------------------------------------------- command line
class _CapturingRunner:
    """Stands in for run_trial: records the config and stops the command there."""

    def __init__(self) -> None:
        self.configs: list[object] = []

    def __call__(self, config: object, *, progress: bool = False) -> object:
        self.configs.append(config)
        raise KeyboardInterrupt  # the CLI exits 130; nothing is written
