"""The load-cell calibrations in a trial's loop (§5.2.1, §5.2.2; ``calibration_from``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol.calibration.foot_load import FootLoadOptions, calibrate_foot_load, foot_cells_truth
from ipcontrol.calibration.joint_load import JointLoadOptions, calibrate_joint_load, joint_cells_truth
from ipcontrol.calibration.sensor_loop import load_calibration
from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.calibration import write_outputs
from ipcontrol.sensors.calibration import WRENCH_SCALE, FootBridges, LinearCalibration
from ipcontrol.sensors.load_cells import LoadCellStage, nominal_foot_matrix
from ipcontrol.sensors.measurement import Measurement
from ipcontrol.sim.config import TrialConfig
from ipcontrol.world.world import World

FORCE_TOLERANCE_N = 5.0
"""In-trial bound on a fitted foot cell's force error, RMS over axes and ticks: 0.5 % of
full scale (the standing load is about half of it)."""
MOMENT_TOLERANCE_NM = 0.25
"""The same for the moments (0.5 % of their full scale)."""
TORQUE_TOLERANCE_NM = 0.5
"""In-trial bound on a fitted joint cell's torque error (the joint-load fit's offset
tolerance)."""


def _measurement(rng: np.random.Generator, n: int = 34) -> Measurement:
    return Measurement(
        time=0.0,
        joint_pos=np.zeros(n),
        joint_vel=np.zeros(n),
        joint_torque=rng.normal(0, 30, n),
        foot_force=np.array([[5.0, -3.0, 450.0], [-2.0, 4.0, 380.0]]),
        foot_moment=np.array([[0.4, -1.0, 0.2], [-0.3, 2.0, -0.1]]),
        imu_quat=np.array([1.0, 0, 0, 0]),
        imu_gyro=np.zeros(3),
        imu_accel=np.zeros(3),
        board_quat=np.array([1.0, 0, 0, 0]),
        board_gyro=np.zeros(3),
        plate_force_z=0.0,
        plate_cop=np.zeros(2),
    )


def test_the_stage_reads_exactly_through_the_true_calibrations() -> None:
    rng = np.random.default_rng(3)
    idx = np.array([2, 5, 7])
    truth = LinearCalibration.drawn(3, 0.05, 3.0, rng)
    cells = tuple(FootBridges.drawn(rng, noise_std=0.0, nonlinearity=0.0) for _ in range(2))
    meas = _measurement(rng)

    def stage(read: LinearCalibration, feet: tuple[np.ndarray, ...]) -> LoadCellStage:
        return LoadCellStage(idx, ("a", "b", "c"), truth, read, cells, feet, np.random.default_rng(0))

    exact_feet = tuple(np.linalg.pinv(c.sensitivity) for c in cells)
    exact = stage(truth, exact_feet).read(meas)
    np.testing.assert_allclose(exact.joint_torque, meas.joint_torque, atol=1e-9)
    np.testing.assert_allclose(exact.foot_force, meas.foot_force, atol=1e-9)
    np.testing.assert_allclose(exact.foot_moment, meas.foot_moment, atol=1e-9)
    # read uncalibrated: the joint cells give their raw values, (τ − offset) / scale
    got = stage(LinearCalibration.identity(3), exact_feet).read(meas).joint_torque
    np.testing.assert_allclose(got[idx], (meas.joint_torque[idx] - truth.offset) / truth.scale, atol=1e-9)
    np.testing.assert_array_equal(np.delete(got, idx), np.delete(meas.joint_torque, idx))
    # the feet read through the cell design's matrix: e = P w, w' = C_design P w
    design = cells[0].sensitivity + 0.05
    feet = stage(truth, (nominal_foot_matrix(design), exact_feet[1])).read(meas)
    u = np.concatenate([meas.foot_force[0], meas.foot_moment[0]]) / WRENCH_SCALE
    want = np.linalg.pinv(design) @ cells[0].sensitivity @ u * WRENCH_SCALE
    np.testing.assert_allclose(np.concatenate([feet.foot_force[0], feet.foot_moment[0]]), want, atol=1e-9)


def test_the_rigs_calibrate_the_cells_a_trial_carries() -> None:
    world = World.load("stand")
    r = calibrate_foot_load(world, seed=4)
    cells = foot_cells_truth(tuple(world.sole_sites), FootLoadOptions(), 4)
    fitted = np.asarray(r.metrics["left_calibration_matrix"])
    # the fitted matrix inverts this seed's left cell, not the other one
    assert np.abs(fitted @ cells["left"].sensitivity - np.eye(6)).max() < 0.02
    assert np.abs(fitted @ cells["right"].sensitivity - np.eye(6)).max() > 0.05
    truth = joint_cells_truth(14, JointLoadOptions(), 4)
    other = joint_cells_truth(14, JointLoadOptions(), 5)
    assert not np.allclose(truth.scale, other.scale)


@pytest.fixture(scope="module")
def fits(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Each seed's foot-load fit, and for seed 0 the joint-load fit too."""
    world = World.load("stand")
    out = {}
    for seed in (0, 1):
        d = tmp_path_factory.mktemp(f"cal{seed}")
        write_outputs(calibrate_foot_load(world, seed=seed), d, FootLoadOptions(), seed)
        out[seed] = d
    jopts = JointLoadOptions(hold_s=0.8)
    write_outputs(calibrate_joint_load(world, jopts, seed=0), out[0], jopts, 0)
    return out


def _errors(trace: Any, plain: Any, signal: str, cols: list[str] | None = None) -> float:
    """RMS over ``cols`` (default: every channel of ``signal``) and ticks of trace − plain."""
    cols = cols or [c for c in plain.columns if c.startswith(f"sensor.{signal}.")]
    d = np.array([np.asarray(trace[c]) - np.asarray(plain[c]) for c in cols])
    return float(np.sqrt(np.mean(d**2)))


@pytest.mark.parametrize("seed", [0, 1])
def test_a_trial_reads_the_foot_wrench_through_the_fitted_matrix(seed: int, fits: dict[int, Path]) -> None:
    """§5.2.2 closed: the controller's foot wrench, read from the bridges through the
    fitted 6×8 matrix, matches the true wrench; through the cell's design matrix (the
    bridges uncalibrated) it does not.  Perfect sensors otherwise, and the ``pd``
    controller, which reads no load cell, so the three trials move alike."""
    from ipcontrol.experiments.trial import run_trial

    cfg = TrialConfig(task="stand", duration_s=0.2, seed=seed, signals={})
    plain = run_trial(cfg).trace  # the suite's readings: the true wrench
    fitted = run_trial(cfg.replace(calibration_from=str(fits[seed])))
    raw = run_trial(cfg.replace(calibration_from="nominal"))
    np.testing.assert_array_equal(fitted.trace["q.left_knee"], plain["q.left_knee"])
    f_fit, m_fit = _errors(fitted.trace, plain, "foot_force"), _errors(fitted.trace, plain, "foot_moment")
    f_raw, m_raw = _errors(raw.trace, plain, "foot_force"), _errors(raw.trace, plain, "foot_moment")
    assert f_fit <= FORCE_TOLERANCE_N and m_fit <= MOMENT_TOLERANCE_NM, (f_fit, m_fit)
    assert f_raw > FORCE_TOLERANCE_N and m_raw > MOMENT_TOLERANCE_NM, (f_raw, m_raw)
    report = fitted.summary["load_cells"]
    assert report["foot_force_rms_error_n"] == pytest.approx(f_fit)
    assert report["calibration"]["foot_wrench"].endswith("foot-load.json")
    if seed == 0:  # the joint cells read through the fitted scale and offset
        legs = [f"sensor.joint_torque.{j}" for j in report["joints"]]
        t_fit, t_raw = (
            _errors(fitted.trace, plain, "joint_torque", legs),
            _errors(raw.trace, plain, "joint_torque", legs),
        )
        assert t_fit <= TORQUE_TOLERANCE_NM < t_raw, (t_fit, t_raw)
    else:  # the folder has no joint-load fit: those cells are read uncalibrated
        assert report["calibration"]["joint_torque"] == "nominal"


def test_a_fit_of_another_seed_or_no_fit_is_refused(fits: dict[int, Path], tmp_path: Path) -> None:
    with pytest.raises(InvalidValue, match=r"seed 1.*seed is 0"):
        TrialConfig(task="stand", seed=0, calibration_from=str(fits[1])).validate()
    assert load_calibration("nominal") == {"joint": None, "foot": None}
    with pytest.raises(InvalidValue, match="neither"):
        load_calibration(str(tmp_path))
    with pytest.raises(InvalidValue, match="'nominal' or a folder"):
        TrialConfig(task="stand", calibration_from=str(tmp_path / "nope")).validate()
    (tmp_path / "foot-load.json").write_text('{"metrics": {"left_calibration_matrix": [[1.0]]}}')
    with pytest.raises(InvalidValue, match="cannot be read"):
        load_calibration(str(tmp_path))
