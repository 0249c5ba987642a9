"""A recorded trial's folder read back: ``config.toml``, ``trace.parquet`` and
``summary.json`` (as :func:`~ipcontrol.experiments.output.save_trial` writes them),
for re-plotting, rendering, replaying and comparing without simulating again."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.io import CONFIG_FILE, SUMMARY_FILE, TRACE_FILE, read_config, read_summary, read_trace
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.trace import Trace


@dataclass(frozen=True)
class RunFolder:
    """A trial folder's contents."""

    path: Path
    config: TrialConfig
    trace: Trace
    summary: dict[str, Any]

    @property
    def label(self) -> str:
        """The folder's name (how plots and tables name the run)."""
        return self.path.resolve().name or str(self.path)


def is_run_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a folder holding a trial's ``config.toml`` and ``trace.parquet``."""
    p = Path(path)
    return p.is_dir() and (p / CONFIG_FILE).is_file() and (p / TRACE_FILE).is_file()


def read_run(path: str | os.PathLike[str]) -> RunFolder:
    """Read a trial folder (validated: the config as ``run --config`` would take it).

    Raises:
        InvalidValue: not a folder, a file missing, or one that cannot be read.
        InvalidChoice: an unknown key or name in its ``config.toml``.
    """
    p = Path(path)
    if not p.is_dir():
        what = "does not exist" if not p.exists() else "is not a folder"
        raise InvalidValue(f"run folder {str(p)!r} {what}")
    missing = [name for name in (CONFIG_FILE, TRACE_FILE, SUMMARY_FILE) if not (p / name).is_file()]
    if missing:
        raise InvalidValue(
            f"{str(p)!r} is not a trial folder: it lacks {', '.join(missing)} (written by 'ipcontrol run')"
        )
    trace = read_trace(p / TRACE_FILE)
    if "time" not in trace:
        raise InvalidValue(f"{str(p / TRACE_FILE)!r}: the trace has no time column")
    return RunFolder(p, read_config(p / CONFIG_FILE), trace, read_summary(p / SUMMARY_FILE))
