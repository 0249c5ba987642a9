"""Optional numba compilation, shared by the per-tick kernels.

Every compiled kernel in the library (``policies/base_pose/_kernels.py``,
``policies/mixing/_kernels.py``, ``policies/rhc/condensed.py``, ``sim/_monitor.py``,
``sim/_row.py``, ``sim/_sensor_kernels.py``, ``dynamics/model.py``) is compiled with the same options, here: cached
on disk (the first run on a fresh clone compiles, later runs load), IEEE arithmetic
(``fastmath=False``, so a kernel can be bit for bit its NumPy reference) and NumPy's
error model.  Without numba :data:`AVAILABLE` is False and each module falls back to
its NumPy path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

_numba: Any
try:  # pragma: no cover - exercised when numba is installed
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

AVAILABLE: bool = _numba is not None
"""Whether numba is installed (the compiled kernels are used by default then)."""


def njit(fn: Callable[..., Any]) -> Any:
    """``fn`` compiled with the library's options, or ``fn`` itself without numba."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, error_model="numpy")(fn)


def njit_or_none(fn: Callable[..., Any]) -> Any:
    """``fn`` compiled with the library's options, or None without numba (for callers
    that then take a different NumPy path rather than run the loops in Python)."""
    return njit(fn) if _numba is not None else None


def _all_finite_loops(x: Any) -> bool:
    """``np.isfinite(x).all()`` for a 1-D float array, written out for numba."""
    for i in range(x.shape[0]):  # noqa: SIM110 - a loop numba compiles
        if not math.isfinite(x[i]):
            return False
    return True


def _all_finite_numpy(x: Any) -> bool:
    return bool(np.isfinite(x).all())


all_finite: Callable[[Any], bool] = njit(_all_finite_loops) if _numba is not None else _all_finite_numpy
"""Whether every entry of a 1-D float array is finite: one compiled call (≈ 0.2 µs
instead of NumPy's ≈ 1.5 µs for ``isfinite`` + ``all``), NumPy without numba."""
