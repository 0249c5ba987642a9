"""Independent rollouts of one System, in parallel worker processes.

Model building (:func:`ipcontrol.models.reduce.reduce`,
:func:`ipcontrol.models.linearize.linearize`) simulates many intervals from different
start states; each is an independent ``system.step``.  :func:`step_many` runs them on
worker processes, each a *fork* of the calling process -- so every worker holds an
exact copy of the system as it is (the world with any mass errors, the policies with
their gains, reference and scratch state), nothing is pickled but states and inputs,
and a worker starts in milliseconds instead of re-importing the library.

Serial fallback (the same ``system.step`` calls in the caller's process): where fork
is unavailable (not POSIX), inside a daemonic worker (which may not have children),
with one idle CPU (:func:`available_workers`: on a machine other jobs keep busy,
workers only add their start-up cost) or one rollout, with ``workers=1`` or
``IPCONTROL_WORKERS=1``, or when the pool fails to start (logged).  A rollout that raises in a worker re-raises in the
caller, as in serial.

Every rollout must depend only on its start state and input: ``System.step`` loads
the state (and any policy internal state) afresh, so a worker's result is the serial
one.  ``tests/test_systems_parallel.py`` checks parallel against serial rollouts bit
for bit, and the reduced model built in parallel against the serial one.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
from collections.abc import Sequence

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.systems.base import FloatArray, System, SystemState

LOG = logging.getLogger("ipcontrol.systems.parallel")

WORKERS_ENV = "IPCONTROL_WORKERS"
"""Environment variable: the number of rollout workers (``1``: serial; unset: one per
idle CPU, :func:`available_workers`)."""

_SYSTEM: System | None = None
"""The system a forked worker steps (set in the parent just before the fork)."""


def available_workers() -> int:
    """Rollout workers to use by default: ``IPCONTROL_WORKERS``, else one per CPU this
    process may run on that is not already busy.

    "Busy" comes from the 1-minute load average, which counts this process itself:
    ``max(1, min(cpus, floor(cpus - load + 1.5)))``.  On an idle 2-core machine
    (load ≈ 1, this process) that is 2; with one other busy process (load ≈ 2) it is
    1 -- measured on the shared development machine, two workers sharing one free
    core were ≈ 15 % slower than one.

    Raises:
        InvalidValue: ``IPCONTROL_WORKERS`` is not a positive integer.
    """
    env = os.environ.get(WORKERS_ENV)
    if env is not None and env.strip():
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise InvalidValue(f"{WORKERS_ENV} must be a positive integer (1: serial), got {env!r}")
        return n
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover - no load average on this platform
        return cpus
    return max(1, min(cpus, math.floor(cpus - load + 1.5)))


def can_fork() -> bool:
    """Whether this process can fork rollout workers."""
    return (
        os.name == "posix"
        and "fork" in multiprocessing.get_all_start_methods()
        and not multiprocessing.current_process().daemon
    )


def _step_job(job: tuple[int, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, float]) -> tuple[int, tuple]:
    i, qpos, qvel, internal, time, u, interval = job
    assert _SYSTEM is not None, "rollout worker started without a system"
    s = _SYSTEM.step(SystemState(qpos, qvel, internal, time), u, interval)
    return i, (np.array(s.qpos), np.array(s.qvel), np.array(s.internal), float(s.time))


def step_many(
    system: System,
    jobs: Sequence[tuple[SystemState, FloatArray]],
    interval: float,
    workers: int | None = None,
) -> list[SystemState]:
    """``[system.step(x, u, interval) for x, u in jobs]``, in parallel where possible.

    Args:
        system: any System whose ``step`` depends only on its arguments.
        jobs: (start state, input) pairs.
        interval: the interval of every rollout [s].
        workers: worker processes (default :func:`available_workers`: one per idle
            CPU; 1: serial).

    Returns:
        The end states, in the order of ``jobs``.
    """
    n = available_workers() if workers is None else int(workers)
    if n < 1:
        raise InvalidValue(f"workers must be a positive integer (1: serial), got {workers!r}")
    n = min(n, len(jobs))
    if n <= 1 or not can_fork():
        return [system.step(x, u, interval) for x, u in jobs]
    global _SYSTEM
    payload = [
        (i, np.asarray(x.qpos), np.asarray(x.qvel), np.asarray(x.internal), float(x.time), np.asarray(u), interval)
        for i, (x, u) in enumerate(jobs)
    ]
    _SYSTEM = system
    try:
        ctx = multiprocessing.get_context("fork")
        try:
            pool = ctx.Pool(processes=n)
        except OSError as exc:  # pragma: no cover - out of processes or memory
            LOG.warning("could not start %d rollout workers (%s); running the rollouts serially", n, exc)
            return [system.step(x, u, interval) for x, u in jobs]
        with pool:
            done = pool.map(_step_job, payload, chunksize=1)
    finally:
        _SYSTEM = None
    out: list[SystemState | None] = [None] * len(jobs)
    for i, (q, v, internal, t) in done:
        out[i] = SystemState(q, v, internal, t)
    return [s for s in out if s is not None]
