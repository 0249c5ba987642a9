"""TALOS (``--robot talos``, example-robot-data's URDF) with the same controllers.

The 10 s trials of docs/reproduction.md ("A second humanoid") are
``ipcontrol reproduce talos-*``; these are their short versions."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol import run_trial
from ipcontrol.experiments.talos import MIXING_RULE, _modes, umbilical_lever
from ipcontrol.sim import Push, TrialConfig
from ipcontrol.world.robot import load_robot
from ipcontrol.world.robot_mjcf import robot_scale, robot_summary
from ipcontrol.world.world import World


@pytest.fixture(scope="module")
def stand() -> World:
    return World.load("stand", robot="talos")


def test_talos_is_built_from_its_urdf(stand: World) -> None:
    robot = load_robot("talos")
    joints, mass, height = robot_summary(robot)
    assert joints == 30 and stand.nu == 30 and stand.nv == 36
    assert mass == pytest.approx(90.27, abs=0.05)
    assert 1.6 < height < 1.8
    limits = dict(zip(stand.actuated_joints, stand.torque_limits, strict=True))
    assert limits["leg_left_4_joint"] == 300.0 and limits["arm_left_5_joint"] == 3.0  # the URDF's efforts
    assert not any("gripper" in stand.model.joint(j).name for j in range(stand.model.njnt))
    assert stand.body_id("pelvis") == stand.model.body("base_link").id
    assert stand.sole_half_size == (0.105, 0.065)
    assert robot_scale(robot) == pytest.approx(0.942, abs=0.001)
    # the stance: both soles flat on the floor, 0.188 m apart, CoM above their middle
    d = stand.new_data()
    left, right = (d.site_xpos[stand.sole_sites[s]] for s in ("left", "right"))
    assert abs(left[2]) < 1e-6 and abs(right[2]) < 1e-6
    assert np.linalg.norm(left - right) == pytest.approx(0.2 * robot_scale(robot), abs=1e-6)
    com = d.subtree_com[stand.root_body] - 0.5 * (left + right)
    assert abs(com[1]) < 1e-9  # forward (world y): solved
    assert abs(com[0]) < 2e-3  # lateral: the URDF's masses are 1.2 mm off the mid-plane


@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_base_controller_stands_through_a_40n_push(plant: str) -> None:
    config = TrialConfig(
        task="stand",
        plant=plant,
        controller="base",
        duration_s=1.5,
        pushes=(Push("pelvis", 40.0, 0.5, 0.2),),
        robot="talos",
    )
    r = run_trial(config)
    assert r.summary["balanced"], r.summary
    assert r.summary["robot"] == "talos"
    assert r.summary["min_cop_margin_m"] > 0.01


def test_fixed_body_model_has_table_3_2_structure() -> None:
    talos = _modes("talos")
    kinds = talos["mode_kinds"]
    assert kinds[0] == "unstable real" and kinds[1] == kinds[2] == "stable oscillating"
    assert kinds[3] == "stable real"
    lam = [complex(*ev) for ev in talos["eigenvalues"]]
    assert 1.5 < abs(lam[0]) < 2.1 and abs(lam[1]) < 1 and 0.3 < abs(lam[3]) < 0.8


def test_mixing_stands_with_an_umbilical_and_a_push() -> None:
    config = TrialConfig(
        task="stand",
        controller="mixing",
        duration_s=1.0,
        umbilical_n=20.0,
        pushes=(Push("pelvis", 30.0, 0.5, 0.2),),
        robot="talos",
    )
    r = run_trial(config)
    assert r.summary["balanced"], r.summary
    assert np.asarray(r.trace["ctrl.fallbacks"])[-1] == 0


def test_mixing_stands_with_the_40n_umbilical_and_a_push_under_the_rule() -> None:
    """The thesis's 40 N umbilical with the mixing rule for umbilical trials (docs/robots.md):
    the push just after the switch to the mixer, where the trial is hardest."""
    config = TrialConfig(
        task="stand",
        controller="mixing",
        duration_s=1.0,
        umbilical_n=40.0,
        pushes=(Push("pelvis", 30.0, 0.5, 0.2),),
        controller_options=MIXING_RULE,
        robot="talos",
    )
    r = run_trial(config)
    assert r.summary["balanced"], r.summary
    assert r.summary["min_cop_margin_m"] > 0.02
    assert np.asarray(r.trace["ctrl.fallbacks"])[-1] == 0


def test_the_umbilical_loads_talos_harder_than_the_generated_humanoid() -> None:
    """Why the 40 N umbilical is the harder trial on TALOS (docs/robots.md): its pelvis
    is higher and its feet closer, so the same force shifts its static CoP by a larger
    fraction of its half stance."""
    ours, talos = umbilical_lever("humanoid"), umbilical_lever("talos")
    assert ours["height_m"] == pytest.approx(0.90, abs=0.01) and talos["height_m"] == pytest.approx(1.00, abs=0.01)
    assert ours["half_stance_m"] == pytest.approx(0.10, abs=1e-6) and talos["half_stance_m"] < 0.095
    assert talos["shift_per_n"] > 1.15 * ours["shift_per_n"]


def test_rhc_balances_on_the_bongo_board() -> None:
    r = run_trial(TrialConfig(task="bongo", controller="rhc", duration_s=1.0, robot="talos"))
    assert r.summary["balanced"], r.summary
    assert r.summary["max_abs_board_angle_rad"] < 0.1
