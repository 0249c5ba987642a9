"""The trial loop: sensors → estimator → controller → plant, at the control rate.

Per control tick (1 kHz by default):

1. the plant refreshes its derived quantities at the current state;
2. the sensors are read and corrupted (noise, bias, scale, delay, zero offsets);
3. the estimator rebuilds the controller's view of the state; the controller
   returns joint torques (this is the timed "control tick");
4. the failure conditions are checked on the true state and the tick is recorded
   (foot status, sole CoPs, prop state and the failure checks in one compiled call,
   :class:`~ipcontrol.sim._monitor.TickMonitor`, written straight into the trace row;
   the controller's diagnostics through its ``internals_into`` when it has one);
5. the plant applies the torques for one control period (physics sub-steps).

Everything random is drawn from generators seeded by ``config.seed`` (one stream per
purpose), so the same config gives the same trace bit for bit.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
from tqdm import tqdm

from ipcontrol.errors import SimulationError
from ipcontrol.estimation.kinematic import EstimatedState, KinematicEstimator
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.registry import controller_names, make_controller
from ipcontrol.sim._monitor import TickMonitor, _measurement_kernel, write_state_row
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.failures import FailureDetector
from ipcontrol.sim.plant import Plant
from ipcontrol.sim.result import TrialResult
from ipcontrol.sim.sensors import Measurement, SensorSuite
from ipcontrol.sim.trace import TraceRecorder
from ipcontrol.world.world import World
from ipcontrol.world.worlds import world_xml

_SIDES = ("left", "right")


def build_worlds(config: TrialConfig, rng: np.random.Generator) -> tuple[World, World, np.ndarray]:
    """The plant's world and the controller's (with the configured mass errors).

    Returns:
        (plant world, controller world, mass factors applied to the controller's bodies)."""
    plant_world = World(world_xml(config.task, config.plant, config.physics))
    controller_world = plant_world.instance()
    factors = _mass_factors(config, controller_world, rng)
    models_only = config.mass_error_scope == "models" and config.controller in MODELS_SCOPE_CONTROLLERS
    if config.mass_error > 0 and not models_only:
        controller_world.scale_masses(factors)
    return plant_world, controller_world, factors


MODELS_SCOPE_CONTROLLERS = frozenset({"rhc"})
"""Controllers that build models of themselves: with ``mass_error_scope="models"`` their
running model is exact and :func:`model_world_for` gives their model building the
perturbed masses."""


def _mass_factors(config: TrialConfig, world: World, rng: np.random.Generator) -> np.ndarray:
    factors = np.ones(world.model.nbody)
    if config.mass_error > 0:
        ids = world.humanoid_body_ids()
        factors[ids] = rng.uniform(1 - config.mass_error, 1 + config.mass_error, size=len(ids))
    return factors


def model_error_rng(config: TrialConfig) -> np.random.Generator:
    """The generator :func:`run_trial` draws the mass errors from (seeded by ``config.seed``)."""
    return np.random.default_rng(np.random.SeedSequence(config.seed).spawn(3)[0])


def model_world_for(context: ControllerContext) -> World:
    """The world a model-building controller builds its models on: a fresh instance of
    the trial's description with the trial's mass errors (the same factors
    :func:`run_trial` draws), in either scope -- with ``"models"`` only this world
    carries them, with ``"controller"`` the controller's world does as well."""
    world = context.world.instance()
    cfg = context.config
    if cfg.mass_error > 0:
        world.scale_masses(_mass_factors(cfg, world, model_error_rng(cfg)))
    return world


def _columns(world: World, internals: list[str]) -> list[str]:
    joints = world.actuated_joints
    names = ["time"]
    names += [f"q.{j}" for j in joints] + [f"v.{j}" for j in joints] + [f"tau.{j}" for j in joints]
    names += [f"qpos.{i}" for i in range(world.nq)]
    names += ["board.angle", "board.rate", "roller.x", "roller.xdot", "roller.on_board", "board.lowest_z"]
    names += ["com.x", "com.y", "com.z"]
    for s in _SIDES:
        names += [f"cop.{s}.x", f"cop.{s}.y", f"cop_margin.{s}", f"force.{s}.z", f"slip.{s}", f"lift.{s}", f"tilt.{s}"]
    names += ["push.x", "plate.force_z", "plate.cop_x"]
    names += [f"sensor.joint_pos.{j}" for j in joints]
    names += [f"sensor.joint_vel.{j}" for j in joints]
    names += [f"sensor.joint_torque.{j}" for j in joints]
    for s in _SIDES:
        names += [f"sensor.foot_force.{s}.{a}" for a in "xyz"]
    for s in _SIDES:
        names += [f"sensor.foot_moment.{s}.{a}" for a in "xyz"]
    names += [f"sensor.imu_quat.{a}" for a in "wxyz"] + [f"sensor.imu_gyro.{a}" for a in "xyz"]
    names += [f"sensor.imu_accel.{a}" for a in "xyz"]
    names += [f"sensor.board_quat.{a}" for a in "wxyz"] + [f"sensor.board_gyro.{a}" for a in "xyz"]
    names += ["sensor.plate_force_z", "sensor.plate_cop.x", "sensor.plate_cop.y"]
    # wall-clock tick times stay out of the trace so that traces are bit-for-bit
    # repeatable; the summary reports their median and p99.  (A controller's own
    # timing diagnostics are internals and do appear: ``ctrl.rhc_solve_us``.)
    names += [f"ctrl.{k}" for k in internals]
    return names


class _RowLayout:
    """Where each group of a tick's values goes in the trace row (the order of
    :func:`_columns`); the loop writes straight into the recorder's preallocated row
    instead of concatenating a new one per tick."""

    def __init__(self, world: World, n_internals: int) -> None:
        nj, nq = len(world.actuated_joints), world.nq
        sizes = [
            ("time", 1),
            ("q", nj),
            ("v", nj),
            ("tau", nj),
            ("qpos", nq),
            ("prop", 6),
            ("com", 3),
            ("cops", 2 * 7),
            ("push", 3),
            ("joint_pos", nj),
            ("joint_vel", nj),
            ("joint_torque", nj),
            ("foot_force", 6),
            ("foot_moment", 6),
            ("imu_quat", 4),
            ("imu_gyro", 3),
            ("imu_accel", 3),
            ("board_quat", 4),
            ("board_gyro", 3),
            ("plate", 3),
            ("internals", n_internals),
        ]
        self.slices: dict[str, slice] = {}
        n = 0
        for name, size in sizes:
            self.slices[name] = slice(n, n + size)
            n += size
        self.width = n

        self.measurement = slice(self.slices["joint_pos"].start, self.slices["plate"].stop)
        """The measurement's columns (:meth:`write_measurement`), contiguous."""

    def write_measurement(self, row: np.ndarray, meas: Measurement) -> None:
        """The tick's sensor readings into their columns: one compiled call of copies
        (numba), else one ``np.concatenate`` straight into the row (the same values as
        group-by-group assignments)."""
        sl = self.measurement
        if _measurement_kernel is not None:
            end = _measurement_kernel(
                row,
                sl.start,
                sl.stop,
                meas.joint_pos,
                meas.joint_vel,
                meas.joint_torque,
                meas.foot_force,
                meas.foot_moment,
                meas.imu_quat,
                meas.imu_gyro,
                meas.imu_accel,
                meas.board_quat,
                meas.board_gyro,
                float(meas.plate_force_z),
                meas.plate_cop,
            )
            if end != sl.stop:
                raise SimulationError(
                    f"the measurement does not fit its trace columns {sl.start}..{sl.stop} (sensor arrays of other sizes)"
                )
            return
        np.concatenate(
            (
                meas.joint_pos,
                meas.joint_vel,
                meas.joint_torque,
                meas.foot_force.ravel(),
                meas.foot_moment.ravel(),
                meas.imu_quat,
                meas.imu_gyro,
                meas.imu_accel,
                meas.board_quat,
                meas.board_gyro,
                (meas.plate_force_z, meas.plate_cop[0], meas.plate_cop[1]),
            ),
            out=row[self.measurement],
        )

    def write_measurement_by_group(self, row: np.ndarray, meas: Measurement) -> None:
        """:meth:`write_measurement` group by group (the reference it is tested against)."""
        sl = self.slices
        row[sl["joint_pos"]] = meas.joint_pos
        row[sl["joint_vel"]] = meas.joint_vel
        row[sl["joint_torque"]] = meas.joint_torque
        row[sl["foot_force"]] = meas.foot_force.ravel()
        row[sl["foot_moment"]] = meas.foot_moment.ravel()
        row[sl["imu_quat"]] = meas.imu_quat
        row[sl["imu_gyro"]] = meas.imu_gyro
        row[sl["imu_accel"]] = meas.imu_accel
        row[sl["board_quat"]] = meas.board_quat
        row[sl["board_gyro"]] = meas.board_gyro
        row[sl["plate"]] = (meas.plate_force_z, meas.plate_cop[0], meas.plate_cop[1])


def _internals_writer(controller: Any, keys: list[str]) -> Callable[[np.ndarray], None] | None:
    """The controller's ``internals_into(out)`` (optional: it writes the values of
    ``internals()`` in that dictionary's key order into ``out`` without building the
    dictionary), when it gives the same values as ``internals()`` for ``keys`` now;
    else None (the runner reads ``internals()``)."""
    write = getattr(controller, "internals_into", None)
    if write is None:
        return None
    current = controller.internals()
    if list(current) != keys:
        return None
    probe = np.full(len(keys), np.nan)
    write(probe)
    if not np.array_equal(probe, np.array([current[k] for k in keys], dtype=float), equal_nan=True):
        return None
    return write  # type: ignore[no-any-return]


def run_trial(config: TrialConfig, *, progress: bool = False) -> TrialResult:
    """Run one trial and return its config, trace and summary.

    Args:
        config: the trial (validated here).
        progress: draw a progress bar on stderr.

    Raises:
        InvalidValue, InvalidChoice: a bad configuration.
    """
    config.validate(controller_names())
    seeds = np.random.SeedSequence(config.seed).spawn(3)
    model_rng, sensor_rng, _spare = (np.random.default_rng(s) for s in seeds)
    plant_world, ctrl_world, mass_factors = build_worlds(config, model_rng)
    plant = Plant(plant_world, config)
    sensors = SensorSuite(plant_world, config, sensor_rng)
    estimator = KinematicEstimator(ctrl_world) if config.estimator == "sensors" else None
    context = ControllerContext(world=ctrl_world, config=config, com_offset=np.array([config.com_offset_m, 0.0, 0.0]))
    controller = make_controller(config.controller, context)
    detector = FailureDetector(plant_world, config.failure)
    state = EstimatedState(0.0, np.zeros(ctrl_world.nq), np.zeros(ctrl_world.nv), None)

    n_ticks = round(config.duration_s * config.control_rate_hz)
    internal_keys = list(controller.internals())
    write_internals = _internals_writer(controller, internal_keys)
    recorder = TraceRecorder(_columns(plant_world, internal_keys), n_ticks + 1)
    layout = _RowLayout(plant_world, len(internal_keys))
    if layout.width != len(recorder.names):  # pragma: no cover - _columns and _RowLayout disagree
        raise SimulationError(f"trace row layout has {layout.width} values for {len(recorder.names)} columns")
    sl = layout.slices
    d = plant.data
    pelvis = plant_world.body_id("pelvis")
    pushed = {plant_world.body_id(p.target) for p in config.pushes}
    push_body = next(iter(pushed)) if len(pushed) == 1 else pelvis
    aq, av = np.asarray(plant_world.actuated_qpos), np.asarray(plant_world.actuated_dofs)
    lo, hi = -plant_world.torque_limits, plant_world.torque_limits
    monitor = TickMonitor(plant_world, detector, d)
    sl_prop, sl_cops, sl_int = sl["prop"], sl["cops"], sl["internals"]
    at = np.array([sl[g].start for g in ("q", "v", "tau", "qpos", "com", "push")], dtype=np.int64)
    com, qpos, qvel = d.subtree_com[pelvis], d.qpos, d.qvel  # live views
    tick_ns = np.zeros(n_ticks + 1)
    tau_shape = (plant_world.nu,)
    failure: str | None = None
    failure_time: float | None = None
    bar = tqdm(
        total=n_ticks,
        disable=not progress,
        unit="tick",
        desc=f"{config.task}/{config.controller}",
        leave=False,
        delay=2,
    )
    wall0 = _time.perf_counter()
    k = 0
    for k in range(n_ticks + 1):
        plant.refresh()
        meas = sensors.read(d)
        t0 = _time.perf_counter_ns()
        if estimator is not None:
            estimator.estimate(meas, state)
        else:
            state.time, state.measurement = float(d.time), meas
            state.qpos[:], state.qvel[:] = d.qpos, d.qvel
        tau = np.asarray(controller.compute(state), dtype=float)
        tick_ns[k] = _time.perf_counter_ns() - t0
        if tau.shape != tau_shape:
            raise SimulationError(f"controller {config.controller!r} returned torques of shape {tau.shape}")
        truth = sensors.last_truth
        assert truth is not None
        row = recorder.next_row()
        plate_fz, plate_cop = truth.plate_force_z, truth.plate_cop
        # foot status, the per-sole trace columns (world CoP, margin, force, slip, lift,
        # tilt), the prop columns and the failure checks in one call, written straight
        # into the row
        failure = monitor.check(
            truth.foot_force, truth.foot_moment, plate_fz, plant.unstable(), row[sl_cops].reshape(2, 7), row[sl_prop]
        )
        now = float(d.time)
        push = plant.disturbances.lateral_force(now, push_body)
        # time, joints, clipped torques, qpos, CoM and the push columns in one call
        finite = write_state_row(row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop[0], at)
        layout.write_measurement(row, meas)
        if write_internals is not None:
            write_internals(row[sl_int])
        else:
            internals = controller.internals()
            row[sl_int] = [internals[key] for key in internal_keys]
        if failure is None and not finite:
            failure = "non_finite_state"
        if failure is not None:
            failure_time = now
            break
        if k == n_ticks:
            break
        plant.step(tau)
        if k % 100 == 0:
            bar.update(min(100, n_ticks - bar.n))
    bar.close()
    wall = _time.perf_counter() - wall0
    trace = recorder.trace()
    ticks_us = tick_ns[: k + 1] * 1e-3
    sim_time = float(trace["time"][-1]) if len(trace) else 0.0
    summary = {
        "task": config.task,
        "controller": config.controller,
        "plant": config.plant,
        "seed": config.seed,
        "duration_s": config.duration_s,
        "simulated_s": sim_time,
        "balanced": failure is None,
        "failure": failure,
        "failure_time_s": failure_time,
        "max_abs_board_angle_rad": float(np.max(np.abs(trace["board.angle"]))),
        "max_abs_roller_x_m": float(np.max(np.abs(trace["roller.x"]))),
        "max_abs_com_x_m": float(np.max(np.abs(trace["com.x"]))),
        "min_cop_margin_m": float(min(np.min(trace["cop_margin.left"]), np.min(trace["cop_margin.right"]))),
        "control_tick_us_median": float(np.median(ticks_us)),
        "control_tick_us_p99": float(np.percentile(ticks_us, 99)),
        "realtime_factor": sim_time / wall if wall > 0 else float("inf"),
        "wall_s": wall,
        "mass_factors_min": float(mass_factors.min()),
        "mass_factors_max": float(mass_factors.max()),
    }
    return TrialResult(config=config, trace=trace, summary=summary)
