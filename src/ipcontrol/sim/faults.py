"""Faults injected into the trial loop, and the loop's guard against non-finite input.

:class:`FaultInjector` corrupts the sensor readings the estimator receives
(``TrialConfig.faults``, :class:`~ipcontrol.sim.config.Fault`) and the torques the
plant applies (actuator faults; ``TrialConfig.torque_scale_error``):

``nan``         the fault's channels read NaN
``freeze``      they keep the value of the tick before the fault (a stale reading)
``spike``       the fault's magnitude is added to them (orientations: a rotation
                about world y); default :data:`~ipcontrol.sim.config.SPIKE_DEFAULTS`
``dropout``     they read zero (a dropped packet's zeroed buffer)
``half_limit``  (``actuator``) the joint's torque limit is halved

The torque scale error (thesis §6.3: the controller stays stable under "constant offsets
and scaling in ... joint torque outputs") multiplies every joint's applied torque by a
factor drawn once per trial, uniformly in [1 - e, 1 + e] per joint, from the trial's
third seeded stream (no other draw uses it, so the other draws are unchanged).

:class:`InputGuard` is the loop's side of the fault policy (``ipcontrol.faults``): a
sensor group with a non-finite value, or a stale one (:class:`StaleDetector`), is
replaced by its last good reading before the estimator sees it, the tick is counted,
and the measurement names the groups it held (``Measurement.held``: an observer that
reads it predicts only, the correction it would feed is skipped).

**The stale rule** (:class:`StaleDetector`).  A sensor with white noise of standard
deviation σ > 0 repeats a reading bit for bit with probability about
``ulp(x) / (2 √π σ)`` per tick (two independent draws landing on the same double):
below 1e-11 for the default noise levels (``realistic_signals``; e.g. 6e-13 for a
1 rad encoder angle with σ = 1e-4 rad).  So one exact repeat of a channel of a noisy
group is the rule: the group is stale on that tick.  A channel is checked from its
first change on (a delay line's first readings, a group the robot lacks -- no plank,
no plate -- repeat before any sample arrived), and channels of a noiseless group
(σ = 0, where a repeat is plausible) are never checked.  A ``freeze`` fault is
detected at its first tick; a ``dropout``'s zeros from its second (one zero reading is
as plausible as any other).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import mujoco
import numpy as np

from ipcontrol import _compiled
from ipcontrol.sensors.measurement import Measurement
from ipcontrol.sim.config import SPIKE_DEFAULTS, Fault, TrialConfig
from ipcontrol.world.world import World

FIELDS: dict[str, str] = {
    "joint_pos": "joint_pos",
    "joint_vel": "joint_vel",
    "joint_torque": "joint_torque",
    "foot_force": "foot_force",
    "foot_moment": "foot_moment",
    "imu_orientation": "imu_quat",
    "imu_gyro": "imu_gyro",
    "imu_accel": "imu_accel",
    "board_orientation": "board_quat",
    "board_gyro": "board_gyro",
    "plate_force": "plate_force_z",
    "plate_cop": "plate_cop",
}
"""Each sensor signal group's :class:`Measurement` field."""

_ORIENTATIONS = ("imu_orientation", "board_orientation")


def _beyond_loops(tau: Any, limit: Any) -> bool:
    """Whether any ``|tau[i]| > limit[i]`` (NaN: no), written out for numba."""
    for i in range(tau.shape[0]):  # noqa: SIM110 - a loop numba compiles
        if abs(tau[i]) > limit[i]:
            return True
    return False


def _beyond_numpy(tau: Any, limit: Any) -> bool:
    return bool((np.abs(tau) > limit).any())


beyond_limits: Any = _compiled.njit(_beyond_loops) if _compiled.AVAILABLE else _beyond_numpy
"""Whether a torque exceeds its limit: one compiled call per tick (NumPy without numba)."""
all_finite = _compiled.all_finite
"""Whether every value of a 1-D array is finite (:func:`ipcontrol._compiled.all_finite`)."""
_EPS = 1e-9


def _window(fault: Fault, dt: float) -> tuple[float, float]:
    """``[start, end)`` of a fault [s]; at least one control tick long."""
    return fault.start_s - _EPS, fault.start_s + max(fault.duration_s, dt) - _EPS


def _channel_index(world: World, fault: Fault, width: int) -> slice | int:
    """The fault's channel in its (flattened) group: every channel, a joint's or an index."""
    if not fault.channel:
        return slice(0, width)
    i = int(fault.channel) if fault.channel.isdigit() else list(world.actuated_joints).index(fault.channel)
    if not 0 <= i < width:
        from ipcontrol.errors import InvalidValue

        raise InvalidValue(f"fault channel {fault.channel!r} of {fault.signal} is not in [0, {width - 1}]")
    return i


class _SensorFault:
    def __init__(self, world: World, fault: Fault, dt: float, width: int) -> None:
        self.fault = fault
        self.field = FIELDS[fault.signal]
        self.t0, self.t1 = _window(fault, dt)
        self.index = _channel_index(world, fault, width)
        self.magnitude = fault.magnitude or SPIKE_DEFAULTS[fault.signal]
        self.previous: np.ndarray | None = None
        self.frozen: np.ndarray | None = None
        self.ticks = 0

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t1

    def apply(self, value: np.ndarray) -> np.ndarray:
        """The group's flattened reading ``value`` (a copy, changed in place) with the fault."""
        kind, idx = self.fault.kind, self.index
        if self.fault.signal in _ORIENTATIONS:
            idx = slice(0, 4)  # a quaternion is one channel
        if kind == "nan":
            value[idx] = np.nan
        elif kind == "dropout":
            value[idx] = 0.0
        elif kind == "freeze":
            if self.frozen is None:
                self.frozen = (self.previous if self.previous is not None else value).copy()
            value[idx] = self.frozen[idx]
        elif self.fault.signal in _ORIENTATIONS:  # spike: a rotation about world y
            dq, out = np.zeros(4), np.zeros(4)
            mujoco.mju_axisAngle2Quat(dq, np.array([0.0, 1.0, 0.0]), self.magnitude)
            mujoco.mju_mulQuat(out, dq, value)
            value[:] = out
        else:
            value[idx] += self.magnitude
        return value


class FaultInjector:
    """The trial's injected faults (module docstring).

    Args:
        world: the plant's world.
        config: the trial (its ``faults`` and ``torque_scale_error``).
        rng: the stream the torque scale factors are drawn from.
    """

    def __init__(self, world: World, config: TrialConfig, rng: np.random.Generator) -> None:
        dt = config.control_dt
        nj = len(world.actuated_joints)
        widths = {"foot_force": 6, "foot_moment": 6, "imu_orientation": 4, "board_orientation": 4}
        widths.update(imu_gyro=3, imu_accel=3, board_gyro=3, plate_force=1, plate_cop=2)
        self._sensor = [
            _SensorFault(world, f, dt, widths.get(f.signal, nj)) for f in config.faults if f.signal != "actuator"
        ]
        self._actuator = [
            (f, *_window(f, dt), _channel_index(world, f, nj)) for f in config.faults if f.signal == "actuator"
        ]
        self._actuator_ticks = [0] * len(self._actuator)
        e = config.torque_scale_error
        self.torque_scale: np.ndarray | None = rng.uniform(1.0 - e, 1.0 + e, nj) if e else None
        """Per joint, the factor on its applied torque (None: no scale error)."""
        self._limits = np.asarray(world.torque_limits, dtype=float)
        self.active = bool(self._sensor or self._actuator or self.torque_scale is not None)
        """Whether the trial has any fault to inject."""

    def measurement(self, meas: Measurement) -> Measurement:
        """``meas`` with the faults active at its time (the same object when none is)."""
        if not self._sensor:
            return meas
        t = meas.time
        changed: dict[str, object] = {}
        for sf in self._sensor:
            current: Any = changed.get(sf.field, getattr(meas, sf.field))
            if not sf.active(t):
                if sf.fault.kind == "freeze" and sf.frozen is None:
                    sf.previous = np.array(current, dtype=float).ravel()
                continue
            shape = np.shape(current)
            value = sf.apply(np.array(current, dtype=float).ravel())
            sf.ticks += 1
            changed[sf.field] = float(value[0]) if sf.field == "plate_force_z" else value.reshape(shape)
        return dataclasses.replace(meas, **changed) if changed else meas  # type: ignore[arg-type]

    def torques(self, tau: np.ndarray, t: float) -> np.ndarray:
        """The torques the plant applies for the command ``tau`` at time ``t``."""
        copied = self.torque_scale is not None
        if copied:
            tau = tau * self.torque_scale
        for i, (_, t0, t1, j) in enumerate(self._actuator):
            if t0 <= t < t1:
                if not copied:
                    tau, copied = tau.copy(), True
                half = 0.5 * self._limits[j]
                tau[j] = np.clip(tau[j], -half, half)
                self._actuator_ticks[i] += 1
        return tau

    def report(self) -> list[dict[str, object]]:
        """Each injected fault with the control ticks it was active in."""
        out: list[dict[str, object]] = [{**dataclasses.asdict(sf.fault), "ticks": sf.ticks} for sf in self._sensor]
        out += [
            {**dataclasses.asdict(f), "ticks": n}
            for (f, *_), n in zip(self._actuator, self._actuator_ticks, strict=True)
        ]
        return out


def _stale_loops(cur: Any, prev: Any, checked: Any, armed: Any, hit: Any) -> bool:
    """One tick of the stale rule over the measurement columns ``cur``: a checked,
    armed column equal to its previous value is a hit; a column that changed between
    two non-NaN values is armed; ``prev`` takes ``cur``.  Whether any column hit."""
    stale = False
    for i in range(cur.shape[0]):
        same = cur[i] == prev[i]
        hit[i] = False
        if checked[i]:
            if same:
                if armed[i]:
                    hit[i] = True
                    stale = True
            elif cur[i] == cur[i] and prev[i] == prev[i]:  # neither is NaN
                armed[i] = True
        prev[i] = cur[i]
    return stale


_stale_kernel: Any = _compiled.njit(_stale_loops)

MEASUREMENT_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("joint_pos", "joint_pos", -1),
    ("joint_vel", "joint_vel", -1),
    ("joint_torque", "joint_torque", -1),
    ("foot_force", "foot_force", 6),
    ("foot_moment", "foot_moment", 6),
    ("imu_orientation", "imu_quat", 4),
    ("imu_gyro", "imu_gyro", 3),
    ("imu_accel", "imu_accel", 3),
    ("board_orientation", "board_quat", 4),
    ("board_gyro", "board_gyro", 3),
    ("plate_force", "plate_force_z", 1),
    ("plate_cop", "plate_cop", 2),
)
"""The trace row's measurement columns in order: (signal group, Measurement field,
width; -1: one per actuated joint)."""


class StaleDetector:
    """The stale rule of the module docstring over one tick's measurement columns.

    Args:
        config: the trial (each signal group's ``noise_std``).
        n_joints: actuated joints (the width of the joint groups).
    """

    def __init__(self, config: TrialConfig, n_joints: int) -> None:
        checked: list[bool] = []
        self.groups: list[tuple[str, str, slice]] = []
        """(signal group, Measurement field, its columns)."""
        n = 0
        for signal, field, width in MEASUREMENT_COLUMNS:
            w = n_joints if width < 0 else width
            self.groups.append((signal, field, slice(n, n + w)))
            checked += [config.signal(signal).noise_std > 0.0] * w
            n += w
        self._checked = np.array(checked, dtype=np.bool_)
        self.active = bool(self._checked.any())
        """Whether any column is checked (False: every group noiseless)."""
        self._prev = np.full(n, np.nan)
        self._armed = np.zeros(n, dtype=np.bool_)
        self._hit = np.zeros(n, dtype=np.bool_)

    @property
    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rule's state ``(prev, checked, armed, hit)``, as :func:`_stale_loops`
        takes it (for a compiled caller that runs the rule in its own call)."""
        return self._prev, self._checked, self._armed, self._hit

    def check(self, columns: np.ndarray) -> bool:
        """Whether this tick's readings (the measurement columns, as sent) hold a stale
        channel; call once per tick."""
        return bool(_stale_kernel(columns, self._prev, self._checked, self._armed, self._hit))

    def stale_fields(self) -> tuple[str, ...]:
        """The Measurement fields of the groups the last :meth:`check` found stale."""
        return tuple(field for _, field, sl in self.groups if self._hit[sl].any())


class InputGuard:
    """Replaces each sensor group holding a non-finite value, and each group named
    stale, by its last good reading (zero before the first; orientations: identity),
    and counts the ticks it did; the cleaned measurement's ``held`` names the groups
    (signal names) it replaced."""

    def __init__(self) -> None:
        self._last: dict[str, object] = {}
        self.skipped = 0
        """Ticks with a non-finite reading."""

    def remember(self, meas: Measurement) -> None:
        """A finite tick's readings (kept as the last finite values; the arrays are the
        sensors' own for the tick and are not changed afterwards)."""
        self._last["tick"] = meas

    def clean(self, meas: Measurement, stale: tuple[str, ...] = ()) -> Measurement:
        """``meas`` with every non-finite group and every group in ``stale`` (Measurement
        field names) replaced (call when a value is not finite or a group is stale)."""
        self.skipped += 1
        last = self._last.get("tick")
        changed: dict[str, object] = {}
        for name in FIELDS.values():
            value = getattr(meas, name)
            if name == "plate_force_z":
                if name in stale or not math.isfinite(value):
                    changed[name] = float(last.plate_force_z) if isinstance(last, Measurement) else 0.0
                continue
            if name not in stale and np.isfinite(value).all():
                continue
            if isinstance(last, Measurement):
                changed[name] = getattr(last, name)
            elif name in ("imu_quat", "board_quat"):
                changed[name] = np.array([1.0, 0.0, 0.0, 0.0])
            else:
                changed[name] = np.zeros_like(value)
        held = tuple(signal for signal, name in FIELDS.items() if name in changed)
        cleaned = dataclasses.replace(meas, held=held, **changed)  # type: ignore[arg-type]
        self._last["tick"] = cleaned
        return cleaned
