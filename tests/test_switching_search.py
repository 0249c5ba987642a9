"""The switch controller's given plane, its start fraction and the plane search (§6.3.1)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments import switching_search as ss
from ipcontrol.options import InvalidOption, apply_overrides, from_dict
from ipcontrol.policies.switching.level import SwitchingPolicy
from ipcontrol.tasks.bongo.switch import SwitchController, decision_plane, given_plane
from ipcontrol.tasks.bongo.switch_options import SwitchOptions
from ipcontrol.world import World

FAST: dict[str, Any] = {"hybrid": {"samples": 10}, "dp": {"cells": 11, "max_wait_s": 0.4}}


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


@pytest.fixture(scope="module")
def controller(world: World) -> SwitchController:
    return SwitchController(world, from_dict(SwitchOptions, FAST))


def _commands(level: SwitchingPolicy, q: np.ndarray, nv: int, ticks: int) -> list[float]:
    return [float(level.compute(EstimatedState(k * 0.001, q, np.zeros(nv), None))[0]) for k in range(ticks)]


def test_start_fraction_ramps_onto_kappa_then_full_switches(controller: SwitchController, world: World) -> None:
    fmap, q = controller.task.fmap, np.array(controller.reference_qpos)
    never = SwitchingPolicy(fmap, lambda z: False, 0.05, 0.1, 0.3, -np.eye(4), start_fraction=0.3)
    cmds = _commands(never, q, world.nv, 400)
    assert cmds[99] == pytest.approx(0.015) and cmds[399] == pytest.approx(0.015) and never.switches == 0
    assert max(cmds) <= 0.015 + 1e-15
    always = SwitchingPolicy(fmap, lambda z: True, 0.05, 0.1, 0.3, -np.eye(4), start_fraction=0.3)
    cmds = _commands(always, q, world.nv, 1000)
    assert always.switches == 3  # at 0.3, 0.6, 0.9 s
    assert cmds[299] == pytest.approx(0.015)  # the start's pose, κ·a
    assert always.internal_state()[1] == pytest.approx(1.0)  # the last transition started from the full +a
    assert cmds[300] < 0.015 and cmds[450] == pytest.approx(-0.05) and cmds[750] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="start_fraction"):
        SwitchingPolicy(fmap, lambda z: True, 0.05, 0.1, 0.3, -np.eye(4), start_fraction=0.0)


def test_given_plane_switches_where_the_sum_is_below_rho() -> None:
    scale = np.array([2.0, 1.0, 10.0, 5.0])
    p = given_plane((0.5, 1.0, 0.0, 2.0), 0.3, scale)
    # 0.5 * 0.2/2 + 0.1 + 0 + 2 * 0.5/5 = 0.35 > 0.3: wait; with x2 = 0: 0.25 <= 0.3: switch
    assert not p.switch(np.array([0.2, 0.1, 7.0, 0.5]))
    assert p.switch(np.array([0.2, 0.0, 7.0, 0.5]))
    assert p.value(np.array([0.2, 0.0, 7.0, 0.5])) == pytest.approx(0.05)


def test_level_only_options_keep_the_model_and_pick_the_plane(controller: SwitchController, world: World) -> None:
    opt = controller.options
    given = apply_overrides(
        opt,
        [
            "switch.plane=given",
            "switch.plane_coef=[0.5, 1, 0.2, 3]",
            "switch.plane_rho=1.5",
            "switch.start_fraction=0.3",
        ],
    )
    c = SwitchController(world, given)
    assert c.switching is controller.switching  # the same build, from the cache: no rebuild
    assert c.model_provenance() == controller.model_provenance()
    assert c.task.start_fraction == 0.3
    p = decision_plane(given, c.switching)
    assert p is not None and c.task.decide.__self__ is c.plane
    np.testing.assert_allclose(p.w, [-0.5, -1.0, -0.2, -3.0])
    np.testing.assert_allclose(p.scale, c.switching.half_widths)
    assert decision_plane(opt, controller.switching) is controller.switching.plane


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"switch": {"plane": "svm"}}, "switch.plane"),
        ({"switch": {"plane_coef": [1.0, 1.0, 0.0]}}, "switch.plane_coef"),
        ({"switch": {"start_fraction": 0.0}}, "switch.start_fraction"),
        ({"switch": {"start_fraction": 1.5}}, "switch.start_fraction"),
    ],
)
def test_bad_plane_options_name_the_key(data: dict[str, Any], key: str) -> None:
    with pytest.raises(InvalidOption, match=key.replace(".", r"\.")):
        from_dict(SwitchOptions, data)


def test_search_points_round_trip(controller: SwitchController) -> None:
    dp = controller.switching.plane
    assert dp is not None
    X, W, Z, rho = ss.dp_plane_params(dp)
    back = given_plane((X, 1.0, W, Z), rho, dp.scale)
    cells = controller.switching.grid.centers()[::7]
    assert np.array_equal(back.value(cells) >= 0, dp.value(cells) >= 0)
    point = (0.6, 0.1, 0.17, 0.3, 1.7)
    assert ss.clip(point)[4] == 1.0 and ss.clip((0, 0, 0, 0, -1))[4] == ss.KAPPA_RANGE[0]
    sets = ss.set_recipe(point).split("--set ")[1:]
    via_cli = apply_overrides(SwitchOptions(), [s.strip().strip("'") for s in sets])
    assert via_cli == from_dict(SwitchOptions, ss.switch_options(point))
    unstable = ss.unstable_plane_params(controller.switching)
    starts = ss.starts((X, W, Z, rho), unstable)
    assert len(starts) == 6 and starts["thesis hand-tuned, kappa 1"] == (*ss.THESIS_HAND_TUNED, 1.0)
    # the unstable-mode plane passes through the orbit's switch point
    orbit_switch = np.asarray(controller.switching.orbit["switch"])
    plane = given_plane((unstable[0], 1.0, unstable[1], unstable[2]), unstable[3], dp.scale)
    assert plane.value(orbit_switch) == pytest.approx(0.0, abs=1e-9)
    ge = from_dict(SwitchOptions, ss.switch_options(point, "ge"))  # switch where the sum >= rho
    le = from_dict(SwitchOptions, ss.switch_options(point))
    assert ge.switch.plane_coef == tuple(-c for c in le.switch.plane_coef)
    assert ge.switch.plane_rho == -le.switch.plane_rho
    sets = ss.set_recipe(point, "ge").split("--set ")[1:]
    assert apply_overrides(SwitchOptions(), [s.strip().strip("'") for s in sets]) == ge
    with pytest.raises(ValueError, match="unknown switch side 'lt'"):
        ss.switch_options(point, "lt")
    cfg = ss.trial_config(point, 2, push=True)
    assert cfg.controller == "switch" and cfg.seed == 2 and len(cfg.pushes) == 1 and cfg.duration_s == 10.0


def test_search_budget_stops_before_a_trial(tmp_path: Any) -> None:
    search = ss.Search(tmp_path / "s.json", max_evals=0, budget_s=1e9, header={"x": 1})
    with pytest.raises(ss.Budget):
        search.evaluate((0.6, 0.0, 0.17, 0.3, 1.0), "start")
    assert search.result()["evaluations"] == 0


def test_search_cli_bad_evals(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        ss.main(["--evals", "0"])
    assert exc.value.code == 2 and "--evals must be >= 1, got 0" in capsys.readouterr().err


def test_evolution_strategy_climbs_and_stops_at_the_budget() -> None:
    target = np.array([0.7, 0.2, 0.5, 0.4, 0.3])

    class Quadratic(ss.Search):
        def evaluate(self, p: Any, phase: str, name: str = "") -> float:
            if len(self.evals) >= self.max_evals:
                raise ss.Budget
            q = ss.clip(p)
            v = -float(np.sum((np.array(q) - target) ** 2))
            self.evals.append({"phase": phase, "point": dict(zip(ss.PARAMS, q, strict=True)), "mean_survival_s": v})
            return v

    search = Quadratic(None, max_evals=64, budget_s=1e9, header={})
    x0 = np.array([0.6, 0.0, 0.17, 0.3, 1.0])
    start = search.evaluate(x0, "start")
    with pytest.raises(ss.Budget):
        ss.evolve(search, x0)
    assert len(search.evals) == 64
    assert search.best()["mean_survival_s"] > 0.5 * start  # closer to the target than the start
    assert all(ss.KAPPA_RANGE[0] <= e["point"]["kappa"] <= ss.KAPPA_RANGE[1] for e in search.evals)
