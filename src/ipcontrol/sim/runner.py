"""The trial loop: sensors → estimator → controller → plant, at the control rate.

:func:`simulate` is handed the controller (an object, or a factory it calls with the
trial's :class:`~ipcontrol.policies.base.ControllerContext`); it resolves no names.

Per control tick (1 kHz by default):

1. the plant refreshes its derived quantities at the current state;
2. the sensors are read and corrupted (noise, bias, scale, delay, zero offsets, the
   injected faults of :mod:`ipcontrol.sim.faults`); a group with a non-finite value or
   a stale one (:class:`~ipcontrol.sim.faults.StaleDetector`: a noisy channel that
   repeats its reading bit for bit) is replaced by its last good reading
   (:class:`~ipcontrol.sim.faults.InputGuard`) and named in the measurement's ``held``;
3. the estimator rebuilds the controller's view of the state; the controller
   returns joint torques (this is the timed "control tick", against the deadline
   ``config.deadline_s`` on the monotonic ``time.perf_counter_ns``);
4. the failure conditions are checked on the true state and the tick is recorded
   (foot status, sole CoPs, prop state and the failure checks in one compiled call,
   :class:`~ipcontrol.sim._monitor.TickMonitor`, written straight into the trace row;
   the controller's diagnostics through its ``internals_into`` when it has one);
5. the plant applies the torques for one control period (physics sub-steps); a
   non-finite torque never reaches it: the trial fails (``non_finite_torque``).

The summary's ``faults`` counts the fault events of the trial (the fault policy of
:mod:`ipcontrol.faults`): the loop's own (:data:`~ipcontrol.faults.RUNNER_FAULTS`,
always present) and the controller's (its optional ``faults()``); the control ticks
past their deadline are ``deadline_overrun`` (the one count that depends on the wall
clock, also the summary's ``control_tick_overruns``).

Everything random is drawn from generators seeded by ``config.seed`` (one stream per
purpose), so the same config gives the same trace bit for bit.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
from tqdm import tqdm

from ipcontrol.errors import InvalidValue, SimulationError
from ipcontrol.estimation.factory import make_estimator
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.faults import RUNNER_FAULTS, fault_counts
from ipcontrol.policies.base import Controller, ControllerFactory
from ipcontrol.sim._monitor import TickMonitor
from ipcontrol.sim._row import (
    ROW_FINITE,
    ROW_FLAGGED,
    _measurement_checked_kernel,
    _measurement_kernel,
    write_state_row_checked,
)
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.context import controller_context, plant_world_for
from ipcontrol.sim.failures import FailureDetector
from ipcontrol.sim.faults import FaultInjector, InputGuard, StaleDetector, all_finite
from ipcontrol.sim.plant import Plant
from ipcontrol.sim.result import TrialResult
from ipcontrol.sim.sensors import Measurement, SensorSuite
from ipcontrol.sim.trace import TraceRecorder
from ipcontrol.world.world import World

_SIDES = ("left", "right")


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


def _measurement_arrays(meas: Measurement) -> tuple[Any, ...]:
    """A measurement's groups in the trace's column order, as the row kernels take them."""
    return (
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
        self._no_stale = (
            np.zeros(0),
            np.zeros(0, dtype=np.bool_),
            np.zeros(0, dtype=np.bool_),
            np.zeros(0, dtype=np.bool_),
        )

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
                *_measurement_arrays(meas),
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

    def write_measurement_checked(
        self, row: np.ndarray, meas: Measurement, stale: StaleDetector | None
    ) -> tuple[bool, bool]:
        """:meth:`write_measurement`, then whether the columns written are all finite
        (:func:`~ipcontrol.sim.faults.all_finite`) and, with ``stale``, whether they
        hold a stale channel (``stale.check``): one compiled call (numba), else the
        three calls.  Returns ``(finite, repeated)``."""
        sl = self.measurement
        if _measurement_checked_kernel is None:
            self.write_measurement(row, meas)
            columns = row[sl]
            return bool(all_finite(columns)), stale is not None and stale.check(columns)
        prev, checked, armed, hit = stale.buffers if stale is not None else self._no_stale
        code = _measurement_checked_kernel(
            row,
            sl.start,
            sl.stop,
            *_measurement_arrays(meas),
            stale is not None,
            prev,
            checked,
            armed,
            hit,
        )
        if code < 0:
            raise SimulationError(
                f"the measurement does not fit its trace columns {sl.start}..{sl.stop} (sensor arrays of other sizes)"
            )
        return bool(code & ROW_FINITE), bool(code & ROW_FLAGGED)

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


def _build(controller: Controller | ControllerFactory, context: Any) -> Controller:
    """``controller`` itself when it is a controller object, else ``controller(context)``."""
    if hasattr(controller, "compute") and not isinstance(controller, type):
        return controller  # type: ignore[return-value]
    if not callable(controller):
        raise InvalidValue(
            f"a trial needs a controller object (with compute and internals) or a factory "
            f"(ControllerContext -> controller), got {controller!r}"
        )
    built = controller(context)
    if not hasattr(built, "compute") or not hasattr(built, "internals"):
        raise InvalidValue(f"the controller factory {controller!r} returned {built!r}, not a controller")
    return built


def simulate(
    config: TrialConfig,
    controller: Controller | ControllerFactory,
    *,
    builds_models: bool | None = None,
    progress: bool = False,
) -> TrialResult:
    """Run one trial with ``controller`` and return its config, trace and summary.

    Args:
        config: the trial (validated here).  ``config.controller`` is only the name the
            trial is recorded under (summary, progress bar).
        controller: a controller object (used as it is) or a factory
            ``ControllerContext -> controller``, called with the trial's context
            (:func:`~ipcontrol.sim.context.controller_context`).
        builds_models: the controller builds models of the loop beneath it (with
            ``mass_error_scope="models"`` its running model is then exact); default:
            the ``builds_models`` attribute of ``controller``, else False.
        progress: draw a progress bar on stderr.

    Raises:
        InvalidValue, InvalidChoice: a bad configuration or controller.
    """
    config.validate()
    if builds_models is None:
        builds_models = bool(getattr(controller, "builds_models", False))
    seeds = np.random.SeedSequence(config.seed).spawn(3)
    sensor_rng = np.random.default_rng(seeds[1])  # seeds[0]: the model errors' stream
    plant_world = plant_world_for(config)
    context = controller_context(config, plant_world, builds_models=builds_models)
    ctrl_world = context.world
    plant = Plant(plant_world, config)
    sensors = SensorSuite(plant_world, config, sensor_rng)
    injector = FaultInjector(plant_world, config, np.random.default_rng(seeds[2]))
    guard = InputGuard()
    loop_faults = dict.fromkeys(RUNNER_FAULTS, 0)
    deadline_ns = 1e9 * config.deadline_s
    stale = StaleDetector(config, len(plant_world.actuated_joints))
    stale_check = stale if stale.active else None
    estimator = make_estimator(config.estimator, ctrl_world, config.observation_model, config.joint_velocity_cutoff_hz)
    controller = _build(controller, context)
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
    load_cells = None
    if config.calibration_from:
        from ipcontrol.calibration.sensor_loop import load_cell_stage

        load_cells = load_cell_stage(plant_world, config.seed, config.calibration_from)
    offsets = context.model_errors.joint_offsets
    offset_correction = None
    if offsets:
        offset_correction = np.array([offsets.get(j, 0.0) for j in plant_world.actuated_joints])
    wall0 = _time.perf_counter()
    k = 0
    injecting = bool(config.faults)
    for k in range(n_ticks + 1):
        plant.refresh()
        meas = sensors.read(d)
        if load_cells is not None:  # the load cells read through a calibration (``calibration_from``)
            meas = load_cells.read(meas)
        if offset_correction is not None:  # identified zero offsets (``model_from``)
            meas = dataclasses.replace(meas, joint_pos=meas.joint_pos - offset_correction)
        if injecting:
            meas = injector.measurement(meas)
        row = recorder.next_row()
        # the readings as sent (faults included) into the row, checked for non-finite
        # and stale values in the same call
        finite, repeated = layout.write_measurement_checked(row, meas, stale_check)
        if finite and not repeated:
            guard.remember(meas)
        else:
            if not finite:
                loop_faults["non_finite_input"] += 1
            if repeated:
                loop_faults["stale_input"] += 1
            meas = guard.clean(meas, stale.stale_fields() if repeated else ())
        t0 = _time.perf_counter_ns()
        if estimator is not None:
            estimator.estimate(meas, state)
        else:
            state.time, state.measurement = float(d.time), meas
            state.qpos[:], state.qvel[:] = d.qpos, d.qvel
        tau = np.asarray(controller.compute(state), dtype=float)
        tick_ns[k] = dt_ns = _time.perf_counter_ns() - t0
        if dt_ns > deadline_ns:
            loop_faults["deadline_overrun"] += 1
        if tau.shape != tau_shape:
            raise SimulationError(f"controller {config.controller!r} returned torques of shape {tau.shape}")
        truth = sensors.last_truth
        assert truth is not None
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
        finite, beyond = write_state_row_checked(
            row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop[0], at
        )
        if write_internals is not None:
            write_internals(row[sl_int])
        else:
            internals = controller.internals()
            row[sl_int] = [internals[key] for key in internal_keys]
        if not finite:
            loop_faults["non_finite_torque"] += 1
            if failure is None:
                failure = "non_finite_torque"
        elif beyond:
            loop_faults["saturated_torque"] += 1
        if failure is not None:
            failure_time = now
            break
        if k == n_ticks:
            break
        plant.step(injector.torques(tau, now) if injector.active else tau)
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
        "robot": plant_world.robot.name,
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
        "control_tick_overruns": loop_faults["deadline_overrun"],
        "realtime_factor": sim_time / wall if wall > 0 else float("inf"),
        "wall_s": wall,
        "mass_factors_min": float(context.model_errors.mass_factors.min()),
        "mass_factors_max": float(context.model_errors.mass_factors.max()),
        "models": model_provenance(controller),
        "faults": {**loop_faults, **fault_counts(controller)},
    }
    if load_cells is not None:
        summary["load_cells"] = load_cells.report()
    if config.faults or config.torque_scale_error:
        summary["injected_faults"] = injector.report()
        if injector.torque_scale is not None:
            summary["torque_scale_min"] = float(injector.torque_scale.min())
            summary["torque_scale_max"] = float(injector.torque_scale.max())
    return TrialResult(config=config, trace=trace, summary=summary)


def model_provenance(controller: object) -> list[dict[str, Any]]:
    """The controller's ``model_provenance()`` (one dict per cascade level that has a
    model), or ``[]`` for a controller that builds no models."""
    provenance = getattr(controller, "model_provenance", None)
    return [dict(entry) for entry in provenance()] if callable(provenance) else []
