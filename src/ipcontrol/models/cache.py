"""A cache of reduced models keyed by the content hash of everything they depend on.

:meth:`ModelCache.get` computes the key of a reduction (the System's fingerprint --
world parameters of the controller's model, every policy's gains and reference --
the features' code, the action basis, x_ref, u_ref, interval, offsets, costs) *before*
building: an unchanged configuration is served from memory, anything changed builds a
new model.  Every build is logged (``ipcontrol.models.cache`` logger, and
:attr:`ModelCache.log`) with its wall time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ipcontrol.models.actions import ActionBasis
from ipcontrol.models.features import Feature, FeatureMap
from ipcontrol.models.reduce import ReducedModel, _as_offsets, reduce, reduction_key
from ipcontrol.systems.base import FloatArray, System, SystemState

LOG = logging.getLogger("ipcontrol.models.cache")


@dataclass(frozen=True)
class BuildRecord:
    """One cache event.

    Attributes:
        key: the model's content hash.
        event: ``"build"`` or ``"hit"``.
        wall_time: ``time.time()`` of the event [s since the epoch].
        build_s: build duration [s] (0 for a hit).
        system: the System's name.
    """

    key: str
    event: str
    wall_time: float
    build_s: float
    system: str


class ModelCache:
    """In-memory cache of :class:`ReducedModel` by content hash.

    Args:
        max_models: oldest models are dropped beyond this many.
    """

    def __init__(self, max_models: int = 256) -> None:
        self._models: dict[str, ReducedModel] = {}
        self.max_models = int(max_models)
        self.log: list[BuildRecord] = []

    def __len__(self) -> int:
        return len(self._models)

    def __contains__(self, key: str) -> bool:
        return key in self._models

    @property
    def builds(self) -> int:
        return sum(1 for r in self.log if r.event == "build")

    @property
    def hits(self) -> int:
        return sum(1 for r in self.log if r.event == "hit")

    def get(
        self,
        system: System,
        features: Sequence[Feature] | FeatureMap,
        actions: ActionBasis,
        x_ref: SystemState | None = None,
        u_ref: FloatArray | None = None,
        interval: float = 0.2,
        eps: float | Sequence[float] = 1e-3,
        eps_action: float | Sequence[float] = 1e-3,
        omega: float = 1e-9,
        Q: FloatArray | None = None,
        R: FloatArray | None = None,
    ) -> ReducedModel:
        """The reduced model for these inputs: from the cache, or built (and stored)."""
        fmap = features if isinstance(features, FeatureMap) else FeatureMap(system.world, features)
        x0 = system.reference_state() if x_ref is None else x_ref
        u0 = np.asarray(system.reference_input() if u_ref is None else u_ref, dtype=float)
        e_x = _as_offsets(eps, len(fmap), "eps")
        e_u = _as_offsets(eps_action, actions.size, "eps_action")
        key = reduction_key(system, fmap, actions, x0, u0, interval, e_x, e_u, omega, Q, R)
        hit = self._models.get(key)
        if hit is not None:
            self.log.append(BuildRecord(key, "hit", time.time(), 0.0, system.name))
            return hit
        t0 = time.perf_counter()
        model = reduce(system, fmap.features, actions, x0, u0, interval, e_x.tolist(), e_u.tolist(), omega, Q, R)
        dt = time.perf_counter() - t0
        self.log.append(BuildRecord(key, "build", time.time(), dt, system.name))
        LOG.info("built reduced model %s of %s in %.3f s", key[:12], system.name, dt)
        self._models[key] = model
        while len(self._models) > self.max_models:
            self._models.pop(next(iter(self._models)))
        return model

    def clear(self) -> None:
        self._models.clear()
