"""The trial loop's fast paths against straightforward references, bit for bit:

- ``SensorSuite.read`` (all groups corrupted as whole vectors, one block of noise
  draws per tick) against the group-by-group computation it replaced;
- ``Plant.step`` right after ``Plant.refresh`` (the first physics step reuses the
  refreshed position and velocity stages) against ``mj_step``;
- the trial's trace row (written in place) against the trace's own meaning, and its
  measurement columns (one concatenation) against the group-by-group writes.
"""

from __future__ import annotations

from collections import deque
from typing import ClassVar

import mujoco
import numpy as np
import pytest

from ipcontrol.experiments import run_trial
from ipcontrol.sim import Push, TrialConfig
from ipcontrol.sim.config import SignalNoise
from ipcontrol.sim.failures import foot_status
from ipcontrol.sim.plant import Disturbances, Plant
from ipcontrol.sim.sensors import SensorSuite, _rotate_quat
from ipcontrol.world import World


class _ReferenceSensors:
    """The group-by-group sensor model (noise drawn per group, in read order)."""

    GROUPS: ClassVar[dict[str, int]] = {
        "joint_pos": 34,
        "joint_vel": 34,
        "joint_torque": 34,
        "foot_force": 6,
        "foot_moment": 6,
        "imu_gyro": 3,
        "imu_accel": 3,
        "board_gyro": 3,
        "plate_force": 1,
        "plate_cop": 2,
    }

    def __init__(self, fast: SensorSuite, config: TrialConfig, rng: np.random.Generator) -> None:
        self.fast, self.rng, self.config = fast, rng, config
        # the same construction-time draws as SensorSuite: zero offsets, then scales
        nj = len(fast.world.actuated_joints)
        if config.joint_zero_offset_std_rad:
            rng.standard_normal(nj)
        self.scale, self.buf = {}, {}
        for g, n in self.GROUPS.items():
            spec = config.signal(g)
            self.scale[g] = 1.0 + spec.scale_error_std * rng.standard_normal(n) if spec.scale_error_std else np.ones(n)
            self.buf[g] = deque(maxlen=round(spec.delay_ms * 1e-3 / config.control_dt) + 1)
        self.qbuf = {
            g: deque(maxlen=round(config.signal(g).delay_ms * 1e-3 / config.control_dt) + 1)
            for g in ("imu_orientation", "board_orientation")
        }
        self.plate_next, self.plate_hold = 0.0, (0.0, np.zeros(2))

    def _group(self, g: str, value: np.ndarray) -> np.ndarray:
        spec = self.config.signal(g)
        out = value * self.scale[g] + spec.bias
        if spec.noise_std:
            out = out + spec.noise_std * self.rng.standard_normal(value.shape)
        self.buf[g].append(out)
        return self.buf[g][0]

    def _quat(self, g: str, quat: np.ndarray) -> np.ndarray:
        spec = self.config.signal(g)
        q = quat.copy()
        if spec.bias:
            q = _rotate_quat(q, np.array([0.0, spec.bias, 0.0]))
        if spec.noise_std:
            q = _rotate_quat(q, spec.noise_std * self.rng.standard_normal(3))
        self.qbuf[g].append(q)
        return self.qbuf[g][0]

    def read(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        f, sd = self.fast, data.sensordata
        out = {"joint_pos": self._group("joint_pos", sd[f._q]) + f.zero_offsets}
        out["joint_vel"] = self._group("joint_vel", sd[f._v])
        out["joint_torque"] = self._group("joint_torque", sd[f._tau])
        ff, fm = f.true_foot_wrenches(data)
        out["foot_force"] = self._group("foot_force", ff.ravel()).reshape(2, 3)
        out["foot_moment"] = self._group("foot_moment", fm.ravel()).reshape(2, 3)
        qa, ga, aa = f._imu
        out["imu_gyro"] = self._group("imu_gyro", sd[ga].copy())
        out["imu_accel"] = self._group("imu_accel", sd[aa].copy())
        out["imu_quat"] = self._quat("imu_orientation", sd[qa])
        if f._board is not None:
            out["board_gyro"] = self._group("board_gyro", sd[f._board[1]].copy())
            out["board_quat"] = self._quat("board_orientation", sd[f._board[0]])
        if data.time + 1e-12 >= self.plate_next:
            self.plate_hold = f.true_plate(data)
            self.plate_next += 1.0 / 200.0
        fz, cop = self.plate_hold
        out["plate_force_z"] = self._group("plate_force", np.array([fz]))
        out["plate_cop"] = self._group("plate_cop", cop)
        return out


def _states(world: World, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    rng = np.random.default_rng(seed)
    q0 = world.stance_qpos()
    out = []
    for k in range(n):
        q = q0.copy()
        q[world.actuated_qpos] += 0.02 * rng.standard_normal(len(world.actuated_qpos))
        v = 0.1 * rng.standard_normal(world.nv)
        out.append((q, v, 1e-3 * k))
    return out


@pytest.mark.parametrize(
    ("task", "signals", "zero_std"),
    [
        ("bongo", None, 0.0),  # the realistic defaults: noise on every group
        (
            "bongo",
            {
                "joint_pos": SignalNoise(noise_std=1e-3, bias=0.01, scale_error_std=0.05, delay_ms=3.0),
                "joint_torque": SignalNoise(scale_error_std=0.1, delay_ms=1.0),
                "foot_force": SignalNoise(noise_std=2.0, bias=1.0, delay_ms=2.0),
                "imu_orientation": SignalNoise(noise_std=1e-3, bias=0.01, delay_ms=2.0),
                "board_orientation": SignalNoise(noise_std=2e-3),
                "plate_cop": SignalNoise(noise_std=1e-3, delay_ms=4.0),
                "imu_accel": SignalNoise(bias=0.3),
            },
            0.01,
        ),
        (
            "stand",
            {"imu_gyro": SignalNoise(noise_std=1e-2, delay_ms=2.0), "joint_vel": SignalNoise(noise_std=0.1)},
            0.0,
        ),
    ],
)
def test_sensor_read_equals_group_by_group_reference(task: str, signals: dict | None, zero_std: float) -> None:
    world = World.load(task, "ideal")
    kw = {} if signals is None else {"signals": signals}
    config = TrialConfig(task=task, joint_zero_offset_std_rad=zero_std, **kw)
    fast = SensorSuite(world, config, np.random.default_rng(11))
    ref = _ReferenceSensors(fast, config, np.random.default_rng(11))
    data = world.new_data()
    for q, v, t in _states(world, 12, 3):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        got, want = fast.read(data), ref.read(data)
        for key, value in want.items():
            np.testing.assert_array_equal(np.asarray(getattr(got, key)).ravel(), np.asarray(value).ravel(), err_msg=key)
        truth = fast.last_truth
        assert truth is not None and truth.time == t
        fz, cop = fast.true_plate(data)
        assert truth.plate_force_z == fz and np.array_equal(truth.plate_cop, cop)


def test_plate_cop_matches_numpy_cross_product() -> None:
    """The written-out cross product of ``true_plate`` against ``np.cross``."""
    world = World.load("bongo", "ideal")
    s = SensorSuite(world, TrialConfig(task="bongo"), np.random.default_rng(0))
    data = world.new_data()
    for q, v, t in _states(world, 5, 4):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        fa, ta = s._plate
        rot = data.site_xmat[s._plate_site].reshape(3, 3)
        f, tq = rot @ data.sensordata[fa], rot @ data.sensordata[ta]
        t0 = tq + np.cross(data.site_xpos[s._plate_site] - s._plate_origin, f)
        fz, cop = s.true_plate(data)
        assert fz == abs(f[2])
        np.testing.assert_array_equal(cop, [-t0[1] / f[2], t0[0] / f[2]])


def _reference_step(plant: Plant, data: mujoco.MjData, tau: np.ndarray) -> None:
    """What Plant.step did before the fast path: every sub-step a full mj_step."""
    np.clip(tau, -plant.world.torque_limits, plant.world.torque_limits, out=data.ctrl)
    for _ in range(plant.substeps):
        plant.disturbances.apply(data, float(data.time))
        mujoco.mj_step(plant.model, data)


@pytest.mark.parametrize("plant_kind", ["ideal", "contact"])
def test_plant_step_after_refresh_equals_mj_step(plant_kind: str) -> None:
    config = TrialConfig(
        task="bongo",
        plant=plant_kind,
        pushes=(Push("pelvis", 40.0, 0.005, 0.02, offset_m=0.1), Push("roller", 20.0, 0.01, 0.01)),
    )
    world = World.load("bongo", plant_kind)
    fast = Plant(world, config)
    ref = Plant(World.load("bongo", plant_kind), config)
    rng = np.random.default_rng(2)
    for k in range(40):
        fast.refresh()
        ref.refresh()
        for name in ("qpos", "qvel", "qacc", "sensordata", "xfrc_applied", "efc_force", "qacc_warmstart", "act"):
            np.testing.assert_array_equal(getattr(fast.data, name), getattr(ref.data, name), err_msg=f"{name} @ {k}")
        tau = ref.data.qfrc_bias[world.actuated_dofs] + 5.0 * rng.standard_normal(world.nu)
        fast.step(tau)
        _reference_step(ref, ref.data, tau)
    np.testing.assert_array_equal(fast.data.qpos, ref.data.qpos)
    np.testing.assert_array_equal(fast.data.qvel, ref.data.qvel)


def test_plant_step_without_refresh_or_after_an_edit_uses_mj_step() -> None:
    config = TrialConfig(task="stand")
    fast, ref = Plant(World.load("stand", "ideal"), config), Plant(World.load("stand", "ideal"), config)
    tau = np.zeros(fast.world.nu)
    fast.step(tau)  # no refresh before: plain mj_step
    _reference_step(ref, ref.data, tau)
    np.testing.assert_array_equal(fast.data.qpos, ref.data.qpos)
    fast.refresh()
    fast.data.qvel[0] += 0.01  # edited after the refresh: the refreshed stages are stale
    ref.data.qvel[0] += 0.01
    fast.step(tau)
    _reference_step(ref, ref.data, tau)
    np.testing.assert_array_equal(fast.data.qvel, ref.data.qvel)


def test_trace_row_layout_matches_the_columns() -> None:
    result = run_trial(TrialConfig(task="bongo", controller="base", duration_s=0.02, seed=1))
    tr = result.trace
    world = World.load("bongo", "ideal")
    assert np.all(np.isfinite(np.column_stack([tr[c] for c in tr.names])))
    np.testing.assert_allclose(np.diff(tr["time"]), 1e-3, rtol=1e-9)
    for joint, adr in zip(world.actuated_joints, world.actuated_qpos, strict=True):
        np.testing.assert_array_equal(tr[f"q.{joint}"], tr[f"qpos.{adr}"])
    # the recorded sensor readings are the estimator's inputs: the encoders track q
    assert np.max(np.abs(tr["sensor.joint_pos.left_knee"] - tr["q.left_knee"])) < 1e-3
    assert np.all(tr["ctrl.qp_status"] >= -1)
    assert np.all(np.abs(tr["cop.left.x"] - tr["cop.left.x"][0]) < 0.2)


def _reference_foot_status(world: World, data: mujoco.MjData, forces: np.ndarray, moments: np.ndarray) -> tuple:
    """The vectorized foot status the scalar one replaced."""
    hx, hy = world.sole_half_size
    normal = forces[:, 2].copy()
    safe = np.where(np.abs(normal) > 1e-9, normal, 1e-9)
    cop = np.column_stack([-moments[:, 1] / safe, moments[:, 0] / safe])
    margin = np.minimum(hx - np.abs(cop[:, 0]), hy - np.abs(cop[:, 1]))
    tangential = np.hypot(forces[:, 0], forces[:, 1]) / np.maximum(np.abs(safe), 1e-9)
    hp, hm = data.xpos[world.support_body], data.xmat[world.support_body].reshape(3, 3)
    slip, lift, tilt = np.zeros(2), np.zeros(2), np.zeros(2)
    for i, (side, sid) in enumerate(world.sole_sites.items()):
        p0, r0 = world.sole_in_support[side]
        p = hm.T @ (data.site_xpos[sid] - hp)
        r = hm.T @ data.site_xmat[sid].reshape(3, 3)
        slip[i] = float(np.hypot(*(p - p0)[:2]))
        lift[i] = float((p - p0)[2])
        cos = np.clip((np.trace(r0.T @ r) - 1.0) / 2.0, -1.0, 1.0)
        tilt[i] = float(np.arccos(cos))
    return normal, cop, margin, tangential, slip, lift, tilt


@pytest.mark.parametrize("plant_kind", ["ideal", "contact"])
def test_foot_status_equals_vectorized_reference(plant_kind: str) -> None:
    world = World.load("bongo", plant_kind)
    sensors = SensorSuite(world, TrialConfig(task="bongo", plant=plant_kind), np.random.default_rng(0))
    data = world.new_data()
    rng = np.random.default_rng(1)
    for q, v, t in _states(world, 8, 6):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        forces, moments = sensors.true_foot_wrenches(data)
        cases = [(forces, moments), (forces * 0.0, moments), (forces + 1e3 * rng.standard_normal((2, 3)), moments)]
        nan = forces.copy()
        nan[1] = np.nan
        cases.append((nan, moments))
        for f, m in cases:
            got = foot_status(world, data, f, m)
            want = _reference_foot_status(world, data, f, m)
            fields = (got.normal_force, got.cop, got.cop_margin, got.tangential_ratio, got.slip, got.lift, got.tilt)
            for a, b in zip(fields, want, strict=True):
                np.testing.assert_array_equal(a, b)


def test_plant_reports_simulator_warnings() -> None:
    plant = Plant(World.load("stand", "ideal"), TrialConfig(task="stand"))
    assert not plant.unstable()
    plant.refresh()
    plant.data.qvel[0] = np.nan
    plant.step(np.zeros(plant.world.nu))
    assert plant.unstable()


def test_measurement_row_write_equals_group_by_group() -> None:
    from ipcontrol.sim.runner import _RowLayout

    world = World.load("bongo", "ideal")
    sensors = SensorSuite(world, TrialConfig(task="bongo"), np.random.default_rng(4))
    layout = _RowLayout(world, 3)
    data = world.new_data()
    for q, v, t in _states(world, 4, 9):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        meas = sensors.read(data)
        fast, ref = np.full(layout.width, np.nan), np.full(layout.width, np.nan)
        layout.write_measurement(fast, meas)
        layout.write_measurement_by_group(ref, meas)
        np.testing.assert_array_equal(fast, ref)  # the same values, the other columns untouched (NaN)
        assert np.isfinite(fast[layout.measurement]).all()


@pytest.mark.parametrize("compiled", [True, False])
def test_checked_measurement_write_equals_the_write_and_its_checks(
    compiled: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``write_measurement_checked`` (one compiled call, or without numba the three
    calls) writes the columns ``write_measurement`` writes and returns what
    ``all_finite`` and a second stale detector's ``check`` give on them, tick by tick:
    fresh readings, an exact repeat (stale), a NaN, and without a detector."""
    import dataclasses

    from ipcontrol.errors import SimulationError
    from ipcontrol.sim import runner
    from ipcontrol.sim.faults import StaleDetector, all_finite
    from ipcontrol.sim.runner import _RowLayout

    if not compiled:  # the path without numba: the three calls
        monkeypatch.setattr(runner, "_measurement_checked_kernel", None)

    world = World.load("bongo", "ideal")
    config = TrialConfig(task="bongo")
    sensors = SensorSuite(world, config, np.random.default_rng(6))
    layout = _RowLayout(world, 3)
    nj = len(world.actuated_joints)
    fused, ref = StaleDetector(config, nj), StaleDetector(config, nj)
    assert fused.active
    data = world.new_data()
    readings = []
    for q, v, t in _states(world, 5, 11):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        readings.append(sensors.read(data))
    bad = readings[2].joint_vel.copy()
    bad[3] = np.nan
    readings += [readings[-1], dataclasses.replace(readings[-1], joint_vel=bad), readings[0]]
    seen = set()
    for meas in readings:
        for stale in (fused, None):
            row, expected_row = np.full(layout.width, -1.0), np.full(layout.width, -1.0)
            got = layout.write_measurement_checked(row, meas, stale)
            layout.write_measurement(expected_row, meas)
            columns = expected_row[layout.measurement]
            repeated = ref.check(columns) if stale is not None else False
            assert got == (all_finite(columns), repeated)
            np.testing.assert_array_equal(row, expected_row)
            seen.add(got)
    assert {(True, False), (True, True)} <= seen and any(not finite for finite, _ in seen)
    short = dataclasses.replace(readings[0], joint_vel=readings[0].joint_vel[:-1])
    with pytest.raises(SimulationError, match="does not fit its trace columns"):
        layout.write_measurement_checked(np.zeros(layout.width), short, fused)


def test_noise_blocks_continue_the_stream_across_blocks() -> None:
    """Readings drawn from blocks equal one ``standard_normal`` call per tick, also
    across a block boundary (a small block forces several)."""
    world = World.load("stand", "ideal")
    config = TrialConfig(task="stand")
    blocked = SensorSuite(world, config, np.random.default_rng(5))
    blocked.NOISE_BLOCK_TICKS = 3
    per_tick = SensorSuite(world, config, np.random.default_rng(5))
    per_tick.NOISE_BLOCK_TICKS = 1
    data = world.new_data()
    for q, v, t in _states(world, 8, 2):
        data.qpos[:], data.qvel[:], data.time = q, v, t
        mujoco.mj_forward(world.model, data)
        a, b = blocked.read(data), per_tick.read(data)
        np.testing.assert_array_equal(a.joint_vel, b.joint_vel)
        np.testing.assert_array_equal(a.imu_quat, b.imu_quat)
        np.testing.assert_array_equal(a.foot_force, b.foot_force)


def test_disturbances_skip_rewriting_unchanged_forces() -> None:
    """State-independent forces (the umbilical, pushes at the centre of mass) are left in
    ``xfrc_applied`` while the same pushes are active: bit for bit the forces of a
    rewrite at every call, across push starts and ends and a second data."""
    world = World.load("bongo", "ideal")
    pushes = (Push("roller", 50.0, 0.010, 0.020), Push("pelvis", -30.0, 0.020, 0.005, axis="y"))
    fast = Disturbances(world, pushes, 12.0)
    ref = Disturbances(world, pushes, 12.0)
    ref._state_dependent = True  # the reference rewrites at every call
    assert not fast._state_dependent
    da, db, dr = world.new_data(), world.new_data(), world.new_data()
    skipped = 0
    for k in range(80):
        t = 0.0005 * k
        data = da if k % 7 else db  # another data is written afresh
        before = data.xfrc_applied.copy()
        fast.apply(data, t)
        ref.apply(dr, t)
        skipped += int(np.array_equal(before, data.xfrc_applied) and fast._written is not None)
        np.testing.assert_array_equal(data.xfrc_applied, dr.xfrc_applied, err_msg=f"t = {t}")
    assert skipped > 40
    assert Disturbances(world, (Push("pelvis", 1.0, 0.0, 1.0, offset_m=0.1),), 0.0)._state_dependent
