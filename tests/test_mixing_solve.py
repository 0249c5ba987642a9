"""The mixing solve's fast paths against their references, over seeded states on
``stand`` and ``seesaw``: the regularized-KKT least squares against the thesis's
stacked Householder QR and an SVD least-squares solve; the τ-eliminated QP against
the QP over the full x; the vectorized rows against plain reference constructions."""

from __future__ import annotations

import numpy as np
import pytest

from _daqp_spy import spy_daqp_senses
from _mixing_cases import mixing_options, seeded_problems
from ipcontrol.errors import InvalidChoice
from ipcontrol.policies.mixing import MixingOptions, MixingProblem, QPSolver, solve_qr
from ipcontrol.policies.mixing.fast import solve_kkt, torque_rows
from ipcontrol.policies.mixing.problem import Layout, dynamics_rows, foot_inequalities
from ipcontrol.world import World

KKT_RTOL = 1e-7
"""Agreement of the KKT path with the references, relative to each block's largest
entry (measured worst 2.4e-8; the reduced normal matrix's condition number is
≈ (w_max |J| / ρ)² ≈ 1e9-1e10)."""

SEEDS = (0, 1, 2, 3)
CASES = [("stand", 0.0), ("seesaw", -0.1745), ("seesaw", 0.0)]  # seesaw: plank on its stop, and free


def _problems(task: str, board: float, options: MixingOptions, com_shift: float = 0.01) -> list[MixingProblem]:
    return seeded_problems(task, board, options, com_shift, SEEDS)


def _svd_reference(problem: MixingProblem, wd: float = 1e4) -> np.ndarray:
    A, b = problem.equality
    rows, rhs = [wd * A], [wd * b]
    for p in problem.policies:
        rows.append(p.weight * p.jacobian)
        rhs.append(p.weight * p.desired)
    rows.append(problem.regularization * np.eye(problem.layout.n))
    rhs.append(np.zeros(problem.layout.n))
    return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]


def _assert_blocks_close(x: np.ndarray, ref: np.ndarray, layout: Layout, rtol: float) -> None:
    for name, sl in (("qacc", layout.qacc), ("lam", layout.lam), ("tau", layout.tau)):
        scale = float(np.max(np.abs(ref[sl])))
        err = float(np.max(np.abs(x[sl] - ref[sl])))
        assert err <= rtol * scale, f"{name}: max error {err:.3g} > {rtol} x {scale:.3g}"


@pytest.mark.parametrize(("task", "board"), CASES)
@pytest.mark.parametrize("posture_mode", ["acceleration", "torque"])
def test_kkt_path_equals_the_householder_qr_and_svd(task: str, board: float, posture_mode: str) -> None:
    for problem in _problems(task, board, mixing_options({"posture.mode": posture_mode})):
        fast = solve_qr(problem)  # the default: the KKT path
        ref = solve_qr(problem, method="householder")  # the thesis's stacked QR over 87/88 unknowns
        svd = _svd_reference(problem)
        _assert_blocks_close(fast.x, ref.x, problem.layout, KKT_RTOL)
        _assert_blocks_close(fast.x, svd, problem.layout, KKT_RTOL)
        _assert_blocks_close(ref.x, svd, problem.layout, 1e-8)  # the reference itself
        # the weighted rows' residual is O(policy / w_d²) in both (≈ 1e-7 N here): rounding-level
        assert fast.dynamics_residual <= 10.0 * ref.dynamics_residual + 1e-6
        for name, err in fast.action_errors.items():
            assert np.allclose(
                err, ref.action_errors[name], atol=1e-6 * max(1.0, np.max(np.abs(ref.action_errors[name])))
            )


def test_kkt_path_keeps_the_finite_dynamics_weight(stand: World) -> None:
    """The KKT path is the weighted optimum, not the equality-constrained limit: with a
    low dynamics weight it follows the householder QR at that weight, and both move away
    from the default weight's solution by far more than the tolerance."""
    problem = _problems("stand", 0.0, MixingOptions())[0]
    lo_fast = solve_qr(problem, dynamics_weight=30.0)
    lo_ref = solve_qr(problem, dynamics_weight=30.0, method="householder")
    hi_ref = solve_qr(problem, method="householder")
    _assert_blocks_close(lo_fast.x, lo_ref.x, problem.layout, KKT_RTOL)
    assert np.max(np.abs(lo_ref.tau - hi_ref.tau)) > 1e3 * KKT_RTOL * np.max(np.abs(hi_ref.tau))


@pytest.fixture(scope="module")
def stand() -> World:
    return World.load("stand", "ideal")


def test_kkt_falls_back_when_torques_are_not_a_selection() -> None:
    problem = _problems("stand", 0.0, MixingOptions())[0]
    A, b = problem.equality
    A2 = A.copy()
    L = problem.layout
    A2[:, L.tau] *= 2.0  # S = 2 x selection: the τ rows are no longer "- τ_j"
    bent = MixingProblem(L, (A2, b), problem.equality_names, problem.policies, problem.inequality)
    assert torque_rows(bent) is None and solve_kkt(bent) is None
    fast = solve_qr(bent)
    ref = solve_qr(bent, method="householder")
    assert np.array_equal(fast.x, ref.x)
    assert torque_rows(problem) is not None  # the cache is re-derived for the original structure


def test_unknown_qr_method_names_the_choices() -> None:
    problem = _problems("stand", 0.0, MixingOptions())[0]
    with pytest.raises(InvalidChoice, match=r"^unknown QR solve method 'cholesky'; valid choices: .*householder"):
        solve_qr(problem, method="cholesky")


@pytest.mark.parametrize(("task", "board"), CASES)
@pytest.mark.parametrize("com_shift", [0.0, 0.5])
def test_qp_with_torques_eliminated_equals_the_full_qp(task: str, board: float, com_shift: float) -> None:
    """com_shift 0.5 m puts the desired CoM far outside the feet: CoP and friction
    constraints bind (checked), so the eliminated torque-limit rows are exercised."""
    binding = 0
    for problem in _problems(task, board, mixing_options({"solve.mode": "qp"}), com_shift):
        fast = QPSolver().solve(problem)
        ref = QPSolver(eliminate_torques=False).solve(problem)
        _assert_blocks_close(fast.x, ref.x, problem.layout, 1e-6)
        G, h = problem.inequality
        assert np.all(G @ fast.x <= h + 1e-6)
        assert np.max(np.abs(problem.dynamics_residual(fast.x))) < 1e-6
        binding += int(np.sum(G @ ref.x > h - 1e-7))
    if com_shift and task == "stand":
        assert binding > 0


def _foot_inequalities_reference(layout, foot_cols, sole_mat, half_size, torque_limits, fmin=10.0, margin=0.01, mu=0.8):
    """Row by row, from the constraint definitions in the sole frame."""
    hx, hy = half_size
    rows, rhs = [], []
    for side, cols in foot_cols.items():
        R = sole_mat[side]
        c = layout.nv + cols.start
        for coef_f, coef_m, r in (
            ((0, 0, -1), (0, 0, 0), -fmin),  # -f_z <= -f_min
            ((0, 0, -(hy - margin)), (1, 0, 0), 0.0),  # m_x <= (hy - margin) f_z
            ((0, 0, -(hx - margin)), (0, 1, 0), 0.0),
            ((1, 0, -mu), (0, 0, 0), 0.0),  # f_x <= μ f_z
            ((0, 1, -mu), (0, 0, 0), 0.0),
            ((0, 0, -(hy - margin)), (-1, 0, 0), 0.0),  # -m_x <= ...
            ((0, 0, -(hx - margin)), (0, -1, 0), 0.0),
            ((-1, 0, -mu), (0, 0, 0), 0.0),
            ((0, -1, -mu), (0, 0, 0), 0.0),
        ):
            row = np.zeros(layout.n)
            # a sole-frame component k of a world vector w is R[:, k] @ w
            row[c : c + 3] = R @ np.array(coef_f, dtype=float)
            row[c + 3 : c + 6] = R @ np.array(coef_m, dtype=float)
            rows.append(row)
            rhs.append(r)
    for s in (1.0, -1.0):
        for j in range(layout.nu):
            row = np.zeros(layout.n)
            row[layout.tau.start + j] = s
            rows.append(row)
            rhs.append(torque_limits[j])
    return np.array(rows), np.array(rhs)


def test_foot_inequalities_match_the_row_by_row_definition() -> None:
    rng = np.random.default_rng(3)
    L = Layout(41, 13, 34)
    cols = {"left": slice(0, 6), "right": slice(6, 12)}
    for _ in range(3):
        sole = {s: np.linalg.qr(rng.standard_normal((3, 3)))[0] for s in cols}
        limits = rng.uniform(10.0, 200.0, L.nu)
        G, h = foot_inequalities(L, cols, sole, (0.11, 0.05), torque_limits=limits)
        Gr, hr = _foot_inequalities_reference(L, cols, sole, (0.11, 0.05), limits)
        assert np.allclose(G, Gr, atol=1e-14) and np.allclose(h, hr)
        G0, _ = foot_inequalities(L, cols, sole, (0.11, 0.05))
        assert G0.shape == (18, L.n) and np.array_equal(G0, G[:18])


def test_dynamics_rows_match_the_block_definition() -> None:
    rng = np.random.default_rng(4)
    L = Layout(10, 4, 6)
    M, jc = rng.standard_normal((10, 10)), rng.standard_normal((4, 10))
    S = np.zeros((10, 6))
    S[4:, :] = np.eye(6)
    c, fp, jd = rng.standard_normal(10), rng.standard_normal(10), rng.standard_normal(4)
    A, b = dynamics_rows(L, M, c, fp, S, jc, jd)
    assert np.array_equal(A, np.block([[M, -jc.T, -S], [jc, np.zeros((4, 4)), np.zeros((4, 6))]]))
    assert np.array_equal(b, np.concatenate([fp - c, -jd]))


def test_closed_loop_with_the_kkt_path_follows_the_householder_qr(monkeypatch: pytest.MonkeyPatch) -> None:
    """The controller's tick uses ``solve_qr``'s default (the KKT path); a trial with the
    thesis's QR swapped in gives the same torques (same seed, same sensor noise) over
    the first 100 ms of mixing.  (Later the trials drift apart: this closed loop
    amplifies rounding-level differences -- the Householder QR with and without τ
    substituted, 1e-10 apart per tick, also reach 0.5 N·m apart by 0.45 s.)"""
    import ipcontrol.policies.mixing.controller as mod
    from ipcontrol.experiments import run_trial
    from ipcontrol.sim import TrialConfig

    config = TrialConfig(task="stand", controller="mixing", duration_s=0.35)
    fast = run_trial(config)
    monkeypatch.setattr(mod, "solve_qr", lambda p, w=1e4: solve_qr(p, w, method="householder"))
    ref = run_trial(config)
    names = [f"tau.{j}" for j in World.load("stand", "ideal").actuated_joints]
    t = np.asarray(ref.trace["time"])
    window = (t >= 0.2) & (t <= 0.3)  # the mixer takes over at settle_s = 0.2 s
    tau_fast = np.column_stack([fast.trace[n] for n in names])[window]
    tau_ref = np.column_stack([ref.trace[n] for n in names])[window]
    assert len(tau_ref) > 90
    assert np.max(np.abs(tau_fast - tau_ref)) <= 1e-6 * np.max(np.abs(tau_ref))
    assert np.asarray(fast.trace["ctrl.fallbacks"])[-1] == 0


@pytest.mark.parametrize("posture_mode", ["acceleration", "torque"])
def test_householder_with_torques_substituted_equals_the_svd_reference(posture_mode: str) -> None:
    """``solve_qr(eliminate_torques=True)``: the actuated dynamics rows exact, the QR over
    [q̈, λ]; the optimum of the weighted problem to KKT_RTOL (the substituted rows' weight
    is infinite instead of 1e4: measured 1e-10 and, with ``posture.mode=torque``, where a
    sub-policy acts on τ through the substitution, 9e-9 relative); its dynamics residual
    (the unactuated rows' O(policy / w_d²), 1e-7 and 2e-6-6e-6) within 1e-3 of the
    stacked QR's (measured equal to 1e-7 relative).  Every QR path reports 0 iterations."""
    for problem in seeded_problems("stand", 0.0, mixing_options({"posture.mode": posture_mode}), 0.01, (0, 1)):
        sub = solve_qr(problem, eliminate_torques=True)
        full = solve_qr(problem, method="householder")
        _assert_blocks_close(sub.x, _svd_reference(problem), problem.layout, KKT_RTOL)
        assert sub.dynamics_residual == pytest.approx(full.dynamics_residual, rel=1e-3)
        for out in (sub, solve_qr(problem), full):
            assert out.mode == "qr" and out.iterations == 0 and type(out.iterations) is int


def test_qp_paths_equality_first_daqp_and_sticky() -> None:
    """The default QP solver returns the equality-constrained optimum when no inequality
    binds (``last_path`` "equality", 0 iterations) and DAQP's when one does (iterations
    > 0); after a binding solve it stays on DAQP (sticky) until DAQP's optimum is
    interior.  ``method="daqp"`` runs DAQP every time, to the same optimum."""
    opts = mixing_options({"solve.mode": "qp"})
    free = seeded_problems("stand", 0.0, opts, 0.0, (0,))[0]
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    solver, ref = QPSolver(), QPSolver(method="daqp")
    a = solver.solve(free)
    assert solver.last_path == "equality" and a.iterations == 0 and a.mode == "qp"
    b = ref.solve(free)
    assert ref.last_path == "daqp" and b.iterations > 0
    _assert_blocks_close(a.x, b.x, free.layout, 1e-6)
    c = solver.solve(bound)
    assert solver.last_path == "daqp" and c.iterations > 0
    solver.solve(free)
    assert solver.last_path == "daqp"  # sticky: the last DAQP optimum was binding
    solver.solve(free)
    assert solver.last_path == "equality"  # DAQP's optimum of `free` was interior
    with pytest.raises(InvalidChoice, match="equality_first"):
        QPSolver(method="active_set")


def test_the_full_qp_reports_daqps_iterations_and_a_finish_without_equalities_has_no_residual() -> None:
    """The QP over the full x (``eliminate_torques=False``) reports DAQP's iteration
    count (a binding solve: > 0, an int) and the optimum of the τ-eliminated QP (to
    1e-6 of each block's largest entry; measured ≤ 1e-8); a solution of a problem
    with no equality rows reports a dynamics residual of exactly 0."""
    import dataclasses

    from ipcontrol.policies.mixing.solve import _finish

    opts = mixing_options({"solve.mode": "qp"})
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    full = QPSolver(eliminate_torques=False).solve(bound)
    assert isinstance(full.iterations, int) and full.iterations > 0
    _assert_blocks_close(full.x, QPSolver(method="daqp").solve(bound).x, bound.layout, 1e-6)
    n = bound.layout.n
    free = dataclasses.replace(bound, equality=(np.zeros((0, n)), np.zeros(0)), equality_names=())
    assert _finish(free, full.x, "qp", 0).dynamics_residual == 0.0


def test_the_pure_python_violation_equals_the_compiled_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """``_max_violation`` without numba (the NumPy fallback) returns the compiled
    kernel's ``max(Gx − h)`` to round-off (1e-12; both sum the same products) and NaN
    for a non-finite x."""
    from ipcontrol.policies.mixing import _kernels, solve

    rng = np.random.default_rng(0)
    G, x, h = rng.normal(size=(40, 12)), rng.normal(size=12), rng.normal(size=40)
    compiled = solve._max_violation(G, x, h)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    assert solve._max_violation(G, x, h) == pytest.approx(float(np.max(G @ x - h)), abs=1e-12)
    assert solve._max_violation(G, x, h) == pytest.approx(compiled, abs=1e-12)
    x[3] = np.nan
    assert np.isnan(solve._max_violation(G, x, h))


def test_daqp_warm_starts_only_from_a_kept_active_set_with_warm_start(monkeypatch: pytest.MonkeyPatch) -> None:
    """DAQP's starting ``sense``: the equality rows 5, the inequality rows 0 on a first
    solve and with ``warm_start=False``; after a binding solve with ``warm_start`` the
    kept active rows start at 1 (and nothing else does)."""
    senses = spy_daqp_senses(monkeypatch)
    opts = mixing_options({"solve.mode": "qp"})
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    for warm in (True, False):
        senses.clear()
        solver = QPSolver(method="daqp", warm_start=warm)
        solver.solve(bound)
        kept = solver._active.copy() if solver._active is not None else None
        solver.solve(bound)
        assert kept is not None and kept.any() and len(senses) == 2
        first, second = senses[0], senses[1]
        n_eq = int(np.count_nonzero(first == 5))  # the reduced problem's equality rows
        assert n_eq > 0 and np.all(first[:n_eq] == 5) and np.all(first[n_eq:] == 0)
        assert np.all(second[:n_eq] == 5) and len(kept) == len(first) - n_eq
        expected = kept.astype(first.dtype) if warm else np.zeros_like(first[n_eq:])
        np.testing.assert_array_equal(second[n_eq:], expected)


def test_after_a_failed_daqp_solve_the_equality_path_is_tried_again() -> None:
    """A DAQP solve that fails (one iteration allowed) raises ``NoSolutionFound`` and
    leaves the solver not sticky: the next interior problem takes the equality path;
    an unknown method's message names it."""
    from ipcontrol.policies.mixing.solve import NoSolutionFound

    opts = mixing_options({"solve.mode": "qp"})
    free = seeded_problems("stand", 0.0, opts, 0.0, (0,))[0]
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    solver = QPSolver(max_iter=1)
    with pytest.raises(NoSolutionFound):
        solver.solve(bound)
    solver.max_iter = 1000
    solver.solve(free)
    assert solver.last_path == "equality"
    with pytest.raises(InvalidChoice, match=r"^unknown QP solve method 'active_set'; valid choices: "):
        QPSolver(method="active_set")


def test_the_default_qr_method_is_the_kkt_path() -> None:
    """Without ``method`` or ``eliminate_torques`` ``solve_qr`` takes the KKT path: the
    same bits as ``method="kkt"``, while the householder QR differs from it at rounding
    level (≈ 1e-8 relative, test_kkt_path_equals_the_householder_qr_and_svd)."""
    problem = _problems("stand", 0.0, MixingOptions())[0]
    default = solve_qr(problem)
    np.testing.assert_array_equal(default.x, solve_qr(problem, method="kkt").x)
    assert not np.array_equal(default.x, solve_qr(problem, method="householder").x)


def test_daqp_warm_start_is_off_by_default_and_needs_the_same_problem_shape(monkeypatch: pytest.MonkeyPatch) -> None:
    """By default DAQP starts cold even after a binding solve; with ``warm_start`` a
    problem of another shape (the full QP, with more equality rows than the reduced one)
    starts cold too: no inequality row starts at 1."""
    senses = spy_daqp_senses(monkeypatch)
    opts = mixing_options({"solve.mode": "qp"})
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    solver = QPSolver(method="daqp")
    solver.solve(bound)
    assert solver._active is not None and solver._active.any()
    solver.solve(bound)
    assert len(senses) == 2 and not np.any(senses[1] == 1)
    senses.clear()
    solver = QPSolver(method="daqp", warm_start=True)
    solver.solve(bound)  # the reduced QP over [q̈, λ]
    assert solver._active is not None and solver._active.any()
    solver.eliminate_torques = False
    solver.solve(bound)  # the full QP over [q̈, λ, τ]
    n_eq = [int(np.count_nonzero(s == 5)) for s in senses]
    assert len(senses) == 2 and n_eq[0] != n_eq[1] and len(senses[0]) - n_eq[0] == len(senses[1]) - n_eq[1]
    assert not np.any(senses[1] == 1)


def test_a_solution_names_its_blocks_and_mode_and_a_failure_carries_its_problem() -> None:
    """Every path's solution holds ``x``'s blocks (q̈, λ, τ: the layout's slices of the
    same vector) and the mode it was solved in; ``eliminate_torques`` without a method
    selects the householder QR (its bits, not the KKT path's); a failed DAQP solve of
    the reduced QP raises ``NoSolutionFound`` carrying the problem it failed on."""
    from ipcontrol.policies.mixing.solve import NoSolutionFound

    problem = _problems("stand", 0.0, MixingOptions())[0]
    opts = mixing_options({"solve.mode": "qp"})
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    solutions = [
        (problem, solve_qr(problem), "qr"),
        (bound, QPSolver().solve(bound), "qp"),
        (bound, QPSolver(eliminate_torques=False).solve(bound), "qp"),
    ]
    for prob, sol, mode in solutions:
        L = prob.layout
        assert sol.mode == mode
        for block, sl in ((sol.qacc, L.qacc), (sol.lam, L.lam), (sol.tau, L.tau)):
            np.testing.assert_array_equal(block, sol.x[sl])
    substituted = solve_qr(problem, eliminate_torques=True)
    np.testing.assert_array_equal(substituted.x, solve_qr(problem, eliminate_torques=True, method="householder").x)
    assert not np.array_equal(substituted.x, solve_qr(problem, method="kkt").x)
    with pytest.raises(NoSolutionFound) as failed:
        QPSolver(method="daqp", max_iter=1).solve(bound)
    assert failed.value.problem is bound


def test_the_default_dynamics_weight_is_1e4_and_a_failure_forgets_the_warm_start(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``solve_qr``'s default dynamics weight is 1e4 (§4.3.3's heavily weighted rows):
    the default's bits are those of ``dynamics_weight=1e4``, and a weight one larger
    changes them; after a failed DAQP solve a warm-starting solver starts the next
    solve cold (no inequality row at 1) and solves it."""
    from ipcontrol.policies.mixing.solve import NoSolutionFound

    problem = _problems("stand", 0.0, MixingOptions())[0]
    default = solve_qr(problem).x
    np.testing.assert_array_equal(default, solve_qr(problem, dynamics_weight=1e4).x)
    assert not np.array_equal(default, solve_qr(problem, dynamics_weight=1e4 + 1).x)
    senses = spy_daqp_senses(monkeypatch)
    opts = mixing_options({"solve.mode": "qp"})
    bound = seeded_problems("stand", 0.0, opts, 0.5, (0,))[0]
    solver = QPSolver(method="daqp", warm_start=True)
    solver.solve(bound)
    assert solver._active is not None and solver._active.any()
    solver.max_iter = 1
    with pytest.raises(NoSolutionFound):
        solver.solve(bound)
    solver.max_iter = 1000
    senses.clear()
    out = solver.solve(bound)
    assert len(senses) == 1 and not np.any(senses[0] == 1) and out.iterations > 0
