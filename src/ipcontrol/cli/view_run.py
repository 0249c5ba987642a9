"""``ipcontrol view RUN_DIR``: a recorded trial replayed in MuJoCo's viewer (play,
pause, scrub; :mod:`ipcontrol.reports.replay`)."""

from __future__ import annotations

import argparse
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ipcontrol.cli.args import EXIT_OK, UsageError, _one_line


def is_run_argument(text: str) -> bool:
    """Whether ``view``'s argument names a folder (a run folder, not a task name)."""
    from ipcontrol.world.worlds import TASKS

    return text not in TASKS and (Path(text).is_dir() or "/" in text or text.startswith("."))


class _PassiveViewer:
    """MuJoCo's passive viewer whose :meth:`close` also waits for the viewer's own
    thread to finish: left running, it races GLFW's exit handler and the process
    crashes at exit."""

    def __init__(self, handle: Any, threads: list[threading.Thread]) -> None:
        self._handle, self._threads = handle, threads

    def is_running(self) -> bool:
        return bool(self._handle.is_running())

    def lock(self) -> Any:
        return self._handle.lock()

    def sync(self) -> None:
        self._handle.sync()

    def set_texts(self, texts: Any) -> None:
        self._handle.set_texts(texts)

    def close(self) -> None:
        self._handle.close()
        for t in self._threads:
            t.join(timeout=10.0)


def _launch_passive(model: Any, data: Any, key_callback: Callable[[int], None]) -> Any:
    from ipcontrol.cli.env import check_display

    check_display()  # before MuJoCo's viewer can leave MUJOCO_LOG.TXT behind
    import mujoco.viewer

    before = set(threading.enumerate())
    handle = mujoco.viewer.launch_passive(model, data, key_callback=key_callback)
    return _PassiveViewer(handle, [t for t in threading.enumerate() if t not in before])


def view_run(
    args: argparse.Namespace,
    has_display: Callable[[], bool],
    open_viewer: Callable[[Any, Any, Callable[[int], None]], Any] | None = None,
) -> int:
    """Replay the trial folder ``args.task`` in a viewer window (see :data:`~ipcontrol.reports.replay.KEYS`)."""
    from ipcontrol.experiments.run_folder import read_run
    from ipcontrol.reports.figures import events_of
    from ipcontrol.reports.replay import KEYS, Replay, run_viewer
    from ipcontrol.reports.video import failure_of
    from ipcontrol.world.world import World

    run = read_run(args.task)
    cfg = run.config
    world = World.load(cfg.task, cfg.plant, cfg.physics, robot=cfg.robot)
    replay = Replay.from_trace(run.trace, world.nq, events_of(cfg), failure_of(run.summary))
    if not has_display():
        raise UsageError(
            "ipcontrol view: error: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); run it in a "
            "graphical session, or use 'ipcontrol render RUN_DIR' for a video"
        )
    print(
        f"replaying {run.path} ({len(replay)} rows, {replay.times[-1]:.3f} s); keys: "
        + "; ".join(f"{k} {what}" for k, what in KEYS)
    )
    try:
        run_viewer(replay, world.model, world.new_data(), open_viewer or _launch_passive)
    except UsageError:
        raise
    except Exception as err:  # GLFW / display failures surface as assorted exceptions
        raise UsageError(f"ipcontrol view: error: cannot open the viewer: {_one_line(err)}") from None
    return EXIT_OK
