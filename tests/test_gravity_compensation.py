"""The constrained gravity compensation (``dynamics/gravity.py``): the torques recorded
from commit fbbb828's code (``benchmarks/record_gravity_compensation.py``), what they
solve, the prepared form against the one-call form, and its bad inputs."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.dynamics.gravity import ConstrainedGravityCompensation, _solve, gravity_compensation
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.machine import machine_info
from ipcontrol.policies.pd import JointPDController, PDOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import record_gravity_compensation as rgc

RECORDED = Path(__file__).parent / "data" / "gravity_compensation_fbbb828.npz"
"""The torques of commit fbbb828's ``gravity_compensation`` on the recording script's
states, on a 2-core AMD EPYC."""
RTOL, ATOL = 0.0, 2e-6
"""Where the CPU or the library versions differ from the recording's [N·m]: another
BLAS kernel rounds the products and the solve differently, and the normal equations
(the unactuated weight 1e6) have a condition number of 5e7-2e8 on these states, so the
torques carry ≈ 1e-7 N·m of round-off (measured against exact rational arithmetic:
0.3-4.6e-7 N·m), against torques up to 57 N·m."""


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    return dict(np.load(RECORDED))


def _same_machine(rec: dict[str, np.ndarray]) -> bool:
    return (str(rec["cpu"]), str(rec["numpy"]), str(rec["mujoco"])) == (
        machine_info()["cpu"],
        np.__version__,
        mujoco.__version__,
    )


@pytest.mark.parametrize("name", list(rgc.WORLDS))
def test_the_torques_are_the_recorded_ones(recorded: dict[str, np.ndarray], name: str) -> None:
    """Bit for bit on the recording's CPU and library versions, within round-off
    elsewhere: the one-call function and the prepared form alike."""
    world = rgc.world_of(name)
    dyn = DynamicsModel(world)
    unact = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
    prepared = ConstrainedGravityCompensation(dyn.actuation, unact)
    qs, vs, fs, has_f, want = (recorded[f"{name}_{k}"] for k in ("qpos", "qvel", "force", "has_force", "tau"))
    assert len(qs) == rgc.DRAWS + 1
    for q, v, f, hf, tau in zip(qs, vs, fs, has_f, want, strict=True):
        st = dyn.state(q, v)
        bias = st.bias - f if hf else None
        for got in (gravity_compensation(st, unact, bias=bias), prepared(st, bias)):
            if _same_machine(recorded):
                assert got.tobytes() == tau.tobytes(), f"max difference {np.max(np.abs(got - tau)):.3g}"
            else:
                np.testing.assert_allclose(got, tau, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("name", list(rgc.WORLDS))
def test_the_torques_are_the_weighted_least_squares_solution(name: str) -> None:
    """τ = bias_a − Jc_aᵀλ with λ minimising |bias_a − Jc_aᵀλ|² + w |bias_u − Jc_uᵀλ|²:
    the same torques as an SVD least-squares solve of the stacked rows (no normal
    equations, no ridge)."""
    world = rgc.world_of(name)
    dyn = DynamicsModel(world)
    unact = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
    act = np.asarray(world.actuated_dofs)
    for q, v, _ in rgc.states(world, np.random.default_rng(5))[:4]:
        st = dyn.state(q, v)
        tau = ConstrainedGravityCompensation(dyn.actuation, unact)(st)
        Ja, Ju, ga, gu = st.jc[:, act], st.jc[:, unact], st.bias[act], st.bias[unact]
        lam = np.linalg.lstsq(np.vstack([Ja.T, 1e3 * Ju.T]), np.concatenate([ga, 1e3 * gu]), rcond=None)[0]
        np.testing.assert_allclose(tau, ga - Ja.T @ lam, rtol=0, atol=1e-6)


def test_a_permuted_or_geared_actuation_solves_with_it() -> None:
    """A permuted unit selection (its inputs the joint torques reordered) and a geared
    one (a solve) give what ``np.linalg.solve(S_a, τ_joint)`` gives, bit for bit."""
    world = rgc.world_of("stand")
    dyn = DynamicsModel(world)
    st = dyn.state(world.stance_qpos(), np.zeros(world.nv))
    unact = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
    tau_joint = gravity_compensation(st, unact)  # the stand world's S_a is the identity
    rng = np.random.default_rng(1)
    nu = st.actuation.shape[1]
    for S in (st.actuation[:, rng.permutation(nu)], st.actuation * rng.uniform(0.5, 2.0, nu)):

        class _State:
            actuation, jc, bias = S, st.jc, st.bias

        got = ConstrainedGravityCompensation(S, unact)(_State())  # type: ignore[arg-type]
        S_a = S[np.asarray(world.actuated_dofs)]
        assert got.tobytes() == np.linalg.solve(S_a, tau_joint).tobytes()


def test_bad_inputs_name_the_value() -> None:
    world = rgc.world_of("stand")
    dyn = DynamicsModel(world)
    nv = world.nv
    with pytest.raises(InvalidValue, match=rf"indices in range\({nv}\), got \[0, {nv}\]"):
        ConstrainedGravityCompensation(dyn.actuation, [0, nv])
    with pytest.raises(InvalidValue, match="indices"):
        ConstrainedGravityCompensation(dyn.actuation, np.array([0.5]))
    wide = np.hstack([dyn.actuation, dyn.actuation[:, :1]])
    with pytest.raises(InvalidValue, match="one actuator per actuated joint"):
        ConstrainedGravityCompensation(wide, np.arange(6))
    other = DynamicsModel(rgc.world_of("bongo"))
    prep = ConstrainedGravityCompensation(other.actuation, np.arange(6))
    with pytest.raises(InvalidValue, match="actuation is not the one"):
        prep(dyn.state(world.stance_qpos(), np.zeros(nv)))


def test_a_singular_or_non_finite_system_is_numpys_solve() -> None:
    """The direct kernel call falls back to ``np.linalg.solve``: a singular matrix
    raises its ``LinAlgError`` (no warning first), non-finite inputs give its values."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(np.linalg.LinAlgError, match="Singular"):
            _solve(np.zeros((3, 3)), np.ones(3))
    a = np.array([[1.0, np.nan], [0.0, 2.0]])
    np.testing.assert_array_equal(_solve(a, np.ones(2)), np.linalg.solve(a, np.ones(2)))
    a = np.array([[4.0, 1.0], [1.0, 3.0]])
    assert _solve(a, np.array([1.0, 2.0])).tobytes() == np.linalg.solve(a, np.array([1.0, 2.0])).tobytes()


def test_the_pd_servo_adds_the_prepared_compensation_and_reports_its_norms() -> None:
    """The PD's torques are its PD terms plus the one-call compensation, bit for bit,
    and its internals are ``np.linalg.norm``'s values; a non-finite pose command is
    refused."""
    world = rgc.world_of("bongo")
    pd = JointPDController(world, PDOptions(reference="stance"))
    q, v, _ = rgc.states(world, np.random.default_rng(3))[2]
    tau = pd.compute(EstimatedState(0.0, q, v, None))
    st = DynamicsModel(world).state(q, v)
    tau_g = gravity_compensation(st, pd.unactuated)
    err = pd.q_ref - q[world.actuated_qpos]
    assert tau.tobytes() == (pd.kp * err - pd.kd * v[world.actuated_dofs] + tau_g).tobytes()
    assert pd.internals() == {
        "pose_error_norm": float(np.linalg.norm(err)),
        "gravity_torque_norm": float(np.linalg.norm(tau_g)),
    }
    bad = np.zeros(len(pd.q_ref))
    bad[3] = np.nan
    with pytest.raises(InvalidValue, match=f"{len(pd.q_ref)} finite numbers"):
        pd.set_command(bad)
