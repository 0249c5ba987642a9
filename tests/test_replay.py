"""Replaying a recorded trial (``ipcontrol view RUN_DIR``): the player's state sequence
and the viewer loop, checked headlessly with a stand-in viewer."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.cli import view_run
from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.run_folder import read_run
from ipcontrol.reports.figures import Event
from ipcontrol.reports.replay import (
    KEY_COMMA,
    KEY_END,
    KEY_HOME,
    KEY_LEFT,
    KEY_PAGE_DOWN,
    KEY_PAGE_UP,
    KEY_PERIOD,
    KEY_RIGHT,
    KEY_SPACE,
    Replay,
    run_viewer,
    state_sequence,
)
from ipcontrol.sim import Trace
from ipcontrol.world import World


def _replay(n: int = 101, dt: float = 0.01) -> Replay:
    times = np.arange(n) * dt
    qpos = np.column_stack([times, -times])
    return Replay(times, qpos)


def test_play_pause_and_the_end() -> None:
    r = _replay()  # 1 s at 100 rows/s
    assert (r.index, r.playing, r.time) == (0, False, 0.0)
    assert r.advance(0.5) == 0  # paused: time does not move
    r.play()
    assert r.advance(0.25) == 25 and r.playing
    np.testing.assert_array_equal(r.state, [0.25, -0.25])
    r.pause()
    assert r.advance(1.0) == 25
    r.toggle()
    assert r.advance(10.0) == 100 and not r.playing and r.at_end  # stops at the last row
    r.play()  # from the end: starts again
    assert r.index == 0 and r.playing


def test_speed_and_scrubbing() -> None:
    r = _replay()
    r.speed = 0.5
    r.play()
    assert r.advance(0.2) == 10  # half speed
    r.faster()
    assert r.speed == 1.0
    r.faster(False)
    r.faster(False)
    assert r.speed == 0.25
    r.seek(0.734)
    assert r.index == 73  # the last row at or before the time
    r.seek(-5.0)
    assert r.index == 0
    r.seek(99.0)
    assert r.index == 100
    r.step(-3)
    assert r.index == 97 and not r.playing
    r.step(10)
    assert r.index == 100
    r.skip(-0.5)
    assert r.index == 50


def test_keys_drive_the_state_sequence() -> None:
    r = _replay()
    keys = [KEY_SPACE, None, None, KEY_SPACE, KEY_RIGHT, KEY_RIGHT, KEY_LEFT, KEY_PAGE_DOWN, KEY_PAGE_UP, KEY_END]
    keys += [KEY_HOME, KEY_PERIOD, KEY_SPACE, KEY_COMMA, 999]
    seq = state_sequence(r, keys, wall_dt=0.1)
    assert seq == [
        (10, True),  # play, 0.1 s
        (20, True),
        (30, True),
        (30, False),  # pause
        (31, False),  # one row forward
        (32, False),
        (31, False),  # one row back
        (100, False),  # a second forward from 0.31 s: clamped to the end
        (0, False),  # a second back from 1.0... 0.0 s
        (100, False),  # End
        (0, False),  # Home
        (0, False),  # faster (x2), paused
        (20, True),  # play at x2: 0.2 s per 0.1 s
        (30, True),  # slower (x1)
        (40, True),  # an unknown key changes nothing
    ]


def test_events_and_failure_in_the_status() -> None:
    r = Replay(
        np.arange(11) * 0.1,
        np.zeros((11, 1)),
        events=(Event("push", 0.2, 0.4, "push pelvis +20 N x"),),
        failure=(0.7, "foot_rolled"),
    )
    r.seek(0.3)
    assert r.status() == "t = 0.300 s of 1.000 s (row 4/11), paused, ×1; push pelvis +20 N x"
    r.seek(0.8)
    assert r.status().endswith("failed: foot_rolled at 0.700 s")
    r.seek(0.5)
    assert ";" not in r.status()


def test_bad_recordings() -> None:
    with pytest.raises(InvalidValue, match="no rows"):
        Replay(np.zeros(0), np.zeros((0, 3)))
    with pytest.raises(InvalidValue, match="qpos rows"):
        Replay(np.zeros(3), np.zeros((2, 3)))
    with pytest.raises(InvalidValue, match="qpos"):
        Replay.from_trace(Trace({"time": np.zeros(3)}), nq=2)
    with pytest.raises(InvalidValue, match="time"):
        Replay.from_trace(Trace({"qpos.0": np.zeros(3)}), nq=1)


# ---------------------------------------------------------------------- a recorded trial
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "stand-run"
    argv = ["run", "stand", "--duration", "0.3", "--push", "pelvis:30:0.1:0.1", "--out", str(out), "--no-plots"]
    assert cli.main([*argv, "--quiet"]) == 0
    return out


class FakeViewer:
    """A stand-in for ``mujoco.viewer.Handle``: runs for ``frames`` frames, records the
    positions shown at each ``sync`` and presses ``keys`` (frame → key code)."""

    def __init__(self, data: Any, on_key: Callable[[int], None], frames: int, keys: dict[int, int]) -> None:
        self.data, self.on_key, self.frames, self.keys = data, on_key, frames, keys
        self.shown: list[np.ndarray] = []
        self.texts: list[Any] = []
        self.closed = False

    def is_running(self) -> bool:
        if len(self.shown) in self.keys:
            self.on_key(self.keys.pop(len(self.shown)))
        return len(self.shown) < self.frames

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        yield

    def sync(self) -> None:
        self.shown.append(self.data.qpos.copy())

    def set_texts(self, texts: Any) -> None:
        self.texts.append(texts)

    def close(self) -> None:
        self.closed = True


def test_the_viewer_shows_the_recorded_rows(run_dir: Path) -> None:
    run = read_run(run_dir)
    world = World.load(run.config.task, run.config.plant, run.config.physics)
    replay = Replay.from_trace(run.trace, world.nq)
    data = world.new_data()
    viewers: list[FakeViewer] = []

    def open_viewer(model: Any, d: Any, on_key: Callable[[int], None]) -> FakeViewer:
        assert model is world.model and d is data
        viewers.append(FakeViewer(d, on_key, frames=6, keys={0: KEY_SPACE, 3: KEY_SPACE, 4: KEY_RIGHT}))
        return viewers[0]

    t = iter(np.arange(100) * 0.05)  # a wall clock ticking 50 ms per call
    frames = run_viewer(replay, world.model, data, open_viewer, clock=lambda: float(next(t)), sleep=lambda s: None)
    v = viewers[0]
    assert frames == 6 and v.closed and len(v.texts) == 6
    rows = [int(np.argmin(np.abs(replay.qpos - q).sum(axis=1))) for q in v.shown]
    for q, row in zip(v.shown, rows, strict=True):
        np.testing.assert_array_equal(q, replay.qpos[row])  # each frame is a recorded row, exactly
    times = [float(run.trace["time"][row]) for row in rows]
    # two clock reads per frame (100 ms of wall time per frame at x1) while playing
    assert times[0] == pytest.approx(0.05, abs=2e-3)
    assert np.all(np.diff(times[:3]) > 0.05)  # playing
    assert times[3] == times[2]  # paused on frame 3
    assert rows[4] == rows[3] + 1  # one row forward


def test_view_run_dir_without_display(
    run_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert view_run.is_run_argument(str(run_dir)) and not view_run.is_run_argument("stand")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(cli.sys, "platform", "linux")
    assert cli.main(["view", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0] and "ipcontrol render RUN_DIR" in err[0]


def test_view_run_dir_opens_the_viewer(run_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPLAY", ":99")
    opened: list[FakeViewer] = []

    def fake_passive(model: Any, data: Any, key_callback: Callable[[int], None]) -> FakeViewer:
        opened.append(FakeViewer(data, key_callback, frames=2, keys={}))
        return opened[-1]

    monkeypatch.setattr(view_run, "_launch_passive", fake_passive)
    assert cli.main(["view", str(run_dir)]) == 0
    assert len(opened) == 1 and len(opened[0].shown) == 2 and opened[0].closed


def test_view_bad_run_dirs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    for arg, expected in (
        (str(tmp_path / "empty"), "is not a trial folder: it lacks config.toml, trace.parquet, summary.json"),
        (str(tmp_path / "missing"), "does not exist"),
        ("nope", "unknown task 'nope'"),
    ):
        assert cli.main(["view", arg]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expected in err[0], err
