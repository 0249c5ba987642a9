"""Tests for lines of the base policy's gravity compensation and output QP that mutation
testing found unchecked (benchmarks/results/mutation/REPORT.md): the CoP rows of the
reference gravity QP when they bind, a fixed-base plant (no unactuated coordinates),
the error messages of the constructors and of the torque-error fit.

Each numerical check is against an independent computation or a property of the
answer, with a tolerance near the measured agreement (the margin is stated)."""

from __future__ import annotations

import logging
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from _daqp_spy import spy_daqp_senses
from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.base_pose import (
    CopConstraints,
    GravityCompensator,
    OutputQP,
    TorqueErrorModel,
    _kernels,
    cop_constraints,
    output_qp,
    solve_gravity_qp,
)
from ipcontrol.policies.base_pose.output_qp import (
    WrenchRows,
    acceleration_metric,
    cop_row_names,
    cop_wrench_rows,
    sole_wrench_selector,
    wrench_map,
)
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


def test_general_gravity_qp_reports_the_residual_of_its_equality_rows(stand) -> None:
    """``residual`` is the largest violation of ``S τ + Jcᵀ λ − M[:, u] q̈_u = c`` and
    ``Jc[:, u] q̈_u = −J̇c v``, recomputed here from the answer (measured 1.1e-7, the KKT's regularisation; a
    residual of the wrong sign is about twice the largest right-hand side, 1.8e3)."""
    _world, _dyn, st, un = stand
    sol = solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, np.ones(st.nu), st.jc, st.jdot_v, un)
    M, J = st.mass_matrix, st.jc
    rows = np.concatenate(
        [
            st.actuation @ sol.tau + J.T @ sol.lam - M[:, un] @ sol.qacc_unactuated - st.bias,
            J[:, un] @ sol.qacc_unactuated + st.jdot_v,
        ]
    )
    assert sol.residual == pytest.approx(float(np.max(np.abs(rows))), abs=1e-12)
    assert sol.residual < 1e-6


def test_variance_over_all_coordinates_weights_by_every_acceleration(stand) -> None:
    """``variance_rows="all"``: the weights are the §4.8 weights of the torques' effect
    on every coordinate's acceleration (columns ``q̈(e_i) − q̈(0)``), normalised to mean
    1, and differ from the joints-only weights."""
    _world, _dyn, ref, un = stand
    comp = GravityCompensator(ref, un, variance_rows="all")
    q0 = ref.forward(np.zeros(ref.nu)).qacc
    A = np.column_stack([ref.forward(e).qacc - q0 for e in np.eye(ref.nu)])
    w = (A * A).sum(axis=0)
    w = np.maximum(w, 1e-12 * w.max())
    np.testing.assert_allclose(comp.weights, w / w.mean(), rtol=1e-9)
    assert not np.allclose(comp.weights, GravityCompensator(ref, un).weights, rtol=1e-3)


# ---------------------------------------------------------------------- gravity: errors
def test_gravity_compensator_errors_name_the_bad_value(stand) -> None:
    _world, _dyn, ref, un = stand
    with pytest.raises(InvalidChoice, match=r"unknown gravity compensation method 'least'; valid choices: min_var"):
        GravityCompensator(ref, un, "least")
    with pytest.raises(InvalidChoice, match=r"unknown variance_rows 'feet'; valid choices: joints, all"):
        GravityCompensator(ref, un, variance_rows="feet")
    with pytest.raises(InvalidValue, match=r"^GravityCompensator needs one actuator per actuated coordinate"):
        GravityCompensator(ref, un[:-1], "min_norm")


def test_compiled_gravity_needs_contiguous_actuated_dofs() -> None:
    """Three coordinates, the middle one unactuated: the actuated dofs are no slice, so
    the compiled kernel refuses them with a message naming the fallback."""
    arm = _fixed_base_arm()
    arm.actuation = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    arm.nu = 2
    comp = GravityCompensator(arm, np.array([1]), "min_norm")  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match=r"needs contiguous actuated dofs; use solve_lean"):
        comp.compiled_slice()


def test_torque_error_fit_rejects_one_dimensional_samples() -> None:
    with pytest.raises(InvalidValue, match=r"matching sample arrays \(N x n\), got \(3,\) and \(3, 2\)"):
        TorqueErrorModel.fit(np.zeros(3), np.zeros((3, 2)), np.zeros(1), np.arange(1))
    with pytest.raises(InvalidValue, match=r"got \(3, 2\) and \(3,\)"):
        TorqueErrorModel.fit(np.zeros((3, 2)), np.zeros(3), np.zeros(2), np.arange(2))


def test_torque_error_fit_with_two_samples_is_the_line_through_them() -> None:
    """Two samples are enough for one feature and its offset: with no ridge the fit
    is the line through both points (slope and offset by hand; measured to round-off,
    bound 1e-12), for each of two torques."""
    q = np.array([[0.3], [0.7]])
    e = np.array([[1.0, -2.0], [3.0, 0.5]])
    model = TorqueErrorModel.fit(q, e, np.array([0.1]), np.arange(1), ridge=0.0)
    slope = (e[1] - e[0]) / (q[1, 0] - q[0, 0])
    offset = e[0] - slope * (q[0, 0] - 0.1)
    np.testing.assert_allclose(model.coefficients, np.column_stack([slope, offset]), atol=1e-12)
    np.testing.assert_allclose(model.predict(np.array([1.1])), offset + slope * 1.0, atol=1e-12)


def test_general_gravity_qp_refuses_weights_that_are_not_positive(stand) -> None:
    """The cost ``τᵀ diag(w) τ`` needs every weight positive and finite: a zero, a
    negative, a NaN weight or one of the wrong count is refused, naming the weights."""
    _world, _dyn, st, un = stand
    w = np.ones(st.nu)
    for bad in (0.0, -1.0, np.nan):
        weights = w.copy()
        weights[3] = bad
        with pytest.raises(InvalidValue, match=rf"^weights must be {st.nu} positive finite numbers, got array"):
            solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, weights, st.jc, st.jdot_v, un)
    with pytest.raises(InvalidValue, match=r"positive finite numbers"):
        solve_gravity_qp(st.mass_matrix, st.bias, st.actuation, w[:-1], st.jc, st.jdot_v, un)


def test_reduced_gravity_qp_inverts_a_non_identity_actuator_map() -> None:
    """Actuators with gear ratios and a permuted order (``S_a`` not the identity):
    the reduced QP's least torque equals the closed form ``τ = S⁻¹ (c − Jcᵀ λ)`` with
    ``λ`` the least-squares minimiser of ``|S⁻¹ c − S⁻¹ Jcᵀ λ|``, and the general QP's
    (measured 1.6e-10 N·m, the KKT's regularisation; bound 1e-8, margin 60)."""
    arm = _fixed_base_arm()
    arm.actuation = np.array([[0.0, 2.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.0, 1.5]])
    S, J, c = arm.actuation, arm.jc, arm.bias
    Si = np.linalg.inv(S)
    lam = np.linalg.lstsq(Si @ J.T, Si @ c, rcond=None)[0]
    expected = Si @ (c - J.T @ lam)
    comp = GravityCompensator(arm, np.zeros(0, dtype=int), "min_norm")  # type: ignore[arg-type]
    sol = comp.solve(arm)  # type: ignore[arg-type]
    np.testing.assert_allclose(sol.tau, expected, atol=1e-8)
    np.testing.assert_allclose(S @ sol.tau + J.T @ sol.lam, c, atol=1e-8)
    np.testing.assert_allclose(comp(arm), expected, atol=1e-8)  # type: ignore[arg-type]
    general = solve_gravity_qp(arm.mass_matrix, c, S, np.ones(3), J, arm.jdot_v)
    np.testing.assert_allclose(general.tau, expected, atol=1e-8)


def test_an_infeasible_cop_qp_is_counted_and_falls_back_to_the_unconstrained_torques(
    stand, caplog: pytest.LogCaptureFixture
) -> None:
    """Each foot's least normal force set to the whole weight (the two cannot both
    carry it: daqp reports infeasible, flag −1, with a finite iterate): every path
    (reference KKT, NumPy null space, compiled kernel) counts the failure in
    ``support_failures``, logs the first, and returns the torques of the same
    compensator without CoP rows (measured: identical on the NumPy paths, 2e-14 N·m on
    the compiled one; bound 1e-10; daqp's infeasible iterate would move them by 45 N·m on
    the reference path, 6.6 N·m on the compiled one)."""
    world, dyn, ref, un = stand
    weight = dyn.humanoid_mass * float(np.linalg.norm(dyn.gravity))
    comp = GravityCompensator(ref, un, "min_variance", support=(world.sole_half_size, 0.0, weight))
    free = GravityCompensator(ref, un, "min_variance")
    q, v = world.stance_qpos(), np.zeros(world.nv)
    with caplog.at_level(logging.WARNING):
        tau = comp.solve(dyn.state(q, v)).tau
        np.testing.assert_allclose(tau, free.solve(dyn.state(q, v)).tau, atol=1e-10)
        assert comp.support_failures == 1
        lean, _ = comp.solve_lean(dyn.state(q, v))
        np.testing.assert_allclose(lean, free.solve_lean(dyn.state(q, v))[0], atol=1e-10)
        assert comp.support_failures == 2
        if _kernels.AVAILABLE:
            tau_p, P, z, _sel = comp.solve_lean_compiled(dyn.state(q, v))
            np.testing.assert_allclose(tau_p - P @ z, lean, atol=1e-10)
            assert comp.support_failures == 3
    logged = [r for r in caplog.records if "CoP-constrained internal-wrench QP failed" in r.getMessage()]
    assert len(logged) == 1


def _count_support_qp(comp: GravityCompensator) -> list[int]:
    """Wrap ``comp.support_qp`` to append to the returned list on each call."""
    calls: list[int] = []
    solve = comp.support_qp

    def counted(ws: tuple[object, ...]) -> np.ndarray:
        calls.append(1)
        return solve(ws)

    comp.support_qp = counted  # type: ignore[method-assign]
    return calls


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="needs numba")
def test_the_compiled_gravity_solves_the_cop_qp_only_when_the_free_minimiser_violates_it(stand) -> None:
    """:meth:`GravityCompensator.needs_support_qp`: the compiled path solves the
    internal-wrench QP (daqp) exactly when the unconstrained minimiser breaks a CoP
    row.  The reference is computed here: the soles' wrench from the KKT forward
    dynamics at the torques of a compensator without rows, against
    :func:`cop_wrench_rows` (cases at least 1 N from a row's bound).  Either way the
    torques equal the NumPy path's (measured ≤ 4e-10 N·m; bound 1e-8)."""
    world, dyn, ref, un = stand
    free = GravityCompensator(ref, un, "min_variance")
    seen = set()
    for half in ((0.12, 0.05), (0.01, 0.005)):
        comp = GravityCompensator(ref, un, "min_variance", support=(half, 0.0, 50.0))
        calls = _count_support_qp(comp)
        C, d = cop_wrench_rows(half[0], half[1], 50.0)
        for seed in (1, 2):
            q = world.stance_qpos()
            q[world.actuated_qpos] += 0.05 * np.random.default_rng(seed).standard_normal(world.nu)
            st = dyn.state(q, np.zeros(world.nv))
            lam = st.forward(free.solve_lean(dyn.state(q, np.zeros(world.nv)))[0]).lam
            excess = float(np.max(C @ (sole_wrench_selector(st) @ lam) - d))
            assert abs(excess) > 1.0, excess
            n = len(calls)
            tau_p, P, z, _sel = comp.solve_lean_compiled(dyn.state(q, np.zeros(world.nv)))
            assert len(calls) - n == int(excess > 0), (half, seed, excess)
            lean, _ = comp.solve_lean(dyn.state(q, np.zeros(world.nv)))
            np.testing.assert_allclose(tau_p - P @ z, lean, atol=1e-8)
            seen.add(excess > 0)
        assert comp.support_failures == 0
    assert seen == {True, False}


# ---------------------------------------------------------------------- output QP
def _wrench_rows(st: DynamicsState, world: World) -> WrenchRows:
    omega, w0 = wrench_map(st, sole_wrench_selector(st), world.actuated_dofs)
    C, d = cop_wrench_rows(world.sole_half_size[0] - 0.02, world.sole_half_size[1] - 0.02, 100.0)
    return WrenchRows(omega, w0, C, d, cop_row_names())


def test_cop_row_names_are_the_rows_of_cop_constraints(stand) -> None:
    world, _dyn, st, _un = stand
    assert cop_row_names() == cop_constraints(st, world.sole_half_size).names
    assert cop_row_names()[4] == "left.normal_force_min" and cop_row_names()[9] == "right.normal_force_min"


def test_sole_wrench_selector_gives_each_soles_wrench(stand, monkeypatch: pytest.MonkeyPatch) -> None:
    """Against :meth:`DynamicsState.foot_wrench` (the sole-frame moment and force of the
    foot's rows), for the contact forces of a torque and for an arbitrary λ, at a pose
    whose sole frames are turned off the stance's (there an entry of each frame is 0,
    which hides a wrong column); the column cache is emptied first so the selector is
    built here."""
    world, dyn, _ref, un = stand
    rng = np.random.default_rng(1)
    q = world.stance_qpos()
    q[world.actuated_qpos] += 0.05 * rng.standard_normal(world.nu)
    st = dyn.state(q, np.zeros(world.nv))
    assert np.min(np.abs(st.sole_frames)) > 1e-3
    monkeypatch.setattr(output_qp, "_SEL_COLS", {})
    sel = sole_wrench_selector(st)
    for lam in (st.forward(GravityCompensator(st, un, "min_norm")(st)).lam, rng.standard_normal(st.nc)):
        expected = []
        for side in ("left", "right"):
            fw = st.foot_wrench(lam, side)
            expected += [fw.moment_sole[0], fw.moment_sole[1], fw.force_sole[2]]
        np.testing.assert_allclose(sel @ lam, expected, rtol=1e-12, atol=1e-9)  # measured: round-off


def test_output_qp_needs_only_its_own_solver(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each solver is imported at configuration time, and only that one."""
    lim = np.full(2, 10.0)
    with pytest.raises(InvalidChoice, match=r"unknown QP solver 'osqp'; valid choices: daqp, proxsuite"):
        OutputQP(lim, "osqp")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "proxsuite", None)
        assert OutputQP(lim, "daqp").solver == "daqp"
        with pytest.raises(ImportError):
            OutputQP(lim, "proxsuite")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "daqp", None)
        assert OutputQP(lim, "proxsuite").solver == "proxsuite"
        with pytest.raises(ImportError):
            OutputQP(lim, "daqp")


def test_soft_and_fallback_results_report_their_correction_and_rows() -> None:
    """The soft QP of the two contradictory rows (test_base_policy.py) reports
    ``|τ − τ_d|``; a non-finite τ_d falls back and keeps the rows it was given."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]), ("a", "b"))
    td = np.array([20.0, -3.0])
    res = qp.solve(td, cons)
    assert res.status == "soft"
    assert res.correction_norm == pytest.approx(float(np.linalg.norm(res.tau - td)), rel=1e-12)
    assert res.correction_norm == pytest.approx(20.0 - 20.0 / (1.0 + 2e4), rel=1e-6)
    bad = qp.solve(np.array([np.nan, 1.0]), cons)
    assert bad.status == "fallback" and bad.constraints is cons


def test_wrench_form_falls_back_on_non_finite_torques_and_returns_floats(stand) -> None:
    world, _dyn, st, un = stand
    rows = _wrench_rows(st, world)
    qp = OutputQP(world.torque_limits)
    td = GravityCompensator(st, un, "min_norm")(st)
    bad = td.copy()
    bad[[0, 5]] = [np.nan, 1e6]
    res, _w = qp.solve_wrench(bad, rows)
    assert res.status == "fallback"
    expected = np.clip(np.where(np.isfinite(bad), bad, 0.0), -world.torque_limits, world.torque_limits)
    np.testing.assert_array_equal(res.tau, expected)
    whole = np.round(td).astype(int)  # integer torques that keep every row: returned as floats
    res, w = qp.solve_wrench(whole, rows)
    assert res.status == "unconstrained" and res.tau.dtype == np.float64 and res.n_active == 0
    np.testing.assert_array_equal(res.tau, whole)
    np.testing.assert_allclose(w, rows.wrench(whole.astype(float)), rtol=1e-12)


@pytest.mark.parametrize("use_kernels", [False, True])
def test_six_variable_path_counts_a_torque_at_its_bound_as_active(stand, use_kernels: bool) -> None:
    """A τ_d that violates one CoP row slightly and whose solution puts a wrist torque
    (a column of Ω of norm 0.002) half the activity tolerance inside its bound: the
    six-variable path (NumPy or compiled) counts that bound as active, as the full QP
    (:meth:`OutputQP.solve`) does."""
    if use_kernels and not _kernels.AVAILABLE:
        pytest.skip("needs numba")
    world, _dyn, st, un = stand
    rows = _wrench_rows(st, world)
    lim = world.torque_limits
    qp = OutputQP(lim)
    qp.use_kernels = use_kernels
    k = int(np.argmin(np.linalg.norm(rows.omega, axis=0)))
    td = GravityCompensator(st, un, "min_norm")(st)
    j = int(np.argmax(np.linalg.norm(rows.omega, axis=0)))
    tol = 1e-9 * max(float(lim.max()), float(np.abs(rows.bound - rows.rows @ rows.w0).max()))
    td[k] = lim[k] - 0.5 * tol
    # push joint j until the most-violated row is 1e-3 N over its bound (the rows are affine in τ)
    g0 = rows.rows @ rows.wrench(td) - rows.bound
    slope = rows.rows @ rows.omega[:, j]
    r = int(np.argmin(np.where(slope > 0, -g0 / np.where(slope > 0, slope, 1.0), np.inf)))  # the first row reached
    td[j] += (1e-3 - g0[r]) / slope[r]
    for _ in range(4):  # move τ_d[k] so that the solution's x[k] = lim[k] − tol/2
        res, _w = qp.solve_wrench(td, rows)
        td[k] += lim[k] - 0.5 * tol - res.tau[k]
    res, _w = qp.solve_wrench(td, rows)
    assert np.all(np.abs(td) <= lim) and res.status == "solved"
    assert lim[k] - tol <= abs(res.tau[k]) <= lim[k]
    full = OutputQP(lim, hessian=qp._H).solve(td, rows.as_cop_constraints())
    n_rows = int(np.count_nonzero(rows.rows @ rows.wrench(res.tau) >= rows.bound - tol))
    assert n_rows >= 1
    assert res.n_active == full.n_active == n_rows + 1


def test_min_margin_is_the_smallest_row_margin_over_the_row_norm(stand) -> None:
    """:attr:`OutputQPResult.min_margin` against its definition (each row's ``h − G τ``
    divided by that row's norm), and NaN for non-finite rows."""
    world, _dyn, st, un = stand
    cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0)
    qp = OutputQP(world.torque_limits)
    tau = GravityCompensator(st, un, "min_norm")(st)
    res = qp.solve(tau, cons)
    expected = np.min((cons.h - cons.G @ res.tau) / np.linalg.norm(cons.G, axis=1))
    assert res.min_margin == pytest.approx(float(expected), rel=1e-12)
    bad = CopConstraints(cons.G, np.where(np.arange(cons.h.size) == 3, np.nan, cons.h), cons.names)
    res = qp.solve(tau, bad)
    assert res.status == "fallback" and np.isnan(res.min_margin)


def test_daqp_keeps_the_active_set_for_the_next_solve(stand) -> None:
    """The warm start: after a solved QP its active rows and bounds (as many as the
    result counts) are kept to start the next solve from; the answers equal a cold
    QP's (test_base_policy.py checks the same on 20 solves)."""
    world, _dyn, st, _un = stand
    cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0)
    rng = np.random.default_rng(3)
    warm, cold = OutputQP(world.torque_limits), OutputQP(world.torque_limits, warm_start=False)
    for _ in range(5):
        td = 40.0 * rng.standard_normal(world.nu)
        a, b = warm.solve(td, cons), cold.solve(td, cons)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(a.tau, b.tau, atol=1e-8)
        assert warm._sense is not None and int(warm._sense.sum()) == a.n_active > 0


def test_fallbacks_are_logged_ten_times_then_every_thousandth(stand, caplog: pytest.LogCaptureFixture) -> None:
    """Each fallback names its cause in the log; after the tenth only every thousandth
    is logged (1000 non-finite τ_d: 11 warnings), in the torque and the wrench form."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0]]), np.array([1.0]), ("a",))
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        for _ in range(1000):
            assert qp.solve(np.array([np.nan, 1.0]), cons).status == "fallback"
    msgs = [r.getMessage() for r in caplog.records if r.name == "ipcontrol.policies.base_pose"]
    assert len(msgs) == 11 and msgs[-1].startswith("output QP fallback #1000 (non-finite QP data)")
    world, _dyn, st, un = stand
    caplog.clear()
    td = GravityCompensator(st, un, "min_norm")(st)
    td[0] = np.nan
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        res, _w = OutputQP(world.torque_limits).solve_wrench(td, _wrench_rows(st, world))
    assert res.status == "fallback"
    assert "output QP fallback #1 (non-finite QP data)" in caplog.text


def test_soft_result_counts_no_active_rows() -> None:
    """The soft QP's result reports ``n_active`` 0 (its rows are not enforced)."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]), ("a", "b"))
    res = qp.solve(np.array([20.0, -3.0]), cons)
    assert res.status == "soft" and res.n_active == 0


def test_a_solver_overshoot_within_the_tolerance_is_clipped_to_the_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    """A solver answer a hair outside a torque bound (1e-7 N·m, inside the feasibility
    tolerance) is accepted and clipped: no torque above its limit leaves the QP."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[0.0, 1.0]]), np.array([100.0]), ("a",))
    monkeypatch.setattr(qp, "_daqp", lambda td, G, h: (np.array([10.0 + 1e-7, -10.0 - 1e-7]), 2, True))
    res = qp.solve(np.array([20.0, -20.0]), cons)
    assert res.status == "solved"
    np.testing.assert_array_equal(res.tau, [10.0, -10.0])


def _one_cop_row_over(rows, td: np.ndarray, by: float) -> np.ndarray:
    """τ_d moved along its most effective joint until one CoP row is ``by`` N over its
    bound (the first row the move reaches)."""
    td = td.copy()
    j = int(np.argmax(np.linalg.norm(rows.omega, axis=0)))
    g0 = rows.rows @ rows.wrench(td) - rows.bound
    slope = rows.rows @ rows.omega[:, j]
    r = int(np.argmin(np.where(slope > 0, -g0 / np.where(slope > 0, slope, 1.0), np.inf)))
    td[j] += (by - g0[r]) / slope[r]
    return td


@pytest.mark.parametrize("use_kernels", [False, True])
def test_six_variable_answer_within_the_bounds_skips_the_full_qp(
    stand, use_kernels: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A τ_d 1e-3 N over one CoP row, far inside every torque bound: the six-variable
    QP's answer is within the bounds, so it is returned without the full QP, and it
    equals the full QP's answer (measured 9e-16 N·m, bound 1e-8)."""
    if use_kernels and not _kernels.AVAILABLE:
        pytest.skip("needs numba")
    world, _dyn, st, un = stand
    rows = _wrench_rows(st, world)
    lim = world.torque_limits
    td = GravityCompensator(st, un, "min_norm")(st)
    td = _one_cop_row_over(rows, td, 1e-3)
    assert np.all(np.abs(td) < 0.9 * lim)
    full = OutputQP(lim).solve(td, rows.as_cop_constraints())
    qp = OutputQP(lim)
    qp.use_kernels = use_kernels

    def no_full_qp(*_a: object) -> None:
        raise AssertionError("the full QP ran")

    monkeypatch.setattr(qp, "solve", no_full_qp)
    res, _w = qp.solve_wrench(td, rows)
    assert res.status == full.status == "solved"
    np.testing.assert_allclose(res.tau, full.tau, atol=1e-8)


def test_the_acceleration_metric_is_normalised_to_a_unit_spectral_norm() -> None:
    """``FᵀF/‖FᵀF‖₂ + ε I``: without ε its largest eigenvalue is 1 (to round-off)."""
    F = np.random.default_rng(2).standard_normal((7, 4)) * 30.0
    eps = 1e-3
    H = acceleration_metric(F, eps)
    assert float(np.max(np.linalg.eigvalsh(H - eps * np.eye(4)))) == pytest.approx(1.0, rel=1e-12)


def test_daqp_starts_from_the_kept_active_set_only_with_warm_start(monkeypatch: pytest.MonkeyPatch) -> None:
    """The second of two binding solves hands daqp the first one's active set as its
    starting ``sense`` with ``warm_start=True``, and zeros with ``warm_start=False``."""
    senses = spy_daqp_senses(monkeypatch)
    cons = CopConstraints(np.array([[1.0, 1.0]]), np.array([1.0]), ("a",))
    for warm in (True, False):
        senses.clear()
        qp = OutputQP(np.full(2, 10.0), warm_start=warm)
        first = qp.solve(np.array([3.0, 2.0]), cons)
        kept = qp._sense.copy() if qp._sense is not None else None
        qp.solve(np.array([2.0, 3.0]), cons)
        assert first.status == "solved" and first.n_active == 1 and kept is not None
        np.testing.assert_array_equal(senses[1], kept if warm else np.zeros_like(kept))


def test_an_infeasible_solver_answer_goes_soft_naming_the_violation(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A solver that reports success with a point 1 N·m outside a row: the soft QP
    answers and the log names the violation."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0]]), np.array([1.0]), ("a",))
    monkeypatch.setattr(qp, "_daqp", lambda td, G, h: (np.array([2.0, 0.0]), 1, True))
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        res = qp.solve(np.array([3.0, 0.0]), cons)
    assert res.status == "soft"
    assert "daqp returned an infeasible point (violation 1)" in caplog.text


def test_the_wrench_form_recomputes_every_product_when_one_is_missing(stand) -> None:
    """``solve_prepared`` given ``OH`` and ``P`` but not ``A`` (or ``A`` but not ``P``)
    computes all three itself: the answer is :meth:`OutputQP.solve_wrench`'s."""
    world, _dyn, st, un = stand
    rows = _wrench_rows(st, world)
    lim = world.torque_limits
    td = GravityCompensator(st, un, "min_norm")(st)
    td = _one_cop_row_over(rows, td, 1e-3)  # one CoP row 1e-3 N over its bound
    qp = OutputQP(lim)
    ref, _w = qp.solve_wrench(td, rows)
    w_d = rows.omega @ td + rows.w0
    viol = rows.rows @ w_d - rows.bound
    excess = float((np.abs(td) - lim).max())
    assert ref.status == "solved" and float(viol.max()) > 0.0 and excess <= 0.0
    OH = rows.omega @ qp._Hinv
    P = OH @ rows.omega.T
    for kw in ({"OH": OH, "P": P}, {"OH": OH, "A": rows.rows @ P}):
        res, _w = OutputQP(lim).solve_prepared(td, rows, w_d, viol, excess, **kw)  # type: ignore[arg-type]
        np.testing.assert_allclose(res.tau, ref.tau, rtol=0, atol=1e-12)


def test_output_qp_refuses_a_singular_hessian() -> None:
    """A positive semi-definite Hessian with a zero eigenvalue is not positive definite."""
    with pytest.raises(InvalidValue, match=r"^QP hessian must be positive definite$"):
        OutputQP(np.full(2, 10.0), hessian=np.diag([1.0, 0.0]))


def test_proxsuite_counts_the_active_rows_as_daqp_does(stand) -> None:
    """On binding solves proxsuite's ``n_active`` (duals above 1e-9) equals daqp's."""
    world, _dyn, st, _un = stand
    cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0)
    rng = np.random.default_rng(3)
    daqp_qp, prox_qp = OutputQP(world.torque_limits), OutputQP(world.torque_limits, "proxsuite")
    for _ in range(5):
        td = 40.0 * rng.standard_normal(world.nu)
        a, b = daqp_qp.solve(td, cons), prox_qp.solve(td, cons)
        assert a.status == b.status == "solved"
        assert b.n_active == a.n_active > 0


def test_a_soft_qp_that_raises_falls_back_to_the_clipped_torques(monkeypatch: pytest.MonkeyPatch) -> None:
    """The solver fails, then the soft QP raises: the result is the fallback, τ_d
    clipped to the limits, checked against the rows it was given."""
    import daqp

    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0]]), np.array([-1.0]), ("a",))
    monkeypatch.setattr(qp, "_daqp", lambda td, G, h: (np.zeros(2), 0, False))

    def boom(*args: object, **kw: object) -> object:
        raise RuntimeError("daqp internal")

    monkeypatch.setattr(daqp, "solve", boom)
    res = qp.solve(np.array([20.0, -3.0]), cons)
    assert res.status == "fallback" and res.constraints is cons
    np.testing.assert_array_equal(res.tau, [10.0, -3.0])
    assert res.min_margin == pytest.approx(-11.0, rel=1e-12)  # h − G τ = −1 − 10, row norm 1


def test_integer_desired_torques_come_back_as_floats() -> None:
    """An integer τ_d inside every bound is returned unconstrained, as floats."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0]]), np.array([100.0]), ("a",))
    res = qp.solve(np.array([1, -2]), cons)
    assert res.status == "unconstrained" and res.tau.dtype == np.float64
    np.testing.assert_array_equal(res.tau, [1.0, -2.0])


def test_soft_results_are_logged_ten_times_then_every_thousandth(caplog: pytest.LogCaptureFixture) -> None:
    """Each soft answer names its cause in the log; after the tenth only every
    thousandth is logged (1000 solves of two contradictory rows: 11 warnings)."""
    qp = OutputQP(np.full(2, 10.0))
    cons = CopConstraints(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]), ("a", "b"))
    with caplog.at_level(logging.WARNING, logger="ipcontrol.policies.base_pose"):
        for _ in range(1000):
            assert qp.solve(np.array([20.0, -3.0]), cons).status == "soft"
    msgs = [r.getMessage() for r in caplog.records if r.name == "ipcontrol.policies.base_pose"]
    assert len(msgs) == 11
    assert msgs[0] == "output QP #1 (daqp reported failure): the CoP rows made soft"
    assert msgs[-1] == "output QP #1000 (daqp reported failure): the CoP rows made soft"


def test_unsigned_integer_limits_give_the_answers_of_float_limits() -> None:
    """Torque limits given as unsigned integers (``-lim`` of a ``uint16`` array would wrap
    to 65526) bound the torques as the same limits in floats do: a binding row (the
    projection of (3, 2) on x + y ≤ 1 is (1, 0)), two contradictory rows (soft) and a
    non-finite τ_d (fallback)."""
    binding = CopConstraints(np.array([[1.0, 1.0]]), np.array([1.0]), ("a",))
    contradictory = CopConstraints(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]), ("a", "b"))
    cases = (
        (np.array([3.0, 2.0]), binding, "solved", [1.0, 0.0]),
        (np.array([20.0, -3.0]), contradictory, "soft", None),
        (np.array([np.nan, 20.0]), binding, "fallback", [0.0, 10.0]),
    )
    for td, cons, status, expected in cases:
        ref = OutputQP(np.full(2, 10.0)).solve(td, cons)
        res = OutputQP(np.full(2, 10, dtype=np.uint16)).solve(td, cons)
        assert res.status == ref.status == status
        np.testing.assert_array_equal(res.tau, ref.tau)
        if expected is not None:
            np.testing.assert_allclose(res.tau, expected, rtol=0, atol=1e-9)  # daqp's answer: round-off
        assert np.all(np.abs(res.tau) <= 10.0)


def test_a_desired_wrench_on_a_row_boundary_is_returned_unconstrained(stand, monkeypatch: pytest.MonkeyPatch) -> None:
    """The wrench form, with the least normal force set to the lighter foot's load at
    the gravity torques, so that its row holds with equality (``C w_d − d`` is exactly
    0 there, negative elsewhere): τ_d keeps every row, so it is its own answer, as the
    module docstring says, without a QP solve."""
    import daqp

    world, _dyn, st, un = stand
    omega, w0 = wrench_map(st, sole_wrench_selector(st), world.actuated_dofs)
    td = GravityCompensator(st, un, "min_norm")(st)
    w_d = omega @ td + w0
    fmin = float(min(w_d[2], w_d[5]))
    C, d = cop_wrench_rows(world.sole_half_size[0] - 0.02, world.sole_half_size[1] - 0.02, fmin)
    rows = WrenchRows(omega, w0, C, d, cop_row_names())
    viol = C @ w_d - d
    assert float(viol.max()) == 0.0 and int(np.count_nonzero(viol == 0.0)) >= 1
    assert float((np.abs(td) - world.torque_limits).max()) < 0.0

    def no_qp(*_a: object) -> None:
        raise AssertionError("a QP ran")

    monkeypatch.setattr(daqp, "solve", no_qp)
    res, w = OutputQP(world.torque_limits).solve_wrench(td, rows)
    assert res.status == "unconstrained" and res.n_active == 0 and res.correction_norm == 0.0
    np.testing.assert_array_equal(res.tau, td)
    np.testing.assert_array_equal(w, w_d)
