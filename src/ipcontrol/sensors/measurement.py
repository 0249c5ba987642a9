"""One control tick's sensor readings, as the controller's estimator receives them.

The simulation's :class:`ipcontrol.sim.sensors.SensorSuite` produces them from the
plant (with the configured noise, bias, scale errors and delays); on hardware a driver
would fill the same record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """One control tick's sensor readings (after imperfections and delays).

    Attributes:
        time: time of the tick [s].
        joint_pos, joint_vel, joint_torque: 34-vectors [rad, rad/s, N·m].
        foot_force: (2, 3) ground force on each sole (left, right), sole frame [N].
        foot_moment: (2, 3) ground moment about each sole centre, sole frame [N·m].
        imu_quat: chest orientation, world frame (w, x, y, z).
        imu_gyro: chest angular rate, IMU frame [rad/s].
        imu_accel: chest specific force, IMU frame [m/s²].
        board_quat: plank orientation (identity without a plank).
        board_gyro: plank angular rate, plank frame [rad/s].
        plate_force_z: vertical force on the force plate [N] (0 without a plate).
        plate_cop: centre of pressure on the plate, world x and y [m].
        held: the signal groups (``ipcontrol.sim.config.SIGNALS`` names) that hold
            their last good reading this tick because the reading was not finite or
            stale (the trial loop's input guard, ``ipcontrol.sim.faults``); an
            observer predicts only on such a tick (the fault policy,
            ``ipcontrol.faults``).  Empty: every reading is this tick's.
    """

    time: float
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_torque: np.ndarray
    foot_force: np.ndarray
    foot_moment: np.ndarray
    imu_quat: np.ndarray
    imu_gyro: np.ndarray
    imu_accel: np.ndarray
    board_quat: np.ndarray
    board_gyro: np.ndarray
    plate_force_z: float
    plate_cop: np.ndarray
    held: tuple[str, ...] = ()
