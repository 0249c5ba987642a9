"""The QP mode's fast path (``QPSolver(method="equality_first")``, the default) against
DAQP on every tick (``method="daqp"``, cold-started), over seeded states on ``stand``
and ``seesaw`` with the adaptations on: the inactive branch (desired CoM at the
current one: the equality-constrained optimum violates nothing and is returned), the
active branch (desired CoM 0.5 m away, or the torque limits tightened: CoP, friction
and torque-limit rows bind, DAQP runs), DAQP warm-started from the previous active
set against a cold start, the precomputed inequality rows against
:func:`foot_inequalities`, the compiled mirrored posture rows against the NumPy ones."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from _mixing_cases import mixing_options, seeded_problems
from ipcontrol.errors import InvalidChoice
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.options import InvalidOption
from ipcontrol.policies.mixing import MixingController, MixingOptions, MixingProblem, QPSolver
from ipcontrol.policies.mixing.fast import solve_equality_constrained
from ipcontrol.policies.mixing.problem import FootInequalities, foot_inequalities
from ipcontrol.world import World

SEEDS = (0, 1, 2, 3)
CASES = [("stand", 0.0), ("seesaw", -0.1745), ("seesaw", 0.0)]  # seesaw: plank on its stop, and free
RTOL = 1e-6
"""Agreement with DAQP, relative to each block's largest entry (DAQP's own primal
tolerance is 1e-8; the reduced Hessian's condition number is ≈ 1e9-1e10)."""


def _problems(task: str, board: float, com_shift: float, options: MixingOptions | None = None) -> list[MixingProblem]:
    return seeded_problems(task, board, options or mixing_options({"solve.mode": "qp"}), com_shift, SEEDS)


def _assert_close(x: np.ndarray, ref: np.ndarray, problem: MixingProblem) -> None:
    L = problem.layout
    for name, sl in (("qacc", L.qacc), ("lam", L.lam), ("tau", L.tau)):
        scale = float(np.max(np.abs(ref[sl])))
        err = float(np.max(np.abs(x[sl] - ref[sl])))
        assert err <= RTOL * scale, f"{name}: max error {err:.3g} > {RTOL} x {scale:.3g}"


def _assert_feasible(x: np.ndarray, problem: MixingProblem) -> None:
    G, h = problem.inequality
    assert np.all(G @ x <= h + 1e-6)
    assert np.max(np.abs(problem.dynamics_residual(x))) < 1e-6


@pytest.mark.parametrize(("task", "board"), CASES)
def test_equality_first_returns_the_daqp_optimum_when_nothing_binds(task: str, board: float) -> None:
    """Desired CoM at the current one: on seeds 0-2 no inequality binds at DAQP's
    optimum and the equality optimum is returned as is; on seed 3 one torque limit
    binds (the equality optimum exceeds it by ≈ 5 N·m) and DAQP runs."""
    ref = QPSolver(method="daqp", warm_start=False)
    paths = []
    for problem in _problems(task, board, 0.0):
        fast = QPSolver()  # fresh: no memory of a binding previous problem (see the sticky test)
        sol = fast.solve(problem)
        r = ref.solve(problem)
        assert ref.last_path == "daqp"
        G, h = problem.inequality
        interior = float(np.max(G @ r.x - h)) < -1e-6
        assert fast.last_path == ("equality" if interior else "daqp")
        assert (sol.iterations == 0) == interior
        paths.append(fast.last_path)
        _assert_close(sol.x, r.x, problem)
        _assert_feasible(sol.x, problem)
    assert paths.count("equality") >= 3


def _tight(problem: MixingProblem, scale: float) -> MixingProblem:
    """The problem with its torque limits (the rows after the 18 foot rows) scaled."""
    G, h = problem.inequality
    h = h.copy()
    h[18:] *= scale
    return dataclasses.replace(problem, inequality=(G, h))


@pytest.mark.parametrize(("task", "board"), CASES)
@pytest.mark.parametrize("variant", ["com", "torque"])
def test_equality_first_falls_back_to_daqp_when_constraints_bind(task: str, board: float, variant: str) -> None:
    """Active branch.  ``com``: desired CoM 0.5 m away (on stand the CoP, friction
    and torque-limit rows bind; on the seesaw the balance target is clipped and
    little binds); ``torque``: the same problems with the torque limits at 30 %.
    Wherever the equality optimum violates a row the fallback must reach the DAQP
    optimum (both solvers cold; the warm start has its own test)."""
    ref = QPSolver(method="daqp", warm_start=False)
    binding = {"foot": 0, "torque": 0}
    fallbacks = 0
    for problem in _problems(task, board, 0.5):
        if variant == "torque":
            problem = _tight(problem, 0.3)
        eq = solve_equality_constrained(problem)
        assert eq is not None
        G, h = problem.inequality
        infeasible = float(np.max(G @ eq[0] - h)) > 1e-8
        fast = QPSolver()
        sol = fast.solve(problem)
        assert fast.last_path == ("daqp" if infeasible else "equality")
        fallbacks += infeasible
        r = ref.solve(problem)
        _assert_close(sol.x, r.x, problem)
        _assert_feasible(sol.x, problem)
        active = G @ r.x > h - 1e-7
        binding["foot"] += int(np.sum(active[:18]))
        binding["torque"] += int(np.sum(active[18:]))
    if task == "stand" or variant == "torque":
        assert fallbacks == len(SEEDS)
        assert binding["torque"] > 0
    if task == "stand":
        assert binding["foot"] > 0


def test_sticky_goes_to_daqp_while_binding_and_back() -> None:
    """After a binding DAQP solve the next problem goes to DAQP directly; once DAQP's
    optimum is interior the equality path is tried again; same optimum throughout."""
    bind = _problems("stand", 0.0, 0.5)
    free = _problems("stand", 0.0, 0.0)[:3]  # seeds 0-2: interior
    seq = [bind[0], free[0], free[1], bind[1], bind[2], free[2]]
    expected = ["daqp", "daqp", "equality", "daqp", "daqp", "daqp"]
    fast, ref = QPSolver(), QPSolver(method="daqp", warm_start=False)
    for problem, path in zip(seq, expected, strict=True):
        _assert_close(fast.solve(problem).x, ref.solve(problem).x, problem)
        assert fast.last_path == path
    plain = QPSolver(sticky=False)
    paths = [plain.solve(p) and plain.last_path for p in seq]
    assert paths == ["daqp", "equality", "equality", "daqp", "daqp", "equality"]


def test_warm_start_reaches_the_cold_optimum_along_a_sequence() -> None:
    """Alternating binding and non-binding problems: the remembered active set is
    wrong half the time, the solution must not depend on it."""
    warm = QPSolver(method="daqp", warm_start=True)
    cold = QPSolver(method="daqp", warm_start=False)
    seq = [p for pair in zip(_problems("stand", 0.0, 0.5), _problems("stand", 0.0, 0.05), strict=True) for p in pair]
    for problem in seq + seq[::-1]:
        _assert_close(warm.solve(problem).x, cold.solve(problem).x, problem)


@pytest.mark.parametrize(("task", "board"), [("stand", 0.0), ("seesaw", 0.0)])
def test_equality_solve_equals_daqp_without_inequalities(task: str, board: float) -> None:
    """The equality-constrained kernel against DAQP given the same problem with no
    inequality rows (an independent solver of the same equality-constrained QP)."""
    for problem in _problems(task, board, 0.5):
        n = problem.layout.n
        bare = MixingProblem(
            problem.layout,
            problem.equality,
            problem.equality_names,
            problem.policies,
            (np.zeros((0, n)), np.zeros(0)),
            problem.regularization,
            torque_rows=problem.torque_rows,
        )
        out = solve_equality_constrained(bare)
        assert out is not None
        ref = QPSolver(method="daqp", warm_start=False).solve(bare)
        _assert_close(out[0], ref.x, bare)
        assert np.max(np.abs(bare.dynamics_residual(out[0]))) < 1e-6
        if out[1] is not None:
            assert out[1] == pytest.approx(float(np.max(np.abs(bare.dynamics_residual(out[0])))), abs=1e-9)


def test_torque_mode_posture_goes_to_daqp() -> None:
    opts = mixing_options({"solve.mode": "qp", "posture.mode": "torque"})
    ref = QPSolver(method="daqp", warm_start=False)
    for problem in _problems("stand", 0.0, 0.0, opts)[:2]:
        fast = QPSolver()
        assert solve_equality_constrained(problem) is None
        sol = fast.solve(problem)
        assert fast.last_path == "daqp"
        _assert_close(sol.x, ref.solve(problem).x, problem)


@pytest.mark.parametrize("task", ["stand", "seesaw"])
def test_precomputed_inequalities_equal_foot_inequalities(task: str) -> None:
    world = World.load(task, "ideal")
    ctrl = MixingController(world, mixing_options({"solve.mode": "qp"}))
    rows = FootInequalities(ctrl.layout, ctrl.foot_cols, world.sole_half_size, torque_limits=world.torque_limits)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = world.stance_qpos()
        q[world.actuated_qpos] += 0.1 * rng.standard_normal(world.nu)
        sole = dict(ctrl.dynamics.state(q, np.zeros(world.nv)).sole_mat)
        G, h = rows(sole)
        Gr, hr = foot_inequalities(
            ctrl.layout, ctrl.foot_cols, sole, world.sole_half_size, torque_limits=world.torque_limits
        )
        assert np.allclose(G, Gr, rtol=0, atol=1e-15)
        assert np.array_equal(h, hr)
        assert not h.flags.writeable
        G2, _ = rows(sole)
        assert G2 is not G  # a fresh G per problem (problems stay inspectable)


def test_unknown_qp_method_names_the_choices() -> None:
    with pytest.raises(InvalidChoice, match="equality_first, daqp"):
        QPSolver(method="goldfarb")
    with pytest.raises(
        InvalidOption, match=r"option solve\.qp_method: 'goldfarb' is not valid; valid: equality_first, daqp"
    ):
        mixing_options({"solve.mode": "qp", "solve.qp_method": "goldfarb"})


def _posture_rows(compiled: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple[np.ndarray, np.ndarray, float]]:
    from ipcontrol.policies.mixing import posture

    monkeypatch.setattr(posture, "USE_COMPILED_POSTURE", compiled)
    world = World.load("seesaw", "ideal")
    ctrl = MixingController(world, MixingOptions())
    board0 = -0.1745
    out = []
    rng = np.random.default_rng(7)
    for k, (board, com_dx) in enumerate([(board0, 0.0), (board0, 0.03), (-0.1, 0.1), (0.0, 0.2), (0.12, -0.05)]):
        q = world.stance_qpos_at(board)
        q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.1 * rng.standard_normal(world.nu)
        v[ctrl.board_dof] = 0.3 * rng.standard_normal()
        est = EstimatedState(1.0 + 0.01 * k, q, v, None)
        dyn = ctrl.dynamics.state(q, v, est.time)
        if k == 0:
            ctrl._switch(est, dyn, board0)
            assert ctrl.posture.shift_pose is not None and ctrl.posture._mirrored()
        com = dyn.com[:2] + np.array([com_dx, 0.0])
        p = ctrl.build_problem(dyn, est, com, dyn.com_vel[:2], board)
        rows = next(r for r in p.policies if r.name == "posture")
        out.append((rows.jacobian, rows.desired, ctrl.posture.last_alpha))
    return out


def test_compiled_mirrored_posture_rows_equal_the_numpy_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """Seesaw, mirrored reference with the CoM-shift pose, plank angles from the
    start to past level (α from 0 to 1) and nonzero plank rates: bit for bit."""
    fast = _posture_rows(True, monkeypatch)
    ref = _posture_rows(False, monkeypatch)
    alphas = [a for _, _, a in ref]
    assert min(alphas) == 0.0 and 0.0 < alphas[2] < 1.0
    for (J, u, a), (Jr, ur, ar) in zip(fast, ref, strict=True):
        assert a == ar
        assert np.array_equal(J, Jr)
        assert np.array_equal(u, ur)


def test_max_violation_and_foot_rows_kernels_equal_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    from ipcontrol.policies.mixing import _kernels, solve

    compiled = _kernels.AVAILABLE

    problem = _problems("stand", 0.0, 0.5)[0]
    G, h = problem.inequality
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = rng.standard_normal(problem.layout.n) * 50
        assert solve._max_violation(G, x, h) == pytest.approx(float(np.max(G @ x - h)), rel=1e-12, abs=1e-9)
    x[5] = np.nan
    assert np.isnan(solve._max_violation(G, x, h))
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    assert np.isnan(solve._max_violation(G, x, h))
    # the NumPy build of the foot rows equals the compiled one
    world = World.load("stand", "ideal")
    ctrl = MixingController(world, mixing_options({"solve.mode": "qp"}))
    sole = dict(ctrl.dynamics.state(world.stance_qpos(), np.zeros(world.nv)).sole_mat)
    Gn, _ = ctrl._foot_inequalities(sole)
    if compiled:
        monkeypatch.setattr(_kernels, "AVAILABLE", True)
        Gc, _ = ctrl._foot_inequalities(sole)
        assert np.allclose(Gn, Gc, rtol=0, atol=1e-15)
