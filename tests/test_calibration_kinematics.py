"""Kinematic calibration (§5.1.1) and on-line zero-offset recalibration (§5.1.2)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.calibration.kinematic import KinematicOptions, calibrate_kinematics
from ipcontrol.calibration.recalibrate import RecalibrationOptions, recalibrate
from ipcontrol.world.world import World

SHORT = {"duration_s": 200.0}


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("stand")


@pytest.mark.parametrize("seed", [3, 4])
def test_kinematic_calibration_recovers_scales_and_offsets(world: World, seed: int) -> None:
    r = calibrate_kinematics(world, KinematicOptions(**SHORT), seed=seed)
    for name in ("scale", "zero_offset"):
        g = r.group(name)
        assert g.error <= g.tolerance, (name, g.error)
        assert g.prior_error > 2 * g.tolerance  # the injected errors were there to remove
    # gravity cannot see a rotation about itself: the upright stand's hip yaws
    unobs = set(r.group("zero_offset").unobservable())
    assert unobs == {j for j in r.group("zero_offset").labels if j.endswith("hip_yaw")}
    assert r.metrics["left_rms_residual_fit_m_s2"] < 0.2 * r.metrics["left_rms_residual_prior_m_s2"]


def test_a_tilted_stand_makes_the_hip_yaw_observable(world: World) -> None:
    r = calibrate_kinematics(world, KinematicOptions(stand_tilt_rad=0.4, **SHORT), seed=5)
    g = r.group("zero_offset")
    assert g.unobservable() == ()
    assert g.error <= g.tolerance


def test_the_foot_accelerometer_alone_cannot_separate_parallel_joints(world: World) -> None:
    r = calibrate_kinematics(world, KinematicOptions(accelerometers="ends", **SHORT), seed=3)
    unobs = set(r.group("zero_offset").unobservable())
    for side in ("left", "right"):
        assert {f"{side}_hip_pitch", f"{side}_knee", f"{side}_ankle_pitch"} <= unobs
    # ... and an offset held to the prior is really wrong: the sum is what the data fix
    g = r.group("zero_offset")
    mask = np.isin(np.array(g.labels), sorted(unobs))
    assert np.max(np.abs(g.recovered[mask] - g.true[mask])) > g.tolerance


@pytest.mark.parametrize("seed", [0, 1])
def test_recalibration_removes_the_seesaw_ankle_roll_offsets(world: World, seed: int) -> None:
    r = recalibrate(world, RecalibrationOptions(), seed=seed)
    assert r.metrics["ankle_roll_offsets_rad"] == {"left_ankle_roll": 0.02, "right_ankle_roll": 0.02}
    for joint, value in r.metrics["ankle_roll_recovered_rad"].items():
        assert abs(value - 0.02) < 0.004, joint
    com = r.group("com_in_feet")
    assert r.metrics["com_error_before_m"] > 0.01  # the ≈ 2 cm of §6.1.3
    assert r.metrics["com_error_after_m"] < com.tolerance
    assert r.group("zero_offset").error <= r.group("zero_offset").tolerance
    assert r.metrics["weighted_rms_fit"] < 1.0  # the residuals are at the noise
