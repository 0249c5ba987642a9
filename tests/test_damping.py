"""The roller-rate damper: a middle level of the bongo-board cascade (docs/rhc.md)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cascade import Cascade, Level
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.policies.damping import RateDamper
from ipcontrol.tasks.bongo import BongoController, BongoOptions, roller_damper
from ipcontrol.tasks.bongo.observer import make_observer
from ipcontrol.tasks.bongo.options import DEFAULT_DAMPER_GAIN
from ipcontrol.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


def _moving_state(world: World, roller_speed: float, t: float = 0.0) -> EstimatedState:
    q = world.stance_qpos()
    v = np.zeros(world.nv)
    m = world.model
    v[m.jnt_dofadr[m.joint("roller_x").id]] = roller_speed
    return EstimatedState(t, q, v, None)


def test_the_damper_subtracts_the_gain_times_the_feature_rate(world: World) -> None:
    d = RateDamper(world, ("roller.x_rate",), (0.5,))
    d.set_command(np.array([0.03]))
    state = _moving_state(world, 0.2)
    rate = FeatureMap(world, resolve_features(world, ["roller.x_rate"]))(state)[0]
    assert rate == pytest.approx(0.2, abs=1e-9)  # the slide joint's speed is the feature
    u = d.compute(state)
    assert u.shape == (1,)
    assert u[0] == pytest.approx(0.03 - 0.5 * rate, abs=1e-12)
    assert d.last_feedback[0] == pytest.approx(0.5 * rate)
    assert d.internal_state().shape == (0,)  # no filter, no state


@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_the_direct_velocity_read_equals_the_feature_map_away_from_the_stance(plant: str) -> None:
    w = World.load("bongo", plant)
    d = RateDamper(w, ("roller.x_rate",), (0.7,))
    assert d._index is not None  # the roller's slide (ideal) or free (contact) joint velocity
    rng = np.random.default_rng(3)
    q = np.array(w.stance_qpos())
    q[7:] += 0.01 * rng.standard_normal(q.size - 7)
    v = rng.standard_normal(w.nv)
    state = EstimatedState(0.0, q, v, None)
    ref = FeatureMap(w, resolve_features(w, ["roller.x_rate"]))(state)[0]
    d.set_command(np.array([0.01]))
    assert d.compute(state)[0] == pytest.approx(0.01 - 0.7 * ref, abs=1e-12)


def test_a_rate_that_is_no_single_velocity_goes_through_the_feature_map(world: World) -> None:
    d = RateDamper(world, ("com_rel_roller.x_rate",), (0.3,))
    assert d._index is None
    state = _moving_state(world, 0.2)
    ref = FeatureMap(world, resolve_features(world, ["com_rel_roller.x_rate"]))(state)[0]
    assert d.compute(state)[0] == pytest.approx(-0.3 * ref, abs=1e-12)


def test_the_damper_filter_is_a_first_order_low_pass_and_its_state_round_trips(world: World) -> None:
    d = RateDamper(world, ("roller.x_rate",), (1.0,), time_constant=0.02, control_dt=0.001)
    alpha = 1.0 - np.exp(-0.001 / 0.02)
    y = 0.0
    for k in range(5):
        u = d.compute(_moving_state(world, 0.1, k * 0.001))
        y += alpha * (0.1 - y)
        assert u[0] == pytest.approx(-y, rel=1e-9)
    s = d.internal_state()
    np.testing.assert_allclose(s, [y], rtol=1e-9)
    d.set_internal_state(np.array([0.05]))
    assert d.internal_state()[0] == 0.05
    assert d.compute(_moving_state(world, 0.05))[0] == pytest.approx(-0.05, rel=1e-9)  # at the input: unchanged


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"features": ("roller.x",), "gain": (1.0,)}, "roller.x is not a rate"),
        ({"features": ("roller.x_rate",), "gain": (1.0, 2.0)}, "1 column"),
        ({"features": ("roller.x_rate",), "gain": (float("nan"),)}, "finite"),
        ({"features": ("roller.x_rate",), "gain": (1.0,), "time_constant": -0.1}, ">= 0 s, got -0.1"),
    ],
)
def test_bad_damper_arguments_are_named(world: World, kwargs: dict, words: str) -> None:
    with pytest.raises(InvalidValue, match=words):
        RateDamper(world, **kwargs)


def test_an_unknown_damper_feature_lists_the_valid_ones(world: World) -> None:
    with pytest.raises(InvalidChoice, match=r"roller\.x_rate"):
        RateDamper(world, ("roller.y_rate",), (1.0,))


def test_the_damper_rejects_a_command_of_the_wrong_shape(world: World) -> None:
    d = RateDamper(world, ("roller.x_rate",), (1.0,))
    with pytest.raises(InvalidValue, match=r"shape \(1,\)"):
        d.set_command(np.zeros(2))


@pytest.mark.parametrize("bad", [-0.5, float("inf"), True])
def test_bad_damper_options_are_named(bad: object) -> None:
    for key in ("gain", "filter_s"):
        with pytest.raises(InvalidOption) as err:
            from_dict(BongoOptions, {"damper": {key: bad}})
        assert err.value.key == f"damper.{key}"


def test_a_level_that_needs_no_model_is_built_without_one_and_the_level_above_gets_the_damped_loop(
    world: World,
) -> None:
    from ipcontrol.cascade import ModelSpec
    from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy

    def base(w: World, _m: object) -> BasePosePolicy:
        return BasePosePolicy(w, BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))

    given: list[object] = []

    def damper(w: World, m: object) -> RateDamper:
        given.append(m)
        return RateDamper(w, ("roller.x_rate",), (0.5,))

    top_models: list[object] = []

    def top(_w: World, m: object) -> object:
        top_models.append(m)
        return object()

    spec = ModelSpec(("roller.x", "roller.x_rate"), interval=0.2)
    with pytest.raises(InvalidValue, match="needs a ModelSpec"):
        Cascade(world, [Level("base", base), Level("damper", damper), Level("top", top, spec)])
    cascade = Cascade(world, [Level("base", base), Level("damper", damper, needs_model=False), Level("top", top, spec)])
    assert given == [None, None]  # the running instance and the one closed in the model-building loop
    assert cascade.models[:2] == [None, None]
    (model,) = top_models
    assert model is cascade.models[2] and model.features == ("roller.x", "roller.x_rate")
    assert [(e.level, e.name, e.event) for e in cascade.builds] == [(2, "top", "build")]
    assert isinstance(cascade.policies[1], RateDamper)


@pytest.mark.slow
def test_the_default_rhc_cascade_has_the_damper_and_its_task_model_is_the_damped_loop(world: World) -> None:
    ctrl = BongoController(world)
    assert [lv.name for lv in ctrl.cascade.levels] == ["base", "damper", "rhc"]
    assert isinstance(ctrl.cascade.policies[1], RateDamper)
    assert ctrl.options.damper.gain == DEFAULT_DAMPER_GAIN > 0
    two = BongoController(world, from_dict(BongoOptions, {"damper": {"gain": 0.0}}), cache=ctrl.cache)
    assert [lv.name for lv in two.cascade.levels] == ["base", "rhc"]
    osc = {}
    for name, c in (("damped", ctrl), ("two-level", two)):
        ev = np.linalg.eigvals(c.model.A)
        osc[name] = float(np.abs(ev[np.abs(ev.imag) > 1e-6]).max())
        assert np.abs(ev).max() == pytest.approx(1.85, abs=0.07)  # the falling mode stays
    # the rocking mode (roller and rigidly held body, |λ| ≈ 0.985 per node) is damped
    assert osc["two-level"] > 0.97 and osc["damped"] < 0.85
    # the task model is the reduction of plant + base + damper, as built outside the cascade
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.policies.base_pose.policy import BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.systems.base import SystemState

    mw = ctrl.model_world
    ref = ctrl.model_reference_qpos
    base = ClosedLoop(PlantSystem(mw, 0.001), BasePosePolicy(mw, ctrl.options.base_options(ref)))
    loop = ClosedLoop(base, roller_damper(mw, ctrl.options))
    x_ref = loop.project(SystemState(np.array(ref), np.zeros(mw.nv), loop.reference_state().internal))
    spec = ctrl.cascade.levels[-1].model
    assert spec is not None
    feats = resolve_features(mw, list(spec.features))
    acts = resolve_actions(mw, ["command.0"], loop.input_kind, loop.input_size)
    direct = ModelCache().get(loop, feats, acts, x_ref=x_ref, interval=ctrl.options.rhc.node_dt)
    np.testing.assert_allclose(direct.A, ctrl.model.A, atol=1e-9)
    np.testing.assert_allclose(direct.B, ctrl.model.B, atol=1e-9)


def test_the_damped_task_model_matches_the_linear_damper_closed_around_the_undamped_one(world: World) -> None:
    """Independent reference: the undamped task model's per-tick continuation with
    ``u = −c ẏ`` closed every tick, sampled over a node, against the reduction of the
    damped nonlinear loop (the falling mode within 1 %, the rocking mode's modulus
    within 0.06)."""
    from ipcontrol.policies.rhc import NodeModel

    c = 0.5
    two_level = from_dict(BongoOptions, {"damper": {"gain": 0.0}})
    two = BongoController(world, two_level)
    damped = BongoController(world, from_dict(BongoOptions, {"damper": {"gain": c}}), cache=two.cache)
    m0 = two.model
    zero = np.zeros(m0.n_states)
    obs = make_observer(m0, NodeModel(m0.A, m0.B, zero, zero), two_level, 0.001)
    K = np.zeros((1, m0.n_states))
    K[0, m0.features.index("roller.x_rate")] = -c
    A = np.linalg.matrix_power(obs.F + obs.G @ K, round(m0.interval / 0.001))
    ev_e, ev_r = np.linalg.eigvals(A), np.linalg.eigvals(damped.model.A)
    assert np.abs(ev_r).max() == pytest.approx(np.abs(ev_e).max(), rel=0.01)
    osc = [float(np.abs(e[np.abs(e.imag) > 1e-6]).max()) for e in (ev_e, ev_r)]
    assert abs(osc[0] - osc[1]) < 0.06 and max(osc) < 0.9


@pytest.mark.slow
def test_a_mass_error_trial_the_two_level_cascade_loses_balances_with_the_damper() -> None:
    """§6.3 (c), seed 111, controller scope: the two-level cascade's board oscillation
    grows and a foot slips (at 7.8 s); with the default damper the trial balances, the
    roller within 20 mm (the full 20 + 20 trials of each design:
    ``python -m ipcontrol.experiments.bongo c --design default|two_level``)."""
    from ipcontrol.experiments import run_trial
    from ipcontrol.sim.config import TrialConfig

    out = {}
    for name, c in (("two-level", 0.0), ("damper", DEFAULT_DAMPER_GAIN)):
        cfg = TrialConfig(
            task="bongo",
            controller="rhc",
            seed=111,
            mass_error=0.25,
            mass_error_scope="controller",
            duration_s=10.0,
            controller_options={"damper": {"gain": c}},
        )
        out[name] = run_trial(cfg).summary
    assert not out["two-level"]["balanced"] and out["two-level"]["failure_time_s"] > 5.0
    assert out["damper"]["balanced"] and out["damper"]["max_abs_roller_x_m"] < 0.05
