"""``ipcontrol calibrate``: options, output files, JSON, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ipcontrol.cli import main


def test_foot_load_writes_its_folder_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal"
    assert main(["calibrate", "foot-load", "--seed", "3", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    groups = doc["foot-load"]["groups"]
    for g in groups.values():
        assert {"error", "tolerance", "unit"} <= set(g)
        assert g["error"] <= g["tolerance"]
    names = {p.name for p in out.iterdir()}
    assert {"foot-load.json", "foot-load.png", "foot-load_left_sweep.parquet"} <= names
    fit = json.loads((out / "foot-load.json").read_text())
    assert fit["seed"] == 3 and fit["options"]["ridge"] == pytest.approx(1e-6)


def test_table_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "foot-load", "--set", "samples=20"]) == 0
    out = capsys.readouterr().out
    assert "left_wrench_error" in out and "tolerance" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["calibrate", "nope"], "unknown procedure 'nope'"),
        (["calibrate", "kinematic", "--set", "bogus=1"], "unknown option"),
        (["calibrate", "kinematic", "--set", "scale_error=-1"], "out of range"),
        (["calibrate", "all", "--set", "scale_error=0.1"], "PROCEDURE.KEY=VALUE"),
        (["calibrate", "kinematic", "--set", "accelerometers=some"], "accelerometers"),
        (["run", "stand", "--calibration-from", "no-such-folder"], "'nominal' or a folder"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_run_rejects_a_missing_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "bongo", "--model-from", str(tmp_path), "--out", str(tmp_path / "run")]) == 2
    assert "identified model" in capsys.readouterr().err


def test_every_option_is_documented() -> None:
    from ipcontrol.experiments.calibration import PROCEDURES
    from ipcontrol.options import describe

    text = (Path(__file__).resolve().parents[1] / "docs" / "calibration.md").read_text()
    for cls, _ in PROCEDURES.values():
        for info in describe(cls):
            assert f"`{info.key}`" in text, info.key
