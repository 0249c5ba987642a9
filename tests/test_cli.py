"""The command line, in process (``main(argv)``), with a fake trial runner: parsing,
error messages, exit codes and the output folder."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.controllers import controller_options
from ipcontrol.errors import SimulationError
from ipcontrol.experiments import read_config, read_summary, read_trace
from ipcontrol.options import to_dict
from ipcontrol.sim import SIGNALS, SUMMARY_KEYS, Push, SignalNoise, Trace, TrialConfig, TrialResult
from ipcontrol.world import ACTUATED_JOINTS, TASKS, World


@functools.cache
def _world(task: str, plant: str) -> World:
    return World.load(task, plant)


class FakeRunner:
    """Stands in for ``run_trial``: records its calls, returns a small plausible trial."""

    def __init__(self, error: BaseException | None = None) -> None:
        self.calls: list[tuple[TrialConfig, bool]] = []
        self.error = error

    def __call__(self, config: TrialConfig, *, progress: bool = False) -> TrialResult:
        self.calls.append((config, progress))
        if self.error is not None:
            raise self.error
        n = 20
        t = np.arange(n) / config.control_rate_hz
        world = _world(config.task, config.plant)
        cols: dict[str, np.ndarray] = {"time": t}
        for j in ACTUATED_JOINTS:
            cols[f"tau.{j}"] = np.full(n, 1.0)
        q0 = world.stance_qpos()
        for i in range(world.nq):
            cols[f"qpos.{i}"] = np.full(n, q0[i])
        for name in ("board.angle", "roller.x", "com.x", "com.z", "cop_margin.left", "cop_margin.right"):
            cols[name] = np.linspace(0.0, 0.01, n)
        summary: dict[str, Any] = {k: None for k in SUMMARY_KEYS}
        summary.update(
            task=config.task,
            controller=config.controller,
            plant=config.plant,
            seed=config.seed,
            duration_s=config.duration_s,
            balanced=True,
            max_abs_board_angle_rad=0.01,
            min_cop_margin_m=0.03,
            realtime_factor=np.float64(2.5),
        )
        return TrialResult(config, Trace(cols), summary)


def run(argv: list[str], runner: FakeRunner | None = None) -> int:
    return cli.main(argv, run_trial=runner or FakeRunner())


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert "Traceback" not in err
    return err.strip()


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------- --version, --help
def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol import __version__

    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"ipcontrol {__version__}"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--help"], ["run", "view", "Exit status"]),
        (
            ["run", "--help"],
            [
                "--controller NAME",
                "--plant PLANT",
                "ideal, contact",
                "--duration S",
                "simulated time [s]",
                "--seed N",
                "--push TARGET:FORCE_N:START_S:DURATION_S",
                "force [N]",
                "--umbilical N",
                "pelvis [N]",
                "--mass-error FRACTION",
                "--com-offset M",
                "estimate [m]",
                "--delay SIGNAL=MS",
                "delay of a sensor signal [ms]",
                "--config FILE",
                "--out DIR",
                "--overwrite",
                "--video",
                "--no-plots",
                "stand, seesaw, bongo",
                "Exit status",
            ],
        ),
        (["view", "--help"], ["TASK", "--plant PLANT", "DISPLAY"]),
    ],
)
def test_help(capsys: pytest.CaptureFixture[str], argv: list[str], expected: list[str]) -> None:
    assert cli.main(argv) == 0
    out = " ".join(capsys.readouterr().out.split())  # help text is wrapped
    for fragment in expected:
        assert " ".join(fragment.split()) in out, fragment


def test_help_lists_every_signal(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert all(s in out for s in SIGNALS)


# ---------------------------------------------------------------------- bad input
BAD = [
    (["run", "nope"], ["'nope'", "stand, seesaw, bongo"]),
    (["run"], ["TASK", "stand, seesaw, bongo", "--config"]),
    (["nope"], ["'nope'", "'run'", "'view'"]),
    ([], ["COMMAND"]),
    (["run", "bongo", "--controller", "zz"], ["'zz'", "valid choices: pd"]),
    (["run", "bongo", "--plant", "rigid"], ["'rigid'", "ideal, contact"]),
    (["run", "bongo", "--estimator", "kalman"], ["'kalman'", "sensors, truth"]),
    (["run", "bongo", "--duration", "abc"], ["--duration", "'abc'", "seconds"]),
    (["run", "bongo", "--duration", "-1"], ["--duration", "-1", "(0, 3600]"]),
    (["run", "bongo", "--duration", "nan"], ["--duration", "nan"]),
    (["run", "bongo", "--duration", "inf"], ["--duration", "inf"]),
    (["run", "bongo", "--duration"], ["--duration", "expected one argument"]),
    (["run", "bongo", "--seed", "-3"], ["--seed", "'-3'", "non-negative integer"]),
    (["run", "bongo", "--seed", "1.5"], ["--seed", "'1.5'"]),
    (["run", "bongo", "--umbilical", "1000"], ["--umbilical", "1000", "[-500, 500]"]),
    (["run", "bongo", "--mass-error", "2"], ["--mass-error", "[0, 0.9]"]),
    (["run", "bongo", "--mass-error", "-0.1"], ["--mass-error", "-0.1"]),
    (["run", "bongo", "--com-offset", "0.5"], ["--com-offset", "[-0.2, 0.2]"]),
    (["run", "bongo", "--push", "roller:50:2"], ["--push", "'roller:50:2'", "TARGET:FORCE_N:START_S:DURATION_S"]),
    (["run", "bongo", "--push", ":50:2:1"], ["--push", "TARGET:FORCE_N"]),
    (["run", "bongo", "--push", "roller:x:2:1"], ["--push", "FORCE_N", "'x'"]),
    (["run", "bongo", "--push", "roller:50:-1:1"], ["--push", "push start", "-1"]),
    (["run", "bongo", "--push", "roller:9e9:1:1"], ["--push", "push force", "[-5000, 5000]"]),
    (["run", "bongo", "--push", "nose:50:1:0.1"], ["'nose'", "roller", "pelvis", "torso", "board"]),
    (["run", "stand", "--push", "roller:50:1:0.1"], ["'roller'", "pelvis", "push target in stand"]),
    (["run", "bongo", "--delay", "imu=5"], ["'imu'", ", ".join(SIGNALS)]),
    (["run", "bongo", "--delay", "joint_pos"], ["--delay", "SIGNAL=MS"]),
    (["run", "bongo", "--delay", "joint_pos=soon"], ["--delay", "'soon'"]),
    (["run", "bongo", "--delay", "joint_pos=-2"], ["--delay", "-2", "[0, 1000]"]),
    (["run", "bongo", "--bogus"], ["unrecognized arguments: --bogus"]),
    (["run", "bongo", "--dur", "1"], ["unrecognized arguments: --dur"]),  # no abbreviations
    (["run", "bongo", "--config", "/nonexistent/c.toml"], ["/nonexistent/c.toml", "No such file"]),
    (["view", "nope"], ["'nope'", "stand, seesaw, bongo"]),
    (["view", "stand", "--plant", "rigid"], ["'rigid'", "ideal, contact"]),
]


@pytest.mark.parametrize(("argv", "fragments"), BAD, ids=[" ".join(a) or "<none>" for a, _ in BAD])
def test_bad_input_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str], fragments: list[str]
) -> None:
    runner = FakeRunner()
    out = tmp_path / "out"
    extra = ["--out", str(out)] if argv[:1] == ["run"] else []
    assert run(argv + extra, runner) == 2
    message = one_line(capsys)
    assert message.startswith("ipcontrol")
    assert "error:" in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert runner.calls == []
    assert not out.exists()


def test_run_nope_message_exactly(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "nope"]) == 2
    assert one_line(capsys) == "ipcontrol run: error: unknown task 'nope'; valid choices: stand, seesaw, bongo"


@pytest.mark.parametrize(
    ("content", "fragments"),
    [
        ("task = ", ["not valid TOML"]),
        ('task = "bongo"\ncolour = 1\n', ["'colour'", "valid choices"]),
        ('task = "bongo"\nduration_s = 0.0\n', ["duration_s", "(0, 3600]"]),
        ('task = "bongo"\n[[pushes]]\ntarget = "nose"\nforce_n = 1.0\nstart_s = 0.0\nduration_s = 0.1\n', ["'nose'"]),
        ('task = "bongo"\n[physics]\nintegrator = "leapfrog"\n', ["physics.integrator", "leapfrog", "implicitfast"]),
    ],
)
def test_bad_config_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, content: str, fragments: list[str]
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(content)
    assert run(["run", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    message = one_line(capsys)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------- a run
def test_run_writes_the_folder_and_prints_a_summary(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    runner = FakeRunner()
    out = tmp_path / "trial"
    argv = ["run", "bongo", "--duration", "0.3", "--seed", "5", "--out", str(out)]
    argv += ["--push", "roller:-50:0.1:0.05", "--push", "pelvis:20.5:0.2:0.01", "--umbilical", "-4"]
    argv += ["--mass-error", "0.05", "--com-offset", "-0.01", "--delay", "joint_pos=3", "--delay", "imu_gyro=2.5"]
    assert run(argv, runner) == 0
    [(config, progress)] = runner.calls
    assert progress is False  # stderr is not a terminal here
    signals = dict(TrialConfig().signals)  # the defaults, with the two delays set
    for name, ms in (("joint_pos", 3.0), ("imu_gyro", 2.5)):
        signals[name] = dataclasses.replace(signals.get(name, SignalNoise()), delay_ms=ms)
    assert config == TrialConfig(
        task="bongo",
        duration_s=0.3,
        seed=5,
        pushes=(Push("roller", -50.0, 0.1, 0.05), Push("pelvis", 20.5, 0.2, 0.01)),
        umbilical_n=-4.0,
        mass_error=0.05,
        com_offset_m=-0.01,
        signals=signals,
        controller_options=to_dict(controller_options("pd")()),  # resolved: every key
    )
    assert read_config(out / "config.toml") == config
    summary = read_summary(out / "summary.json")
    assert set(SUMMARY_KEYS) <= set(summary) and summary["realtime_factor"] == 2.5
    assert read_trace(out / "trace.parquet").names[0] == "time"
    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == ["board.png", "cop.png", "positions.png", "torques.png"]
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.startswith("note: the stiff joint PD servo cannot balance the bongo-board by design")
    assert "bongo · pd · ideal · seed 5 — balanced for 0.3 s" in captured.out
    assert "realtime factor 2.50" in captured.out
    assert f"wrote {out}" in captured.out and "config.toml" in captured.out


def test_no_plots_and_quiet(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "t"
    assert run(["run", "stand", "--out", str(out), "--no-plots", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "summary.json", "trace.parquet"]
    assert capsys.readouterr().out.strip() == str(out)


def test_default_out_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert run(["run", "seesaw", "--plant", "contact", "--seed", "3", "--no-plots"]) == 0
    assert (tmp_path / "runs" / "seesaw-pd-contact-seed3" / "config.toml").is_file()


def test_config_rerun_and_overrides(tmp_path: Path) -> None:
    first = FakeRunner()
    a = tmp_path / "a"
    argv = ["run", "bongo", "--duration", "0.2", "--seed", "4", "--delay", "joint_pos=3", "--out", str(a), "--no-plots"]
    assert run(argv, first) == 0
    original = first.calls[0][0]
    again = FakeRunner()
    assert run(["run", "--config", str(a / "config.toml"), "--out", str(tmp_path / "b"), "--no-plots"], again) == 0
    assert again.calls[0][0] == original  # exactly the same trial
    folder = FakeRunner()
    assert run(["run", "--config", str(a), "--out", str(tmp_path / "c"), "--no-plots"], folder) == 0
    assert folder.calls[0][0] == original  # a trial folder works too
    # Options override the file; --delay keeps the signal's other settings, --push replaces the pushes.
    noisy = original.replace(
        signals={"joint_pos": SignalNoise(noise_std=0.01, delay_ms=3.0)}, pushes=(Push("board", 5.0, 0.0, 0.1),)
    )
    from ipcontrol.experiments import write_config

    write_config(noisy, tmp_path / "noisy.toml")
    over = FakeRunner()
    argv = ["run", "--config", str(tmp_path / "noisy.toml"), "--seed", "9", "--delay", "joint_pos=7"]
    argv += ["--push", "roller:1:0:0.1", "--plant", "contact", "--out", str(tmp_path / "d"), "--no-plots"]
    assert run(argv, over) == 0
    assert over.calls[0][0] == noisy.replace(
        seed=9,
        plant="contact",
        signals={"joint_pos": SignalNoise(noise_std=0.01, delay_ms=7.0)},
        pushes=(Push("roller", 1.0, 0.0, 0.1),),
    )
    task = FakeRunner()
    assert run(["run", "stand", "--config", str(a), "--out", str(tmp_path / "e"), "--no-plots"], task) == 0
    assert task.calls[0][0] == original.replace(task="stand")  # TASK overrides the file's task


# ---------------------------------------------------------------------- the output folder is never damaged
def _used_folder(tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    out = tmp_path / "used"
    assert run(["run", "bongo", "--out", str(out), "--seed", "1", "--no-plots"]) == 0
    (out / "plots").mkdir()  # as a run with plots leaves it (drawing them here would be slow)
    (out / "plots" / "board.png").write_bytes(b"\x89PNG old")
    (out / "notes.txt").write_text("keep me")
    return out, snapshot(out)


@pytest.mark.parametrize(
    "extra",
    [
        [],  # the folder is not empty and --overwrite is missing
        ["--overwrite", "--duration", "-1"],
        ["--overwrite", "--push", "nose:1:1:1"],
        ["--overwrite", "--controller", "zz"],
        ["--overwrite", "--config", "/nonexistent.toml"],
        ["--overwrite", "--seed", "x"],
    ],
)
def test_rejected_command_leaves_the_folder_byte_identical(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, extra: list[str]
) -> None:
    out, before = _used_folder(tmp_path)
    capsys.readouterr()
    runner = FakeRunner()
    assert run(["run", "bongo", "--out", str(out), *extra], runner) == 2
    message = one_line(capsys)
    if not extra:
        assert "not empty" in message and "--overwrite" in message
    assert runner.calls == []
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["used"]  # no staging leftovers


def test_failed_trial_leaves_the_folder_byte_identical(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out, before = _used_folder(tmp_path)
    capsys.readouterr()
    assert run(["run", "bongo", "--out", str(out), "--overwrite"], FakeRunner(SimulationError("solver exploded"))) == 2
    assert one_line(capsys) == "ipcontrol run: error: solver exploded"
    assert run(["run", "bongo", "--out", str(out), "--overwrite"], FakeRunner(KeyboardInterrupt())) == 130
    assert "interrupted" in one_line(capsys)
    assert snapshot(out) == before


def test_overwrite_replaces_the_trial(tmp_path: Path) -> None:
    out, _ = _used_folder(tmp_path)
    assert run(["run", "stand", "--out", str(out), "--overwrite", "--no-plots"]) == 0
    assert read_config(out).task == "stand"
    assert not (out / "plots").exists()  # the previous trial's plots are gone
    assert (out / "notes.txt").read_text() == "keep me"


def test_out_is_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "f"
    target.write_text("x")
    assert run(["run", "stand", "--out", str(target)]) == 2
    assert "not a folder" in one_line(capsys)
    assert target.read_text() == "x"


def test_video_unavailable_is_checked_before_the_trial(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ipcontrol.reports import RenderingError, video

    def no_gl(world: object) -> None:
        raise RenderingError("cannot render video: no offscreen OpenGL context (MUJOCO_GL=egl: nope)")

    monkeypatch.setattr(video, "check_rendering", no_gl)
    runner = FakeRunner()
    assert run(["run", "bongo", "--video", "--out", str(tmp_path / "v")], runner) == 2
    assert one_line(capsys).startswith("ipcontrol run: error: cannot render video:")
    assert runner.calls == []
    assert not (tmp_path / "v").exists()


def test_video_renderer_is_used(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ipcontrol.reports import video

    rendered: list[tuple[str, Path, bool]] = []
    monkeypatch.setattr(video, "check_rendering", lambda world: None)

    def fake_render(result: TrialResult, path: Path, *, progress: bool = False) -> Path:
        rendered.append((result.config.task, path, progress))
        path.write_bytes(b"mp4")
        return path

    monkeypatch.setattr(video, "render_trial_video", fake_render)
    out = tmp_path / "v"
    assert run(["run", "seesaw", "--video", "--no-plots", "--out", str(out)]) == 0
    assert [(t, p.name) for t, p, _ in rendered] == [("seesaw", "video.mp4")]
    assert (out / "video.mp4").read_bytes() == b"mp4"


# ---------------------------------------------------------------------- view
def test_view_without_display(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(cli.sys, "platform", "linux")
    assert cli.main(["view", "stand"]) == 2
    message = one_line(capsys)
    assert "no display" in message and "DISPLAY" in message and "WAYLAND_DISPLAY" in message


def test_view_launches_the_viewer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPLAY", ":99")
    launched: list[tuple[int, int]] = []
    monkeypatch.setattr(cli, "_launch_viewer", lambda model, data: launched.append((model.nq, data.qpos.size)))
    assert cli.main(["view", "bongo", "--plant", "contact"]) == 0
    nq = _world("bongo", "contact").nq
    assert launched == [(nq, nq)]


def test_view_failure_is_one_line(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPLAY", ":99")

    def broken(model: object, data: object) -> None:
        raise RuntimeError("could not initialize GLFW\n(details)")

    monkeypatch.setattr(cli, "_launch_viewer", broken)
    assert cli.main(["view", "stand"]) == 2
    assert one_line(capsys) == "ipcontrol view: error: cannot open the viewer: could not initialize GLFW (details)"


def test_tasks_match_the_world() -> None:
    assert TASKS == ("stand", "seesaw", "bongo")  # the messages above spell them out


def test_write_failure_is_one_line_and_harmless(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ipcontrol.experiments import output

    out, before = _used_folder(tmp_path)
    capsys.readouterr()

    def full_disk(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output, "write_trace", full_disk)
    assert run(["run", "bongo", "--out", str(out), "--overwrite"]) == 2
    message = one_line(capsys)
    assert "cannot write the trial" in message and "No space left on device" in message
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["used"]


@pytest.mark.parametrize(
    ("extra", "expected"),
    [(["--duration", "3"], True), (["--duration", "0.5"], False), (["--duration", "3", "--quiet"], False)],
)
def test_progress_bar_on_long_runs_at_a_terminal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, extra: list[str], expected: bool
) -> None:
    monkeypatch.setattr(cli.sys.stderr, "isatty", lambda: True)
    runner = FakeRunner()
    assert run(["run", "stand", "--no-plots", "--out", str(tmp_path / "p"), *extra], runner) == 0
    assert runner.calls[0][1] is expected
