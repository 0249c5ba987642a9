"""Independent rollouts of one System, in parallel worker processes.

Model building (:func:`ipcontrol.models.reduce.reduce`,
:func:`ipcontrol.models.linearize.linearize`) simulates many intervals from different
start states; each is an independent ``system.step``.  :func:`step_many` runs them on
the calling process and ``workers - 1`` *forks* of it -- so every worker holds an
exact copy of the system as it is (the world with any mass errors, the policies with
their gains, reference and scratch state), nothing is pickled but the end states,
and a worker starts in milliseconds (one ``os.fork``, no pool, no re-import of the
library).  Every process takes the next job not yet taken, so a process other load
slows takes fewer.  :func:`start_rollouts` forks the workers and returns at once: the
caller does other work of the build (``reduce`` its finite-difference constraints)
while they run, then steps its own share in :meth:`Rollouts.finish`.

Serial fallback (the same ``system.step`` calls, in order, in the caller's process):
where fork is unavailable (not POSIX), inside a daemonic process (which may not have
children), with one idle CPU (:func:`available_workers`: on a machine other jobs keep
busy, workers only add their start-up cost) or one rollout, with ``workers=1`` or
``IPCONTROL_WORKERS=1``; a worker that cannot be forked is left out (logged).  A
rollout that raises in a worker re-raises in the caller, as in serial (the
lowest-numbered job's exception when several raise).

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
import pickle
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.systems.base import FloatArray, System, SystemState

LOG = logging.getLogger("ipcontrol.systems.parallel")

WORKERS_ENV = "IPCONTROL_WORKERS"
"""Environment variable: the number of processes stepping rollouts, the caller included
(``1``: serial; unset: one per idle CPU, :func:`available_workers`)."""


def available_workers() -> int:
    """Processes to step rollouts on by default, the caller included:
    ``IPCONTROL_WORKERS``, else one per CPU this process may run on that is not already
    busy.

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


_Result = tuple[np.ndarray, np.ndarray, np.ndarray, float]


class Rollouts:
    """Rollouts under way (:func:`start_rollouts`); :meth:`finish` returns their end states.

    With ``n`` processes, ``n - 1`` forked workers start on the jobs at once; the caller
    joins them in :meth:`finish`, after whatever it does meanwhile.  Every process takes
    the next job not yet taken (a shared counter), so a process slowed by other load
    takes fewer.  With one process nothing runs before :meth:`finish`, which then steps
    the jobs in order in the caller (serial).
    """

    def __init__(self, system: System, jobs: Sequence[tuple[SystemState, FloatArray]], interval: float, n: int) -> None:
        self._system, self._jobs, self._interval = system, list(jobs), interval
        self._children: list[tuple[int, int]] = []  # (pid, read end of its result pipe)
        self._next: Any = None
        self._done = False
        if n <= 1:
            return
        self._next = multiprocessing.get_context("fork").Value("q", 0)
        for _ in range(n - 1):
            r, w = os.pipe()
            try:
                pid = os.fork()
            except OSError as exc:  # pragma: no cover - out of processes or memory
                os.close(r)
                os.close(w)
                LOG.warning("could not fork a rollout worker (%s); %d process(es) run the rollouts", exc, 1 + len(self))
                break
            if pid == 0:  # the worker: its share of the jobs, the results down the pipe, exit
                os.close(r)
                for _, other in self._children:
                    os.close(other)
                self._serve(w)
            os.close(w)
            self._children.append((pid, r))

    def __len__(self) -> int:
        """The forked workers."""
        return len(self._children)

    def _take(self) -> int:
        with self._next.get_lock():
            i = int(self._next.value)
            self._next.value = i + 1
        return i

    def _share(self) -> tuple[list[tuple[int, _Result]], tuple[int, BaseException] | None]:
        """Step the jobs this process takes until none is left or one raises."""
        out: list[tuple[int, _Result]] = []
        jobs, system, interval = self._jobs, self._system, self._interval
        while (i := self._take()) < len(jobs):
            x, u = jobs[i]
            try:
                s = system.step(x, u, interval)
            except Exception as exc:
                return out, (i, exc)
            out.append((i, (np.asarray(s.qpos), np.asarray(s.qvel), np.asarray(s.internal), float(s.time))))
        return out, None

    def _serve(self, w: int) -> NoReturn:  # pragma: no cover - runs in the forked worker
        try:
            done, err = self._share()
            try:
                payload = pickle.dumps((done, err))
            except Exception:  # an unpicklable exception: its text
                assert err is not None
                payload = pickle.dumps((done, (err[0], RuntimeError(f"{type(err[1]).__name__}: {err[1]}"))))
            with os.fdopen(w, "wb") as f:
                f.write(payload)
        finally:
            os._exit(0)

    def _stop(self) -> None:
        if self._next is not None:
            with self._next.get_lock():
                self._next.value = len(self._jobs)

    def finish(self) -> list[SystemState]:
        """The end states, in the order of the jobs (the caller steps its share first).

        Raises:
            the exception of the lowest-numbered job that raised, in whichever process
            it ran; RuntimeError when a worker exits without its results.
        """
        if self._done:
            raise RuntimeError("these rollouts are finished already")
        self._done = True
        system, interval = self._system, self._interval
        if not self._children:
            return [system.step(x, u, interval) for x, u in self._jobs]
        results: dict[int, _Result] = {}
        errors: list[tuple[int, BaseException]] = []
        try:
            done, err = self._share()
        except BaseException:  # interrupted: stop and reap the workers, then re-raise
            self._stop()
            self._join(results, errors)
            raise
        results.update(done)
        if err is not None:
            self._stop()
            errors.append(err)
        lost = self._join(results, errors)
        if errors:
            raise min(errors, key=lambda e: e[0])[1]
        if lost:
            raise RuntimeError(lost)
        return [SystemState(*results[i]) for i in range(len(self._jobs))]

    def close(self) -> None:
        """Stop and reap the workers of rollouts that will not be finished (an error
        in the caller between the start and :meth:`finish`); nothing once finished."""
        if not self._done:
            self._done = True
            self._stop()
            self._join({}, [])

    def _join(self, results: dict[int, _Result], errors: list[tuple[int, BaseException]]) -> str:
        """Read every worker's results and reap it; a message if one came back without them."""
        lost = ""
        for pid, r in self._children:
            with os.fdopen(r, "rb") as f:
                payload = f.read()
            _, status = os.waitpid(pid, 0)
            if not payload:
                lost = f"rollout worker {pid} exited (status {status}) without its results"
                continue
            done, err = pickle.loads(payload)
            results.update(done)
            if err is not None:
                errors.append(err)
        self._children = []
        return lost


def start_rollouts(
    system: System,
    jobs: Sequence[tuple[SystemState, FloatArray]],
    interval: float,
    workers: int | None = None,
) -> Rollouts:
    """Start ``[system.step(x, u, interval) for x, u in jobs]`` on forked workers and
    return at once; :meth:`Rollouts.finish` has the caller step its share and returns
    the end states.  The workers are forks of the system as it is now: what the caller
    does to it before :meth:`~Rollouts.finish` does not reach them (nor, since every
    rollout depends only on its start state and input, their results).

    Args:
        system: any System whose ``step`` depends only on its arguments.
        jobs: (start state, input) pairs.
        interval: the interval of every rollout [s].
        workers: processes stepping the jobs, the caller included (default
            :func:`available_workers`: one per idle CPU; 1: serial, all in
            :meth:`~Rollouts.finish`).
    """
    n = available_workers() if workers is None else int(workers)
    if n < 1:
        raise InvalidValue(f"workers must be a positive integer (1: serial), got {workers!r}")
    n = min(n, len(jobs))
    return Rollouts(system, jobs, interval, n if n > 1 and can_fork() else 1)


def step_many(
    system: System,
    jobs: Sequence[tuple[SystemState, FloatArray]],
    interval: float,
    workers: int | None = None,
) -> list[SystemState]:
    """``[system.step(x, u, interval) for x, u in jobs]``, in parallel where possible
    (:func:`start_rollouts`, then :meth:`Rollouts.finish`).

    Args:
        system: any System whose ``step`` depends only on its arguments.
        jobs: (start state, input) pairs.
        interval: the interval of every rollout [s].
        workers: processes stepping the jobs, the caller included (default
            :func:`available_workers`: one per idle CPU; 1: serial).

    Returns:
        The end states, in the order of ``jobs``.
    """
    return start_rollouts(system, jobs, interval, workers).finish()
