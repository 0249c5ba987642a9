"""The full-state variant of the bongo-board task policy (thesis §6.2.1).

"We tested the receding horizon controller using both full-state and reduced-state
models of the system."  The reduced variant (the default) plans with the reduced model
of a few features (:mod:`ipcontrol.tasks.bongo.controller`).  This one plans with the linearization
of the *whole* closed loop beneath the task policy (plant + base policy + roller damper)
over one node, restricted to the constraint manifold:

- ``δx`` (tangent coordinates of the loop, ``n``) → ``ξ = Nᵀ δx`` with ``N`` the
  orthonormal basis of the directions that keep the contacts and the rolling
  constraints (``constraint_tangent_basis``, ``r`` of them);
- ``A_ξ = Nᵀ A N``, ``B_ξ = Nᵀ B`` from :func:`~ipcontrol.models.linearize.linearize`
  (centred differences, ``2 (n + m) + 1`` rollouts of one node);
- the RHC takes diagonal state weights, so the plan runs in coordinates
  ``z = T ξ``, ``T = [C; Kᵀ]``: the first rows are the task features' Jacobian ``C`` on
  the manifold (roller, CoM relative to the roller, the pose along the command, their
  rates: the same features and weights as the reduced model), the others an orthonormal
  basis ``K`` of the rest, weighted by ``ridge``.  The cost is the reduced variant's; the
  dynamics are the full loop's.

The state comes from the estimator directly (no observer: every state is measured),
through the same 30 ms low-pass as ``observer="none"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from ipcontrol.cascade.core import LoopBeneath
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.features import FeatureMap
from ipcontrol.models.linearize import linearize
from ipcontrol.systems import PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.systems.fingerprint import combine
from ipcontrol.tasks.bongo.options import BongoOptions
from ipcontrol.tasks.bongo.reference import state_weights

FloatArray = np.ndarray


@dataclass(frozen=True)
class FullStateModel:
    """The full-state task model (module docstring).

    Attributes:
        A, B: ``z' = A z + B u`` per node (r × r, r × m).
        T: ``z = T ξ`` (r × r); basis: ``N`` (n × r), ``ξ = Nᵀ δx``.
        x_ref: the linearization state of the loop.
        features: names of the coordinates (the task features first, then ``rest.i``).
        n_features: how many of the coordinates are task features.
        weights: the diagonal state weights of ``z`` (the features' weights, then ridge).
        interval: node spacing [s].
        build_s: wall time of the linearization [s].
        units: the units of the coordinates ("" for the rest).
        loop_fingerprint: the content hash of the loop linearized.
    """

    A: FloatArray
    B: FloatArray
    T: FloatArray
    basis: FloatArray
    x_ref: SystemState
    features: tuple[str, ...]
    n_features: int
    weights: tuple[float, ...]
    interval: float
    build_s: float
    units: tuple[str, ...] = ()
    loop_fingerprint: str = ""

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def feature_units(self) -> tuple[str, ...]:
        """Units of the coordinates ("" for the rest)."""
        return self.units

    @property
    def fingerprint(self) -> str:
        """Content hash of the model (its matrices, coordinates and weights) and of the
        loop it linearizes (``loop_fingerprint``)."""
        arrays = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (self.A, self.B, self.T, self.basis))
        return combine("full_state", arrays, repr((self.features, self.weights, self.interval)), self.loop_fingerprint)

    @property
    def n_actions(self) -> int:
        return int(self.B.shape[1])

    def coordinates(self, delta: FloatArray) -> FloatArray:
        """``z`` of a tangent offset ``δx`` from the reference (least squares onto the
        manifold's directions)."""
        return np.asarray(self.T @ (self.basis.T @ delta))


def full_state_model(
    system: Any,
    x_ref: SystemState,
    fmap: FeatureMap,
    feature_weights: tuple[float, ...],
    interval: float,
    ridge: float = 1e-4,
    eps: float = 1e-5,
) -> FullStateModel:
    """Linearize ``system`` (the loop beneath the task policy) about ``x_ref`` over one node
    and express it in feature-aligned coordinates (module docstring)."""
    import time

    t0 = time.perf_counter()
    lin = linearize(system, x_ref, interval=interval, eps=eps, constraints=False)
    N = np.asarray(system.constraint_tangent_basis(x_ref))
    r = N.shape[1]
    k = len(fmap.features)
    if len(feature_weights) != k:
        raise InvalidValue(f"full_state_model needs {k} feature weights, got {len(feature_weights)}")
    h = 1e-5
    C = np.column_stack(
        [
            (fmap(system.displace(x_ref, h * N[:, i])) - fmap(system.displace(x_ref, -h * N[:, i]))) / (2 * h)
            for i in range(r)
        ]
    )
    K = scipy.linalg.null_space(C)  # r × (r − k), orthonormal
    if K.shape[1] != r - k:
        raise InvalidValue(
            f"the task features are not independent on the constraint manifold (rank {r - K.shape[1]} < {k})"
        )
    T = np.vstack([C, K.T])
    A = T @ (N.T @ lin.A @ N) @ np.linalg.inv(T)
    B = T @ (N.T @ lin.B)
    names = (*(f.name for f in fmap.features), *(f"rest.{i}" for i in range(r - k)))
    mean = float(np.mean(feature_weights))
    weights = (*map(float, feature_weights), *([ridge * mean] * (r - k)))
    units = (*(f.unit for f in fmap.features), *([""] * (r - k)))
    dt = time.perf_counter() - t0
    return FullStateModel(A, B, T, N, x_ref, names, k, weights, float(interval), dt, units, system.fingerprint())


@dataclass(frozen=True)
class _FeatureList:
    """The feature names and units of a task state (what :func:`state_weights` reads)."""

    features: tuple[str, ...]
    feature_units: tuple[str, ...]
    n_states: int


def full_state_task_model(loop: LoopBeneath, options: BongoOptions) -> FullStateModel:
    """The cascade's builder of ``task_model.task_state=full``: the loop beneath linearized
    at its reference over one node, costed on the task features with the reduced
    variant's weights (:func:`~ipcontrol.tasks.bongo.reference.state_weights`)."""
    fmap = loop.feature_map()
    names, units = tuple(f.name for f in fmap.features), tuple(f.unit for f in fmap.features)
    weights = state_weights(_FeatureList(names, units, len(names)), options)
    return full_state_model(loop.system, loop.reference(), fmap, weights, loop.spec.interval)


@dataclass(frozen=True)
class _ModelView:
    """What the controller's diagnostics read of a task model."""

    features: tuple[str, ...]
    n_actions: int


class FullStateTaskPolicy:
    """The top level of the ``rhc`` cascade with ``task_model.task_state="full"``: the RHC on
    :class:`FullStateModel` (module docstring).

    Args:
        world: the controller's model (the estimated states are on it).
        fsm: the full-state model.
        solver: a :class:`~ipcontrol.policies.rhc.RecedingHorizonController` on
            ``NodeModel(fsm.A, fsm.B, 0, 0)`` with ``fsm.weights``.
        com_offset_x: CoM-estimate offset added to the CoM feature coordinate [m].
        feature_filter_s: the low-pass time constant [s]; control_dt: [s];
            solve_every: ticks between solves.
    """

    name = "rhc_task_full"

    def __init__(
        self,
        world: Any,
        fsm: FullStateModel,
        solver: Any,
        com_offset_x: float = 0.0,
        feature_filter_s: float = 0.03,
        control_dt: float = 0.001,
        solve_every: int = 1,
    ) -> None:
        self.fsm = fsm
        self.solver = solver
        self.model = _ModelView(fsm.features, fsm.n_actions)
        self._plant = PlantSystem(world)
        self._n_internal = int(np.asarray(fsm.x_ref.internal).shape[0])
        self.offset = np.array(
            [com_offset_x if f.startswith("com") and f.endswith(".x") else 0.0 for f in fsm.features]
        )
        self._alpha = 1.0 if feature_filter_s <= 0 else 1.0 - math.exp(-control_dt / feature_filter_s)
        self._elapsed = solve_every * control_dt
        self._every = solve_every
        self._tick = 0
        self._started = False
        self.x_hat = np.zeros(fsm.n_states)
        self.command = np.zeros(fsm.n_actions)
        self.solution: Any = None
        self.bias = 0.0
        self.input_disturbance = np.zeros(fsm.n_actions)
        self.observer = None

    def features(self, state: EstimatedState) -> FloatArray:
        """``z`` of the estimated state (+ the CoM-estimate offset)."""
        ref = self.fsm.x_ref
        d = self._plant.difference(SystemState(state.qpos, state.qvel), ref)
        if self._n_internal:
            d = np.concatenate([d, np.zeros(self._n_internal)])
        return self.fsm.coordinates(d) + self.offset

    def compute(self, state: EstimatedState) -> FloatArray:
        raw = self.features(state)
        if not self._started:
            self.x_hat, self._started = raw, True
        else:
            self.x_hat = self.x_hat + self._alpha * (raw - self.x_hat)
        if self._tick % self._every == 0:
            sol = self.solution = self.solver.solve(self.x_hat, elapsed=self._elapsed)
            self.command = np.asarray(sol.u0, dtype=float)
        self._tick += 1
        return self.command

    def set_command(self, a: FloatArray) -> None:
        raise InvalidValue("the rhc task policy is the top of its cascade and takes no command")
