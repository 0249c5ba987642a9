"""Where a sweep's runs execute: a local pool of worker processes, or Ray.

Both backends map a picklable function over items and yield one :class:`Outcome` per
item as it finishes, in completion order:

- ``local`` (:func:`local_map`): ``workers`` processes (``spawn``ed, so each starts
  clean), each fed one item at a time over its own pipe.  A worker that dies (killed,
  out of memory, a crash in native code) loses only the item it was running: that item
  is reported ``lost``, a fresh worker takes its place and the others carry on.  A
  worker whose parent dies sees its pipe close and exits after its current item.
- ``ray`` (:func:`ray_map`): one Ray task per item (``num_cpus=1``, no retries, so a
  killed Ray worker also loses only its item), on the cluster at ``address``
  (``ray.init(address=...)``) or, without one, on a local Ray started with
  ``workers`` CPUs and shut down afterwards.

:func:`map_items` picks the backend, draws a progress bar with an ETA (tqdm, on
stderr) and is what the ``reproduce`` experiments use to run many trials.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from ipcontrol.errors import InvalidChoice, InvalidValue, IPControlError

__all__ = [
    "BACKENDS",
    "ExecutionSettings",
    "LostItems",
    "Outcome",
    "execution",
    "execution_settings",
    "local_map",
    "map_items",
    "ray_map",
]

BACKENDS: tuple[str, ...] = ("local", "ray")
"""The execution backends."""


@dataclass(frozen=True)
class Outcome:
    """One item's end.

    Attributes:
        index: the item's position in the input.
        status: ``"done"`` (``value`` is the function's result), ``"error"`` (it
            raised; ``value`` is the exception) or ``"lost"`` (its worker died;
            ``value`` is None).
        value: the function's result.
        detail: for a lost item, why (``worker 1234 died: signal 9``).
        worker: the id of the process (or Ray worker) that ran it.
    """

    index: int
    status: str
    value: Any = None
    detail: str = ""
    worker: str = ""


@dataclass(frozen=True)
class ExecutionSettings:
    """How many workers, where, and whether to draw a progress bar.

    Attributes:
        workers: parallel workers (local processes, or Ray CPUs of a local Ray).
        backend: ``local`` or ``ray`` (:data:`BACKENDS`).
        address: the Ray cluster's address (``ray.init(address=...)``); None starts a
            local Ray.
        progress: draw a progress bar on stderr (None: when stderr is a terminal).
    """

    workers: int = 1
    backend: str = "local"
    address: str | None = None
    progress: bool | None = None

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or not 1 <= self.workers <= 1024:
            raise InvalidValue(f"workers must be an integer in [1, 1024], got {self.workers!r}")
        if self.backend not in BACKENDS:
            raise InvalidChoice("backend", self.backend, BACKENDS)
        if self.address is not None and self.backend != "ray":
            raise InvalidValue("an address applies to the ray backend only (--backend ray)")
        if self.address is not None and not self.address.strip():
            raise InvalidValue("the Ray address is empty; give host:port, 'auto', or leave it out")


_SETTINGS: ContextVar[ExecutionSettings | None] = ContextVar("ipcontrol_execution", default=None)


def execution_settings(default_workers: int = 1) -> ExecutionSettings:
    """The settings :func:`map_items` uses when none are given: those of the enclosing
    :func:`execution` block, else ``default_workers`` local workers."""
    return _SETTINGS.get() or ExecutionSettings(workers=default_workers)


@contextlib.contextmanager
def execution(settings: ExecutionSettings) -> Iterator[ExecutionSettings]:
    """Within the block, :func:`map_items` defaults to ``settings`` (``ipcontrol
    reproduce --workers N`` sets them around an experiment)."""
    token = _SETTINGS.set(settings)
    try:
        yield settings
    finally:
        _SETTINGS.reset(token)


class LostItems(IPControlError, RuntimeError):
    """Some items' workers died, so :func:`map_items` has no result for them."""


# ---------------------------------------------------------------------- local processes
def _exit_on_term(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def _worker_main(conn: Connection, fn: Callable[[Any], Any]) -> None:
    """A worker: run ``fn`` on each item received until ``None`` or the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, _exit_on_term)  # the parent stopping the pool: clean up on the way out
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        index, item = job
        try:
            message = (index, True, fn(item))
        except Exception as exc:  # handed to the parent, which raises it
            message = (index, False, exc)
        try:
            conn.send(message)
        except (BrokenPipeError, OSError):
            return
        except Exception as exc:  # a result or an exception that does not pickle
            conn.send((index, False, RuntimeError(f"cannot send the result back: {exc}")))


def _death(process: Any) -> str:
    code = process.exitcode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"worker {process.pid} died: {name}"
    return f"worker {process.pid} exited with status {code}"


def local_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    workers: int = 1,
    on_start: Callable[[int, str], None] | None = None,
) -> Iterator[Outcome]:
    """Run ``fn(item)`` for every item in ``workers`` processes; yield outcomes as they
    end (see the module docstring).  ``on_start(index, worker)`` is called when an item
    is handed to a worker."""
    ctx = mp.get_context("spawn")
    pending = list(range(len(items)))[::-1]
    running: dict[Connection, tuple[Any, int | None]] = {}  # conn -> (process, index)

    def spawn() -> None:
        parent, child = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_worker_main, args=(child, fn), daemon=True)
        process.start()
        child.close()
        running[parent] = (process, None)

    def feed(conn: Connection) -> None:
        process, _ = running[conn]
        if pending:
            index = pending.pop()
            conn.send((index, items[index]))
            running[conn] = (process, index)
            if on_start is not None:
                on_start(index, str(process.pid))
        else:
            with contextlib.suppress(OSError):
                conn.send(None)
            conn.close()
            process.join()
            del running[conn]

    try:
        for _ in range(min(workers, len(items))):
            spawn()
        for first in list(running):
            feed(first)
        while running:
            sentinels = {running[c][0].sentinel: c for c in running}
            ready = wait([*running, *sentinels])
            for r in ready:
                conn: Any = sentinels[r] if isinstance(r, int) else r
                if conn not in running:
                    continue
                process, index = running[conn]
                message, closed = None, False
                try:
                    if conn.poll():
                        message = conn.recv()
                except (EOFError, OSError):
                    closed = True
                if message is not None:
                    done_index, ok, value = message
                    yield Outcome(done_index, "done" if ok else "error", value, worker=str(process.pid))
                    feed(conn)
                    continue
                if not closed and process.is_alive():
                    continue  # woken without a message; wait again
                process.join(timeout=10)
                if process.is_alive():  # closed its pipe but lingers: finish it off
                    process.kill()
                    process.join()
                conn.close()
                del running[conn]
                if index is not None:
                    yield Outcome(index, "lost", detail=_death(process), worker=str(process.pid))
                if pending:
                    spawn()
                    feed(list(running)[-1])
    finally:
        for conn, (process, _) in list(running.items()):
            with contextlib.suppress(OSError):
                conn.close()
            if process.is_alive():
                process.terminate()
        for process, _ in list(running.values()):
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join()


# ---------------------------------------------------------------------- ray
def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InvalidValue("the ray backend needs Ray: pip install 'ipcontrol[ray]' (or 'ray>=2.40')") from None
    return ray


def _ray_call(fn: Callable[[Any], Any], item: Any) -> tuple[Any, str]:
    return fn(item), f"{os.uname().nodename}:{os.getpid()}"


RAY_CONNECT_TIMEOUT_S = 10.0
"""How long :func:`ray_session` waits for a ``host:port`` address to accept a
connection before giving up (Ray itself would retry for minutes)."""


def _check_reachable(address: str) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) address nothing listens on."""
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return  # "auto", "local" and the like: Ray resolves them
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise InvalidValue(
            f"cannot reach the Ray cluster at {address!r} within {RAY_CONNECT_TIMEOUT_S:g} s: "
            f"{err.strerror or err}; start it with 'ray start --head' or leave --address out for a local Ray"
        ) from None


@contextlib.contextmanager
def ray_session(workers: int, address: str | None) -> Iterator[Any]:
    """Ray, initialised for the block: connected to ``address``, or a local Ray of
    ``workers`` CPUs (shut down afterwards).  An already initialised Ray is used as is."""
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
    if address is not None:
        _check_reachable(address)
    try:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, runtime_env=env)
        else:
            ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as err:
        where = f"at {address!r}" if address else "locally"
        raise InvalidValue(f"cannot start Ray {where}: {' '.join(str(err).split())}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    workers: int = 1,
    address: str | None = None,
    on_start: Callable[[int, str], None] | None = None,
) -> Iterator[Outcome]:
    """Run ``fn(item)`` for every item as Ray tasks; yield outcomes as they end."""
    with ray_session(workers, address) as ray:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        fn_ref = ray.put(fn)
        refs = {}
        for i, item in enumerate(items):
            refs[remote.remote(fn_ref, item)] = i
            if on_start is not None:
                on_start(i, "ray")
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                index = refs[ref]
                try:
                    value, worker = ray.get(ref)
                except ray.exceptions.RayTaskError as err:  # the function raised
                    cause = err.as_instanceof_cause()
                    yield Outcome(index, "error", getattr(cause, "cause", None) or cause, worker="ray")
                    continue
                except ray.exceptions.RayError as err:
                    yield Outcome(index, "lost", detail=" ".join(str(err).split())[:300], worker="ray")
                    continue
                yield Outcome(index, "done", value, worker=worker)


# ---------------------------------------------------------------------- both
def progress_bar(total: int, initial: int = 0, desc: str = "runs", enabled: bool | None = None) -> Any:
    """A tqdm bar on stderr with the ETA (disabled when ``enabled`` is false, or when
    it is None and stderr is not a terminal)."""
    import shutil

    from tqdm import tqdm

    disable = (not sys.stderr.isatty()) if enabled is None else not enabled
    size = shutil.get_terminal_size()  # 80 x 24 where the terminal reports no size (tqdm would hide the bar)
    return tqdm(
        total=total, initial=initial, desc=desc, unit="run", disable=disable, ncols=size.columns, nrows=size.lines
    )


def outcomes(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    settings: ExecutionSettings,
    on_start: Callable[[int, str], None] | None = None,
) -> Iterator[Outcome]:
    """The outcomes of ``fn`` over ``items`` on ``settings``' backend (no progress bar)."""
    if settings.backend == "ray":
        return ray_map(fn, items, settings.workers, settings.address, on_start)
    return local_map(fn, items, settings.workers, on_start)


def map_items(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    settings: ExecutionSettings | None = None,
    desc: str = "trials",
    default_workers: int = 1,
) -> list[Any]:
    """``[fn(item) for item in items]`` on the backend of ``settings`` (default: the
    enclosing :func:`execution` block's, else ``default_workers`` local workers), in the
    input's order, with a progress bar (when stderr is a terminal, unless the settings
    say otherwise).

    With one local worker the items run in this process, one after the other.

    Raises:
        LostItems: a worker died; the message names the items lost.
        Exception: what ``fn`` raised (the first one).
    """
    s = settings if settings is not None else execution_settings(default_workers)
    results: list[Any] = [None] * len(items)
    with progress_bar(len(items), desc=desc, enabled=s.progress) as bar:
        if s.backend == "local" and s.workers == 1:
            for i, item in enumerate(items):
                results[i] = fn(item)
                bar.update(1)
            return results
        lost: list[str] = []
        start = time.perf_counter()
        for out in outcomes(fn, items, s):
            if out.status == "done":
                results[out.index] = out.value
            elif out.status == "error":
                raise out.value
            else:
                lost.append(f"item {out.index} ({out.detail})")
            bar.update(1)
        if lost:
            raise LostItems(
                f"{len(lost)} of {len(items)} items lost after {time.perf_counter() - start:.0f} s: {'; '.join(lost)}"
            )
    return results
