"""The linear robustness screen (``ipcontrol.policies.rhc.robustness``): the dominant
closed-loop mode it computes from the RHC's unconstrained gain, the observer and a true
plant that differs from the controller's model is the growth rate of the actual loop
(``RecedingHorizonController.solve`` + ``BiasObserver.update`` stepped on that plant,
bounds out of reach), for a stable and an unstable model error, with and without the
input-disturbance state."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.options import InvalidOption, from_dict
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.policies.rhc.observer import BiasObserver, ObserverNoise
from ipcontrol.policies.rhc.robustness import closed_loop_spectrum
from ipcontrol.sim.context import model_errors_for
from ipcontrol.tasks.bongo import BongoController, BongoOptions, state_weights
from ipcontrol.tasks.bongo.observer import make_observer
from ipcontrol.tasks.bongo.task_policy import make_solver
from test_rhc_observer import COM, MEAS, PROC, TASK_A, TASK_B, WEIGHTS

# a fixed error in the roller-position column of the CoM-relative rows, of the size a
# ±25 % mass error makes (ΔA[3, 0] = 0.555, ΔA[2, 0] = −0.173, ΔA[2, 1] = −0.186)
ERR = np.zeros((6, 6))
ERR[3, 0], ERR[2, 0], ERR[2, 1], ERR[1, 0] = 0.555, -0.173, -0.186, 0.055


def _observer(model: NodeModel, with_input: bool) -> BiasObserver:
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01 if with_input else None)
    return BiasObserver(model, 0.2, 0.001, [COM], noise, input_disturbance=with_input)


def _simulated_growth(model: NodeModel, ob: BiasObserver, true: BiasObserver, seconds: float) -> float:
    """The loop stepped tick by tick without noise from a small state: ln|x| growth per s."""
    rhc = make_solver(model, from_dict(BongoOptions, {"rhc": {"action_bound": 1e3}}), np.zeros(6), WEIGHTS)
    x, u = np.zeros(6), np.zeros(1)
    x[0] = 1e-4
    norms = []
    for _ in range(int(seconds * 1000)):
        s = ob.update(x, u)
        u = rhc.solve(s.x, elapsed=0.001, action_offset=s.d_u if ob.n_input else None).u0
        x = true.F @ x + true.G @ u
        norms.append(np.linalg.norm(x))
    t = np.arange(len(norms)) * 1e-3
    late = t > seconds / 2
    return float(np.polyfit(t[late], np.log(norms)[late], 1)[0])


@pytest.mark.parametrize("with_input", [False, True])
@pytest.mark.parametrize("scale", [0.0, 1.0])
def test_spectrum_predicts_the_simulated_loop(scale: float, with_input: bool) -> None:
    model = NodeModel(TASK_A + scale * ERR, TASK_B, np.zeros(6), np.zeros(6))
    true = _observer(NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6)), False)  # its F, G: the plant
    ob = _observer(model, with_input)
    rhc = make_solver(model, from_dict(BongoOptions, {"rhc": {"action_bound": 1e3}}), np.zeros(6), WEIGHTS)
    spec = closed_loop_spectrum(rhc, ob, true.F, true.G)
    sim = _simulated_growth(model, ob, _observer(NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6)), False), 10.0)
    print(scale, with_input, spec.growth_per_s, spec.frequency_hz, sim)
    if scale == 0.0:  # stable: the loop decays, no slower than its dominant mode allows
        assert spec.growth_per_s < 0 and sim < 0
        assert sim <= spec.growth_per_s + 0.06
    else:  # unstable: the simulated loop grows at the predicted rate
        assert spec.growth_per_s > 0.1
        assert sim == pytest.approx(spec.growth_per_s, abs=0.06 + 0.15 * abs(spec.growth_per_s))


def test_roller_scale_option_sets_the_roller_weight_and_names_bad_values() -> None:
    from types import SimpleNamespace

    feats = ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate")
    model = SimpleNamespace(features=feats, feature_units=("m", "m", "m/s", "m/s"), n_states=4)
    w = state_weights(model, from_dict(BongoOptions, {"rhc": {"roller_scale": 0.005}}))  # type: ignore[arg-type]
    assert w[0] == pytest.approx(1 / 0.005**2)
    assert w[1:] == pytest.approx((1 / 0.02**2, 1 / 0.2**2, 1 / 0.1**2))
    with pytest.raises(InvalidOption, match=r"rhc\.roller_scale"):
        from_dict(BongoOptions, {"rhc": {"roller_scale": 0.0}})


def test_a_tighter_roller_scale_widens_the_linear_margin_on_an_independent_draw() -> None:
    """Independent tuning draw 206 (not a §6.3 trial seed): the task model built on its
    mass-perturbed model world, the controller designed on it and closed around the
    nominal task model.  The loop decays at every roller scale, and the tighter the
    scale the faster (5 cm −0.055/s, 2 cm −0.100/s, 1 cm −0.119/s).  Not every draw
    orders so: of draws 200–230, 15 do and 6 the other way (203, 204, 212, 213, 216,
    228); all 31 decay at the three scales."""
    from ipcontrol.experiments.bongo import config
    from ipcontrol.world import World

    world = World.load("bongo", "ideal")
    nominal = BongoController(world)
    cfg = config("ideal", 206, mass_error=0.25, mass_error_scope="models")
    mw = world.instance()
    mw.scale_masses(model_errors_for(cfg, mw).mass_factors)
    m = BongoController(world, model_world=mw, cache=nominal.cache).model
    zero = np.zeros(m.n_states)
    true = make_observer(nominal.model, NodeModel(nominal.model.A, nominal.model.B, zero, zero), BongoOptions(), 0.001)
    growth = {}
    for scale in (0.05, 0.02, 0.01):
        opts = from_dict(BongoOptions, {"rhc": {"roller_scale": scale}})
        nm = NodeModel(m.A, m.B, zero, zero)
        rhc = make_solver(nm, opts, zero, state_weights(m, opts))
        growth[scale] = closed_loop_spectrum(rhc, make_observer(m, nm, opts, 0.001), true.F, true.G).growth_per_s
    print(growth)
    assert growth[0.05] < -0.03
    # the measured steps are 0.045/s and 0.019/s; a margin of 0.01/s each
    assert growth[0.02] < growth[0.05] - 0.01
    assert growth[0.01] < growth[0.02] - 0.01


def test_controller_scope_plant_without_mass_error_is_the_cascade_task_model() -> None:
    """The screen's controller-scope true loop, built directly (plant closed by a base
    policy on a copy of the world, features evaluated on that copy), equals the task
    model the cascade builds when there is no mass error."""
    from ipcontrol.experiments.bongo import controller_scope_plant
    from ipcontrol.world import World

    world = World.load("bongo", "ideal")
    cascade_model = BongoController(world).model
    direct = controller_scope_plant(world, 0, mass_error=0.0)
    assert direct.features == cascade_model.features
    np.testing.assert_allclose(direct.A, cascade_model.A, atol=1e-6)
    np.testing.assert_allclose(direct.B, cascade_model.B, atol=1e-6)


def test_roller_column_window_of_the_two_level_cascade_and_of_the_damper() -> None:
    """Item ``w``: the two-level cascade's (the thesis's, no roller damper) linear loop
    decays for the nominal column (f = 1) and grows when the model's roller column is
    20 % off either way -- the narrow window (≈ 0.93-1.10) behind the mass-error
    failures (docs/rhc.md); the defaults' roller damper widens it at the top, where
    the failures were (≈ 0.91-1.15)."""
    from ipcontrol.experiments.bongo import WINDOW_FACTORS, column_window

    rows = column_window("ideal", {"two-level": {"damper": {"gain": 0.0}}, "defaults": {}})["designs"]
    g = dict(zip(WINDOW_FACTORS, rows["two-level"]["growth_per_s"], strict=True))
    assert g[1.0] < -0.2
    assert g[0.8] > 0 and g[1.2] > 0
    lo, hi = rows["two-level"]["window"]
    assert 0.85 < lo < 1.0 < hi < 1.12
    g = dict(zip(WINDOW_FACTORS, rows["defaults"]["growth_per_s"], strict=True))
    assert g[1.0] < -0.2 and g[1.12] < 0 and g[0.8] > 0
    lo2, hi2 = rows["defaults"]["window"]
    assert lo2 <= lo and hi2 >= hi + 0.03


def test_column_factor_recovers_a_scaled_roller_column_and_ignores_other_entries() -> None:
    """Item r's ``column_factor``: a model whose roller column in the CoM-relative rows
    is ``f`` times the plant's reads ``f``, whatever the rest of ``A`` holds."""
    from types import SimpleNamespace

    from ipcontrol.experiments.bongo import column_factor

    feats = ["roller.x", "com_rel_roller.x", "com_rel_roller.x_rate", "roller.x_rate"]
    rng = np.random.default_rng(3)
    plant = SimpleNamespace(features=feats, A=rng.normal(size=(4, 4)))
    A = rng.normal(size=(4, 4))  # every other entry differs
    A[[1, 2], 0] = 1.07 * plant.A[[1, 2], 0]
    assert column_factor(SimpleNamespace(features=feats, A=A), plant) == pytest.approx(1.07, rel=1e-12)
    A[[1, 2], 0] = plant.A[[1, 2], 0] * np.array([1.0, 1.2])  # not a pure scaling: least squares
    w = plant.A[[1, 2], 0] ** 2
    assert column_factor(SimpleNamespace(features=feats, A=A), plant) == pytest.approx((w[0] + 1.2 * w[1]) / w.sum())
