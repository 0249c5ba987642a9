"""Reference tracking of the receding-horizon controller (policies/rhc/tracking.py):
the steady state of a target against independent solves, and closed loops that settle
at the target with no steady-state error."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.policies.rhc.tracking import UnreachableTarget, steady_state

OPEN = RHCOptions(horizon=20, action_bound=np.inf, action_rate_weight=0.0)


def _closed_loop(rhc: RecedingHorizonController, model: NodeModel, x0: np.ndarray, steps: int) -> np.ndarray:
    """The states of the loop closed by ``rhc`` on ``model`` itself."""
    x = np.array(x0, dtype=float)
    out = [x]
    for _ in range(steps):
        sol = rhc.solve(x)
        assert sol.status == "optimal", sol.message
        x = model.predict(x, sol.u0)
        out.append(x)
    return np.array(out)


def test_scalar_steady_state_is_the_analytic_one_and_the_loop_has_no_offset() -> None:
    a, b, c = 0.8, 0.5, 0.3  # x' = c + a x + b u
    model = NodeModel(A=[[a]], B=[[b]], x_ref=[0.0], x_next=[c])
    target = 2.0
    ss = steady_state(model, {0: target})
    assert ss.unique
    assert ss.x[0] == pytest.approx(target, abs=1e-12)
    assert ss.u[0] == pytest.approx(((1 - a) * target - c) / b, abs=1e-12)
    rhc = RecedingHorizonController(model, OPEN)
    assert rhc.track({0: target}).u == pytest.approx(ss.u, abs=0)
    X = _closed_loop(rhc, model, [0.0], 200)
    assert abs(X[-1, 0] - target) < 1e-9
    assert rhc.u_target == pytest.approx(ss.u, abs=0)
    # a state target alone (the action pulled to zero) settles short of it
    plain = RecedingHorizonController(model, OPEN, x_target=np.array([target]))
    assert abs(_closed_loop(plain, model, [0.0], 200)[-1, 0] - target) > 1e-2


def _random_model(rng: np.random.Generator, n: int, m: int, radius: float) -> NodeModel:
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = radius * np.linspace(0.6, 1.0, n)
    A = Q @ np.diag(eig) @ Q.T + 0.05 * rng.standard_normal((n, n))
    return NodeModel(A=A, B=rng.standard_normal((n, m)), x_ref=rng.standard_normal(n), x_next=rng.standard_normal(n))


@pytest.mark.parametrize("radius", [0.9, 1.15], ids=["stable", "unstable"])
def test_random_models_track_a_target_on_some_features(radius: float) -> None:
    rng = np.random.default_rng(7)
    model = _random_model(rng, 3, 1, radius)
    assert (max(abs(np.linalg.eigvals(model.A))) > 1) == (radius > 1)
    names = ("p", "q", "r")
    ss = steady_state(model, {"q": 0.4}, names)
    # independent: x_ss = (I − A)^{-1} (c + B u), q-row of x_ss = 0.4, solved for u
    c = model.x_next - model.A @ model.x_ref
    inv = np.linalg.inv(np.eye(3) - model.A)
    u = (0.4 - (inv @ c)[1]) / (inv @ model.B)[1, 0]
    assert ss.u[0] == pytest.approx(u, rel=1e-9)
    assert ss.x == pytest.approx(inv @ (c + model.B[:, 0] * u), rel=1e-9)
    rhc = RecedingHorizonController(model, OPEN)
    rhc.track({"q": 0.4}, names)
    X = _closed_loop(rhc, model, model.x_ref, 800)
    assert np.max(np.abs(X[-1] - ss.x)) < 1e-8
    assert abs(X[-1, 1] - 0.4) < 1e-8


def test_an_under_determined_target_gives_the_minimum_norm_steady_state() -> None:
    rng = np.random.default_rng(3)
    model = _random_model(rng, 2, 2, 0.8)
    ss = steady_state(model, {0: 1.0})
    assert not ss.unique
    # independent: the minimum-norm solution of the same equations in the deviations
    n, m = 2, 2
    E = np.vstack([np.hstack([np.eye(n) - model.A, -model.B]), np.eye(n + m)[[0]]])
    b = np.concatenate([model.x_next - model.x_ref, [1.0 - model.x_ref[0]]])
    z = scipy.linalg.pinv(E) @ b
    assert np.concatenate([ss.x - model.x_ref, ss.u]) == pytest.approx(z, abs=1e-10)
    rhc = RecedingHorizonController(model, OPEN)
    rhc.track({0: 1.0})
    X = _closed_loop(rhc, model, model.x_ref, 300)
    assert abs(X[-1, 0] - 1.0) < 1e-8
    # an action target fixes the rest
    held = steady_state(model, {0: 1.0}, action_target={1: 0.25})
    assert held.unique and held.u[1] == pytest.approx(0.25, abs=1e-12)


def test_an_unreachable_target_is_an_error_naming_the_rows() -> None:
    # x[1] drifts by 0.1 per node and no action moves it: no steady state at all
    model = NodeModel(A=np.eye(2), B=[[1.0], [0.0]], x_ref=[0.0, 0.0], x_next=[0.0, 0.1])
    with pytest.raises(UnreachableTarget, match=r"steady state of b"):
        steady_state(model, {"a": 1.0}, ("a", "b"))
    # two targets on one action of a decoupled model: only one can be held
    twin = NodeModel(A=0.5 * np.eye(2), B=[[1.0], [1.0]], x_ref=[0.0, 0.0], x_next=[0.0, 0.0])
    with pytest.raises(UnreachableTarget, match="target"):
        steady_state(twin, {0: 1.0, 1: -1.0})
    rhc = RecedingHorizonController(twin, OPEN)
    with pytest.raises(UnreachableTarget):
        rhc.track({0: 1.0, 1: -1.0})


def test_bad_targets_and_models() -> None:
    model = NodeModel(A=[[0.5]], B=[[1.0]], x_ref=[0.0], x_next=[0.0])
    with pytest.raises(InvalidChoice, match=r"com\.x"):
        steady_state(model, {"com.z": 1.0}, ("com.x",))
    with pytest.raises(InvalidValue, match="needs the feature names"):
        steady_state(model, {"com.x": 1.0})
    with pytest.raises(InvalidValue, match="not in"):
        steady_state(model, {3: 1.0})
    with pytest.raises(InvalidValue, match="not finite"):
        steady_state(model, {0: float("inf")})
    with pytest.raises(InvalidValue, match="at least one"):
        steady_state(model, {})
    rhc = RecedingHorizonController(model, OPEN)
    with pytest.raises(InvalidValue, match="x_target"):
        rhc.set_reference(np.zeros(2))
    with pytest.raises(InvalidValue, match="u_target"):
        rhc.set_reference(np.zeros(1), np.array([np.nan]))

    def fn(x: np.ndarray, u: np.ndarray) -> NodeModel:
        return NodeModel(A=[[0.5]], B=[[1.0]], x_ref=x, x_next=0.5 * x)

    sqp = RecedingHorizonController(fn, OPEN, n_state=1, n_action=1)
    with pytest.raises(InvalidValue, match="one fixed linear model"):
        sqp.track({0: 1.0})
    with pytest.raises(InvalidValue, match="fixed"):
        sqp.set_reference(np.ones(1), np.ones(1))
    sqp.set_reference(np.ones(1))  # a state target alone works on any model
    varying = RecedingHorizonController(
        [model, NodeModel(A=[[0.4]], B=[[1.0]], x_ref=[0.0], x_next=[0.0])], RHCOptions(horizon=2)
    )
    with pytest.raises(InvalidValue, match="one fixed linear model"):
        varying.track({0: 1.0})
    varying.set_reference(np.ones(1), np.full(1, 0.5))  # a reference given in full works
    assert varying.u_target == pytest.approx([0.5])
    assert sqp.x_target == pytest.approx([1.0])


def test_tracking_keeps_the_action_bounds_and_the_plan_in_u() -> None:
    model = NodeModel(A=[[0.9]], B=[[0.1]], x_ref=[0.0], x_next=[0.0])
    rhc = RecedingHorizonController(model, RHCOptions(horizon=10, action_bound=0.42))
    ss = rhc.track({0: 0.4})  # u_ss = 0.4 within the bound
    assert ss.u[0] == pytest.approx(0.4, abs=1e-12)
    sol = rhc.solve(np.array([0.0]))
    assert np.all(np.abs(sol.U) <= 0.42 + 1e-12)
    assert sol.U[0, 0] == pytest.approx(0.42)  # far from the target: the bound is active
    X = _closed_loop(rhc, model, [0.0], 300)
    assert abs(X[-1, 0] - 0.4) < 1e-9
    last = rhc.solve(X[-1])
    assert last.u0[0] == pytest.approx(0.4, abs=1e-9)  # the plan is in u, holding u_ss


def test_default_controller_is_unchanged_by_a_zero_reference() -> None:
    rng = np.random.default_rng(11)
    model = _random_model(rng, 3, 1, 0.95)
    a = RecedingHorizonController(model, RHCOptions(horizon=8))
    b = RecedingHorizonController(model, RHCOptions(horizon=8))
    b.set_reference(a.x_target)  # the same target, no action target
    for x in rng.standard_normal((5, 3)):
        sa, sb = a.solve(x), b.solve(x)
        assert np.array_equal(sa.U, sb.U)
