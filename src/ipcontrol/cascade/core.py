"""The cascade of Informed Priority Control (thesis §4.5, eq. 4.1, Figs. 4.4-4.6).

A :class:`Cascade` stacks policies bottom-up.  Level 0 (the base policy) maps the
state and its command to actuator torques; every level above receives, at
configuration time, the automatically built reduced model of the closed loop
beneath it (``f_i(x, a_i) = f_{i-1}(x, P_{i-1}(x, a_i))``, with that loop's reduced
constraints and costs: :class:`~ipcontrol.models.ReducedModel`), and its output is
the command of the level beneath.

Each level is described by a :class:`Level`: a factory ``make(world, model)`` that
builds the policy on a world (the cascade builds it twice: the instance that runs
in the control loop, on the controller's model, and the instance closed inside
the model-building System, on the model-building world -- they differ only where
the mass errors of ``--mass-error-scope models`` say so), and the
:class:`ModelSpec` of the model it asks for.  Models come from a
:class:`~ipcontrol.models.ModelCache` keyed by content hash: after
:meth:`Cascade.replace` of level ``i``, the models of levels ``<= i`` are cache
hits and exactly those above ``i`` are rebuilt; every build is logged (logger
``ipcontrol.cascade``) and timed (:attr:`Cascade.builds`).

Policy internal state (``internal_state()``/``set_internal_state()``) is part of the
closed loop's :class:`~ipcontrol.systems.SystemState` (Fig. 4.5), so the models above
are built from rollouts that carry it.

Per control tick :meth:`Cascade.compute` runs top-down: the top level's command is
set on the level beneath, whose output is set on the one beneath it, ..., and the
base policy returns the torques.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.actions import resolve_actions
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import Feature, resolve_features
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.systems import ClosedLoop, PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.world.world import World

LOG = logging.getLogger("ipcontrol.cascade")

PolicyFactory = Callable[[World, ReducedModel | None], Any]
"""``make(world, model)``: a policy built on ``world`` from the model of the loop
beneath it (None for the base level)."""


@dataclass(frozen=True)
class ModelSpec:
    """The model a level asks for (of the closed loop beneath it).

    Attributes:
        features: feature or feature-set names (:data:`~ipcontrol.models.FEATURE_SETS`)
            or :class:`~ipcontrol.models.Feature` objects.
        actions: action names of the loop beneath (default: its first command
            coordinate, ``command.0``).
        interval: model time step [s].
        reference_qpos: full reference pose (None: the loop's reference state).
        eps, eps_action: finite-difference offsets of the reduction.
    """

    features: tuple[str | Feature, ...]
    actions: tuple[str, ...] = ("command.0",)
    interval: float = 0.2
    reference_qpos: tuple[float, ...] | None = None
    eps: float = 1e-3
    eps_action: float = 1e-3

    def __post_init__(self) -> None:
        if not (np.isfinite(self.interval) and self.interval > 0):
            raise InvalidValue(f"model interval must be a positive number of seconds, got {self.interval!r}")
        if not self.features:
            raise InvalidValue("a model needs at least one feature")


@dataclass(frozen=True)
class Level:
    """One level of a cascade.

    Attributes:
        name: a label (logs, errors).
        make: the policy factory (:data:`PolicyFactory`).  A policy below the top
            needs ``set_command``, ``compute`` (returning the input of the loop
            beneath) and ``command`` or ``command_at`` (:class:`~ipcontrol.systems.ClosedLoop`).
        model: the model this level is given (required above level 0 unless
            ``needs_model`` is False; None at level 0).
        needs_model: False for a level above 0 that plans nothing and so asks for no
            model (e.g. a fixed feedback such as :class:`~ipcontrol.policies.damping.RateDamper`;
            its factory gets None); the levels above it are still given the model of
            the loop closed by it.
    """

    name: str
    make: PolicyFactory
    model: ModelSpec | None = None
    needs_model: bool = True


@dataclass(frozen=True)
class BuildEvent:
    """A model of a level requested from the cache.

    Attributes:
        level: index of the level that receives the model.
        name: its name.
        event: ``"build"`` or ``"hit"``.
        build_s: wall time of the request [s].
        key: the model's content hash.
    """

    level: int
    name: str
    event: str
    build_s: float
    key: str


@dataclass
class Cascade:
    """Policies stacked bottom-up (module docstring).

    Args:
        world: the controller's model instance (the running policies are built on it).
        levels: level 0 first (the base policy), the task policy last.
        model_world: the world the models are built on (default: an independent
            instance of ``world``).
        cache: the model cache (shared between cascades to reuse models).
        control_dt: control period of the model-building closed loops [s].

    Raises:
        InvalidValue: a level above 0 without a ModelSpec, or fewer than one level.
    """

    world: World
    levels: Sequence[Level]
    model_world: World | None = None
    cache: ModelCache = field(default_factory=ModelCache)
    control_dt: float = 0.001
    policies: list[Any] = field(init=False, default_factory=list)
    models: list[ReducedModel | None] = field(init=False, default_factory=list)
    builds: list[BuildEvent] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.levels = list(self.levels)
        if not self.levels:
            raise InvalidValue("a cascade needs at least one level (the base policy)")
        for i, lv in enumerate(self.levels):
            if i > 0 and lv.model is None and lv.needs_model:
                raise InvalidValue(f"level {i} ({lv.name!r}) needs a ModelSpec: it plans with the loop beneath it")
        if self.model_world is None:
            self.model_world = self.world.instance()
        self._build_from(0)

    # ------------------------------------------------------------------ building
    def _build_from(self, first: int) -> None:
        """(Re)build the policies from level ``first`` up and request their models."""
        assert self.model_world is not None
        del self.policies[first:], self.models[first:]
        system: PlantSystem | ClosedLoop = PlantSystem(self.model_world, self.control_dt)
        # the model-building closed loop of the levels below ``first`` (fresh policy instances)
        for i, lv in enumerate(self.levels):
            model = self.models[i] if i < first else self._model_for(i, system)
            if i >= first:
                self.models.append(model)
                self.policies.append(lv.make(self.world, model))
            if i + 1 < len(self.levels):
                system = ClosedLoop(system, lv.make(self.model_world, model))

    def _model_for(self, i: int, system: PlantSystem | ClosedLoop) -> ReducedModel | None:
        lv = self.levels[i]
        spec = lv.model
        if spec is None:
            return None
        assert self.model_world is not None
        feats = resolve_features(self.model_world, list(spec.features))
        acts = resolve_actions(self.model_world, list(spec.actions), system.input_kind, system.input_size)
        x_ref = None
        if spec.reference_qpos is not None:
            ref = system.reference_state()
            x_ref = system.project(
                SystemState(np.array(spec.reference_qpos), np.zeros(self.model_world.nv), ref.internal)
            )
        n_before = len(self.cache.log)
        t0 = time.perf_counter()
        model = self.cache.get(
            system, feats, acts, x_ref=x_ref, interval=spec.interval, eps=spec.eps, eps_action=spec.eps_action
        )
        dt = time.perf_counter() - t0
        rec = self.cache.log[n_before] if len(self.cache.log) > n_before else None
        event = rec.event if rec is not None else "hit"
        self.builds.append(BuildEvent(i, lv.name, event, dt, model.fingerprint))
        if event == "build":
            LOG.info("level %d (%s): built the model of %s in %.3f s", i, lv.name, system.name, dt)
        return model

    def replace(self, index: int, level: Level) -> list[BuildEvent]:
        """Replace level ``index`` (e.g. re-tuned base-policy gains) and rebuild the
        levels above it; returns the model requests this made (builds above
        ``index`` -- the models at and below it are unchanged)."""
        if not 0 <= index < len(self.levels):
            raise InvalidValue(f"level index must be in [0, {len(self.levels) - 1}], got {index}")
        if index > 0 and level.model is None and level.needs_model:
            raise InvalidValue(f"level {index} ({level.name!r}) needs a ModelSpec")
        n = len(self.builds)
        self.levels[index] = level  # type: ignore[index]
        self._build_from(index)
        return self.builds[n:]

    # ------------------------------------------------------------------ running
    @property
    def top(self) -> Any:
        """The task policy (the highest level's running instance)."""
        return self.policies[-1]

    @property
    def base(self) -> Any:
        """The base policy (level 0's running instance)."""
        return self.policies[0]

    def compute(self, state: EstimatedState) -> np.ndarray:
        """Torques for this tick: every level once, top-down."""
        policies = self.policies
        cmd = policies[-1].compute(state)
        for p in policies[-2::-1]:
            p.set_command(cmd)
            cmd = p.compute(state)
        return np.asarray(cmd, dtype=float)
