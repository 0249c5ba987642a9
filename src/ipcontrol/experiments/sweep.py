"""Sweeps: many trials, one folder each, one table of them all, resumable.

A sweep's output folder holds::

    sweep.json        the manifest: every run's id, swept values, seed and config digest
    sweep.log         one line per run started, finished or lost (time, worker)
    runs/<id>/        each run's trial folder (config.toml, summary.json, trace.parquet,
                      plots/ when asked for), or config.toml + error.json for a run
                      whose trial raised
    results.parquet   one row per run of the manifest (:func:`build_table`)
    plots/            success_rate.png, envelope.png (:mod:`.sweep_plots`)

Each run's folder is staged and renamed into place complete
(:func:`~ipcontrol.experiments.output.staged_output`), and the table is written to a
temporary file and renamed, so whatever kills the sweep (a worker's SIGKILL, the whole
process group's, a power cut) leaves only complete run folders.  A run folder is the
record that the run is done: ``resume=True`` checks the manifest against the runs asked
for and runs exactly those without a folder.

The runs execute on a local process pool or on Ray (:mod:`.sweep_backends`); a worker
that dies loses only the run it was running (reported in :attr:`SweepReport.lost`, run
by the next ``resume``).
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.io import (
    CONFIG_FILE,
    SUMMARY_FILE,
    TRACE_FILE,
    atomic_path,
    atomic_write_bytes,
    read_config,
    read_summary,
    write_config,
    write_summary,
    write_trace,
)
from ipcontrol.experiments.output import OutputExists, check_out_dir, staged_output
from ipcontrol.experiments.sweep_backends import ExecutionSettings, outcomes, progress_bar
from ipcontrol.experiments.sweep_spec import SweepOptions
from ipcontrol.options import to_dict
from ipcontrol.sim.config import TrialConfig

__all__ = [
    "ERROR_FILE",
    "LOG_FILE",
    "MANIFEST_FILE",
    "RUNS_DIR",
    "TABLE_FILE",
    "SweepReport",
    "SweepRun",
    "build_table",
    "config_digest",
    "execute_run",
    "read_manifest",
    "run_sweep",
]

MANIFEST_FILE = "sweep.json"
"""The sweep's manifest."""
LOG_FILE = "sweep.log"
"""The sweep's log (appended)."""
RUNS_DIR = "runs"
"""Sub-folder of the run folders."""
TABLE_FILE = "results.parquet"
"""The table of every run."""
ERROR_FILE = "error.json"
"""In a run folder: the trial raised (type, message, traceback)."""
PLOTS_DIR = "plots"
"""Sub-folder of the sweep's plots."""
_FORMAT = "ipcontrol.sweep/1"


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep.

    Attributes:
        run_id: its name, unique in the sweep (its folder ``runs/<run_id>``); letters,
            digits, ``-``, ``_`` and ``.``.
        config: the trial (run by the registered controller it names).
        params: the swept values that made this run (the table's ``param.*`` columns).
    """

    run_id: str
    config: TrialConfig
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ok = self.run_id and all(c.isalnum() or c in "-_." for c in self.run_id) and not self.run_id.startswith(".")
        if not ok:
            raise InvalidValue(f"run id {self.run_id!r}: use letters, digits, '-', '_' and '.' (not first)")


@dataclass(frozen=True)
class SweepReport:
    """What a sweep did.

    Attributes:
        out_dir: its folder.
        total: runs in the manifest.
        skipped: runs already complete (``resume``), not run again.
        ran: runs executed now (finished, with a result or an error).
        failed: run ids (of all) whose trial raised.
        lost: run ids whose worker died now (``resume`` runs them).
        table: the table file.
        plots: the sweep's plots.
        wall_s: wall time of this call [s].
    """

    out_dir: Path
    total: int
    skipped: int
    ran: int
    failed: tuple[str, ...]
    lost: tuple[str, ...]
    table: Path
    plots: tuple[Path, ...]
    wall_s: float

    @property
    def complete(self) -> bool:
        """Every run of the manifest has its folder."""
        return not self.lost


def config_digest(config: TrialConfig) -> str:
    """A short digest of a configuration's TOML (the manifest's check on ``resume``)."""
    import tomli_w

    return hashlib.sha256(tomli_w.dumps(config.to_dict()).encode("utf-8")).hexdigest()[:16]


# ---------------------------------------------------------------------- one run
def _write_run(stage: Path, run: SweepRun, options: SweepOptions) -> dict[str, Any]:
    """Run the trial and write its files into ``stage``; returns the outcome row."""
    from ipcontrol.experiments.trial import run_trial

    t0 = time.perf_counter()
    try:
        result = run_trial(run.config)
    except Exception as exc:  # a trial that raises is a result of the sweep too
        write_config(run.config, stage / CONFIG_FILE)
        error = {"type": type(exc).__name__, "message": str(exc), "traceback": traceback.format_exc()}
        atomic_write_bytes(stage / ERROR_FILE, (json.dumps(error, indent=2) + "\n").encode("utf-8"))
        return {"run": run.run_id, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
    write_config(result.config, stage / CONFIG_FILE)
    if options.trace:
        write_trace(result.trace, stage / TRACE_FILE, metadata={"ipcontrol.task": result.config.task})
    write_summary(result.summary, stage / SUMMARY_FILE)
    if options.run_plots:
        from ipcontrol.reports.plots import plot_trial

        plot_trial(result.trace, result.summary, stage / PLOTS_DIR)
    return {
        "run": run.run_id,
        "status": "ok",
        "balanced": bool(result.summary.get("balanced")),
        "wall_s": time.perf_counter() - t0,
    }


def execute_run(run: SweepRun, runs_dir: str | os.PathLike[str], options: SweepOptions) -> dict[str, Any]:
    """Run one sweep run and write its folder ``runs_dir/<run_id>`` (staged, renamed
    into place complete); returns ``{"run", "status" ("ok" or "error"), ...}``."""
    with staged_output(Path(runs_dir) / run.run_id) as stage:
        return _write_run(stage, run, options)


def _execute_detached(job: tuple[SweepRun, SweepOptions]) -> dict[str, Any]:
    """Run one run into a temporary folder and return its row and files (bytes): what
    a Ray worker on another machine sends back for the driver to write."""
    run, options = job
    with tempfile.TemporaryDirectory(prefix="ipcontrol-run-") as tmp:
        row = _write_run(Path(tmp), run, options)
        files = {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(Path(tmp).rglob("*")) if p.is_file()}
    return {"row": row, "files": files}


def _write_files(dest: Path, files: Mapping[str, bytes]) -> None:
    with staged_output(dest) as stage:
        for name, data in files.items():
            path = stage / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)


# ---------------------------------------------------------------------- manifest
def _manifest(runs: Sequence[SweepRun], options: SweepOptions, extra: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "format": _FORMAT,
        **extra,
        "options": to_dict(options),
        "runs": [
            {"run": r.run_id, "seed": r.config.seed, "params": dict(r.params), "config": config_digest(r.config)}
            for r in runs
        ],
    }


def read_manifest(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of the sweep in ``out_dir``.

    Raises:
        InvalidValue: there is none, or it is not a sweep manifest.
    """
    path = Path(out_dir) / MANIFEST_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InvalidValue(f"{str(Path(out_dir))!r} holds no sweep ({MANIFEST_FILE} is missing)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InvalidValue(f"cannot read the sweep manifest {str(path)!r}: {' '.join(str(err).split())}") from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT or not isinstance(data.get("runs"), list):
        raise InvalidValue(f"{str(path)!r} is not an ipcontrol sweep manifest")
    return data


def _check_resume(old: Mapping[str, Any], new: Mapping[str, Any], out_dir: Path) -> None:
    def key(m: Mapping[str, Any]) -> list[tuple[str, str]]:
        return [(r["run"], r["config"]) for r in m["runs"]]

    if key(old) != key(new) or old.get("options") != new.get("options"):
        old_ids = {r["run"]: r["config"] for r in old["runs"]}
        changed = sum(1 for r in new["runs"] if old_ids.get(r["run"]) != r["config"])
        raise InvalidValue(
            f"--resume: the sweep in {str(out_dir)!r} is not this one ({len(old['runs'])} runs there, "
            f"{len(new['runs'])} asked for, {changed} differ or are new); resume it with the same sweep "
            "file, or choose another --out"
        )


def _done_ids(runs_dir: Path) -> set[str]:
    """Run ids with a complete folder (a summary or an error record)."""
    if not runs_dir.is_dir():
        return set()
    return {
        p.name
        for p in runs_dir.iterdir()
        if p.is_dir() and not p.name.startswith(".") and ((p / SUMMARY_FILE).is_file() or (p / ERROR_FILE).is_file())
    }


def _clear_leftovers(runs_dir: Path, done: set[str]) -> None:
    """Staging folders of runs killed part-way, and empty folders of unfinished runs."""
    if not runs_dir.is_dir():
        return
    for p in runs_dir.iterdir():
        if p.name.startswith(".") and (".staging-" in p.name or ".old-" in p.name):
            shutil.rmtree(p, ignore_errors=True)
        elif p.is_dir() and p.name not in done and not any(p.iterdir()):
            p.rmdir()


class _Log:
    def __init__(self, path: Path) -> None:
        self._fh = open(path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 - closed by close()

    def write(self, text: str) -> None:
        stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
        self._fh.write(f"{stamp} {text}\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


# ---------------------------------------------------------------------- the sweep
def run_sweep(
    runs: Sequence[SweepRun],
    out_dir: str | os.PathLike[str],
    *,
    settings: ExecutionSettings | None = None,
    resume: bool = False,
    options: SweepOptions | None = None,
    plot_axes: Sequence[str] = (),
    manifest: Mapping[str, Any] | None = None,
) -> SweepReport:
    """Run ``runs`` into ``out_dir`` (see the module docstring).

    Args:
        runs: the runs (unique ids).
        out_dir: the sweep's folder: missing or empty, unless ``resume``.
        settings: workers, backend, progress bar (default: one local worker).
        resume: continue the sweep already in ``out_dir``: the same runs (checked
            against its manifest), running those without a folder.
        options: what each run's folder holds.
        plot_axes: the swept keys of the envelope plot's x and y axes (default: the
            first two swept keys).
        manifest: extra entries for the manifest (the sweep file's name and text).

    Raises:
        OutputExists: ``out_dir`` is not empty and ``resume`` is false.
        InvalidValue: duplicate run ids; ``resume`` of another sweep or of a folder
            with no sweep.
    """
    s = settings if settings is not None else ExecutionSettings()
    if s.backend == "ray":  # connect (or start a local Ray) before anything is written
        from ipcontrol.experiments.sweep_backends import ray_session

        with ray_session(s.workers, s.address):
            return _run_sweep(runs, out_dir, s, resume, options, plot_axes, manifest)
    return _run_sweep(runs, out_dir, s, resume, options, plot_axes, manifest)


def _run_sweep(
    runs: Sequence[SweepRun],
    out_dir: str | os.PathLike[str],
    s: ExecutionSettings,
    resume: bool,
    options: SweepOptions | None,
    plot_axes: Sequence[str],
    manifest: Mapping[str, Any] | None,
) -> SweepReport:
    t0 = time.perf_counter()
    opts = options if options is not None else SweepOptions()
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InvalidValue(f"run id {dup!r} is given twice")
    out = Path(out_dir)
    new_manifest = _manifest(runs, opts, {**(manifest or {}), "plot_axes": list(plot_axes)})
    if resume:
        _check_resume(read_manifest(out), new_manifest, out)
    else:
        try:
            check_out_dir(out)
        except OutputExists:
            raise OutputExists(
                f"output folder {str(out)!r} is not empty; pass --resume to finish the sweep there, "
                "or choose another --out"
            ) from None
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / MANIFEST_FILE, (json.dumps(new_manifest, indent=1, default=str) + "\n").encode())
    runs_dir = out / RUNS_DIR
    runs_dir.mkdir(exist_ok=True)
    done = _done_ids(runs_dir) & set(ids)
    _clear_leftovers(runs_dir, done)
    todo = [r for r in runs if r.run_id not in done]
    log = _Log(out / LOG_FILE)
    log.write(f"sweep: {len(runs)} runs, {len(done)} complete, {len(todo)} to run on {s.workers} {s.backend} workers")
    lost: list[str] = []
    ran = 0
    try:
        with progress_bar(len(runs), initial=len(done), desc="sweep", enabled=s.progress) as bar:

            def started(index: int, worker: str) -> None:
                what = "queued" if s.backend == "ray" else "start"  # Ray schedules the tasks itself
                log.write(f"{what} {todo[index].run_id} worker {worker}")

            if s.backend == "ray":
                fn: Any = _execute_detached
                items: list[Any] = [(r, opts) for r in todo]
            else:
                fn = functools.partial(execute_run, runs_dir=str(runs_dir), options=opts)
                items = list(todo)
            for outcome in outcomes(fn, items, s, on_start=started) if todo else ():
                run = todo[outcome.index]
                if outcome.status == "error":  # not the trial's (execute_run records those): a bug
                    raise outcome.value
                if outcome.status == "lost":
                    lost.append(run.run_id)
                    log.write(f"lost {run.run_id} ({outcome.detail})")
                else:
                    value = outcome.value
                    if s.backend == "ray":
                        _write_files(runs_dir / run.run_id, value["files"])
                        value = value["row"]
                    ran += 1
                    log.write(f"done {run.run_id} {value['status']} worker {outcome.worker}")
                bar.update(1)
                bar.set_postfix(lost=len(lost), refresh=False)
    finally:
        log.write(f"end: {ran} ran, {len(lost)} lost")
        log.close()
        table_path = write_table(out)
    plots: tuple[Path, ...] = ()
    table = read_table(out)
    if any(v == "ok" for v in table.column("status").to_pylist()):
        from ipcontrol.experiments.sweep_plots import plot_sweep

        plots = tuple(plot_sweep(table, out / PLOTS_DIR, plot_axes))
    status = table.column("status").to_pylist()
    failed = tuple(i for i, st in zip(table.column("run").to_pylist(), status, strict=True) if st == "error")
    return SweepReport(out, len(runs), len(done), ran, failed, tuple(lost), table_path, plots, time.perf_counter() - t0)


# ---------------------------------------------------------------------- the table
_CONFIG_COLUMNS = (
    "task",
    "plant",
    "controller",
    "duration_s",
    "seed",
    "umbilical_n",
    "mass_error",
    "mass_error_scope",
    "com_offset_m",
    "initial_board_angle_rad",
    "estimator",
)


def _run_row(run_dir: Path, entry: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run": entry["run"], "folder": f"{RUNS_DIR}/{entry['run']}"}
    row.update({f"param.{k}": v for k, v in entry.get("params", {}).items()})
    if (run_dir / SUMMARY_FILE).is_file():
        row["status"], row["error"] = "ok", None
    elif (run_dir / ERROR_FILE).is_file():
        err = json.loads((run_dir / ERROR_FILE).read_text(encoding="utf-8"))
        row["status"], row["error"] = "error", f"{err.get('type')}: {err.get('message')}"
    else:
        row["status"], row["error"] = "missing", None
        row["seed"] = entry.get("seed")
        return row
    config = read_config(run_dir / CONFIG_FILE)
    row.update({f"config.{k}": getattr(config, k) for k in _CONFIG_COLUMNS})
    row["push.count"] = len(config.pushes)
    if config.pushes:
        p = config.pushes[0]
        row.update(
            {
                "push.force_n": p.force_n,
                "push.start_s": p.start_s,
                "push.duration_s": p.duration_s,
                "push.impulse_ns": p.force_n * p.duration_s,
            }
        )
    row["seed"] = config.seed
    if row["status"] == "ok":
        summary = read_summary(run_dir / SUMMARY_FILE)
        for k, v in summary.items():
            if k not in row and (v is None or isinstance(v, bool | int | float | str)):
                row[k] = v
    return row


def _column(values: list[Any]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if not present:
        return pa.nulls(len(values))
    if all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    text = [v if v is None or isinstance(v, str) else json.dumps(v, default=str) for v in values]
    return pa.array(text, type=pa.string())


def build_table(out_dir: str | os.PathLike[str]) -> Any:
    """The sweep's table (a ``pyarrow.Table``), one row per run of the manifest, in
    its order: ``run``, ``status`` (``ok``, ``error``, ``missing``), ``error``,
    ``folder``, ``seed``, ``param.<key>`` per swept key, ``config.<field>`` (task, plant,
    controller, duration_s, umbilical_n, mass_error, ...), ``push.count`` and the first
    push's ``push.force_n``, ``push.start_s``, ``push.duration_s``, ``push.impulse_ns``
    [N·s], then every scalar of the run's ``summary.json`` (``balanced``, ``failure``,
    ``failure_time_s``, ...)."""
    import pyarrow as pa

    out = Path(out_dir)
    manifest = read_manifest(out)
    rows = [_run_row(out / RUNS_DIR / entry["run"], entry) for entry in manifest["runs"]]
    names: dict[str, None] = dict.fromkeys(("run", "status", "error", "folder", "seed"))
    for row in rows:
        names.update(dict.fromkeys(row))
    arrays = [_column([row.get(n) for row in rows]) for n in names]
    meta = {"ipcontrol.format": "sweep-table/1", "ipcontrol.plot_axes": json.dumps(manifest.get("plot_axes", []))}
    return pa.Table.from_arrays(arrays, names=list(names)).replace_schema_metadata(meta)


def write_table(out_dir: str | os.PathLike[str]) -> Path:
    """Build the table (:func:`build_table`) and write ``results.parquet`` atomically."""
    import pyarrow.parquet as pq

    path = Path(out_dir) / TABLE_FILE
    table = build_table(out_dir)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_table(out_dir: str | os.PathLike[str]) -> Any:
    """The ``results.parquet`` of the sweep in ``out_dir`` (a ``pyarrow.Table``)."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out_dir) / TABLE_FILE)
