"""Replaying a recorded trial: the trace's ``qpos.*`` rows shown in a MuJoCo world.

:class:`Replay` is the player without a window: the recorded times and joint
positions, a cursor, play / pause, a speed, and scrubbing (a frame, a second, to a
time).  :func:`run_viewer` drives a viewer window from it (``ipcontrol view RUN_DIR``
hands it ``mujoco.viewer.launch_passive``); its keys are :data:`KEYS`.  The state
sequence it shows can be checked headlessly with a stand-in viewer (the tests do).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.reports.figures import Event
from ipcontrol.reports.video import overlay_lines, qpos_matrix
from ipcontrol.sim.trace import Trace

SPEEDS: tuple[float, ...] = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
"""Playback speeds (multiples of real time) the speed keys step through."""

# GLFW key codes (what the viewer's key callback receives)
KEY_SPACE, KEY_RIGHT, KEY_LEFT, KEY_PAGE_UP, KEY_PAGE_DOWN, KEY_HOME, KEY_END = 32, 262, 263, 266, 267, 268, 269
KEY_COMMA, KEY_PERIOD = 44, 46

KEYS: tuple[tuple[str, str], ...] = (
    ("Space", "play / pause"),
    ("Right / Left", "one recorded row forward / back (pauses)"),
    ("Page Down / Page Up", "one second forward / back"),
    ("Home / End", "first / last row"),
    (". / ,", "faster / slower"),
)
"""The replay's keys and what they do (also shown in the viewer)."""


@dataclass
class Replay:
    """A player over recorded rows: ``times`` (increasing, [s]) and ``qpos`` (T×nq).

    The cursor is a row index; :meth:`advance` moves it by wall-clock time × speed
    while playing, and stops (pausing) at the last row.
    """

    times: np.ndarray
    qpos: np.ndarray
    events: tuple[Event, ...] = ()
    failure: tuple[float, str] | None = None
    index: int = 0
    playing: bool = False
    speed: float = 1.0
    _clock: float = field(default=0.0, repr=False)  # trial time of the cursor while playing

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, float)
        self.qpos = np.asarray(self.qpos, float)
        if self.times.ndim != 1 or len(self.times) == 0:
            raise InvalidValue("cannot replay: the trace has no rows")
        if self.qpos.ndim != 2 or self.qpos.shape[0] != len(self.times):
            raise InvalidValue(f"cannot replay: {self.qpos.shape[0]} qpos rows for {len(self.times)} times")
        self.index = int(np.clip(self.index, 0, len(self.times) - 1))
        self._clock = float(self.times[self.index])

    @classmethod
    def from_trace(
        cls, trace: Trace, nq: int, events: tuple[Event, ...] = (), failure: tuple[float, str] | None = None
    ) -> Replay:
        """The replay of a trace's ``time`` and ``qpos.0 .. qpos.<nq-1>`` columns.

        Raises:
            InvalidValue: the trace lacks them or has no rows.
        """
        if "time" not in trace:
            raise InvalidValue("cannot replay: the trace has no time column")
        return cls(np.asarray(trace["time"], float), qpos_matrix(trace, nq), events, failure)

    # ------------------------------------------------------------------ state
    def __len__(self) -> int:
        return len(self.times)

    @property
    def time(self) -> float:
        """Trial time of the row shown [s]."""
        return float(self.times[self.index])

    @property
    def state(self) -> np.ndarray:
        """The joint positions of the row shown."""
        return self.qpos[self.index]

    @property
    def at_end(self) -> bool:
        return self.index == len(self.times) - 1

    # ------------------------------------------------------------------ controls
    def play(self) -> None:
        """Play from the cursor (from the first row when at the last)."""
        if self.at_end:
            self.index = 0
        self._clock = self.time
        self.playing = True

    def pause(self) -> None:
        self.playing = False

    def toggle(self) -> None:
        """Play / pause."""
        self.pause() if self.playing else self.play()

    def seek(self, t: float) -> None:
        """Show the last row recorded at or before ``t`` (clamped to the recording)."""
        i = int(np.searchsorted(self.times, float(t) + 1e-12, side="right")) - 1
        self.index = int(np.clip(i, 0, len(self.times) - 1))
        self._clock = float(np.clip(t, self.times[0], self.times[-1]))

    def step(self, rows: int) -> None:
        """Move ``rows`` recorded rows (negative: back) and pause."""
        self.pause()
        self.index = int(np.clip(self.index + rows, 0, len(self.times) - 1))
        self._clock = self.time

    def skip(self, seconds: float) -> None:
        """Move by ``seconds`` of trial time (negative: back), playing or not."""
        self.seek(self._clock + seconds)

    def faster(self, up: bool = True) -> None:
        """The next speed of :data:`SPEEDS` up (or down)."""
        i = int(np.argmin([abs(s - self.speed) for s in SPEEDS]))
        self.speed = SPEEDS[min(i + 1, len(SPEEDS) - 1) if up else max(i - 1, 0)]

    def advance(self, wall_dt: float) -> int:
        """Let ``wall_dt`` seconds of wall-clock time pass; returns the row shown."""
        if self.playing and wall_dt > 0:
            self._clock += wall_dt * self.speed
            if self._clock >= self.times[-1]:
                self.index = len(self.times) - 1
                self._clock = float(self.times[-1])
                self.playing = False
            else:
                self.seek(self._clock)
        return self.index

    def key(self, keycode: int) -> None:
        """Apply one key of :data:`KEYS` (others are ignored)."""
        actions: dict[int, Callable[[], None]] = {
            KEY_SPACE: self.toggle,
            KEY_RIGHT: lambda: self.step(1),
            KEY_LEFT: lambda: self.step(-1),
            KEY_PAGE_DOWN: lambda: self.skip(1.0),
            KEY_PAGE_UP: lambda: self.skip(-1.0),
            KEY_HOME: lambda: self.seek(self.times[0]),
            KEY_END: lambda: self.seek(self.times[-1]),
            KEY_PERIOD: lambda: self.faster(True),
            KEY_COMMA: lambda: self.faster(False),
        }
        action = actions.get(keycode)
        if action is not None:
            action()

    def status(self) -> str:
        """One line: time, row, playing or paused, speed, and the events acting."""
        mode = "playing" if self.playing else "paused"
        extra = [text for text, kind in overlay_lines(self.time, self.events, self.failure) if kind != "time"]
        head = f"t = {self.time:.3f} s of {self.times[-1]:.3f} s (row {self.index + 1}/{len(self)}), {mode}, ×{self.speed:g}"
        return "; ".join([head, *extra])


class ViewerHandle(Protocol):
    """What :func:`run_viewer` needs of a viewer (``mujoco.viewer.Handle`` has it)."""

    def is_running(self) -> bool: ...

    def sync(self) -> None: ...

    def lock(self) -> Any: ...


def show(replay: Replay, model: Any, data: Any) -> None:
    """Put the replay's current row into ``data`` (positions, zero velocities) and
    recompute the derived quantities (``mj_forward``)."""
    import mujoco

    q = replay.state
    if np.all(np.isfinite(q)):  # a diverged row cannot be drawn: keep the last good one
        data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)


def run_viewer(
    replay: Replay,
    model: Any,
    data: Any,
    open_viewer: Callable[[Any, Any, Callable[[int], None]], Any],
    *,
    frame_s: float = 1.0 / 60.0,
    clock: Callable[[], float] = _time.monotonic,
    sleep: Callable[[float], None] = _time.sleep,
    on_frame: Callable[[Replay], None] | None = None,
    max_frames: int | None = None,
) -> int:
    """Show ``replay`` in a viewer until its window closes; returns the frames shown.

    ``open_viewer(model, data, key_callback)`` opens the window (for MuJoCo's:
    ``mujoco.viewer.launch_passive(model, data, key_callback=...)``) and returns a
    :class:`ViewerHandle`, used as a context manager when it is one.  Keys arrive on the
    viewer's thread and are queued, then applied under the viewer's lock each frame.
    ``on_frame`` sees the replay after each frame; ``max_frames`` stops the loop (tests).
    """
    pending: list[int] = []
    viewer = open_viewer(model, data, pending.append)
    frames = 0
    last = clock()
    try:
        while viewer.is_running() and (max_frames is None or frames < max_frames):
            now = clock()
            with viewer.lock():
                while pending:
                    replay.key(pending.pop(0))
                replay.advance(now - last)
                show(replay, model, data)
                _set_texts(viewer, replay)
            viewer.sync()
            last = now
            frames += 1
            if on_frame is not None:
                on_frame(replay)
            sleep(max(0.0, frame_s - (clock() - now)))
    finally:
        close = getattr(viewer, "close", None)
        if callable(close):
            close()
    return frames


def _set_texts(viewer: Any, replay: Replay) -> None:
    set_texts = getattr(viewer, "set_texts", None)
    if not callable(set_texts):
        return
    import mujoco

    status = replay.status().split("; ")
    keys = "\n".join(f"{k}: {what}" for k, what in KEYS)
    set_texts(
        [
            (mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT, "\n".join(status), None),
            (mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, keys, None),
        ]
    )


def state_sequence(replay: Replay, keys: Sequence[int | None], wall_dt: float) -> list[tuple[int, bool]]:
    """``(row, playing)`` after each of ``keys`` (None: no key) and ``wall_dt`` of
    wall-clock time: the replay's behaviour without a window."""
    out = []
    for k in keys:
        if k is not None:
            replay.key(k)
        replay.advance(wall_dt)
        out.append((replay.index, replay.playing))
    return out
