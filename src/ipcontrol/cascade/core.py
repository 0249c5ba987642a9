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
:class:`ModelSpec` of the model it asks for.

The cascade builds every model of every level, whatever its kind, and only from the
loop beneath that level as the cascade closes it (:class:`LoopBeneath`,
:meth:`Cascade.loop_beneath`): the single linear reduced model (``kind="linear"``,
from a :class:`~ipcontrol.models.ModelCache` keyed by content hash), or any other
model a level's :attr:`ModelSpec.build` makes of that loop (relinearized cells, a
model library, a full-state linearization).  After :meth:`Cascade.replace` of level
``i`` the models of levels ``<= i`` are kept and every model above ``i`` is built
again from the new loop; a model can therefore never describe a loop other than the
one beneath its level.  Every request is logged (logger ``ipcontrol.cascade``) and
timed (:attr:`Cascade.builds`); :meth:`Cascade.provenance` lists, per level with a
model, its kind, its content hash and the hash of the loop it was built from.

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
from ipcontrol.models.actions import ActionBasis, resolve_actions
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import Feature, FeatureMap, resolve_features
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.systems import ClosedLoop, PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.world.world import World

LOG = logging.getLogger("ipcontrol.cascade")

PolicyFactory = Callable[[World, Any], Any]
"""``make(world, model)``: a policy built on ``world`` from the model its level asked
for (a :class:`~ipcontrol.models.ReducedModel` for ``kind="linear"``, what
:attr:`ModelSpec.build` returned otherwise; None for a level without a model)."""

ModelBuilder = Callable[["LoopBeneath"], Any]
"""``build(loop)``: a level's model made of the loop beneath it.  The object returned
needs a ``fingerprint`` (a string, or a method returning one): its content hash."""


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
        kind: a name for the kind of model (provenance, logs): ``"linear"`` (the
            single reduced model, built when ``build`` is None) or any other, e.g.
            ``"relinearize"``, ``"library"``, ``"full_state"``.
        build: the builder of a model other than the single linear one
            (:data:`ModelBuilder`); it is handed the loop beneath, nothing else.
    """

    features: tuple[str | Feature, ...]
    actions: tuple[str, ...] = ("command.0",)
    interval: float = 0.2
    reference_qpos: tuple[float, ...] | None = None
    eps: float = 1e-3
    eps_action: float = 1e-3
    kind: str = "linear"
    build: ModelBuilder | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.interval) and self.interval > 0):
            raise InvalidValue(f"model interval must be a positive number of seconds, got {self.interval!r}")
        if not self.features:
            raise InvalidValue("a model needs at least one feature")
        if self.build is None and self.kind != "linear":
            raise InvalidValue(
                f"a model of kind {self.kind!r} needs a builder (ModelSpec.build); only 'linear' has one"
            )


@dataclass(frozen=True)
class LoopBeneath:
    """The model-building closed loop beneath a level, as a :data:`ModelBuilder` gets it.

    Attributes:
        level: the index of the level the model is for.
        system: plant closed by fresh instances of every level below, on the
            model-building world.
        world: the model-building world.
        features: the spec's features resolved on ``world``.
        actions: the spec's actions on the loop's input.
        x_ref: the linearization state (the projected ``reference_qpos``; None: the
            loop's reference state).
        spec: the level's :class:`ModelSpec`.
        cache: the cascade's model cache.
    """

    level: int
    system: PlantSystem | ClosedLoop
    world: World
    features: tuple[Feature, ...]
    actions: ActionBasis
    x_ref: SystemState | None
    spec: ModelSpec
    cache: ModelCache

    def fingerprint(self) -> str:
        """The loop's content hash (its world, every policy's configuration)."""
        return self.system.fingerprint()

    def feature_map(self) -> FeatureMap:
        """The spec's features as a :class:`~ipcontrol.models.FeatureMap` on the world."""
        return FeatureMap(self.world, list(self.features))

    def reference(self) -> SystemState:
        """``x_ref``, or the loop's reference state."""
        return self.system.reference_state() if self.x_ref is None else self.x_ref

    def linear(self) -> ReducedModel:
        """The single linear reduced model of this loop (from the cache)."""
        s = self.spec
        return self.cache.get(
            self.system,
            self.features,
            self.actions,
            x_ref=self.x_ref,
            interval=s.interval,
            eps=s.eps,
            eps_action=s.eps_action,
        )


def model_fingerprint(model: Any) -> str:
    """The content hash of a level's model (``model.fingerprint``, a string or a method)."""
    fp = getattr(model, "fingerprint", None)
    fp = fp() if callable(fp) else fp
    if not isinstance(fp, str):
        raise InvalidValue(f"a level's model needs a fingerprint (its content hash); {type(model).__name__} has none")
    return fp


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
    """A model of a level requested.

    Attributes:
        level: index of the level that receives the model.
        name: its name.
        event: ``"build"`` or ``"hit"`` (a linear model served by the cache).
        build_s: wall time of the request [s].
        key: the model's content hash.
        kind: the model's kind (:attr:`ModelSpec.kind`).
        loop_key: the content hash of the loop it was built from.
    """

    level: int
    name: str
    event: str
    build_s: float
    key: str
    kind: str = "linear"
    loop_key: str = ""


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

    Attributes:
        policies: the running policy of each level.
        models: the model of each level (None where it has none).
        loop_keys: the content hash of the loop each level's model was built from.
        builds: every model request, in order (:class:`BuildEvent`).

    Raises:
        InvalidValue: a level above 0 without a ModelSpec, or fewer than one level.
    """

    world: World
    levels: Sequence[Level]
    model_world: World | None = None
    cache: ModelCache = field(default_factory=ModelCache)
    control_dt: float = 0.001
    policies: list[Any] = field(init=False, default_factory=list)
    models: list[Any] = field(init=False, default_factory=list)
    loop_keys: list[str | None] = field(init=False, default_factory=list)
    builds: list[BuildEvent] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.levels = list(self.levels)
        if not self.levels:
            raise InvalidValue("a cascade needs at least one level (the base policy)")
        for i, lv in enumerate(self.levels):
            self._check_level(i, lv)
        if self.model_world is None:
            self.model_world = self.world.instance()
        self._build_from(0, ())

    @staticmethod
    def _check_level(i: int, lv: Level) -> None:
        if i > 0 and lv.model is None and lv.needs_model:
            raise InvalidValue(f"level {i} ({lv.name!r}) needs a ModelSpec: it plans with the loop beneath it")

    # ------------------------------------------------------------------ building
    def loop_beneath(self, i: int) -> PlantSystem | ClosedLoop:
        """The model-building System of the levels below ``i``: the plant on the
        model world closed by fresh instances of levels ``0 .. i-1`` (each built on
        its level's current model).  Every model of level ``i`` is built of it."""
        if not 0 <= i < len(self.levels):
            raise InvalidValue(f"level index must be in [0, {len(self.levels) - 1}], got {i}")
        assert self.model_world is not None
        system: PlantSystem | ClosedLoop = PlantSystem(self.model_world, self.control_dt)
        for j in range(i):
            system = ClosedLoop(system, self.levels[j].make(self.model_world, self.models[j]))
        return system

    def _build_from(self, first: int, keep: Sequence[ModelSpec | None]) -> None:
        """(Re)build the policies from level ``first`` up and their models.  The loop
        beneath level ``first`` is unchanged: its linear model is served by the cache,
        and a model of another kind is kept when its spec is one of ``keep``; every
        model above it is built again."""
        del self.policies[first:]
        old_model = self.models[first] if first < len(self.models) else None
        old_key = self.loop_keys[first] if first < len(self.loop_keys) else None
        del self.models[first:], self.loop_keys[first:]
        for i in range(first, len(self.levels)):
            lv = self.levels[i]
            spec = lv.model
            key: str | None
            if (
                i == first
                and old_key is not None
                and spec is not None
                and spec.build is not None
                and any(spec is k for k in keep)
            ):
                model, key = old_model, old_key  # the same built model of the same loop beneath
            else:
                model, key = self._model_for(i)
            self.models.append(model)
            self.loop_keys.append(key)
            self.policies.append(lv.make(self.world, model))

    def _model_for(self, i: int) -> tuple[Any, str | None]:
        """The model level ``i`` asks for, built of the loop beneath it, and that loop's hash."""
        lv = self.levels[i]
        spec = lv.model
        if spec is None:
            return None, None
        assert self.model_world is not None
        system = self.loop_beneath(i)
        feats = tuple(resolve_features(self.model_world, list(spec.features)))
        acts = resolve_actions(self.model_world, list(spec.actions), system.input_kind, system.input_size)
        x_ref = None
        if spec.reference_qpos is not None:
            ref = system.reference_state()
            x_ref = system.project(
                SystemState(np.array(spec.reference_qpos), np.zeros(self.model_world.nv), ref.internal)
            )
        loop = LoopBeneath(i, system, self.model_world, feats, acts, x_ref, spec, self.cache)
        loop_key = loop.fingerprint()
        n_before = len(self.cache.log)
        t0 = time.perf_counter()
        model = loop.linear() if spec.build is None else spec.build(loop)
        dt = time.perf_counter() - t0
        key = model_fingerprint(model)
        rec = self.cache.log[n_before] if spec.build is None and len(self.cache.log) > n_before else None
        event = "build" if spec.build is not None else (rec.event if rec is not None else "hit")
        self.builds.append(BuildEvent(i, lv.name, event, dt, key, spec.kind, loop_key))
        if event == "build":
            LOG.info("level %d (%s): built the %s model of %s in %.3f s", i, lv.name, spec.kind, system.name, dt)
        return model, loop_key

    def replace(self, index: int, level: Level) -> list[BuildEvent]:
        """Replace level ``index`` (e.g. re-tuned base-policy gains) and rebuild every
        level above it (policies and models, whatever their kind); the models at and
        below ``index`` are kept.  Returns the model requests this made."""
        self._check_index(index)
        return self.replace_from(index, [level, *self.levels[index + 1 :]])

    def replace_from(self, index: int, levels: Sequence[Level]) -> list[BuildEvent]:
        """Replace the levels from ``index`` on by ``levels`` (their number may differ,
        e.g. a middle level added or removed) and rebuild them (:meth:`replace`)."""
        self._check_index(index)
        if not levels:
            raise InvalidValue("replace_from needs at least one level")
        for j, lv in enumerate(levels):
            self._check_level(index + j, lv)
        n = len(self.builds)
        keep = (self.levels[index].model,)
        self.levels = [*self.levels[:index], *levels]
        self._build_from(index, keep)
        return self.builds[n:]

    def _check_index(self, index: int) -> None:
        if not 0 <= index < len(self.levels):
            raise InvalidValue(f"level index must be in [0, {len(self.levels) - 1}], got {index}")

    def provenance(self) -> list[dict[str, Any]]:
        """One record per level with a model: ``{"level", "name", "kind",
        "fingerprint", "loop_fingerprint"}`` (the model's content hash and that of
        the loop beneath it that it was built from)."""
        out = []
        for i, (lv, model, key) in enumerate(zip(self.levels, self.models, self.loop_keys, strict=True)):
            if lv.model is None or model is None:
                continue
            out.append(
                {
                    "level": i,
                    "name": lv.name,
                    "kind": lv.model.kind,
                    "fingerprint": model_fingerprint(model),
                    "loop_fingerprint": str(key),
                }
            )
        return out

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
