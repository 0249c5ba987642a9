"""Parallel rollouts (ipcontrol.systems.parallel): the same end states and the same
models as serial, a clean serial fallback, errors that reach the caller."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from _model_fields import REDUCED_MODEL_ARRAYS as _FIELDS
from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import resolve_actions
from ipcontrol.models.features import pose_features, resolve_features
from ipcontrol.models.linearize import linearize
from ipcontrol.models.reduce import ReducedModel, reduce
from ipcontrol.policies.base_pose.inflation import board_tilt_basis
from ipcontrol.policies.base_pose.policy import BasePosePolicy
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.systems import ClosedLoop, PlantSystem, SystemState, parallel, step_many
from ipcontrol.systems.parallel import start_rollouts
from ipcontrol.tasks.bongo import BongoOptions
from ipcontrol.world import World

needs_fork = pytest.mark.skipif(not parallel.can_fork(), reason="no fork on this platform: always serial")


@pytest.fixture(scope="module")
def bongo() -> World:
    return World.load("bongo", "ideal")


def _assert_same_model(a: ReducedModel, b: ReducedModel) -> None:
    for f in _FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.fingerprint == b.fingerprint


@needs_fork
def test_parallel_rollouts_equal_serial(bongo: World) -> None:
    loop = pd_closed_loop(bongo)
    x0 = loop.reference_state()
    rng = np.random.default_rng(0)
    jobs = [(x0, 0.01 * rng.standard_normal(loop.input_size)) for _ in range(5)]
    serial = step_many(loop, jobs, 0.02, workers=1)
    par = step_many(loop, jobs, 0.02, workers=2)
    assert len(par) == len(jobs)
    for a, b in zip(serial, par, strict=True):
        np.testing.assert_array_equal(a.qpos, b.qpos)
        np.testing.assert_array_equal(a.qvel, b.qvel)
        assert a.time == b.time
    # and both are the plain steps
    np.testing.assert_array_equal(serial[3].qpos, loop.step(*jobs[3], 0.02).qpos)


@needs_fork
def test_reduced_model_of_the_base_policy_loop_built_in_parallel_equals_serial(bongo: World) -> None:
    """The rhc controller's task model (base pose policy closed loop, fixed-body +
    pose features, board-tilt command), on a short interval to keep the test quick."""
    opts = BongoOptions().base_options(None)
    loop = ClosedLoop(PlantSystem(bongo), BasePosePolicy(bongo, opts))
    feats = resolve_features(bongo, ["fixed_body", *pose_features(bongo, board_tilt_basis(bongo), bongo.stance_qpos())])
    acts = resolve_actions(bongo, ["command.0"], loop.input_kind, loop.input_size)
    serial = reduce(loop, feats, acts, interval=0.03, workers=1)
    par = reduce(loop, feats, acts, interval=0.03, workers=2)
    _assert_same_model(serial, par)
    assert par.rollouts == 2 * (6 + 1) + 1


@needs_fork
def test_full_linearization_in_parallel_equals_serial() -> None:
    world = World.load("stand", "ideal")
    plant = PlantSystem(world)
    a = linearize(plant, interval=0.002, constraints=False, workers=1)
    b = linearize(plant, interval=0.002, constraints=False, workers=2)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.B, b.B)


def test_serial_fallback_without_fork(bongo: World, monkeypatch: pytest.MonkeyPatch) -> None:
    loop = pd_closed_loop(bongo)
    x0 = loop.reference_state()
    jobs = [(x0, np.zeros(loop.input_size)), (x0, np.full(loop.input_size, 0.01))]
    monkeypatch.setattr(parallel, "can_fork", lambda: False)
    out = step_many(loop, jobs, 0.01, workers=2)
    np.testing.assert_array_equal(out[1].qpos, loop.step(*jobs[1], 0.01).qpos)


def test_default_workers_are_the_idle_cpus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(parallel.WORKERS_ENV, raising=False)
    monkeypatch.setattr(parallel.os, "sched_getaffinity", lambda _pid: {0, 1, 2, 3})
    for load, expected in ((0.0, 4), (1.0, 4), (1.6, 3), (3.0, 2), (4.2, 1), (9.0, 1)):
        monkeypatch.setattr(parallel.os, "getloadavg", lambda load=load: (load, load, load))
        assert parallel.available_workers() == expected, load
    monkeypatch.setenv(parallel.WORKERS_ENV, "3")  # the setting wins
    assert parallel.available_workers() == 3


def test_workers_setting_is_validated(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(parallel.WORKERS_ENV, "1")
    assert parallel.available_workers() == 1
    monkeypatch.setenv(parallel.WORKERS_ENV, "two")
    with pytest.raises(InvalidValue, match="IPCONTROL_WORKERS must be a positive integer"):
        parallel.available_workers()
    with pytest.raises(InvalidValue, match="workers must be a positive integer"):
        step_many(pd_closed_loop(World.load("stand", "ideal")), [], 0.01, workers=0)


@needs_fork
def test_an_error_in_a_worker_reaches_the_caller(bongo: World) -> None:
    plant = PlantSystem(bongo)
    x0 = plant.reference_state()
    jobs = [(x0, np.zeros(plant.input_size)), (x0, np.zeros(plant.input_size + 1))]
    with pytest.raises(InvalidValue, match="expected an input of shape"):
        step_many(plant, jobs, 0.01, workers=2)


@needs_fork
def test_started_rollouts_fork_one_worker_fewer_and_ignore_the_callers_work_meanwhile(bongo: World) -> None:
    """The caller is one of the processes; what it does to the system between the start
    and ``finish`` (here: other steps of the same loop, other commands) does not reach
    the workers' results or its own share."""
    loop = pd_closed_loop(bongo)
    x0 = loop.reference_state()
    rng = np.random.default_rng(1)
    jobs = [(x0, 0.01 * rng.standard_normal(loop.input_size)) for _ in range(6)]
    serial = [loop.step(x, u, 0.02) for x, u in jobs]
    started = start_rollouts(loop, jobs, 0.02, workers=3)
    assert len(started) == 2
    loop.step(x0, np.full(loop.input_size, 0.05), 0.01)  # the caller's own work
    loop.policy.set_command(np.full(loop.input_size, 0.02))
    loop.policy.set_command(np.zeros(loop.input_size))
    par = started.finish()
    for a, b in zip(serial, par, strict=True):
        np.testing.assert_array_equal(a.qpos, b.qpos)
        np.testing.assert_array_equal(a.qvel, b.qvel)
        assert a.time == b.time
    with pytest.raises(RuntimeError, match="finished already"):
        started.finish()
    assert len(started) == 0


class _DiesInWorker:
    """A plant whose step exits the process in a forked worker and is slow in the caller
    (so the worker takes a job)."""

    def __init__(self, plant: PlantSystem) -> None:
        self.plant, self.parent = plant, os.getpid()

    def step(self, state: SystemState, u: np.ndarray, interval: float) -> SystemState:
        if os.getpid() != self.parent:
            os._exit(3)
        time.sleep(1.0)
        return self.plant.step(state, u, interval)


@needs_fork
def test_a_worker_that_dies_is_reported(bongo: World) -> None:
    plant = PlantSystem(bongo)
    x0 = plant.reference_state()
    jobs = [(x0, np.zeros(plant.input_size))] * 2
    with pytest.raises(RuntimeError, match=r"exited .* without its results"):
        step_many(_DiesInWorker(plant), jobs, 0.001, workers=2)  # type: ignore[arg-type]


@needs_fork
def test_closing_unfinished_rollouts_reaps_the_workers(bongo: World) -> None:
    plant = PlantSystem(bongo)
    x0 = plant.reference_state()
    started = start_rollouts(plant, [(x0, np.zeros(plant.input_size))] * 4, 0.01, workers=2)
    pids = [pid for pid, _ in started._children]
    assert len(pids) == 1
    started.close()
    assert len(started) == 0
    for pid in pids:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    started.close()  # idempotent
    with pytest.raises(RuntimeError, match="finished already"):
        started.finish()


class _ConstraintsFailAfterStart:
    """A closed loop whose constraints raise from their second evaluation on: after the
    reduction has started its rollouts."""

    def __init__(self, loop: ClosedLoop) -> None:
        self._loop, self._calls = loop, 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._loop, name)

    def constraints(self, state: SystemState, u: np.ndarray) -> object:
        self._calls += 1
        if self._calls > 1:
            raise InvalidValue("constraints failed on purpose")
        return self._loop.constraints(state, u)


@needs_fork
def test_an_error_between_the_start_and_the_finish_reaps_the_workers(
    bongo: World, monkeypatch: pytest.MonkeyPatch
) -> None:
    forked: list[int] = []
    real_fork = os.fork

    def fork() -> int:
        pid = real_fork()
        if pid:
            forked.append(pid)
        return pid

    monkeypatch.setattr(parallel.os, "fork", fork)
    loop = _ConstraintsFailAfterStart(pd_closed_loop(bongo))
    feats = resolve_features(bongo, ["fixed_body"])
    acts = resolve_actions(bongo, ["board_tilt"], "pose")
    with pytest.raises(InvalidValue, match="constraints failed on purpose"):
        reduce(loop, feats, acts, interval=0.02, workers=2)  # type: ignore[arg-type]
    assert len(forked) == 1
    with pytest.raises(ChildProcessError):
        os.waitpid(forked[0], os.WNOHANG)
