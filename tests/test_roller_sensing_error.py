"""The force plate's roller-sensing error (§6.4, Figs. 6.22–6.23): the plate's CoP x
reads ``x_cop + c · ẍ_roller``, the error sampled with the plate at 200 Hz, checked
against a hand computation (the roller's acceleration by finite differences of its
velocity) on both sensor paths and both plants; ``c = 0`` leaves the reading alone, and
bad values are rejected."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.errors import InvalidValue
from ipcontrol.sim import TrialConfig
from ipcontrol.sim import sensors as S
from ipcontrol.world import World

C = 0.01  # s²


def _roller_xdot(world: World, data: mujoco.MjData) -> float:
    return world.prop_state(data).roller_xdot


@pytest.mark.parametrize("plant", ["ideal", "contact"])
@pytest.mark.parametrize("suite", [S.SensorSuite, S._NumPySensorSuite])
def test_cop_error_is_c_times_roller_acceleration(plant: str, suite: type[S.SensorSuite]) -> None:
    world = World.load("bongo", plant)
    m, data = world.model, world.new_data()
    data.qpos[:] = world.stance_qpos()
    perfect = TrialConfig(task="bongo", plant=plant, signals={})
    with_error = perfect.replace(roller_sensing_error_s2=C)
    clean = suite(world, perfect, np.random.default_rng(0))
    sensed = suite(world, with_error, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    ctrl = 20.0 * rng.standard_normal(m.nu)  # a robot that pushes the board around
    h = 1e-5
    checked = 0
    held = None
    for k in range(60):  # 60 ms of 1 kHz ticks: 12 plate samples
        data.ctrl[:] = ctrl
        mujoco.mj_forward(m, data)
        a, b = clean.read(data), sensed.read(data)
        err = float(b.plate_cop[0] - a.plate_cop[0])
        assert b.plate_cop[1] == a.plate_cop[1]
        if k % 5 == 0:  # a plate sample (200 Hz): the error is c · ẍ at this instant
            probe = mujoco.MjData(m)
            probe.qpos[:], probe.qvel[:], probe.ctrl[:], probe.time = data.qpos, data.qvel, data.ctrl, data.time
            mujoco.mj_forward(m, probe)
            v0 = _roller_xdot(world, probe)
            m.opt.timestep, dt = h, m.opt.timestep
            try:
                mujoco.mj_step(m, probe)
            finally:
                m.opt.timestep = dt
            mujoco.mj_forward(m, probe)
            accel = (_roller_xdot(world, probe) - v0) / h  # the hand computation
            assert err == pytest.approx(C * accel, rel=2e-2, abs=1e-6), k
            held = err
            checked += 1
        else:  # held between samples
            assert err == held, k
        for _ in range(round(1e-3 / m.opt.timestep)):
            mujoco.mj_step(m, data)
    assert checked == 12
    assert held is not None and abs(held) > 1e-5  # the error was not trivially zero


def test_zero_leaves_the_reading_bit_for_bit() -> None:
    world = World.load("bongo", "ideal")
    data = world.new_data()
    data.qpos[:] = world.stance_qpos()
    data.qvel[:] = 0.05
    mujoco.mj_forward(world.model, data)
    config = TrialConfig(task="bongo")
    a = S.SensorSuite(world, config, np.random.default_rng(4)).read(data)
    b = S.SensorSuite(world, config.replace(roller_sensing_error_s2=0.0), np.random.default_rng(4)).read(data)
    assert a.plate_cop.tobytes() == b.plate_cop.tobytes()


@pytest.mark.parametrize("bad", [float("nan"), 2.0, -1.5, True, "x"])
def test_bad_values_are_rejected(bad: object) -> None:
    with pytest.raises(InvalidValue, match="roller_sensing_error_s2"):
        TrialConfig(task="bongo", roller_sensing_error_s2=bad).validate()  # type: ignore[arg-type]


def test_needs_a_roller() -> None:
    with pytest.raises(InvalidValue, match="bongo"):
        TrialConfig(task="seesaw", roller_sensing_error_s2=0.001).validate()


def _never_run(*args: object, **kwargs: object) -> None:  # pragma: no cover - must not be reached
    raise AssertionError("a rejected command ran a trial")


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["bongo", "--roller-sensing-error=nan"], "roller"),
        (["bongo", "--roller-sensing-error", "3"], "roller_sensing_error_s2"),
        (["bongo", "--roller-sensing-error", "abc"], "roller-sensing-error"),
        (["seesaw", "--roller-sensing-error", "0.001"], "bongo"),
    ],
)
def test_cli_rejects_bad_values(
    argv: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["run", *argv, "--duration", "0.01"], run_trial=_never_run)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert fragment in err, err
    assert not list(tmp_path.iterdir())
