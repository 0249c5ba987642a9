"""A trial's time series: flat, named float columns of equal length.

Column names are dotted paths (``time``, ``q.left_knee``, ``tau.left_knee``,
``qpos.12``, ``board.angle``, ``roller.x``, ``com.x``, ``cop.left.x``,
``cop_margin.left``, ``sensor.left_sole_force.2``, ``ctrl.<internal>``), so a trace
maps one-to-one onto a Parquet table and onto a pandas/polars data frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trace:
    """Named columns of a trial, one row per recorded control tick.

    Attributes:
        columns: column name → 1-D float array (all the same length).
    """

    columns: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        lengths = {len(v) for v in self.columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"trace columns differ in length: {sorted(lengths)}")

    def __len__(self) -> int:
        return len(self.columns["time"]) if "time" in self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def group(self, prefix: str) -> tuple[list[str], np.ndarray]:
        """All columns starting with ``prefix + '.'``: their suffixes and a (T, k) array."""
        keys = [k for k in self.columns if k.startswith(prefix + ".")]
        if not keys:
            return [], np.zeros((len(self), 0))
        return [k[len(prefix) + 1 :] for k in keys], np.column_stack([self.columns[k] for k in keys])

    def decimated(self, step: int) -> Trace:
        """Every ``step``-th row from the first, and the last row (where a trial ended).

        ``step`` 1 returns ``self``.
        """
        if isinstance(step, bool) or not isinstance(step, int) or step < 1:
            raise ValueError(f"decimation step must be a positive integer, got {step!r}")
        n = len(self)
        if step == 1 or n == 0:
            return self
        rows = np.arange(0, n, min(step, n), dtype=np.int64)
        if rows[-1] != n - 1:
            rows = np.append(rows, n - 1)
        return Trace({k: np.ascontiguousarray(v[rows]) for k, v in self.columns.items()})

    def equals(self, other: Trace) -> bool:
        """Bit-for-bit equality of names and values."""
        if list(self.columns) != list(other.columns):
            return False
        return all(np.array_equal(self.columns[k], other.columns[k], equal_nan=True) for k in self.columns)


class TraceRecorder:
    """Collects rows tick by tick into a preallocated array with fixed column names."""

    def __init__(self, names: Iterable[str], capacity: int) -> None:
        self.names = list(names)
        if len(set(self.names)) != len(self.names):
            raise ValueError("duplicate trace column names")
        self._buffer = np.full((max(int(capacity), 1), len(self.names)), np.nan)
        self._n = 0

    def record(self, values: np.ndarray) -> None:
        """Append one row (``len(values) == len(names)``)."""
        self.next_row()[:] = values

    def next_row(self) -> np.ndarray:
        """Append one row and return it (a writable view into the buffer, NaN until
        written; write every value in place before the next call)."""
        if self._n >= self._buffer.shape[0]:
            self._buffer = np.vstack([self._buffer, np.full_like(self._buffer, np.nan)])
        row = self._buffer[self._n]
        self._n += 1
        return row

    def trace(self) -> Trace:
        data = self._buffer[: self._n]
        return Trace({name: data[:, i].copy() for i, name in enumerate(self.names)})
