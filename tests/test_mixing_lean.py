"""The mixing controller's fast per-tick path against its reference: the lean tick
state (``MixingDynamics``) against the full ``DynamicsState``; the compiled KKT
kernel against the NumPy solve; and whole controllers, ``fast=True`` (lean state,
compiled kernel) against ``fast=False`` with the NumPy solve (the previous path),
tick by tick on seeded states, stand and seesaw, adaptations on."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from _mixing_cases import mixing_options
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.mixing import MixingController, _kernels, fast, solve_qr
from ipcontrol.policies.mixing.controller import _use_reference_dynamics
from ipcontrol.policies.mixing.lean_tick import MixingDynamics
from ipcontrol.world import World

TAU_RTOL = {"qr": 1e-7, "qp": 5e-6}
"""Torques of the two paths, relative to the largest torque.  The states agree to
rounding (J̇c·v to 2e-16, the rest bit-identical), the solves are the same operations
in another order; the reduced KKT system's condition number (≈ 1e9-1e10) turns that
into ≈ 1e-8 (QR, measured worst 1.2e-8; as the KKT path against the Householder QR,
``tests/test_mixing_solve.py``) and, through DAQP's tolerances, ≈ 1e-6 (QP, measured
worst 7e-7)."""
KERNEL_RTOL = 1e-8
"""Compiled kernel against the NumPy solve, per block of x (measured worst 1.1e-9)."""


@pytest.fixture(scope="module")
def worlds() -> dict[str, World]:
    return {t: World.load(t, "ideal") for t in ("stand", "seesaw")}


def _states(world: World, n: int, seed: int, board: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded states near the stance; on the seesaw the plank on its stop and free in
    turn (``board`` None) or at ``board``."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        b = board if board is not None else ((-0.1745, -0.12)[i % 2] if world.task == "seesaw" else 0.0)
        q = world.stance_qpos_at(b) if b else world.stance_qpos()
        q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.1 * rng.standard_normal(world.nu)
        if world.task == "seesaw" and b > -0.17:
            v[int(world.model.jnt_dofadr[world.model.joint("board_tilt").id])] = 0.3
        out.append((q, v))
    return out


@contextmanager
def _numpy_solve() -> Iterator[None]:
    saved = fast.USE_COMPILED
    fast.USE_COMPILED = False
    try:
        yield
    finally:
        fast.USE_COMPILED = saved


@pytest.mark.parametrize("task", ["stand", "seesaw"])
@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_tick_state_matches_the_dynamics_state(task: str, plant: str) -> None:
    world = World.load(task, plant)
    full = DynamicsModel(world)
    lean = MixingDynamics(DynamicsModel(world))
    for q, v in _states(world, 3, seed=4):
        a, b = full.state(q, v, 1.0), lean.state(q, v, 1.0)
        for name in ("qpos", "qvel", "mass_matrix", "bias", "passive", "jc", "com", "com_vel", "actuation", "gravity"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.humanoid_mass == b.humanoid_mass
        for side in ("left", "right"):
            assert np.array_equal(a.sole_pos[side], b.sole_pos[side])
            assert np.array_equal(a.sole_mat[side], b.sole_mat[side])
        assert np.max(np.abs(a.jdot_v - b.jdot_v)) <= 1e-14 * max(1.0, float(np.max(np.abs(a.jdot_v))))
        assert np.max(np.abs(a.support_corners - b.support_corners)) <= 1e-15
        for x, y in zip(a.support_plane, b.support_plane, strict=True):
            assert np.max(np.abs(x - y)) <= 1e-15
        rng = np.random.default_rng(1)
        lam = 20.0 * rng.standard_normal(a.nc)
        lam[[2, 8]] += 400.0  # both soles loaded
        assert np.allclose(a.center_of_pressure(lam), b.center_of_pressure(lam), rtol=0, atol=1e-12)
        lam[[2, 8]] = -1.0  # unloaded: NaN on both
        assert np.all(np.isnan(a.center_of_pressure(lam))) and np.all(np.isnan(b.center_of_pressure(lam)))


@pytest.mark.parametrize(("task", "board"), [("stand", 0.0), ("seesaw", -0.1745), ("seesaw", -0.12)])
@pytest.mark.parametrize("posture_mode", ["acceleration", "torque"])
def test_compiled_kernel_equals_the_numpy_solve(
    worlds: dict[str, World], task: str, board: float, posture_mode: str
) -> None:
    world = worlds[task]
    ctrl = MixingController(world, mixing_options({"posture.mode": posture_mode}))
    for i, (q, v) in enumerate(_states(world, 4, seed=2, board=board)):
        est = EstimatedState(1.0, q, v, None)
        if i == 0:
            ctrl._switch(est, ctrl.dynamics.state(q, v), board)
        dyn = ctrl.dynamics.state(q, v, 1.0)
        com = dyn.com[:2] + np.array([0.01 * (i + 1), -0.004])
        problem = ctrl.build_problem(dyn, est, com, dyn.com_vel[:2], board)
        compiled = solve_qr(problem)
        with _numpy_solve():
            ref = solve_qr(problem)
        scale = float(np.max(np.abs(ref.x)))
        assert np.max(np.abs(compiled.x - ref.x)) <= KERNEL_RTOL * scale
        direct = float(np.max(np.abs(problem.dynamics_residual(compiled.x))))
        assert abs(compiled.dynamics_residual - direct) <= 1e-9 * max(direct, 1e-12)
        assert list(compiled.action_errors) == [p.name for p in problem.policies]
        for name, err in problem.action_errors(compiled.x).items():
            assert np.array_equal(compiled.action_errors[name], err)


def _run_pair(world: World, options: dict, n: int = 8, perturb: float = 0.0) -> float:
    """Largest torque difference of the fast and the reference controller over ``n``
    ticks on seeded states (adaptation states set away from zero in both), relative
    to the largest torque."""
    fast_ctrl = MixingController(world, mixing_options(options))
    ref_ctrl = _use_reference_dynamics(MixingController(world, mixing_options(options)))
    assert fast_ctrl.lean is not None and ref_ctrl.lean is None
    if perturb:
        fast_ctrl.posture.kp = fast_ctrl.posture.kp * (1.0 + perturb)
    rng = np.random.default_rng(7)
    rhs, integral = rng.standard_normal(world.nv), rng.standard_normal(fast_ctrl.layout.nc)
    for c in (fast_ctrl, ref_ctrl):
        c.rhs._sum, c.rhs._n = rhs.copy(), 5
        c.integrator.integral = integral.copy()
    worst, scale = 0.0, 0.0
    for k, (q, v) in enumerate(_states(world, n, seed=3)):
        est = EstimatedState(0.3 + 0.001 * k, q, v, None)
        tau_fast = fast_ctrl.compute(est)
        with _numpy_solve():
            tau_ref = ref_ctrl.compute(est)
        assert fast_ctrl._fallbacks == ref_ctrl._fallbacks == 0
        worst = max(worst, float(np.max(np.abs(tau_fast - tau_ref))))
        scale = max(scale, float(np.max(np.abs(tau_ref))))
    return worst / scale


@pytest.mark.parametrize("task", ["stand", "seesaw"])
@pytest.mark.parametrize("mode", ["qr", "qp"])
def test_fast_and_reference_controllers_give_the_same_torques(worlds: dict[str, World], task: str, mode: str) -> None:
    options: dict = {"solve.mode": mode}
    if task == "seesaw":
        options |= {
            "seesaw.plank.mode": "cop",
            "seesaw.transit.kp": 64.0,
            "seesaw.transit.kd": 16.0,
            "adaptation.inertia_offset": 0.0,
        }
    assert _run_pair(worlds[task], options) <= TAU_RTOL[mode]


def test_torque_comparison_can_fail(worlds: dict[str, World]) -> None:
    """A posture gain 1e-4 off in one controller shows far above the tolerance."""
    assert _run_pair(worlds["stand"], {}, n=3, perturb=1e-4) > 10 * TAU_RTOL["qr"]


def test_kernel_is_compiled_when_numba_is_installed() -> None:
    pytest.importorskip("numba")
    assert _kernels.AVAILABLE and fast.USE_COMPILED
