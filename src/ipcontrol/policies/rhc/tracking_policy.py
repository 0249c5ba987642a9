"""A cascade level that holds features at a target: the receding-horizon controller over
the reduced model of the loop beneath it, tracking the steady state of the target
(:mod:`ipcontrol.policies.rhc.tracking`; the task policy of the CoM-shift example in
docs/cascade.md)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.features import Feature, FeatureMap, resolve_features
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.policies.rhc.controller import RecedingHorizonController, RHCOptions, RHCSolution
from ipcontrol.policies.rhc.model import NodeModel
from ipcontrol.world.world import World

FloatArray = np.ndarray


class TrackingPolicy:
    """A cascade level that holds features at a target.

    The receding-horizon controller over the single linear node model of ``model``
    (the reduced model of the loop beneath, :meth:`NodeModel.from_reduced`), with the
    steady state of ``target`` as its state and action reference
    (:meth:`RecedingHorizonController.track`); its output, ``u0``, is the command of the
    level beneath.  A :class:`~ipcontrol.cascade.Level` factory builds it from the
    model it is given: ``Level("task", lambda w, m: TrackingPolicy(w, m, {...}), spec)``.

    Args:
        world: the world the features are evaluated on (the controller's model).
        model: the reduced model of the loop beneath.
        target: feature name → value (absolute, the features' units).
        options: the RHC's options (default: ``RHCOptions()``).
        features: the model's features as Feature objects, for features that are not
            built-in (default: its feature names).
        solve_every: re-plan every this many calls (ticks); the command is held between.
        control_dt: the tick [s] (the warm start shifts the plan by
            ``solve_every · control_dt``).
        state_cost, action_cost: full Q and R (default: the diagonal weights of
            ``options``).

    Attributes:
        rhc: the controller; steady: the steady state it tracks; command: the last
        output; x: the last feature values; solution: the last solve.

    Raises:
        UnreachableTarget: the target has no steady state on the model.
    """

    name = "rhc_tracking"

    def __init__(
        self,
        world: World,
        model: ReducedModel,
        target: Mapping[str, float],
        options: RHCOptions | None = None,
        *,
        features: Sequence[str | Feature] | None = None,
        solve_every: int = 1,
        control_dt: float = 0.001,
        state_cost: FloatArray | None = None,
        action_cost: FloatArray | None = None,
    ) -> None:
        if not isinstance(solve_every, int | np.integer) or solve_every < 1:
            raise InvalidValue(f"solve_every must be an integer >= 1, got {solve_every!r}")
        self.model = model
        self.fmap = FeatureMap(world, resolve_features(world, list(features or model.features)))
        if self.fmap.names != model.features:
            raise InvalidValue(f"the features {self.fmap.names} are not the model's {model.features}")
        self.rhc = RecedingHorizonController(
            NodeModel.from_reduced(model), options or RHCOptions(), state_cost=state_cost, action_cost=action_cost
        )
        self.steady = self.rhc.track(dict(target), names=model.features)
        self.command = self.steady.u.copy()
        self.x = self.steady.x.copy()
        self.solution: RHCSolution | None = None
        self._every = int(solve_every)
        self._elapsed = solve_every * float(control_dt)
        self._tick = 0

    def compute(self, state: EstimatedState) -> FloatArray:
        """The command for this tick (re-planned every ``solve_every`` ticks)."""
        if self._tick % self._every == 0:
            self.x = self.fmap.at(state)
            sol = self.solution = self.rhc.solve(self.x, elapsed=self._elapsed)
            self.command = np.asarray(sol.u0, dtype=float)
        self._tick += 1
        return self.command

    def set_command(self, a: FloatArray) -> None:
        raise InvalidValue("a TrackingPolicy is the top of its cascade and takes no command")
