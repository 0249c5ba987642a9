"""Tests that fail on two lines a review found untested: the constraint projection of
:func:`ipcontrol.models.linearize.linearize` and the state-bound test of the RHC's
unconstrained shortcut (:func:`ipcontrol.policies.rhc.condensed.interior_solution`).

Each test checks the property the line exists for, against an independent computation,
with a tolerance near the measured agreement (the margin is stated)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.models.linearize import linearize
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.policies.rhc.condensed import COMPILED, interior_solution
from ipcontrol.systems import PlantSystem
from ipcontrol.world import World

PROJECTED_COLUMN_AGREEMENT = 1e-9
"""Largest |A e_i − (step(project(x + ε e_i)) − step(project(x − ε e_i))) / 2ε| on the
columns the projection changes most: the same rollouts, measured 0 (serial); the bound
leaves room for round-off only.  Without the projection these columns differ by 107
(|A|max 17.7)."""


@pytest.fixture(scope="module")
def bongo_linearization() -> tuple[PlantSystem, object, np.ndarray, object]:
    world = World.load("bongo", "ideal")
    plant = PlantSystem(world)
    x = plant.reference_state()
    u = plant.reference_input()
    lm = linearize(plant, x, u, interval=0.01, eps=1e-5, workers=1)
    return plant, x, u, lm


def test_linearize_differentiates_along_projected_offsets(bongo_linearization) -> None:
    """The columns of A along directions the constraints remove are the responses to
    the *projected* offsets: computed here with ``system.project`` directly on the
    columns whose offset the projection moves most."""
    plant, x, u, lm = bongo_linearization
    eps = lm.eps
    n = plant.tangent_size
    x_next = plant.step(x, u, 0.01)
    moved = np.zeros(n)
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        moved[i] = np.linalg.norm(plant.difference(plant.project(plant.displace(x, e)), x) - e) / eps
    worst = np.argsort(moved)[-4:]
    assert moved[worst].min() > 0.5, "no offset the constraints remove: the test would see nothing"
    for i in worst:
        e = np.zeros(n)
        e[i] = eps
        yp = plant.step(plant.project(plant.displace(x, e)), u, 0.01)
        ym = plant.step(plant.project(plant.displace(x, -e)), u, 0.01)
        col = (plant.difference(yp, x_next) - plant.difference(ym, x_next)) / (2 * eps)
        np.testing.assert_allclose(lm.A[:, i], col, rtol=0, atol=PROJECTED_COLUMN_AGREEMENT)


def test_linearize_is_blind_to_constrained_away_offsets(bongo_linearization) -> None:
    """With the offsets projected, A maps an offset and its projection alike:
    ``A (P d) = A d`` for the projection ``P`` of ``system.project`` (linearized).
    Measured 4.7e-7 relative; without the projection 0.94 (bound 1e-5: 20× margin)."""
    plant, x, _u, lm = bongo_linearization
    n = plant.tangent_size
    rng = np.random.default_rng(3)
    d = rng.standard_normal(n)
    d /= np.linalg.norm(d)
    h = 1e-6
    Pd = plant.difference(plant.project(plant.displace(x, h * d)), x) / h
    assert np.linalg.norm(Pd - d) > 0.1  # d has a constrained-away part
    lhs, rhs = lm.A @ Pd, lm.A @ d
    assert np.linalg.norm(lhs - rhs) < 1e-5 * np.linalg.norm(rhs)


def _model(seed: int) -> NodeModel:
    rng = np.random.default_rng(seed)
    n, m = 4, 1
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    x_ref = 0.1 * rng.standard_normal(n)
    return NodeModel(A, B, x_ref, x_ref + 0.01 * rng.standard_normal(n))


@pytest.mark.skipif(not COMPILED, reason="numba not installed")
@pytest.mark.parametrize("seed", [6, 7, 8])
def test_interior_shortcut_refuses_a_minimiser_that_crosses_a_state_bound(seed: int) -> None:
    """No action bound can bind (|u| ≤ 1e3), one state bound is set just inside the
    unconstrained plan's largest excursion of that feature: the shortcut must decline
    (None), and the controller's plan must equal daqp's and keep the bound."""
    model = _model(seed)
    weights = (1.0, 2.0, 1.0, 0.5)
    free = RHCOptions(horizon=8, state_weight=weights, action_weight=3.0, action_bound=1e3)
    rhc = RecedingHorizonController(model, free)
    qp = rhc._qp
    assert qp is not None
    x0 = model.x_ref + np.array([0.05, -0.04, 0.03, 0.02])
    up, off = np.zeros(1), np.zeros(1)
    U = np.linalg.solve(qp.H, -qp.linear_term(x0, up))
    assert np.max(np.abs(U)) < 1e3
    dev = np.abs(qp.states(x0, U).reshape(8, 4) - rhc.cost.x_target)
    # a feature whose excursion peaks late (node >= 3), well above its early nodes:
    # a bound at 90 % of the peak is feasible and binds
    late = [j for j in range(4) if dev[:, j].argmax() >= 3 and dev[:3, j].max() < 0.8 * dev[:, j].max()]
    assert late, "no feature with a late peak: the case would test nothing"
    f = late[0]
    bound = np.full(4, np.inf)
    bound[f] = 0.9 * float(dev[:, f].max())
    opts = RHCOptions(horizon=8, state_weight=weights, action_weight=3.0, action_bound=1e3, state_bound=tuple(bound))
    fast, ref = RecedingHorizonController(model, opts), RecedingHorizonController(model, opts)
    ref.interior = False
    bqp = fast._qp
    assert bqp is not None
    assert interior_solution(bqp, np.linalg.cholesky(bqp.H), x0, up, off) is None
    a, b = fast.solve(x0), ref.solve(x0)
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(a.U, b.U, rtol=1e-9, atol=1e-12)
    excursion = np.abs(a.X[1:, f] - fast.cost.x_target[f]).max()  # X[0] is x0
    assert excursion <= bound[f] * (1 + 1e-9)
