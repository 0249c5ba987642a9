"""Trial files: config TOML, trace Parquet, summary JSON, atomic writes and output folders."""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ipcontrol.errors import InvalidChoice, InvalidValue, IPControlError
from ipcontrol.experiments import (
    CONFIG_FILE,
    SUMMARY_FILE,
    TRACE_FILE,
    OutputExists,
    atomic_write_bytes,
    check_out_dir,
    config_from_toml,
    config_to_toml,
    default_out_dir,
    read_config,
    read_summary,
    read_trace,
    save_trial,
    staged_output,
    write_config,
    write_summary,
    write_trace,
)
from ipcontrol.sim import SUMMARY_KEYS, Push, SignalNoise, Trace, TrialConfig, TrialResult
from ipcontrol.world import PhysicsOptions


def _rich_config() -> TrialConfig:
    return TrialConfig(
        task="seesaw",
        plant="contact",
        controller="pd",
        duration_s=0.25,
        seed=7,
        pushes=(Push("pelvis", -35.5, 0.1, 0.05), Push("board", 12.0, 0.2, 0.01)),
        umbilical_n=-3.25,
        mass_error=0.1,
        com_offset_m=0.01,
        joint_zero_offset_std_rad=0.001,
        signals={"joint_pos": SignalNoise(noise_std=1e-4, bias=0.5, scale_error_std=0.01, delay_ms=3.0)},
        estimator="truth",
        physics=PhysicsOptions(timestep=0.00025, contact_solref=(0.004, 0.9), friction=0.8),
        controller_options={"kp": 120.0, "name": "x", "nested": {"a": [1, 2]}},
    )


def _trace(n: int = 50) -> Trace:
    t = np.arange(n) / 1000.0
    return Trace({"time": t, "q.left_knee": np.sin(t), "board.angle": np.full(n, np.nan), "qpos.0": t * 2})


def _summary(**extra: object) -> dict[str, object]:
    s: dict[str, object] = {k: None for k in SUMMARY_KEYS}
    s.update(task="stand", controller="pd", plant="ideal", seed=0, duration_s=0.05, balanced=True)
    s.update(extra)
    return s


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize("config", [TrialConfig(), _rich_config()], ids=["default", "rich"])
def test_config_toml_round_trip(config: TrialConfig, tmp_path: Path) -> None:
    text = config_to_toml(config)
    assert tomllib.loads(text)["task"] == config.task  # plain TOML, readable by tomllib
    assert config_from_toml(text) == config
    write_config(config, tmp_path / CONFIG_FILE)
    assert read_config(tmp_path / CONFIG_FILE) == config
    assert read_config(tmp_path) == config  # a trial folder holding config.toml


def test_config_toml_header_is_a_comment() -> None:
    text = config_to_toml(TrialConfig())
    assert text.startswith("# ipcontrol ")
    assert "ipcontrol run --config" in text


@pytest.mark.parametrize(
    ("content", "error", "fragments"),
    [
        (b"task = ", InvalidValue, ["not valid TOML"]),
        (b'task = "nope"', InvalidChoice, ["'nope'", "stand, seesaw, bongo"]),
        (b"colour = 1", InvalidChoice, ["'colour'", "duration_s"]),
        (b"duration_s = -1.0", InvalidValue, ["duration_s", "-1.0"]),
        (b'duration_s = "x"', InvalidValue, ["duration_s", "'x'"]),
        (b"pushes = 3", InvalidValue, ["pushes", "[[pushes]]"]),
        (b'[[pushes]]\ntarget = "roller"', InvalidValue, ["push 1 lacks", "force_n"]),
        (b"signals = 4", InvalidValue, ["signals must be a table"]),
        (b"[signals.imu]\ndelay_ms = 1.0", InvalidChoice, ["'imu'", "joint_pos"]),
        (b"[physics]\nsolimp = [0.9]", InvalidValue, ["physics.solimp", "3 numbers"]),
        (b"[physics]\nfriction_x = 1", InvalidChoice, ["friction_x", "timestep"]),
        (b"\xff\xfe\x00", InvalidValue, ["UTF-8"]),
    ],
)
def test_read_config_errors_name_the_file_and_value(
    tmp_path: Path, content: bytes, error: type[Exception], fragments: list[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(error) as info:
        read_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message


def test_read_config_unreadable(tmp_path: Path) -> None:
    with pytest.raises(InvalidValue, match=r"cannot read config file .*No such file"):
        read_config(tmp_path / "missing.toml")
    with pytest.raises(InvalidValue, match="cannot read config file"):
        read_config(tmp_path)  # a folder without config.toml


def test_config_error_keeps_its_class_and_choices(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('plant = "rigid"\n')
    with pytest.raises(InvalidChoice) as info:
        read_config(path)
    assert info.value.choices == ("ideal", "contact")
    assert isinstance(info.value, IPControlError)


# ---------------------------------------------------------------------- trace
def test_trace_parquet_round_trip(tmp_path: Path) -> None:
    trace = _trace()
    path = write_trace(trace, tmp_path / TRACE_FILE, metadata={"k": "v"})
    back = read_trace(path)
    assert back.equals(trace)  # names, order and values, NaN included
    table = pq.read_table(path)
    assert table.column_names == trace.names
    assert all(str(t) == "double" for t in table.schema.types)
    assert table.schema.metadata[b"k"] == b"v"


def test_trace_of_integers_is_written_as_float64(tmp_path: Path) -> None:
    trace = Trace({"time": np.arange(3), "x": np.array([1, 2, 3])})
    back = read_trace(write_trace(trace, tmp_path / "t.parquet"))
    assert back["x"].dtype == np.float64
    np.testing.assert_array_equal(back["x"], [1.0, 2.0, 3.0])


def test_read_trace_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidValue, match="cannot read trace"):
        read_trace(tmp_path / "missing.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    with pytest.raises(InvalidValue, match="not a Parquet trace"):
        read_trace(bad)


# ---------------------------------------------------------------------- summary
def test_summary_json_plain_types(tmp_path: Path) -> None:
    summary = _summary(
        max_abs_com_x_m=np.float64(0.25),
        seed=np.int64(3),
        balanced=np.bool_(False),
        min_cop_margin_m=math.inf,
        realtime_factor=math.nan,
        extra=np.array([1.0, 2.0]),
    )
    path = write_summary(summary, tmp_path / SUMMARY_FILE)
    data = json.loads(path.read_text())
    assert set(SUMMARY_KEYS) <= set(data)
    assert data["max_abs_com_x_m"] == 0.25 and data["seed"] == 3 and data["balanced"] is False
    assert data["min_cop_margin_m"] is None and data["realtime_factor"] is None
    assert data["extra"] == [1.0, 2.0]
    assert read_summary(path) == data


def test_read_summary_errors(tmp_path: Path) -> None:
    bad = tmp_path / "s.json"
    bad.write_text("[1, 2]")
    with pytest.raises(InvalidValue, match="expected a JSON object"):
        read_summary(bad)
    bad.write_text("{")
    with pytest.raises(InvalidValue, match="not valid JSON"):
        read_summary(bad)


# ---------------------------------------------------------------------- atomic writes
def test_atomic_write_leaves_old_file_on_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "f.txt"
    path.write_bytes(b"old")

    def boom(*args: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary file left


def test_written_files_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        path = atomic_write_bytes(tmp_path / "f", b"x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640


# ---------------------------------------------------------------------- output folders
def _result(config: TrialConfig | None = None) -> TrialResult:
    config = config or TrialConfig(task="stand", duration_s=0.05)
    return TrialResult(config, _trace(), _summary())


def test_default_out_dir() -> None:
    cfg = TrialConfig(task="seesaw", plant="contact", controller="pd", seed=4)
    assert default_out_dir(cfg) == Path("runs/seesaw-pd-contact-seed4")


def test_check_out_dir(tmp_path: Path) -> None:
    assert check_out_dir(tmp_path / "new") == tmp_path / "new"
    assert check_out_dir(tmp_path) == tmp_path  # empty is fine
    (tmp_path / "x").write_text("x")
    with pytest.raises(OutputExists, match=r"not empty.*--overwrite"):
        check_out_dir(tmp_path)
    assert check_out_dir(tmp_path, overwrite=True) == tmp_path
    with pytest.raises(InvalidValue, match="not a folder"):
        check_out_dir(tmp_path / "x")
    with pytest.raises(InvalidValue, match="is not a folder"):
        check_out_dir(tmp_path / "x" / "sub")


def test_save_trial_writes_a_complete_folder(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "trial"
    files = save_trial(_result(), out, plots=False)
    assert [f.name for f in files] == [CONFIG_FILE, TRACE_FILE, SUMMARY_FILE]
    assert sorted(p.name for p in out.iterdir()) == sorted([CONFIG_FILE, TRACE_FILE, SUMMARY_FILE])
    assert read_config(out) == _result().config
    assert read_trace(out / TRACE_FILE).equals(_trace())
    assert [p.name for p in out.parent.iterdir()] == ["trial"]  # no staging folder left


def test_save_trial_refuses_a_used_folder(tmp_path: Path) -> None:
    save_trial(_result(), tmp_path, plots=False)
    before = _snapshot(tmp_path)
    with pytest.raises(OutputExists):
        save_trial(_result(TrialConfig(task="bongo")), tmp_path, plots=False)
    assert _snapshot(tmp_path) == before


def test_failed_save_leaves_the_folder_untouched(tmp_path: Path) -> None:
    out = tmp_path / "t"
    save_trial(_result(), out, plots=False)
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)

    def render(result: TrialResult, path: Path) -> None:
        path.write_bytes(b"partial")
        raise InvalidValue("renderer broke")

    with pytest.raises(InvalidValue, match="renderer broke"):
        save_trial(_result(TrialConfig(task="bongo")), out, plots=False, video=True, overwrite=True, render=render)
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t"]
    with pytest.raises(InvalidValue):
        save_trial(_result(), tmp_path / "fresh", plots=False, video=True, render=render)
    assert not (tmp_path / "fresh").exists()


def test_overwrite_replaces_trial_files_only(tmp_path: Path) -> None:
    out = tmp_path / "t"

    def render(result: TrialResult, path: Path) -> None:
        path.write_bytes(b"mp4")

    save_trial(_result(), out, plots=False, video=True, render=render)
    (out / "plots").mkdir()
    (out / "plots" / "old.png").write_bytes(b"png")
    (out / "notes.txt").write_text("mine")
    new = _result(TrialConfig(task="bongo", seed=3))
    files = save_trial(new, out, plots=False, overwrite=True)
    assert read_config(out) == new.config
    assert not (out / "video.mp4").exists()  # stale: not produced by this trial
    assert not (out / "plots").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert {f.name for f in files} == {CONFIG_FILE, TRACE_FILE, SUMMARY_FILE}


def test_staged_output_discards_on_error(tmp_path: Path) -> None:
    out = tmp_path / "t"
    with pytest.raises(RuntimeError), staged_output(out) as stage:
        (stage / "x").write_text("x")
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []
