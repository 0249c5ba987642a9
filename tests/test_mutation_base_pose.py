"""Tests for lines of the base policy's gravity compensation and output QP that mutation
testing found unchecked (benchmarks/results/mutation/REPORT.md): the CoP rows of the
reference gravity QP when they bind, a fixed-base plant (no unactuated coordinates),
the error messages of the constructors and of the torque-error fit.

Each numerical check is against an independent computation or a property of the
answer, with a tolerance near the measured agreement (the margin is stated)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.base_pose import GravityCompensator, TorqueErrorModel, solve_gravity_qp
from ipcontrol.policies.base_pose.output_qp import cop_wrench_rows, sole_wrench_selector
from ipcontrol.world import World

ROW_VIOLATION_N = 1e-7
"""[N, N·m] Largest violation of a CoP row by the reference gravity QP's answer:
measured ≤ 6e-11 over the cases below (margin > 1000)."""

LEAN_AGREEMENT_NM = 1e-2
"""[N·m] The reference gravity QP (:meth:`GravityCompensator.solve`, regularised KKT and
daqp) against the per-tick null-space path (:meth:`GravityCompensator.solve_lean`) with
binding CoP rows: measured ≤ 1.4e-3 N·m (margin 7); a CoP row built wrong moves the
torques by 5 to 4000 N·m."""


# ---------------------------------------------------------------------- gravity: CoP rows
@pytest.fixture(scope="module")
def stand() -> tuple[World, DynamicsModel, DynamicsState, np.ndarray]:
    world = World.load("stand", "ideal")
    dyn = DynamicsModel(world)
    ref = dyn.state(world.stance_qpos(), np.zeros(world.nv))
    return world, dyn, ref, np.setdiff1d(np.arange(world.nv), world.actuated_dofs)


def test_reference_gravity_qp_keeps_every_cop_row_when_it_binds(stand) -> None:
    """Narrow support rectangles and a high least normal force make each of the ten
    rows (both feet: CoP x max/min, y max/min, normal force) bind in some case; the
    answer of :meth:`GravityCompensator.solve` keeps all of them (checked on the
    soles' wrench from the KKT forward dynamics at its torques) and equals the
    null-space path, whose rows are built independently (:func:`cop_wrench_rows`)."""
    world, dyn, ref, un = stand
    rng = np.random.default_rng(3)
    active: set[int] = set()
    weight = dyn.humanoid_mass * float(np.linalg.norm(dyn.gravity))
    for _ in range(4):
        q = world.stance_qpos()
        q[world.actuated_qpos] += 0.05 * rng.standard_normal(world.nu)
        st = dyn.state(q, np.zeros(world.nv))
        for half, fmin in (((0.01, 0.005), 50.0), ((0.02, 0.02), 0.4 * weight), ((0.12, 0.05), 0.48 * weight)):
            comp = GravityCompensator(ref, un, "min_variance", support=(half, 0.0, fmin))
            tau = comp.solve(st).tau
            lean, _ = comp.solve_lean(dyn.state(q, np.zeros(world.nv)))
            assert comp.support_failures == 0
            C, d = cop_wrench_rows(half[0], half[1], fmin)
            w = sole_wrench_selector(st) @ st.forward(tau).lam
            assert np.max(C @ w - d) <= ROW_VIOLATION_N
            np.testing.assert_allclose(tau, lean, atol=LEAN_AGREEMENT_NM)
            active |= set(np.flatnonzero(C @ w >= d - 1e-6 * max(1.0, fmin)).tolist())
    assert active == set(range(10)), sorted(active)


# ---------------------------------------------------------------------- gravity: fixed base
def _fixed_base_arm() -> SimpleNamespace:
    """A three-joint fixed-base arm whose tip touches a surface (one constraint row):
    every coordinate actuated (S = I), none unactuated.  It carries the attributes of
    a :class:`~ipcontrol.dynamics.DynamicsState` that the compensator reads."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((3, 3))
    return SimpleNamespace(
        actuation=np.eye(3),
        nu=3,
        nc=1,
        jc=rng.standard_normal((1, 3)),
        mass_matrix=A @ A.T + 3.0 * np.eye(3),
        bias=rng.standard_normal(3),
        jdot_v=np.array([0.1]),
        time=0.0,
        foot_rows={"left": slice(0, 1), "right": slice(0, 1)},
    )


def test_fixed_base_gravity_leaves_the_contact_force_internal() -> None:
    """With no unactuated coordinate the whole contact force is internal: the least
    torque is ``c`` with its component along ``Jcᵀ`` carried by the contact,
    ``τ = (I − Jcᵀ (Jc Jcᵀ)⁻¹ Jc) c``, and ``τ + Jcᵀ λ = c``; the compiled path's
    workspace has one internal-wrench variable per constraint row (k = nc)."""
    arm = _fixed_base_arm()
    J, c = arm.jc, arm.bias
    expected = c - J.T @ np.linalg.solve(J @ J.T, J @ c)
    comp = GravityCompensator(arm, np.zeros(0, dtype=int), "min_norm")  # type: ignore[arg-type]
    tau, lam = comp.solve_lean(arm)  # type: ignore[arg-type]
    np.testing.assert_allclose(tau, expected, atol=1e-12)  # measured 0 (round-off)
    np.testing.assert_allclose(tau + J.T @ lam, c, atol=1e-12)
    np.testing.assert_allclose(comp.solve(arm).tau, expected, atol=1e-8)  # type: ignore[arg-type]
    general = solve_gravity_qp(arm.mass_matrix, c, arm.actuation, np.ones(3), J, arm.jdot_v)
    np.testing.assert_allclose(general.tau, expected, atol=1e-8)
    _starts, H, g, A, *_ = comp.compiled_workspace(arm)  # type: ignore[arg-type]
    assert H.shape == (1, 1) and g.shape == (1,) and A.shape == (10, 1)


def test_general_gravity_qp_takes_integer_valued_index_arrays(stand) -> None:
    """``unactuated`` is converted to integer indices: a float array of whole numbers
    gives the same answer as the integer one."""
    _world, _dyn, st, un = stand
    w = np.ones(st.nu)
    ints = solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, w, st.jc, st.jdot_v, un)
    floats = solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, w, st.jc, st.jdot_v, un.astype(float))
    np.testing.assert_array_equal(floats.tau, ints.tau)


# ---------------------------------------------------------------------- gravity: errors
def test_gravity_compensator_errors_name_the_bad_value(stand) -> None:
    _world, _dyn, ref, un = stand
    with pytest.raises(InvalidChoice, match=r"unknown gravity compensation method 'least'; valid choices: min_var"):
        GravityCompensator(ref, un, "least")
    with pytest.raises(InvalidChoice, match=r"unknown variance_rows 'feet'; valid choices: joints, all"):
        GravityCompensator(ref, un, variance_rows="feet")
    with pytest.raises(InvalidValue, match=r"^GravityCompensator needs one actuator per actuated coordinate"):
        GravityCompensator(ref, un[:-1], "min_norm")


def test_torque_error_fit_rejects_one_dimensional_samples() -> None:
    with pytest.raises(InvalidValue, match=r"matching sample arrays \(N x n\), got \(3,\) and \(3, 2\)"):
        TorqueErrorModel.fit(np.zeros(3), np.zeros((3, 2)), np.zeros(1), np.arange(1))
    with pytest.raises(InvalidValue, match=r"got \(3, 2\) and \(3,\)"):
        TorqueErrorModel.fit(np.zeros((3, 2)), np.zeros(3), np.zeros(2), np.arange(2))
