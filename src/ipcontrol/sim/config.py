"""Trial configuration: everything needed to re-run a trial exactly.

A :class:`TrialConfig` is plain data.  :func:`default_config` returns a fresh one;
:meth:`TrialConfig.to_dict` / :func:`config_from_dict` round-trip it through TOML
(``config.toml`` next to every trial's results).  Validation happens in
:meth:`TrialConfig.validate` and raises :class:`~ipcontrol.errors.InvalidValue` or
:class:`~ipcontrol.errors.InvalidChoice` naming the bad value and the valid choices.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.factory import ESTIMATORS as ESTIMATORS
from ipcontrol.options import OptionGroup, from_dict, option
from ipcontrol.world.model_errors import MASS_ERROR_SCOPES as MASS_ERROR_SCOPES
from ipcontrol.world.robot import load_robot
from ipcontrol.world.worlds import PLANTS, TASKS, PhysicsOptions

SIGNAL_UNITS: dict[str, str] = {
    "joint_pos": "rad",
    "joint_vel": "rad/s",
    "joint_torque": "N·m",
    "foot_force": "N",
    "foot_moment": "N·m",
    "imu_orientation": "rad",
    "imu_gyro": "rad/s",
    "imu_accel": "m/s²",
    "board_orientation": "rad",
    "board_gyro": "rad/s",
    "plate_force": "N",
    "plate_cop": "m",
}
"""Sensor signal groups (each in one unit) that take noise, bias, scale errors and
delays; noise and bias are given in the group's unit."""
SIGNALS: tuple[str, ...] = tuple(SIGNAL_UNITS)
"""Names of the sensor signal groups."""

MAX_SEED: int = 2**63 - 1
"""The largest seed (TOML integers are 64-bit: a trial's ``config.toml`` must hold it)."""

PUSH_AXES: tuple[str, ...] = ("x", "y", "z")
"""World axes a push can act along."""


@dataclass(frozen=True)
class Push:
    """A force on a named body over a time window.

    Attributes:
        target: body name or alias (``roller``, ``board``, ``pelvis``, ``torso``).
        force_n: signed force along ``axis`` [N] (default: lateral, world x, the
            robot's right is +).
        start_s: start time [s].
        duration_s: duration [s].
        axis: world axis of the force: ``x`` (lateral), ``y`` (forward), ``z`` (up).
        offset_m: point of application along the body's own x axis from its centre
            of mass [m] (e.g. ``board`` with axis ``z`` and offset 0.4: a vertical
            push on the plank's +x end, as in the seesaw trials of §6.1.2).
    """

    target: str
    force_n: float
    start_s: float
    duration_s: float
    axis: str = "x"
    offset_m: float = 0.0


FAULT_KINDS: tuple[str, ...] = ("nan", "freeze", "spike", "dropout")
"""Sensor faults (:class:`Fault`): the channels read NaN, hold their value at the
fault's start, read a spike added to the value, or read zero (a dropped packet)."""
ACTUATOR_FAULT_KINDS: tuple[str, ...] = ("half_limit",)
"""Actuator faults (:class:`Fault` with ``signal="actuator"``): the joint's torque
limit halved."""
FAULT_SIGNALS: tuple[str, ...] = (*SIGNALS, "actuator")
"""What a :class:`Fault` acts on: a sensor signal group or the actuators."""


@dataclass(frozen=True)
class Fault:
    """A fault injected into the loop over a time window (``ipcontrol.sim.faults``).

    Attributes:
        signal: a sensor signal group (:data:`SIGNALS`) or ``"actuator"``.
        kind: :data:`FAULT_KINDS` for a sensor, :data:`ACTUATOR_FAULT_KINDS` for the
            actuators.
        start_s: start time [s].
        duration_s: duration [s] (0: one control tick).
        channel: which channel: ``""`` every channel of the group; a joint name
            (joint groups, the actuators: required there) or a channel index.
        magnitude: a spike's size in the signal's unit (orientations: a rotation about
            world y [rad]); 0: :data:`SPIKE_DEFAULTS`.
    """

    signal: str
    kind: str
    start_s: float
    duration_s: float
    channel: str = ""
    magnitude: float = 0.0


SPIKE_DEFAULTS: dict[str, float] = {
    "joint_pos": 0.2,
    "joint_vel": 2.0,
    "joint_torque": 20.0,
    "foot_force": 200.0,
    "foot_moment": 20.0,
    "imu_orientation": 0.1,
    "imu_gyro": 1.0,
    "imu_accel": 10.0,
    "board_orientation": 0.1,
    "board_gyro": 1.0,
    "plate_force": 200.0,
    "plate_cop": 0.05,
}
"""A spike's default size per signal group, in the group's unit."""


@dataclass(frozen=True)
class Hold:
    """A hand on the seesaw's plank that moves it to an angle, holds it there and lets
    go (thesis §6.1.2: the experimenter "forced it to remain in place for a period of
    time" or "immediately allowed it to return").

    The hand is a position servo, not a constant force: from ``start_s`` its target
    angle moves smoothly (smoothstep) from the plank's angle at ``start_s`` to
    ``angle_rad`` over ``move_s``, stays there for ``hold_s``, and then the hand lets
    go.  While it acts it presses vertically on the plank at ``offset_m`` along the
    plank's x axis with the force whose moment about the pivot is
    ``-stiffness (θ - θ_target) - damping θ̇``, limited to ``max_force_n`` either way
    (a hand's strength).

    Attributes:
        target: the plank (``board``/``plank``; a world with a seesaw plank).
        angle_rad: the angle the hand moves the plank to and holds it at [rad].
        start_s: when the hand takes hold [s].
        move_s: how long it takes to move the plank there [s] (> 0).
        hold_s: how long it holds it there before letting go [s] (0: at once).
        stiffness_nm_per_rad: the servo's stiffness about the pivot [N·m/rad].
        damping_nms_per_rad: its damping [N·m·s/rad].
        max_force_n: the largest force the hand applies [N].
        offset_m: where it presses, along the plank's x axis from its centre [m].
    """

    target: str
    angle_rad: float
    start_s: float
    move_s: float
    hold_s: float
    stiffness_nm_per_rad: float = 3000.0
    damping_nms_per_rad: float = 150.0
    max_force_n: float = 300.0
    offset_m: float = 0.4

    @property
    def end_s(self) -> float:
        """When the hand lets go [s]."""
        return self.start_s + self.move_s + self.hold_s


HOLD_TARGETS: tuple[str, ...] = ("board", "plank")
"""Bodies a :class:`Hold` can act on."""


@dataclass(frozen=True)
class SignalNoise:
    """Imperfections of one sensor signal group.

    Attributes:
        noise_std: white-noise standard deviation, in the signal's units.
        bias: constant offset added to every channel, in the signal's units.
        scale_error_std: per-channel multiplicative error ~ N(0, std) (dimensionless).
        delay_ms: transport delay [ms], rounded to whole control ticks.
    """

    noise_std: float = 0.0
    bias: float = 0.0
    scale_error_std: float = 0.0
    delay_ms: float = 0.0


def realistic_signals() -> dict[str, SignalNoise]:
    """Default sensor noise levels: small, of the order of the hardware's (§1.1, §5).

    Encoders ±0.1 mrad, rates 5 mrad/s, load cells 0.5 N·m, foot load cells 2 N and
    0.2 N·m, IMU orientation 1 mrad and rate 2 mrad/s, force plate 2 N and 0.5 mm.
    """
    return {
        "joint_pos": SignalNoise(noise_std=1e-4),
        "joint_vel": SignalNoise(noise_std=5e-3),
        "joint_torque": SignalNoise(noise_std=0.5),
        "foot_force": SignalNoise(noise_std=2.0),
        "foot_moment": SignalNoise(noise_std=0.2),
        "imu_orientation": SignalNoise(noise_std=1e-3),
        "imu_gyro": SignalNoise(noise_std=2e-3),
        "imu_accel": SignalNoise(noise_std=0.05),
        "board_orientation": SignalNoise(noise_std=1e-3),
        "board_gyro": SignalNoise(noise_std=2e-3),
        "plate_force": SignalNoise(noise_std=2.0),
        "plate_cop": SignalNoise(noise_std=5e-4),
    }


@dataclass(frozen=True)
class FailureThresholds(OptionGroup):
    """When a trial counts as failed.

    Attributes:
        min_normal_force_n: a foot whose normal force falls below this has lifted [N].
        cop_margin_m: a foot whose CoP comes closer than this to its sole edge (or
            beyond it) has rolled [m] (negative: allow slightly outside).
        friction_coefficient: tangential/normal force ratio beyond which a welded foot
            would slip (ideal plant).
        foot_slip_m: contact plant: sole displacement relative to its support [m].
        foot_lift_m: contact plant: sole lift off its support [m].
        pelvis_min_height_m: pelvis height above the floor below which the robot fell
            [m], for the generated humanoid; scaled by the robot's size
            (:class:`ipcontrol.world.props.PropSizes`'s ``scale``).
        roller_min_normal_force_n: ideal bongo: the rolling constraints need at least
            this compressive load [N].
        board_floor_clearance_m: the plank touches the floor below this clearance [m].
    """

    min_normal_force_n: float = option(20.0, "normal force below which a foot has lifted", unit="N", lo=0, hi=1e6)
    cop_margin_m: float = option(
        0.0, "CoP margin to the sole edge below which a foot rolled", unit="m", lo=-0.1, hi=0.5
    )
    friction_coefficient: float = option(1.0, "tangential/normal force ratio beyond which a foot slips", lo=0, hi=100)
    foot_slip_m: float = option(0.02, "sole displacement counted as a slip (contact plant)", unit="m", lo=0, hi=10)
    foot_lift_m: float = option(0.01, "sole lift counted as lifted (contact plant)", unit="m", lo=0, hi=10)
    pelvis_min_height_m: float = option(0.5, "pelvis height below which the robot fell", unit="m", lo=0, hi=10)
    roller_min_normal_force_n: float = option(
        20.0, "compressive load the ideal bongo's rolling constraints need", unit="N", lo=0, hi=1e6
    )
    board_floor_clearance_m: float = option(
        0.001, "clearance below which the plank touches the floor", unit="m", lo=0, hi=10
    )


@dataclass(frozen=True)
class TrialConfig:
    """One trial.

    Attributes:
        task: task world (:data:`~ipcontrol.world.TASKS`).
        plant: plant fidelity (:data:`~ipcontrol.world.PLANTS`).
        controller: controller name (see :func:`ipcontrol.controllers.controller_names`).
        duration_s: simulated time [s].
        seed: seed for every random draw in the trial (noise, model errors).
        control_rate_hz: control loop rate [Hz].
        pushes: external pushes.
        holds: hands that move the seesaw's plank and hold it (:class:`Hold`).
        umbilical_n: constant lateral force at the pelvis (§1, §6.1.3) [N].
        mass_error: every link mass of the controller's model scaled by a seeded
            uniform factor in [1 - mass_error, 1 + mass_error].
        mass_error_scope: who sees the perturbed masses (:data:`MASS_ERROR_SCOPES`):
            ``"models"`` (default) -- only the model building of a controller that
            builds models (a registry entry with ``builds_models``, e.g. ``rhc``: the
            models handed to the task policy; the base policy's own model is
            unchanged); for controllers that build no models this is their whole
            model; ``"controller"`` -- the whole controller's model.  The factors are
            drawn once per trial (:func:`ipcontrol.world.model_errors.draw_model_errors`).
        com_offset_m: lateral offset added to the controller's CoM estimate [m].
        model_from: a folder holding an identified model (``ipcontrol calibrate
            inertial --out DIR``: its link inertias replace the drawn mass errors in
            the controller's model, seen as ``mass_error_scope`` says) and/or identified
            zero offsets (``calibrate recalibrate --out DIR``: subtracted from the joint
            angles the controller reads); empty: none.
        calibration_from: the load cells' calibration (§5.2): ``"nominal"`` -- the leg
            joints' and the feet's load cells carry the seed's drawn errors and are read
            uncalibrated; a folder (``ipcontrol calibrate joint-load|foot-load --out
            DIR``) -- read through the fits in it; empty (default): the suite's
            readings in calibrated units (:mod:`ipcontrol.calibration.sensor_loop`).
        joint_zero_offset_std_rad: per-joint encoder zero-offset error ~ N(0, std) [rad].
        joint_zero_offsets_rad: deterministic encoder zero offsets by joint name
            [rad], added to the random ones (e.g. the 0.02 rad ankle error of §6.1.3).
        initial_board_angle_rad: plank tilt at the start [rad] (seesaw: ±0.1745 puts
            one end on the floor, as the thesis's trials began); the humanoid is
            re-posed so that its soles keep their places on the plank.
        initial_roller_x_m: roller position at the start (bongo) [m].
        roller_sensing_error_s2: the force plate's roller-position error per unit of
            the roller's true lateral acceleration [s²] (§6.4, Figs. 6.22–6.23): the
            plate's CoP x reads ``x_cop + c · ẍ_roller``, the error sampled with the
            plate at 200 Hz (bongo only; 0: none).
        signals: imperfections per sensor signal group (:data:`SIGNALS`); groups
            not listed are perfect.  Default: :func:`realistic_signals`.
        estimator: state estimator (:data:`ESTIMATORS`): ``learned`` and
            ``no-roller-sensor`` are the §6.4.1 estimators of the roller
            (:mod:`ipcontrol.estimation.roller`).
        observation_model: the folder of the observation model estimator
            ``learned`` reads (``ipcontrol observation-model --out DIR``); empty: none.
        joint_velocity_cutoff_hz: a first-order low-pass on the measured joint
            velocities in the estimator, its cutoff [Hz]
            (:class:`~ipcontrol.estimation.kinematic.KinematicEstimator`); 0
            (default): off, the encoder rates pass unfiltered.
        physics: numerical settings of the plant.
        failure: failure thresholds.
        controller_options: the controller's options as nested plain data (TOML
            tables; the keys of its options class,
            :func:`ipcontrol.controllers.controller_options`).  A trial run by name
            records them resolved: every option with its value.
        faults: faults injected into the loop (:class:`Fault`, ``ipcontrol.sim.faults``).
        torque_scale_error: every joint's torque output scaled by a seeded uniform
            factor in [1 - e, 1 + e] (drawn per joint like ``mass_error``, from its own
            stream; thesis §6.3: "scaling in ... joint torque outputs").
        robot: the robot (a name of :func:`ipcontrol.world.robot.robot_names` or
            the path of a description file); None: the generated humanoid.
        control_deadline_s: the control tick's deadline [s] (estimate + controller,
            measured with the monotonic ``time.perf_counter_ns``); a tick past it is
            counted as ``faults["deadline_overrun"]``.  None: the control period.
            0: every tick overruns (a deterministic check of the count).
    """

    task: str = "bongo"
    plant: str = "ideal"
    controller: str = "pd"
    duration_s: float = 10.0
    seed: int = 0
    control_rate_hz: float = 1000.0
    pushes: tuple[Push, ...] = ()
    holds: tuple[Hold, ...] = ()
    umbilical_n: float = 0.0
    mass_error: float = 0.0
    mass_error_scope: str = "models"
    com_offset_m: float = 0.0
    model_from: str = ""
    calibration_from: str = ""
    joint_zero_offset_std_rad: float = 0.0
    joint_zero_offsets_rad: dict[str, float] = field(default_factory=dict)
    initial_board_angle_rad: float = 0.0
    initial_roller_x_m: float = 0.0
    roller_sensing_error_s2: float = 0.0
    signals: dict[str, SignalNoise] = field(default_factory=realistic_signals)
    estimator: str = "sensors"
    observation_model: str = ""
    joint_velocity_cutoff_hz: float = 0.0
    physics: PhysicsOptions = field(default_factory=PhysicsOptions)
    failure: FailureThresholds = field(default_factory=FailureThresholds)
    controller_options: dict[str, Any] = field(default_factory=dict)
    faults: tuple[Fault, ...] = ()
    torque_scale_error: float = 0.0
    robot: str | None = None
    control_deadline_s: float | None = None

    # ------------------------------------------------------------------ checks
    def validate(self, controllers: tuple[str, ...] | None = None) -> TrialConfig:
        """Check every field; returns ``self`` so calls can chain."""
        if self.task not in TASKS:
            raise InvalidChoice("task", self.task, TASKS)
        if self.plant not in PLANTS:
            raise InvalidChoice("plant", self.plant, PLANTS)
        if controllers is not None and self.controller not in controllers:
            raise InvalidChoice("controller", self.controller, controllers)
        from ipcontrol.estimation.factory import check_estimator

        check_estimator(self.estimator, self.observation_model, self.task)
        from ipcontrol.estimation.kinematic import check_joint_velocity_cutoff

        check_joint_velocity_cutoff(self.joint_velocity_cutoff_hz)
        _positive("duration_s", self.duration_s, upper=3600.0)
        _finite("control_rate_hz", self.control_rate_hz, 10.0, 10000.0)
        if self.control_deadline_s is not None:
            _finite("control_deadline_s", self.control_deadline_s, 0.0, 3600.0)
        if self.duration_s * self.control_rate_hz < 1.0 - 1e-9:
            raise InvalidValue(
                f"duration_s must be at least one control period ({1.0 / self.control_rate_hz:g} s), "
                f"in [{1.0 / self.control_rate_hz:g}, 3600], got {self.duration_s!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise InvalidValue(f"seed must be a non-negative integer, at most 2**63 - 1 (TOML's), got {self.seed!r}")
        _finite("umbilical_n", self.umbilical_n, -500.0, 500.0)
        _finite("mass_error", self.mass_error, 0.0, 0.9)
        _finite("com_offset_m", self.com_offset_m, -0.2, 0.2)
        if not isinstance(self.model_from, str):
            raise InvalidValue(f"model_from must be a path (a string), got {self.model_from!r}")
        if self.model_from:
            from ipcontrol.world.model_errors import load_model_from

            load_model_from(self.model_from)
        if not isinstance(self.calibration_from, str):
            raise InvalidValue(
                f"calibration_from must be 'nominal' or a path (a string), got {self.calibration_from!r}"
            )
        if self.calibration_from:
            from ipcontrol.calibration.sensor_loop import load_calibration

            load_calibration(self.calibration_from, self.seed)
        if self.mass_error_scope not in MASS_ERROR_SCOPES:
            raise InvalidChoice("mass error scope", self.mass_error_scope, MASS_ERROR_SCOPES)
        _finite("joint_zero_offset_std_rad", self.joint_zero_offset_std_rad, 0.0, 0.2)
        if not isinstance(self.joint_zero_offsets_rad, dict):
            raise InvalidValue(
                f"joint_zero_offsets_rad must be a table of joint → offset [rad], got {self.joint_zero_offsets_rad!r}"
            )
        joints = load_robot(self.robot).actuated_joints
        for joint, offset in self.joint_zero_offsets_rad.items():
            if joint not in joints:
                raise InvalidChoice("joint", joint, joints)
            _finite(f"zero offset of {joint}", offset, -0.5, 0.5)
        _finite("initial_board_angle_rad", self.initial_board_angle_rad, -0.6, 0.6)
        _finite("initial_roller_x_m", self.initial_roller_x_m, -0.3, 0.3)
        _finite("roller_sensing_error_s2", self.roller_sensing_error_s2, -1.0, 1.0)
        if self.task != "bongo" and self.roller_sensing_error_s2:
            raise InvalidValue(f"roller_sensing_error_s2 needs a task with a roller (bongo), got task {self.task!r}")
        if self.task == "stand" and (self.initial_board_angle_rad or self.initial_roller_x_m):
            raise InvalidValue(
                "initial_board_angle_rad and initial_roller_x_m need a task with a board (seesaw, bongo)"
            )
        for p in self.pushes:
            if not isinstance(p.target, str) or not p.target.strip():
                raise InvalidValue(f"push target must be the name of a body, got {p.target!r}")
            _finite(f"push force for {p.target!r}", p.force_n, -5000.0, 5000.0)
            _finite(f"push start for {p.target!r}", p.start_s, 0.0, 3600.0)
            _finite(f"push duration for {p.target!r}", p.duration_s, 0.0, 3600.0)
            if p.axis not in PUSH_AXES:
                raise InvalidChoice("push axis", p.axis, PUSH_AXES)
            _finite(f"push offset for {p.target!r}", p.offset_m, -2.0, 2.0)
        for h in self.holds:
            if h.target not in HOLD_TARGETS:
                raise InvalidChoice("hold target", h.target, HOLD_TARGETS)
            if self.task != "seesaw":
                raise InvalidValue(f"a hold acts on the seesaw's plank; task {self.task!r} has none (valid: seesaw)")
            _finite("hold angle_rad", h.angle_rad, -0.6, 0.6)
            _finite("hold start_s", h.start_s, 0.0, 3600.0)
            _positive("hold move_s", h.move_s, upper=3600.0)
            _finite("hold hold_s", h.hold_s, 0.0, 3600.0)
            _positive("hold stiffness_nm_per_rad", h.stiffness_nm_per_rad, upper=1e6)
            _finite("hold damping_nms_per_rad", h.damping_nms_per_rad, 0.0, 1e5)
            _positive("hold max_force_n", h.max_force_n, upper=5000.0)
            _finite("hold offset_m", h.offset_m, -2.0, 2.0)
            if abs(h.offset_m) < 0.05:
                raise InvalidValue(f"hold offset_m must be at least 0.05 m from the pivot, got {h.offset_m!r}")
        _finite("torque_scale_error", self.torque_scale_error, 0.0, 0.5)
        for f in self.faults:
            _check_fault(f, joints)
        for name, noise in self.signals.items():
            if name not in SIGNALS:
                raise InvalidChoice("signal", name, SIGNALS)
            _finite(f"{name} delay_ms", noise.delay_ms, 0.0, 1000.0)
            _finite(f"{name} noise_std", noise.noise_std, 0.0, 1e6)
            _finite(f"{name} scale_error_std", noise.scale_error_std, 0.0, 1.0)
            _finite(f"{name} bias", noise.bias, -1e6, 1e6)
        dt = self.physics.timestep
        _positive("physics.timestep", dt, upper=0.01)
        ratio = (1.0 / self.control_rate_hz) / dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise InvalidValue(
                f"control period {1.0 / self.control_rate_hz} s is not a whole number of physics steps of {dt} s"
            )
        return self

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate_hz

    @property
    def deadline_s(self) -> float:
        """The control tick's deadline [s]: ``control_deadline_s``, else the control period."""
        return self.control_dt if self.control_deadline_s is None else float(self.control_deadline_s)

    def signal(self, name: str) -> SignalNoise:
        """Imperfections of one signal group (defaults: perfect)."""
        return self.signals.get(name, SignalNoise())

    def to_dict(self) -> dict[str, Any]:
        """A TOML-friendly dict (no ``None``; tuples become lists)."""
        return _plain(dataclasses.asdict(self))

    def replace(self, **changes: Any) -> TrialConfig:
        """A copy with fields replaced."""
        return dataclasses.replace(self, **changes)


def default_config(task: str = "bongo", **overrides: Any) -> TrialConfig:
    """A fresh default configuration for ``task``; keyword overrides by field name."""
    return TrialConfig(task=task, **overrides)


def config_from_dict(data: dict[str, Any]) -> TrialConfig:
    """Rebuild a :class:`TrialConfig` from :meth:`TrialConfig.to_dict` output.

    Raises:
        InvalidChoice: an unknown key (the message lists the valid keys).
    """
    data = dict(data)
    _check_keys("config", data, TrialConfig)
    for key in ("pushes", "holds"):
        if key in data and not isinstance(data[key], list | tuple):
            raise InvalidValue(f"{key} must be an array of tables ([[{key}]]), got {data[key]!r}")
    for key in ("signals", "joint_zero_offsets_rad", "controller_options"):
        if key in data and not isinstance(data[key], dict):
            raise InvalidValue(f"{key} must be a table ([{key}]), got {data[key]!r}")
    if "pushes" in data:
        data["pushes"] = tuple(Push(**_checked("push", p, Push)) for p in data["pushes"])
    if "faults" in data:
        data["faults"] = tuple(Fault(**_checked("fault", f, Fault)) for f in data["faults"])
    if "holds" in data:
        data["holds"] = tuple(Hold(**_checked("hold", h, Hold)) for h in data["holds"])
    if "signals" in data:
        data["signals"] = {k: SignalNoise(**_checked("signal", v, SignalNoise)) for k, v in data["signals"].items()}
    if "physics" in data:
        data["physics"] = from_dict(PhysicsOptions, _checked("physics", data["physics"], PhysicsOptions), "physics")
    if "failure" in data:
        data["failure"] = from_dict(
            FailureThresholds, _checked("failure", data["failure"], FailureThresholds), "failure"
        )
    return TrialConfig(**data)


# ---------------------------------------------------------------------- helpers
def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj


def _check_keys(kind: str, data: dict[str, Any], cls: type) -> None:
    valid = tuple(f.name for f in dataclasses.fields(cls))
    for key in data:
        if key not in valid:
            raise InvalidChoice(f"{kind} key", key, valid)


def _checked(kind: str, data: Any, cls: type) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise InvalidValue(f"{kind} entry must be a table, got {data!r}")
    _check_keys(kind, data, cls)
    return dict(data)


def _check_fault(f: Fault, robot_joints: tuple[str, ...] | None = None) -> None:
    """Check one fault; joint names against ``robot_joints`` (default: the humanoid's)."""
    names = load_robot(None).actuated_joints if robot_joints is None else robot_joints
    if f.signal not in FAULT_SIGNALS:
        raise InvalidChoice("fault signal", f.signal, FAULT_SIGNALS)
    kinds = ACTUATOR_FAULT_KINDS if f.signal == "actuator" else FAULT_KINDS
    if f.kind not in kinds:
        raise InvalidChoice(f"fault kind for {f.signal}", f.kind, kinds)
    _finite(f"fault start for {f.signal}", f.start_s, 0.0, 3600.0)
    _finite(f"fault duration for {f.signal}", f.duration_s, 0.0, 3600.0)
    _finite(f"fault magnitude for {f.signal}", f.magnitude, -1e6, 1e6)
    if not isinstance(f.channel, str):
        raise InvalidValue(f"fault channel must be a joint name or an index, got {f.channel!r}")
    joints = f.signal in ("joint_pos", "joint_vel", "joint_torque", "actuator")
    if f.signal == "actuator" and not f.channel:
        raise InvalidValue("an actuator fault needs a joint (CHANNEL), e.g. actuator:half_limit:2:5:left_ankle_roll")
    if f.channel and not f.channel.isdigit() and not (joints and f.channel in names):
        if joints:
            raise InvalidChoice("fault channel (a joint or an index)", f.channel, names)
        raise InvalidValue(f"fault channel of {f.signal} must be a channel index, got {f.channel!r}")


def _finite(name: str, value: float, lo: float, hi: float) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not lo <= value <= hi
    ):
        raise InvalidValue(f"{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")


def _positive(name: str, value: float, upper: float) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not 0 < value <= upper
    ):
        raise InvalidValue(f"{name} must be a finite number in (0, {upper:g}], got {value!r}")
