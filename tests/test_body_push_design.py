"""The body-push design of the ``rhc`` controller (docs/body_pushes.md) and the
``--set`` option of the §6.3 items (``python -m ipcontrol.experiments.bongo``)."""

from __future__ import annotations

import re

import pytest

from ipcontrol.errors import InvalidChoice
from ipcontrol.experiments import bongo
from ipcontrol.experiments.push_envelope import BODY_PUSH_RECIPE
from ipcontrol.options import InvalidOption, apply_overrides
from ipcontrol.tasks.bongo.options import BongoOptions


def test_the_recipe_is_valid_and_differs_from_the_defaults() -> None:
    opts = apply_overrides(BongoOptions(), list(BODY_PUSH_RECIPE))
    assert opts.rhc.action_bound == 0.2 and opts.base.gains.Kp == 20.0
    assert opts.action_bounds == (0.2, 0.04) and opts.n_actions == 2
    assert BongoOptions().rhc.action_bound == 0.1 and BongoOptions().n_actions == 1  # defaults unchanged


def test_set_options_nest_and_reach_every_trial_of_an_item() -> None:
    options = bongo.set_options(BODY_PUSH_RECIPE)
    assert options == {
        "rhc": {"action_bound": 0.2, "second_action_bound": 0.04},
        "base": {"gains": {"Kp": 20}},
        "task_model": {"second_action": "com_shift"},
    }
    a = dict(bongo.item_configs("a", design=options))
    assert len(a) == len(bongo.item_configs("a"))
    for label, cfg in a.items():
        assert cfg.controller_options["rhc"] == options["rhc"], label
        assert cfg.controller_options["base"]["gains"]["Kp"] == 20, label
    assert a["push 50 N + 1 cm, no observer, seed 0"].controller_options["observer"] == {"kind": "none"}
    b = dict(bongo.item_configs("b", design=options))
    assert b["nominal"].controller_options == options
    # item b's gain scales multiply the design's gains (Kp 20, Ks 1), not the defaults'
    gains = {label: b[label].controller_options["base"]["gains"] for label in ("kp x2", "kp x0.5", "kd x2", "kd x0.5")}
    assert gains["kp x2"] == pytest.approx({"Kp": 40.0, "Ks": 2**-0.5})
    assert gains["kp x0.5"] == pytest.approx({"Kp": 10.0, "Ks": 2**0.5})
    assert gains["kd x2"] == pytest.approx({"Kp": 20.0, "Ks": 2.0})
    assert gains["kd x0.5"] == pytest.approx({"Kp": 20.0, "Ks": 0.5})
    assert all(b[label].controller_options["task_model"] == options["task_model"] for label in gains)


@pytest.mark.parametrize(
    ("text", "match"),
    [("rhc.bogus=1", r"rhc\.bogus.*valid keys"), ("rhc.action_bound=-1", "out of range"), ("rhc.horizon", "KEY=VALUE")],
)
def test_set_options_name_the_bad_key_or_value(text: str, match: str) -> None:
    with pytest.raises(InvalidOption, match=match):
        bongo.set_options([text])


def test_set_is_refused_for_items_that_are_not_option_changes() -> None:
    with pytest.raises(InvalidChoice, match="item with --set"):
        bongo.run_item("g", options={"rhc": {"action_bound": 0.2}})
    with pytest.raises(InvalidChoice, match="item with --set"):
        bongo.item_configs("g", design={"rhc": {"action_bound": 0.2}})


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["g", "--set", "rhc.action_bound=0.2", "--name", "x"], "applies to items a, b, c, d, f, s"),
        (["s", "--joint-velocity-cutoff", "40", "--name", "x"], "applies to items a, b, c, d, f, not to item s"),
        (["a", "--set", "rhc.action_bound=0.2"], "go together"),
        (["a", "--set", "rhc.bogus=1", "--name", "x"], r"rhc\.bogus"),
        (["a", "--set", "rhc.action_bound=0.2", "--name", "a/b"], "--name"),
    ],
)
def test_cli_rejects_bad_set_with_exit_2(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        bongo.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert re.search(match, err), err
    assert "Traceback" not in err


@pytest.mark.slow
def test_the_recipe_survives_a_10_newton_second_torso_push_the_defaults_do_not() -> None:
    """Seed 0, ideal plant: a 66.7 N, 0.15 s torso push at 1 s (10 N·s), 8 s trial.  The
    defaults lose the board (``board_touched_floor`` at 2.09 s, docs/body_pushes.md);
    the recipe balances, the roller on its way back: within 5 cm of the centre at 8 s
    and less than 0.6 of its offset at 5 s (it was 7.4 cm at 5 s, 3.2 cm at 8 s)."""
    import numpy as np

    from ipcontrol.experiments import run_trial
    from ipcontrol.sim.config import Push

    push = (Push("torso", 66.7, 1.0, 0.15),)
    default = run_trial(bongo.config("ideal", 0, 4.0, pushes=push)).summary  # falls at 2.09 s
    assert not default["balanced"] and default["failure"] == "board_touched_floor", default
    result = run_trial(
        bongo.config("ideal", 0, 8.0, pushes=push, controller_options=bongo.set_options(BODY_PUSH_RECIPE))
    )
    assert result.summary["balanced"], result.summary
    roller = np.asarray(result.trace["roller.x"])
    time = np.asarray(result.trace["time"])
    at5 = float(np.interp(5.0, time, roller))
    assert abs(roller[-1]) < 0.05 and abs(roller[-1]) < 0.6 * abs(at5) and np.max(np.abs(roller)) < 0.2


def test_the_rest_screen_sees_kp20_blow_up_the_contact_base_loop() -> None:
    """Item ``s`` on the contact plant, mass draws 100 and 104: the base loop at rest stays
    calm with the defaults (peaks 2.35, 0.60 rad/s measured) and blows up with Kp 20 at
    the defaults' damping ratio (153, 159 rad/s; the bound is 50)."""
    res = bongo.rest_screen("contact", {"base": {"gains": {"Kp": 20}}}, seeds=(100, 104))
    assert res["defaults"]["blew_up"] == []
    assert all(0.1 < v < 5 for v in res["defaults"]["peak_joint_speed"].values())
    assert res["design"]["blew_up"], res["design"]["peak_joint_speed"]
    assert res["options"] == {"base": {"gains": {"Kp": 20}}} and res["duration_s"] == 0.3


def test_item_c_designs_take_set_options_under_their_own() -> None:
    """``c --design NAME --set ...``: every trial carries the --set options, the design's
    own (the two-level cascade's damper off) on top, with the trial's mass errors."""
    options = bongo.set_options(BODY_PUSH_RECIPE)
    runs = bongo.design_configs("two_level", "tune", "contact", ("controller",), {**options, "damper": {"gain": 0.5}})
    assert [label for label, _ in runs] == [f"controller seed {s}" for s in bongo.TUNE_SEEDS]
    for _, cfg in runs:
        assert cfg.controller_options["rhc"] == options["rhc"]
        assert cfg.controller_options["base"] == {"gains": {"Kp": 20}}
        assert cfg.controller_options["damper"] == {"gain": 0.0}  # the design's own wins
        assert cfg.mass_error == 0.25 and cfg.mass_error_scope == "controller"
    assert bongo.design_configs("default")[0][1].controller_options == {}
