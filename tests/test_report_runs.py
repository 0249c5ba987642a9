"""Working with recorded trial folders: ``ipcontrol plot``, ``render`` and ``compare``
without simulating again, the plots' event markers and the video's overlay."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.experiments.run_folder import read_run
from ipcontrol.reports import video
from ipcontrol.reports.compare import ComparedRun, compare_figures, summary_table
from ipcontrol.reports.figures import Event, events_of, trial_figures
from ipcontrol.sim import Push, Trace, TrialConfig
from ipcontrol.sim.config import Hold

PNG = b"\x89PNG\r\n\x1a\n"


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("runs")
    a, b = root / "push20", root / "push60"
    for out, push in ((a, "pelvis:20:0.1:0.1"), (b, "pelvis:60:0.05:0.15")):
        argv = ["run", "stand", "--duration", "0.3", "--push", push, "--out", str(out), "--quiet"]
        assert cli.main(argv) == 0
    return a, b


# ---------------------------------------------------------------------- figures
def test_events_of_a_config() -> None:
    cfg = TrialConfig(
        task="seesaw",
        pushes=(Push("pelvis", 20.0, 1.0, 0.2), Push("board", -55.0, 0.5, 1.5, "z", 0.4)),
        holds=(Hold("board", -0.09, 2.0, 0.5, 1.5),),
    )
    assert events_of(cfg) == (
        Event("push", 0.5, 2.0, "push board -55 N z"),
        Event("push", 1.0, 1.2, "push pelvis +20 N x"),
        Event("hold", 2.0, 4.0, "hold board -0.09 rad"),
    )
    assert events_of(None) == ()


def test_no_board_plot_without_a_board(runs: tuple[Path, Path]) -> None:
    run = read_run(runs[0])
    assert "board.angle" in run.trace and not np.any(run.trace["board.angle"])  # stand records zeros
    figs = trial_figures(run.trace, run.summary, events_of(run.config))
    assert [f.name for f in figs] == ["positions", "cop", "torques"]
    labels = [s.label for p in figs[0].panels for s in p.series]
    assert "roller x" not in labels and "CoM x" in labels
    assert all(f.events == (Event("push", 0.1, 0.2, "push pelvis +20 N x"),) for f in figs)
    assert sorted(p.name for p in (runs[0] / "plots").iterdir()) == ["cop.png", "positions.png", "torques.png"]
    board = Trace({"time": np.arange(3.0), "board.angle": np.array([0.0, 1e-9, 0.0])})
    assert [f.name for f in trial_figures(board, {})] == ["board"]  # a board that moves at all is plotted


# ---------------------------------------------------------------------- plot
def test_plot_replaces_the_plots_from_the_folder(runs: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = runs[0]
    before = _snapshot(run_dir)
    (run_dir / "plots" / "board.png").write_bytes(PNG)  # a stale plot of another trial
    assert cli.main(["plot", str(run_dir)]) == 0
    assert "wrote" in capsys.readouterr().out
    after = _snapshot(run_dir)
    assert sorted(after) == sorted(before)  # the stale plot is gone, the trial files untouched
    for name in ("config.toml", "trace.parquet", "summary.json"):
        assert after[name] == before[name]
    assert all(after[n].startswith(PNG) for n in after if n.startswith("plots/"))
    assert not [p for p in run_dir.parent.iterdir() if p.name.startswith(".")]  # no staging left


def test_plot_into_another_folder(runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "elsewhere"
    assert cli.main(["plot", str(runs[1]), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["cop.png", "positions.png", "torques.png"]
    before = _snapshot(out)
    assert cli.main(["plot", str(runs[1]), "--out", str(out)]) == 2
    assert "not empty" in _one_line(capsys)
    assert _snapshot(out) == before
    assert cli.main(["plot", str(runs[1]), "--out", str(out), "--overwrite"]) == 0


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["plot", "{missing}"], "does not exist"),
        (["plot", "{empty}"], "is not a trial folder"),
        (["plot", "{a}", "--out", ""], "--out is empty"),
        (["plot", "{a}", "--out", "{a}/config.toml"], "is not a folder"),
        (["render", "{missing}"], "does not exist"),
        (["render", "{a}", "--out", "{tmp}/v.avi"], "ending in .mp4"),
        (["render", "{a}", "--out", "{tmp}"], "ending in .mp4"),
        (["render", "{a}", "--out", "{tmp}/nowhere/v.mp4"], "not a writable folder"),
        (["compare", "{a}"], "at least two"),
        (["compare", "{a}", "{missing}", "--out", "{tmp}/c"], "does not exist"),
        (["compare", "{a}", "{b}", "--out", "{a}"], "not empty"),
        (["compare", "{a}", "{b}", "--out", ""], "--out is empty"),
    ],
)
def test_bad_inputs_are_one_line_and_write_nothing(
    argv: list[str],
    expected: str,
    runs: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "empty").mkdir()
    names = {"a": runs[0], "b": runs[1], "missing": tmp_path / "missing", "empty": tmp_path / "empty", "tmp": tmp_path}
    before = (_snapshot(runs[0]), _snapshot(runs[1]), _snapshot(tmp_path))
    assert cli.main([a.format(**names) for a in argv]) == 2
    assert expected in _one_line(capsys)
    assert (_snapshot(runs[0]), _snapshot(runs[1]), _snapshot(tmp_path)) == before


def test_a_failed_write_leaves_the_folder(
    runs: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import errno

    from ipcontrol.reports import plots

    def full_disk(*args: Any, **kwargs: Any) -> list[Path]:
        raise OSError(errno.ENOSPC, "No space left on device", "x.png")

    monkeypatch.setattr(plots, "plot_trial", full_disk)
    before = _snapshot(runs[0])
    assert cli.main(["plot", str(runs[0])]) == 2
    assert "No space left on device" in _one_line(capsys)
    assert _snapshot(runs[0]) == before
    assert not [p for p in runs[0].parent.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------------- render (a stand-in renderer: no GL)
class FakeRenderer:
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.frames = 0

    def update_scene(self, data: Any, camera: str) -> None:
        self.frames += 1

    def render(self) -> np.ndarray:
        return np.full((video.HEIGHT, video.WIDTH, 3), 40, np.uint8)

    def close(self) -> None:
        pass


def test_overlay_lines() -> None:
    events = (Event("push", 0.1, 0.2, "push pelvis +20 N x"), Event("hold", 0.15, 0.5, "hold board -0.09 rad"))
    assert video.overlay_lines(0.05, events) == [("t =  0.050 s", "time")]
    assert video.overlay_lines(0.17, events, (0.3, "foot_rolled")) == [
        ("t =  0.170 s", "time"),
        ("push pelvis +20 N x", "push"),
        ("hold board -0.09 rad", "hold"),
    ]
    assert video.overlay_lines(0.3, events, (0.3, "foot_rolled"))[-1] == (
        "failed: foot_rolled at 0.300 s",
        "failure",
    )
    frame = np.zeros((video.HEIGHT, video.WIDTH, 3), np.uint8)
    drawn = video.draw_overlay(frame, video.overlay_lines(0.17, events))
    assert drawn.shape == frame.shape and drawn.dtype == np.uint8
    assert drawn[:60, :200].any() and not drawn[120:].any()  # text in the top-left corner only


def test_final_frames() -> None:
    assert video.final_frames(np.array([0, 33, 66]), 67, 30, failed=False).tolist() == []
    assert video.final_frames(np.array([0, 33, 66]), 80, 30, failed=False).tolist() == [79]
    assert video.final_frames(np.array([0, 33, 66]), 80, 2, failed=True).tolist() == [79, 79, 79]


def test_render_from_the_folder(
    runs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(video, "_make_renderer", lambda world, w, h: FakeRenderer())
    frames: list[np.ndarray] = []
    real_overlay = video.draw_overlay
    monkeypatch.setattr(video, "draw_overlay", lambda f, lines: frames.append(real_overlay(f, lines)) or frames[-1])
    out = tmp_path / "v.mp4"
    assert cli.main(["render", str(runs[0]), "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert out.stat().st_size > 0
    assert len(frames) == 10  # 0.3 s at 30 fps: frames at 0, 1/30, ..., 9/30
    assert cli.main(["render", str(runs[0]), "--out", str(out)]) == 2
    assert "--overwrite" in _one_line(capsys)
    assert cli.main(["render", str(runs[0]), "--out", str(out), "--overwrite", "--no-overlay", "--quiet"]) == 0
    assert len(frames) == 10  # no overlay drawn
    assert not (runs[0] / "video.mp4").exists()


# ---------------------------------------------------------------------- compare
def test_compare_overlays_the_runs(runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = (read_run(r) for r in runs)
    compared = [ComparedRun("push20", a.trace, a.summary), ComparedRun("push60", b.trace, b.summary)]
    figs = compare_figures(compared)
    assert [f.name for f in figs] == ["positions", "cop"]  # torques are not overlaid
    lateral = figs[0].panels[0]
    assert [s.label for s in lateral.series] == ["push20: CoM x", "push60: CoM x"]
    assert lateral.series[0].color != lateral.series[1].color
    np.testing.assert_array_equal(lateral.series[1].y, trial_figures(b.trace, b.summary)[0].panels[0].series[0].y)
    rows = summary_table(compared)
    assert rows[0] == ["", "push20", "push60"] and ["task", "stand", "stand"] in rows

    out = tmp_path / "cmp"
    assert cli.main(["compare", str(runs[0]), str(runs[1]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "push20" in printed and "push60" in printed and "max |CoM x|" in printed
    assert sorted(p.name for p in out.iterdir()) == ["compare.md", "cop.png", "positions.png"]
    assert (out / "positions.png").read_bytes().startswith(PNG)
    assert "| outcome |" in (out / "compare.md").read_text()
