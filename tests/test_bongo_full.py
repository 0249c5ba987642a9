"""The full-state variant of the bongo task policy (``task_state="full"``, thesis §6.2.1)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cascade import bongo as cb
from ipcontrol.cascade.bongo_full import FullStateTaskPolicy
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.experiments import run_trial
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.sim import TrialConfig
from ipcontrol.world import World


@pytest.fixture(scope="module")
def controllers() -> tuple[cb.BongoRHCController, cb.BongoRHCController]:
    world = World.load("bongo", "ideal")
    full = cb.BongoRHCController(world, cb.BongoOptions(task_state="full"))
    reduced = cb.BongoRHCController(world, cb.BongoOptions(), cache=full.cache)
    return full, reduced


@pytest.mark.slow
def test_the_full_state_model_has_the_reduced_models_falling_mode_and_its_feature_coordinates(
    controllers: tuple[cb.BongoRHCController, cb.BongoRHCController],
) -> None:
    full, reduced = controllers
    assert isinstance(full.task, FullStateTaskPolicy)
    fsm = full.full_state_model
    k = fsm.n_features
    assert fsm.features[:k] == reduced.model.features  # the same task features, costed alike
    assert fsm.n_states > 4 * k  # the whole loop on its constraint manifold, not a handful of features
    assert fsm.weights[:k] == cb.state_weights(reduced.model, reduced.options)
    # the dynamics are the full loop's: its falling mode is the reduced model's (within 2 %)
    lam_full = float(np.abs(np.linalg.eigvals(fsm.A)).max())
    lam_red = float(np.abs(np.linalg.eigvals(reduced.model.A)).max())
    assert lam_full == pytest.approx(lam_red, rel=0.02)
    # the first coordinates are the features' offsets, to first order (an independent
    # evaluation of the features at a displaced state on the manifold)
    from ipcontrol.systems import PlantSystem

    mw = full.model_world
    fmap = FeatureMap(mw, resolve_features(mw, list(full._task_spec(full.options).features)))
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
            controller_options={"task_state": "full"},
        )
        s = run_trial(cfg).summary
        assert s["balanced"], (pushes, s["failure"], s["failure_time_s"])
        assert s["max_abs_roller_x_m"] < (0.01 if not pushes else 0.06)


def cb_push():  # type: ignore[no-untyped-def]
    from ipcontrol.sim.config import Push

    return Push("roller", 50.0, 2.0, 0.2)


@pytest.mark.parametrize(
    ("opts", "error", "words"),
    [
        ({"task_state": "fool"}, InvalidChoice, "reduced"),
        ({"task_state": "full", "model": "library"}, InvalidValue, "model='linear'"),
        ({"task_state": "full", "scenarios": 2}, InvalidValue, "scenarios=0"),
        ({"task_state": "full", "second_action": "com_shift"}, InvalidValue, "one action"),
    ],
)
def test_bad_full_state_options_are_named(opts: dict, error: type, words: str) -> None:
    with pytest.raises(error, match=words):
        cb.BongoOptions(**opts).validate()
