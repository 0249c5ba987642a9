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

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np

from ipcontrol import _compiled
from ipcontrol.sensors.measurement import Measurement as Measurement
from ipcontrol.sim._sensor_kernels import COMPILED as COMPILED
from ipcontrol.sim._sensor_kernels import _noise_rotation_kernel as _noise_rotation_kernel
from ipcontrol.sim._sensor_kernels import _noise_rotation_loops as _noise_rotation_loops
from ipcontrol.sim._sensor_kernels import _read_loops as _read_loops
from ipcontrol.sim._sensor_kernels import _tick_kernel as _tick_kernel
from ipcontrol.sim._sensor_kernels import _tick_loops as _tick_loops
from ipcontrol.sim.config import SignalNoise, TrialConfig
from ipcontrol.world import props as P
from ipcontrol.world.world import World

_numba: Any = _compiled._numba


@dataclass(frozen=True)
class TrueLoads:
    """The true loads of one tick, before any sensor error (for traces and failure
    checks; the controller never sees them).

    Attributes:
        time: time of the tick [s].
        foot_force, foot_moment: (2, 3) ground wrench on each sole (left, right),
            sole frame [N, N·m] (:meth:`SensorSuite.true_foot_wrenches`).
        plate_force_z: vertical load on the force plate [N] (0 without a plate).
        plate_cop: its centre of pressure, world x and y [m].
    """

    time: float
    foot_force: np.ndarray
    foot_moment: np.ndarray
    plate_force_z: float
    plate_cop: np.ndarray


def _adr(model: mujoco.MjModel, name: str) -> slice:
    sid = model.sensor(name).id
    a, n = int(model.sensor_adr[sid]), int(model.sensor_dim[sid])
    return slice(a, a + n)


def _roller_x_dof(model: mujoco.MjModel) -> int:
    """The degree of freedom whose acceleration is the roller's world-x acceleration:
    the ideal plant's ``roller_x`` slide, or the contact plant's free joint's first
    (world-frame linear x) velocity."""
    for name in ("roller_x", "roller_free"):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0:
            return int(model.jnt_dofadr[model.joint(name).id])
    raise ValueError("the world has no roller joint (roller_x or roller_free)")


def _rotate_quat(quat: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Pre-multiply ``quat`` by the rotation ``rotvec`` (world frame) [rad]."""
    dq = np.zeros(4)
    angle = math.sqrt(float(rotvec.dot(rotvec)))  # np.linalg.norm's own formula, without its overhead
    if angle == 0.0:
        return quat.copy()
    mujoco.mju_axisAngle2Quat(dq, rotvec / angle, angle)
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, dq, quat)
    return out


class _Channel:
    """Bias, scale and delay for one signal group of fixed width (its white noise is
    drawn with the tick's others, :meth:`SensorSuite.read`)."""

    def __init__(self, spec: SignalNoise, width: int, delay_ticks: int, rng: np.random.Generator) -> None:
        self.spec = spec
        self.width = width
        self.scale = 1.0 + spec.scale_error_std * rng.standard_normal(width) if spec.scale_error_std else np.ones(width)
        self.delay_ticks = delay_ticks
        self.buffer: deque[np.ndarray] = deque(maxlen=delay_ticks + 1)

    def delayed(self, value: np.ndarray) -> np.ndarray:
        if self.delay_ticks == 0:
            return value
        self.buffer.append(value)
        return self.buffer[0]


class _DataViews:
    """Views of the arrays of one ``MjData`` that the sensors read each tick."""

    def __init__(self, data: mujoco.MjData, sole_sites: list[int], plate_site: int, quats: list[slice]) -> None:
        self.data = data
        self.sensordata = data.sensordata
        self.site_xmat = data.site_xmat
        self.sole_xmat = [data.site_xmat[s].reshape(3, 3) for s in sole_sites]
        self.plate_xmat = data.site_xmat[plate_site].reshape(3, 3) if plate_site >= 0 else np.eye(3)
        self.plate_xpos = data.site_xpos[plate_site] if plate_site >= 0 else np.zeros(3)
        self.quats = [self.sensordata[sl] for sl in quats]


class SensorSuite:
    """Reads the plant's sensors each control tick and applies the configured errors.

    Args:
        world: the plant's world (readings come from its MuJoCo sensors).
        config: trial configuration (signal imperfections, zero offsets).
        rng: the trial's generator for sensor draws.

    With numba installed (:attr:`compiled`) the per-tick arithmetic is one kernel
    (:func:`_tick_loops`: the plate, :func:`_read_loops` and the orientations' noise
    rotations), the same numbers as the NumPy path bit for bit
    (:class:`_NumPySensorSuite` is that path, ``tests/test_sensors_kernel.py``).
    """

    _use_kernels: ClassVar[bool] = True

    def __init__(self, world: World, config: TrialConfig, rng: np.random.Generator) -> None:
        m = world.model
        self.compiled = self._use_kernels and COMPILED
        """Whether the per-tick arithmetic runs in the compiled kernel."""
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
        # the compiled path's plate: force and torque addresses ((-1, -1): no plate) and
        # its zero-order hold (next sample time, load, CoP x, CoP y) (:func:`_tick_loops`)
        self._k_plate = np.array(
            [self._plate[0].start, self._plate[1].start] if self._plate else [-1, -1], dtype=np.intp
        )
        self._k_plate_hold = np.zeros(4)
        # the roller-sensing error (§6.4): c · the roller's lateral acceleration, held
        # at the plate's 200 Hz samples (its own hold, the plate's sampling rule)
        self._cop_error_c = float(config.roller_sensing_error_s2) if self._plate else 0.0
        self._cop_error_dof = _roller_x_dof(m) if self._cop_error_c else -1
        self._cop_error_next = 0.0
        self._cop_error_hold = 0.0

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
        self._sole_sites = [world.sole_sites[s] for s in ("left", "right")]
        self.last_truth: TrueLoads | None = None
        self._data_views: _DataViews | None = None
        self._layout()

    _LINEAR = ("joint_pos", "joint_vel", "joint_torque", "foot_force", "foot_moment", "imu_gyro", "imu_accel")
    _PLATE = ("plate_force", "plate_cop")

    def _layout(self) -> None:
        """The per-tick arithmetic as whole-vector operations (same numbers as group by
        group): every linear group's true values side by side in one vector, its
        ``value·scale + bias`` in one step, the white noise of every group (and of the
        two orientations) drawn in one ``standard_normal`` call in the groups' read
        order and added where a group has noise."""
        groups = list(self._LINEAR) + (["board_gyro"] if self._board is not None else []) + list(self._PLATE)
        order = [*self._LINEAR, "imu_orientation"]
        order += ["board_gyro", "board_orientation"] if self._board is not None else []
        order += list(self._PLATE)
        self._slices: dict[str, slice] = {}
        n = 0
        for g in groups:
            self._slices[g] = slice(n, n + self._ch[g].width)
            n += self._ch[g].width
        self._width = n
        self._scale = np.concatenate([self._ch[g].scale for g in groups])
        self._bias = np.concatenate([np.full(self._ch[g].width, float(self._ch[g].spec.bias)) for g in groups])
        noisy: list[int] = []
        draw: list[int] = []
        std: list[float] = []
        self._quat_draws: dict[str, slice] = {}
        z = 0
        for g in order:
            spec = self._ch[g].spec if g in self._ch else self._quat_noise[g]
            width = self._ch[g].width if g in self._ch else 3
            if not spec.noise_std:
                continue
            if g in self._ch:
                sl = self._slices[g]
                noisy += range(sl.start, sl.stop)
                draw += range(z, z + width)
                std += [float(spec.noise_std)] * width
            else:
                self._quat_draws[g] = slice(z, z + width)
            z += width
        self._n_draws = z
        self._noisy = np.array(noisy, dtype=np.intp)
        self._draw = np.array(draw, dtype=np.intp)
        self._std = np.array(std, dtype=float)
        s = self._slices
        self._sensor_idx = np.concatenate([self._q, self._v, self._tau])
        self._joint_span = slice(s["joint_pos"].start, s["joint_torque"].stop)
        imu = [self._imu[1], self._imu[2]] + ([self._board[1]] if self._board is not None else [])
        self._imu_idx = np.concatenate([np.arange(a.start, a.stop) for a in imu])
        self._imu_span = slice(s["imu_gyro"].start, s["imu_gyro"].start + self._imu_idx.size)
        self._delayed = [g for g in groups if self._ch[g].delay_ticks > 0]
        self._block = np.empty((0, self._n_draws))
        self._block_next = 0
        # the kernel's inputs (:func:`_read_loops`)
        self._k_soles = np.array(
            [[fa.start, ta.start, site] for (fa, ta), site in zip(self._sole, self._sole_sites, strict=True)],
            dtype=np.intp,
        )
        self._k_starts = np.array(
            [
                self._joint_span.start,
                s["foot_force"].start,
                s["foot_moment"].start,
                self._imu_span.start,
                s["plate_force"].start,
                s["plate_cop"].start,
            ],
            dtype=np.intp,
        )
        self._k_sensor_idx = np.ascontiguousarray(self._sensor_idx, dtype=np.intp)
        self._k_imu_idx = np.ascontiguousarray(self._imu_idx, dtype=np.intp)
        self._k_no_draws = np.zeros(0)
        # the orientation biases' constant rotations (what ``_rotate_quat`` builds from them)
        self._quat_bias: dict[str, np.ndarray | None] = {}
        for g, spec in self._quat_noise.items():
            dq = None
            if spec.bias:
                rotvec = np.array([0.0, spec.bias, 0.0])
                angle = math.sqrt(float(rotvec.dot(rotvec)))
                dq = np.zeros(4)
                mujoco.mju_axisAngle2Quat(dq, rotvec / angle, angle)
            self._quat_bias[g] = dq
        self._quat_scratch = np.zeros(4)
        # the noise rotations' kernel inputs (:func:`_noise_rotation_loops`) and, per
        # orientation group, its bias rotation and delay line
        quats = ["imu_orientation"] + (["board_orientation"] if self._board is not None else [])
        self._quat_slices = [self._imu[0]] + ([self._board[0]] if self._board is not None else [])
        self._k_quat_std = np.array([float(self._quat_noise[g].noise_std or 0.0) for g in quats])
        self._k_quat_z0 = np.array(
            [self._quat_draws[g].start if g in self._quat_draws else 0 for g in quats], dtype=np.intp
        )
        self._k_quat_rot = np.zeros((len(quats), 4))
        self._quat_steps = [
            (self._quat_bias[g], self._k_quat_rot[i] if self._k_quat_std[i] else None, self._quat_buffers[g])
            for i, g in enumerate(quats)
        ]

    NOISE_BLOCK_TICKS = 256
    """Ticks of white noise drawn per ``standard_normal`` call.  The generator fills a
    (ticks x draws) block in the same order as one call per tick, so the readings are
    the same bit for bit (``tests/test_sim_fast_paths.py``); the generator is only
    ahead of them by the rest of the block."""

    def _draws(self) -> np.ndarray:
        """This tick's white-noise draws (a row of the current block)."""
        if self._block_next >= self._block.shape[0]:
            self._block = self.rng.standard_normal((self.NOISE_BLOCK_TICKS, self._n_draws))
            self._block_next = 0
        z = self._block[self._block_next]
        self._block_next += 1
        return z

    # ------------------------------------------------------------------ truth
    def true_foot_wrenches(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Ground force and moment on each sole, sole frame, (2, 3) each [N, N·m].

        MuJoCo's force/torque sensors report the interaction between the sole plate
        and the foot; the ground wrench is its negative less the plate's weight
        (the sole plate's inertia is neglected)."""
        forces = np.zeros((2, 3))
        moments = np.zeros((2, 3))
        v = self._views(data)
        sd = v.sensordata
        for i, (fa, ta) in enumerate(self._sole):
            forces[i] = -sd[fa] - v.sole_xmat[i].T @ self._sole_weight
            moments[i] = -sd[ta]
        return forces, moments

    def _views(self, data: mujoco.MjData) -> _DataViews:
        """Persistent views of ``data``'s arrays this suite reads (rebuilt for another
        ``data``; MjData's attributes make a new array wrapper on every access)."""
        v = self._data_views
        if v is None or v.data is not data:
            v = self._data_views = _DataViews(data, self._sole_sites, self._plate_site, self._quat_slices)
        return v

    def true_plate(self, data: mujoco.MjData) -> tuple[float, np.ndarray]:
        """Vertical load [N] and CoP (world x, y) [m] on the force plate."""
        if self._plate is None:
            return 0.0, np.zeros(2)
        fa, ta = self._plate
        v = self._views(data)
        rot = v.plate_xmat
        f = rot @ v.sensordata[fa]
        t = rot @ v.sensordata[ta]
        p = v.plate_xpos
        # wrench about the centre of the plate's top face; CoP on that plane
        # (t + r x f, the cross product written out: np.cross costs ≈ 20 µs per call)
        o = self._plate_origin
        r0, r1, r2 = float(p[0] - o[0]), float(p[1] - o[1]), float(p[2] - o[2])
        f0, f1, f2 = float(f[0]), float(f[1]), float(f[2])
        t0x = float(t[0]) + (r1 * f2 - r2 * f1)
        t0y = float(t[1]) + (r2 * f0 - r0 * f2)
        fz = f2
        if abs(fz) < 1e-6:
            return 0.0, np.zeros(2)
        # the sensor reports the force on the sensed body; the plate carries its
        # negative, which leaves the CoP unchanged.
        return abs(fz), np.array([-t0y / fz, t0x / fz])

    # ------------------------------------------------------------------ tick
    def read(self, data: mujoco.MjData) -> Measurement:
        """Read every sensor at the current state (sensors must be current).

        The true loads it reads (foot wrenches, force plate) are kept in
        :attr:`last_truth` for the trial's trace and failure checks."""
        views = self._views(data)
        sd = views.sensordata
        sl = self._slices
        z = self._draws() if self._n_draws else None
        time = float(data.time)
        rotations = False
        if self.compiled:
            ff, fm, truth = np.empty((2, 3)), np.empty((2, 3)), np.empty(3)
            out = np.empty(self._width)
            rotations = _tick_kernel(
                sd,
                self._k_plate,
                views.plate_xmat,
                views.plate_xpos,
                self._plate_origin,
                self._k_plate_hold,
                time,
                self._plate_period,
                truth,
                self._k_sensor_idx,
                self._k_imu_idx,
                self._k_soles,
                views.site_xmat,
                self._sole_weight,
                self._scale,
                self._bias,
                self._noisy,
                self._draw,
                self._std,
                self._k_no_draws if z is None else z,
                self.zero_offsets,
                self._k_starts,
                out,
                ff,
                fm,
                self._k_quat_std,
                self._k_quat_z0,
                self._k_quat_rot,
            )
            self.last_truth = TrueLoads(time, ff, fm, float(truth[0]), truth[1:])
        else:
            ff, fm = self.true_foot_wrenches(data)
            plate = self.true_plate(data)
            self.last_truth = TrueLoads(time, ff, fm, plate[0], plate[1])
            if time + 1e-12 >= self._plate_next:
                self._plate_hold = plate
                self._plate_next += self._plate_period
            fz, cop = self._plate_hold
            raw = np.empty(self._width)
            raw[self._joint_span] = sd[self._sensor_idx]
            raw[sl["foot_force"]] = ff.ravel()
            raw[sl["foot_moment"]] = fm.ravel()
            raw[self._imu_span] = sd[self._imu_idx]
            raw[sl["plate_force"]] = fz
            raw[sl["plate_cop"]] = cop
            out = raw * self._scale + self._bias
            if z is not None and self._noisy.size:
                out[self._noisy] += self._std * z[self._draw]
            out[sl["joint_pos"]] += self.zero_offsets
        if self._cop_error_c:
            out[sl["plate_cop"].start] += self._scale[sl["plate_cop"].start] * self.roller_sensing_error(data)
        groups = {g: out[s] for g, s in sl.items()}
        for g in self._delayed:
            groups[g] = self._ch[g].delayed(groups[g])
        imu_quat, board_quat = self._orientations(views, z, rotations)
        board_gyro = groups["board_gyro"] if self._board is not None else np.zeros(3)
        return Measurement(
            time=time,
            joint_pos=groups["joint_pos"],
            joint_vel=groups["joint_vel"],
            joint_torque=groups["joint_torque"],
            foot_force=groups["foot_force"].reshape(2, 3),
            foot_moment=groups["foot_moment"].reshape(2, 3),
            imu_quat=imu_quat,
            imu_gyro=groups["imu_gyro"],
            imu_accel=groups["imu_accel"],
            board_quat=board_quat,
            board_gyro=board_gyro,
            plate_force_z=float(groups["plate_force"][0]),
            plate_cop=groups["plate_cop"],
        )

    def roller_sensing_error(self, data: mujoco.MjData) -> float:
        """The plate's CoP-x error of this tick [m]: ``c · ẍ_roller`` (the roller's true
        lateral acceleration, ``data.qacc`` after the refresh), sampled when the plate
        samples (every 1/200 s) and held in between (§6.4, Figs. 6.22–6.23)."""
        time = float(data.time)
        if time + 1e-12 >= self._cop_error_next:
            self._cop_error_hold = self._cop_error_c * float(data.qacc[self._cop_error_dof])
            self._cop_error_next += self._plate_period
        return self._cop_error_hold

    def _orientations(self, views: _DataViews, z: np.ndarray | None, rotations: bool) -> tuple[np.ndarray, np.ndarray]:
        """The IMU's and the plank's orientations (identity without a plank) with
        their errors, a new array per group every tick: with ``rotations`` (the
        compiled path: :func:`_tick_loops` put the tick's noise rotations in
        ``_k_quat_rot``), MuJoCo's ``mju_mulQuat`` with them here (the operations of
        :meth:`_quat`, so the same values bit for bit); else :meth:`_quat` per group."""
        if not rotations:
            sd = views.sensordata
            imu_quat = self._quat("imu_orientation", sd[self._imu[0]], z)
            if self._board is None:
                return imu_quat, np.array([1.0, 0.0, 0.0, 0.0])
            return imu_quat, self._quat("board_orientation", sd[self._board[0]], z)
        out = []
        for quat, (dq, noise, buf) in zip(views.quats, self._quat_steps, strict=True):
            q = quat
            if dq is not None:
                q = np.empty(4)
                mujoco.mju_mulQuat(q, dq, quat)
            if noise is not None:
                rotated = np.empty(4)
                mujoco.mju_mulQuat(rotated, noise, q)
                q = rotated
            elif dq is None:
                q = quat.copy()
            if buf.maxlen != 1:
                buf.append(q)
                q = buf[0]
            out.append(q)
        if self._board is None:
            return out[0], np.array([1.0, 0.0, 0.0, 0.0])
        return out[0], out[1]

    def _quat(self, group: str, quat: np.ndarray, draws: np.ndarray | None = None) -> np.ndarray:
        """``quat`` with the group's bias and noise rotations (:func:`_rotate_quat`'s
        arithmetic: the bias rotation built once, the noise rotation in a scratch
        quaternion) and delay; a new array every tick."""
        spec = self._quat_noise[group]
        dq = self._quat_bias[group]
        q = quat
        if dq is not None:
            q = np.zeros(4)
            mujoco.mju_mulQuat(q, dq, quat)
        if spec.noise_std:
            z = self.rng.standard_normal(3) if draws is None else draws[self._quat_draws[group]]
            rotvec = spec.noise_std * z
            angle = math.sqrt(float(rotvec.dot(rotvec)))
            if angle == 0.0:
                q = q.copy()
            else:
                scratch = self._quat_scratch
                mujoco.mju_axisAngle2Quat(scratch, rotvec / angle, angle)
                rotated = np.zeros(4)
                mujoco.mju_mulQuat(rotated, scratch, q)
                q = rotated
        elif dq is None:
            q = quat.copy()
        buf = self._quat_buffers[group]
        if buf.maxlen == 1:
            return q
        buf.append(q)
        return buf[0]


class _NumPySensorSuite(SensorSuite):
    """:class:`SensorSuite` on its NumPy path (the reference its compiled kernel is
    tested against)."""

    _use_kernels = False
