"""Online adaptation of the task model's roller-position column
(:mod:`ipcontrol.policies.rhc.adaptation`, ``BongoOptions.adapt_roller_column``)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from ipcontrol.cascade.bongo import BongoOptions, _solver
from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.policies.rhc.adaptation import RollerColumnEstimator, corrected_model, recondense
from ipcontrol.policies.rhc.observer import continuous_from_node
from test_rhc_observer import TASK_A, TASK_B, WEIGHTS

ROWS = (1, 3)  # com_rel_roller.x, com_rel_roller.x_rate
COLUMN = 0  # roller.x
DT, NODE = 0.001, 0.2
TICKS = round(NODE / DT)


def _per_tick(model: NodeModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Ac, Bc, gc = continuous_from_node(model, NODE)
    n, m = model.n, model.m
    S = np.zeros((n + m + 1, n + m + 1))
    S[:n, :n], S[:n, n : n + m], S[:n, n + m] = Ac, Bc, gc
    E = scipy.linalg.expm(S * DT)
    return E[:n, :n], E[:n, n : n + m], E[:n, n + m]


def _run(
    delta: np.ndarray, noise: float, seed: int, nodes: int = 60, prior: float = 1e-8
) -> tuple[RollerColumnEstimator, float, list[float]]:
    """The estimator on the model (TASK_A, TASK_B), the plant with ``A[ROWS, COLUMN] += delta``;
    the command held over each node (a stabilising LQR gain of the model plus a random
    excitation); measurement noise ``noise`` on every state each tick."""
    model = NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6))
    plant = corrected_model(model, ROWS, COLUMN, delta)
    F, G, g = _per_tick(model)
    Fp, Gp, gp = _per_tick(plant)
    P = scipy.linalg.solve_discrete_are(TASK_A, TASK_B, np.diag(WEIGHTS), 25.0 * np.eye(1))
    K = np.linalg.solve(25.0 + TASK_B.T @ P @ TASK_B, TASK_B.T @ P @ TASK_A)
    est = RollerColumnEstimator(F, G, g, np.zeros(6), ROWS, COLUMN, TICKS, forgetting=1.0, prior=prior)
    rng = np.random.default_rng(seed)
    x = np.zeros(6)
    phis = []
    for _ in range(nodes):
        u = -K @ x + rng.normal(0.0, 0.03, 1)
        for _ in range(TICKS):
            y = x + rng.normal(0.0, noise, 6) if noise else x
            r = est.update(y, u)
            if r is not None:
                phis.append(r.phi)
            x = Fp @ x + Gp @ u + gp
    return est, float(np.sum(np.square(phis))), phis


def test_estimate_converges_to_the_true_column_error_without_noise() -> None:
    delta = np.array([-0.05, -0.4])  # the size of the seed-101 error (docs/rhc.md)
    est, _, _ = _run(delta, 0.0, 0)
    # a held command and an error in exactly that column: the residual is δ φ exactly
    np.testing.assert_allclose(est.delta, delta, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_estimate_converges_within_the_noise_bound(seed: int) -> None:
    delta = np.array([-0.05, -0.4])
    sigma = 1e-4
    est, S, _ = _run(delta, sigma, seed)
    # the residual r = e_{k+1} - A_row e_k of the measurement errors e: σ_r = σ sqrt(1 + |A_row|²);
    # least squares: std(δ̂) = σ_r / sqrt(Σ φ²) (+ the errors in φ, second order); 4 σ
    for i, row in enumerate(ROWS):
        sr = sigma * np.sqrt(1.0 + float(TASK_A[row] @ TASK_A[row]))
        assert abs(est.delta[i] - delta[i]) < 4.0 * sr / np.sqrt(S), (i, est.delta, S)


def test_no_model_error_gives_no_correction_and_the_unadapted_plan() -> None:
    est, _, _ = _run(np.zeros(2), 0.0, 3)
    assert np.max(np.abs(est.delta)) < 1e-9
    model = NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6))
    opts = BongoOptions()
    plain = _solver(model, opts, np.zeros(6), WEIGHTS)
    adapted = _solver(model, opts, np.zeros(6), WEIGHTS)
    recondense(adapted, corrected_model(model, ROWS, COLUMN, est.delta))
    rng = np.random.default_rng(0)
    for _ in range(10):
        x = rng.normal(0.0, [0.01, 0.005, 0.02, 0.02, 0.01, 0.05])
        a, b = plain.solve(x), adapted.solve(x)
        np.testing.assert_allclose(b.U, a.U, atol=1e-8)


def test_recondense_equals_a_controller_built_on_the_corrected_model() -> None:
    model = NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6))
    fixed = corrected_model(model, ROWS, COLUMN, np.array([-0.05, -0.4]))
    opts = BongoOptions()
    fresh = _solver(fixed, opts, np.zeros(6), WEIGHTS)
    adapted = _solver(model, opts, np.zeros(6), WEIGHTS)
    plain = _solver(model, opts, np.zeros(6), WEIGHTS)
    recondense(adapted, fixed)
    x = np.array([0.01, 0.004, 0.0, 0.01, 0.0, 0.0])
    a, b, c = fresh.solve(x), adapted.solve(x), plain.solve(x)
    np.testing.assert_allclose(b.U, a.U, atol=1e-8)
    assert np.max(np.abs(c.U - a.U)) > 1e-3  # the correction changes the plan


def test_clip_and_option_errors() -> None:
    est = RollerColumnEstimator(np.eye(2), np.zeros((2, 1)), np.zeros(2), np.zeros(2), (1,), 0, 1, max_delta=0.1)
    for k in range(5):  # x1 jumps by 1 per tick while x0 = 1: δ = 1, clipped
        est.update(np.array([1.0, float(k)]), np.zeros(1))
    assert est.delta[0] == pytest.approx(0.1)
    with pytest.raises(InvalidValue, match="forgetting"):
        RollerColumnEstimator(np.eye(2), np.zeros((2, 1)), np.zeros(2), np.zeros(2), (1,), 0, 1, forgetting=1.5)
    with pytest.raises(InvalidValue, match=r"rows \(5,\)"):
        RollerColumnEstimator(np.eye(2), np.zeros((2, 1)), np.zeros(2), np.zeros(2), (5,), 0, 1)
    assert BongoOptions().adapt_roller_column is False
    with pytest.raises(InvalidValue, match="observer='none'"):
        BongoOptions.from_dict({"adapt_roller_column": True, "observer": "none"})
    with pytest.raises(InvalidValue, match="adapt_forgetting"):
        BongoOptions.from_dict({"adapt_forgetting": 0.0})
    with pytest.raises(InvalidValue, match="adapt_prior"):
        BongoOptions.from_dict({"adapt_prior": -1.0})
    with pytest.raises(InvalidValue, match="true or false"):
        BongoOptions.from_dict({"adapt_roller_column": 1})
