"""The base policy's per-tick path against the straightforward reference
computation (:meth:`BasePosePolicy.torques`): the null-space
gravity QP against an independent exact solution (SVD null space, no regularisation)
and against :meth:`GravityCompensator.solve`, the wrench-space output QP against
:meth:`OutputQP.solve`, and the whole tick (NumPy and compiled kernels) against
``BasePosePolicy.torques`` on seeded states of stand, seesaw and the bongo-board
(locked and free), most of them with the output QP active."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from ipcontrol.dynamics import DynamicsState
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.base_pose import (
    BasePolicyOptions,
    BasePosePolicy,
    GainOptions,
    OutputQP,
    _kernels,
    cop_constraints,
)
from ipcontrol.policies.base_pose.output_qp import WrenchRows, cop_wrench_rows, sole_wrench_selector, wrench_map
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

WORLDS = {
    "stand": ("stand", "ideal", False),
    "seesaw": ("seesaw", "ideal", False),
    "bongo_locked": ("bongo", "ideal", True),
    "bongo_free": ("bongo", "ideal", False),
    "bongo_free_contact": ("bongo", "contact", False),  # 22 constraint rows, the free roller and plank bodies
}

TORQUE_ATOL = 1e-3
"""[N·m] Fast path against the reference tick.  The reference's gravity KKT solves
carry a 1e-10 relative Tikhonov term, which moves its torques by up to ≈ 3e-4 N·m
(measured against the exact solution below); the fast path itself agrees with the exact
solution to < 1e-8 N·m (test_null_space_gravity_matches_an_exact_solution)."""


def _world(key: str) -> World:
    task, plant, locked = WORLDS[key]
    return World(world_xml(task, plant, PhysicsOptions(board_locked=locked)))


def _states(world: World, n: int, seed: int, scale: float = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stance with joint-angle offsets and joint rates (the benchmark's kind of state)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = world.stance_qpos()
        q[world.actuated_qpos] += scale * 0.03 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = scale * 0.1 * rng.standard_normal(world.nu)
        out.append((q, v))
    return out


@pytest.fixture(scope="module")
def policies() -> dict[str, BasePosePolicy]:
    out = {}
    for key in WORLDS:
        world = _world(key)
        extra: dict[str, Any] = (
            {"command": {"action_basis": "board_tilt", "action": [0.01]}} if world.task == "bongo" else {}
        )
        out[key] = BasePosePolicy(world, from_dict(BasePolicyOptions, extra))
    return out


# ---------------------------------------------------------------------- gravity
def _exact_gravity(st: DynamicsState, weights: np.ndarray, unactuated: np.ndarray) -> np.ndarray:
    """Independent reference: all unknowns (τ, λ, q̈_u), the consistent least-squares
    part of the equality rows, the weighted minimum over their SVD null space."""
    nv, nu = st.actuation.shape
    J, M = st.jc, st.mass_matrix
    nc, n_u = J.shape[0], unactuated.size
    C = np.zeros((nv + nc, nu + nc + n_u))
    C[:nv, :nu] = st.actuation
    C[:nv, nu : nu + nc] = J.T
    C[:nv, nu + nc :] = -M[:, unactuated]
    C[nv:, nu + nc :] = J[:, unactuated]
    x0 = np.linalg.lstsq(C, np.concatenate([st.bias, -st.jdot_v]), rcond=None)[0]
    Z = scipy.linalg.null_space(C)[:nu]
    z = np.linalg.lstsq((Z.T * weights) @ Z, -(Z.T @ (weights * x0[:nu])), rcond=None)[0]
    return x0[:nu] + Z @ z  # type: ignore[no-any-return]


@pytest.mark.parametrize("key", ["stand", "bongo_locked", "bongo_free", "seesaw"])
def test_null_space_gravity_matches_an_exact_solution(policies: dict[str, BasePosePolicy], key: str) -> None:
    policy = policies[key]
    grav = policy.gravity
    a = policy.world.actuated_dofs
    support, grav.support = grav.support, None  # the equality-only problem
    try:
        for q, v in _states(policy.world, 4, seed=11):
            st = policy.dynamics.state(q, v)
            tau, _ = grav.solve_lean(policy.dynamics.state(q, v))
            np.testing.assert_allclose(tau, _exact_gravity(st, grav.weights, grav.unactuated), atol=1e-8)
            # at rest the torques hold every actuated joint still (KKT forward dynamics)
            rest = policy.dynamics.state(q, np.zeros(policy.world.nv))
            tau0, _ = grav.solve_lean(policy.dynamics.state(q, np.zeros(policy.world.nv)))
            assert np.max(np.abs(rest.forward(tau0).qacc[a])) < 1e-8
    finally:
        grav.support = support


@pytest.mark.parametrize("key", ["stand", "bongo_locked", "bongo_free"])
def test_gravity_with_cop_rows_matches_the_reference_qp(policies: dict[str, BasePosePolicy], key: str) -> None:
    policy = policies[key]
    grav = policy.gravity
    assert grav.support is not None
    (hx, hy), margin, fmin = grav.support
    rows, bound = cop_wrench_rows(hx - margin, hy - margin, fmin)
    for q, v in _states(policy.world, 6, seed=12):
        st = policy.dynamics.state(q, v)
        ls = policy.dynamics.state(q, v)
        tau, lam = grav.solve_lean(ls)
        ref = grav.solve(st)
        np.testing.assert_allclose(tau, ref.tau, atol=TORQUE_ATOL)
        assert np.all(rows @ (sole_wrench_selector(ls) @ lam) <= bound + 1e-6)
        if _kernels.AVAILABLE:
            tau_p, P, z, _sel = grav.solve_lean_compiled(ls)
            np.testing.assert_allclose(tau_p - P @ z, tau, atol=1e-8)


# ---------------------------------------------------------------------- output QP
def test_wrench_space_qp_matches_the_torque_space_qp_on_every_branch() -> None:
    world = World.load("stand", "ideal")
    policy = BasePosePolicy(world)
    assert policy.qp is not None
    rng = np.random.default_rng(4)
    seen = {"unconstrained": 0, "six": 0, "full": 0}
    full_calls = 0
    orig = policy.qp.solve

    def counting(*args: Any, **kwargs: Any) -> Any:
        nonlocal full_calls
        full_calls += 1
        return orig(*args, **kwargs)

    for q, v in _states(world, 6, seed=13):
        st = policy.dynamics.state(q, v)
        ls = policy.dynamics.state(q, v)
        cons = cop_constraints(st, world.sole_half_size, 0.02, 100.0)
        omega, w0 = wrench_map(ls, sole_wrench_selector(ls), policy._ad)
        rows = WrenchRows(omega, w0, policy._out_rows, policy._out_bound, policy._row_names)
        np.testing.assert_allclose(rows.as_cop_constraints().G, cons.G, atol=1e-9)
        np.testing.assert_allclose(rows.as_cop_constraints().h, cons.h, atol=1e-6)
        tau_g = policy.gravity(st)
        for scale in (0.0, 0.03, 0.1, 1.5):  # of the torque limits
            tau_d = tau_g + scale * world.torque_limits * rng.standard_normal(world.nu)
            before = full_calls
            policy.qp.solve = counting  # type: ignore[method-assign]
            fast, w = policy.qp.solve_wrench(tau_d, rows)
            policy.qp.solve = orig  # type: ignore[method-assign]
            ref = OutputQP(world.torque_limits, hessian=policy.qp._H).solve(tau_d, cons)
            assert fast.status == ref.status
            np.testing.assert_allclose(fast.tau, ref.tau, atol=1e-6 * max(1.0, float(np.max(np.abs(ref.tau)))))
            np.testing.assert_allclose(w, rows.wrench(fast.tau), atol=1e-9)
            if fast.status == "unconstrained":
                seen["unconstrained"] += 1
            elif full_calls > before:
                seen["full"] += 1
            else:
                seen["six"] += 1
                assert fast.n_active == ref.n_active
            assert fast.min_margin == pytest.approx(ref.min_margin, abs=1e-6)
    assert all(n > 0 for n in seen.values()), seen


# ---------------------------------------------------------------------- the whole tick
@pytest.mark.parametrize("key", list(WORLDS))
def test_fast_tick_gives_the_reference_torques(policies: dict[str, BasePosePolicy], key: str) -> None:
    policy = policies[key]
    paths = [False] + ([True] if _kernels.AVAILABLE else [])
    statuses = []
    for q, v in _states(policy.world, 15, seed=21, scale=0.7):
        a = policy.command_at(0.0)
        tau_ref, res_ref, _ = policy.torques(policy.dynamics.state(q, v), a)
        assert res_ref is not None
        margins_ref = (policy._int["cop_margin_pred.left"], policy._int["cop_margin_pred.right"])
        for compiled in paths:
            ls = policy.dynamics.state(q, v)
            tau, res = policy._torques_compiled(ls, a) if compiled else policy._torques_fast(ls, a)
            assert res is not None
            np.testing.assert_allclose(tau, tau_ref, atol=TORQUE_ATOL, err_msg=f"compiled={compiled}")
            assert res.status == res_ref.status
            assert res.correction_norm == pytest.approx(res_ref.correction_norm, abs=TORQUE_ATOL)
            margins = (policy._int["cop_margin_pred.left"], policy._int["cop_margin_pred.right"])
            np.testing.assert_allclose(margins, margins_ref, atol=1e-6)
        statuses.append(res_ref.status)
    assert statuses.count("solved") >= 3, statuses  # the output QP was active on several states


@pytest.mark.parametrize(
    "options",
    [
        {"output_qp": {"metric": "torque"}, "gravity": {"method": "min_norm"}},
        {"gravity": {"method": "none"}, "output_qp": {"enabled": False}},
    ],
)
def test_fast_tick_gives_the_reference_torques_for_other_options(options: dict[str, Any]) -> None:
    world = World.load("stand", "ideal")
    policy = BasePosePolicy(world, from_dict(BasePolicyOptions, options))
    a = policy.command_at(0.0)
    for q, v in _states(world, 6, seed=22, scale=0.7):
        tau_ref, _, _ = policy.torques(policy.dynamics.state(q, v), a)
        tau, _ = policy._torques_fast(policy.dynamics.state(q, v), a)
        np.testing.assert_allclose(tau, tau_ref, atol=TORQUE_ATOL)
        if policy.path == "compiled":
            tau_c, _ = policy._torques_compiled(policy.dynamics.state(q, v), a)
            np.testing.assert_allclose(tau_c, tau_ref, atol=TORQUE_ATOL)


def test_compute_uses_the_fast_path_and_exposes_its_state() -> None:
    world = World.load("stand", "ideal")
    fast = BasePosePolicy(world)
    ref = BasePosePolicy(world)
    ref._select_path("reference")
    q, v = _states(world, 1, seed=3)[0]
    s = EstimatedState(0.002, q, v, None)
    np.testing.assert_allclose(fast.compute(s), ref.compute(s), atol=TORQUE_ATOL)
    assert fast.last_state is not None and fast.last_state.time == 0.002 and fast.last_state.is_current()
    for key, value in ref.internals().items():
        assert fast.internals()[key] == pytest.approx(value, abs=1e-3), key
    assert fast.path == ("compiled" if _kernels.AVAILABLE else "numpy") and ref.path == "reference"
    if not _kernels.AVAILABLE:
        with pytest.raises(InvalidValue, match="needs numba"):
            fast._select_path("compiled")
    with pytest.raises(InvalidValue, match="valid: compiled, numpy, reference"):
        fast._select_path("fast")


def test_tick_on_shared_kinematics_gives_the_same_torques() -> None:
    world = _world("bongo_free")
    opts = from_dict(BasePolicyOptions, {"command": {"action_basis": "board_tilt", "action": [0.02]}})
    a, b = BasePosePolicy(world, opts), BasePosePolicy(world, opts)
    kin = StateKinematics(world)
    for seed, (q, v) in enumerate(_states(world, 3, seed=8)):
        tau_a = a.compute(EstimatedState(0.01 * seed, q.copy(), v.copy(), None))
        tau_b = b.compute(EstimatedState(0.01 * seed, q.copy(), v.copy(), None, kinematics=kin.compute(q, v)))
        np.testing.assert_array_equal(tau_b, tau_a)
        ls = b.last_state
        assert isinstance(ls, DynamicsState) and ls.data is kin.data


def test_reference_joints_view() -> None:
    policy = BasePosePolicy(
        _world("bongo_free"), from_dict(BasePolicyOptions, {"command": {"action_basis": "board_tilt"}})
    )
    np.testing.assert_array_equal(policy._q_ref_aq, policy.q_ref[policy._aq])
    assert isinstance(policy._aq, slice) and np.shares_memory(policy._q_ref_aq, policy.q_ref)


def test_non_finite_torques_fall_back() -> None:
    world = _world("bongo_free")
    policy = BasePosePolicy(world, from_dict(BasePolicyOptions, {"command": {"action_basis": "board_tilt"}}))
    q, v = _states(world, 1, seed=2)[0]
    good = policy.compute(EstimatedState(0.0, q, v, None))
    assert np.all(np.isfinite(good))
    n = policy.internal("fallbacks")
    policy._torques_compiled = lambda ls, a: (np.full(world.nu, np.nan), None)  # type: ignore[method-assign]
    policy._torques_fast = policy._torques_compiled  # type: ignore[method-assign]
    held = policy.compute(EstimatedState(0.001, q, v, None))
    np.testing.assert_array_equal(held, good)
    assert held is not good and policy.internal("fallbacks") == n + 1


# ---------------------------------------------------------------------- options
def test_base_options_hold_the_gains_as_one_group() -> None:
    gain_fields = {f.name for f in dataclasses.fields(GainOptions)}
    base_fields = {f.name for f in dataclasses.fields(BasePolicyOptions)}
    assert not gain_fields & base_fields  # no gain field repeated at the top
    opts = from_dict(
        BasePolicyOptions, {"gains": {"Kp": 20.0, "Ks": 0.5, "design": "lqr"}, "gravity": {"method": "min_norm"}}
    )
    assert opts.gains == GainOptions(Kp=20.0, Ks=0.5, design="lqr")
    assert opts.replace(gains=opts.gains.replace(Kp=5.0)).gains.Kp == 5.0
    with pytest.raises(InvalidOption, match=r"option gains\.Ks: -1\.0 is out of range") as err:
        from_dict(BasePolicyOptions, {"gains": {"Ks": -1.0}})
    assert err.value.key == "gains.Ks"
