"""The robot's sensors and their imperfections (thesis §1.1, §5, §6.2).

Signal groups (:data:`ipcontrol.sim.config.SIGNALS`, each in one unit):

``joint_pos``          34 joint angles [rad] (potentiometers: zero offsets, §5.1)
``joint_vel``          34 joint rates [rad/s]
``joint_torque``       34 joint torques [N·m] (load cells: scale errors, §5.2.1)
``foot_force``         per sole, the ground's force on the sole, sole frame [N]
``foot_moment``        per sole, its moment about the sole centre [N·m] (§5.2.2)
``imu_orientation``    chest IMU orientation (world frame quaternion) [rad errors]
``imu_gyro``           chest angular rate, IMU frame [rad/s]
``imu_accel``          chest specific force, IMU frame [m/s²] (§1.1)
``board_orientation``  plank IMU orientation (seesaw §6.1.1; bongo too) [rad]
``board_gyro``         plank angular rate, plank frame [rad/s]
``plate_force``        vertical load on the force plate under the roller [N]
``plate_cop``          its centre of pressure, world x and y [m]; the plate is
                       processed at 200 Hz (zero-order hold) (§6.2)

Each group takes white noise, a constant bias, a per-channel scale error and a
transport delay (whole control ticks).  For orientations, noise and bias are small
rotations about the world axes (bias: about world y, the robot's sagittal axis).
All random draws come from the trial's seeded generator, so traces are bit-for-bit
repeatable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from ipcontrol.sim.config import SignalNoise, TrialConfig
from ipcontrol.world import props as P
from ipcontrol.world.world import World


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


def _adr(model: mujoco.MjModel, name: str) -> slice:
    sid = model.sensor(name).id
    a, n = int(model.sensor_adr[sid]), int(model.sensor_dim[sid])
    return slice(a, a + n)


def _rotate_quat(quat: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Pre-multiply ``quat`` by the rotation ``rotvec`` (world frame) [rad]."""
    dq = np.zeros(4)
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return quat.copy()
    mujoco.mju_axisAngle2Quat(dq, rotvec / angle, angle)
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, dq, quat)
    return out


class _Channel:
    """Noise, bias, scale and delay for one signal group of fixed width."""

    def __init__(self, spec: SignalNoise, width: int, delay_ticks: int, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.scale = 1.0 + spec.scale_error_std * rng.standard_normal(width) if spec.scale_error_std else np.ones(width)
        self.buffer: deque[np.ndarray] = deque(maxlen=delay_ticks + 1)

    def corrupt(self, value: np.ndarray) -> np.ndarray:
        out = value * self.scale + self.spec.bias
        if self.spec.noise_std:
            out = out + self.spec.noise_std * self.rng.standard_normal(value.shape)
        return out

    def delayed(self, value: np.ndarray) -> np.ndarray:
        self.buffer.append(value)
        return self.buffer[0]


class SensorSuite:
    """Reads the plant's sensors each control tick and applies the configured errors.

    Args:
        world: the plant's world (readings come from its MuJoCo sensors).
        config: trial configuration (signal imperfections, zero offsets).
        rng: the trial's generator for sensor draws.
    """

    def __init__(self, world: World, config: TrialConfig, rng: np.random.Generator) -> None:
        m = world.model
        self.world = world
        self.dt = config.control_dt
        joints = world.actuated_joints
        self._q = np.array([m.sensor_adr[m.sensor(f"q_{j}").id] for j in joints])
        self._v = np.array([m.sensor_adr[m.sensor(f"v_{j}").id] for j in joints])
        self._tau = np.array([m.sensor_adr[m.sensor(f"tau_{j}").id] for j in joints])
        self._sole = [(_adr(m, f"{s}_sole_force"), _adr(m, f"{s}_sole_torque")) for s in ("left", "right")]
        self._sole_weight = np.array([0.0, 0.0, -m.body_mass[world.sole_bodies["left"]] * 9.81])
        self._imu = (_adr(m, "imu_quat"), _adr(m, "imu_gyro"), _adr(m, "imu_accel"))
        self._board = (_adr(m, "board_quat"), _adr(m, "board_gyro")) if world.has_board else None
        self._plate = (_adr(m, "plate_force"), _adr(m, "plate_torque")) if world.has_roller else None
        self._plate_site = (
            m.site("roller_contact" if world.plant == "ideal" else "force_plate").id if self._plate else -1
        )
        self._plate_origin = np.array([0.0, 0.0, P.FORCE_PLATE_PROUD_M])
        self._plate_period = 1.0 / P.FORCE_PLATE_RATE_HZ
        self._plate_next = 0.0
        self._plate_hold = (0.0, np.zeros(2))

        def ticks(name: str) -> int:
            return round(config.signal(name).delay_ms * 1e-3 / self.dt)

        nj = len(joints)
        self.zero_offsets = (
            config.joint_zero_offset_std_rad * rng.standard_normal(nj)
            if config.joint_zero_offset_std_rad
            else np.zeros(nj)
        )
        for joint, offset in config.joint_zero_offsets_rad.items():
            self.zero_offsets[joints.index(joint)] += offset
        widths = {
            "joint_pos": nj,
            "joint_vel": nj,
            "joint_torque": nj,
            "foot_force": 6,
            "foot_moment": 6,
            "imu_gyro": 3,
            "imu_accel": 3,
            "board_gyro": 3,
            "plate_force": 1,
            "plate_cop": 2,
        }
        self._ch = {k: _Channel(config.signal(k), n, ticks(k), rng) for k, n in widths.items()}
        self._quat_noise = {k: config.signal(k) for k in ("imu_orientation", "board_orientation")}
        self._quat_buffers: dict[str, deque[np.ndarray]] = {
            k: deque(maxlen=ticks(k) + 1) for k in ("imu_orientation", "board_orientation")
        }
        self.rng = rng

    # ------------------------------------------------------------------ truth
    def true_foot_wrenches(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Ground force and moment on each sole, sole frame, (2, 3) each [N, N·m].

        MuJoCo's force/torque sensors report the interaction between the sole plate
        and the foot; the ground wrench is its negative less the plate's weight
        (the sole plate's inertia is neglected)."""
        forces = np.zeros((2, 3))
        moments = np.zeros((2, 3))
        for i, (fa, ta) in enumerate(self._sole):
            site = self.world.sole_sites[("left", "right")[i]]
            rot = data.site_xmat[site].reshape(3, 3)
            forces[i] = -data.sensordata[fa] - rot.T @ self._sole_weight
            moments[i] = -data.sensordata[ta]
        return forces, moments

    def true_plate(self, data: mujoco.MjData) -> tuple[float, np.ndarray]:
        """Vertical load [N] and CoP (world x, y) [m] on the force plate."""
        if self._plate is None:
            return 0.0, np.zeros(2)
        fa, ta = self._plate
        rot = data.site_xmat[self._plate_site].reshape(3, 3)
        f = rot @ data.sensordata[fa]
        t = rot @ data.sensordata[ta]
        p = data.site_xpos[self._plate_site]
        # wrench about the centre of the plate's top face; CoP on that plane
        t0 = t + np.cross(p - self._plate_origin, f)
        fz = float(f[2])
        if abs(fz) < 1e-6:
            return 0.0, np.zeros(2)
        # the sensor reports the force on the sensed body; the plate carries its
        # negative, which leaves the CoP unchanged.
        return abs(fz), np.array([-t0[1] / fz, t0[0] / fz])

    # ------------------------------------------------------------------ tick
    def read(self, data: mujoco.MjData) -> Measurement:
        """Read every sensor at the current state (sensors must be current)."""
        sd = data.sensordata
        ch = self._ch
        jp = ch["joint_pos"].delayed(ch["joint_pos"].corrupt(sd[self._q]) + self.zero_offsets)
        jv = ch["joint_vel"].delayed(ch["joint_vel"].corrupt(sd[self._v]))
        jt = ch["joint_torque"].delayed(ch["joint_torque"].corrupt(sd[self._tau]))
        ff, fm = self.true_foot_wrenches(data)
        foot_force = ch["foot_force"].delayed(ch["foot_force"].corrupt(ff.ravel())).reshape(2, 3)
        foot_moment = ch["foot_moment"].delayed(ch["foot_moment"].corrupt(fm.ravel())).reshape(2, 3)
        qa, ga, aa = self._imu
        gyro = ch["imu_gyro"].delayed(ch["imu_gyro"].corrupt(sd[ga].copy()))
        accel = ch["imu_accel"].delayed(ch["imu_accel"].corrupt(sd[aa].copy()))
        imu_quat = self._quat("imu_orientation", sd[qa])
        if self._board is not None:
            bq, bg = self._board
            board_gyro = ch["board_gyro"].delayed(ch["board_gyro"].corrupt(sd[bg].copy()))
            board_quat = self._quat("board_orientation", sd[bq])
        else:
            board_gyro, board_quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        if data.time + 1e-12 >= self._plate_next:
            fz, cop = self.true_plate(data)
            self._plate_hold = (fz, cop)
            self._plate_next += self._plate_period
        fz, cop = self._plate_hold
        plate_fz = ch["plate_force"].delayed(ch["plate_force"].corrupt(np.array([fz])))
        plate_cop = ch["plate_cop"].delayed(ch["plate_cop"].corrupt(cop))
        return Measurement(
            time=float(data.time),
            joint_pos=jp,
            joint_vel=jv,
            joint_torque=jt,
            foot_force=foot_force,
            foot_moment=foot_moment,
            imu_quat=imu_quat,
            imu_gyro=gyro,
            imu_accel=accel,
            board_quat=board_quat,
            board_gyro=board_gyro,
            plate_force_z=float(plate_fz[0]),
            plate_cop=plate_cop,
        )

    def _quat(self, group: str, quat: np.ndarray) -> np.ndarray:
        spec = self._quat_noise[group]
        q = quat.copy()
        if spec.bias:
            q = _rotate_quat(q, np.array([0.0, spec.bias, 0.0]))
        if spec.noise_std:
            q = _rotate_quat(q, spec.noise_std * self.rng.standard_normal(3))
        buf = self._quat_buffers[group]
        buf.append(q)
        return buf[0]
