"""The seesaw scenarios of thesis §6.1 (short versions; the full runs are
``python -m ipcontrol.experiments.seesaw S1..S5``, results committed under
benchmarks/results/ and docs/figures/)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cli import build_parser, main, resolve_config
from ipcontrol.errors import InvalidChoice
from ipcontrol.experiments.seesaw import SCENARIOS, dominance, run_scenario, scenario_config
from ipcontrol.tasks.seesaw import TROUBLES
from ipcontrol.tasks.seesaw.options import S1, S23, mixing_options
from ipcontrol.tasks.seesaw.scenarios import default_scenario

UMBILICAL_N = TROUBLES.umbilical_n
START_ANGLE_RAD = TROUBLES.start_angle_rad
ANKLE_ZERO_OFFSET_RAD = TROUBLES.ankle_zero_offset_rad


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_has_the_hardware_troubles(scenario: str) -> None:
    cfg = scenario_config(scenario, "contact")
    assert cfg.controller == "mixing" and cfg.task == "seesaw" and cfg.plant == "contact"
    assert cfg.umbilical_n == UMBILICAL_N
    assert cfg.mass_error > 0
    assert cfg.initial_board_angle_rad == START_ANGLE_RAD
    offsets = cfg.joint_zero_offsets_rad
    assert offsets == {"left_ankle_roll": ANKLE_ZERO_OFFSET_RAD, "right_ankle_roll": ANKLE_ZERO_OFFSET_RAD}
    cfg.validate()


def test_scenario_bad_names() -> None:
    with pytest.raises(InvalidChoice, match=r"unknown seesaw scenario 'S9'; valid choices: S1, S2, S3, S4, S5"):
        scenario_config("S9")
    with pytest.raises(InvalidChoice, match=r"unknown adaptation 'kalman'; valid choices: rhs_offset"):
        scenario_config("S4", disable=("kalman",))


def test_s4_hold_on_the_stop_with_all_adaptations() -> None:
    """1.5 s of the S4/S5 trial: umbilical, ankle offsets, mass error; the plank stays
    on its stop, no fallback, and the policy-dominance errors are ordered by weight."""
    cfg = scenario_config("S4", "ideal", duration_s=1.5)
    outcome, trace = run_scenario(cfg, "S4")
    assert outcome.balanced, outcome
    assert outcome.fallbacks == 0
    assert abs(outcome.final_board_angle_rad - START_ANGLE_RAD) < 3e-3
    d = dominance(trace)
    bal = d["balance: moment about desired CoP [N·m]"]["max"]
    post = d["posture: left ankle roll torque [N·m]"]["max"]
    assert bal < post  # weight 30 vs 1, both in N·m
    assert np.isfinite(d["contact: left foot moment about sole x [N·m]"]["max"])


def test_cli_seesaw_mixing_defaults_to_s1_and_takes_the_adaptations_to_disable() -> None:
    args = build_parser().parse_args(
        ["run", "seesaw", "--controller", "mixing", "--set", 'adaptation.disable=["com_kalman", "rhs_offset"]']
    )
    cfg = resolve_config(args)
    assert cfg.controller_options["com"]["target"] == "shift"
    assert cfg.controller_options["adaptation"]["disable"] == ["com_kalman", "rhs_offset"]
    assert cfg.umbilical_n == UMBILICAL_N and cfg.initial_board_angle_rad == START_ANGLE_RAD


def test_cli_set_wins_over_the_scenario_settings() -> None:
    args = build_parser().parse_args(["run", "seesaw", "--controller", "mixing", "--set", "weights.posture=2"])
    cfg = resolve_config(args)
    assert S1["weights.posture"] != 2.0
    assert cfg.controller_options["weights"]["posture"] == 2.0
    assert cfg.controller_options["weights"]["board"] == S1["weights.board"]


def test_cli_disable_adaptation_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "seesaw", "--controller", "mixing", "--set", 'adaptation.disable=["nope"]']) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "ipcontrol run: error: option adaptation.disable: 'nope' is not valid; valid: rhs_offset, inertia_offset, "
        "offdiag_scale, contact_integrator, com_offset, com_error_model, com_kalman"
    )


def test_scenario_settings_are_valid_keys_and_differ_from_the_defaults() -> None:
    """Every setting of every scenario is a key of MixingOptions (mixing_options
    applies it); S1-S3 change the defaults, S4 and S5 run them."""
    from ipcontrol.options import to_dict
    from ipcontrol.policies.mixing import MixingOptions

    default = to_dict(MixingOptions())
    for name in SCENARIOS:
        opts = to_dict(mixing_options(name))
        assert (opts == default) == (name in ("S4", "S5"))
    s1 = mixing_options("S1")
    assert s1.seesaw.crossing.speed_m_s == 0.01 and s1.com.target == "shift"
    s23 = mixing_options("S2")
    assert s23.seesaw.hand.detect_nm == S23["seesaw.hand.detect_nm"] and s23.com.shift_to_m == -0.02
    # a setting the user gave is kept
    kept = mixing_options("S2", s1, keep={"com.shift_to_m"})
    assert kept.com.shift_to_m is None and kept.seesaw.hand.detect_nm == 4.0
    assert default_scenario(True) == "S2" and default_scenario(False) == "S1"


def test_mixing_defaults_keep_the_options_a_config_sets() -> None:
    from ipcontrol.experiments.seesaw import mixing_defaults
    from ipcontrol.sim.config import Hold, default_config

    cfg = default_config("seesaw", controller="mixing", controller_options={"com": {"shift_to_m": 0.01}})
    held = mixing_defaults(cfg.replace(holds=(Hold("board", -0.09, 5.0, 0.5, 1.5),)))
    opts = held.controller_options
    assert opts["com"]["shift_to_m"] == 0.01  # given: kept
    assert opts["com"]["shift_duration_s"] == S23["com.shift_duration_s"]  # S2/S3's (a hand on the plank)
    assert opts["seesaw"]["hand"]["detect_nm"] == S23["seesaw.hand.detect_nm"]
    plain = mixing_defaults(default_config("seesaw", controller="mixing"))
    assert plain.controller_options["com"]["shift_duration_s"] == S1["com.shift_duration_s"]
    assert plain.umbilical_n == UMBILICAL_N and plain.mass_error == TROUBLES.mass_error
