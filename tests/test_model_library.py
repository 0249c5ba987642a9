"""Nonlinear reduced models: relinearization and the LWR library (thesis §3.6.2)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import resolve_actions
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.models.library import ModelLibrary, Relinearizer
from ipcontrol.models.reduce import Inflation, ReducedModel
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.systems import SystemState
from ipcontrol.world import World

SCALE = (0.01, 0.01, 0.05, 0.05)
"""Kernel lengths of the library: 1 cm for positions, 5 cm/s for velocities."""
THRESHOLD = 0.05


@pytest.fixture(scope="module")
def setup():
    world = World.load("bongo", "ideal")
    loop = pd_closed_loop(world)
    feats = resolve_features(world, ["fixed_body"])
    acts = resolve_actions(world, ["board_tilt"], "pose")
    rel = Relinearizer(loop, feats, acts, interval=0.2)
    fmap = FeatureMap(world, feats)
    x_ref = loop.reference_state()
    inf = Inflation(loop, fmap, x_ref)

    def run(delta: list[float], n: int = 5) -> list[SystemState]:
        """A 'trial': the closed loop from an inflated start, command held at zero."""
        x, _ = inf(inf.x_hat_ref + np.asarray(delta))
        out = [x]
        for _ in range(n):
            x = loop.step(x, np.zeros(world.nu), 0.2)
            out.append(x)
        return out

    return world, loop, rel, fmap, x_ref, run


def test_relinearizer_builds_on_demand_and_caches(setup) -> None:
    _, _, rel, _, x_ref, run = setup
    m0 = rel.model_at(x_ref)
    assert rel.model_at(x_ref) is m0
    far = run([0.004, 0.003, 0.0, 0.0], n=3)[-1]
    m1 = rel.model_at(far)
    assert m1 is not m0 and not np.allclose(m1.A, m0.A, atol=1e-3)
    assert rel.cache.builds == 2


def test_the_library_interpolates_its_models_and_weights_sum_to_one(setup) -> None:
    _, _, rel, _, x_ref, run = setup
    models = [rel.model_at(x_ref), rel.model_at(run([0.004, 0.003, 0.0, 0.0], n=2)[-1])]
    lib = ModelLibrary(SCALE, THRESHOLD, models)
    for m in models:
        b = lib.blend(m.x_hat_ref)
        np.testing.assert_allclose(b.A, m.A)
        np.testing.assert_allclose(b.prediction, m.x_hat_next)
        assert lib.error(m) == pytest.approx(0.0, abs=1e-12)
    w = lib.weights((models[0].x_hat_ref + models[1].x_hat_ref) / 2)
    assert w.sum() == pytest.approx(1.0) and np.all(w > 0)
    with pytest.raises(InvalidValue, match="scale"):
        ModelLibrary((0.01, -1.0, 0.05, 0.05), THRESHOLD)
    with pytest.raises(InvalidValue, match="features"):
        ModelLibrary((0.01,), THRESHOLD, models)


def test_library_growth_converges_and_beats_the_single_model_away_from_x_ref(setup) -> None:
    _, _, rel, fmap, x_ref, run = setup
    m0 = rel.model_at(x_ref)
    # a fixed set of training trials; their node states are the candidates
    trials = [run([0.004, 0.003, 0.0, 0.0]), run([-0.004, -0.002, 0.0, 0.0])]
    candidates = [s for t in trials for s in t[1:5]]
    lib = ModelLibrary(SCALE, THRESHOLD, [m0])
    added = [lib.grow(candidates, rel.model_at) for _ in range(4)]
    assert added[0] > 0
    assert added[-1] == 0 and added[-2] == 0  # converged: no model is added any more
    assert sum(added) <= len(candidates)
    # held-out trial: one-interval predictions from states away from x_ref
    test = run([0.003, 0.004, 0.0, 0.0])
    far = list(itertools.pairwise(test[2:6]))
    lin_err, lib_err = [], []
    for s0, s1 in far:
        xh0, xh1 = fmap(s0), fmap(s1)
        assert np.max(np.abs(xh0 - m0.x_hat_ref)[:2]) > 0.01  # at least 1 cm away
        lin_err.append(np.linalg.norm(m0.predict(xh0)[1] - xh1))
        lib_err.append(np.linalg.norm(lib.predict(xh0)[1] - xh1))
    assert np.mean(lib_err) < 0.5 * np.mean(lin_err)
    assert all(e_lib < e_lin for e_lib, e_lin in zip(lib_err, lin_err, strict=True))


def test_library_rejects_mixed_models(setup) -> None:
    world, loop, rel, _, x_ref, _ = setup
    other = Relinearizer(loop, resolve_features(world, ["roller.x", "roller.x_rate"]), rel.actions, interval=0.2)
    lib = ModelLibrary(SCALE, THRESHOLD, [rel.model_at(x_ref)])
    small: ReducedModel = other.model_at(x_ref)
    with pytest.raises(InvalidValue, match="features"):
        lib.add(small)
