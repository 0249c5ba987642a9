"""Plots (what is plotted, apart from the drawing) and the video's pieces that need no GL."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from ipcontrol.errors import InvalidValue, IPControlError
from ipcontrol.reports import RenderingError, check_rendering, configure_gl_backend, plot_trial, trial_figures
from ipcontrol.reports import gl as gl_module
from ipcontrol.reports.figures import decimate, outcome_of, title_of
from ipcontrol.reports.video import frame_indices, qpos_matrix
from ipcontrol.sim import SUMMARY_KEYS, Trace
from ipcontrol.world import ACTUATED_JOINTS, World

PNG = b"\x89PNG\r\n\x1a\n"
MAIN = ("board.angle", "board.rate", "roller.x", "roller.xdot", "com.x", "com.y", "com.z")
FEET = ("cop_margin.left", "cop_margin.right", "force.left.z", "force.right.z")


def _trace(n: int = 200, columns: tuple[str, ...] = MAIN + FEET, torques: bool = True) -> Trace:
    t = np.arange(n) / 1000.0
    cols = {"time": t}
    for i, name in enumerate(columns):
        cols[name] = np.sin(t * (i + 1))
    if torques:
        for j in ACTUATED_JOINTS:
            cols[f"tau.{j}"] = np.cos(t)
    return Trace(cols)


def _summary(**extra: object) -> dict[str, object]:
    s: dict[str, object] = {k: None for k in SUMMARY_KEYS}
    s.update(task="bongo", controller="pd", plant="ideal", seed=2, balanced=True, failure=None)
    s.update(extra)
    return s


def test_trial_figures_full_trace() -> None:
    figs = trial_figures(_trace(), _summary())
    assert [f.name for f in figs] == ["board", "positions", "cop", "torques"]
    assert all(f.title == "bongo · pd · ideal · seed 2 — balanced" for f in figs)
    torques = figs[-1]
    plotted = [s.label for p in torques.panels for s in p.series]
    assert sorted(plotted) == sorted(ACTUATED_JOINTS)  # every joint, each once
    assert {p.ylabel for p in torques.panels} == {
        "left leg torque [N·m]",
        "right leg torque [N·m]",
        "arms torque [N·m]",
        "torso and neck torque [N·m]",
    }
    board = figs[0].panels[0].series[0]
    np.testing.assert_allclose(board.y, np.degrees(_trace()["board.angle"]))  # plotted in degrees
    cop = figs[2].panels[0]
    assert cop.hlines == (0.0,)  # the sole edge


def test_trial_figures_skip_missing_columns() -> None:
    figs = trial_figures(_trace(columns=("com.x", "com.z"), torques=False), _summary(task="stand"))
    assert [f.name for f in figs] == ["positions"]
    labels = [s.label for p in figs[0].panels for s in p.series]
    assert labels == ["CoM x", "CoM z - z(0)"]
    assert figs[0].panels[-1].series[0].y[0] == 0.0  # height change relative to the start
    assert trial_figures(Trace({}), _summary()) == []
    assert trial_figures(Trace({"time": np.zeros(0), "com.x": np.zeros(0)}), _summary()) == []


def test_failure_is_marked() -> None:
    summary = _summary(balanced=False, failure="foot_rolled", failure_time_s=0.125)
    figs = trial_figures(_trace(), summary)
    assert all(f.markers == ((0.125, "foot_rolled"),) for f in figs)
    assert outcome_of(summary) == "failed: foot_rolled at 0.125 s"
    assert title_of(summary).endswith("failed: foot_rolled at 0.125 s")


def test_decimate_bounds_length_and_keeps_extremes() -> None:
    x = np.arange(100_000) / 1000.0
    y = np.sin(x)
    y[54_321] = 7.0
    y[12_345] = -9.0
    dx, dy = decimate(x, y, max_points=1000)
    assert len(dx) <= 1000
    assert dy.max() == 7.0 and dy.min() == -9.0
    assert np.all(np.diff(dx) > 0)
    short_x, short_y = decimate(x[:10], y[:10], max_points=1000)
    assert np.array_equal(short_x, x[:10]) and np.array_equal(short_y, y[:10])  # short series as they are


def test_plot_trial_writes_pngs(tmp_path: Path) -> None:
    out = tmp_path / "plots"
    summary = _summary(balanced=False, failure="foot_lifted", failure_time_s=0.1)
    files = plot_trial(_trace(), summary, out)
    assert [f.name for f in files] == ["board.png", "positions.png", "cop.png", "torques.png"]
    for f in files:
        assert f.read_bytes().startswith(PNG)
    assert sorted(p.name for p in out.iterdir()) == sorted(f.name for f in files)  # no temporary files


def test_plot_trial_nothing_to_plot(tmp_path: Path) -> None:
    assert plot_trial(Trace({"time": np.arange(3.0)}), _summary(), tmp_path / "p") == []
    assert not (tmp_path / "p").exists()


# ---------------------------------------------------------------------- video pieces
def test_frame_indices_at_30_fps() -> None:
    times = np.arange(1001) / 1000.0  # 1 s at 1 kHz
    idx = frame_indices(times, 30)
    assert len(idx) == 31
    assert idx[0] == 0 and idx[1] == 33 and idx[-1] == 1000
    assert len(frame_indices(np.zeros(0))) == 0
    assert list(frame_indices(np.array([0.5]))) == [0]


def test_qpos_matrix_needs_every_coordinate() -> None:
    trace = Trace({"time": np.zeros(2), "qpos.0": np.ones(2), "qpos.1": np.zeros(2)})
    assert qpos_matrix(trace, 2).shape == (2, 2)
    with pytest.raises(InvalidValue, match="lacks 1 of the 3 qpos"):
        qpos_matrix(trace, 3)


def test_configure_gl_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    assert configure_gl_backend({"MUJOCO_GL": "osmesa"}) == "osmesa"  # an explicit choice is kept
    env: dict[str, str] = {}
    assert "mujoco" in sys.modules
    assert configure_gl_backend(env) is None and env == {}  # too late: MuJoCo has chosen
    monkeypatch.delitem(sys.modules, "mujoco")
    monkeypatch.setattr(sys, "platform", "linux")
    found = {"EGL": None, "OSMesa": "libOSMesa.so.8"}
    monkeypatch.setattr(gl_module.ctypes.util, "find_library", lambda name: found[name])
    assert configure_gl_backend(env) == "osmesa" and env == {"MUJOCO_GL": "osmesa"}
    found["EGL"] = "libEGL.so.1"
    env = {}
    assert configure_gl_backend(env) == "egl" and env == {"MUJOCO_GL": "egl"}
    found["EGL"] = found["OSMesa"] = None
    env = {}
    assert configure_gl_backend(env) is None and env == {}


def test_check_rendering_failure_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import mujoco

    def broken(*args: object, **kwargs: object) -> None:
        raise mujoco.FatalError("gladLoadGL error\nsecond line")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(RenderingError) as info:
        check_rendering(World.load("stand"))
    message = str(info.value)
    assert isinstance(info.value, IPControlError)
    assert "\n" not in message
    assert message.startswith("cannot render video:") and "gladLoadGL error second line" in message
    assert "MUJOCO_GL" in message
