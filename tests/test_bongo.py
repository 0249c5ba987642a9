"""The bongo-board controller ``rhc`` (thesis §4.6, §6.2.1, §6.3): the humanoid
balances on the free bongo-board (ideal plant), with its task model rebuilt after a
gain change; the reference pose; options and the mass-error scope."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidChoice
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments import run_trial
from ipcontrol.models import FeatureMap, resolve_features
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.reduce import Inflation
from ipcontrol.options import InvalidOption, from_dict, to_dict
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.context import controller_context, plant_world_for
from ipcontrol.systems import PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.tasks.bongo import BongoController, BongoOptions, balanced_reference
from ipcontrol.world import World


def com_rel_roller(world: World, qpos: np.ndarray) -> float:
    fmap = FeatureMap(world, resolve_features(world, ["com_rel_roller.x"]))
    return float(fmap(SystemState(qpos, np.zeros(world.nv)))[0])


def test_balanced_reference_puts_the_com_over_the_roller_close_to_the_stance() -> None:
    world = World.load("bongo", "ideal")
    factors = np.ones(world.model.nbody)
    ids = world.humanoid_body_ids()
    factors[ids] = np.random.default_rng(7).uniform(0.75, 1.25, size=len(ids))
    world.scale_masses(factors)  # the stance is no longer balanced in this model
    q0 = world.stance_qpos()
    assert abs(com_rel_roller(world, q0)) > 1e-3
    q = balanced_reference(world)
    assert abs(com_rel_roller(world, q)) < 1e-6
    st = DynamicsModel(world).state(q, np.zeros(world.nv))
    assert np.max(np.abs(st.constraints.residual[st.holonomic])) < 1e-6  # feet on the board, rolling
    dq = np.linalg.norm(q[world.actuated_qpos] - q0[world.actuated_qpos])
    assert 0 < dq < 0.1  # a small re-pose, not another posture


def test_options_are_checked_with_the_valid_choices() -> None:
    cases = [
        ({"rhc": {"horizn": 12}}, "rhc.horizn", "horizon"),
        ({"task_model": {"kind": "lwr"}}, "task_model.kind", "linear, relinearize, library"),
        ({"observer": {"kind": "kalman"}}, "observer.kind", "com_bias_input, com_bias, none"),
        ({"observer": {"input_noise": 0.0}}, "observer.input_noise", "> 0"),
        ({"task_model": {"reduced_model": "tiny"}}, "task_model.reduced_model", "fixed-body, free-body, two-link"),
        ({"rhc": {"node_dt": -0.2}}, "rhc.node_dt", "> 0"),
        ({"task_model": {"task_state": "full", "kind": "library"}}, "task_model.kind", "needs kind 'linear'"),
        ({"base": {"command": {"action_basis": "none"}, "gains": {"Kp": 0}}}, "base.gains.Kp", "> 0"),
        ({"base": {"command": {"action_basis": "board_tilt+com_shift"}}}, "base.command.action_basis", "leave it"),
        ({"scenarios": 2}, "scenarios", "valid keys here: rhc, task_model, observer, damper, base"),
    ]
    for data, key, fragment in cases:
        with pytest.raises(InvalidOption, match=fragment) as err:
            from_dict(BongoOptions, data)
        assert err.value.key == key


def test_resolved_options_round_trip_through_plain_data() -> None:
    opts = from_dict(BongoOptions, {"rhc": {"horizon": 15}, "base": {"gains": {"Kp": 12.5}}})
    assert from_dict(BongoOptions, to_dict(opts)) == opts
    assert opts.rhc.horizon == 15 and opts.base.gains.Kp == 12.5 and opts.rhc.node_dt == 0.2


def test_gain_scales_map_to_stiffness_and_damping() -> None:
    b = BongoOptions().with_gain_scale(2.0, 0.5).base_options(None)
    assert b.gains.Kp == pytest.approx(20.0)
    # modal damping is Ks·2√(k m): damping ×0.5 with stiffness ×2 means Ks × 0.5/√2
    assert b.gains.Ks == pytest.approx(0.5 / math.sqrt(2.0))
    assert b.command.action_basis == "board_tilt"


def _balance(seed: int, duration: float = 10.0, options: dict[str, Any] | None = None) -> dict[str, Any]:
    cfg = TrialConfig(
        task="bongo", plant="ideal", controller="rhc", duration_s=duration, seed=seed, controller_options=options or {}
    )
    return run_trial(cfg).summary


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_balances_on_the_bongo_board_for_10_s(seed: int) -> None:
    s = _balance(seed)
    assert s["balanced"], s
    assert s["simulated_s"] == pytest.approx(10.0)
    assert s["max_abs_roller_x_m"] < 0.03  # it balances, it does not just survive
    assert s["max_abs_board_angle_rad"] < 0.05


@pytest.mark.slow
def test_a_gain_change_rebuilds_the_task_model_and_still_balances() -> None:
    world = World.load("bongo", "ideal")
    c = BongoController(world)
    before = c.model
    events = c.set_gain_scale(2.0, 1.0)
    top = len(c.cascade.levels) - 1  # the task level (above the roller damper, which asks for no model)
    assert [(e.level, e.event) for e in events] == [(top, "build")]
    assert events[0].build_s > 0
    assert c.model is not before and not np.allclose(c.model.B, before.B, rtol=0.02)
    assert c.cascade.base.options.gains.Kp == pytest.approx(2.0 * 10.0)
    assert c.options.base.gains.Ks == pytest.approx(1.0 / math.sqrt(2.0))
    s = _balance(3, 10.0, {"base": {"gains": to_dict(c.options.base.gains)}})
    assert s["balanced"], s


def test_mass_error_scope_models_leaves_the_running_model_exact() -> None:
    base = TrialConfig(task="bongo", controller="rhc", seed=5, mass_error=0.25, duration_s=1.0)
    for scope in ("models", "controller"):
        cfg = base.replace(mass_error_scope=scope)
        plant = plant_world_for(cfg)
        ctx = controller_context(cfg, plant, builds_models=True)
        ctrl, mw, factors = ctx.world, ctx.model_world, ctx.model_errors.mass_factors
        expected = plant.model.body_mass * factors
        assert np.allclose(mw.model.body_mass, expected)
        assert not np.allclose(expected, plant.model.body_mass)
        running = plant.model.body_mass if scope == "models" else expected
        assert np.allclose(ctrl.model.body_mass, running)
    with pytest.raises(InvalidChoice, match="models, controller"):
        base.replace(mass_error_scope="plant").validate()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["relinearize", "library"])
def test_nonlinear_task_models_run_control_ticks_with_finite_torques(kind: str) -> None:
    """``task_model.kind=relinearize|library``: the SQP over the node-model callable runs in the
    control loop; from a state 4 cm off the reference (outside the reference cell, in
    the library's span) the relinearization builds a model and the plan differs from the
    single linear model's."""
    world = World.load("bongo", "ideal")
    cache = ModelCache()
    # coarse cells and one SQP iteration keep the relinearizations (≈ 1 s each) few; the
    # current default costs (the daqp exit -5 they once met here came from physically
    # meaningless far cells, now rejected: tests/test_bongo_models.py)
    opts = from_dict(
        BongoOptions, {"task_model": {"kind": kind, "relinearize_cell": 1.0}, "rhc": {"sqp_iterations": 1}}
    )
    c = BongoController(world, opts, cache=cache)
    lin = BongoController(world, BongoOptions(), cache=cache)
    assert not c.task.solver.is_linear and lin.task.solver.is_linear
    if kind == "library":
        assert len(c.nonlinear) == 5 and c.nonlinear_stats.builds == 4
    system = PlantSystem(world)
    off = np.zeros(c.model.n_states)
    off[0] = 0.04  # the roller 4 cm to the side, the body carried along (inflated state)
    x, res = Inflation(system, c.task.fmap, system.reference_state())(c.task.x_target + off)
    assert res < 1e-6
    state = EstimatedState(0.0, np.array(x.qpos), np.array(x.qvel), None)
    for k in range(3):
        state.time = 0.001 * k
        tau = c.compute(state)
        assert tau.shape == (world.nu,) and np.all(np.isfinite(tau))
        assert c.task.solution.status in ("optimal", "max_iterations"), c.task.solution
    u_lin = [lin.compute(state) for _ in range(3)]
    assert np.all(np.isfinite(u_lin))
    if kind == "relinearize":
        assert c.nonlinear_stats.builds >= 1
        radius = [float(np.max(np.abs(np.linalg.eigvals(m.A)))) for m in c.nonlinear.models.values()]
        assert max(radius) <= c.nonlinear.max_radius
    assert not np.allclose(c.task.solution.U, lin.task.solution.U, atol=1e-6)


def test_input_disturbance_observer_runs_in_the_controller_and_shifts_the_plan() -> None:
    """``observer.kind=com_bias_input`` (the default): the task policy's observer carries the input
    disturbance, the RHC is handed its estimate (``action_offset``) and the trace gets
    ``ctrl.input_disturbance``; with a known estimate the planned command is the
    disturbance-corrected one (``u = v − d̂``, the same model)."""
    world = World.load("bongo", "ideal")
    c = BongoController(world, BongoOptions())
    assert c.task.observer.n_input == 1
    state = EstimatedState(0.0, np.array(balanced_reference(world)), np.zeros(world.nv), None)
    for k in range(5):
        state.time = 0.001 * k
        assert np.all(np.isfinite(c.compute(state)))
    assert "input_disturbance" in c.internals()
    rhc = c.task.solver
    x = c.task.x_target
    rhc.reset()
    u_plain = rhc.solve(x, elapsed=0.001).u0
    rhc.reset()
    u_off = rhc.solve(x, elapsed=0.001, action_offset=np.array([0.02])).u0
    # at the target the plan in v is v ≈ 0 (nothing to correct): u ≈ −d̂; the action-rate
    # term from the last applied u = 0 (v_prev = d̂) pulls v0 by a few 1e-5
    assert abs(u_plain[0]) < 1e-9
    assert u_off[0] == pytest.approx(-0.02, abs=1e-4)
