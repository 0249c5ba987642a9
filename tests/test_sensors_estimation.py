"""Sensor imperfections, the force plate, the state estimator and failure detection."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.sim.config import FailureThresholds, SignalNoise, TrialConfig
from ipcontrol.sim.failures import FailureDetector, FootStatus, foot_status
from ipcontrol.sim.sensors import SensorSuite
from ipcontrol.world import World

PERFECT: dict[str, SignalNoise] = {}


def _hold(world: World, data: mujoco.MjData, q0: np.ndarray) -> None:
    tau = 2000 * (q0 - data.qpos[world.actuated_qpos]) - 60 * data.qvel[world.actuated_dofs]
    data.ctrl[:] = tau + data.qfrc_bias[world.actuated_dofs]


def _run(world: World, sensors: SensorSuite, ticks: int, push: float = 0.0) -> list:
    data = world.new_data()
    q0 = world.stance_joint_angles()
    out = []
    for k in range(ticks):
        data.xfrc_applied[world.body_id("pelvis"), 0] = push if 20 <= k < 60 else 0.0
        mujoco.mj_forward(world.model, data)
        out.append((data.qpos.copy(), data.qvel.copy(), sensors.read(data)))
        _hold(world, data, q0)
        for _ in range(2):
            mujoco.mj_step(world.model, data)
    return out


def test_delay_shifts_by_whole_ticks_and_bias_scale_apply() -> None:
    world = World.load("stand", "ideal")
    config = TrialConfig(
        task="stand", signals={"joint_pos": SignalNoise(delay_ms=5.0, bias=0.01), "joint_torque": SignalNoise()}
    )
    clean = _run(
        world, SensorSuite(world, TrialConfig(task="stand", signals=PERFECT), np.random.default_rng(0)), 40, 50
    )
    late = _run(world, SensorSuite(world, config, np.random.default_rng(0)), 40, 50)
    for k in range(5, 40):
        np.testing.assert_allclose(late[k][2].joint_pos, clean[k - 5][2].joint_pos + 0.01, atol=1e-12)
    scaled = TrialConfig(task="stand", signals={"joint_torque": SignalNoise(scale_error_std=0.1)})
    s = _run(world, SensorSuite(world, scaled, np.random.default_rng(0)), 3)
    ratio = s[2][2].joint_torque / clean[2][2].joint_torque
    assert np.std(ratio) > 0.02 and np.all(np.abs(ratio - 1) < 0.6)


def test_zero_offsets_are_seeded_and_persistent() -> None:
    world = World.load("stand", "ideal")
    config = TrialConfig(task="stand", signals=PERFECT, joint_zero_offset_std_rad=0.02)
    a = SensorSuite(world, config, np.random.default_rng(5))
    b = SensorSuite(world, config, np.random.default_rng(5))
    np.testing.assert_array_equal(a.zero_offsets, b.zero_offsets)
    assert 0.005 < np.std(a.zero_offsets) < 0.05


@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_force_plate_reports_roller_position_at_200_hz(plant: str) -> None:
    world = World.load("bongo", plant)
    sensors = SensorSuite(world, TrialConfig(signals=PERFECT, plant=plant), np.random.default_rng(0))
    data = world.new_data()
    q0 = world.stance_joint_angles()
    plate = world.model.body("force_plate").id
    carried = mujoco.mj_getTotalmass(world.model) - world.model.body_subtreemass[plate]
    readings, rollers = [], []
    for k in range(200):
        data.xfrc_applied[world.body_id("roller"), 0] = 40.0 if k < 100 else 0.0
        mujoco.mj_forward(world.model, data)
        fz, cop = sensors.true_plate(data)
        rollers.append(world.prop_state(data).roller_x)
        if k >= 10:  # after the PD has taken the load
            assert fz == pytest.approx(carried * 9.81, rel=0.1)
            assert cop[0] == pytest.approx(rollers[-1], abs=1.5e-3)
        readings.append(sensors.read(data).plate_cop[0])
        _hold(world, data, q0)
        for _ in range(2):
            mujoco.mj_step(world.model, data)
    assert np.ptp(rollers) > 2e-3  # the roller did move
    # zero-order hold at 200 Hz: a new sample every 5 control ticks
    changes = np.count_nonzero(np.diff(readings))
    assert 35 <= changes <= 40


@pytest.mark.parametrize(("task", "plant"), [("stand", "ideal"), ("seesaw", "contact"), ("bongo", "ideal")])
def test_estimator_recovers_the_state_from_perfect_sensors(task: str, plant: str) -> None:
    world = World.load(task, plant)
    sensors = SensorSuite(world, TrialConfig(task=task, plant=plant, signals=PERFECT), np.random.default_rng(0))
    estimator = KinematicEstimator(world.instance())
    est = EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)
    errors = []
    for qpos, qvel, meas in _run(world, sensors, 120, push=80.0)[30:]:
        estimator.estimate(meas, est)
        dq = np.zeros(world.nv)
        mujoco.mj_differentiatePos(world.model, dq, 1.0, qpos, est.qpos)
        errors.append((np.abs(dq[:40]).max(), np.abs(est.qvel[:40] - qvel[:40]).max()))
    q_err, v_err = np.max(errors, axis=0)
    assert q_err < 5e-4  # [rad or m]: weld compliance and the plate's 200 Hz hold
    assert v_err < 0.05  # [rad/s or m/s]


def _status(**kw: np.ndarray) -> FootStatus:
    base = {
        "normal_force": np.array([450.0, 450.0]),
        "cop": np.zeros((2, 2)),
        "cop_margin": np.array([0.04, 0.04]),
        "tangential_ratio": np.array([0.1, 0.1]),
        "slip": np.zeros(2),
        "lift": np.zeros(2),
        "tilt": np.zeros(2),
    }
    base.update(kw)
    return FootStatus(**base)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"normal_force": np.array([450.0, 5.0])}, "foot_lifted"),
        ({"cop_margin": np.array([-0.001, 0.04])}, "foot_rolled"),
        ({"tangential_ratio": np.array([1.5, 0.1])}, "foot_slipped"),
        ({}, None),
    ],
)
def test_ideal_plant_foot_failures_from_constraint_wrench(change: dict, reason: str | None) -> None:
    world = World.load("stand", "ideal")
    data = world.new_data()
    detector = FailureDetector(world, FailureThresholds())
    prop = world.prop_state(data)
    assert detector.check(data, _status(**change), prop, 0.0, False) == reason


def test_stance_cop_is_inside_both_soles() -> None:
    world = World.load("stand", "ideal")
    sensors = SensorSuite(world, TrialConfig(task="stand", signals=PERFECT), np.random.default_rng(0))
    readings = [m for _, _, m in _run(world, sensors, 400)[-100:]]
    force = np.mean([m.foot_force for m in readings], axis=0)
    moment = np.mean([m.foot_moment for m in readings], axis=0)
    status = foot_status(world, world.new_data(), force, moment)
    assert np.all(status.normal_force > 300)
    assert np.all(status.cop_margin > 0.02)
    soles = 2 * world.model.body_mass[world.sole_bodies["left"]]
    assert np.sum(status.normal_force) == pytest.approx((92.0 - soles) * 9.81, rel=0.01)


def test_detector_flags_non_finite_and_board_on_floor() -> None:
    world = World.load("bongo", "ideal")
    data = world.new_data()
    detector = FailureDetector(world, FailureThresholds())
    qpos, qvel = world.stance_qpos(), np.zeros(world.nv)
    world.set_prop_coordinates(qpos, qvel, board_angle=0.45)
    data.qpos[:] = qpos
    mujoco.mj_forward(world.model, data)
    assert detector.check(data, _status(), world.prop_state(data), 900.0, False) == "board_touched_floor"
    data.qvel[0] = np.nan
    assert detector.check(data, _status(), world.prop_state(data), 900.0, False) == "non_finite_state"
