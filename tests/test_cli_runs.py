"""Working with runs from the command line: ``--trace-rate``, the summary line's
wording, the note on a controller that cannot balance a task by design, and
``ipcontrol model --out`` (the reduced model exported with its units)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.cli.run import format_summary, outcome_line
from ipcontrol.experiments import read_summary, read_trace
from ipcontrol.experiments.model_command import export_model
from ipcontrol.sim import SUMMARY_KEYS, Trace, TrialConfig, TrialResult
from ipcontrol.tasks.known_limits import KNOWN_LIMITS, known_limit


class Runner:
    """A trial of ``duration_s`` at the control rate whose columns count the ticks."""

    def __init__(self, **summary: Any) -> None:
        self.summary = summary
        self.calls = 0

    def __call__(self, config: TrialConfig, *, progress: bool = False) -> TrialResult:
        self.calls += 1
        n = round(config.duration_s * config.control_rate_hz) + 1
        cols = {"time": np.arange(n) / config.control_rate_hz, "tick": np.arange(n, dtype=float)}
        summary: dict[str, Any] = {k: None for k in SUMMARY_KEYS}
        summary.update(
            task=config.task, controller=config.controller, plant=config.plant, seed=config.seed, balanced=True
        )
        summary.update(duration_s=config.duration_s, **self.summary)
        return TrialResult(config, Trace(cols), summary)


# ---------------------------------------------------------------------- --trace-rate
@pytest.mark.parametrize(("rate", "step"), [(None, 1), ("1000", 1), ("100", 10), ("30.3030303030303", 33), ("7", None)])
def test_trace_rate_decimates_the_written_trace(tmp_path: Path, rate: str | None, step: int | None) -> None:
    out = tmp_path / "t"
    argv = ["run", "stand", "--duration", "0.5", "--no-plots", "--quiet", "--out", str(out)]
    if rate is not None:
        argv += ["--trace-rate", rate]
    code = cli.main(argv, run_trial=Runner())
    if step is None:  # 1000/7 is not a whole number of ticks
        assert code == 2 and not out.exists()
        return
    assert code == 0
    ticks = read_trace(out / "trace.parquet")["tick"]
    want = np.append(np.arange(0, 501, step), 500) if 500 % step else np.arange(0, 501, step)
    np.testing.assert_array_equal(ticks, want)  # every step-th tick, and the last
    summary = read_summary(out / "summary.json")
    assert summary.get("trace_rate_hz") == (None if step == 1 else 1000.0 / step)


def test_decimation_keeps_the_values_of_the_rows_it_keeps() -> None:
    rng = np.random.default_rng(3)
    trace = Trace({"time": np.arange(17) * 1e-3, "x": rng.standard_normal(17)})
    assert trace.decimated(1) is trace
    d = trace.decimated(5)
    np.testing.assert_array_equal(d["x"], trace["x"][[0, 5, 10, 15, 16]])
    np.testing.assert_array_equal(trace.decimated(4)["time"], trace["time"][[0, 4, 8, 12, 16]])
    np.testing.assert_array_equal(trace.decimated(10**30)["x"], trace["x"][[0, 16]])  # the first and the last
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="positive integer"):
            trace.decimated(bad)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- the summary line
@pytest.mark.parametrize(
    ("summary", "line"),
    [
        ({"balanced": True, "duration_s": 3.0}, "balanced for 3.0 s"),
        ({"balanced": True, "duration_s": 12.5}, "balanced for 12.5 s"),
        ({"balanced": True, "duration_s": 0.05}, "balanced for 0.05 s"),
        (
            {"balanced": False, "failure": "foot_slipped", "failure_time_s": 0.002, "duration_s": 2.0},
            "failed: foot_slipped at 0.002 s of 2 s",
        ),
        (
            {"balanced": False, "failure": "foot_rolled", "failure_time_s": 3.4567, "duration_s": 10.0},
            "failed: foot_rolled at 3.457 s of 10 s",
        ),
        ({"balanced": False, "failure": "fell"}, "failed: fell"),
        ({"balanced": True}, "balanced"),
    ],
)
def test_the_outcome_says_what_was_simulated(summary: dict[str, Any], line: str) -> None:
    assert outcome_line(summary) == line


def test_format_summary_head() -> None:
    summary = {"task": "stand", "controller": "pd", "plant": "ideal", "seed": 0, "balanced": True, "duration_s": 3}
    assert format_summary(summary).splitlines()[0] == "stand · pd · ideal · seed 0 — balanced for 3.0 s"


def test_a_controller_that_cannot_balance_a_task_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert known_limit("pd", "bongo") is not None and known_limit("pd", "stand") is None
    assert all(isinstance(k, tuple) and len(k) == 2 for k in KNOWN_LIMITS)
    runner = Runner(balanced=False, failure="foot_rolled", failure_time_s=0.1)
    assert (
        cli.main(["run", "bongo", "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "a")], run_trial=runner)
        == 0
    )
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("note: the stiff joint PD servo cannot balance the bongo-board by design")
    assert out[1] == "bongo · pd · ideal · seed 0 — failed: foot_rolled at 0.100 s of 0.2 s"
    assert (
        cli.main(["run", "stand", "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "b")], run_trial=Runner())
        == 0
    )
    assert not capsys.readouterr().out.startswith("note:")
    args = ["run", "bongo", "--duration", "0.2", "--no-plots", "--quiet", "--out", str(tmp_path / "c")]
    assert cli.main(args, run_trial=Runner()) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "c")  # --quiet: only the folder


# ---------------------------------------------------------------------- ipcontrol model --out
def test_model_export_npz_and_mat_carry_the_model_and_its_units(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import scipy.io

    mat = tmp_path / "m.mat"
    assert cli.main(["model", "stand", "--json", "--out", str(mat)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["feature_units"] == ["m", "m/s"] and summary["action_unit"] == "rad"
    m = scipy.io.loadmat(mat)
    np.testing.assert_array_equal(m["A"], np.asarray(summary["A"]))
    np.testing.assert_array_equal(m["B"], np.asarray(summary["B"]))
    assert [s.strip() for s in m["features"]] == ["com.x", "com.x_rate"]
    assert [s.strip() for s in m["feature_units"]] == ["m", "m/s"]
    assert float(m["interval_s"][0, 0]) == 0.2
    npz = export_model(summary, tmp_path / "m.npz")
    with np.load(npz) as z:
        np.testing.assert_array_equal(z["A"], np.asarray(summary["A"]))
        np.testing.assert_array_equal(z["x_hat_ref"], np.asarray(summary["x_hat_ref"]))
        assert list(z["actions"]) == ["mode.0"] and list(z["action_units"]) == ["rad"]
        lam = np.linalg.eigvals(z["A"])
        np.testing.assert_allclose(np.sort_complex(z["eigenvalues"]), np.sort_complex(lam), atol=1e-9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.mat", "m.npz"]  # no temporary files left


def test_model_tables_name_their_units(capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.experiments.model_command import _print_tables

    summary = {
        "task": "stand",
        "plant": "ideal",
        "system": "pd∘plant",
        "interval_s": 0.2,
        "build_s": 1.0,
        "rollouts": 7,
        "features": ["com.x", "com.x_rate"],
        "feature_units": ["m", "m/s"],
        "actions": ["mode.0"],
        "action_kind": "pose",
        "action_unit": "rad",
        "A": [[0.5, 0.1], [-3.0, 0.3]],
        "B": [[1e-5], [2e-5]],
        "eigenvalues": [[0.4, 0.7], [0.4, -0.7]],
        "eigenvectors": [[[0.1, 0.2], [1.0, 0.0]], [[0.1, -0.2], [1.0, 0.0]]],
        "mode_kinds": ["stable oscillating", "stable oscillating"],
    }
    import io

    stream = io.StringIO()
    _print_tables(summary, stream)
    text = stream.getvalue()
    assert "com.x [m]" in text and "com.x_rate [m/s]" in text and "mode.0 [rad]" in text
    assert "one step of 0.2 s" in text and "[unit of row i / rad]" in text
