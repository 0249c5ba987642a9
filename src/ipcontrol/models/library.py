"""Nonlinear reduced models (thesis §3.6.2).

- :class:`Relinearizer`: a new reduced linear model at any full state on demand
  (through a :class:`~ipcontrol.models.cache.ModelCache`, so a state seen before is
  not rebuilt).
- :class:`ModelLibrary`: linear models at many reference points, blended by locally
  weighted regression.  Each stored model k is a local affine predictor
  ``f_k(x̂, û) = x̂_next,k + A_k (x̂ − x̂_ref,k) + B_k û``; the blend at x̂ is the
  weighted mean of the local predictors (and of their A, B), with weights
  ``w_k ∝ exp(−½ d_k²) / d_k²``, d_k the distance from x̂ to x̂_ref,k in units of
  the per-feature length ``scale``.  The 1/d² factor makes the blend interpolate:
  at a stored point it returns that point's model exactly.
  :meth:`ModelLibrary.grow` adds, between runs, a model at every candidate state
  where the blend's error ``‖F̂(x) − F̃(x)‖`` (scaled A, B and prediction) exceeds
  the threshold.  Because a candidate that was added has zero error afterwards,
  repeated growth on a fixed set of trials stops adding models after finitely many
  passes (at most one per candidate).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.models.actions import ActionBasis
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import Feature, FeatureMap
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.systems.base import FloatArray, System, SystemState


class Relinearizer:
    """Reduced linear models of one System at any state, on demand (cached).

    Args:
        system, features, actions, interval: as for :func:`~ipcontrol.models.reduce.reduce`.
        cache: the cache to use (a new one by default).
        u_ref: the reference input at every point (default: the system's).
    """

    def __init__(
        self,
        system: System,
        features: Sequence[Feature],
        actions: ActionBasis,
        interval: float = 0.2,
        cache: ModelCache | None = None,
        u_ref: FloatArray | None = None,
        **options: object,
    ) -> None:
        self.system = system
        self.fmap = FeatureMap(system.world, features)
        self.actions = actions
        self.interval = float(interval)
        self.cache = cache if cache is not None else ModelCache()
        self.u_ref = system.reference_input() if u_ref is None else np.asarray(u_ref, dtype=float)
        self.options = options

    def model_at(self, state: SystemState) -> ReducedModel:
        """The reduced model linearized at ``state`` (projected onto the constraints first)."""
        x = self.system.project(state)
        return self.cache.get(
            self.system,
            self.fmap,
            self.actions,
            x,
            self.u_ref,
            self.interval,
            **self.options,  # type: ignore[arg-type]
        )

    def features_of(self, state: SystemState) -> FloatArray:
        return self.fmap(state)


@dataclass(frozen=True)
class Blend:
    """The library's blended model at one reduced state.

    Attributes:
        A, B: blended matrices; prediction: blended ``x̂'`` for ``û`` (zeros unless given).
        weights: normalized weight of each stored model.
    """

    A: FloatArray
    B: FloatArray
    prediction: FloatArray
    weights: FloatArray


class ModelLibrary:
    """Linear reduced models blended by locally weighted regression (see module docstring).

    Args:
        scale: per-feature length of the weighting kernel (feature units).
        threshold: add a model where the blend's scaled error exceeds this.
        models: initial models (e.g. the one at the reference state).
    """

    def __init__(
        self, scale: Sequence[float] | FloatArray, threshold: float, models: Sequence[ReducedModel] = ()
    ) -> None:
        self.scale = np.asarray(scale, dtype=float)
        if self.scale.ndim != 1 or not np.all(np.isfinite(self.scale)) or np.any(self.scale <= 0):
            raise InvalidValue(f"scale must be positive finite numbers, one per feature, got {scale!r}")
        if not (np.isfinite(threshold) and threshold > 0):
            raise InvalidValue(f"threshold must be a positive number, got {threshold!r}")
        self.threshold = float(threshold)
        self.models: list[ReducedModel] = []
        self._stack: tuple[FloatArray, FloatArray] | None = None
        for m in models:
            self.add(m)

    def __len__(self) -> int:
        return len(self.models)

    def add(self, model: ReducedModel) -> None:
        if model.n_states != self.scale.shape[0]:
            raise InvalidValue(f"model has {model.n_states} features, the library {self.scale.shape[0]}")
        if self.models and model.features != self.models[0].features:
            raise InvalidValue(f"model features {model.features} differ from the library's {self.models[0].features}")
        self.models.append(model)
        self._stack = None

    def _stacked(self) -> tuple[FloatArray, FloatArray]:
        """``(x̂_ref (K, n), M (K, n·(n+k+1)))`` with ``M_k = [A_k | B_k | x̂_next,k − A_k x̂_ref,k]``
        flattened: the local predictor is ``M_k [x̂; û; 1]``, linear in the weights (rebuilt
        after :meth:`add`; the models are immutable)."""
        if self._stack is None or self._stack[0].shape[0] != len(self.models):
            ms = self.models
            refs = np.array([m.x_hat_ref for m in ms], dtype=float)
            M = np.array([np.hstack([m.A, m.B, (m.x_hat_next - m.A @ m.x_hat_ref)[:, None]]) for m in ms], dtype=float)
            self._stack = (refs, M.reshape(len(ms), -1))
        return self._stack

    def weights(self, x_hat: FloatArray) -> FloatArray:
        if not self.models:
            raise InvalidValue("the model library is empty")
        x = np.asarray(x_hat, dtype=float)
        d = (x - self._stacked()[0]) / self.scale
        d2 = np.einsum("ki,ki->k", d, d)
        if np.any(d2 < 1e-24):
            w = (d2 < 1e-24).astype(float)
        else:
            logw = -0.5 * d2 - np.log(d2)
            w = np.exp(logw - np.max(logw))
        return w / np.sum(w)  # type: ignore[no-any-return]

    def blend(self, x_hat: FloatArray, u_hat: FloatArray | None = None) -> Blend:
        """The blended model at ``x_hat``."""
        w = self.weights(x_hat)
        x = np.asarray(x_hat, dtype=float)
        k = self.models[0].n_actions
        u = np.zeros(k) if u_hat is None else np.asarray(u_hat, dtype=float)
        n = x.shape[0]
        Mw = (w @ self._stacked()[1]).reshape(n, n + k + 1)  # the blend of [A | B | c]
        A, B = Mw[:, :n], Mw[:, n : n + k]
        # Σ w_k (x̂_next,k + A_k (x̂ − x̂_ref,k) + B_k û) = A x̂ + B û + Σ w_k c_k (weights sum to 1)
        return Blend(A, B, A @ x + B @ u + Mw[:, -1], w)

    def predict(self, x_hat: FloatArray, u_hat: FloatArray | None = None, steps: int = 1) -> FloatArray:
        """Blended rollout of ``steps`` intervals; (steps+1, n̂), row 0 = x_hat."""
        x = np.asarray(x_hat, dtype=float)
        out = [x]
        for _ in range(steps):
            x = self.blend(x, u_hat).prediction
            out.append(x)
        return np.array(out)

    def error(self, model: ReducedModel) -> float:
        """``‖F̂(x) − F̃(x)‖``: scaled Frobenius distance between ``model`` (the true
        linearization at its point) and the blend there (A, B and the prediction)."""
        b = self.blend(model.x_hat_ref)
        s = self.scale
        dA = (model.A - b.A) * s[None, :] / s[:, None]
        dB = (model.B - b.B) / s[:, None]
        dp = (model.x_hat_next - b.prediction) / s
        return float(np.sqrt(np.sum(dA**2) + np.sum(dB**2) + np.sum(dp**2)))

    def grow(self, candidates: Sequence[SystemState], build: Callable[[SystemState], ReducedModel]) -> int:
        """Add a model at every candidate where the current blend's error exceeds the
        threshold (all candidates are judged against the library as it was before
        this call, as between two runs); returns the number added."""
        built = [build(c) for c in candidates]
        if not self.models:
            self.add(built[0])
        new = [m for m in built if self.error(m) > self.threshold]
        for m in new:
            self.add(m)
        return len(new)
