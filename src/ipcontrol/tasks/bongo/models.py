"""Nonlinear task models of the ``rhc`` controller (``task_model.kind=relinearize|library``).

Both are node-model callables ``(x̂, u) -> NodeModel`` for the receding-horizon
policy's SQP (:class:`~ipcontrol.policies.rhc.RecedingHorizonController`), built by the
cascade's model builders (:func:`relinearized_model`, :func:`library_task_model`) of the
loop beneath the task policy that the cascade hands them (:class:`~ipcontrol.cascade.LoopBeneath`),
the same loop whose linear model is their reference cell:

- :class:`GridRelinearization` (thesis §4.10: "linearizing the dynamics about each
  predicted future state"): the reduced model relinearized, through
  :class:`~ipcontrol.models.Relinearizer` and its cache, at the full state inflated
  from the predicted reduced state.  A relinearization is a reduction (≈ 0.6 s: 15
  closed-loop rollouts of one node), so the predicted states are snapped to a grid of
  cells (``cell`` per feature) and each cell's model is built once, when the plan first
  enters it; within a cell the node model is that cell's linearization (a piecewise
  affine model).  ``max_models`` bounds the builds; past it the nearest built cell is
  used.  The cells are confined to a box about the reference and a cell model whose
  spectral radius is far above the reference's is rejected (the cause of the daqp
  exit −5 that unconfined cells cause: docs/rhc.md, "Nonlinear task models").
- :func:`build_library` (§3.6.2): an LWR :class:`~ipcontrol.models.ModelLibrary` of
  reduced models linearized at the reference and at offsets of the roller position and
  of the body's pose along the command axis, blended by
  :func:`~ipcontrol.policies.rhc.library_model`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ipcontrol.cascade.core import LoopBeneath
from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import ActionBasis
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import FeatureMap
from ipcontrol.models.library import ModelLibrary, Relinearizer
from ipcontrol.models.reduce import Inflation, ReducedModel
from ipcontrol.policies.rhc.model import NodeModel, library_model
from ipcontrol.systems.base import System
from ipcontrol.systems.fingerprint import combine
from ipcontrol.tasks.bongo.options import BongoOptions
from ipcontrol.tasks.bongo.reference import state_weights

LIBRARY_OFFSETS: dict[str, tuple[float, ...]] = {"roller.x": (-0.03, 0.03), "pose.board_tilt": (-0.1, 0.1)}
"""``task_model.kind=library``: the library's models are linearized at the reference and at
these offsets of the named features (board/roller states, §3.6.2)."""


@dataclass
class BuildStats:
    """Models built by a nonlinear task model: ``builds`` accepted, ``failures`` failed or
    rejected; ``build_s`` and ``times`` [s] cover both."""

    builds: int = 0
    build_s: float = 0.0
    failures: int = 0
    times: list[float] = field(default_factory=list)


class GridRelinearization:
    """Relinearization of the task model at the grid cell of the asked-about state.

    The cells are confined to a box of ``span`` cells either side of the reference per
    feature: a state outside it (an open-loop rollout of the unstable task model leaves
    any region quickly) gets the model of the nearest cell inside the box — the affine
    model extrapolated, as the single linear model is everywhere.  A built model is
    accepted only if its largest eigenvalue modulus is at most ``max_radius_ratio`` times
    the reference model's: past the region where the model-building loop stays upright
    (the CoM ≈ 25 cm off the roller) the inflated state is physically meaningless and its
    "linearization" grows ×770–2800 per node, which made the condensed QP's Hessian
    numerically indefinite (cond > 1e16, daqp exit −5).  A rejected cell or a failed
    inflation falls back to the nearest accepted cell (``stats.failures``); such
    fallbacks do not count towards ``max_models``.

    Args:
        system: the model-building closed loop (its input: the task command).
        fmap: the task features; actions: the command basis; interval: node [s].
        base: the linear model at the reference (the cell at the origin).
        cell: per-feature cell size (feature units).
        cache: model cache (shared with the cascade).
        max_models: most cells built; further cells use the nearest built one.
        span: cells either side of the reference per feature (one integer or one per
            feature).
        max_radius_ratio: the largest accepted ratio of a cell model's spectral radius
            to the reference model's.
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
        span: int | Sequence[int] = 6,
        max_radius_ratio: float = 1.5,
    ) -> None:
        n = base.n_states
        self.cell = np.asarray(cell, dtype=float)
        if self.cell.shape != (n,) or not np.all(np.isfinite(self.cell)) or np.any(self.cell <= 0):
            raise InvalidValue(f"cell needs {n} positive sizes, got {cell!r}")
        sp = np.broadcast_to(np.asarray(span), (n,)) if np.ndim(span) == 0 else np.asarray(span)
        if sp.shape != (n,) or not all(float(s).is_integer() and s >= 0 for s in sp):
            raise InvalidValue(f"span needs one or {n} integers >= 0 (cells either side), got {span!r}")
        self.span = sp.astype(int)
        if not (np.isfinite(max_radius_ratio) and max_radius_ratio >= 1.0):
            raise InvalidValue(f"max_radius_ratio must be a number >= 1, got {max_radius_ratio!r}")
        if not (isinstance(max_models, (int, np.integer)) and max_models >= 1):
            raise InvalidValue(f"max_models must be an integer >= 1, got {max_models!r}")
        self.base = base
        self.system = system
        self.origin = np.array(base.x_hat_ref, dtype=float)
        self.relinearizer = Relinearizer(system, list(fmap.features), actions, interval, cache=cache)
        self.inflation = Inflation(system, fmap, base.x_ref, tol=1e-9, max_iter=30)
        self.max_models = int(max_models)
        self.base_radius = spectral_radius(base.A)
        self.max_radius = float(max_radius_ratio) * self.base_radius
        self.models: dict[tuple[int, ...], NodeModel] = {(0,) * n: NodeModel.from_reduced(base)}
        """The accepted cell models (built at the cell centre)."""
        self.aliases: dict[tuple[int, ...], tuple[int, ...]] = {}
        """Cells whose build failed or was rejected → the accepted cell used instead."""
        self.rejected: dict[tuple[int, ...], str] = {}
        """Why each failed cell failed."""
        self.stats = BuildStats()

    @property
    def fingerprint(self) -> str:
        """Content hash of what the cells are built from: the reference model, the loop,
        the grid and its limits (the cells themselves are built while the trial runs)."""
        cfg = np.concatenate([self.cell, self.span, [self.max_models, self.max_radius]])
        return combine("relinearize", self.base.fingerprint, self.system.fingerprint(), cfg.tobytes())

    def key(self, x: np.ndarray) -> tuple[int, ...]:
        """The cell of ``x`` (clipped to the box of ``span`` cells)."""
        k = np.round((np.asarray(x, dtype=float) - self.origin) / self.cell)
        k = np.clip(np.nan_to_num(k, nan=0.0), -self.span, self.span)
        return tuple(int(v) for v in k)

    def _nearest(self, k: tuple[int, ...]) -> tuple[int, ...]:
        keys = np.array(list(self.models))
        near = keys[int(np.argmin(np.sum((keys - np.array(k)) ** 2, axis=1)))]
        return tuple(int(v) for v in near)

    def __call__(self, x: np.ndarray, u: np.ndarray) -> NodeModel:
        k = self.key(x)
        hit = self.models.get(k)
        if hit is not None:
            return hit
        alias = self.aliases.get(k)
        if alias is not None:
            return self.models[alias]
        if len(self.models) >= self.max_models:
            return self.models[self._nearest(k)]
        return self.build(k)

    def build(self, k: tuple[int, ...]) -> NodeModel:
        """Build (or reject) the model of cell ``k``; returns the model used for it."""
        t0 = time.perf_counter()
        try:
            state, res = self.inflation(self.origin + np.array(k) * self.cell)
            if res > 1e-4:
                raise InvalidValue(f"inflation residual {res:.3g} at cell {k}")
            nm = NodeModel.from_reduced(self.relinearizer.model_at(state))
            rho = spectral_radius(nm.A)
            if rho > self.max_radius:
                raise InvalidValue(
                    f"cell {k}: spectral radius {rho:.4g} > {self.max_radius:.4g} "
                    f"(max_radius_ratio × the reference's {self.base_radius:.4g})"
                )
        except Exception as exc:  # a cell that cannot be built is not an error of the loop
            self.stats.failures += 1
            self.rejected[k] = f"{type(exc).__name__}: {exc}"
            near = self._nearest(k)
            self.aliases[k] = near
            nm = self.models[near]
        else:
            self.stats.builds += 1
            self.models[k] = nm
        dt = time.perf_counter() - t0
        self.stats.build_s += dt
        self.stats.times.append(dt)
        return nm


def spectral_radius(A: np.ndarray) -> float:
    """Largest eigenvalue modulus of ``A``."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(A, dtype=float)))))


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


@dataclass
class LibraryTaskModel:
    """The LWR library task model (``task_model.kind=library``).

    Attributes:
        base: the linear model at the reference (the library's first model).
        library: the :class:`~ipcontrol.models.ModelLibrary`.
        stats: its builds.
        node_model: the library as a node-model callable
            (:func:`~ipcontrol.policies.rhc.library_model`).
    """

    base: ReducedModel
    library: ModelLibrary
    stats: BuildStats
    node_model: Any

    @property
    def fingerprint(self) -> str:
        """Content hash of the library: its models and blend scale."""
        parts = [m.fingerprint for m in self.library.models]
        return combine("library", *parts, np.asarray(self.library.scale, dtype=float).tobytes())


def _scales(base: ReducedModel, options: BongoOptions) -> np.ndarray:
    """Per-feature state scale ``1/√q`` of the task cost (cell sizes, blend widths)."""
    return np.array([1.0 / math.sqrt(q) for q in state_weights(base, options)])


def relinearized_model(loop: LoopBeneath, options: BongoOptions) -> GridRelinearization:
    """The cascade's builder of ``task_model.kind=relinearize``: the grid of
    relinearizations of the loop beneath, its reference cell the loop's linear model."""
    base = loop.linear()
    cell = options.task_model.relinearize_cell * _scales(base, options)
    return GridRelinearization(
        loop.system, loop.feature_map(), loop.actions, loop.spec.interval, base, cell, cache=loop.cache
    )


def library_task_model(loop: LoopBeneath, options: BongoOptions) -> LibraryTaskModel:
    """The cascade's builder of ``task_model.kind=library``: the loop's linear model
    plus models linearized at :data:`LIBRARY_OFFSETS` of the reference."""
    base = loop.linear()
    offsets = {base.features.index(f): o for f, o in LIBRARY_OFFSETS.items() if f in base.features}
    points = library_points(base, offsets)
    lib, stats = build_library(
        loop.system,
        loop.feature_map(),
        loop.actions,
        loop.spec.interval,
        base,
        points,
        _scales(base, options),
        cache=loop.cache,
    )
    return LibraryTaskModel(base, lib, stats, library_model(lib))
