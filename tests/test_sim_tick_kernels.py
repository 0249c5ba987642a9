"""The trial loop's fused per-tick calls against reference code,
bit for bit: the base policy's one-call compiled tick (:func:`_kernels.base_tick_into`)
against a verbatim copy of the three-call reference tick, on the branches it has (free
gravity minimiser or the internal-wrench QP; τ_d feasible or the six-variable QP); the
trial monitor (:class:`TickMonitor`: foot status, prop state and failure checks in one
call) against :class:`FootMonitor`, :class:`PropMonitor` and
:meth:`FailureDetector.check`, including every failure reason; the row writer against
its NumPy form; the estimator's compiled steps against its NumPy steps; the ``rhc``
controller's ``internals_into`` against ``internals()``."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
import pytest

from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.estimation.kinematic import _NumPyEstimator
from ipcontrol.options import from_dict
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy, _kernels
from ipcontrol.policies.base_pose.output_qp import WrenchRows
from ipcontrol.sim import TrialConfig
from ipcontrol.sim import _monitor as MON
from ipcontrol.sim import _row as ROW
from ipcontrol.sim.config import FailureThresholds
from ipcontrol.sim.failures import FailureDetector
from ipcontrol.sim.runner import _internals_writer
from ipcontrol.sim.sensors import SensorSuite
from ipcontrol.world import World

pytestmark = pytest.mark.skipif(not (_kernels.AVAILABLE and MON.COMPILED), reason="numba not installed")


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _states(world: World, n: int, seed: int, scale: float = 0.7) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = world.stance_qpos()
        q[world.actuated_qpos] += scale * 0.03 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = scale * 0.1 * rng.standard_normal(world.nu)
        out.append((q, v))
    return out


# ---------------------------------------------------------------------- base policy
def _reference_torques_compiled(policy: BasePosePolicy, ls: Any, a: np.ndarray) -> tuple[np.ndarray, Any]:
    """The compiled tick in its straightforward reference form (gravity kernel, output kernel
    returning its arrays, then the output QP)."""
    q_des = policy._desired_joints(a)
    err = ls.qpos[policy._aq] - q_des
    ad = policy._ad
    vel = ls.qvel[ad]
    tau_p, P, z, selector = policy.gravity.solve_lean_compiled(ls)
    corr = policy._zeros_nu
    policy._int["pose_error_norm"] = math.sqrt(float(err @ err))
    qp = policy.qp
    assert qp is not None
    tau_g, tau_d, omega, w0, w_d, viol, excess, OH, P6, A6, ok = _kernels.output_prep(
        tau_p,
        P,
        z,
        corr,
        err,
        vel,
        policy._nkp,
        policy._kd,
        ls.jc,
        ls.mass_solve_rows(ls.jc),
        ls.passive,
        ls.bias,
        ls.jdot_v,
        selector,
        ad.start,
        ad.stop - ad.start,
        policy._lim,
        policy._out_rows,
        policy._out_bound,
        qp._Hinv,
    )
    assert ok
    policy._int["gravity_torque_norm"] = math.sqrt(float(tau_g @ tau_g))
    rows = WrenchRows(omega, w0, policy._out_rows, policy._out_bound, policy._row_names)
    res, wf = qp.solve_prepared(tau_d, rows, w_d, viol, excess, OH, P6, A6)
    policy._cop_margins(wf)
    return res.tau, res


_INTERNALS = ("pose_error_norm", "gravity_torque_norm", "cop_margin_pred.left", "cop_margin_pred.right")


@pytest.mark.parametrize(("task", "plant"), [("stand", "ideal"), ("bongo", "ideal"), ("bongo", "contact")])
def test_one_call_base_tick_is_bit_identical_to_the_three_call_tick(task: str, plant: str) -> None:
    world = World.load(task, plant)
    extra: dict[str, Any] = {"command": {"action_basis": "board_tilt", "action": [0.01]}} if task == "bongo" else {}
    policy = BasePosePolicy(world, from_dict(BasePolicyOptions, extra))
    assert policy.path == "compiled" and policy.qp is not None
    grav = policy.gravity
    qp_calls = [0]
    support_qp = grav.support_qp

    def counted(ws: tuple[Any, ...]) -> np.ndarray:
        qp_calls[0] += 1
        return support_qp(ws)

    grav.support_qp = counted  # type: ignore[method-assign]
    statuses = []
    for q, v in _states(world, 15, seed=21):
        a = policy.command_at(0.0)
        tau_ref, res_ref = _reference_torques_compiled(policy, policy.dynamics.state(q, v), a)
        want = [policy._int[k] for k in _INTERNALS]
        before = qp_calls[0]
        tau, res = policy._torques_compiled(policy.dynamics.state(q, v), a)
        assert res is not None
        assert _bits(tau) == _bits(tau_ref)
        assert (res.status, res.n_active, _bits(res.correction_norm)) == (
            res_ref.status,
            res_ref.n_active,
            _bits(res_ref.correction_norm),
        )
        assert _bits(res.constraints.omega) == _bits(res_ref.constraints.omega)
        assert _bits([policy._int[k] for k in _INTERNALS]) == _bits(want)
        assert _bits(policy._pose_displacement) == _bits(policy.pose_displacement(q[policy._aq]))
        statuses.append((res.status, qp_calls[0] > before))
    # both branches of each stage were taken
    assert any(s == "solved" for s, _ in statuses) and any(s == "unconstrained" for s, _ in statuses), statuses
    if task != "bongo" or plant == "ideal":
        assert any(used for _, used in statuses) and not all(used for _, used in statuses), statuses


def test_compiled_tick_without_the_output_qp_takes_the_separate_calls() -> None:
    world = World.load("stand", "ideal")
    policy = BasePosePolicy(world, from_dict(BasePolicyOptions, {"output_qp": {"enabled": False}}))
    assert policy.path == "compiled" and policy.qp is None
    for q, v in _states(world, 4, seed=6):
        tau, res = policy._torques_compiled(policy.dynamics.state(q, v), policy.command_at(0.0))
        ref, _ = policy._torques_fast(policy.dynamics.state(q, v), policy.command_at(0.0))
        assert res is None
        np.testing.assert_allclose(tau, ref, atol=1e-8)


def test_one_call_base_tick_detects_a_changed_input() -> None:
    """The comparison above can fail: another command gives other torques."""
    world = World.load("stand", "ideal")
    policy = BasePosePolicy(world)
    q, v = _states(world, 1, seed=5)[0]
    tau_ref, _ = _reference_torques_compiled(policy, policy.dynamics.state(q, v), policy.command_at(0.0))
    v2 = v.copy()
    v2[world.actuated_dofs[0]] += 1e-9
    tau, _ = policy._torques_compiled(policy.dynamics.state(q, v2), policy.command_at(0.0))
    assert _bits(tau) != _bits(tau_ref)


# ---------------------------------------------------------------------- trial monitor
def _cases(world: World, sensors: SensorSuite, data: mujoco.MjData, seed: int) -> list[tuple[np.ndarray, ...]]:
    """Foot wrenches for the current state: the true ones, unloaded, random, NaN."""
    rng = np.random.default_rng(seed)
    forces, moments = sensors.true_foot_wrenches(data)
    nan = forces.copy()
    nan[1, 2] = np.nan
    return [
        (forces, moments),
        (forces * 0.0, moments),
        (forces + 1e3 * rng.standard_normal((2, 3)), moments + 50.0 * rng.standard_normal((2, 3))),
        (nan, moments),
    ]


_THRESHOLDS = [
    FailureThresholds(),
    FailureThresholds(pelvis_min_height_m=5.0),
    FailureThresholds(board_floor_clearance_m=1.0),
    FailureThresholds(roller_min_normal_force_n=1e6),
    FailureThresholds(min_normal_force_n=1e6),
    FailureThresholds(cop_margin_m=0.5),
    FailureThresholds(friction_coefficient=0.0),
    FailureThresholds(foot_lift_m=0.0),
    FailureThresholds(foot_slip_m=0.0),
]


@pytest.mark.parametrize(
    ("task", "plant"),
    [("bongo", "ideal"), ("bongo", "contact"), ("seesaw", "ideal"), ("stand", "ideal"), ("stand", "contact")],
)
def test_tick_monitor_equals_the_monitors_and_the_detector(task: str, plant: str) -> None:
    world = World.load(task, plant)
    sensors = SensorSuite(world, TrialConfig(task=task, plant=plant), np.random.default_rng(0))
    data = world.new_data()
    # the prop state's reference: the prop kernel with a plank (its own test compares it
    # with World.prop_state), World.prop_state itself without one
    feet, props = MON.FootMonitor(world), MON.PropMonitor(world, compiled=world.has_board)
    reasons = set()
    for th, tilt in [*((t, 0.05) for t in _THRESHOLDS), (FailureThresholds(), -1.0)]:
        detector = FailureDetector(world, th, tilt_limit_rad=tilt)
        tick = MON.TickMonitor(world, detector, data)
        assert tick.compiled
        for q, v in [(world.stance_qpos(), np.zeros(world.nv)), *_states(world, 3, seed=8, scale=0.3)]:
            data.qpos[:], data.qvel[:] = q, v
            mujoco.mj_forward(world.model, data)
            for forces, moments in _cases(world, sensors, data, 2):
                for unstable in (False, True):
                    plate_fz = float(sensors.true_plate(data)[0])
                    block_ref, prop_ref = np.full((2, 7), -7.0), np.full(6, -7.0)
                    st = feet.status(data, forces, moments, block_ref)
                    prop = props.state(data, prop_ref)
                    want = detector.check(data, st, prop, plate_fz, unstable)
                    block, prop_out = np.full((2, 7), -7.0), np.full(6, -7.0)
                    got = tick.check(forces, moments, plate_fz, unstable, block, prop_out)
                    assert got == want
                    assert _bits(block) == _bits(block_ref) and _bits(prop_out) == _bits(prop_ref)
                    reasons.add(got)
        # a non-finite state
        data.qvel[0] = np.nan
        block, prop_out = np.empty((2, 7)), np.empty(6)
        assert tick.check(forces, moments, 100.0, False, block, prop_out) == "non_finite_state"
    expected = {None, "simulator_unstable", "pelvis_low", "foot_lifted", "foot_rolled", "foot_slipped"}
    if world.has_roller:
        expected |= {"board_touched_floor"} | ({"roller_unloaded"} if plant == "ideal" else set())
    assert expected <= reasons, reasons


# ---------------------------------------------------------------------- row writer
def test_state_row_writer_equals_numpy() -> None:
    world = World.load("bongo", "ideal")
    rng = np.random.default_rng(3)
    nu, nq, nv = world.nu, world.nq, world.nv
    aq, av = np.asarray(world.actuated_qpos), np.asarray(world.actuated_dofs)
    lim = world.torque_limits
    at = np.array([1, 1 + nu, 1 + 2 * nu, 1 + 3 * nu, 1 + 3 * nu + nq, 4 + 3 * nu + nq], dtype=np.int64)
    width = int(at[-1]) + 3 + 5
    for case in range(8):
        tau = 2.0 * lim * rng.standard_normal(nu)
        if case == 1:
            tau[:3] = (np.nan, np.inf, -np.inf)
        if case == 2:
            tau[:4] = (lim[0], -lim[1], -0.0, 0.0)
        qpos, qvel, com = rng.standard_normal(nq), rng.standard_normal(nv), rng.standard_normal(3)
        rows = [np.full(width, -9.0), np.full(width, -9.0)]
        flags = [
            ROW.write_state_row(r, 0.25, qpos, qvel, aq, av, tau, -lim, lim, com, 50.0, 300.0, 0.01, at, compiled=c)
            for r, c in zip(rows, (True, False), strict=True)
        ]
        assert flags[0] == flags[1] == (case != 1)
        assert _bits(rows[0]) == _bits(rows[1])
    with pytest.raises(ValueError, match="too short"):
        ROW.write_state_row(np.zeros(5), 0.0, qpos, qvel, aq, av, tau, -lim, lim, com, 0.0, 0.0, 0.0, at)


def test_checked_state_row_writer_equals_the_writer_and_the_limit_check() -> None:
    """``write_state_row_checked`` (one compiled call) writes what ``write_state_row``
    writes and flags what ``beyond_limits`` flags: torques within, at, beyond their
    limits and not finite."""
    from ipcontrol.sim.faults import _beyond_numpy

    world = World.load("bongo", "ideal")
    rng = np.random.default_rng(5)
    nu, nq, nv = world.nu, world.nq, world.nv
    aq, av = np.asarray(world.actuated_qpos), np.asarray(world.actuated_dofs)
    lim = world.torque_limits
    at = np.array([1, 1 + nu, 1 + 2 * nu, 1 + 3 * nu, 1 + 3 * nu + nq, 4 + 3 * nu + nq], dtype=np.int64)
    width = int(at[-1]) + 3 + 5
    seen = set()
    for case in range(12):
        tau = (0.5 if case % 2 else 2.0) * lim * rng.uniform(-1.0, 1.0, nu)
        if case == 1:
            tau[:3] = (np.nan, np.inf, -np.inf)
        if case == 2:
            tau[:4] = (lim[0], -lim[1], -0.0, 0.0)  # at the limits: not beyond
        if case == 3:
            tau[5] = np.nan  # NaN alone: not finite, not beyond
        qpos, qvel, com = rng.standard_normal(nq), rng.standard_normal(nv), rng.standard_normal(3)
        ref = np.full(width, -9.0)
        finite = ROW.write_state_row(ref, 0.25, qpos, qvel, aq, av, tau, -lim, lim, com, 50.0, 300.0, 0.01, at)
        expected = (finite, _beyond_numpy(tau, lim))
        for compiled in (True, False):
            row = np.full(width, -9.0)
            got = ROW.write_state_row_checked(
                row, 0.25, qpos, qvel, aq, av, tau, -lim, lim, com, 50.0, 300.0, 0.01, at, compiled=compiled
            )
            assert got == expected, (case, compiled)
            assert _bits(row) == _bits(ref)
        seen.add(expected)
    assert seen == {(True, True), (True, False), (False, True), (False, False)}


# ---------------------------------------------------------------------- estimator
@pytest.mark.parametrize(("task", "plant"), [("bongo", "ideal"), ("bongo", "contact"), ("stand", "contact")])
def test_compiled_estimator_steps_equal_numpy(task: str, plant: str) -> None:
    world = World.load(task, plant)
    config = TrialConfig(task=task, plant=plant)
    sensors = SensorSuite(world, config, np.random.default_rng(1))
    fast, slow = (
        KinematicEstimator(World.load(task, plant)),
        _NumPyEstimator(World.load(task, plant)),
    )
    assert fast.compiled and not slow.compiled
    data = world.new_data()
    n = world.nq
    a, b = (
        EstimatedState(0.0, np.zeros(n), np.zeros(world.nv), None),
        EstimatedState(0.0, np.zeros(n), np.zeros(world.nv), None),
    )
    for q, v in _states(world, 20, seed=4, scale=1.5):
        data.qpos[:], data.qvel[:] = q, v
        data.time += 0.001
        mujoco.mj_forward(world.model, data)
        meas = sensors.read(data)
        fast.estimate(meas, a)
        slow.estimate(meas, b)
        assert _bits(a.qpos) == _bits(b.qpos) and _bits(a.qvel) == _bits(b.qvel)
    bad = sensors.read(data)
    object.__setattr__(bad, "joint_pos", bad.joint_pos[:-1])
    with pytest.raises(ValueError, match="joint positions"):
        fast.estimate(bad, a)


# ---------------------------------------------------------------------- internals
def test_rhc_internals_into_writes_the_values_of_internals() -> None:
    from ipcontrol.controllers import make_controller
    from ipcontrol.sim.context import controller_context

    cfg = TrialConfig(task="bongo", controller="rhc", duration_s=0.01)
    context = controller_context(cfg, builds_models=True)
    world = context.world
    ctl = make_controller("rhc", context)
    keys = list(ctl.internals())
    assert _internals_writer(ctl, keys) is not None
    assert _internals_writer(ctl, keys[::-1]) is None  # another key order: the runner reads the dict
    state = EstimatedState(0.0, world.stance_qpos(), np.zeros(world.nv), None)
    for k in range(3):
        state.time = 0.001 * k
        ctl.compute(state)
        out = np.full(len(keys), np.nan)
        ctl.internals_into(out)
        d = ctl.internals()
        assert list(d) == keys
        assert _bits(out) == _bits([d[key] for key in keys])
