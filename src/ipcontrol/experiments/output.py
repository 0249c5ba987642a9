"""Trial output folders.

A trial folder holds::

    config.toml      the resolved configuration (re-run with ``ipcontrol run --config``)
    trace.parquet    the time series, one float64 column per trace column
    summary.json     the metrics (:data:`ipcontrol.sim.SUMMARY_KEYS` and extras)
    plots/*.png      plots of the main signals (unless disabled)
    video.mp4        an offscreen rendering (when asked for)

Everything is first written into a hidden staging folder next to the destination and
moved into place only once every file is complete, so a failure part-way (an error, a
full disk, Ctrl-C) leaves an existing folder exactly as it was.

Overwrite policy: a destination that exists and is not empty is refused
(:class:`OutputExists`) unless ``overwrite=True``.  With ``overwrite`` the trial's own
files (:data:`TRIAL_FILES`) are replaced -- including removing a previous
``video.mp4`` or ``plots/`` that this trial did not produce, so the folder never mixes
two trials -- and any other file in the folder is left alone.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.io import (
    CONFIG_FILE,
    SUMMARY_FILE,
    TRACE_FILE,
    current_umask,
    write_config,
    write_summary,
    write_trace,
)
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.result import TrialResult

PLOTS_DIR = "plots"
"""Sub-folder of the plots."""
VIDEO_FILE = "video.mp4"
"""Name of the rendered video."""
TRIAL_FILES: tuple[str, ...] = (CONFIG_FILE, TRACE_FILE, SUMMARY_FILE, PLOTS_DIR, VIDEO_FILE)
"""Entries of a trial folder that belong to the trial (replaced together)."""


class OutputExists(InvalidValue):
    """The output folder already holds files and overwriting was not asked for."""


def default_out_dir(config: TrialConfig, root: str | os.PathLike[str] = "runs") -> Path:
    """``runs/<task>-<controller>-<plant>-seed<N>``."""
    return Path(root) / f"{config.task}-{config.controller}-{config.plant}-seed{config.seed}"


def check_out_dir(out_dir: str | os.PathLike[str], overwrite: bool = False) -> Path:
    """Check that a trial can be written to ``out_dir``; leaves nothing behind.

    Writability is tried, not inferred from permission bits (which say yes to root,
    even in ``/proc``): a folder is created and removed in ``out_dir``, or in its
    nearest existing parent.

    Raises:
        OutputExists: ``out_dir`` exists, is not empty and ``overwrite`` is false.
        InvalidValue: ``out_dir`` is a file, or a parent of it is, or it cannot be
            written.
    """
    p = Path(out_dir)
    if p.exists() and not p.is_dir():
        raise InvalidValue(f"output folder {str(p)!r} exists and is not a folder")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InvalidValue(f"output folder {str(p)!r}: {str(parent)!r} is not a folder")
            if not p.exists():
                _check_writable(p, parent)
            break
    if p.is_dir():
        _check_writable(p, p)
        entries = sorted(e.name for e in p.iterdir())
        if entries and not overwrite:
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise OutputExists(
                f"output folder {str(p)!r} is not empty ({shown}); "
                "pass --overwrite to replace its trial files, or choose another --out"
            )
    return p


def check_out_file(path: str, suffixes: tuple[str, ...], overwrite: bool = False, option: str = "--out") -> Path:
    """Check that one file can be written at ``path``; leaves nothing behind.

    ``path`` must be non-empty, end in one of ``suffixes`` (lower case, with the dot),
    not be a folder, not exist unless ``overwrite``, and lie in a writable folder.

    Raises:
        InvalidValue: naming ``option``, the path and what is wrong.
    """
    kinds = " or ".join(f"FILE{s}" for s in suffixes)
    if not path.strip():
        raise InvalidValue(f"{option} is empty; give a {kinds}, or leave {option} out")
    if path.endswith(("/", os.sep)):
        raise InvalidValue(f"{option} {path!r} names a folder; give a {kinds}")
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise InvalidValue(f"{option} {path!r}: the file must end in {' or '.join(suffixes)}")
    if p.is_dir():
        raise InvalidValue(f"{option} {path!r} is a folder; give a file name")
    if p.exists() and not overwrite:
        raise InvalidValue(f"{option} {path!r} exists; pass --overwrite to replace it")
    parent = p.parent
    if not parent.is_dir():
        raise InvalidValue(f"{option} {path!r}: the folder {str(parent)!r} does not exist")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ipcontrol-write-check-", dir=parent))
    except OSError as err:
        raise InvalidValue(f"{option} {path!r}: {str(parent)!r} is not writable ({err.strerror or err})") from None
    return p


def _check_writable(out: Path, folder: Path) -> None:
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".ipcontrol-write-check-", dir=folder))
    except OSError as err:
        where = "" if folder == out else f": {str(folder)!r}"
        raise InvalidValue(f"output folder {str(out)!r}{where} is not writable ({err.strerror or err})") from None


@contextlib.contextmanager
def staged_output(out_dir: str | os.PathLike[str], overwrite: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder; on success move its entries into ``out_dir``.

    The staging folder is a hidden sibling of ``out_dir`` (same file system, so every
    move is a rename).  On an exception it is deleted and ``out_dir`` is untouched.
    """
    dest = Path(os.path.abspath(check_out_dir(out_dir, overwrite)))
    dest.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.staging-", dir=dest.parent))
    os.chmod(stage, 0o777 & ~current_umask())
    try:
        yield stage
        _commit(stage, dest, overwrite)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _commit(stage: Path, dest: Path, overwrite: bool) -> None:
    check_out_dir(dest, overwrite)  # again: something may have appeared meanwhile
    if not dest.exists():
        os.rename(stage, dest)  # a fresh folder appears complete, in one step
        return
    produced = {e.name for e in stage.iterdir()}
    trash = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
    moved: list[str] = []
    try:
        # Directories cannot be renamed over non-empty ones: move old ones aside first.
        for name in TRIAL_FILES:
            old = dest / name
            if old.is_dir() and not old.is_symlink():
                os.rename(old, trash / name)
                moved.append(name)
        for name in sorted(produced):
            os.replace(stage / name, dest / name)
    except BaseException:
        for name in moved:  # best effort: put the previous folders back
            if not (dest / name).exists():
                with contextlib.suppress(OSError):
                    os.rename(trash / name, dest / name)
        shutil.rmtree(trash, ignore_errors=True)
        raise
    shutil.rmtree(trash, ignore_errors=True)
    for name in TRIAL_FILES:
        old = dest / name
        if name not in produced and (old.is_file() or old.is_symlink()):
            old.unlink()


def save_trial(
    result: TrialResult,
    out_dir: str | os.PathLike[str],
    *,
    plots: bool = True,
    video: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    render: Callable[[TrialResult, Path], Any] | None = None,
) -> list[Path]:
    """Write a trial folder (see the module docstring) and return the files written.

    Args:
        result: the finished trial.
        out_dir: destination folder (created if missing).
        plots: write ``plots/*.png``.
        video: write ``video.mp4`` (rendered offscreen; see :mod:`ipcontrol.reports.video`).
        overwrite: replace the trial files of a non-empty ``out_dir``.
        progress: draw a progress bar (stderr) while rendering the video.
        render: video renderer ``(result, path)``; defaults to
            :func:`ipcontrol.reports.video.render_trial_video`.

    Raises:
        OutputExists: ``out_dir`` is not empty and ``overwrite`` is false.
        IPControlError: rendering failed; nothing was written.
    """
    dest = Path(out_dir)
    names: list[str] = []
    with staged_output(dest, overwrite) as stage:
        write_config(result.config, stage / CONFIG_FILE)
        from ipcontrol._version import __version__

        write_trace(
            result.trace,
            stage / TRACE_FILE,
            metadata={"ipcontrol.version": __version__, "ipcontrol.task": result.config.task},
        )
        write_summary(result.summary, stage / SUMMARY_FILE)
        names += [CONFIG_FILE, TRACE_FILE, SUMMARY_FILE]
        if plots:
            from ipcontrol.reports.figures import events_of
            from ipcontrol.reports.plots import plot_trial

            written = plot_trial(result.trace, result.summary, stage / PLOTS_DIR, events_of(result.config))
            names += [f"{PLOTS_DIR}/{p.name}" for p in written]
        if video:
            if render is None:
                from ipcontrol.reports.video import render_trial_video

                render_trial_video(result, stage / VIDEO_FILE, progress=progress)
            else:
                render(result, stage / VIDEO_FILE)
            names.append(VIDEO_FILE)
    return [dest / n for n in names]
