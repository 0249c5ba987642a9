"""Inertial identification (§5.3) and the identified model in a trial (--model-from)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ipcontrol.calibration.inertial import InertialOptions, identify_inertia
from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.calibration import write_outputs
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.context import controller_context, model_errors_for, plant_world_for
from ipcontrol.world.model_errors import IDENTIFIED_MODEL_FILE, load_identified_model
from ipcontrol.world.world import World

FAST = {"duration_s": 60.0, "postures": 60}


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, Path]:
    opts = InertialOptions(**FAST)
    result = identify_inertia(World.load("stand"), opts, seed=101)
    out = tmp_path_factory.mktemp("inertial")
    write_outputs(result, out, opts, 101)
    return result, out


def test_identification_recovers_what_the_data_determine(identified: tuple[object, Path]) -> None:
    result, _ = identified
    for name in (
        "stand_subspace_error",
        "stand_torque_scale",
        "standing_subspace_error",
        "umbilical_force",
        "total_mass",
    ):
        g = result.group(name)  # type: ignore[attr-defined]
        assert g.error <= g.tolerance, (name, g.error)
    assert abs(result.group("umbilical_force").recovered[0] - 40.0) < 2.0  # type: ignore[attr-defined]
    m = result.metrics  # type: ignore[attr-defined]
    assert m["torque_fit_rms_nm"] < 0.7 * m["torque_fit_rms_prior_nm"]
    assert m["com_error_identified_m"] < 0.5 * m["com_error_prior_m"]
    assert m["mass_error_identified_mean_abs_rel"] < m["mass_error_prior_mean_abs_rel"]
    # static standing data cannot see inertias: far fewer directions than parameters
    assert m["standing_rank"] < m["standing_parameters"] / 4


def test_another_seed_identifies_too() -> None:
    result = identify_inertia(World.load("stand"), InertialOptions(**FAST), seed=7)
    assert result.group("umbilical_force").error <= result.group("umbilical_force").tolerance
    assert result.group("total_mass").error <= result.group("total_mass").tolerance
    # the fit with the load cells' scales as unknowns: the load fixes the scales of the
    # joints it loads, near the true ones; the lightly loaded ones are reported as such
    g = result.group("stand_torque_scale")
    assert g.error <= g.tolerance < g.prior_error
    assert {"left_knee", "right_knee", "left_hip_pitch"} <= set(result.metrics["loaded_joints"])
    assert {"left_hip_yaw", "left_ankle_roll"} <= set(g.unobservable())


def test_the_prior_is_the_trials_perturbed_model(identified: tuple[object, Path]) -> None:
    _, out = identified
    bodies = json.loads((out / IDENTIFIED_MODEL_FILE).read_text())["bodies"]
    cfg = TrialConfig(task="bongo", controller="rhc", seed=101, mass_error=0.25)
    world = plant_world_for(cfg)
    perturbed = model_errors_for(cfg, world).perturbed(world)
    for name, b in bodies.items():
        assert b["mass_prior"] == pytest.approx(float(perturbed.model.body(name).mass[0]), abs=1e-12)


def test_model_from_puts_the_identified_model_in_the_controller(identified: tuple[object, Path]) -> None:
    _, out = identified
    bodies = load_identified_model(out)
    cfg = TrialConfig(task="bongo", controller="rhc", seed=101, mass_error=0.25, model_from=str(out))
    cfg.validate()
    ctx = controller_context(cfg, builds_models=True)
    for name, b in bodies.items():
        assert float(ctx.model_world.model.body(name).mass[0]) == pytest.approx(b["mass"])
    plant = plant_world_for(cfg)
    assert float(ctx.world.model.body("torso").mass[0]) == float(plant.model.body("torso").mass[0])  # "models" scope
    ctx_c = controller_context(cfg.replace(mass_error_scope="controller"), builds_models=True)
    assert float(ctx_c.world.model.body("torso").mass[0]) == pytest.approx(bodies["torso"]["mass"])
    factors = ctx.model_errors.mass_factors
    assert np.all(factors > 0)
    # the default (no model_from) draws the masses as before
    plain = model_errors_for(cfg.replace(model_from=""), plant)
    assert plain.identified is None
    assert not np.allclose(plain.mass_factors, factors)


def test_model_from_a_folder_without_a_model_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(InvalidValue, match="cannot read the identified model"):
        TrialConfig(task="bongo", model_from=str(tmp_path)).validate()
    (tmp_path / IDENTIFIED_MODEL_FILE).write_text('{"bodies": {"torso": {"mass": -1}}}')
    with pytest.raises(InvalidValue, match="not an identified model"):
        load_identified_model(tmp_path)


def test_model_from_subtracts_identified_zero_offsets(tmp_path: Path) -> None:
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.world.model_errors import IDENTIFIED_OFFSETS_FILE

    fit = {"groups": {"zero_offset": {"parameters": {"left_ankle_roll": {"recovered": 0.019}}}}}
    (tmp_path / IDENTIFIED_OFFSETS_FILE).write_text(json.dumps(fit))
    cfg = TrialConfig(task="stand", duration_s=0.01, joint_zero_offsets_rad={"left_ankle_roll": 0.02}, signals={})
    plain = run_trial(cfg).trace
    fixed = run_trial(cfg.replace(model_from=str(tmp_path))).trace
    col, true = "sensor.joint_pos.left_ankle_roll", "q.left_ankle_roll"
    assert plain[col][0] - plain[true][0] == pytest.approx(0.02, abs=1e-9)
    assert fixed[col][0] - fixed[true][0] == pytest.approx(0.001, abs=1e-9)
    other = "sensor.joint_pos.right_ankle_roll"
    assert fixed[other][0] == plain[other][0]
    with pytest.raises(InvalidValue, match="neither"):
        (tmp_path / "empty").mkdir()
        TrialConfig(task="stand", model_from=str(tmp_path / "empty")).validate()
