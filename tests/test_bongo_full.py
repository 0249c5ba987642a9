"""The full-state variant of the bongo task policy (``task_model.task_state=full``, thesis §6.2.1)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.experiments import run_trial
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.sim import TrialConfig
from ipcontrol.tasks.bongo import BongoController, BongoOptions, state_weights
from ipcontrol.tasks.bongo.full_state import FullStateTaskPolicy
from ipcontrol.world import World

FULL = {"task_model": {"task_state": "full"}}


@pytest.fixture(scope="module")
def controllers() -> tuple[BongoController, BongoController]:
    world = World.load("bongo", "ideal")
    full = BongoController(world, from_dict(BongoOptions, FULL))
    reduced = BongoController(world, BongoOptions(), cache=full.cache)
    return full, reduced


@pytest.mark.slow
def test_the_full_state_model_has_the_reduced_models_falling_mode_and_its_feature_coordinates(
    controllers: tuple[BongoController, BongoController],
) -> None:
    full, reduced = controllers
    assert isinstance(full.task, FullStateTaskPolicy)
    fsm = full.full_state_model
    assert fsm is not None
    assert full.model_provenance()[0]["kind"] == "full_state"
    k = fsm.n_features
    assert fsm.features[:k] == reduced.model.features  # the same task features, costed alike
    assert fsm.n_states > 4 * k  # the whole loop on its constraint manifold, not a handful of features
    assert fsm.weights[:k] == state_weights(reduced.model, reduced.options)
    # the dynamics are the full loop's: its falling mode is the reduced model's (within 2 %)
    lam_full = float(np.abs(np.linalg.eigvals(fsm.A)).max())
    lam_red = float(np.abs(np.linalg.eigvals(reduced.model.A)).max())
    assert lam_full == pytest.approx(lam_red, rel=0.02)
    # the first coordinates are the features' offsets, to first order (an independent
    # evaluation of the features at a displaced state on the manifold)
    from ipcontrol.systems import PlantSystem

    mw = full.model_world
    spec = full.cascade.levels[-1].model
    assert spec is not None
    fmap = FeatureMap(mw, resolve_features(mw, list(spec.features)))
    plant = PlantSystem(mw)
    rng = np.random.default_rng(1)
    xi = rng.standard_normal(fsm.basis.shape[1]) * 1e-4
    delta = fsm.basis @ xi
    nv2 = 2 * mw.nv
    moved = plant.displace(fsm.x_ref, delta[:nv2])
    from ipcontrol.systems.base import SystemState

    dz = fmap(SystemState(moved.qpos, moved.qvel)) - fmap(SystemState(fsm.x_ref.qpos, fsm.x_ref.qvel))
    z = fsm.coordinates(delta)
    np.testing.assert_allclose(z[:k], dz, atol=5e-7, rtol=1e-2)


@pytest.mark.slow
def test_the_full_state_variant_balances_nominal_and_after_a_push() -> None:
    for pushes in ((), (cb_push(),)):
        cfg = TrialConfig(
            task="bongo",
            controller="rhc",
            duration_s=5.0,
            seed=0,
            pushes=pushes,
            controller_options=FULL,
        )
        s = run_trial(cfg).summary
        assert s["balanced"], (pushes, s["failure"], s["failure_time_s"])
        assert s["max_abs_roller_x_m"] < (0.01 if not pushes else 0.06)


def cb_push():  # type: ignore[no-untyped-def]
    from ipcontrol.sim.config import Push

    return Push("roller", 50.0, 2.0, 0.2)


@pytest.mark.parametrize(
    ("opts", "key", "words"),
    [
        ({"task_state": "fool"}, "task_model.task_state", "reduced"),
        ({"task_state": "full", "kind": "library"}, "task_model.kind", "needs kind 'linear'"),
        ({"task_state": "full", "second_action": "com_shift"}, "task_model.second_action", "one action"),
    ],
)
def test_bad_full_state_options_are_named(opts: dict, key: str, words: str) -> None:
    with pytest.raises(InvalidOption, match=words) as err:
        from_dict(BongoOptions, {"task_model": opts})
    assert err.value.key == key
