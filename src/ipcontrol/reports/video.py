"""Offscreen video of a trial: the trace's ``qpos.*`` columns replayed through a
:class:`~ipcontrol.world.World` built from the trial's task, plant and physics, drawn by
``mujoco.Renderer`` from the ``front`` camera and encoded to H.264 MP4 by the ffmpeg
that ships with imageio-ffmpeg.

MuJoCo chooses its OpenGL backend once, when ``mujoco`` is first imported, from
``MUJOCO_GL``; :func:`ipcontrol.reports.gl.configure_gl_backend` (called by the command
line before it imports MuJoCo) sets it when unset: ``egl`` where libEGL is found, else
``osmesa`` where libOSMesa is found.  :func:`check_rendering` tries to create a
renderer and raises :class:`RenderingError` (one line) when none can be made.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ipcontrol._files import atomic_path
from ipcontrol.errors import InvalidValue, IPControlError
from ipcontrol.reports.figures import Event, events_of
from ipcontrol.sim.trace import Trace

if TYPE_CHECKING:
    from ipcontrol.sim.result import TrialResult
    from ipcontrol.world.world import World

FPS = 30
"""Frames per second of the video."""
WIDTH, HEIGHT = 640, 360
"""Frame size [pixels] (within the worlds' 1280×720 offscreen buffer)."""
CAMERA = "front"
"""The worlds' camera used for the video."""


class RenderingError(IPControlError, RuntimeError):
    """No offscreen OpenGL context can be created (no GPU/EGL/OSMesa, bad ``MUJOCO_GL``)."""


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def check_rendering(world: World, width: int = WIDTH, height: int = HEIGHT) -> None:
    """Create (and close) a renderer for ``world``.

    Raises:
        RenderingError: no offscreen OpenGL context could be created.
    """
    renderer = _make_renderer(world, width, height)
    renderer.close()


def _make_renderer(world: World, width: int, height: int) -> Any:
    import mujoco

    backend = os.environ.get("MUJOCO_GL", "") or "default"
    try:
        with warnings.catch_warnings():  # GLFW reports its failures as warnings too
            warnings.simplefilter("ignore")
            return mujoco.Renderer(world.model, height=height, width=width)
    except Exception as err:  # the GL stack fails in many ways: ImportError, FatalError, AttributeError...
        raise RenderingError(
            f"cannot render video: no offscreen OpenGL context (MUJOCO_GL={backend}: {_one_line(err)}); "
            "set MUJOCO_GL=egl or MUJOCO_GL=osmesa where available, or drop --video"
        ) from None


def frame_indices(times: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Row of the trace shown in each video frame: frames every ``1/fps`` s from the first
    row, each showing the last row recorded at or before its time."""
    times = np.asarray(times, dtype=float)
    if len(times) == 0:
        return np.zeros(0, dtype=int)
    t0, t1 = float(times[0]), float(times[-1])
    n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    wanted = t0 + np.arange(n) / fps
    idx = np.searchsorted(times, wanted + 1e-9, side="right") - 1
    return np.clip(idx, 0, len(times) - 1)


def qpos_matrix(trace: Trace, nq: int) -> np.ndarray:
    """The ``qpos.0 .. qpos.<nq-1>`` columns as a (T, nq) array.

    Raises:
        InvalidValue: the trace lacks some of them (it cannot be replayed).
    """
    names = [f"qpos.{i}" for i in range(nq)]
    missing = [n for n in names if n not in trace]
    if missing:
        raise InvalidValue(
            f"cannot render video: the trace lacks {len(missing)} of the {nq} qpos.* columns "
            f"needed to replay it (first missing: {missing[0]})"
        )
    return np.column_stack([trace[n] for n in names])


def overlay_lines(
    t: float, events: Sequence[Event] = (), failure: tuple[float, str] | None = None
) -> list[tuple[str, str]]:
    """The overlay of the frame at trial time ``t``: ``(text, kind)`` lines, kind
    ``time``, ``push``, ``hold`` or ``failure``.

    The events listed are those acting at ``t`` (``start_s <= t < end_s``); the failure
    ``(time, reason)`` is shown from its time on.
    """
    lines = [(f"t = {t:6.3f} s", "time")]
    lines += [(e.label, e.kind) for e in events if e.start_s <= t < e.end_s]
    if failure is not None and t >= failure[0]:
        lines.append((f"failed: {failure[1]} at {failure[0]:.3f} s", "failure"))
    return lines


_OVERLAY_COLOURS = {
    "time": (255, 255, 255),
    "push": (255, 170, 60),
    "hold": (110, 220, 110),
    "failure": (255, 80, 80),
}


def draw_overlay(frame: np.ndarray, lines: Sequence[tuple[str, str]]) -> np.ndarray:
    """``frame`` (H×W×3 uint8) with ``lines`` written in its top-left corner on a dark band."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(image, "RGBA")
    font = ImageFont.load_default(size=max(12, frame.shape[0] // 24))
    x, y = 8.0, 6.0
    for text, kind in lines:
        left, top, right, bottom = draw.textbbox((x, y), text, font=font)
        draw.rectangle((left - 4, top - 2, right + 4, bottom + 2), fill=(0, 0, 0, 150))
        draw.text((x, y), text, font=font, fill=_OVERLAY_COLOURS.get(kind, (255, 255, 255)))
        y = bottom + 6
    return np.asarray(image)


def final_frames(rows: np.ndarray, n_rows: int, fps: int, failed: bool) -> np.ndarray:
    """Rows shown after the regular frames: the last row when no frame fell on it (a
    trial that stops at its failure between two frames), and for a failed trial that
    last row held for one second, so the failure stays on screen."""
    last = n_rows - 1
    extra = [last] if len(rows) and rows[-1] != last else []
    if failed:
        extra += [last] * fps
    return np.asarray(extra, dtype=int)


def render_video(
    trace: Trace,
    world: World,
    path: str | os.PathLike[str],
    *,
    fps: int = FPS,
    width: int = WIDTH,
    height: int = HEIGHT,
    camera: str = CAMERA,
    progress: bool = False,
    events: Sequence[Event] = (),
    failure: tuple[float, str] | None = None,
    overlay: bool = True,
) -> Path:
    """Replay ``trace`` through ``world`` and write an MP4 (atomically), each frame with
    the time, the ``events`` acting and the ``failure`` (``(time, reason)``) overlaid
    (:func:`overlay_lines`; ``overlay=False`` for none).  The video ends on the trace's
    last row, held for a second after a failure (:func:`final_frames`).

    Raises:
        InvalidValue: the trace cannot be replayed in this world.
        RenderingError: no offscreen OpenGL context.
    """
    import imageio.v2 as iio
    import mujoco
    from tqdm import tqdm

    qpos = qpos_matrix(trace, world.nq)
    times = np.asarray(trace["time"], float) if "time" in trace else np.arange(len(qpos)) / fps
    rows = frame_indices(trace["time"], fps) if "time" in trace else np.arange(len(qpos))
    if len(rows) == 0:
        raise InvalidValue("cannot render video: the trace is empty")
    rows = np.concatenate([rows, final_frames(rows, len(qpos), fps, failure is not None)])
    data = mujoco.MjData(world.model)
    renderer = _make_renderer(world, width, height)
    dest = Path(path)
    try:
        with atomic_path(dest) as tmp:
            writer = iio.get_writer(
                str(tmp),
                format="FFMPEG",
                mode="I",
                fps=fps,
                codec="libx264",
                pixelformat="yuv420p",
                macro_block_size=2,
                ffmpeg_log_level="error",
            )
            try:
                for row in tqdm(
                    rows, desc="video", unit="frame", disable=not progress, file=sys.stderr, leave=False, delay=2.0
                ):
                    q = qpos[row]
                    if not np.all(np.isfinite(q)):
                        break  # a diverged state cannot be drawn; the video ends there
                    data.qpos[:] = q
                    mujoco.mj_forward(world.model, data)
                    renderer.update_scene(data, camera=camera)
                    frame = renderer.render()
                    if overlay:
                        frame = draw_overlay(frame, overlay_lines(float(times[row]), events, failure))
                    writer.append_data(frame)
            finally:
                writer.close()
    finally:
        renderer.close()
    return dest


def failure_of(summary: Mapping[str, Any]) -> tuple[float, str] | None:
    """``(failure time [s], reason)`` of a trial summary, or None when it did not fail."""
    t = summary.get("failure_time_s")
    if summary.get("failure") is None or not isinstance(t, int | float) or not np.isfinite(t):
        return None
    return float(t), str(summary["failure"])


def render_trial_video(result: TrialResult, path: str | os.PathLike[str], *, progress: bool = False) -> Path:
    """Render a finished trial: its world rebuilt from ``result.config`` (task, plant,
    physics), its pushes, holds and failure overlaid."""
    from ipcontrol.world.world import World

    cfg = result.config
    world = World.load(cfg.task, cfg.plant, cfg.physics, robot=cfg.robot)
    return render_video(
        result.trace, world, path, progress=progress, events=events_of(cfg), failure=failure_of(result.summary)
    )
