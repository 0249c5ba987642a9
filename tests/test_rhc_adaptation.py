"""Online adaptation of the task model's roller-position column
(:mod:`ipcontrol.policies.rhc.adaptation`, ``BongoOptions.adapt_roller_column``)."""

from __future__ import annotations

from pathlib import Path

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
    delta: np.ndarray,
    noise: float,
    seed: int,
    nodes: int = 60,
    prior: float = 1e-8,
    kick: tuple[int, np.ndarray] | None = None,
    drift: np.ndarray | None = None,
    **kw: object,
) -> tuple[RollerColumnEstimator, float, list[float]]:
    """The estimator on the model (TASK_A, TASK_B), the plant with ``A[ROWS, COLUMN] += delta``;
    the command held over each node (a stabilising LQR gain of the model plus a random
    excitation); measurement noise ``noise`` on every state each tick; ``kick = (node,
    dx)``: an external disturbance adds ``dx`` to the state in the middle of that node
    (a push: no column error explains it); ``drift``: a constant the plant adds to the
    state each tick that the model lacks (a constant residual)."""
    model = NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6))
    plant = corrected_model(model, ROWS, COLUMN, delta)
    F, G, g = _per_tick(model)
    Fp, Gp, gp = _per_tick(plant)
    if drift is not None:
        gp = gp + drift
    P = scipy.linalg.solve_discrete_are(TASK_A, TASK_B, np.diag(WEIGHTS), 25.0 * np.eye(1))
    K = np.linalg.solve(25.0 + TASK_B.T @ P @ TASK_B, TASK_B.T @ P @ TASK_A)
    est = RollerColumnEstimator(F, G, g, np.zeros(6), ROWS, COLUMN, TICKS, forgetting=1.0, prior=prior, **kw)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    x = np.zeros(6)
    phis = []
    for node in range(nodes):
        u = -K @ x + rng.normal(0.0, 0.03, 1)
        for tick in range(TICKS):
            if kick is not None and node == kick[0] and tick == TICKS // 2:
                x = x + kick[1]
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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_gate_leaves_a_push_out_of_the_fit(seed: int) -> None:
    """A push (a state jump no column error explains) early on, while the prior still
    dominates: the plain fit jumps (as on the bongo-board, docs/rhc.md "Session 4"); with
    the gate exactly that node is rejected and the estimate is the one without the push.
    Over a long run the gated estimate stays within the noise bound of the truth, and the
    gate never locks itself out (it does not use the current estimate)."""
    delta, sigma = np.array([-0.02, -0.2]), 1e-4
    # the residual scale per row of the undisturbed loop (as adapt_scale is measured)
    scale = [sigma * np.sqrt(1.0 + float(TASK_A[r] @ TASK_A[r])) for r in ROWS]
    kick = (2, np.array([0.0, 0.02, 0.0, 0.1, 0.0, 0.0]))
    early = {"nodes": 4, "prior": 1e-3}
    clean, _, _ = _run(delta, sigma, seed, **early)  # type: ignore[arg-type]
    pushed, _, _ = _run(delta, sigma, seed, kick=kick, **early)  # type: ignore[arg-type]
    gated, _, _ = _run(delta, sigma, seed, kick=kick, gate=5.0, scale=scale, **early)  # type: ignore[arg-type]
    assert np.max(np.abs(pushed.delta - clean.delta)) > 0.02  # the push corrupts the plain fit
    assert np.max(np.abs(gated.delta - clean.delta)) < 0.005
    assert (gated.rejected, pushed.rejected, clean.rejected) == (1, 0, 0)
    # long runs: a push later on, and the same gate without a push
    _, S, _ = _run(delta, sigma, seed)
    late, _, _ = _run(delta, sigma, seed, kick=(20, kick[1]), gate=5.0, scale=scale)
    quiet, _, _ = _run(delta, sigma, seed, gate=5.0, scale=scale)
    assert (late.rejected, quiet.rejected) == (1, 0)
    for i, sc in enumerate(scale):
        assert abs(late.delta[i] - delta[i]) < 4.0 * sc / np.sqrt(S), (late.delta, delta)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_intercept_keeps_a_constant_residual_out_of_the_column(seed: int) -> None:
    """A constant the model lacks (here a drift of the CoM-relative rate) biases the
    plain fit of δ; fitted alongside δ as a per-row constant it does not."""
    delta, sigma = np.array([-0.02, -0.2]), 1e-4
    drift = np.zeros(6)
    drift[3] = 5e-5  # m/s per tick: 1 cm/s per node
    ref, _, _ = _run(delta, sigma, seed)
    plain, _, _ = _run(delta, sigma, seed, drift=drift)
    fitted, _, _ = _run(delta, sigma, seed, drift=drift, intercept=True)
    assert abs(plain.delta[1] - delta[1]) > 0.1  # biased by half its size or more
    assert abs(fitted.delta[1] - delta[1]) < 0.01, (fitted.delta, delta)
    assert fitted.offset[1] == pytest.approx(200 * 5e-5, rel=0.15)  # the drift over one node
    # no drift: the intercept fit equals the plain one to the noise bound
    both, _, _ = _run(delta, sigma, seed, intercept=True)
    assert np.all(np.abs(both.delta - ref.delta) < 0.01)


def test_holdoff_leaves_out_the_nodes_after_a_rejection() -> None:
    delta, sigma = np.array([-0.02, -0.2]), 1e-4
    scale = [sigma * np.sqrt(1.0 + float(TASK_A[r] @ TASK_A[r])) for r in ROWS]
    kick = (20, np.array([0.0, 0.02, 0.0, 0.1, 0.0, 0.0]))
    one, _, _ = _run(delta, sigma, 0, kick=kick, gate=5.0, scale=scale)
    held, _, _ = _run(delta, sigma, 0, kick=kick, gate=5.0, scale=scale, holdoff=2)
    assert (one.rejected, held.rejected) == (1, 1)
    assert held.nodes == one.nodes - 2


def test_gate_errors() -> None:
    F, G = np.eye(2), np.zeros((2, 1))
    with pytest.raises(InvalidValue, match="residual scale"):
        RollerColumnEstimator(F, G, np.zeros(2), np.zeros(2), (1,), 0, 1, gate=5.0)
    with pytest.raises(InvalidValue, match="one per row"):
        RollerColumnEstimator(F, G, np.zeros(2), np.zeros(2), (1,), 0, 1, gate=5.0, scale=[1.0, 2.0])
    with pytest.raises(InvalidValue, match="gate must be"):
        RollerColumnEstimator(F, G, np.zeros(2), np.zeros(2), (1,), 0, 1, gate=0.0, scale=[1.0])
    with pytest.raises(InvalidValue, match="adapt_scale"):
        BongoOptions.from_dict({"adapt_scale": [0.0, 1.0]})
    with pytest.raises(InvalidValue, match="adapt_gate"):
        BongoOptions.from_dict({"adapt_gate": -1.0})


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
    with pytest.raises(InvalidValue, match="true, false or auto"):
        BongoOptions.from_dict({"adapt_roller_column": 1})
    with pytest.raises(InvalidValue, match="true, false or auto"):
        BongoOptions.from_dict({"adapt_roller_column": "sometimes"})


@pytest.mark.parametrize(
    ("options", "on"),
    [
        ({}, False),  # the default: off
        ({"adapt_roller_column": "auto"}, True),  # the fixed-body linear model, input-disturbance observer
        ({"adapt_roller_column": "auto", "observer": "com_bias"}, True),
        ({"adapt_roller_column": "auto", "observer": "none"}, False),
        ({"adapt_roller_column": "auto", "model": "relinearize", "observer": "com_bias"}, False),
        ({"adapt_roller_column": "auto", "model": "library", "observer": "com_bias"}, False),
        ({"adapt_roller_column": "auto", "reduced_model": "free-body"}, False),
        ({"adapt_roller_column": "auto", "reduced_model": "two-link"}, False),
        ({"adapt_roller_column": "auto", "scenarios": 2}, False),
        ({"adapt_roller_column": True, "reduced_model": "free-body"}, True),
    ],
)
def test_auto_resolution(options: dict, on: bool) -> None:
    """``adapt_roller_column="auto"`` is on exactly for the configuration the adaptation
    was chosen on, and never raises for the others."""
    assert BongoOptions.from_dict(options).adapts_roller_column() is on


def test_roller_column_factor_scales_exactly_those_entries() -> None:
    """``roller_column_factor`` (the sensitivity option of docs/rhc.md "Session 4")."""
    import dataclasses

    from ipcontrol.cascade.bongo import scale_roller_column

    feats = ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate")
    A = np.arange(16.0).reshape(4, 4) + 1.0

    @dataclasses.dataclass(frozen=True)
    class _M:
        A: np.ndarray
        features: tuple[str, ...]

    out = scale_roller_column(_M(A, feats), 0.9)  # type: ignore[arg-type]
    expected = A.copy()
    expected[[1, 3], 0] *= 0.9
    np.testing.assert_array_equal(out.A, expected)
    np.testing.assert_array_equal(A, np.arange(16.0).reshape(4, 4) + 1.0)  # the input is untouched
    with pytest.raises(InvalidValue, match="CoM feature"):
        scale_roller_column(_M(A, ("roller.x", "a", "b", "c")), 0.9)  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match="roller_column_factor must be a positive"):
        BongoOptions.from_dict({"roller_column_factor": 0.0})
    with pytest.raises(InvalidValue, match="needs model='linear'"):
        BongoOptions.from_dict({"roller_column_factor": 0.9, "model": "library", "observer": "com_bias"})


def test_mass_bias_factors(tmp_path: Path) -> None:
    """``model_mass_bias``: factors ``1 + Δε β/|β|²`` on the named bodies, 1 elsewhere,
    so that the first-order change of ε, ``β · (f − 1)``, is exactly ``Δε``."""
    import json

    from ipcontrol.cascade.bongo import mass_bias_factors
    from ipcontrol.world.world import World

    world = World.load("bongo", "ideal")
    path = tmp_path / "direction.json"
    path.write_text(json.dumps({"direction": {"torso": 0.2, "pelvis": -0.1, "head": 0.05}}))
    opts = BongoOptions.from_dict({"model_mass_bias": 0.04, "model_mass_direction": str(path)})
    f = mass_bias_factors(world, opts)
    beta = np.zeros(world.model.nbody)
    for name, v in (("torso", 0.2), ("pelvis", -0.1), ("head", 0.05)):
        beta[world.model.body(name).id] = v
    assert float(beta @ (f - 1.0)) == pytest.approx(0.04, rel=1e-12)
    others = np.ones(world.model.nbody, dtype=bool)
    others[[world.model.body(n).id for n in ("torso", "pelvis", "head")]] = False
    assert np.all(f[others] == 1.0)
    g = mass_bias_factors(world, opts, -0.08)  # an explicit shift (the ε scenarios)
    assert float(beta @ (g - 1.0)) == pytest.approx(-0.08, rel=1e-12)
    with pytest.raises(InvalidValue, match="needs model_mass_direction"):
        BongoOptions.from_dict({"model_mass_bias": 0.04})
    with pytest.raises(InvalidValue, match="scenario_epsilon needs scenarios=2"):
        BongoOptions.from_dict({"scenario_epsilon": 0.08, "scenarios": 3, "model_mass_direction": str(path)})
    with pytest.raises(InvalidValue, match="scenario_epsilon needs scenarios=2"):
        BongoOptions.from_dict({"scenario_epsilon": 0.08, "scenarios": 2})
    BongoOptions.from_dict({"scenario_epsilon": 0.08, "scenarios": 2, "model_mass_direction": str(path)})
    with pytest.raises(InvalidValue, match=r"model_mass_bias must be a number in \(-0.5, 0.5\)"):
        BongoOptions.from_dict({"model_mass_bias": 0.9, "model_mass_direction": str(path)})
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"direction": {"no_such_body": 1.0}}))
    with pytest.raises(InvalidValue, match="no_such_body"):
        mass_bias_factors(world, BongoOptions.from_dict({"model_mass_bias": 0.04, "model_mass_direction": str(bad)}))
    with pytest.raises(InvalidValue, match="not a readable"):
        mass_bias_factors(
            world, BongoOptions.from_dict({"model_mass_bias": 0.04, "model_mass_direction": str(tmp_path) + "/none"})
        )
