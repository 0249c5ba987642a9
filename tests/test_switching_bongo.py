"""The bongo-board switching controller's model and level (thesis §4.11, §6.3.1)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.options import from_dict
from ipcontrol.policies.switching.level import SwitchingPolicy, transition_command
from ipcontrol.tasks.bongo.switch import SwitchController, build_switching_model
from ipcontrol.tasks.bongo.switch_options import SwitchOptions
from ipcontrol.world import World

FAST: dict[str, Any] = {"hybrid": {"samples": 10}, "dp": {"cells": 11, "max_wait_s": 0.4}}
"""Few transition rollouts and a coarse grid (the defaults: 30 rollouts, 21⁴ cells)."""
FAST_SET = ["hybrid.samples=10", "dp.cells=11", "dp.max_wait_s=0.4"]


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


@pytest.fixture(scope="module")
def controller(world: World) -> SwitchController:
    return SwitchController(world, from_dict(SwitchOptions, FAST))


def test_transition_fit_residual_bounded(controller: SwitchController) -> None:
    fit = controller.switching.transition
    assert fit.samples == 10
    assert np.all(fit.relative_residual < 0.03), fit.relative_residual
    assert np.all(fit.residual_rms[:2] < 2e-4)  # positions [m]
    assert np.all(fit.residual_rms[2:] < 2e-3)  # rates [m/s]


def test_flow_is_the_reduction_at_p_plus_and_mirrors(controller: SwitchController) -> None:
    m = controller.switching
    a = controller.options.switch.amplitude
    assert m.flow.u_ref.tolist() == [a]
    assert m.flow.interval == controller.options.hybrid.flow_dt
    assert m.flow.features == ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate")
    rate, _ = m.hybrid.flow_rate()
    assert 2.0 < rate[0].real < 4.0 and abs(rate[0].imag) < 1e-9  # one unstable real mode (Table 3.2)
    assert all(r.real < 0 for r in rate[1:])
    assert m.mirror_error[0] < 1e-6 and m.mirror_error[1] < 1e-6  # the flow at P- is the mirror of P+'s
    # the orbit the grid is centred on is a fixed point of flow + transition + mirror
    ah = m.hybrid.affine()
    post = np.asarray(m.orbit["post"])
    back = ah.transition(ah.flow(post, round(m.orbit["wait_s"] / ah.dt))[-1])
    np.testing.assert_allclose(back, post, atol=1e-12)


def test_plane_separates_the_dp_labels_on_held_out_cells(controller: SwitchController) -> None:
    m = controller.switching
    p = m.plane
    assert p is not None
    assert p.n_test > 0 and p.n_train > p.n_test
    assert p.test_accuracy >= 0.75 and p.train_accuracy >= 0.75
    fin = np.isfinite(m.dp.V)
    labels = m.dp.wait[fin] == 0
    pred = np.array([p.switch(x) for x in m.grid.centers()[fin]])
    assert np.mean(pred == labels) >= 0.75
    assert 0 < labels.sum() < labels.size


def test_base_gain_change_rebuilds_the_switching_model(world: World) -> None:
    c = SwitchController(world, from_dict(SwitchOptions, FAST))
    before = c.model_provenance()
    old = c.switching
    events = c.set_gain_scale(2.0, 1.0)
    after = c.model_provenance()
    assert [e.kind for e in events] == ["switching"] and events[0].event == "build"
    assert before[0]["kind"] == after[0]["kind"] == "switching"
    assert after[0]["fingerprint"] != before[0]["fingerprint"]
    assert after[0]["loop_fingerprint"] != before[0]["loop_fingerprint"]
    new = c.switching
    assert new is not old and not np.allclose(new.hybrid.T, old.hybrid.T)
    assert c.task.decide.__self__ is new.plane  # the running level uses the new plane
    # back to the first gains: the same loop, the same model (from the build cache)
    assert c.set_options(from_dict(SwitchOptions, FAST))
    assert c.model_provenance() == before and c.switching is old


def test_level_switches_only_after_the_lockout(controller: SwitchController, world: World) -> None:
    t = controller.task
    always = SwitchingPolicy(t.fmap, lambda z: True, 0.05, 0.1, 0.3, -np.eye(4))
    q = np.array(controller.reference_qpos)
    cmds, sides = [], []
    for k in range(1000):
        cmds.append(float(always.compute(EstimatedState(k * 0.001, q, np.zeros(world.nv), None))[0]))
        sides.append(always.side)
    assert always.switches == 3  # at 0.3, 0.6 and 0.9 s: never inside a transition
    assert cmds[99] == pytest.approx(0.05) and cmds[299] == pytest.approx(0.05)
    assert cmds[400] == pytest.approx(-0.05) and cmds[350] == pytest.approx(transition_command(0.05, 1, -1, 0.051, 0.1))
    assert max(abs(c) for c in cmds) <= 0.05 + 1e-15
    assert np.array_equal(always.internal_state(), [always.side, always.from_side, always.tau])


def test_cli_switching_json(capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.cli import main

    check = ["--set", "hybrid.check_samples=2"]
    assert main(["switching", "bongo", "--json", *check, *(x for s in FAST_SET for x in ("--set", s))]) == 0
    out = json.loads(capsys.readouterr().out)
    # the transition model predicts starts at rest like its own samples, and misses the
    # chained ones (the base policy still moving from the previous transition) by far more
    tc = out["transition"]["check"]
    assert tc["samples"] == 2 and max(tc["held_out_rms"][:2]) < 2e-4
    assert tc["chained_rms"][0] > 10 * tc["held_out_rms"][0]
    scan = out["viable_by_uncertainty"]
    assert scan["1"] == out["viability"]["viable_cells"] and set(scan) >= {"1", "0.03"}
    assert out["grid"]["cells"] == [11, 11, 11, 11]
    assert set(out["table_6_1"]["ours"]) == {"X", "Y", "Z", "W", "rho", "switch_side"}
    assert out["table_6_1"]["ours"]["Y"] == pytest.approx(1.0)
    assert out["dp"]["iterations"] >= 1 and 0.0 <= out["viability"]["viable_fraction"] <= 1.0
    fb = out["wait_feedback"]  # the deterministic reference: a wait feedback stabilises the orbit
    assert fb["open_radius"] > 1.0 > fb["radius"]
    u = out["unstable_coordinate"]
    assert 2.0 < u["rate_per_s"] < 4.0 and u["u_star"] > 0
    assert main(["switching", "bongo", *(x for s in FAST_SET for x in ("--set", s))]) == 0
    assert "Table 6.1" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["switching", "seesaw"], "bongo task"),
        (["switching", "bongo", "--set", "dp.cells=1"], "dp.cells"),
        (["switching", "bongo", "--figure", ""], "--figure is empty"),
        (["switching", "bongo", "--figure", "x.txt"], "must end in .png"),
        (["switching", "bongo", "--figure", "/proc/x.png"], "not writable"),
        (["switching", "bongo", "--figure", "/nonexistent/x.png"], "does not exist"),
    ],
)
def test_cli_switching_bad_input(argv: list[str], text: str, capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1


def test_build_without_a_level(world: World) -> None:
    m = build_switching_model(world, from_dict(SwitchOptions, FAST))
    assert m.summary()["grid"]["cells"] == [11] * 4


@pytest.mark.parametrize(("landing", "opens"), [(1.03, False), (0.9, True), (0.5, True)])
def test_switch_window_ends_and_rest(landing: float, opens: bool) -> None:
    from ipcontrol.experiments.switching import switch_window

    u_star = 0.0113
    w = switch_window({"u_star": u_star, "u_after_transition_from_rest": landing * u_star})
    growth = w["growth"]
    lo, hi = w["window_over_u_star"]
    assert growth == pytest.approx(1.0 + landing)
    # a switch at hi lands at u* (the pose can no longer hold it); at lo it lands at -lo
    assert growth * hi + (growth - 1.0) == pytest.approx(1.0)
    assert growth * lo + (growth - 1.0) == pytest.approx(-lo)
    assert w["window_contains_rest"] is opens
    # the window is where both hold, on a fine sweep of switch points
    us = np.linspace(-1.0, 1.0, 20001)
    land = growth * us + (growth - 1.0)
    inside = (land < 1.0) & (land > -us)
    assert us[inside].min() == pytest.approx(lo, abs=2e-4) and us[inside].max() == pytest.approx(hi, abs=2e-4)


def test_window_item_configs_and_bad_item(capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.experiments.switching import WINDOW_VARIANTS, main, switch_configs

    runs = switch_configs("w")
    assert [label for label, _ in runs] == [" ".join(v) for v in WINDOW_VARIANTS[1:]]
    opts = [from_dict(SwitchOptions, dict(cfg.controller_options or {})) for _, cfg in runs]
    assert all(cfg.controller == "switch" and cfg.seed == 0 for _, cfg in runs)
    assert [o.base.gains.Ks for o in opts] == [0.83, 0.67, 1.0, 1.0]
    assert [o.base.gains.Kp for o in opts] == [10.0, 10.0, 20.0, 10.0]
    assert [o.switch.ramp_s for o in opts] == [0.1, 0.1, 0.1, 0.05]
    tried = switch_configs("t")
    assert [cfg.estimator for _, cfg in tried] == ["truth", "sensors", "truth", "sensors"]
    topts = [from_dict(SwitchOptions, dict(cfg.controller_options or {})) for _, cfg in tried]
    assert [o.switch.transition_s for o in topts] == [0.3, 0.15, 0.15, 0.3]
    assert [o.switch.amplitude for o in topts] == [0.05, 0.05, 0.05, 0.15]
    assert tried[2][0] == "switch.transition_s=0.15 switch.ramp_s=0.05 base.gains.Kp=20 --estimator truth"
    with pytest.raises(SystemExit) as exc:
        main(["x"])
    assert exc.value.code == 2 and "unknown item 'x' (valid: n, a, b, c, e, w, t)" in capsys.readouterr().err
