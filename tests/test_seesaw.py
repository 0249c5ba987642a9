"""The seesaw scenarios of thesis §6.1 (short versions; the full runs are
``python -m ipcontrol.experiments.seesaw S1..S5``, results committed under
benchmarks/results/ and docs/figures/)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cli import build_parser, main, resolve_config
from ipcontrol.errors import InvalidChoice
from ipcontrol.experiments.seesaw import (
    ANKLE_ZERO_OFFSET_RAD,
    SCENARIOS,
    START_ANGLE_RAD,
    UMBILICAL_N,
    dominance,
    run_scenario,
    scenario_config,
)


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


def test_cli_seesaw_mixing_defaults_to_s1_and_takes_disable_adaptation() -> None:
    args = build_parser().parse_args(
        [
            "run",
            "seesaw",
            "--controller",
            "mixing",
            "--disable-adaptation",
            "com_kalman",
            "--disable-adaptation",
            "rhs_offset",
        ]
    )
    cfg = resolve_config(args)
    assert cfg.controller_options["com_target"] == "shift"
    assert cfg.controller_options["disable_adaptation"] == ["com_kalman", "rhs_offset"]
    assert cfg.umbilical_n == UMBILICAL_N and cfg.initial_board_angle_rad == START_ANGLE_RAD


def test_cli_disable_adaptation_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "seesaw", "--controller", "mixing", "--disable-adaptation", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "ipcontrol run: error: unknown adaptation 'nope'; valid choices: rhs_offset, inertia_offset, "
        "offdiag_scale, contact_integrator, com_offset, com_error_model, com_kalman"
    )
    assert main(["run", "stand", "--disable-adaptation", "rhs_offset"]) == 2
    assert "--disable-adaptation needs --controller mixing" in capsys.readouterr().err
