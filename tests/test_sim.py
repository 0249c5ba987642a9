"""The plant simulation: determinism, the issue's balance/fall trials, disturbances,
model errors and configuration checks."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.experiments import run_trial
from ipcontrol.sim import FAILURE_REASONS, SUMMARY_KEYS, Push, TrialConfig
from ipcontrol.sim.config import SignalNoise, config_from_dict
from ipcontrol.sim.context import controller_context
from ipcontrol.sim.plant import Disturbances
from ipcontrol.world import World


def test_same_seed_gives_identical_traces() -> None:
    config = TrialConfig(task="bongo", plant="ideal", duration_s=0.3, seed=7, mass_error=0.1)
    a = run_trial(config)
    b = run_trial(config)
    assert a.trace.equals(b.trace)
    c = run_trial(config.replace(seed=8))
    assert not a.trace.equals(c.trace)


def test_summary_has_documented_keys() -> None:
    result = run_trial(TrialConfig(task="stand", duration_s=0.05))
    for key in SUMMARY_KEYS:
        assert key in result.summary
    assert result.summary["balanced"] is True
    assert result.summary["failure"] is None


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_stand_pd_survives_30n_push(plant: str) -> None:
    config = TrialConfig(task="stand", plant=plant, duration_s=10.0, pushes=(Push("pelvis", 30.0, 2.0, 0.2),))
    result = run_trial(config)
    s = result.summary
    assert s["balanced"], s
    pushed = result.trace["push.x"]
    assert pushed.max() == pytest.approx(30.0)
    assert np.count_nonzero(pushed) == pytest.approx(200, abs=1)
    # the push moved the robot measurably, and it came back
    com = result.trace["com.x"]
    assert np.ptp(com) > 1e-4
    assert abs(com[-1] - com[0]) < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_bongo_pd_falls_with_a_named_reason(plant: str) -> None:
    result = run_trial(TrialConfig(task="bongo", plant=plant, duration_s=10.0))
    s = result.summary
    assert not s["balanced"]
    assert s["failure"] in FAILURE_REASONS
    assert 0.0 < s["failure_time_s"] < 10.0
    assert result.trace["time"][-1] == pytest.approx(s["failure_time_s"])


def test_pushes_and_umbilical_apply_at_the_right_times() -> None:
    world = World.load("bongo", "ideal")
    dist = Disturbances(world, (Push("roller", -50.0, 1.0, 0.2),), umbilical_n=30.0)
    data = world.new_data()
    roller, pelvis = world.body_id("roller"), world.body_id("pelvis")
    dist.apply(data, 0.5)
    assert data.xfrc_applied[roller, 0] == 0.0
    assert data.xfrc_applied[pelvis, 0] == 30.0
    dist.apply(data, 1.1)
    assert data.xfrc_applied[roller, 0] == -50.0
    dist.apply(data, 1.2)  # the window is [start, start + duration)
    assert data.xfrc_applied[roller, 0] == 0.0


def test_mass_error_changes_only_the_controllers_model() -> None:
    config = TrialConfig(task="bongo", mass_error=0.25, seed=3)
    context_a = controller_context(config)
    ctrl_a, factors_a = context_a.world, context_a.model_errors.mass_factors
    factors_b = controller_context(config).model_errors.mass_factors
    nominal = World.load("bongo", "ideal")
    ids = ctrl_a.humanoid_body_ids()
    np.testing.assert_allclose(ctrl_a.model.body_mass[ids], nominal.model.body_mass[ids] * factors_a[ids])
    assert np.all((factors_a[ids] >= 0.75) & (factors_a[ids] <= 1.25))
    assert np.ptp(factors_a[ids]) > 0.1
    np.testing.assert_array_equal(factors_a, factors_b)
    # the props are not part of the humanoid's links
    assert factors_a[ctrl_a.body_id("board")] == 1.0


def test_config_round_trips_through_dict() -> None:
    config = TrialConfig(
        task="seesaw",
        pushes=(Push("board", 20.0, 1.0, 0.5),),
        signals={"joint_pos": SignalNoise(delay_ms=5.0)},
        umbilical_n=40.0,
    )
    assert config_from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"task": "moon"}, "unknown task 'moon'; valid choices: stand, seesaw, bongo"),
        ({"plant": "soft"}, "unknown plant 'soft'; valid choices: ideal, contact"),
        ({"controller": "magic"}, "unknown controller 'magic'; valid choices: pd"),
        ({"duration_s": -1.0}, "duration_s must be a finite number in (0, 3600], got -1.0"),
        ({"mass_error": float("nan")}, "mass_error must be a finite number in [0, 0.9], got nan"),
        ({"signals": {"sonar": SignalNoise()}}, "unknown signal 'sonar'; valid choices: joint_pos"),
    ],
)
def test_bad_configs_name_the_value_and_choices(changes: dict, message: str) -> None:
    with pytest.raises((InvalidChoice, InvalidValue)) as info:
        run_trial(TrialConfig(**{"duration_s": 0.01, **changes}))
    assert message in str(info.value)


def test_unknown_push_target_lists_bodies() -> None:
    with pytest.raises(InvalidChoice, match=r"unknown body 'wing'; valid choices: .*roller"):
        run_trial(TrialConfig(task="bongo", duration_s=0.01, pushes=(Push("wing", 1.0, 0.0, 0.1),)))


@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_initial_board_angle_puts_the_seesaw_end_on_the_floor(plant: str) -> None:
    import mujoco

    world = World.load("seesaw", plant)
    qpos = world.stance_qpos_at(board_angle=-0.1745)
    data = world.new_data()
    data.qpos[:] = qpos
    mujoco.mj_forward(world.model, data)
    prop = world.prop_state(data)
    assert prop.board_angle == pytest.approx(-0.1745)
    assert prop.board_lowest_z == pytest.approx(0.0, abs=2e-4)  # the end touches the floor
    for side, sid in world.sole_sites.items():  # the soles kept their places on the plank
        hp, hm = data.xpos[world.support_body], data.xmat[world.support_body].reshape(3, 3)
        np.testing.assert_allclose(hm.T @ (data.site_xpos[sid] - hp), world.sole_in_support[side][0], atol=1e-9)
    result = run_trial(TrialConfig(task="seesaw", plant=plant, duration_s=0.05, initial_board_angle_rad=-0.1745))
    assert result.trace["board.angle"][0] == pytest.approx(-0.1745)


def test_deterministic_zero_offsets_and_their_validation() -> None:
    config = TrialConfig(task="stand", duration_s=0.01, signals={}, joint_zero_offsets_rad={"left_ankle_roll": 0.02})
    result = run_trial(config)
    offset = result.trace["sensor.joint_pos.left_ankle_roll"] - result.trace["q.left_ankle_roll"]
    np.testing.assert_allclose(offset, 0.02, atol=1e-12)
    with pytest.raises(InvalidChoice, match=r"unknown joint 'left_ankle'; valid choices: torso_yaw"):
        run_trial(config.replace(joint_zero_offsets_rad={"left_ankle": 0.02}))
    with pytest.raises(InvalidValue, match="need a task with a board"):
        run_trial(config.replace(initial_board_angle_rad=0.1))


def test_vertical_push_off_centre_applies_its_moment() -> None:
    world = World.load("seesaw", "ideal")
    data = world.new_data()
    board = world.body_id("board")
    dist = Disturbances(world, (Push("board", -100.0, 0.0, 1.0, axis="z", offset_m=0.4),), umbilical_n=0.0)
    dist.apply(data, 0.5)
    np.testing.assert_allclose(data.xfrc_applied[board, :3], [0.0, 0.0, -100.0])
    # r × F with r = 0.4 x̂ (plank level) and F = −100 ẑ: a moment of +40 N·m about y,
    # which lowers the plank's +x end (positive board angle)
    np.testing.assert_allclose(data.xfrc_applied[board, 3:], [0.0, 40.0, 0.0], atol=1e-9)
    with pytest.raises(InvalidChoice, match="unknown push axis 'w'; valid choices: x, y, z"):
        TrialConfig(task="seesaw", pushes=(Push("board", 1.0, 0.0, 1.0, axis="w"),)).validate()
