"""The receding-horizon controller's per-tick fast path (fixed model) against a copy of
the code it replaced.

The plan (``u0``, ``U``), the status and the active set must be the same bit for bit
(they drive the controller); the predicted states and the cost -- now from one
compiled call (:func:`~ipcontrol.policies.rhc.condensed.fixed_plan`) -- equal to
round-off.  The warm-start shift is now computed only when an action is held; held
solutions must equal the old ones bit for bit too.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.policies.rhc.condensed import (
    COMPILED,
    CostSpec,
    cost_weights,
    horizon_cost,
    trajectory_cost,
    trajectory_cost_compiled,
)
from ipcontrol.policies.rhc.controller import _ACTIVE, _DAQP_INFEASIBLE, _LOWER, RHCSolution


def _old_horizon_cost(x0: np.ndarray, X: np.ndarray, U: np.ndarray, u_prev: np.ndarray, cost: CostSpec) -> float:
    """``horizon_cost`` as it was (the reference of :func:`trajectory_cost`)."""
    N = U.shape[0]
    w = cost.decay ** np.arange(N, dtype=float)
    wq = w.copy()
    wq[-1] *= cost.terminal_weight
    e = X - cost.x_target
    dx = np.diff(np.vstack([x0, X]), axis=0)
    du = np.diff(np.vstack([u_prev, U]), axis=0)
    qe = ((e @ cost.Q) * e).sum(axis=1)
    ru = ((U @ cost.R) * U).sum(axis=1)
    qd = ((dx @ cost.Q) * dx).sum(axis=1)
    rd = ((du @ cost.R) * du).sum(axis=1)
    return float(wq @ qe + w @ ru + cost.state_rate_weight * (w @ qd) + cost.action_rate_weight * (w @ rd))


class _OldFixedPath(RecedingHorizonController):
    """The fixed-model tick as it was before the fast path (copied)."""

    def _shifted_old(self, elapsed: float | None) -> np.ndarray:
        U = self._U
        if not self._has_plan:
            return U.copy()
        s = 1.0 if elapsed is None else max(0.0, float(elapsed) / self.options.node_dt)
        if s == 1.0:
            return np.vstack([U[1:], U[-1:]])
        k = np.arange(U.shape[0]) + s
        lo = np.minimum(np.floor(k).astype(int), U.shape[0] - 1)
        hi = np.minimum(lo + 1, U.shape[0] - 1)
        a = (k - np.floor(k))[:, None]
        return (1 - a) * U[lo] + a * U[hi]

    def solve(
        self, x: np.ndarray, elapsed: float | None = None, action_offset: np.ndarray | None = None
    ) -> RHCSolution:
        t0 = time.perf_counter()
        self._old_shift = self._shifted_old(elapsed)
        self._pending_uprev = self._u_applied.copy()
        x0 = np.asarray(x, dtype=float).reshape(-1)
        if x0.shape != (self.n,) or not np.all(np.isfinite(x0)):
            return self._held_old(x0, "solver_failed_held", f"bad state {x!r} (need {self.n} finite entries)", t0, 0)
        off = np.zeros(self.m) if action_offset is None else np.asarray(action_offset, dtype=float).reshape(-1)
        self._offset = off
        qp = self._qp
        assert qp is not None
        rows = self._n_simple + qp.G_s.shape[0]
        U, flag, sense = self._qp_solve_old(qp, x0, self._shifted_sense(rows, elapsed))
        if U is None:
            status = "infeasible_held" if flag == _DAQP_INFEASIBLE else "solver_failed_held"
            return self._held_old(x0, status, f"daqp exit flag {flag}", t0, 1)
        self._sense = sense
        X = np.vstack([x0, qp.states(x0, U).reshape(-1, self.n)])
        Um = U.reshape(-1, self.m) - self._offset
        ab = self.cost.action_bound
        Um = np.minimum(np.maximum(Um, -ab), ab)
        self._U = Um
        self._has_plan = True
        self._u_applied = Um[0].copy()
        cost = _old_horizon_cost(x0, X[1:], Um + self._offset, self._pending_uprev + self._offset, self.cost)
        return RHCSolution(Um[0].copy(), Um, X, "optimal", 1, 0.0, cost)

    def _held_old(self, x0: np.ndarray, status: str, message: str, t0: float, iterations: int) -> RHCSolution:
        U = np.clip(self._old_shift, -self.cost.action_bound, self.cost.action_bound)
        try:
            X, _ = self._rollout(x0, U) if np.all(np.isfinite(x0)) else (np.full((U.shape[0] + 1, self.n), np.nan), [])
            cost = _old_horizon_cost(x0, X[1:], U, self._u_applied, self.cost)
        except Exception:
            X, cost = np.full((U.shape[0] + 1, self.n), np.nan), float("nan")
        self._U = U
        self._sense = None
        self._u_applied = U[0].copy()
        return RHCSolution(U[0].copy(), U, X, status, iterations, 0.0, float(cost), message)

    def _qp_solve_old(self, qp, x0, sense):  # type: ignore[no-untyped-def]
        import daqp

        off = np.tile(self._offset, qp.u_hi.shape[0] // self.m)
        f = qp.linear_term(x0, self._u_applied + self._offset)
        lo_s, hi_s = qp.state_rows(x0)
        bu = np.concatenate([qp.u_hi + off, hi_s])
        bl = np.concatenate([qp.u_lo + off, lo_s])
        rows = bu.shape[0]
        warm = sense is not None
        sense_in = sense if warm else np.zeros(rows, dtype=np.int32)
        U, _fval, flag, info = daqp.solve(qp.H, f, qp.G_s, bu, bl, sense_in)
        if flag < 1 and warm:
            U, _fval, flag, info = daqp.solve(qp.H, f, qp.G_s, bu, bl, np.zeros(rows, dtype=np.int32))
        if flag < 1:
            return None, int(flag), None
        lam = np.asarray(info["lam"], dtype=float)[:rows]
        new_sense = np.where(lam != 0, _ACTIVE, 0) | np.where(lam < 0, _LOWER, 0)
        return np.asarray(U, dtype=float), int(flag), new_sense.astype(np.int32)


def _model(n: int, m: int, seed: int) -> NodeModel:
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))  # unstable: the bounds bind
    B = rng.standard_normal((n, m))
    x_ref = 0.1 * rng.standard_normal(n)
    return NodeModel(A, B, x_ref, x_ref + 0.01 * rng.standard_normal(n))


def _options(n: int, state_bound: float | None) -> RHCOptions:
    return RHCOptions(
        horizon=10,
        state_weight=tuple(float(x) for x in np.linspace(1.0, 4.0, n)),
        action_weight=2.0,
        action_rate_weight=0.3,
        state_rate_weight=0.1,
        state_bound=None if state_bound is None else (state_bound,) * n,
        action_bound=0.2,
    )


CASES = [
    # (n, m, state bound, action offset, elapsed)
    (6, 1, None, 0.01, 0.001),  # the bongo controller's shape: every tick, offset-free
    (4, 2, None, 0.0, None),  # a node per call: the plan shifted by one node
    (4, 1, 0.3, -0.02, 0.05),  # state-bound rows (and infeasible QPs: held plans)
    (3, 2, 0.5, 0.0, 0.001),
]


@pytest.mark.skipif(not COMPILED, reason="numba not installed")
@pytest.mark.parametrize(("n", "m", "state_bound", "offset", "elapsed"), CASES)
def test_fixed_path_equals_the_old_code(
    n: int, m: int, state_bound: float | None, offset: float, elapsed: float | None
) -> None:
    model = _model(n, m, seed=n * 10 + m)
    opts = _options(n, state_bound)
    new = RecedingHorizonController(model, opts)
    new.interior = False  # daqp on every call (the interior fast path: the next test)
    old = _OldFixedPath(model, opts)
    rng = np.random.default_rng(7)
    x = model.x_ref.copy()
    statuses = set()
    for k in range(150):
        x = x + 0.05 * rng.standard_normal(n)
        if k == 60:
            x_in = np.full(n, np.nan)  # a bad state: held
        elif k % 37 == 36:
            x_in = model.x_ref + 3.0 * rng.standard_normal(n)  # far off: bounds bind, maybe infeasible
        else:
            x_in = x
        off = np.full(m, offset * np.sin(0.1 * k))
        a = new.solve(x_in, elapsed=elapsed, action_offset=off)
        b = old.solve(x_in, elapsed=elapsed, action_offset=off)
        statuses.add(a.status)
        assert a.status == b.status and a.message == b.message and a.iterations == b.iterations, k
        np.testing.assert_array_equal(a.u0, b.u0, err_msg=f"tick {k}")
        np.testing.assert_array_equal(a.U, b.U, err_msg=f"tick {k}")
        np.testing.assert_allclose(a.X, b.X, rtol=1e-12, atol=1e-12, err_msg=f"tick {k}")
        if np.isfinite(b.cost):
            np.testing.assert_allclose(a.cost, b.cost, rtol=1e-10, atol=1e-12, err_msg=f"tick {k}")
        else:
            assert not np.isfinite(a.cost)
        sa, sb = new._sense, old._sense
        assert (sa is None) == (sb is None) and (sa is None or np.array_equal(sa, sb)), k
        assert sa is None or sa.dtype == np.int32
    assert "optimal" in statuses and "solver_failed_held" in statuses


@pytest.mark.skipif(not COMPILED, reason="numba not installed")
@pytest.mark.parametrize(("n", "m", "state_bound", "offset", "elapsed"), CASES)
def test_interior_fast_path_equals_daqp(
    n: int, m: int, state_bound: float | None, offset: float, elapsed: float | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With no bound active the controller skips daqp (the unconstrained minimiser,
    :func:`~ipcontrol.policies.rhc.condensed.interior_plan`): the same statuses and
    active sets as daqp on every call, the plan equal to round-off; both branches are
    taken (states near the reference: no bound active; far off: bounds bind)."""
    from ipcontrol.policies.rhc import controller as ctl

    taken = {"interior": 0, "daqp": 0}
    real = ctl.interior_plan

    def counted(*args: object) -> tuple[np.ndarray, np.ndarray, float] | None:
        plan = real(*args)  # type: ignore[arg-type]
        taken["interior" if plan is not None else "daqp"] += 1
        return plan

    monkeypatch.setattr(ctl, "interior_plan", counted)
    model = _model(n, m, seed=n * 10 + m)
    opts = _options(n, state_bound)
    fast, ref = RecedingHorizonController(model, opts), RecedingHorizonController(model, opts)
    ref.interior = False
    rng = np.random.default_rng(11)
    for k in range(200):
        spread = 3.0 if k % 25 == 24 else 0.002
        x = model.x_ref + spread * rng.standard_normal(n)
        off = np.full(m, offset * np.sin(0.1 * k))
        a = fast.solve(x, elapsed=elapsed, action_offset=off)
        b = ref.solve(x, elapsed=elapsed, action_offset=off)
        assert a.status == b.status and a.iterations == b.iterations, k
        np.testing.assert_allclose(a.U, b.U, rtol=1e-9, atol=1e-12, err_msg=f"tick {k}")
        np.testing.assert_allclose(a.X, b.X, rtol=1e-9, atol=1e-12, err_msg=f"tick {k}")
        sa, sb = fast._sense, ref._sense
        assert (sa is None) == (sb is None) and (sa is None or np.array_equal(sa, sb)), k
    assert taken["interior"] > 50 and taken["daqp"] > 0, taken


def test_interior_solution_is_the_unconstrained_minimiser() -> None:
    """Independent check: ``H U = −f`` and the bound test, against NumPy's solve, on a
    QP whose minimiser is inside its bounds and on one with a bound moved across it."""
    from ipcontrol.policies.rhc.condensed import interior_solution

    if not COMPILED:
        pytest.skip("numba not installed")
    model = _model(4, 1, seed=5)
    opts = RHCOptions(horizon=8, state_weight=(1.0, 2.0, 1.0, 0.5), action_weight=3.0, action_bound=0.5)
    rhc = RecedingHorizonController(model, opts)
    qp = rhc._qp
    assert qp is not None
    L = np.linalg.cholesky(qp.H)
    x0 = model.x_ref + 0.001
    up, off = np.array([0.01]), np.array([0.002])
    U = interior_solution(qp, L, x0, up, off)
    want = np.linalg.solve(qp.H, -qp.linear_term(x0, up))
    assert U is not None
    np.testing.assert_allclose(U, want, rtol=1e-10, atol=1e-14)
    i = int(np.argmax(np.abs(want)))
    bound = abs(want[i]) - 1e-6 - (off[0] if want[i] > 0 else -off[0])
    tight = dataclasses.replace(qp, u_hi=np.full_like(qp.u_hi, bound), u_lo=np.full_like(qp.u_lo, -bound))
    assert interior_solution(tight, L, x0, up, off) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectory_cost_equals_horizon_cost(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, N = 5, 2, 9
    Q = rng.standard_normal((n, n))
    R = rng.standard_normal((m, m))
    cost = CostSpec(
        Q=Q @ Q.T,
        R=R @ R.T + np.eye(m),
        decay=0.85,
        terminal_weight=7.0,
        state_rate_weight=0.4,
        action_rate_weight=0.2,
        x_target=rng.standard_normal(n),
        state_bound=np.full(n, np.inf),
        action_bound=np.full(m, 1.0),
    )
    x0, X, U, up = (
        rng.standard_normal(n),
        rng.standard_normal((N, n)),
        rng.standard_normal((N, m)),
        rng.standard_normal(m),
    )
    off = rng.standard_normal(m)
    want = _old_horizon_cost(x0, X, U + off, up + off, cost)
    w, wq = cost_weights(N, cost)
    Xf = np.vstack([x0, X])
    # the NumPy path: the same operations bit for bit
    assert horizon_cost(x0, X, U + off, up + off, cost) == want
    assert trajectory_cost(Xf, U + off, up + off, cost, w, wq) == want
    if COMPILED:
        got = trajectory_cost_compiled(Xf, U, up, off, cost, w, wq)
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert got != trajectory_cost_compiled(Xf, U, up, off + 0.1, cost, w, wq)  # the offset counts


def test_numpy_path_without_numba_is_the_old_code_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the compiled kernels the fixed path is NumPy only: then the cost and the
    predicted states are the old ones bit for bit as well."""
    from ipcontrol.policies.rhc import condensed

    monkeypatch.setattr(condensed, "_plan_kernel", None)
    monkeypatch.setattr(condensed, "_cost_kernel", None)
    monkeypatch.setattr(condensed, "_interior_kernel", None)
    monkeypatch.setattr(condensed, "_interior_plan_kernel", None)
    model = _model(6, 1, seed=3)
    opts = RHCOptions(horizon=12, state_weight=(1.0, 2.0, 3.0, 1.0, 0.5, 0.2), action_weight=5.0, action_bound=0.1)
    new, old = RecedingHorizonController(model, opts), _OldFixedPath(model, opts)
    rng = np.random.default_rng(1)
    for k in range(60):
        x = model.x_ref + 0.2 * rng.standard_normal(6)
        off = np.array([0.01 * np.cos(k)])
        a, b = new.solve(x, elapsed=0.001, action_offset=off), old.solve(x, elapsed=0.001, action_offset=off)
        assert a.status == b.status and a.cost == b.cost, k
        np.testing.assert_array_equal(a.U, b.U)
        np.testing.assert_array_equal(a.X, b.X)
