"""Every bad input is rejected cleanly: exit status 2, one line on stderr, no
traceback, nothing written or overwritten, and no trial run.

The cases are grouped by family (environment, numbers, pushes, config files, the
``model`` and ``reproduce`` commands, ...); each family also holds the cases of the
same kind found by trying.  Most run in process (``cli.main``) with a trial runner
that fails the test if it is ever called; the environment cases (``MUJOCO_GL``,
``DISPLAY``) need a fresh interpreter, since MuJoCo reads its OpenGL backend when
it is first imported.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ipcontrol
from ipcontrol import cli
from ipcontrol.cli.args import _delay, _gain_scale, _hold, _push
from ipcontrol.cli.run import resolve_config
from ipcontrol.errors import IPControlError

SRC = Path(ipcontrol.__file__).resolve().parents[1]


def _never_run(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError("a bad input reached the trial")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()} | {
        str(p.relative_to(folder)) + "/": b"" for p in sorted(folder.rglob("*")) if p.is_dir()
    }


def _check_clean(err: str, rc: int) -> str:
    assert rc == 2, (rc, err)
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert "Traceback" not in err
    return err.strip()


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working folder holding one earlier trial folder (``old/``) and one file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "summary.json").write_text('{"kept": true}\n')
    (tmp_path / "A_FILE").write_text("not a folder\n")
    return tmp_path


def rejects(work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], *fragments: str) -> str:
    """Run ``argv`` in ``work``: exit 2, one line naming every fragment, nothing written."""
    before = _snapshot(work)
    rc = cli.main(argv, run_trial=_never_run)
    message = _check_clean(capsys.readouterr().err, rc)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert _snapshot(work) == before
    return message


# ---------------------------------------------------------------------- the environment (a fresh interpreter)
def _fresh(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    environ.update(env, PYTHONPATH=str(SRC))
    code = "import sys; from ipcontrol.cli import main; sys.exit(main())"
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, env=environ, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize("backend", ["bogus", "osmesa"])
def test_an_unusable_mujoco_gl_leaves_commands_that_do_not_render_working(tmp_path: Path, backend: str) -> None:
    if backend == "osmesa":
        import ctypes.util

        if ctypes.util.find_library("OSMesa"):
            pytest.skip("OSMesa is installed here: MUJOCO_GL=osmesa is usable")
    proc = _fresh(["--version"], tmp_path, MUJOCO_GL=backend)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ipcontrol ") and proc.stderr == ""
    proc = _fresh(["options", "pd"], tmp_path, MUJOCO_GL=backend)
    assert proc.returncode == 0 and "kp_per_limit" in proc.stdout, proc.stderr
    # ... and a command that renders says why it cannot, in one line, writing nothing
    out = tmp_path / "v"
    proc = _fresh(["run", "stand", "--duration", "0.05", "--video", "--out", str(out)], tmp_path, MUJOCO_GL=backend)
    message = _check_clean(proc.stderr, proc.returncode)
    assert message.startswith("ipcontrol run: error: cannot render: MUJOCO_GL=") and backend in message
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def test_view_with_a_bogus_mujoco_gl(tmp_path: Path) -> None:
    proc = _fresh(["view", "bongo"], tmp_path, MUJOCO_GL="bogus", DISPLAY=":99")
    message = _check_clean(proc.stderr, proc.returncode)
    assert "MUJOCO_GL='bogus'" in message and "valid here" in message
    assert list(tmp_path.iterdir()) == []


def test_view_without_an_x_server_leaves_no_mujoco_log(tmp_path: Path) -> None:
    proc = _fresh(["view", "bongo"], tmp_path, DISPLAY=":99")
    message = _check_clean(proc.stderr, proc.returncode)
    assert message.startswith("ipcontrol view: error: cannot open the display ':99'")
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT


def test_view_of_a_run_folder_without_an_x_server_leaves_no_mujoco_log(tmp_path: Path) -> None:
    run = tmp_path / "r"
    assert cli.main(["run", "stand", "--duration", "0.02", "--no-plots", "--quiet", "--out", str(run)]) == 0
    before = _snapshot(tmp_path)
    proc = _fresh(["view", str(run)], tmp_path, DISPLAY=":99")
    message = _check_clean(proc.stderr, proc.returncode)
    assert message.startswith("ipcontrol view: error: cannot open the display ':99'")
    assert _snapshot(tmp_path) == before  # no MUJOCO_LOG.TXT


# ---------------------------------------------------------------------- the command line itself
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--versio"], ["unrecognized option '--versio'", "did you mean --version?"]),
        (["--verbose", "run", "stand"], ["unrecognized option '--verbose'"]),
        (["-v"], ["unrecognized option '-v'"]),
        ([], ["the following arguments are required: COMMAND"]),
        (["nope"], ["invalid choice: 'nope'"]),
        (["run", "stand", "--durration", "1"], ["unrecognized arguments: --durration"]),
        (["run", "stand", "--dur", "1"], ["unrecognized arguments: --dur"]),  # no abbreviations
        (["run"], ["give a TASK"]),
        (["run", "nope"], ["unknown task 'nope'"]),
        (["run", "stand", "--plant", "nope"], ["unknown plant 'nope'"]),
        (["run", "stand", "--controller", "nope"], ["unknown controller 'nope'"]),
        (["run", "stand", "--estimator", "nope"], ["unknown estimator 'nope'"]),
        (["run", "stand", "--mass-error-scope", "all"], ["invalid choice: 'all'"]),
        (["view", "nope"], ["unknown task 'nope'"]),
        (["options", "nope"], ["unknown controller 'nope'"]),
    ],
)
def test_bad_commands_and_names(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], fragments: list[str]
) -> None:
    rejects(work, capsys, argv, *fragments)


# ---------------------------------------------------------------------- numbers
NUMBER_FLAGS = {
    "--duration": "duration_s",
    "--umbilical": "umbilical_n",
    "--mass-error": "mass_error",
    "--com-offset": "com_offset_m",
    "--initial-board-angle": "initial_board_angle_rad",
}


@pytest.mark.parametrize("flag", list(NUMBER_FLAGS))
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e308", "-1e3", "x", ""])
def test_numbers_out_of_range_or_malformed(
    work: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str
) -> None:
    message = rejects(work, capsys, ["run", "bongo", flag, value, "--out", "o"])
    if value in ("x", ""):
        assert f"argument {flag}: expected" in message
    else:  # the flag, the field and its valid range
        assert f"{flag}: {NUMBER_FLAGS[flag]} must be" in message and "]" in message


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--umbilical", "-inf"], ["umbilical_n must be a finite number in [-500, 500], got -inf"]),
        (["--umbilical", "-1e3"], ["umbilical_n must be a finite number in [-500, 500], got -1000.0"]),
        (["--duration", "1e-9"], ["at least one control period (0.001 s)", "got 1e-09"]),
        (["--duration", "0"], ["duration_s must be"]),
        (["--duration", "3601"], ["(0, 3600]"]),
        (["--seed", "-1"], ["non-negative integer"]),
        (["--seed", "1.5"], ["non-negative integer"]),
        (["--seed", "0x10"], ["non-negative integer"]),
        (["--seed", "99999999999999999999999"], ["at most 2**63 - 1"]),
        (["--delay", "plate_force=nan"], ["plate_force delay_ms must be a finite number in [0, 1000]"]),
        (["--zero-offset", "left_ankle_roll=nan"], ["zero offset of left_ankle_roll"]),
        (["--gain-scale", "kp=1e9"], ["gain scale kp must be a positive number in [0.01, 100]"]),
        (["--gain-scale", "kp=0"], ["[0.01, 100]"]),
        (["--gain-scale", "kd=nan"], ["[0.01, 100]"]),
        (["--gain-scale", "kp=2,kp=3"], ["given twice"]),
        (["--gain-scale", "ki=2"], ["keys kp, kd"]),
        (["--trace-rate", "0"], ["--trace-rate must be a rate in (0, 1000] Hz"]),
        (["--trace-rate", "-5"], ["(0, 1000] Hz"]),
        (["--trace-rate", "2000"], ["(0, 1000] Hz"]),
        (["--trace-rate", "nan"], ["(0, 1000] Hz"]),
        (["--trace-rate", "300"], ["does not divide the control rate 1000 Hz"]),
        (["--trace-rate", "x"], ["expected a rate in hertz"]),
        (["--trace-rate", "1e-300", "--duration", "2"], ["below one row per trial of 2 s; valid: [0.5, 1000] Hz"]),
    ],
)
def test_numbers_found_by_trying(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], fragments: list[str]
) -> None:
    controller = ["--controller", "base"] if argv[0] == "--gain-scale" else []
    rejects(work, capsys, ["run", "stand", *controller, *argv, "--out", "o"], *fragments)


# ---------------------------------------------------------------------- pushes, holds, delays, offsets
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--duration", "1", "--push", "pelvis:20:2:0.2"], ["starts at 2 s, not before the trial ends at 1 s"]),
        (["--duration", "1", "--push", "pelvis:20:1:0.2"], ["starts at 1 s"]),  # at the end: never acts
        (["--push", "pelvis"], ["expected TARGET:FORCE_N:START_S:DURATION_S"]),
        (["--push", "pelvis:1:2"], ["expected TARGET:FORCE_N"]),
        (["--push", ":1:1:1"], ["expected TARGET:FORCE_N"]),
        (["--push", "pelvis:x:1:1"], ["FORCE_N in 'pelvis:x:1:1' is not a number"]),
        (["--push", "pelvis:1:1:1:w"], ["AXIS", "x, y, z"]),
        (["--push", "pelvis:1:1:1:x:y"], ["OFFSET_M"]),
        (["--push", "pelvis:1:1:1:x:0:7"], ["expected TARGET:FORCE_N"]),
        (["--push", "nobody:10:0.5:0.1"], ["unknown body 'nobody'"]),
        (["--push", "pelvis:1e9:0:1"], ["push force", "[-5000, 5000]"]),
        (["--push", "pelvis:nan:0:1"], ["push force"]),
        (["--push", "pelvis:1:-1:1"], ["push start"]),
        (["--push", "pelvis:1:0:-1"], ["push duration"]),
        (["--push", "pelvis:1:0:1:x:9"], ["push offset"]),
        (["--hold", "board:-0.09:0.5:0.5:0"], ["a hold acts on the seesaw's plank"]),
        (["--hold", "board:-0.09:5"], ["expected TARGET:ANGLE_RAD"]),
        (["--hold", "board:nan:0.5:0.5:0"], ["hold angle_rad"]),
        (["--hold", "board:-0.09:0.5:0:1"], ["hold move_s must be a finite number in (0, 3600]"]),
        (["--hold", "board:-0.09:2:0.5:0", "--duration", "1"], ["--hold board: starts at 2 s"]),
        (["--hold", "nope:-0.09:0.5:0.5:0"], ["unknown hold target 'nope'"]),
        (["--delay", "force_plate=20"], ["unknown signal 'force_plate'", "plate_force"]),
        (["--delay", "plate_force=x"], ["not a number of milliseconds"]),
        (["--delay", "plate_force=-1"], ["plate_force delay_ms", "[0, 1000]"]),
        (["--delay", "plate_force=1e6"], ["[0, 1000]"]),
        (["--delay", "=5"], ["expected SIGNAL=MS"]),
        (["--delay", "plate_force"], ["expected SIGNAL=MS"]),
        (["--zero-offset", "nope=0.1"], ["unknown joint 'nope'"]),
        (["--zero-offset", "left_ankle_roll=x"], ["expected an angle in radians"]),
        (["--zero-offset", "left_ankle_roll=1"], ["[-0.5, 0.5]"]),
        (["--initial-board-angle", "0.1"], ["need a task with a board"]),
        (["--set", "nope.key=1"], ["nope"]),
        (["--set", "gains.Kp=x"], ["gains.Kp"]),
        (["--set", "gains.Kp"], ["KEY=VALUE"]),
    ],
)
def test_events_and_signals(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], fragments: list[str]
) -> None:
    controller = ["--controller", "base"] if argv[0] == "--set" else []
    task = "seesaw" if argv[0] == "--hold" and "acts on the seesaw" not in fragments[0] else "stand"
    rejects(work, capsys, ["run", task, *controller, *argv, "--out", "o"], *fragments)


# ---------------------------------------------------------------------- the output folder
@pytest.mark.parametrize(
    ("out", "fragments"),
    [
        ("", ["--out is empty"]),
        ("   ", ["--out is empty"]),
        ("A_FILE", ["exists and is not a folder"]),
        ("A_FILE/x", ["'A_FILE' is not a folder"]),
        ("/proc/x", ["'/proc' is not writable"]),
        ("old", ["is not empty (summary.json)", "--overwrite"]),
    ],
)
def test_output_folders_refused_before_the_trial(
    work: Path, capsys: pytest.CaptureFixture[str], out: str, fragments: list[str]
) -> None:
    rejects(work, capsys, ["run", "stand", "--duration", "0.05", "--out", out], *fragments)


def test_a_bad_input_with_overwrite_leaves_the_old_folder_alone(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rejects(work, capsys, ["run", "stand", "--duration", "-1", "--out", "old", "--overwrite"], "--duration")
    assert (work / "old" / "summary.json").read_text() == '{"kept": true}\n'


# ---------------------------------------------------------------------- config files
def _config(work: Path, text: str) -> str:
    path = work.parent / f"{work.name}-config.toml"  # outside the watched folder
    path.write_text(text)
    return str(path)


FAILURE_KEYS = (
    "min_normal_force_n",
    "cop_margin_m",
    "friction_coefficient",
    "foot_slip_m",
    "foot_lift_m",
    "pelvis_min_height_m",
    "roller_min_normal_force_n",
    "board_floor_clearance_m",
)


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ('[failure]\nmin_normal_force_n = "x"\n', ["option failure.min_normal_force_n: must be a number, got 'x'"]),
        ("[failure]\ncop_margin_m = nan\n", ["option failure.cop_margin_m: nan is out of range"]),
        ("[failure]\npelvis_min_height_m = -5\n", ["failure.pelvis_min_height_m", ">= 0"]),
        ("[failure]\nnope = 1\n", ["unknown failure key 'nope'"]),
        ("duration_s = true\n", ["duration_s must be a finite number"]),
        ("seed = true\n", ["seed must be a non-negative integer"]),
        ("umbilical_n = true\n", ["umbilical_n must be a finite number"]),
        ('[physics]\njoint_limits = "yes"\n', ["option physics.joint_limits: must be true or false"]),
        ("[physics]\nnoslip_iterations = 2.5\n", ["option physics.noslip_iterations: must be an integer"]),
        ('[physics]\nfriction = "x"\n', ["option physics.friction: must be a number, got 'x'"]),
        ("[physics]\nfriction = -1\n", ["physics.friction", ">= 0"]),
        ("[physics]\ntimestep = 1e-300\n", ["option physics.timestep", ">= 1e-05 and <= 0.01"]),
        ("[physics]\ntimestep = 0.1\n", ["option physics.timestep", "<= 0.01"]),
        ("[physics]\njoint_damping = inf\n", ["physics.joint_damping"]),
        ("[physics]\nsolimp = [0.9, 0.95]\n", ["physics.solimp", "array of 3"]),
        ('[physics]\ncontact_solref = "stiff"\n', ["physics.contact_solref"]),
        ('[physics]\nintegrator = "leapfrog"\n', ["physics.integrator", "implicitfast"]),
        ("[physics]\nboard_locked = 1\n", ["physics.board_locked: must be true or false"]),
        ("physics = 3\n", ["physics must be a table"]),
        (
            "duration_s = 1\n[[pushes]]\ntarget = 'pelvis'\nforce_n = 5\nstart_s = 4\nduration_s = 0.1\n",
            ["starts at 4 s"],
        ),
        ("control_rate_hz = 1e-9\n", ["control_rate_hz must be a finite number in [10, 10000]"]),
        ("this is not toml\n", ["not valid TOML"]),
        (
            "[[pushes]]\ntarget = 5\nforce_n = 1\nstart_s = 0\nduration_s = 1\n",
            ["push target must be the name of a body"],
        ),
        ("pushes = 3\n", ["pushes must be an array of tables"]),
        ("holds = 3\n", ["holds must be an array of tables"]),
        ("joint_zero_offsets_rad = 3\n", ["joint_zero_offsets_rad must be a table"]),
        ("[joint_zero_offsets_rad]\nleft_ankle_roll = 'x'\n", ["zero offset of left_ankle_roll"]),
        ("[signals.plate_force]\ndelay_ms = 'x'\n", ["plate_force delay_ms"]),
        ("[signals.nope]\ndelay_ms = 1\n", ["unknown signal 'nope'"]),
        ("seed = 99999999999999999999\n", ["at most 2**63 - 1"]),
        ("controller_options = 3\n", ["controller_options must be a table"]),
    ],
)
def test_config_file_sections_are_validated(
    work: Path, capsys: pytest.CaptureFixture[str], text: str, fragments: list[str]
) -> None:
    path = _config(work, 'task = "stand"\n' + text if not text.startswith("this") else text)
    rejects(work, capsys, ["run", "--config", path, "--out", "o"], path, *fragments)


@pytest.mark.parametrize("key", FAILURE_KEYS)
@pytest.mark.parametrize("value", ['"x"', "nan", "-inf", "true", "[1]"])
def test_every_failure_threshold_is_typed_and_finite(
    work: Path, capsys: pytest.CaptureFixture[str], key: str, value: str
) -> None:
    path = _config(work, f'task = "stand"\n[failure]\n{key} = {value}\n')
    rejects(work, capsys, ["run", "--config", path, "--out", "o"], f"option failure.{key}:")


def test_config_files_that_cannot_be_read(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rejects(work, capsys, ["run", "--config", "missing.toml"], "missing.toml")
    rejects(work, capsys, ["run", "--config", "old"], "old")  # a folder without config.toml
    binary = work.parent / f"{work.name}-binary.toml"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    rejects(work, capsys, ["run", "--config", str(binary)], "not a UTF-8 text file")


# ---------------------------------------------------------------------- ipcontrol model
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--interval", "1e6"], ["argument --interval: must be in [0.001, 2] s"]),
        (["--interval", "0"], ["[0.001, 2] s"]),
        (["--interval", "-1"], ["[0.001, 2] s"]),
        (["--interval", "nan"], ["[0.001, 2] s"]),
        (["--interval", "inf"], ["[0.001, 2] s"]),
        (["--interval", "x"], ["expected a number of seconds"]),
        (["--features", ""], ["no feature given"]),
        (["--features", " , "], ["no feature given"]),
        (["--actions", ""], ["no action given"]),
        (["--features", "roller.x,,roller.x_rate"], ["feature 2 of 'roller.x,,roller.x_rate' is empty"]),
        (["--features", "roller.x,"], ["feature 2 of 'roller.x,' is empty"]),
        (["--actions", "board_tilt,,mode.0"], ["action 2 of 'board_tilt,,mode.0' is empty"]),
        (["--features", "roller.x,roller.x"], ["feature(s) given twice: roller.x"]),
        (["--features", "fixed_body,roller.x"], ["given twice: roller.x"]),
        (["--actions", "board_tilt,board_tilt"], ["action(s) given twice: board_tilt"]),
        (["--features", "nope"], ["unknown feature (task bongo) 'nope'"]),
        (["--plant", "nope"], ["unknown plant 'nope'"]),
        (["--policy", "nope"], ["unknown policy 'nope'"]),
        (["--out", ""], ["--out is empty"]),
        (["--out", "m.txt"], ["must end in .npz or .mat"]),
        (["--out", "old"], ["must end in"]),
        (["--out", "old.npz/"], ["names a folder"]),
        (["--out", "nowhere/m.npz"], ["the folder 'nowhere' does not exist"]),
        (["--out", "/proc/m.npz"], ["'/proc' is not writable"]),
    ],
)
def test_model_command(work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], fragments: list[str]) -> None:
    rejects(work, capsys, ["model", "bongo", *argv], *fragments)


def test_model_out_does_not_overwrite(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "m.npz").write_bytes(b"earlier")
    rejects(work, capsys, ["model", "bongo", "--out", "m.npz"], "exists; pass --overwrite")
    rejects(work, capsys, ["model", "bongo", "--out", "m.npz", "--overwrite", "--interval", "9"], "--interval")
    assert (work / "m.npz").read_bytes() == b"earlier"


def test_resolve_features_takes_a_string_as_a_list_of_names() -> None:
    from ipcontrol.errors import InvalidValue
    from ipcontrol.models.features import resolve_features
    from ipcontrol.world import World

    world = World.load("bongo", "ideal")
    assert [f.name for f in resolve_features(world, "roller.x")] == ["roller.x"]
    assert [f.name for f in resolve_features(world, "roller.x, roller.x_rate")] == ["roller.x", "roller.x_rate"]
    for bad in ("", "roller.x,,roller.x_rate", "roller.x,roller.x"):
        with pytest.raises(InvalidValue):
            resolve_features(world, bad)


# ---------------------------------------------------------------------- ipcontrol reproduce
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["umbilical", "--quick", "--out", "A_FILE"], ["'A_FILE' exists and is not a folder"]),
        (["umbilical", "--quick", "--out", "/proc/x"], ["'/proc' is not writable"]),
        (["umbilical", "--quick", "--out", "old"], ["is not empty (summary.json)"]),
        (["umbilical", "--quick", "--out", ""], ["--out is empty"]),
        ([""], ["unknown experiment ''", "umbilical"]),
        (["nope"], ["unknown experiment 'nope'", "umbilical"]),
        (["nope", "--list"], ["--list takes no NAME (got 'nope')"]),
        (["umbilical", "--list"], ["--list takes no NAME"]),
        ([], ["give an experiment NAME", "umbilical"]),
        (["umbilical", "--fast"], ["unrecognized arguments: --fast"]),
    ],
)
def test_reproduce_command(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], fragments: list[str]
) -> None:
    rejects(work, capsys, ["reproduce", *argv], *fragments)


# ---------------------------------------------------------------------- families, by property
def _parse(argv: list[str]) -> argparse.Namespace:
    return cli.build_parser().parse_args(argv)


_text = st.text(alphabet=st.sampled_from(list("pelvisroboard:xyz0123456789.-+e,=_ nanif")), max_size=30)


@settings(max_examples=150, deadline=None, database=None)
@given(_text)
def test_option_value_parsers_raise_only_argument_errors(text: str) -> None:
    for parse in (_push, _hold, _delay, _gain_scale):
        try:
            parse(text)
        except argparse.ArgumentTypeError as err:
            assert "\n" not in str(err)


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    flag=st.sampled_from([*NUMBER_FLAGS, "--seed", "--trace-rate"]),
    value=st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), _text),
)
def test_any_number_flag_value_is_accepted_or_rejected_in_one_line(flag: str, value: str) -> None:
    """Whatever the value, the trial configuration is either resolved and valid, or the
    error is a one-line usage error or IPControlError (what the CLI turns into exit 2)."""
    try:
        args = _parse(["run", "seesaw", f"{flag}={value}"])
        config = resolve_config(args)
    except (cli.UsageError, IPControlError) as err:
        assert "\n" not in str(err).strip()
        return
    config.validate()
    assert math.isfinite(config.duration_s) and config.duration_s >= config.control_dt


# ---------------------------------------------------------------------- the README's examples
def test_the_readme_run_examples_resolve() -> None:
    readme = (SRC.parent / "README.md").read_text()
    lines = [
        ln.split("#")[0].split()
        for ln in readme.splitlines()
        if ln.startswith(".venv/bin/ipcontrol run ") and "--help" not in ln
    ]
    assert len(lines) >= 3
    for words in lines:
        args = _parse(words[1:])
        resolve_config(args)  # raises on a bad example (e.g. an unknown --delay signal)


def test_reproduce_help_promises_only_what_it_writes(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["reproduce", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "writes results.json" in text and "--overwrite" in text
    assert "the others run in full" in text  # --quick does not promise what it does not do
