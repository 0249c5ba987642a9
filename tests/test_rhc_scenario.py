"""The scenario (multi-model) receding-horizon plan (issue 5 item c, docs/rhc.md):
the summed condensed QP against the per-model costs evaluated by explicit rollouts, the
degenerate case (every scenario = the nominal model) against the single-model plan, the
scenario draws and the ``rhc`` controller's option."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cascade.bongo import BongoOptions, BongoRHCController, _observer
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions, horizon_cost
from ipcontrol.policies.rhc.condensed import sum_condensed
from ipcontrol.policies.rhc.robustness import unconstrained_gains
from ipcontrol.policies.rhc.scenario import ScenarioRHC, lqr_gain, scenario_mass_factors, scenario_worlds
from ipcontrol.world.world import World

# the fixed-body bongo task model of tests/test_rhc.py (4 states, unstable 1.89 per node)
BONGO_A = np.array(
    [
        [0.6799425074631686, -0.16207482398837336, 0.17326155408932947, -0.009400266189206325],
        [0.2574698143594407, 1.2900118998936494, 0.022830273634845886, 0.21778971427190774],
        [-3.0060046895645343, -1.5831965779480948, 0.6526296955000466, -0.1442614492580301],
        [2.4631624790699944, 2.9486607987021762, 0.28787457889584944, 1.274171664347776],
    ]
)
BONGO_B = np.array([[0.057224214479945336], [-0.04954248534855786], [0.7512171737513654], [-0.6116231467892452]])
OPTS = RHCOptions(
    horizon=10,
    state_weight=(1 / 0.02**2, 1 / 0.02**2, 1 / 0.2**2, 1 / 0.1**2),
    action_weight=25.0,
    action_rate_weight=0.3,
    state_rate_weight=0.2,
    decay=0.9,
    terminal_weight=10.0,
    action_bound=0.1,
)


def perturbed(rng: np.random.Generator, scale: float = 0.1, drift: float = 0.0) -> NodeModel:
    """The bongo model with its entries changed by up to ±``scale`` (relative) and an
    optional one-node drift (x_next ≠ x_ref)."""
    A = BONGO_A * (1 + scale * rng.uniform(-1, 1, BONGO_A.shape))
    B = BONGO_B * (1 + scale * rng.uniform(-1, 1, BONGO_B.shape))
    return NodeModel(A, B, np.zeros(4), drift * rng.standard_normal(4))


def rollout_cost(model: NodeModel, x0: np.ndarray, U: np.ndarray, u_prev: np.ndarray, rhc: RecedingHorizonController):
    """The model's horizon cost of the plan ``U`` (N, m) by an explicit rollout."""
    X = [x0]
    for u in U:
        X.append(model.predict(X[-1], u))
    return horizon_cost(x0, np.array(X[1:]), U, u_prev, rhc.cost)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_summed_qp_is_the_sum_of_the_per_model_costs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    models = [perturbed(rng, 0.0 if i == 0 else 0.15, drift=0.01) for i in range(4)]
    rhc = ScenarioRHC(models, OPTS)
    qp = rhc._qp
    assert qp is not None
    # the sum of the per-model QPs, term by term
    np.testing.assert_allclose(qp.H, sum(q.H for q in rhc.scenario_qps), rtol=1e-12, atol=1e-9)
    for name in ("L_x", "L_u", "f_0"):
        np.testing.assert_allclose(getattr(qp, name), sum(getattr(q, name) for q in rhc.scenario_qps), rtol=1e-12)
    # against the costs of explicit rollouts through each model: Σ J_i(U) − Σ J_i(0) = ½ UᵀHU + fᵀU
    x0 = rng.normal(0, [0.01, 0.01, 0.05, 0.05])
    u_prev = rng.uniform(-0.05, 0.05, 1)
    f = qp.linear_term(x0, u_prev)
    N = OPTS.horizon
    J0 = sum(rollout_cost(m, x0, np.zeros((N, 1)), u_prev, rhc) for m in models)
    for _ in range(5):
        U = rng.uniform(-0.1, 0.1, (N, 1))
        J = sum(rollout_cost(m, x0, U, u_prev, rhc) for m in models)
        q = 0.5 * U.ravel() @ qp.H @ U.ravel() + f @ U.ravel()
        assert pytest.approx(q, rel=1e-9, abs=1e-9 * abs(J)) == J - J0
    # and the plan is the summed cost's minimiser: no better plan among perturbations of it
    sol = rhc.solve(x0)
    assert sol.status == "optimal"
    rhc_u = sol.U
    best = sum(rollout_cost(m, x0, rhc_u, np.zeros(1), rhc) for m in models)
    for _ in range(20):
        V = np.clip(rhc_u + rng.normal(0, 0.01, rhc_u.shape), -0.1, 0.1)
        assert sum(rollout_cost(m, x0, V, np.zeros(1), rhc) for m in models) >= best - 1e-9 * abs(best)


def test_scenarios_equal_to_the_nominal_model_give_the_single_model_plan() -> None:
    rng = np.random.default_rng(3)
    nominal = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    single = RecedingHorizonController(nominal, OPTS)
    multi = ScenarioRHC([nominal] * 6, OPTS)
    assert multi.n_scenarios == 5
    x = np.array([0.03, -0.02, 0.2, 0.0])
    saturated = 0
    for k in range(40):  # closed loop on the nominal model, the bound active at the start
        d = np.array([0.01 * np.sin(0.3 * k)])  # an input disturbance estimate
        a = single.solve(x, elapsed=0.01, action_offset=d)
        b = multi.solve(x, elapsed=0.01, action_offset=d)
        assert a.status == b.status == "optimal"
        np.testing.assert_allclose(b.U, a.U, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.X, a.X, rtol=1e-9, atol=1e-9)
        saturated += int(np.any(np.abs(a.U) >= 0.1 - 1e-12))
        x = nominal.predict(x, a.u0 + d) + rng.normal(0, 1e-4, 4)
    assert saturated > 0  # the bounds were active on some calls


def feedback_rollout_cost(model, K, x0, c, u_prev, rhc):
    """A model's horizon cost under ``v_k = −K x_k + c_k`` by an explicit rollout."""
    X, V = [x0], []
    for ck in c:
        V.append(-K @ X[-1] + ck)
        X.append(model.predict(X[-1], V[-1]))
    return horizon_cost(x0, np.array(X[1:]), np.array(V), u_prev, rhc.cost), np.array(V)


def nominal_gain() -> np.ndarray:
    nominal = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    rhc = RecedingHorizonController(nominal, OPTS)
    return lqr_gain(nominal, rhc.cost.Q, rhc.cost.R)


@pytest.mark.parametrize("seed", [0, 1])
def test_prestabilised_qp_is_the_sum_of_the_per_model_feedback_costs(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    models = [perturbed(rng, 0.0 if i == 0 else 0.15, drift=0.01) for i in range(4)]
    K = nominal_gain()
    assert np.max(np.abs(np.linalg.eigvals(BONGO_A - BONGO_B @ K))) < 1  # a stabilising gain
    rhc = ScenarioRHC(models, OPTS, feedback=K)
    pre = rhc._pre
    assert pre is not None
    x0 = rng.normal(0, [0.01, 0.01, 0.05, 0.05])
    u_prev = rng.uniform(-0.05, 0.05, 1)
    f = pre.L_x @ x0 + pre.L_u @ u_prev + pre.f_0
    N = OPTS.horizon
    J0 = sum(feedback_rollout_cost(m, K, x0, np.zeros((N, 1)), u_prev, rhc)[0] for m in models)
    for _ in range(5):
        c = rng.uniform(-0.1, 0.1, (N, 1))
        J = sum(feedback_rollout_cost(m, K, x0, c, u_prev, rhc)[0] for m in models)
        q = 0.5 * c.ravel() @ pre.H @ c.ravel() + f @ c.ravel()
        assert pytest.approx(q, rel=1e-9, abs=1e-9 * abs(J)) == J - J0
        # the nominal model's actions, as the bounds see them
        V = feedback_rollout_cost(models[0], K, x0, c, u_prev, rhc)[1]
        np.testing.assert_allclose(pre.P0 @ x0 + pre.M0 @ c.ravel() + pre.r0, V.ravel(), rtol=1e-10, atol=1e-12)
    # the plan keeps the nominal model's actions within the bound, from a state that saturates
    sol = rhc.solve(np.array([0.03, -0.02, 0.2, 0.0]))
    assert sol.status == "optimal" and np.max(np.abs(sol.U)) == pytest.approx(0.1, abs=1e-9)


def test_prestabilised_plan_with_equal_scenarios_is_the_single_model_plan() -> None:
    rng = np.random.default_rng(5)
    nominal = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    single = RecedingHorizonController(nominal, OPTS)
    multi = ScenarioRHC([nominal] * 5, OPTS, feedback=nominal_gain())
    x = np.array([0.03, -0.02, 0.2, 0.0])
    saturated = 0
    for k in range(15):  # (later the saturated loop runs away and the QPs grow ill-conditioned)
        d = np.array([0.01 * np.sin(0.3 * k)])
        a = single.solve(x, elapsed=0.01, action_offset=d)
        b = multi.solve(x, elapsed=0.01, action_offset=d)
        assert a.status == b.status == "optimal"
        # the bounds are general rows of c here, met to daqp's tolerances (measured: ≤ 2.6e-6
        # on active bounds, 2.3e-7 on a saturated first action)
        np.testing.assert_allclose(b.u0, a.u0, rtol=0, atol=1e-6)
        np.testing.assert_allclose(b.U, a.U, rtol=0, atol=1e-5)
        np.testing.assert_allclose(b.X, a.X, rtol=1e-5, atol=1e-5)
        saturated += int(np.any(np.abs(a.U) >= 0.1 - 1e-12))
        x = nominal.predict(x, a.u0 + d) + rng.normal(0, 1e-4, 4)
    assert saturated > 0


def test_scenario_plan_differs_and_hedges_between_the_models() -> None:
    rng = np.random.default_rng(4)
    models = [perturbed(rng, 0.0)] + [perturbed(rng, 0.2) for _ in range(4)]
    x0 = np.array([0.002, 0.001, 0.0, 0.0])  # small: no bound active
    multi = ScenarioRHC(models, OPTS).solve(x0)
    singles = [RecedingHorizonController(m, OPTS).solve(x0) for m in models]
    assert all(s.status == "optimal" for s in [multi, *singles])
    assert np.max(np.abs(multi.U - singles[0].U)) > 1e-5  # the scenarios change the plan
    # the summed cost of the scenario plan is below that of every single-model plan
    ref = RecedingHorizonController(models[0], OPTS)
    total = [sum(rollout_cost(m, x0, s.U, np.zeros(1), ref) for m in models) for s in [multi, *singles]]
    assert total[0] < min(total[1:])


def test_scenario_controller_validates_its_models() -> None:
    nominal = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    other = NodeModel(np.eye(2), np.ones((2, 1)), np.zeros(2), np.zeros(2))
    with pytest.raises(InvalidValue, match="scenario model 1 has"):
        ScenarioRHC([nominal, other], OPTS)
    with pytest.raises(InvalidValue, match="non-empty sequence"):
        ScenarioRHC([], OPTS)
    with pytest.raises(InvalidValue, match="at least one"):
        sum_condensed([])
    with pytest.raises(InvalidValue, match="feedback must be a finite"):
        ScenarioRHC([nominal, nominal], OPTS, feedback=np.ones((2, 4)))
    bounded = RHCOptions(horizon=10, state_bound=(0.1, 0.1, 1.0, 1.0))
    with pytest.raises(InvalidValue, match="state bounds"):
        ScenarioRHC([nominal, nominal], bounded, feedback=np.ones((1, 4)))


def test_scenario_draws_are_seeded_bounded_and_keep_the_worlds_own_masses() -> None:
    world = World.load("bongo", "ideal")
    ids = world.humanoid_body_ids()
    a = scenario_mass_factors(world, 3, 0.25, seed=7)
    b = scenario_mass_factors(world, 3, 0.25, seed=7)
    c = scenario_mass_factors(world, 3, 0.25, seed=8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.allclose(a[0], c[0])
    assert not np.allclose(a[0], a[1])  # independent draws
    for f in a:
        assert np.all((f[ids] >= 0.75) & (f[ids] <= 1.25))
        others = np.setdiff1d(np.arange(world.model.nbody), ids)
        assert np.all(f[others] == 1.0)  # the board, roller and world are exact
    # a copy of an already-perturbed controller world is perturbed on top of its masses
    own = world.instance()
    own.scale_masses(np.where(np.isin(np.arange(own.model.nbody), ids), 1.2, 1.0))
    before = own.model.body_mass.copy()
    worlds = scenario_worlds(own, 2, 0.25, seed=7)
    np.testing.assert_array_equal(own.model.body_mass, before)  # untouched
    for w, f in zip(worlds, a[:2], strict=True):
        np.testing.assert_allclose(w.model.body_mass, before * f, rtol=1e-12)
    with pytest.raises(InvalidValue, match="mass_error must be in"):
        scenario_mass_factors(world, 2, 1.5, seed=0)


@pytest.mark.parametrize(
    ("opts", "exc", "match"),
    [
        ({"scenarios": -1}, InvalidValue, "scenarios must be an integer"),
        ({"scenarios": 2.5}, InvalidValue, "scenarios must be an integer"),
        ({"scenarios": True}, InvalidValue, "scenarios must be an integer"),
        ({"scenarios": 2, "model": "relinearize"}, InvalidValue, "needs model='linear'"),
        ({"scenario_seed": -3}, InvalidValue, "scenario_seed must be"),
        ({"scenario_mass_error": 1.0}, InvalidValue, "scenario_mass_error must be in"),
        ({"scenario_feedback": "closed"}, InvalidChoice, "lqr"),
        ({"scenario": 2}, InvalidChoice, "scenario"),
    ],
)
def test_bongo_scenario_options_are_validated(opts: dict, exc: type, match: str) -> None:
    with pytest.raises(exc, match=match):
        BongoOptions.from_dict(opts)


def test_rhc_controller_with_scenarios_plans_over_its_own_perturbed_models() -> None:
    world = World.load("bongo", "ideal")
    ctrl = BongoRHCController(world, BongoOptions(scenarios=2, scenario_seed=5))
    solver = ctrl.task.solver
    assert isinstance(solver, ScenarioRHC) and solver.n_scenarios == 2
    assert solver.feedback is not None  # the default: pre-stabilised by the nominal LQR gain
    nominal = solver.models[0]
    np.testing.assert_array_equal(nominal.A, ctrl.model.A)  # the nominal is the cascade's task model
    for sm in solver.models[1:]:
        rel = np.max(np.abs(sm.A - nominal.A)) / np.max(np.abs(nominal.A))
        assert 1e-4 < rel < 0.5  # built on a perturbed world: different, of the same kind
        assert np.max(np.abs(np.linalg.eigvals(sm.A))) > 1.5  # still the unstable board mode
    assert ctrl.scenario_build_s > 0
    # the observer stays on the nominal model
    assert ctrl.task.observer is not None
    # default: off, the plain controller
    plain = BongoRHCController(world, BongoOptions(), cache=ctrl.cache)
    assert type(plain.task.solver) is RecedingHorizonController
    # the linear screen on the nominal plant (exact state): the open-loop scenario plan is
    # unstable, the pre-stabilised one is stable like the single-model plan
    opened = BongoRHCController(
        world, BongoOptions(scenarios=2, scenario_seed=5, scenario_feedback="open"), cache=ctrl.cache
    )
    m = ctrl.model
    zero = np.zeros(m.n_states)
    true = _observer(m, NodeModel(m.A, m.B, zero, zero), BongoOptions(), 0.001)

    def growth(rhc: RecedingHorizonController) -> float:
        kx, ku = rhc.unconstrained_gains() if isinstance(rhc, ScenarioRHC) else unconstrained_gains(rhc)
        n = rhc.n
        T = np.block([[true.F - true.G @ kx, -true.G @ ku], [-kx, -ku]])
        assert T.shape == (n + 1, n + 1)
        return float(np.log(np.max(np.abs(np.linalg.eigvals(T)))) / 0.001)

    assert growth(plain.task.solver) < -0.5
    assert growth(solver) < -0.5
    assert growth(opened.task.solver) > 0.5
