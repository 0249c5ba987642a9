"""Nonlinear task models of the ``rhc`` controller (``--model relinearize|library``).

Both are node-model callables ``(x̂, u) -> NodeModel`` for the receding-horizon
policy's SQP (:class:`~ipcontrol.policies.rhc.RecedingHorizonController`), built on the
model-building closed loop (the base policy on the model world) that the cascade
reduces for the linear model:

- :class:`GridRelinearization` (thesis §4.10: "linearizing the dynamics about each
  predicted future state"): the reduced model relinearized, through
  :class:`~ipcontrol.models.Relinearizer` and its cache, at the full state inflated
  from the predicted reduced state.  A relinearization is a reduction (≈ 2 s: 15
  closed-loop rollouts of one node), so the predicted states are snapped to a grid of
  cells (``cell`` per feature) and each cell's model is built once, when the plan first
  enters it; within a cell the node model is that cell's linearization (a piecewise
  affine model).  ``max_models`` bounds the builds; past it the nearest built cell is
  used.
- :func:`build_library` (§3.6.2): an LWR :class:`~ipcontrol.models.ModelLibrary` of
  reduced models linearized at the reference and at offsets of the roller position and
  of the body's pose along the command axis, blended by
  :func:`~ipcontrol.policies.rhc.library_model`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import ActionBasis
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import FeatureMap
from ipcontrol.models.library import ModelLibrary, Relinearizer
from ipcontrol.models.reduce import Inflation, ReducedModel
from ipcontrol.policies.rhc.model import NodeModel
from ipcontrol.systems.base import System


@dataclass
class BuildStats:
    """Models built by a nonlinear task model (count and wall time [s])."""

    builds: int = 0
    build_s: float = 0.0
    failures: int = 0
    times: list[float] = field(default_factory=list)


class GridRelinearization:
    """Relinearization of the task model at the grid cell of the asked-about state.

    Args:
        system: the model-building closed loop (its input: the task command).
        fmap: the task features; actions: the command basis; interval: node [s].
        base: the linear model at the reference (the cell at the origin).
        cell: per-feature cell size (feature units).
        cache: model cache (shared with the cascade).
        max_models: most cells built; further cells use the nearest built one.
    """

    def __init__(
        self,
        system: System,
        fmap: FeatureMap,
        actions: ActionBasis,
        interval: float,
        base: ReducedModel,
        cell: Sequence[float] | np.ndarray,
        cache: ModelCache | None = None,
        max_models: int = 64,
    ) -> None:
        self.cell = np.asarray(cell, dtype=float)
        if self.cell.shape != (base.n_states,) or not np.all(np.isfinite(self.cell)) or np.any(self.cell <= 0):
            raise InvalidValue(f"cell needs {base.n_states} positive sizes, got {cell!r}")
        self.origin = np.array(base.x_hat_ref, dtype=float)
        self.relinearizer = Relinearizer(system, list(fmap.features), actions, interval, cache=cache)
        self.inflation = Inflation(system, fmap, base.x_ref, tol=1e-9, max_iter=30)
        self.max_models = int(max_models)
        self.models: dict[tuple[int, ...], NodeModel] = {(0,) * base.n_states: NodeModel.from_reduced(base)}
        self.stats = BuildStats()

    def key(self, x: np.ndarray) -> tuple[int, ...]:
        return tuple(int(k) for k in np.round((np.asarray(x, dtype=float) - self.origin) / self.cell))

    def __call__(self, x: np.ndarray, u: np.ndarray) -> NodeModel:
        k = self.key(x)
        hit = self.models.get(k)
        if hit is not None:
            return hit
        if len(self.models) >= self.max_models:
            keys = np.array(list(self.models))
            near = keys[int(np.argmin(np.sum((keys - np.array(k)) ** 2, axis=1)))]
            return self.models[tuple(int(v) for v in near)]
        t0 = time.perf_counter()
        try:
            state, res = self.inflation(self.origin + np.array(k) * self.cell)
            if res > 1e-4:
                raise InvalidValue(f"inflation residual {res:.3g} at cell {k}")
            nm = NodeModel.from_reduced(self.relinearizer.model_at(state))
        except Exception:
            self.stats.failures += 1
            keys = np.array(list(self.models))
            near = keys[int(np.argmin(np.sum((keys - np.array(k)) ** 2, axis=1)))]
            nm = self.models[tuple(int(v) for v in near)]
        dt = time.perf_counter() - t0
        self.stats.builds += 1
        self.stats.build_s += dt
        self.stats.times.append(dt)
        self.models[k] = nm
        return nm


def library_points(base: ReducedModel, offsets: Mapping[int, Sequence[float]]) -> list[np.ndarray]:
    """Reduced states of the library: the reference and, per feature index, each offset."""
    x0 = np.array(base.x_hat_ref, dtype=float)
    pts = []
    for i, offs in offsets.items():
        for o in offs:
            p = x0.copy()
            p[i] += float(o)
            pts.append(p)
    return pts


def build_library(
    system: System,
    fmap: FeatureMap,
    actions: ActionBasis,
    interval: float,
    base: ReducedModel,
    points: Sequence[np.ndarray],
    scale: Sequence[float] | np.ndarray,
    cache: ModelCache | None = None,
) -> tuple[ModelLibrary, BuildStats]:
    """The LWR library: ``base`` plus a model linearized at the inflation of each point."""
    relin = Relinearizer(system, list(fmap.features), actions, interval, cache=cache)
    infl = Inflation(system, fmap, base.x_ref, tol=1e-9, max_iter=30)
    lib = ModelLibrary(scale, threshold=1.0, models=[base])
    stats = BuildStats()
    for p in points:
        t0 = time.perf_counter()
        state, res = infl(p)
        if res > 1e-4:
            raise InvalidValue(f"library point {np.array2string(p, precision=4)}: inflation residual {res:.3g}")
        lib.add(relin.model_at(state))
        dt = time.perf_counter() - t0
        stats.builds += 1
        stats.build_s += dt
        stats.times.append(dt)
    return lib, stats
