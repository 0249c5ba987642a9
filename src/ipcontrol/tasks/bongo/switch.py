"""The bongo-board mode-switching controller ``switch`` (thesis §4.11, §6.3.1).

A two-level :class:`~ipcontrol.cascade.Cascade` over the same base pose policy as
``rhc``:

- level 0, the base pose policy with the ``board_tilt`` action basis about the balanced
  reference (:func:`~ipcontrol.tasks.bongo.reference.balanced_reference`);
- level 1, the switching level (:class:`~ipcontrol.policies.switching.SwitchingPolicy`):
  the command ``±a`` (P± = reference ± a·board_tilt), switched when the mirrored
  fixed-body state crosses the decision plane, locked out during the 0.3 s transition.

The level's model is a :class:`~ipcontrol.cascade.ModelSpec` of kind ``"switching"``
whose builder (:func:`~ipcontrol.tasks.bongo.switch_model.switching_model`) is handed
the loop beneath and builds the hybrid model, the viability, the DP and the plane from
it, so a change of the base policy (:meth:`SwitchController.set_options`,
:meth:`SwitchController.set_gain_scale`, ``--set base...``) rebuilds all of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ipcontrol.cascade.core import Cascade, Level, ModelSpec
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.options import from_dict
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.base_pose.policy import BasePosePolicy
from ipcontrol.policies.switching.level import SwitchingPolicy
from ipcontrol.policies.switching.plane import DecisionPlane
from ipcontrol.systems.base import FloatArray
from ipcontrol.tasks.bongo.reference import balanced_reference
from ipcontrol.tasks.bongo.switch_model import SwitchingModel, switching_model
from ipcontrol.tasks.bongo.switch_options import SwitchOptions
from ipcontrol.world.world import World

FEATURES: tuple[str, ...] = ("fixed_body",)
"""The switching level's reduced state: roller, CoM relative to the roller, their rates."""


class SwitchController:
    """Controller ``switch`` (module docstring).

    Args:
        world: the controller's model instance.
        options: the options (default: :class:`SwitchOptions`'s defaults).
        com_offset_x: CoM-estimate offset [m] (added to ``com_rel_roller.x``).
        model_world: the world the models are built on (default: an instance of ``world``).
        cache: model cache of the cascade.
        running_level: build the switching level (False: only its model, e.g. to
            inspect a model that has no decision plane; :func:`build_switching_model`).
    """

    name = "switch"

    def __init__(
        self,
        world: World,
        options: SwitchOptions | None = None,
        com_offset_x: float = 0.0,
        model_world: World | None = None,
        cache: ModelCache | None = None,
        running_level: bool = True,
    ) -> None:
        if not world.has_roller:
            raise InvalidValue(f"the switch controller needs the bongo task (a roller), not {world.task!r}")
        self.world = world
        self.options = options or SwitchOptions()
        self.model_world = world.instance() if model_world is None else model_world
        self.com_offset_x = float(com_offset_x)
        self.reference_qpos = balanced_reference(world)
        self.model_reference_qpos = balanced_reference(self.model_world)
        self.plane: DecisionPlane | None = None  # the running level's (switch.plane)
        self.cascade = Cascade(
            world, self._levels(self.options, running_level), model_world=self.model_world, cache=cache or ModelCache()
        )

    @classmethod
    def from_context(cls, context: ControllerContext) -> SwitchController:
        options = context.options
        if not isinstance(options, SwitchOptions):
            options = from_dict(SwitchOptions, dict(context.config.controller_options))
        return cls(context.world, options, float(context.com_offset[0]), model_world=context.model_world)

    # ------------------------------------------------------------------ the levels
    def _levels(self, opt: SwitchOptions, running_level: bool = True) -> list[Level]:
        running = opt.base_options(self.reference_qpos)
        modelled = opt.base_options(self.model_reference_qpos)

        def make_base(w: World, _m: Any) -> BasePosePolicy:
            return BasePosePolicy(w, running if w is self.world else modelled)

        spec = ModelSpec(
            FEATURES,
            interval=opt.hybrid.flow_dt,
            reference_qpos=tuple(float(x) for x in self.model_reference_qpos),
            kind="switching",
            build=lambda loop: switching_model(loop, opt),
        )
        if not running_level:  # the model alone (the top level's "policy" is its model)
            return [Level("base", make_base), Level("switch", lambda _w, m: m, spec)]
        return [Level("base", make_base), Level("switch", lambda w, m: self._switch_level(opt, w, m), spec)]

    def _switch_level(self, opt: SwitchOptions, w: World, model: SwitchingModel) -> SwitchingPolicy:
        plane = decision_plane(opt, model)
        self.plane = plane
        if plane is None:
            raise InvalidValue(
                f"the switching model has no decision plane: its DP labelled {int(np.isfinite(model.dp.V).sum())} "
                "cells, not both switch and wait (try other dp.* options: ipcontrol switching bongo)"
            )
        fmap = FeatureMap(w, resolve_features(w, list(FEATURES)))
        offset = np.array([self.com_offset_x if n == "com_rel_roller.x" else 0.0 for n in fmap.names])
        sw = opt.switch
        return SwitchingPolicy(
            fmap,
            plane.switch,
            sw.amplitude,
            sw.ramp_s,
            sw.transition_s,
            model.hybrid.mirror,
            offset=offset,
            filter_s=sw.feature_filter_s,
            start_fraction=sw.start_fraction,
        )

    # ------------------------------------------------------------------ re-tuning
    def set_options(self, options: SwitchOptions) -> list[Any]:
        """Re-configure: a change of the base policy rebuilds both levels and the
        switching model of the new loop; any other change rebuilds the switching level.
        Returns the cascade's model requests."""
        old, self.options = self.options, options
        if old == options:
            return []
        first = 0 if old.base != options.base else 1
        return self.cascade.replace_from(first, self._levels(options)[first:])

    def set_gain_scale(self, kp: float, kd: float) -> list[Any]:
        """The base policy's stiffness ×kp and damping ×kd (Fig. 6.5); rebuilds the model."""
        return self.set_options(self.options.with_gain_scale(kp, kd))

    def model_provenance(self) -> list[dict[str, Any]]:
        return self.cascade.provenance()

    # ------------------------------------------------------------------ views
    @property
    def task(self) -> SwitchingPolicy:
        return self.cascade.top  # type: ignore[no-any-return]

    @property
    def switching(self) -> SwitchingModel:
        """The switching level's model as built."""
        return self.cascade.models[-1]  # type: ignore[no-any-return]

    # ------------------------------------------------------------------ the tick
    def compute(self, state: EstimatedState) -> np.ndarray:
        return self.cascade.compute(state)

    def internals(self) -> dict[str, float]:
        t = self.task
        out = {f"x.{n}": float(v) for n, v in zip(t.fmap.names, t.x_hat, strict=True)}
        base = self.cascade.base
        out.update(
            u0=float(t.command[0]),
            side=float(t.side),
            transition_s=float(min(t.tau, t.transition_s)),
            switches=float(t.switches),
            plane_value=float(self.plane.value(t.z)) if self.plane is not None else 0.0,
            base_qp_status=float(base.internal("qp_status")),
            base_fallbacks=float(base.internal("fallbacks")),
        )
        return out


def given_plane(coef: Sequence[float], rho: float, scale: FloatArray) -> DecisionPlane:
    """The plane "switch where ``Σ coef_i x_i / s_i ≤ rho``" (``switch.plane_coef``,
    ``switch.plane_rho``; the sign convention of docs/switching.md's Table 6.1 rows) as
    a :class:`DecisionPlane` (which switches where ``w · x / s ≥ rho``)."""
    return DecisionPlane(-np.asarray(coef, dtype=float), -float(rho), np.asarray(scale, dtype=float))


def decision_plane(opt: SwitchOptions, model: SwitchingModel) -> DecisionPlane | None:
    """The plane the level switches on (``switch.plane``): the DP's SVM plane, or the
    given one in the DP grid's scaled coordinates."""
    sw = opt.switch
    if sw.plane == "given":
        return given_plane(sw.plane_coef, sw.plane_rho, model.half_widths)
    return model.plane


def build_switching_model(world: World, options: SwitchOptions | None = None) -> SwitchingModel:
    """The ``switch`` level's model on ``world``, built through the cascade of the
    controller (as a trial builds it), without the running level."""
    return SwitchController(world, options, running_level=False).cascade.models[-1]  # type: ignore[no-any-return]
