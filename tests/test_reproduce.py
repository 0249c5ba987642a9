"""`ipcontrol reproduce`: the experiment registry and its command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ipcontrol.cli import main
from ipcontrol.experiments.reproduce import experiments


def test_list_names_every_experiment(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    for name in experiments():
        assert name in out


def test_unknown_experiment_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "unknown experiment 'nope'; valid choices: " in err[0] and "umbilical" in err[0]


def test_quick_umbilical_writes_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "umbilical", "--quick", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["experiment"] == "umbilical" and results["quick"] is True
    rows = results["rows"]
    assert {r["plant"] for r in rows} == {"ideal", "contact"}
    for r in rows:  # the umbilical pushes the CoP away from the CoM, towards +x
        assert r["cop_minus_com_x_m"] > 0.005
    assert "CoP-CoM" in capsys.readouterr().out
