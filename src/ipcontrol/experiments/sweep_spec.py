"""A sweep file: the runs of a sweep, as grid points and random draws × seeds.

A sweep file is TOML.  Its top-level keys are run options (the options of
``ipcontrol run``, spelled with ``_`` or ``-``: ``task``, ``controller``, ``duration``,
``push``, ...), held fixed; ``seeds`` is a list of seeds (or a count ``n``: seeds
``0..n-1``) crossed with everything else; the controller's options (``run --set``)
are the table ``set`` (``set.gains.Kp = 20``, or a ``[set]`` table)::

    task = "stand"
    controller = "pd"
    duration = 3.0
    seeds = [0, 1, 2, 3]

    [grid]                  # each key a list of values, crossed with the others
    push = ["pelvis:20:1:0.2", "pelvis:-25:1.5:0.2"]
    mass_error = [0.0, 0.1]
    set.gains.Kp = [10, 20]

    [random]                # `draws` draws, each crossed with the grid and the seeds
    draws = 8
    seed = 0                # of the draws (the trials' own seeds are `seeds`)
    com_offset = {uniform = [-0.01, 0.01]}
    umbilical = {choice = [0, 10, 20]}

    [sweep]                 # what each run's folder holds (SweepOptions)
    trace = true
    run_plots = false

    [plot]                  # axes of the envelope plot (default: the first two swept keys)
    x = "push"
    y = "mass_error"

A value of a repeatable run option (``push``, ``hold``, ``delay``, ``zero_offset``) is
one string or a list of them (in ``[grid]``: each value is one run's string or list).
Random distributions: ``uniform = [lo, hi]``, ``loguniform = [lo, hi]`` (0 < lo),
``integers = [lo, hi]`` (both included) and ``choice = [v, ...]``.

:func:`load_spec` parses and checks the file's shape (every error names the key);
:func:`expand` lists its points, one per run, in a fixed order.  Turning a point into a
trial configuration is the command line's (``ipcontrol.cli.sweep``), which reads each
point exactly as ``ipcontrol run`` reads its options.
"""

from __future__ import annotations

import itertools
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.options import OptionGroup, from_dict, option

__all__ = [
    "DISTRIBUTIONS",
    "Point",
    "SweepOptions",
    "SweepSpec",
    "expand",
    "load_spec",
    "parse_spec",
]

DISTRIBUTIONS: tuple[str, ...] = ("uniform", "loguniform", "integers", "choice")
"""The distributions of a ``[random]`` key."""

_SECTIONS = ("grid", "random", "sweep", "plot")
_MAX_RUNS = 100_000


@dataclass(frozen=True)
class SweepOptions(OptionGroup):
    """What each run's folder holds (the ``[sweep]`` table)."""

    trace: bool = option(True, "write each run's trace.parquet (about 3 MB per simulated second)")
    run_plots: bool = option(False, "write each run's plots/*.png (the sweep's own plots are always drawn)")


@dataclass(frozen=True)
class Point:
    """One run of a sweep.

    Attributes:
        run_id: the run's name (its folder ``runs/<run_id>``), unique in the sweep.
        options: every run option of this run (the fixed ones, the grid's, the draw's),
            ``set`` keys as ``set.<dotted key>``, in the file's order.
        seed: the trial's seed.
        swept: the values of the swept keys only (grid and random).
    """

    run_id: str
    options: dict[str, Any]
    seed: int
    swept: dict[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring)."""

    fixed: dict[str, Any]
    seeds: tuple[int, ...]
    grid: dict[str, list[Any]]
    random: dict[str, tuple[str, list[Any]]]
    draws: int = 0
    random_seed: int = 0
    options: SweepOptions = field(default_factory=SweepOptions)
    plot_axes: tuple[str, ...] = ()
    source: str = "<sweep>"
    base_dir: str = "."

    @property
    def swept_keys(self) -> tuple[str, ...]:
        """The grid's keys then the random ones."""
        return (*self.grid, *self.random)

    @property
    def n_runs(self) -> int:
        """How many runs :func:`expand` lists."""
        n = len(self.seeds) * max(1, self.draws if self.random else 1)
        for values in self.grid.values():
            n *= len(values)
        return n


def _err(source: str, key: str, message: str) -> InvalidValue:
    return InvalidValue(f"{source}: {key}: {message}")


def _flatten_set(source: str, prefix: str, table: Mapping[str, Any], out: dict[str, Any]) -> None:
    """``set`` tables to ``set.<dotted key>`` leaves."""
    for key, value in table.items():
        dotted = f"{prefix}.{key}"
        if isinstance(value, dict) and not _is_distribution(value):
            if not value:
                raise _err(source, dotted, "an empty table")
            _flatten_set(source, dotted, value, out)
        else:
            out[dotted] = value


def _is_distribution(value: Mapping[str, Any]) -> bool:
    return len(value) == 1 and next(iter(value)) in DISTRIBUTIONS


def _keys(source: str, where: str, table: Any) -> dict[str, Any]:
    """A table's run options: ``-`` spelled ``_``, ``set`` tables flattened."""
    if not isinstance(table, dict):
        raise _err(source, where.rstrip(".") or "<top level>", f"expected a table, got {type(table).__name__}")
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = key.replace("-", "_")
        if name == "set":
            if not isinstance(value, dict):
                raise _err(source, f"{where}{name}", "expected a table of controller options (set.KEY = VALUE)")
            if not value:
                raise _err(source, f"{where}{name}", "an empty table")
            _flatten_set(source, "set", value, out)
        elif name in out:
            raise _err(source, f"{where}{name}", "given twice")
        else:
            out[name] = value
    return out


def _seeds(source: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if not 1 <= value <= _MAX_RUNS:
            raise _err(source, "seeds", f"a count of seeds must be in [1, {_MAX_RUNS}], got {value}")
        return tuple(range(value))
    if not isinstance(value, list) or not value:
        raise _err(source, "seeds", f"expected a non-empty list of seeds or a count, got {value!r}")
    for s in value:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise _err(source, "seeds", f"each seed must be a non-negative integer, got {s!r}")
    if len(set(value)) != len(value):
        raise _err(source, "seeds", f"a seed is given twice: {value}")
    return tuple(value)


def _distribution(source: str, key: str, value: Any) -> tuple[str, list[Any]]:
    where = f"random.{key}"
    if not isinstance(value, dict) or len(value) != 1:
        raise _err(source, where, f"expected one of {{{' | '.join(f'{d} = [...]' for d in DISTRIBUTIONS)}}}")
    ((kind, args),) = value.items()
    if kind not in DISTRIBUTIONS:
        raise _err(source, where, f"unknown distribution {kind!r}; valid choices: {', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        raise _err(source, where, f"{kind}: expected a non-empty list, got {args!r}")
    if kind == "choice":
        return kind, list(args)
    if len(args) != 2 or not all(_is_number(a) for a in args):
        raise _err(source, where, f"{kind}: expected [lo, hi] (two numbers), got {args!r}")
    lo, hi = args
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise _err(source, where, f"{kind}: expected finite lo <= hi, got {args!r}")
    if kind == "loguniform" and lo <= 0:
        raise _err(source, where, f"loguniform: lo must be positive, got {lo!r}")
    if kind == "integers" and not all(isinstance(a, int) for a in args):
        raise _err(source, where, f"integers: lo and hi must be integers, got {args!r}")
    return kind, [lo, hi]


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _nonneg_int(source: str, key: str, value: Any, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= hi:
        raise _err(source, key, f"expected an integer in [0, {hi}], got {value!r}")
    return value


def parse_spec(data: Mapping[str, Any], source: str = "<sweep>", base_dir: str = ".") -> SweepSpec:
    """A sweep from the parsed TOML ``data`` (the shape is checked; the run options'
    values are checked when the runs are built).

    Raises:
        InvalidValue: a malformed table, list or distribution (the message names the key).
        InvalidOption: a bad ``[sweep]`` option.
    """
    top = {k: v for k, v in data.items() if k not in _SECTIONS}
    fixed = _keys(source, "", top)
    seeds = _seeds(source, fixed.pop("seeds")) if "seeds" in fixed else None
    if "seed" in fixed:
        if seeds is not None:
            raise _err(source, "seed", "give either seed or seeds, not both")
        seeds = (_nonneg_int(source, "seed", fixed.pop("seed"), 2**63 - 1),)
    grid_raw = _keys(source, "grid.", data.get("grid", {}))
    grid: dict[str, list[Any]] = {}
    for key, values in grid_raw.items():
        if key in ("seed", "seeds"):
            raise _err(source, f"grid.{key}", "the seeds are the top-level list 'seeds'")
        if not isinstance(values, list) or not values:
            raise _err(source, f"grid.{key}", f"expected a non-empty list of values, got {values!r}")
        if any(values.count(v) > 1 for v in values):
            raise _err(source, f"grid.{key}", f"a value is given twice: {values!r}")
        grid[key] = values
    random_table = _keys(source, "random.", data.get("random", {}))
    draws = _nonneg_int(source, "random.draws", random_table.pop("draws", 0), _MAX_RUNS)
    random_seed = _nonneg_int(source, "random.seed", random_table.pop("seed", 0), 2**32 - 1)
    random = {k: _distribution(source, k, v) for k, v in random_table.items()}
    if random and draws == 0:
        raise _err(source, "random.draws", "give the number of draws (random.draws = N, N >= 1)")
    if draws and not random:
        raise _err(source, "random", "random.draws is given but no key to draw")
    for key in random:
        if key in ("seed", "seeds"):
            raise _err(source, f"random.{key}", "the seeds are the top-level list 'seeds'")
    for a, b, name in ((fixed, grid, "grid"), (fixed, random, "random"), (grid, random, "random")):
        both = sorted(set(a) & set(b))
        if both:
            raise _err(source, f"{name}.{both[0]}", "is given in two places (top level, [grid], [random])")
    sweep_table = data.get("sweep", {})
    if not isinstance(sweep_table, dict):
        raise _err(source, "sweep", "expected a table")
    options = from_dict(SweepOptions, sweep_table, prefix="sweep")
    plot = data.get("plot", {})
    if not isinstance(plot, dict) or set(plot) - {"x", "y"}:
        raise _err(source, "plot", "expected a table with the keys x and y (swept keys)")
    axes = tuple(str(plot[k]).replace("-", "_") for k in ("x", "y") if k in plot)
    swept = (*grid, *random)
    for axis in axes:
        if axis not in swept:
            raise _err(source, "plot", f"{axis!r} is not a swept key; swept keys: {', '.join(swept) or 'none'}")
    spec = SweepSpec(
        fixed=fixed,
        seeds=seeds if seeds is not None else (0,),
        grid=grid,
        random=random,
        draws=draws,
        random_seed=random_seed,
        options=options,
        plot_axes=axes,
        source=source,
        base_dir=base_dir,
    )
    if spec.n_runs > _MAX_RUNS:
        raise _err(source, "grid", f"{spec.n_runs} runs; at most {_MAX_RUNS} per sweep")
    return spec


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and parse a sweep file (:func:`parse_spec`).

    Raises:
        InvalidValue: the file cannot be read, is not TOML, or is malformed.
    """
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise InvalidValue(f"cannot read the sweep file {str(p)!r}: {reason}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InvalidValue(f"{p}: not a valid TOML file: {err}") from None
    return parse_spec(data, source=str(p), base_dir=str(p.parent))


def _draw(rng: np.random.Generator, kind: str, args: Sequence[Any]) -> Any:
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    if kind == "integers":
        return int(rng.integers(args[0], args[1], endpoint=True))
    return args[int(rng.integers(len(args)))]


def draws(spec: SweepSpec) -> list[dict[str, Any]]:
    """The random draws (one dict per draw; ``[{}]`` without ``[random]``), seeded by
    ``random.seed``: the same file gives the same draws."""
    if not spec.random:
        return [{}]
    rng = np.random.default_rng(spec.random_seed)
    return [{k: _draw(rng, kind, args) for k, (kind, args) in spec.random.items()} for _ in range(spec.draws)]


def expand(spec: SweepSpec) -> list[Point]:
    """Every run of the sweep: grid points (the last key varying fastest) × draws ×
    seeds, in that order; run ids ``0000``, ``0001``, ... (wider for more runs)."""
    grid_points: Iterable[tuple[Any, ...]] = itertools.product(*spec.grid.values())
    width = max(4, len(str(spec.n_runs - 1)))
    out: list[Point] = []
    all_draws = draws(spec)
    for values in grid_points:
        g = dict(zip(spec.grid, values, strict=True))
        for d in all_draws:
            for seed in spec.seeds:
                swept = {**g, **d}
                out.append(Point(f"{len(out):0{width}d}", {**spec.fixed, **swept}, seed, swept))
    return out
