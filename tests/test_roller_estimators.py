"""§6.4.1's roller estimators (``learned``, ``no-roller-sensor``): the observation
model's fit recovers a known linear map; each estimator's roller position against the
simulator's on a short trial of the bongo-board (joint PD control about the stance,
its trajectory set by the plant, not by the estimate), within a stated bound; bad
values are refused with one line (exit 2 on the command line)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.controllers import controller_factory
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.estimation.observation import (
    SampleHold,
    board_tilt,
    fit_observation_model,
    held,
    load_observation_model,
    regressor_names,
    save_observation_model,
)
from ipcontrol.estimation.roller import LearnedObservationEstimator
from ipcontrol.experiments.observation_model import mocap_aligned, mocap_record, trace_regressors
from ipcontrol.policies.base import ControllerContext
from ipcontrol.sensors.measurement import Measurement
from ipcontrol.sim import TrialConfig
from ipcontrol.sim.config import Push
from ipcontrol.sim.runner import simulate
from ipcontrol.world import World
from ipcontrol.world.props import FORCE_PLATE_RATE_HZ


# ---------------------------------------------------------------------- the fit
def test_fit_recovers_a_known_linear_map() -> None:
    rng = np.random.default_rng(3)
    names = ("u", "v", "w", "z")
    a, h, b = 0.8, np.array([0.02, -0.5, 0.0, 1.5e-3]), 0.004
    readings, truths, phis = [], [], []
    for _ in range(3):
        n = 2000
        phi = rng.standard_normal((n, 4)) * np.array([1.0, 0.01, 2.0, 3.0])
        truth = 0.01 * rng.standard_normal(n)
        readings.append(a * truth + phi @ h + b + 1e-6 * rng.standard_normal(n))
        truths.append(truth)
        phis.append(phi)
    model = fit_observation_model(readings, truths, phis, names)
    assert model.coef_truth == pytest.approx(a, abs=1e-3)
    assert np.allclose(model.coef, h, atol=1e-4)
    assert model.offset == pytest.approx(b, abs=1e-5)
    assert model.fit["rms_residual_held_out_m"] < 1e-5
    x = model.invert(float(readings[0][5]), phis[0][5])
    assert x == pytest.approx(truths[0][5], abs=1e-4)


def test_model_folder_round_trip_and_refusals(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    phi = rng.standard_normal((200, 2))
    truth = rng.standard_normal(200)
    model = fit_observation_model([truth + phi @ [1.0, 2.0]], [truth], [phi], ("p", "q"))
    save_observation_model(model, tmp_path / "m")
    back = load_observation_model(tmp_path / "m")
    assert back.coef == pytest.approx(model.coef) and back.coef_truth == pytest.approx(model.coef_truth)
    assert json.loads((tmp_path / "m" / "residuals.json").read_text())["samples"] == 200
    for folder, fragment in ((tmp_path / "none", "does not exist"), (tmp_path, "has no model.json")):
        with pytest.raises(InvalidValue, match=fragment):
            load_observation_model(folder)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "model.json").write_text("{}")
    with pytest.raises(InvalidValue, match="not an observation model"):
        load_observation_model(tmp_path / "bad")


def test_hold_and_board_tilt() -> None:
    t = np.arange(12) * 1e-3
    out = held(np.arange(12.0)[:, None], t, 0.005)
    assert out[:, 0].tolist() == [0, 0, 0, 0, 0, 5, 5, 5, 5, 5, 10, 10]
    hold = SampleHold(0.005)
    assert [hold.due(float(x)) for x in t[:6]] == [True, False, False, False, False, True]
    th = 0.2  # a rotation about y: (w, x, y, z) = (cos th/2, 0, sin th/2, 0); rate about the body y
    angle, rate = board_tilt(np.array([np.cos(th / 2), 0, np.sin(th / 2), 0]), np.array([0.0, 0.3, 0.0]))
    assert float(angle) == pytest.approx(th) and float(rate) == pytest.approx(0.3)


# ---------------------------------------------------------------------- on a trial
class _Recorder:
    """Joint PD about the stance (gravity compensated at the estimate), recording the
    estimate's roller position."""

    def __init__(self, context: ControllerContext) -> None:
        self.inner = controller_factory("pd")(context)
        m = context.world.model
        self.qx = int(m.jnt_qposadr[m.joint("roller_x").id])
        self.x = 0.0

    def compute(self, state: Any) -> Any:
        self.x = float(state.qpos[self.qx])
        return self.inner.compute(state)

    def internals(self) -> dict[str, float]:
        return {"roller_est": self.x}


PUSHES = tuple(Push("pelvis", 40.0 * (-1) ** k, 0.05 + 0.1 * k, 0.05) for k in range(8))
"""Alternating pelvis pushes that rock robot, plank and roller (through the feet)."""


def _trial(seed: int = 0, duration: float = 0.8, **changes: Any) -> Any:
    config = TrialConfig(task="bongo", controller="pd", duration_s=duration, seed=seed, pushes=PUSHES, **changes)
    return simulate(config, _Recorder)


def _error(result: Any, after_s: float = 0.05) -> float:
    tr = result.trace
    keep = np.asarray(tr["time"]) > after_s
    e = np.asarray(tr["ctrl.roller_est"])[keep] - np.asarray(tr["roller.x"])[keep]
    return float(np.sqrt(np.mean(e**2)))


def test_no_roller_sensor_estimate_error_on_a_short_trial() -> None:
    result = _trial(estimator="no-roller-sensor")
    moved = float(np.ptp(result.trace["roller.x"]))
    # the plate's own noise is 0.5 mm per tick; the force-based estimate is within 1 mm
    assert _error(result) < 1e-3, (_error(result), moved)
    assert moved > 2e-3  # the roller moved: the estimate followed it


def _measurements(trace: Any, plate_x: np.ndarray) -> list[Measurement]:
    """The trace's sensor readings, row by row, with the plate's CoP x replaced."""
    names = [n for n in trace.names if n.startswith("sensor.joint_pos.")]
    joints = [n[len("sensor.joint_pos.") :] for n in names]

    def cols(prefix: str, keys: Any) -> np.ndarray:
        return np.column_stack([np.asarray(trace[f"{prefix}{k}"], float) for k in keys])

    jp, jv, jt = (cols(f"sensor.{g}.", joints) for g in ("joint_pos", "joint_vel", "joint_torque"))
    sides = [f"{s}.{a}" for s in ("left", "right") for a in "xyz"]
    ff, fm = cols("sensor.foot_force.", sides), cols("sensor.foot_moment.", sides)
    iq, ig, ia = cols("sensor.imu_quat.", "wxyz"), cols("sensor.imu_gyro.", "xyz"), cols("sensor.imu_accel.", "xyz")
    bq, bg = cols("sensor.board_quat.", "wxyz"), cols("sensor.board_gyro.", "xyz")
    fz, cy = np.asarray(trace["sensor.plate_force_z"], float), np.asarray(trace["sensor.plate_cop.y"], float)
    t = np.asarray(trace["time"], float)
    return [
        Measurement(
            float(t[i]),
            jp[i],
            jv[i],
            jt[i],
            ff[i].reshape(2, 3),
            fm[i].reshape(2, 3),
            iq[i],
            ig[i],
            ia[i],
            bq[i],
            bg[i],
            float(fz[i]),
            np.array([plate_x[i], cy[i]]),
        )
        for i in range(t.size)
    ]


def test_learned_model_recovers_a_linear_sensor_on_a_trial_and_inverts_it() -> None:
    """A plate whose reading is a known linear map of the roller's position and of the
    trial's own foot loads and plank tilt: the fit from the motion-capture record
    recovers the map, and the ``learned`` estimator reading the trial through it puts
    the roller within 0.5 mm of the truth (the motion capture's noise, 0.3 mm, is what
    the fit sees of the truth)."""
    record = _trial(seed=1)
    tr = record.trace
    period = 1.0 / FORCE_PLATE_RATE_HZ
    phi = trace_regressors(tr, period)
    x = np.asarray(tr["roller.x"], float)
    rng = np.random.default_rng(5)
    # a map of the size of the plate's c·ẍ error: ~1 mm per 100 N or 10 N·m of foot load
    h = np.concatenate([1e-5 * rng.standard_normal(6), 1e-4 * rng.standard_normal(6), [2e-3, 1e-4]])
    a, b = 1.05, 3e-4
    reading = a * x + phi @ h + b + 1e-5 * rng.standard_normal(x.size)
    keep = slice(50, x.size)
    truth = mocap_aligned(mocap_record(tr, 1), 1e-3)
    model = fit_observation_model([reading[keep]], [truth[keep]], [phi[keep]], regressor_names(), hold_period_s=period)
    assert model.coef_truth == pytest.approx(a, rel=0.05)  # the ridge trades it against the collinear tilt
    clean = a * x + phi @ h + b
    assert np.sqrt(np.mean((model.predict(x, phi) - clean)[keep] ** 2)) < 2e-4  # the map, to 0.2 mm
    world = World.load("bongo", "ideal")
    est = LearnedObservationEstimator(world, model)
    state = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    qx = int(world.model.jnt_qposadr[world.model.joint("roller_x").id])
    got = []
    for meas in _measurements(tr, reading):
        est.estimate(meas, state)
        got.append(state.qpos[qx])
    err = np.asarray(got)[keep] - x[keep]
    raw = reading[keep] - x[keep]
    assert np.sqrt(np.mean(err**2)) < 5e-4, np.sqrt(np.mean(err**2))
    assert np.sqrt(np.mean(raw**2)) > 4 * np.sqrt(np.mean(err**2))  # the map mattered


# ---------------------------------------------------------------------- bad values
def test_config_refusals(tmp_path: Path) -> None:
    with pytest.raises(InvalidChoice, match="no-roller-sensor"):
        TrialConfig(task="bongo", estimator="kalman").validate()
    with pytest.raises(InvalidValue, match="needs an observation model"):
        TrialConfig(task="bongo", estimator="learned").validate()
    with pytest.raises(InvalidValue, match="read by estimator 'learned' only"):
        TrialConfig(task="bongo", observation_model=str(tmp_path)).validate()
    with pytest.raises(InvalidValue, match="needs the bongo task"):
        TrialConfig(task="seesaw", estimator="no-roller-sensor").validate()


def _never_run(*args: object, **kwargs: object) -> None:  # pragma: no cover - must not be reached
    raise AssertionError("a rejected command ran a trial")


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--estimator", "kalman"], "valid choices: sensors, truth, learned, no-roller-sensor"),
        (["--estimator", "learned"], "needs an observation model folder"),
        (["--estimator", "learned", "--observation-model", "missing"], "does not exist"),
        (["--estimator", "learned", "--observation-model", "."], "has no model.json"),
        (["--observation-model", "."], "read by estimator 'learned' only"),
    ],
)
def test_cli_refuses_bad_estimators(
    argv: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["run", "bongo", "--controller", "rhc", "--duration", "0.01", *argv], run_trial=_never_run)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert fragment in err, err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--out", "afile"], "is not a folder"),
        (["--out", "m", "--roller-sensing-error", "3"], "roller_sensing_error_s2"),
        (["--out", "m", "--duration", "0.1"], "--duration"),
        (["--roller-sensing-error", "0.001"], "--out"),
    ],
)
def test_observation_model_command_refuses_bad_values(
    argv: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    rc = cli.main(["observation-model", *argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert fragment in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_items_are_registered() -> None:
    from ipcontrol.experiments.reproduce import experiments

    names = experiments()
    assert "learned-observation" in names and "no-roller-sensor" in names
