"""``ipcontrol model``: JSON output, tables, --list, and errors (exit 2, one line)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ipcontrol import cli


def test_default_is_the_fixed_body_bongo_model_with_board_tilt(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["model", "bongo", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("features", "actions", "interval_s", "A", "B", "eigenvalues", "eigenvectors", "build_s"):
        assert key in out
    assert out["features"] == ["roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate"]
    assert out["actions"] == ["board_tilt"] and out["interval_s"] == 0.2
    A = np.array(out["A"])
    lam = np.array([complex(re, im) for re, im in out["eigenvalues"]])
    np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(np.linalg.eigvals(A)), atol=1e-9)
    assert len(out["eigenvectors"]) == 4 and len(out["eigenvectors"][0]) == 4
    assert out["build_s"] > 0


def test_tables_and_options(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["model", "seesaw", "--features", "board.angle,board.angle_rate", "--actions", "mode.1", "--interval", "0.1"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "interval 0.1 s" in out and "board.angle_rate" in out and "eigenvalue" in out
    assert "mode.1" in out


def test_contact_plant_and_open_plant(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["model", "bongo", "--plant", "contact", "--interval", "0.05", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "contact" and np.all(np.isfinite(out["A"]))
    assert cli.main(["model", "bongo", "--policy", "none", "--interval", "0.05", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["action_kind"] == "torque"


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["model", "bongo", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("fixed_body", "free_body", "two_link", "com_rel_roller.x", "board.angle", "board_tilt", "left_knee"):
        assert name in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["model", "bongo", "--features", "roller.x,nope"], r"unknown feature .*'nope'; valid choices: fixed_body"),
        (["model", "bongo", "--actions", "wiggle"], r"unknown action .*'wiggle'; valid choices: board_tilt"),
        (["model", "moon"], r"unknown task 'moon'; valid choices: stand, seesaw, bongo"),
        (["model", "bongo", "--plant", "soft"], r"unknown plant 'soft'"),
        (["model", "bongo", "--interval", "0.0012"], r"not a whole number of steps"),
        (["model", "bongo", "--interval", "0.0003"], r"--interval: must be in \[0.001, 2\] s"),
        (["model", "bongo", "--interval", "nan"], r"--interval: must be in \[0.001, 2\] s"),
        (["model", "stand", "--features", "com.x,com.x,com.y"], r"given twice"),
        (["model", "bongo", "--features", "com.x,roller.x,com_rel_roller.x"], r"rank deficient"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], args: list[str], message: str) -> None:
    assert cli.main(args) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ipcontrol model: error: ")
    import re

    assert re.search(message, lines[0])


def test_the_base_pose_policy_closes_the_loop_too(capsys: pytest.CaptureFixture[str]) -> None:
    """With the base pose policy (issue 4) as the base policy, Table 3.2's pattern holds."""
    pytest.importorskip("ipcontrol.policies.base_pose.policy")
    assert cli.main(["model", "bongo", "--policy", "base", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["actions"] == ["command.0"] and out["action_kind"] == "command"
    kinds = sorted(out["mode_kinds"])
    assert kinds == ["stable oscillating", "stable oscillating", "stable real", "unstable real"]
    assert cli.main(["model", "bongo", "--policy", "base", "--actions", "command.3"]) == 2
    assert "valid choices: command.0" in capsys.readouterr().err
    assert cli.main(["model", "stand", "--policy", "base"]) == 2
    assert "bongo" in capsys.readouterr().err
