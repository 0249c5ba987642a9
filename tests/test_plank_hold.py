"""The hand that holds the seesaw's plank (``Hold``, thesis §6.1.2 S2/S3): the
disturbance servos the plank's angle, lets go on time, is validated, and leaves
configs without holds alone; the mixing controller's held-plank detector sees it."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.sim.config import Hold, TrialConfig, config_from_dict
from ipcontrol.sim.plant import Disturbances
from ipcontrol.world import World


def test_hold_target_moves_smoothly_then_holds() -> None:
    h = Hold("board", 0.0, 1.0, 0.5, 2.0)
    assert h.end_s == pytest.approx(3.5)
    assert Disturbances.hold_target(h, 0.9, -0.2) == pytest.approx(-0.2)
    assert Disturbances.hold_target(h, 1.25, -0.2) == pytest.approx(-0.1)  # smoothstep midpoint
    assert Disturbances.hold_target(h, 2.0, -0.2) == pytest.approx(0.0)


def test_hold_presses_with_the_servo_moment_and_lets_go() -> None:
    world = World.load("seesaw", "ideal")
    data = world.new_data()
    data.qpos[:] = world.stance_qpos_at(-0.1)
    import mujoco

    mujoco.mj_forward(world.model, data)
    board = world.body_id("board")
    h = Hold("board", -0.1, 0.0, 1.0, 1.0, stiffness_nm_per_rad=1000.0, damping_nms_per_rad=0.0, max_force_n=100.0)
    dist = Disturbances(world, (), 0.0, (h,))
    dist.apply(data, 0.0)  # takes hold at -0.1 rad: no error, no force
    assert np.allclose(data.xfrc_applied[board], 0.0, atol=1e-9)
    dist.apply(data, 1.5)  # target -0.1, angle -0.1
    assert np.allclose(data.xfrc_applied[board], 0.0, atol=1e-9)
    data.qpos[:] = world.stance_qpos_at(-0.12)
    mujoco.mj_forward(world.model, data)
    dist.apply(data, 1.5)
    # 0.02 rad below the target: a moment of +20 N·m about y (raises the angle); at
    # 0.4 m along the tilted plank that is F_z = -20 / (0.4 cos θ), within the 100 N cap
    arm_x = 0.4 * np.cos(-0.12)
    assert data.xfrc_applied[board, 2] == pytest.approx(-20.0 / arm_x, rel=1e-3)
    assert data.xfrc_applied[board, 4] == pytest.approx(20.0, rel=1e-3)
    data.qpos[:] = world.stance_qpos_at(-0.3)
    mujoco.mj_forward(world.model, data)
    dist.apply(data, 1.5)
    assert data.xfrc_applied[board, 2] == pytest.approx(-100.0)  # the hand's strength
    dist.apply(data, 2.0)  # [start, start + move + hold): let go
    assert np.allclose(data.xfrc_applied[board], 0.0)


def test_hold_validation_names_the_bad_value() -> None:
    ok = TrialConfig(task="seesaw", holds=(Hold("board", 0.0, 5.0, 1.0, 1.5),)).validate()
    assert config_from_dict(ok.to_dict()).holds == ok.holds
    with pytest.raises(InvalidChoice, match="unknown hold target 'roller'"):
        TrialConfig(task="seesaw", holds=(Hold("roller", 0.0, 5.0, 1.0, 1.5),)).validate()
    with pytest.raises(InvalidValue, match="task 'bongo' has none"):
        TrialConfig(task="bongo", holds=(Hold("board", 0.0, 5.0, 1.0, 1.5),)).validate()
    with pytest.raises(InvalidValue, match="hold move_s"):
        TrialConfig(task="seesaw", holds=(Hold("board", 0.0, 5.0, 0.0, 1.5),)).validate()
    with pytest.raises(InvalidValue, match="hold angle_rad"):
        TrialConfig(task="seesaw", holds=(Hold("board", float("nan"), 5.0, 1.0, 1.5),)).validate()
