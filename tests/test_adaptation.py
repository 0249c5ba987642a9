"""Model adaptation (thesis §5.4): each piece against an independent reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipcontrol.adaptation import (
    ADAPTATIONS,
    CoMKalmanFilter,
    ContactForceIntegrator,
    InertiaModification,
    KalmanPlane,
    RHSOffset,
    check_adaptation_names,
    fit_com_error_model,
    kalman_response_time,
    tune_kalman_response,
)
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.experiments import run_trial
from ipcontrol.sim import TrialConfig
from ipcontrol.world import World


@pytest.fixture(scope="module")
def stand_state():
    world = World.load("stand", "ideal")
    dm = DynamicsModel(world)
    return world, dm.state(world.stance_qpos(), np.zeros(world.nv))


def test_rhs_offset_is_zero_for_a_consistent_model_and_recovers_an_unmodelled_force(stand_state) -> None:
    world, st = stand_state
    hold = st.solve_inverse(np.zeros(world.nv))
    off = RHSOffset(world.nv)
    off.add_sample(st, hold.tau, hold.lam)
    assert np.max(np.abs(off.rhs_error)) < 1e-6
    # an unmodelled generalized force d (e.g. the umbilical on the floating base):
    # the observed torques and forces balance c - d instead of c
    d = np.zeros(world.nv)
    d[0] = 40.0
    A = np.hstack([st.actuation, st.jc.T])
    x = np.linalg.lstsq(A, st.bias - st.passive - d, rcond=None)[0]
    off2 = RHSOffset(world.nv)
    for _ in range(3):
        off2.add_sample(st, x[: world.nu], x[world.nu :])
    assert off2.samples == 3
    assert np.allclose(off2.correction, -d, atol=1e-6)


def test_inertia_modification(stand_state) -> None:
    world, st = stand_state
    dofs = np.asarray(world.actuated_dofs)
    M = st.mass_matrix
    mod = InertiaModification(3.0, 1.0, dofs).apply(M)
    expect = M.copy()
    expect[dofs, dofs] += 3.0
    assert np.array_equal(mod, expect)
    half = InertiaModification(0.0, 0.5, dofs).apply(M)
    off = ~np.eye(len(M), dtype=bool)
    assert np.allclose(half[off], 0.5 * M[off]) and np.allclose(np.diag(half), np.diag(M))
    with pytest.raises(InvalidValue, match=r"inertia diagonal_offset must be a finite number >= 0, got -1"):
        InertiaModification(-1.0, 1.0, dofs)
    with pytest.raises(InvalidValue, match=r"offdiag_scale must be in \[0, 1\], got 2"):
        InertiaModification(0.0, 2.0, dofs)


def test_contact_integrator_converges_on_a_constant_disturbance(stand_state) -> None:
    """Closed loop with the model's own KKT: an unmodelled force d makes λ_obs differ
    from λ_exp; integrating drives the expected forces onto the observed ones."""
    world, st = stand_state
    d = np.zeros(world.nv)
    d[0] = 30.0
    tau = st.solve_inverse(np.zeros(world.nv)).tau
    integ = ContactForceIntegrator(0.01)
    for _ in range(3000):
        corr = integ.correction(st)
        lam_exp = st.solve_kkt(st.generalized_force(tau) - corr, -st.jdot_v).lam
        lam_obs = st.solve_kkt(st.generalized_force(tau) + d, -st.jdot_v).lam
        integ.update(lam_obs, lam_exp)
    corr = integ.correction(st)
    lam_exp = st.solve_kkt(st.generalized_force(tau) - corr, -st.jdot_v).lam
    lam_obs = st.solve_kkt(st.generalized_force(tau) + d, -st.jdot_v).lam
    assert np.max(np.abs(lam_exp - lam_obs)) < 1e-3 * np.max(np.abs(lam_obs))


def test_contact_integrator_windup_limit() -> None:
    integ = ContactForceIntegrator(0.01, limit=5.0)
    for _ in range(10000):
        integ.update(np.array([100.0, -100.0]), np.zeros(2))
    assert np.allclose(integ.integral, [5.0, -5.0])


def test_linear_com_error_model_recovers_a_known_model() -> None:
    rng = np.random.default_rng(3)
    E = np.array([[1.05, 0.02], [-0.01, 0.97]])
    b = np.array([0.015, -0.008])
    com = rng.uniform(-0.05, 0.05, size=(20, 2))
    cop = com @ E.T + b + 1e-4 * rng.standard_normal((20, 2))
    fit = fit_com_error_model(com, cop)
    assert np.allclose(fit.matrix, E, atol=5e-3)
    assert np.allclose(fit.offset, b, atol=2e-4)
    assert fit.rms_residual_m < 2e-4 and fit.samples == 20
    assert np.allclose(fit.apply(com[0]), com[0] @ E.T + b, atol=1e-3)
    with pytest.raises(InvalidValue, match="at least 3 samples"):
        fit_com_error_model(com[:2], cop[:2])
    with pytest.raises(InvalidValue, match="do not span the plane"):
        fit_com_error_model(np.zeros((5, 2)), np.zeros((5, 2)))


def _step_response_time(kf: CoMKalmanFilter, step: float = 0.02) -> float:
    """Independent of :func:`kalman_response_time`: a larger step, both planes."""
    kf.reset(np.zeros(2), np.zeros(2))
    for k in range(int(5.0 / kf.dt)):
        kf.update(np.zeros(2), np.zeros(2), np.array([step, -step]))
        if kf.error[0] >= (1 - math.exp(-1)) * step and kf.error[1] <= -(1 - math.exp(-1)) * step:
            return (k + 1) * kf.dt
    return math.inf


@pytest.mark.parametrize("target", [0.3, 0.5, 1.0])
def test_kalman_is_tuned_to_its_response_time(target: float) -> None:
    kf = tune_kalman_response(0.001, 0.9, target)
    assert kalman_response_time(kf) == pytest.approx(target, rel=0.02)
    assert _step_response_time(kf) == pytest.approx(target, rel=0.03)
    kf.reset(np.zeros(2), np.zeros(2))
    for _ in range(int(8 * target / kf.dt)):
        kf.update(np.zeros(2), np.zeros(2), np.array([0.04, 0.0]))
    assert kf.error[0] == pytest.approx(0.04, abs=1e-3)  # converges: CoM over the CoP
    assert kf.com[0] == pytest.approx(0.04, abs=1e-3)


def test_kalman_bad_input() -> None:
    with pytest.raises(InvalidValue, match=r"KalmanPlane.error_noise must be a finite number > 0, got -1"):
        KalmanPlane(error_noise=-1.0)
    with pytest.raises(InvalidValue, match=r"target response time must be in \(0, 5\] s"):
        tune_kalman_response(0.001, 0.9, float("nan"))
    with pytest.raises(InvalidValue, match="height must be a finite number > 0"):
        CoMKalmanFilter(0.001, 0.0)


def test_adaptation_names() -> None:
    assert check_adaptation_names(["rhs_offset", "com_kalman"]) == ("rhs_offset", "com_kalman")
    with pytest.raises(InvalidChoice, match=r"unknown adaptation 'bogus'; valid choices: " + ", ".join(ADAPTATIONS)):
        check_adaptation_names(["bogus"])


def test_kalman_error_converges_to_the_umbilical_cop_offset() -> None:
    """§6.1.3: a 40 N lateral umbilical on a ≈ 900 N robot shifts the CoP ≈ 4 cm from
    the CoM.  A mixing trial on ``stand`` keeps balance with it; a fresh filter run
    over the trial's model CoM and observed CoP converges to the measured offset."""
    r = run_trial(TrialConfig(task="stand", plant="ideal", controller="mixing", duration_s=2.5, umbilical_n=40.0))
    assert r.summary["balanced"], r.summary
    t = r.trace
    time = np.asarray(t["time"])
    fl, fr = np.asarray(t["force.left.z"]), np.asarray(t["force.right.z"])
    cop = (np.asarray(t["cop.left.x"]) * fl + np.asarray(t["cop.right.x"]) * fr) / (fl + fr)
    com = np.asarray(t["com.x"])  # perfect model: the model CoM is the true one
    vel = np.gradient(com, time)
    injected = float(np.mean((cop - com)[-500:]))
    world = World.load("stand", "ideal")
    pelvis_h = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv)).com[2]
    assert injected == pytest.approx(40.0 * pelvis_h / (92.0 * 9.81), rel=0.15)  # ≈ 4 cm
    kf = tune_kalman_response(0.001, 0.9, 0.5)
    i0 = int(np.searchsorted(time, 0.3))
    kf.reset(np.array([com[i0], 0.0]), np.zeros(2))
    est = []
    for i in range(i0, len(time)):
        kf.update(np.array([com[i], 0.0]), np.array([vel[i], 0.0]), np.array([cop[i], 0.0]))
        est.append(kf.error[0])
    est_a = np.array(est)
    assert est_a[-1] == pytest.approx(injected, abs=2e-3)
    t63 = (np.argmax(est_a >= 0.632 * injected) + 1) * 0.001
    assert 0.1 < t63 < 0.75
