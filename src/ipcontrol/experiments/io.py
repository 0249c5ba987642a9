"""Reading and writing a trial's files: ``config.toml``, ``trace.parquet``, ``summary.json``.

Every writer is atomic: the data go to a temporary file in the destination's folder,
which is renamed over the destination only once it is complete, so a reader (or a
crash) never sees a half-written file.  Readers raise
:class:`~ipcontrol.errors.InvalidValue` with a one-line message naming the file when it
cannot be read or does not hold what it should.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ipcontrol._files import atomic_path as atomic_path
from ipcontrol._files import current_umask as current_umask
from ipcontrol.errors import InvalidValue, IPControlError
from ipcontrol.sim.config import TrialConfig, config_from_dict
from ipcontrol.sim.trace import Trace

CONFIG_FILE = "config.toml"
"""Name of the resolved configuration in a trial folder."""
TRACE_FILE = "trace.parquet"
"""Name of the recorded time series in a trial folder."""
SUMMARY_FILE = "summary.json"
"""Name of the metrics file in a trial folder."""


# ---------------------------------------------------------------------- atomic writes
def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + rename)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return Path(path)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _read_bytes(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as err:
        reason = err.strerror or _one_line(err)
        raise InvalidValue(f"cannot read {what} {str(path)!r}: {reason}") from None


# ---------------------------------------------------------------------- config
def config_to_toml(config: TrialConfig) -> str:
    """The TOML text of a configuration (:meth:`TrialConfig.to_dict`), with a header comment."""
    from ipcontrol._version import __version__

    header = (
        f"# ipcontrol {__version__} trial configuration (task {config.task}, plant {config.plant}, "
        f"controller {config.controller}, seed {config.seed}).\n"
        "# Re-run exactly with: ipcontrol run --config config.toml --out DIR\n\n"
    )
    return header + tomli_w.dumps(config.to_dict())


def config_from_toml(text: str, source: str = "<config>") -> TrialConfig:
    """Parse and validate a configuration from TOML text.

    Raises:
        InvalidValue, InvalidChoice: malformed TOML, unknown keys, wrong types or
            out-of-range values (the message names ``source``).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InvalidValue(f"{source}: not valid TOML: {_one_line(err)}") from None
    _check_shape(data, source)
    try:
        config = config_from_dict(data)
        return config.validate()
    except IPControlError as err:
        raise with_source(err, source) from None
    except (TypeError, ValueError, AttributeError) as err:
        raise InvalidValue(f"{source}: malformed configuration: {_one_line(err)}") from None


def _check_shape(data: dict[str, Any], source: str) -> None:
    """Clear messages for the structural mistakes ``config_from_dict`` would trip over."""
    import dataclasses

    from ipcontrol.sim.config import Push

    for key in ("signals", "physics", "failure", "controller_options"):
        if key in data and not isinstance(data[key], dict):
            raise InvalidValue(f"{source}: {key} must be a table ([{key}]), got {data[key]!r}")
    for name, noise in data.get("signals", {}).items():
        if not isinstance(noise, dict):
            raise InvalidValue(f"{source}: signals.{name} must be a table ([signals.{name}]), got {noise!r}")
    if "pushes" in data:
        pushes = data["pushes"]
        if not isinstance(pushes, list) or not all(isinstance(p, dict) for p in pushes):
            raise InvalidValue(f"{source}: pushes must be an array of tables ([[pushes]]), got {pushes!r}")
        required = [f.name for f in dataclasses.fields(Push) if f.default is dataclasses.MISSING]
        for i, push in enumerate(pushes, 1):
            missing = [k for k in required if k not in push]
            if missing:
                raise InvalidValue(f"{source}: push {i} lacks {', '.join(missing)} (needs {', '.join(required)})")
    physics = data.get("physics", {})
    for key, n in (("contact_solref", 2), ("equality_solref", 2), ("solimp", 3)):
        if key in physics:
            value = physics[key]
            if not (isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value)):
                raise InvalidValue(f"{source}: physics.{key} must be an array of {n} numbers, got {value!r}")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def with_source(err: IPControlError, source: str) -> IPControlError:
    """A copy of ``err`` (same class and attributes) whose message starts with ``source: ``."""
    new = type(err).__new__(type(err))
    new.__dict__.update(err.__dict__)
    new.args = (f"{source}: {_one_line(err)}",)
    return new


def read_config(path: str | os.PathLike[str]) -> TrialConfig:
    """Read a ``config.toml`` (or a trial folder holding one) and validate it.

    Raises:
        InvalidValue: the file cannot be read, or holds no valid configuration.
        InvalidChoice: an unknown key or name in the file.
    """
    p = Path(path)
    if p.is_dir() and (p / CONFIG_FILE).is_file():
        p = p / CONFIG_FILE
    raw = _read_bytes(p, "config file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InvalidValue(f"{p}: not a UTF-8 text file") from None
    return config_from_toml(text, source=str(p))


def write_config(config: TrialConfig, path: str | os.PathLike[str]) -> Path:
    """Write a configuration as TOML, atomically."""
    return atomic_write_bytes(path, config_to_toml(config).encode("utf-8"))


# ---------------------------------------------------------------------- trace
def write_trace(trace: Trace, path: str | os.PathLike[str], metadata: Mapping[str, str] | None = None) -> Path:
    """Write a trace as Parquet: one float64 column per trace column, in order, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = [pa.array(np.asarray(trace[name], dtype=np.float64)) for name in trace.names]
    meta = {"ipcontrol.format": "trace/1"}
    meta.update(metadata or {})
    table = pa.Table.from_arrays(arrays, names=trace.names).replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_trace(path: str | os.PathLike[str]) -> Trace:
    """Read a trace written by :func:`write_trace`.

    Raises:
        InvalidValue: the file cannot be read or is not a trace.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        table = pq.read_table(p)
    except OSError as err:
        raise InvalidValue(
            f"cannot read trace {str(p)!r}: {_one_line(getattr(err, 'strerror', None) or err)}"
        ) from None
    except pa.ArrowException as err:
        raise InvalidValue(f"{str(p)!r}: not a Parquet trace: {_one_line(err)}") from None
    columns: dict[str, np.ndarray] = {}
    for name, column in zip(table.column_names, table.columns, strict=True):
        if not pa.types.is_floating(column.type):
            raise InvalidValue(f"{str(p)!r}: trace column {name!r} is {column.type}, expected float64")
        columns[name] = column.to_numpy().astype(np.float64, copy=False)
    return Trace(columns)


# ---------------------------------------------------------------------- summary
def _jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays unwrapped, non-finite floats → null."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


def summary_to_json(summary: Mapping[str, Any]) -> str:
    """The JSON text of a summary (indented; NaN and infinities become ``null``)."""
    return json.dumps(_jsonable(summary), indent=2, allow_nan=False) + "\n"


def write_summary(summary: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write a summary as JSON, atomically."""
    return atomic_write_bytes(path, summary_to_json(summary).encode("utf-8"))


def read_summary(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a ``summary.json``.

    Raises:
        InvalidValue: the file cannot be read or holds no JSON object.
    """
    p = Path(path)
    raw = _read_bytes(p, "summary")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InvalidValue(f"{str(p)!r}: not valid JSON: {_one_line(err)}") from None
    if not isinstance(data, dict):
        raise InvalidValue(f"{str(p)!r}: expected a JSON object, got {type(data).__name__}")
    return data


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write a matplotlib figure (format from the suffix; parent folders created) through
    :func:`atomic_path`, so a failed write leaves the old file intact, then close it."""
    import matplotlib.pyplot as plt

    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest) as tmp:
        fig.savefig(tmp, format=dest.suffix.lstrip(".") or "png", dpi=dpi)
    plt.close(fig)
    return dest
