"""Receding-horizon task policy (thesis §4.10): the condensed QP against independent
references, the penalties and decay, warm start, failure handling, closed loop and SQP."""

from __future__ import annotations

import itertools

import numpy as np
import proxsuite
import pytest
import scipy.linalg

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc import (
    NodeModel,
    RecedingHorizonController,
    RHCOptions,
    condense,
    horizon_cost,
    library_model,
)

SEEDS = (0, 1, 2, 3, 4)
TOL_KKT = 1e-8  # relative, condensed vs stacked KKT (both direct solves)
TOL_QP = 1e-6  # absolute, daqp (condensed) vs proxsuite (stacked states and actions)

# The fixed-body reduced model of the bongo-board closed by the base policy
# (`ipcontrol model bongo --policy base --json`, ideal plant; features roller.x, com_rel_roller.x and their
# rates [m, m/s]; action command.0 = the base policy's board_tilt command; 0.2 s interval).  Unstable
# eigenvalue 1.89 per node.  tests/test_rhc_bongo.py builds the model itself.
BONGO_A = np.array(
    [
        [0.6799425074631686, -0.16207482398837336, 0.17326155408932947, -0.009400266189206325],
        [0.2574698143594407, 1.2900118998936494, 0.022830273634845886, 0.21778971427190774],
        [-3.0060046895645343, -1.5831965779480948, 0.6526296955000466, -0.1442614492580301],
        [2.4631624790699944, 2.9486607987021762, 0.28787457889584944, 1.274171664347776],
    ]
)
BONGO_B = np.array([[0.057224214479945336], [-0.04954248534855786], [0.7512171737513654], [-0.6116231467892452]])


def stable_models(rng: np.random.Generator, N: int, n: int, m: int, varying: bool) -> list[NodeModel]:
    def one() -> NodeModel:
        S = rng.standard_normal((n, n))
        A = 0.95 * scipy.linalg.expm(0.3 * (S - S.T))
        A += 0.05 * rng.standard_normal((n, n))
        return NodeModel(A, rng.standard_normal((n, m)), np.zeros(n), rng.standard_normal(n) * 0.05)

    if varying:
        return [one() for _ in range(N)]
    mod = one()
    return [mod] * N


def random_models(rng: np.random.Generator, N: int, n: int, m: int, varying: bool) -> list[NodeModel]:
    def one() -> NodeModel:
        A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
        return NodeModel(A, rng.standard_normal((n, m)), rng.standard_normal(n) * 0.1, rng.standard_normal(n) * 0.1)

    if varying:
        return [one() for _ in range(N)]
    mod = one()
    return [mod] * N


def reference_cost(models, opts: RHCOptions, x0, u_prev, x_target, U_flat, Q, R) -> float:
    """The cost by an explicit loop (independent of the condensing)."""
    N, m = opts.horizon, R.shape[0]
    U = U_flat.reshape(N, m)
    x, up, J = x0.copy(), u_prev.copy(), 0.0
    for k in range(N):
        w = opts.decay**k
        xn = models[k].predict(x, U[k])
        Qk = Q * (opts.terminal_weight if k == N - 1 else 1.0)
        e = xn - x_target
        J += w * (e @ Qk @ e + U[k] @ R @ U[k])
        J += w * opts.state_rate_weight * (xn - x) @ Q @ (xn - x)
        J += w * opts.action_rate_weight * (U[k] - up) @ R @ (U[k] - up)
        x, up = xn, U[k]
    return float(J)


def stacked_kkt(models, opts: RHCOptions, x0, u_prev, x_target, Q, R) -> np.ndarray:
    """The same problem over states and actions z = [x_1..x_N, u_0..u_{N-1}] with the
    dynamics as equality constraints; solved as one KKT system (no condensing)."""
    H, g, E, b = stacked_problem(models, opts, x0, u_prev, x_target, Q, R)
    N, n = opts.horizon, Q.shape[0]
    nz = H.shape[0]
    K = np.block([[2 * H, E.T], [E, np.zeros((N * n, N * n))]])
    sol = np.linalg.solve(K, np.concatenate([-2 * g, b]))
    return sol[N * n : nz]


def stacked_problem(models, opts: RHCOptions, x0, u_prev, x_target, Q, R):
    """J = z' H z + 2 g' z subject to E z = b, z = [x_1..x_N, u_0..u_{N-1}]."""
    N, n, m = opts.horizon, Q.shape[0], R.shape[0]
    nz = N * n + N * m
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    xi = lambda k: slice((k - 1) * n, k * n)  # x_k, k = 1..N  # noqa: E731
    ui = lambda k: slice(N * n + k * m, N * n + (k + 1) * m)  # u_k  # noqa: E731
    for k in range(N):
        w = opts.decay**k
        Qk = Q * (opts.terminal_weight if k == N - 1 else 1.0)
        # (x_{k+1} - x*)' Qk (.)
        H[xi(k + 1), xi(k + 1)] += w * Qk
        g[xi(k + 1)] += -w * Qk @ x_target
        H[ui(k), ui(k)] += w * R
        # state rate
        rx = w * opts.state_rate_weight
        H[xi(k + 1), xi(k + 1)] += rx * Q
        if k == 0:
            g[xi(1)] += -rx * Q @ x0
        else:
            H[xi(k), xi(k)] += rx * Q
            H[xi(k + 1), xi(k)] += -rx * Q
            H[xi(k), xi(k + 1)] += -rx * Q
        ru = w * opts.action_rate_weight
        H[ui(k), ui(k)] += ru * R
        if k == 0:
            g[ui(0)] += -ru * R @ u_prev
        else:
            H[ui(k - 1), ui(k - 1)] += ru * R
            H[ui(k), ui(k - 1)] += -ru * R
            H[ui(k - 1), ui(k)] += -ru * R
    # J = z' H z + 2 g' z ; dynamics E z = b
    E = np.zeros((N * n, nz))
    b = np.zeros(N * n)
    for k in range(N):
        r = slice(k * n, (k + 1) * n)
        E[r, xi(k + 1)] = np.eye(n)
        E[r, ui(k)] = -models[k].B
        c = models[k].x_next - models[k].A @ models[k].x_ref
        if k == 0:
            b[r] = models[k].A @ x0 + c
        else:
            E[r, xi(k)] = -models[k].A
            b[r] = c
    return H, g, E, b


def controller_for(models, opts, x_target):
    model = models[0] if all(mm is models[0] for mm in models) else models
    return RecedingHorizonController(model, opts, x_target)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("varying", [False, True])
def test_unbounded_matches_stacked_kkt(seed: int, varying: bool) -> None:
    rng = np.random.default_rng(seed)
    N, n, m = 10 + seed, 4, 1 + seed % 2
    models = random_models(rng, N, n, m, varying)
    opts = RHCOptions(
        horizon=N,
        state_weight=tuple(rng.uniform(0.5, 2.0, n)),
        action_weight=tuple(rng.uniform(0.5, 2.0, m)),
        state_rate_weight=0.3,
        action_rate_weight=0.7,
        decay=0.85,
        terminal_weight=5.0,
        action_bound=np.inf,
    )
    x_target = rng.standard_normal(n) * 0.1
    ctrl = controller_for(models, opts, x_target)
    x0 = rng.standard_normal(n)
    first = ctrl.solve(x0)  # the first call's u_prev is zero
    u_prev = first.u0.copy()
    x1 = rng.standard_normal(n)
    sol = ctrl.solve(x1)
    ref = stacked_kkt(models, opts, x1, u_prev, x_target, ctrl.cost.Q, ctrl.cost.R)
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.U.ravel(), ref, rtol=TOL_KKT, atol=TOL_KKT * np.max(np.abs(ref)))
    J = reference_cost(models, opts, x1, u_prev, x_target, sol.U.ravel(), ctrl.cost.Q, ctrl.cost.R)
    assert sol.cost == pytest.approx(J, rel=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_undecayed_unpenalised_matches_riccati(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    N, n, m = 12, 4, 2
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    Q = np.diag(rng.uniform(0.5, 3.0, n))
    R = np.diag(rng.uniform(0.5, 3.0, m))
    tw = 7.0
    opts = RHCOptions(horizon=N, decay=1.0, action_rate_weight=0.0, terminal_weight=tw, action_bound=np.inf)
    ctrl = RecedingHorizonController(NodeModel(A, B, np.zeros(n), np.zeros(n)), opts, state_cost=Q, action_cost=R)
    # backward Riccati recursion, P_N = tw Q
    P = tw * Q
    gains = []
    for _k in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        gains.append(K)
        P = Q + A.T @ P @ (A - B @ K)
    gains.reverse()
    x = rng.standard_normal(n)
    sol = ctrl.solve(x)
    U_ref = []
    for K in gains:
        u = -K @ x
        U_ref.append(u)
        x = A @ x + B @ u
    np.testing.assert_allclose(sol.U, np.array(U_ref), rtol=1e-7, atol=1e-8 * np.max(np.abs(U_ref)))


@pytest.mark.parametrize("seed", SEEDS)
def test_bounded_matches_generic_qp(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    N, n, m = 10, 4, 1 + seed % 2
    models = stable_models(rng, N, n, m, varying=bool(seed % 2))
    opts = RHCOptions(
        horizon=N,
        state_rate_weight=0.1,
        action_rate_weight=0.2,
        decay=0.9,
        state_bound=(0.5, np.inf, 0.5, np.inf),
        action_bound=0.05,
    )
    x_target = np.zeros(n)
    ctrl = controller_for(models, opts, x_target)
    x0 = rng.uniform(-0.55, 0.55, n)
    sol = ctrl.solve(x0)
    Q, R = ctrl.cost.Q, ctrl.cost.R
    sb = np.array([0.5, np.inf, 0.5, np.inf])

    def states(Uf: np.ndarray) -> np.ndarray:
        U = Uf.reshape(N, m)
        xs, x = [], x0
        for k in range(N):
            x = models[k].predict(x, U[k])
            xs.append(x)
        return np.array(xs)

    # reference: proxsuite on the sparse formulation over states and actions (bounds on z)
    Hs, gs, E, b = stacked_problem(models, opts, x0, np.zeros(m), x_target, Q, R)
    nz = Hs.shape[0]
    zb = np.concatenate([np.tile(np.where(np.isfinite(sb), sb, 1e20), N), np.full(N * m, 0.05)])
    qp = proxsuite.proxqp.dense.QP(nz, E.shape[0], nz)
    qp.settings.eps_abs = 1e-10
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 100000
    qp.init(2 * Hs, 2 * gs, E, b, np.eye(nz), -zb, zb)
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    ref_u = qp.results.x[N * n :]
    fin = np.isfinite(sb)
    assert sol.status == "optimal"
    active = (
        np.isclose(np.abs(sol.U), 0.05, atol=1e-9).any()
        or np.isclose(np.abs(states(sol.U.ravel())[:, fin]), sb[fin], atol=1e-7).any()
    )
    assert active, "the problem should have an active bound"
    np.testing.assert_allclose(sol.U.ravel(), ref_u, atol=TOL_QP)
    assert np.all(np.abs(sol.U) <= 0.05 + 1e-9)


def _rate(U: np.ndarray, u_prev: np.ndarray) -> float:
    return float(np.sum(np.diff(np.vstack([u_prev, U]), axis=0) ** 2))


@pytest.mark.parametrize("seed", SEEDS)
def test_rate_penalties_reduce_differences(seed: int) -> None:
    """J = J0 + ρ·L: the optimal L(ρ) cannot increase with ρ (exchange argument)."""
    rng = np.random.default_rng(300 + seed)
    N, n, m = 12, 4, 1
    models = [NodeModel(BONGO_A, BONGO_B, np.zeros(n), np.zeros(n))]
    x0 = np.concatenate([rng.uniform(-0.02, 0.02, 2), rng.uniform(-0.05, 0.05, 2)])
    du, dx = [], []
    for rho in (0.0, 0.1, 1.0, 10.0):
        c = RecedingHorizonController(models[0], RHCOptions(horizon=N, action_rate_weight=rho, action_bound=np.inf))
        du.append(_rate(c.solve(x0).U, np.zeros(m)))
        c = RecedingHorizonController(
            models[0], RHCOptions(horizon=N, action_rate_weight=0.0, state_rate_weight=rho, action_bound=0.5)
        )
        X = c.solve(x0).X
        dx.append(float(np.sum(np.diff(X, axis=0) ** 2)))
    assert all(b <= a * (1 + 1e-9) + 1e-12 for a, b in itertools.pairwise(du)), du
    assert du[-1] < du[0]
    assert all(b <= a * (1 + 1e-9) + 1e-12 for a, b in itertools.pairwise(dx)), dx
    assert dx[-1] < dx[0]


@pytest.mark.parametrize("seed", (0, 1, 2, 4, 5, 6, 7))
def test_decay_reduces_response_to_far_future_events(seed: int) -> None:
    """A predicted kick at the second-to-last node moves today's action less with more decay
    (stable random models; on the unstable bongo model the response is not monotone in the
    decay, see docs/rhc.md)."""
    rng = np.random.default_rng(400 + seed)
    N, n = 14, 4
    S = rng.standard_normal((n, n))
    A = 0.9 * scipy.linalg.expm(0.3 * (S - S.T))  # stable
    B = rng.standard_normal((n, 1))
    base = NodeModel(A, B, np.zeros(n), np.zeros(n))
    kick = rng.standard_normal(n) * 0.05
    kicked = [base] * N
    kicked[N - 2] = NodeModel(A, B, np.zeros(n), kick)
    x0 = rng.standard_normal(n) * 0.01
    effects = []
    for decay in (1.0, 0.8, 0.5, 0.3):
        opts = RHCOptions(horizon=N, decay=decay, terminal_weight=1.0, action_bound=np.inf)
        u_plain = RecedingHorizonController(base, opts).solve(x0).u0
        u_kick = RecedingHorizonController(kicked, opts, np.zeros(n)).solve(x0).u0
        effects.append(float(np.abs(u_kick - u_plain)[0]))
    assert effects[0] > 1e-6
    assert all(b < a for a, b in itertools.pairwise(effects)), effects
    assert effects[-1] < 0.1 * effects[0], effects


def test_warm_started_active_set_gives_the_cold_solution() -> None:
    rng = np.random.default_rng(7)
    model = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    opts = RHCOptions(horizon=12, state_weight=(100, 100, 1, 1), action_bound=0.25, state_bound=(0.1, 0.1, 1, 1))
    warm = RecedingHorizonController(model, opts)
    x = np.array([0.02, 0.01, 0.0, 0.0])
    n_active = 0
    for _ in range(30):
        s = warm.solve(x)
        cold = RecedingHorizonController(model, opts)
        cold._u_applied = warm.last.U[0] * 0 + warm._pending_uprev  # same u_prev as the warm call
        c = cold.solve(x)
        assert s.status == c.status == "optimal"
        np.testing.assert_allclose(s.U, c.U, atol=1e-9)
        n_active += int(np.any(np.isclose(np.abs(s.U), 0.25)))
        x = model.predict(x, s.u0) + 0.002 * rng.standard_normal(4)
    assert n_active > 0


# ---------------------------------------------------------------------- pendulum
G_L, DAMP, PEND_DT = 9.81, 0.5, 0.2


def pend_f(x: np.ndarray, u: float) -> np.ndarray:
    return np.array([x[1], G_L * np.sin(x[0]) - DAMP * x[1] + u])


def pend_flow(x: np.ndarray, u: float, T: float = PEND_DT, steps: int = 10) -> np.ndarray:
    h = T / steps
    for _ in range(steps):
        k1 = pend_f(x, u)
        k2 = pend_f(x + 0.5 * h * k1, u)
        k3 = pend_f(x + 0.5 * h * k2, u)
        k4 = pend_f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def pend_relinearize(x: np.ndarray, u: np.ndarray) -> NodeModel:
    """The flow map linearized at (x, u) by central differences, in NodeModel form."""
    eps = 1e-6
    fx = pend_flow(x, float(u[0]))
    A = np.column_stack(
        [(pend_flow(x + eps * e, float(u[0])) - pend_flow(x - eps * e, float(u[0]))) / (2 * eps) for e in np.eye(2)]
    )
    B = ((pend_flow(x, float(u[0]) + eps) - pend_flow(x, float(u[0]) - eps)) / (2 * eps)).reshape(2, 1)
    return NodeModel(A, B, x, fx - B @ u)


def pend_linear() -> NodeModel:
    Ac = np.array([[0.0, 1.0], [G_L, -DAMP]])
    Bc = np.array([[0.0], [1.0]])
    M = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * PEND_DT)
    return NodeModel(M[:2, :2], M[:2, 2:], np.zeros(2), np.zeros(2))


def test_sqp_relinearization_converges_and_predicts_better() -> None:
    opts = RHCOptions(horizon=12, state_weight=(10.0, 1.0), action_weight=0.01, action_bound=15.0, max_iterations=15)
    x0 = np.array([0.9, 0.0])
    sqp = RecedingHorizonController(pend_relinearize, opts, np.zeros(2), n_state=2, n_action=1)
    lin = RecedingHorizonController(pend_linear(), opts, np.zeros(2))
    s, sl = sqp.solve(x0), lin.solve(x0)
    assert s.status == "optimal" and s.iterations <= 10, (s.status, s.iterations)

    def true_rollout(U: np.ndarray) -> np.ndarray:
        xs = [x0]
        for u in U[:, 0]:
            xs.append(pend_flow(xs[-1], float(u)))
        return np.array(xs)

    err_sqp = np.max(np.abs(s.X - true_rollout(s.U)))
    err_lin = np.max(np.abs(sl.X - true_rollout(sl.U)))
    assert err_sqp < 1e-6 < 0.05 < err_lin, (err_sqp, err_lin)
    # the plan is a local optimum of the nonlinear problem: the true cost of the SQP plan is
    # lower than the true cost of the linear model's plan
    c_sqp = horizon_cost(x0, true_rollout(s.U)[1:], s.U, np.zeros(1), sqp.cost)
    c_lin = horizon_cost(x0, true_rollout(sl.U)[1:], sl.U, np.zeros(1), sqp.cost)
    assert c_sqp < c_lin


def test_sqp_over_lwr_library_converges_and_beats_the_single_model() -> None:
    """The ModelLibrary of pendulum linearizations at several angles, through
    library_model(): SQP converges and predicts the true motion better than the single
    linear model at the upright reference."""
    from types import SimpleNamespace

    from ipcontrol.models import ModelLibrary

    def reduced_at(theta: float) -> SimpleNamespace:
        nm = pend_relinearize(np.array([theta, 0.0]), np.zeros(1))
        return SimpleNamespace(
            A=nm.A, B=nm.B, x_hat_ref=nm.x_ref, x_hat_next=nm.x_next, n_states=2, n_actions=1, features=("th", "om")
        )

    lib = ModelLibrary(scale=(0.2, 1.0), threshold=1.0, models=[reduced_at(t) for t in np.linspace(-1.2, 1.2, 13)])
    opts = RHCOptions(horizon=12, state_weight=(10.0, 1.0), action_weight=0.01, action_bound=15.0, max_iterations=15)
    x0 = np.array([0.9, 0.0])
    s = RecedingHorizonController(library_model(lib), opts, np.zeros(2), n_state=2, n_action=1).solve(x0)
    sl = RecedingHorizonController(pend_linear(), opts, np.zeros(2)).solve(x0)
    assert s.status == "optimal" and s.iterations <= 10, (s.status, s.iterations)

    def one_step_error(X: np.ndarray, U: np.ndarray) -> float:
        """Largest error of the plan's node-to-node predictions against the true flow
        (an open-loop rollout of the unstable pendulum would amplify any error)."""
        return max(float(np.max(np.abs(X[k + 1] - pend_flow(X[k], float(U[k, 0]))))) for k in range(len(U)))

    err_lib, err_lin = one_step_error(s.X, s.U), one_step_error(sl.X, sl.U)
    assert err_lib < 0.5 * err_lin, (err_lib, err_lin)


def test_sqp_warm_start_reduces_iterations() -> None:
    opts = RHCOptions(horizon=10, state_weight=(10.0, 1.0), action_weight=0.01, action_bound=15.0, max_iterations=20)
    results = {}
    for warm in (True, False):
        c = RecedingHorizonController(pend_relinearize, opts, np.zeros(2), n_state=2, n_action=1)
        x, its = np.array([0.7, 0.0]), []
        for _ in range(8):
            if not warm:
                c.reset()
            s = c.solve(x)
            its.append(s.iterations)
            x = pend_flow(x, float(s.u0[0]))
        results[warm] = its
    assert sum(results[True][1:]) < sum(results[False][1:]), results


@pytest.mark.parametrize("seed", SEEDS)
def test_closed_loop_stabilises_nonlinear_pendulum(seed: int) -> None:
    """Re-planned every 20 ms on the linear 0.2 s node model; the plant is the nonlinear
    pendulum (RK4).  Settles from a seeded initial state, actions within the bound."""
    rng = np.random.default_rng(500 + seed)
    opts = RHCOptions(horizon=12, state_weight=(10.0, 1.0), action_weight=0.01, action_bound=8.0)
    c = RecedingHorizonController(pend_linear(), opts)
    x = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)])
    tick, us = 0.02, []
    for _ in range(int(5.0 / tick)):
        s = c.solve(x, elapsed=tick)
        assert s.status == "optimal"
        us.append(s.u0[0])
        x = pend_flow(x, float(s.u0[0]), T=tick, steps=2)
    assert np.max(np.abs(us)) <= 8.0 + 1e-9
    assert np.all(np.abs(x) < 1e-3), x


def test_closed_loop_stabilises_bongo_reduced_model_inside_its_recoverable_region() -> None:
    """The bongo reduced model has one unstable mode z = wᵀx (z' = λ z + wᵀB u, λ = 1.89 per
    node); with |u| ≤ ū no controller can recover |z| ≥ |wᵀB| ū / (λ − 1).  From 50 seeded
    starts (±1 cm, ±2 cm/s), the controller settles every start inside that region and the
    actions stay within the bound; the starts outside it diverge (as they must)."""
    model = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    ev, W = np.linalg.eig(BONGO_A.T)
    k = int(np.argmax(np.abs(ev)))
    lam, w = float(ev[k].real), W[:, k].real
    u_max = 0.1
    z_max = abs(float(w @ BONGO_B[:, 0])) * u_max / (lam - 1.0)
    inside = outside = 0
    for seed in range(50):
        rng = np.random.default_rng(600 + seed)
        c = RecedingHorizonController(model, RHCOptions(horizon=12, state_weight=(100, 100, 1, 1), action_bound=u_max))
        x = np.concatenate([rng.uniform(-0.01, 0.01, 2), rng.uniform(-0.02, 0.02, 2)])
        ratio = abs(float(w @ x)) / z_max
        for _ in range(40):  # 8 s
            s = c.solve(x)
            assert s.status == "optimal" and abs(s.u0[0]) <= u_max
            x = model.predict(x, s.u0)
        if ratio < 1.0:
            inside += 1
            assert np.all(np.abs(x) < 1e-4), (seed, ratio, x)
        else:
            outside += 1
            assert np.max(np.abs(x)) > 1.0, (seed, ratio, x)
    assert inside >= 40, (inside, outside)


# ---------------------------------------------------------------------- failures
def test_infeasible_qp_holds_the_previous_plan() -> None:
    model = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    opts = RHCOptions(horizon=10, state_weight=(100, 100, 1, 1), state_bound=(0.05, 0.05, 1.0, 1.0))
    c = RecedingHorizonController(model, opts)
    good = c.solve(np.array([0.01, 0.0, 0.0, 0.0]))
    assert good.status == "optimal"
    bad = c.solve(np.array([0.5, 0.5, 0.0, 0.0]))  # far outside the state bounds: infeasible
    assert bad.status == "infeasible_held" and bad.held
    np.testing.assert_allclose(bad.u0, good.U[1])
    np.testing.assert_allclose(bad.U[:-1], good.U[1:])
    again = c.solve(np.array([0.5, 0.5, 0.0, 0.0]))
    np.testing.assert_allclose(again.u0, good.U[2])
    # a fresh controller with nothing to hold holds zero
    fresh = RecedingHorizonController(model, opts).solve(np.array([0.5, 0.5, 0.0, 0.0]))
    assert fresh.status == "infeasible_held" and np.all(fresh.u0 == 0)


def test_bad_state_and_failing_model_hold_without_raising() -> None:
    model = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    c = RecedingHorizonController(model, RHCOptions(horizon=10))
    first = c.solve(np.array([0.01, 0.0, 0.0, 0.0]))
    s = c.solve(np.array([np.nan, 0.0, 0.0, 0.0]))
    assert s.status == "solver_failed_held" and "bad state" in s.message
    np.testing.assert_allclose(s.u0, first.U[1])
    broken = {"now": False}

    def flaky(x: np.ndarray, u: np.ndarray) -> NodeModel:
        if broken["now"]:
            raise RuntimeError("model library has no data here")
        return pend_relinearize(x, u)

    opts = RHCOptions(horizon=10, state_weight=(10.0, 1.0), action_weight=0.01, action_bound=15.0, max_iterations=5)
    sq = RecedingHorizonController(flaky, opts, np.zeros(2), n_state=2, n_action=1)
    ok = sq.solve(np.array([0.2, 0.0]))
    assert not ok.held
    broken["now"] = True
    held = sq.solve(np.array([0.2, 0.0]))
    assert held.status == "solver_failed_held" and "no data here" in held.message
    np.testing.assert_allclose(held.u0, ok.U[1])


def test_options_and_model_validation_name_the_bad_value() -> None:
    with pytest.raises(InvalidValue, match="horizon must be an integer >= 1"):
        RHCOptions(horizon=0)
    with pytest.raises(InvalidValue, match=r"decay must be in \(0, 1\]"):
        RHCOptions(decay=1.5)
    model = NodeModel(BONGO_A, BONGO_B, np.zeros(4), np.zeros(4))
    with pytest.raises(InvalidValue, match="state_weight needs 4 entries"):
        RecedingHorizonController(model, RHCOptions(state_weight=(1.0, 2.0)))
    with pytest.raises(InvalidValue, match="exactly horizon=12 NodeModels"):
        RecedingHorizonController([model] * 3, RHCOptions())
    with pytest.raises(InvalidValue, match=r"NodeModel.x_ref has shape \(3,\); expected \(4,\)"):
        NodeModel(BONGO_A, BONGO_B, np.zeros(3), np.zeros(4))


def test_from_reduced_and_condense_shapes() -> None:
    from types import SimpleNamespace

    red = SimpleNamespace(A=BONGO_A, B=BONGO_B, x_hat_ref=np.ones(4) * 0.1, x_hat_next=np.ones(4) * 0.2)
    nm = NodeModel.from_reduced(red)  # type: ignore[arg-type]
    np.testing.assert_array_equal(nm.x_next, red.x_hat_next)
    np.testing.assert_allclose(nm.predict(nm.x_ref, np.zeros(1)), nm.x_next)
    c = RecedingHorizonController(nm, RHCOptions(horizon=5))
    qp = condense([nm] * 5, c.cost)
    assert qp.H.shape == (5, 5) and qp.prediction.G.shape == (20, 5)
    np.testing.assert_allclose(c.x_target, nm.x_ref)
