"""The command line with the real trial runner: short trials in process, and the
installed ``ipcontrol`` entry point in a subprocess (offscreen video included)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from ipcontrol import cli
from ipcontrol.controllers import controller_options
from ipcontrol.experiments import read_config, read_summary, read_trace
from ipcontrol.options import to_dict
from ipcontrol.sim import FAILURE_REASONS, SUMMARY_KEYS, Push, TrialConfig
from ipcontrol.world import ACTUATED_JOINTS, World

ENTRY_POINT = Path(sys.executable).with_name("ipcontrol")
TIMING_KEYS = {"control_tick_us_median", "control_tick_us_p99", "control_tick_overruns", "realtime_factor", "wall_s"}


def _untimed(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without what the wall clock decides (the timings, the deadline overruns)."""
    out = {k: v for k, v in summary.items() if k not in TIMING_KEYS}
    out["faults"] = {k: v for k, v in out["faults"].items() if k != "deadline_overrun"}
    return out


EXPECTED_COLUMNS = [
    "time",
    "board.angle",
    "board.rate",
    "roller.x",
    "roller.xdot",
    "com.x",
    "com.y",
    "com.z",
    "cop.left.x",
    "cop.right.x",
    "cop_margin.left",
    "cop_margin.right",
    "force.left.z",
    "force.right.z",
    *(f"tau.{j}" for j in ACTUATED_JOINTS),
]


def _cli(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ENTRY_POINT), *args], capture_output=True, text=True, timeout=120, env=env, check=False)


def test_run_real_trial(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bongo"
    argv = ["run", "bongo", "--duration", "0.3", "--seed", "2", "--push", "roller:10:0.1:0.05", "--out", str(out)]
    assert cli.main(argv) == 0
    config = read_config(out / "config.toml")
    assert config.task == "bongo" and config.duration_s == 0.3 and config.seed == 2
    assert config.pushes == (Push("roller", 10.0, 0.1, 0.05),)
    summary = read_summary(out / "summary.json")
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["failure"] is None or summary["failure"] in FAILURE_REASONS
    table = pq.read_table(out / "trace.parquet")
    assert all(str(t) == "double" for t in table.schema.types)
    missing = [c for c in EXPECTED_COLUMNS if c not in table.column_names]
    assert not missing
    nq = World.load("bongo").nq
    assert all(f"qpos.{i}" in table.column_names for i in range(nq))  # enough to replay a video
    assert table.num_rows >= 300
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["board.png", "cop.png", "positions.png", "torques.png"]
    printed = capsys.readouterr().out
    assert "bongo · pd · ideal · seed 2" in printed and f"wrote {out}" in printed


def test_config_reruns_the_trial_exactly(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    argv = ["run", "seesaw", "--plant", "contact", "--duration", "0.2", "--seed", "11", "--mass-error", "0.1"]
    assert (
        cli.main([*argv, "--push", "pelvis:-30:0.05:0.05", "--delay", "joint_pos=2", "--out", str(a), "--no-plots"])
        == 0
    )
    assert cli.main(["run", "--config", str(a / "config.toml"), "--out", str(b), "--no-plots", "--quiet"]) == 0
    assert read_config(a) == read_config(b)
    assert read_trace(a / "trace.parquet").equals(read_trace(b / "trace.parquet"))
    sa, sb = read_summary(a / "summary.json"), read_summary(b / "summary.json")
    assert _untimed(sa) == _untimed(sb)


def test_written_config_is_the_resolved_config(tmp_path: Path) -> None:
    out = tmp_path / "t"
    assert cli.main(["run", "stand", "--duration", "0.1", "--out", str(out), "--no-plots", "--quiet"]) == 0
    # the controller's options are recorded resolved (every key, its value)
    pd_defaults = to_dict(controller_options("pd")())
    assert pd_defaults  # the pd controller has options to record
    assert read_config(out) == TrialConfig(task="stand", duration_s=0.1, controller_options=pd_defaults)


# ---------------------------------------------------------------------- the installed entry point
def test_entry_point_rejects_bad_input_in_one_line(tmp_path: Path) -> None:
    assert ENTRY_POINT.is_file(), ENTRY_POINT
    proc = _cli(["run", "nope", "--out", str(tmp_path / "o")])
    assert proc.returncode == 2
    assert proc.stderr == "ipcontrol run: error: unknown task 'nope'; valid choices: stand, seesaw, bongo\n"
    assert proc.stdout == ""
    assert not (tmp_path / "o").exists()


def test_entry_point_renders_a_video(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = tmp_path / "v"
    proc = _cli(["run", "bongo", "--duration", "0.2", "--video", "--no-plots", "--out", str(out)], env)
    if proc.returncode == 2 and "cannot render video" in proc.stderr:
        pytest.skip(f"no offscreen OpenGL here: {proc.stderr.strip()}")
    assert proc.returncode == 0, proc.stderr
    import imageio.v3 as iio

    frames = iio.imread(out / "video.mp4")
    assert frames.shape == (7, 360, 640, 3)  # 0.2 s at 30 fps, first and last frame included
    assert frames.std() > 5  # not a blank image
    assert "video.mp4" in proc.stdout


def test_entry_point_without_gl_fails_in_one_line(tmp_path: Path) -> None:
    # MuJoCo's OSMesa backend refuses to load when PyOpenGL is told to use EGL: no context.
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "egl"}
    out = tmp_path / "v"
    proc = _cli(["run", "stand", "--duration", "0.1", "--video", "--out", str(out)], env)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(
        "ipcontrol run: error: cannot render video: no offscreen OpenGL context (MUJOCO_GL=osmesa"
    )
    assert not out.exists()


def test_entry_point_progress_bar_only_on_a_terminal(tmp_path: Path) -> None:
    proc = _cli(["run", "stand", "--duration", "0.1", "--no-plots", "--out", str(tmp_path / "p")])
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # not a terminal: no progress bar to clutter logs
    assert np.isfinite(read_summary(tmp_path / "p" / "summary.json")["duration_s"])
