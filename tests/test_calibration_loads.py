"""Joint load cells (§5.2.1) and foot load cells (§5.2.2)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.calibration.foot_load import BLOWUP_FACTOR, FootLoadOptions, calibrate_foot_load, fit_ridge
from ipcontrol.calibration.joint_load import JointLoadOptions, calibrate_joint_load
from ipcontrol.sensors.calibration import FootBridges, LinearCalibration
from ipcontrol.world.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("stand")


@pytest.mark.parametrize("seed", [2, 5])
def test_joint_load_cells_recover_scale_and_offset(world: World, seed: int) -> None:
    r = calibrate_joint_load(world, JointLoadOptions(hold_s=0.8), seed=seed)
    for name in ("torque_scale", "torque_offset"):
        g = r.group(name)
        assert g.error <= g.tolerance, (name, g.error)
        assert g.prior_error > 3 * g.tolerance
    assert len(r.data["pulls"]["raw"]) == 4 * len(r.group("torque_scale").labels)


def test_a_short_filament_spoils_the_calibration(world: World) -> None:
    """Fig. 5.2: the gauge's placement error turns a short filament far off its line."""
    r = calibrate_joint_load(world, JointLoadOptions(hold_s=0.8, filament_length_m=0.05), seed=2)
    assert r.group("torque_scale").error > r.group("torque_scale").tolerance


def test_linear_calibration_inverts() -> None:
    cal = LinearCalibration.drawn(5, 0.1, 2.0, np.random.default_rng(0))
    x = np.random.default_rng(1).standard_normal((3, 5))
    np.testing.assert_allclose(cal.value(cal.raw(x)), x, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_foot_load_cells_need_the_ridge_term(world: World, seed: int) -> None:
    r = calibrate_foot_load(world, seed=seed)
    for side in world.sole_sites:
        g = r.group(f"{side}_wrench_error")
        assert g.error <= g.tolerance
        m = r.metrics[side]
        # without the ridge term the redundant bridges get very large coefficients ...
        assert m["coefficient_blowup"] >= BLOWUP_FACTOR
        # ... that fit noise: the held-out wrench is read worse
        assert m["held_out_rms_no_ridge"] > m["held_out_rms_ridge"]


def test_ridge_fit_is_exact_without_noise() -> None:
    rng = np.random.default_rng(4)
    bridges = FootBridges.drawn(rng, noise_std=0.0, nonlinearity=0.0)
    w = rng.uniform(-1, 1, (30, 6))
    e = w @ bridges.sensitivity.T
    c = fit_ridge(e, w, 0.0)
    np.testing.assert_allclose(e @ c.T, w, atol=1e-9)


def test_foot_load_options_are_validated() -> None:
    with pytest.raises(ValueError, match="samples"):
        FootLoadOptions(samples=2)
