"""The top level of the bongo-board cascade: the receding-horizon policy on the task model.

Per tick it evaluates the task features on the controller's estimate (plus the
configured CoM-estimate offset), passes them through the offset-free observer
(:mod:`ipcontrol.tasks.bongo.observer`; ``observer.kind=none``: a first-order low-pass),
solves its horizon every ``rhc.solve_every`` ticks (warm-started) and returns ``u0``, the
command of the level beneath (thesis §4.10, §6.2.1).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.faults import FaultLog, fault_counts
from ipcontrol.models.features import Feature, FeatureMap, resolve_features
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.systems.base import SystemState
from ipcontrol.tasks.bongo.observer import make_observer
from ipcontrol.tasks.bongo.options import BongoOptions
from ipcontrol.tasks.bongo.reference import state_weights
from ipcontrol.world.world import World

LOG = logging.getLogger("ipcontrol.tasks.bongo")


def make_solver(node_model: Any, options: BongoOptions, x_target: np.ndarray, q_diag: tuple[float, ...]) -> Any:
    """The receding-horizon solver of ``options.rhc`` on ``node_model`` (a
    :class:`~ipcontrol.policies.rhc.NodeModel`: one QP per solve; a callable
    ``(x, u) -> NodeModel``: SQP with ``rhc.sqp_iterations``)."""
    linear = isinstance(node_model, NodeModel)
    r = options.rhc
    opts = RHCOptions(
        state_weight=q_diag,
        horizon=r.horizon,
        node_dt=r.node_dt,
        action_weight=options.action_weights,
        action_rate_weight=r.action_rate_weight,
        decay=r.decay,
        terminal_weight=r.terminal_weight,
        action_bound=options.action_bounds,
        max_iterations=1 if linear else r.sqp_iterations,
    )
    if linear:
        return RecedingHorizonController(node_model, opts, x_target=x_target)
    return RecedingHorizonController(
        node_model, opts, x_target=x_target, n_state=len(q_diag), n_action=options.n_actions
    )


def anchored_model(model: ReducedModel, x_target: np.ndarray) -> NodeModel:
    """The reduced model's ``A``, ``B`` as a deviation model about the target state
    (``x_ref = x_next = x_target``): model errors change the predicted dynamics, not
    the equilibrium the features are measured against (thesis §6.3)."""
    x = np.asarray(x_target, dtype=float)
    return NodeModel(model.A, model.B, x, x)


class TaskPolicy:
    """The receding-horizon policy on the reduced model of the loop beneath (module docstring).

    Args:
        world: the world its features are evaluated on (the controller's model).
        model: the reduced model of the loop beneath (linearized at its reference).
        options: the controller options.
        com_offset_x: offset added to the estimated lateral CoM [m] (features
            ``com*.x`` only).
        control_dt: control period [s] (the warm start shifts the plan by
            ``solve_every`` periods).
        features: the model's features (names or Feature objects; default: its
            feature names).
        target_qpos: the pose (at rest) whose features the cost pulls towards
            (default: the model's linearization state).
        node_model: the RHC's model (default: ``model`` about the target,
            :func:`anchored_model`; a callable ``(x, u) -> NodeModel`` for the
            ``relinearize`` and ``library`` task models).
    """

    name = "rhc_task"

    def __init__(
        self,
        world: World,
        model: ReducedModel,
        options: BongoOptions,
        com_offset_x: float = 0.0,
        control_dt: float = 0.001,
        features: tuple[str | Feature, ...] | None = None,
        target_qpos: np.ndarray | None = None,
        node_model: Any = None,
    ) -> None:
        self.model = model
        self.options = options
        self.fmap = FeatureMap(world, resolve_features(world, list(features or model.features)))
        self.offset = np.array(
            [com_offset_x if f.startswith("com") and f.endswith(".x") else 0.0 for f in model.features]
        )
        self.x_target = (
            np.array(model.x_hat_ref, dtype=float)
            if target_qpos is None
            else self.fmap(SystemState(np.asarray(target_qpos, dtype=float), np.zeros(world.nv)))
        )
        self.node_model = anchored_model(model, self.x_target) if node_model is None else node_model
        self.solver = make_solver(self.node_model, options, self.x_target, state_weights(model, options))
        self.command = np.zeros(model.n_actions)
        self.solution: Any = None
        self._every = options.rhc.solve_every
        self._tick = 0
        self._elapsed = self._every * control_dt
        tau = options.observer.feature_filter_s
        self._alpha = 1.0 if tau <= 0 else 1.0 - math.exp(-control_dt / tau)
        self.bias = 0.0
        self.input_disturbance = np.zeros(model.n_actions)
        self._started = False
        self.x_hat = np.array(self.x_target)
        linear = self.node_model if node_model is None else NodeModel.from_reduced(model)
        self.observer: Any = None
        self.observer_error = ""
        self.fault_log = FaultLog("rhc task policy")
        """Held plans and skipped non-finite features (:meth:`faults`)."""
        if options.observer.kind != "none":
            try:
                self.observer = make_observer(model, linear, options, control_dt)
            except InvalidValue as exc:  # e.g. no continuous model: run with the low-pass
                if "no continuous model" not in str(exc):
                    raise
                self.observer_error = str(exc)
                LOG.warning(
                    "rhc observer off (the feature low-pass instead): %s; the task model's spectral radius "
                    "is %.3g per node -- a task model like this usually comes from model-building rollouts that "
                    "blew up (check them: python -m ipcontrol.experiments.bongo g --plant PLANT)",
                    exc,
                    float(np.abs(np.linalg.eigvals(linear.A)).max()),
                )

    def features(self, state: EstimatedState) -> np.ndarray:
        """x̂ = R(estimate) + CoM-estimate offset (unfiltered).  R reads the tick's
        shared kinematics (``state.kinematics``, computed by the estimator) when they
        are those of this state, else computes them (:meth:`FeatureMap.at`).  The offset
        is added in place: ``at`` returns a new array."""
        x = self.fmap.at(state)
        x += self.offset
        return x

    def internal_state(self) -> np.ndarray:
        """The feature filter's state: part of this level's closed-loop state (Fig. 4.5)
        if a level is stacked above it."""
        return self.x_hat.copy()

    def set_internal_state(self, x: np.ndarray) -> None:
        self.x_hat, self._started = np.array(x, dtype=float), True

    def compute(self, state: EstimatedState) -> np.ndarray:
        raw = self.features(state)
        observer = self.observer
        if state.held and self._started:  # a held (stale or non-finite) reading: no correction
            if observer is not None:
                est = observer.predict(self.command)
                self.x_hat, self.bias = est.x, float(est.d[0])
                if est.d_u.size:
                    self.input_disturbance = est.d_u
            else:
                self.fault_log.record("rhc.held_input_skipped", "the low-pass keeps its estimate")
        elif observer is None and not math.isfinite(float(raw @ raw)):
            self.fault_log.record("rhc.non_finite_features_skipped", "the low-pass keeps its estimate")
        elif observer is not None:
            est = observer.update(raw, self.command)  # the command applied since the last tick
            self.x_hat, self.bias, self._started = est.x, float(est.d[0]), True
            if est.d_u.size:
                self.input_disturbance = est.d_u
        elif not self._started:
            self.x_hat, self._started = raw, True
        else:
            self.x_hat = self.x_hat + self._alpha * (raw - self.x_hat)
        if self._tick % self._every == 0:
            off = self.input_disturbance if observer is not None and observer.n_input else None
            sol = self.solution = self.solver.solve(self.x_hat, elapsed=self._elapsed, action_offset=off)
            self.command = np.asarray(sol.u0, dtype=float)
            if sol.held:
                self.fault_log.record(f"rhc.{sol.status}", sol.message)
        self._tick += 1
        return self.command

    def faults(self) -> dict[str, int]:
        """Fault counts (:mod:`ipcontrol.faults`): held plans by status, skipped
        non-finite features, the observer's skipped corrections."""
        out = {"rhc.infeasible_held": 0, "rhc.solver_failed_held": 0, **self.fault_log.counts()}
        out.update(fault_counts(self.observer))
        return out

    def set_command(self, a: np.ndarray) -> None:  # the top level takes no command
        raise InvalidValue("the rhc task policy is the top of its cascade and takes no command")
