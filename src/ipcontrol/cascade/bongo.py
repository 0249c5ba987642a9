"""The thesis's bongo-board controller (§4.6, §6.2.1): controller ``rhc``.

A three-level :class:`~ipcontrol.cascade.Cascade` (two levels, the thesis's, with
``roller_damping=0``):

- level 0, the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePosePolicy`)
  with the ``board_tilt`` action basis, about a reference pose that puts the CoM over
  the roller (:func:`balanced_reference`);
- level 1 (default; not in the thesis), the roller-rate damper
  (:class:`~ipcontrol.policies.damping.RateDamper`, ``u − c · roller.x_rate``): it damps
  the rocking mode of roller and body that the plan alone damps only within a ±10 %
  window of model error (docs/rhc.md, "Session 6"); it asks for no model;
- level 2, the receding-horizon task policy
  (:class:`ipcontrol.policies.rhc.RecedingHorizonController`) planning with the reduced
  model of the plant closed by the levels beneath: the fixed-body features (roller
  position and lateral CoM relative to it, with their rates; thesis Table 3.1) and the
  board-tilt command, built once at configuration time through the model cache.

Per tick the task policy evaluates the features on the controller's estimate (plus
the configured CoM-estimate offset), passes them through the offset-free CoM-bias
observer (:mod:`ipcontrol.policies.rhc.observer`; ``observer="none"``: a 30 ms
low-pass), solves its horizon every ``solve_every`` ticks (default 1: every tick,
warm-started) and sets ``u0`` as the base policy's command.  The task model is the
single linear model (default) or, with ``model="relinearize"|"library"``, a node-model
callable for SQP (:mod:`ipcontrol.cascade.bongo_models`).

The action space has one dimension by default (``board_tilt``) or, with
``second_action="com_shift"``, two (thesis §6.2.1: "one or two dimensions, depending on
the trial"): the board tilt and the least-inertia lateral CoM shift
(:func:`~ipcontrol.policies.base_pose.inflation.com_shift_basis`); see
:class:`BongoOptions` and docs/cascade.md.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ipcontrol.cascade.core import Cascade, Level, ModelSpec
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import Feature, FeatureMap, pose_features, resolve_features
from ipcontrol.models.reduce import Inflation, ReducedModel
from ipcontrol.policies.base_pose.inflation import board_tilt_basis, com_shift_basis
from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy
from ipcontrol.systems import PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.world.world import World

LOG = logging.getLogger(__name__)

REDUCED_MODELS: dict[str, str] = {"fixed-body": "fixed_body", "free-body": "free_body", "two-link": "two_link"}
"""``--reduced-model`` choices → feature sets (thesis Table 3.1)."""
MODEL_KINDS: tuple[str, ...] = ("linear", "relinearize", "library")
"""Task-model variants: the single linear model; SQP over relinearizations at the
predicted states (:class:`~ipcontrol.cascade.bongo_models.GridRelinearization`); SQP over
the LWR library (:func:`~ipcontrol.cascade.bongo_models.build_library`)."""
LIBRARY_OFFSETS: dict[str, tuple[float, ...]] = {"roller.x": (-0.03, 0.03), "pose.board_tilt": (-0.1, 0.1)}
"""``model="library"``: the library's models are linearized at the reference and at
these offsets of the named features (board/roller states, §3.6.2)."""

STATE_SCALES: dict[str, float] = {"m": 0.05, "rad": 0.05, "m/s": 0.2, "rad/s": 0.2}
"""Default characteristic size of a feature by its unit (the CoM-relative position,
tighter, gets 0.02 m and its rate 0.1 m/s)."""
ROLLER_SCALE = 0.02
"""State scale of the roller position [m] (was the 0.05 of its unit): with action weight
25 (was 400) the design chosen by the linear robustness screen on mass-error draws
200-219 (docs/rhc.md), not on the §6.3 trial seeds."""
DEFAULT_ROLLER_DAMPING = 0.5
"""Default gain of the roller-rate damper between the task and the base policy
[board_tilt command units per m/s] (``roller_damping``; docs/rhc.md "Session 6"):
chosen on the mass-error tuning draws 200-239 (0 of 80 failures, against the two-level
cascade's 6) and the push tuning seeds 10-12, below the gain 1 whose noisy estimated
roller rate broke the kp x2 run of §6.3 (b)."""
BOARD_STATES: tuple[str, ...] = ("auto", "on", "off")
"""``board_state``: add the board angle to a feature set that lacks it (the fixed-body
model).  ``auto``: on the ``contact`` plant only, where the board is held to the roller
by friction contacts, not a rolling constraint, so roller and CoM positions do not fix
the board's angle; without it the contact plant's fixed-body task model has two unstable
real modes (2.35, 1.23 per node) instead of the ideal plant's one (docs/reproduction.md
row (e)).  The ideal plant's models are unchanged."""
OBSERVERS: tuple[str, ...] = ("com_bias", "com_bias_input", "none")
"""``observer`` choices: offset-free CoM-bias Kalman filter; the same with an input
disturbance state as well (the RHC then plans for the disturbance-corrected command);
none."""
BIAS_FEATURES: tuple[str, ...] = ("com_rel_roller.x", "com.x", "pendulum.angle")
"""The feature that carries the CoM-estimate bias (the first of these in the model)."""
OBSERVER_MEASUREMENT: dict[str, float] = {
    "m": 1e-3,
    "rad": 1e-3,
    "cmd": 1e-3,
    "m/s": 0.03,
    "rad/s": 0.03,
    "cmd/s": 0.03,
}
"""Measurement noise std per feature unit (the estimator's rate noise is ≈ 0.03 m/s)."""
OBSERVER_PROCESS: dict[str, float] = {"m": 1e-3, "rad": 1e-3, "cmd": 1e-3, "m/s": 0.05, "rad/s": 0.05, "cmd/s": 0.05}
"""Process noise std per feature unit [unit/√s] (model error of the reduced model)."""
OBSERVER_INITIAL: dict[str, float] = {"m": 0.05, "rad": 0.05, "cmd": 0.05, "m/s": 0.1, "rad/s": 0.1, "cmd/s": 0.1}
"""Prior spread of the state at the first tick about the model's reference (the bias: 2 cm)."""
OBSERVER_INITIAL_BIAS = 0.02
OBSERVER_INITIAL_INPUT = 0.05
"""Prior spread of the input disturbance [command units] (``observer="com_bias_input"``)."""
TASK_STATES: tuple[str, ...] = ("reduced", "full")
"""``task_state`` choices (the RHC's model: reduced features or the full state, §6.2.1)."""
SECOND_ACTIONS: tuple[str, ...] = ("none", "com_shift")
"""``second_action`` choices: one action (the base policy's ``board_tilt`` command), or a
second one, the least-inertia lateral CoM shift with the board level and the roller
still (:func:`~ipcontrol.policies.base_pose.inflation.com_shift_basis`; thesis §6.2.1:
"We limited the available action space to one or two dimensions, depending on the
trial")."""
SCENARIO_FEEDBACK: tuple[str, ...] = ("lqr", "open")
"""``scenario_feedback`` choices (:class:`~ipcontrol.policies.rhc.scenario.ScenarioRHC`)."""
_STATUS_CODE = {"optimal": 0.0, "max_iterations": 1.0, "infeasible_held": 2.0, "solver_failed_held": 3.0}


@dataclass(frozen=True)
class BongoOptions:
    """Options of the ``rhc`` controller (the ``controller_options`` keys).

    Attributes:
        horizon: RHC nodes.
        node_dt: node spacing = reduced-model interval [s].
        model: task-model variant (:data:`MODEL_KINDS`).
        sqp_iterations: SQP iterations per solve for ``relinearize``/``library``.
        relinearize_cell: ``relinearize``: grid cell size as a multiple of each
            feature's state scale (relinearization points are snapped to the grid).
        reduced_model: feature set (:data:`REDUCED_MODELS`).
        gain_scale_kp, gain_scale_kd: factors on the base policy's stiffness and damping.
        solve_every: ticks between RHC solves (the command is held between).
        com_bias_time_s: time constant [s] of the low-pass CoM-estimate bias estimator
            (0: off; superseded by ``observer``): the bias is the low-passed CoM-relative
            feature, and it is subtracted from it.
        model_anchor: ``"target"`` (default): the linear task model is used as a
            deviation model about the target state (its ``A``, ``B``; ``x_ref = x_next
            = x_target``); ``"model"``: with its own linearization point and one-node
            drift ``x̂_next − x̂_ref`` (equal to the target and zero on the nominal model;
            with ``--mass-error`` the model world's reference is not at rest: seed 100
            drifts 1.3 cm/s in roller rate over one node).
        observer: ``"com_bias_input"`` (default): offset-free estimation -- a Kalman
            filter on the task model augmented with a constant bias on the CoM feature
            and a constant input disturbance
            (:class:`~ipcontrol.policies.rhc.observer.BiasObserver`; docs/rhc.md) gives
            the RHC the bias-corrected state (replacing ``feature_filter_s``) and the
            disturbance it plans the command for; ``"com_bias"``: the CoM bias only;
            ``"none"``: the low-passed features as measured.  A task model without a
            continuous equivalent (a real eigenvalue ``<= -1e-3`` per node, e.g. -1.22 on
            the contact plant with kd ×2) runs without the observer (logged warning;
            trace ``ctrl.observer_active`` = 0).
        observer_board_bias: a second measurement-bias state on ``board.angle`` (the
            task model must have that feature, e.g. ``board_state="on"``): an offset of
            the board angle the model does not predict (a wrong gravity compensation)
            is estimated instead of fought (docs/rhc.md, "Session 5").
        observer_bias_noise: the bias random walk [feature units/√s] (larger: faster,
            noisier bias estimate after the start transient).
        observer_input_noise: ``observer="com_bias_input"``: the input-disturbance
            random walk [command units/√s].  ``com_bias_input`` (the default) adds the
            input-disturbance state with ``model="linear"``; with ``relinearize`` /
            ``library`` the CoM-bias observer alone runs.
        observer_process_scale: factor on the default per-unit process noise
            (:data:`OBSERVER_PROCESS`).
        pose_state: add the body's pose along the command axis and its rate
            (:func:`pose_features`) to the reduced model's features.
        board_state: :data:`BOARD_STATES`: add ``board.angle`` to a feature set without
            it (``auto``: on the contact plant; :func:`board_angle_state`).
        feature_filter_s: time constant of the first-order low-pass on the estimated
            features [s] (0: none).  The estimator's rate noise (≈ 0.03 m/s with the
            realistic sensor defaults) otherwise drives the action to its bounds.
        action_bound: |u| bound of the task policy [board_tilt command units].
        second_action: :data:`SECOND_ACTIONS`: ``"none"`` (default, one action) or
            ``"com_shift"``: a second action, the CoM shift over the level board (thesis
            §6.2.1, "one or two dimensions"; docs/cascade.md).  The base policy then has the
            two-column basis ``board_tilt+com_shift``, the task model the actions
            ``command.0``, ``command.1`` and the pose features of both axes
            (``pose.com_shift`` and its rate, state scales × ``second_action_bound /
            action_bound``), the RHC the bounds (``action_bound``, ``second_action_bound``)
            and action weights ``action_weight · (action_bound / bound)²`` (both actions at
            their bounds cost the same), the roller damper acts through ``board_tilt``
            only (gain ``[[c], [0]]``), the observer estimates an input disturbance per
            action (the second's prior spread and random walk × the bound ratio); the
            trace gets ``u1`` and ``input_disturbance_1``.
        second_action_bound: |u| bound of the second action [m of CoM shift] (> 0).
        state_scale: per-feature characteristic size; the state cost is ``1/scale²``
            (default: :data:`STATE_SCALES` by feature unit).
        action_weight, action_rate_weight, decay, terminal_weight: RHC costs.
        roller_scale: state scale of ``roller.x`` [m] when ``state_scale`` is not given
            (default :data:`ROLLER_SCALE`; docs/rhc.md, robustness to mass errors).
        reference: ``"balanced"`` (CoM over the roller, :func:`balanced_reference`) or ``"stance"``.
        scenarios: ``K`` scenario models (0: off, the default; ``model="linear"`` only):
            the RHC plans one action sequence minimizing the summed horizon cost of the
            nominal task model and ``K`` task models built on copies of the controller's
            own model world with its link masses perturbed again by
            ±``scenario_mass_error`` (:mod:`ipcontrol.policies.rhc.scenario`, drawn with
            ``scenario_seed``, never the trial's draw); the observer stays on the nominal
            model.  Each scenario costs one model build (≈ 1-2 s) at configuration time.
        scenario_seed: the design seed of the scenario draws.
        scenario_feedback: ``"lqr"`` (default): every model's prediction is
            pre-stabilised by the nominal task model's LQR gain (the plan's decision is
            a common offset on ``u = −K x``); ``"open"``: one open-loop action sequence
            for every model (measured unstable on the bongo-board, docs/rhc.md).
        scenario_mass_error: the relative size of the scenario mass perturbations.
        scenario_epsilon: instead of random draws, the two scenarios (``scenarios=2``)
            are the model world shifted along ``model_mass_direction`` so that the
            column error moves by ±this (docs/rhc.md "Session 4").
        adapt_roller_column: estimate a correction ``δ`` to ``A``'s ``roller.x`` column
            in the CoM-relative rows online and plan with the corrected model
            (:mod:`ipcontrol.policies.rhc.adaptation`): ``True`` (needs ``model="linear"``,
            an observer, no scenarios), ``False`` (default), or ``"auto"``: on exactly
            where it was designed -- the fixed-body linear task model with an observer
            and no scenarios -- and off otherwise (:meth:`adapts_roller_column`).  ``adapt_forgetting``: RLS forgetting per node;
            ``adapt_prior``: ridge weight towards 0 [m² · nodes]; ``adapt_max``: clip of
            ``|δ|``; ``adapt_threshold``: re-condense the QP when ``δ`` moved more than this
            since the last re-condense (at most once per node); ``adapt_start_s``: no
            estimate before this time (the observer's start transient).
            ``adapt_gate``: a node whose residual exceeds ``adapt_max·|φ| + adapt_gate ×
            adapt_scale`` in a CoM row (no column error within the clip explains it;
            ``adapt_scale``: residual scale per row [m, m/s] of undisturbed trials) is
            left out of the estimate -- a push, not a model error (``inf``: no gate),
            and so are the ``adapt_holdoff`` nodes after it (the observer's transient).
            ``adapt_intercept``: fit a constant residual per row alongside δ (not a
            column error; not used by the plan).
        roller_column_factor: the task model's ``roller.x`` column in the CoM-relative
            rows is multiplied by this before planning and estimation (1: the model as
            built; < 1 plans with a weaker dependence of the CoM on the roller, a
            deliberately conservative model, docs/rhc.md "Session 4"; ``model="linear"``).
        model_mass_bias: shift the task model's link masses (only the world the models
            are built on) along ``model_mass_direction`` so that the model's relative
            roller-column error moves by this much (``Δε``; > 0: a model whose column is
            smaller than the plant's, the side the loop tolerates, docs/rhc.md
            "Session 4"); 0: no shift.  ``model_mass_direction``: a JSON file with a
            ``direction`` (body name → ∂ε/∂(factor − 1)) as ``python -m
            ipcontrol.experiments.bongo m`` writes it.
        roller_damping: gain ``c`` of a rate damper between the task and the base
            policy (a three-level cascade, :class:`~ipcontrol.policies.damping.RateDamper`):
            the base policy's command is ``u − c · roller.x_rate`` [command units per
            m/s]; the task model is built of the damped loop.  Default 0.5 (session 6:
            it makes the §6.3 mass-error trials pass; docs/rhc.md "Session 6"); 0: no
            damper, the thesis's two-level cascade.  ``roller_damping_filter_s``:
            time constant of the damper's low-pass on the rate [s] (0: none).
        task_state: :data:`TASK_STATES`: ``"reduced"`` (default): the RHC plans with the
            reduced model of the task features; ``"full"``: with the full linearization
            of the loop beneath on its constraint manifold, costed on the same features
            (thesis §6.2.1 "both full-state and reduced-state models";
            :mod:`ipcontrol.cascade.bongo_full`; needs ``model="linear"``, no scenarios,
            no roller-column adaptation, one action; plans from the estimated state,
            without the observer).
        base: base-policy options (``BasePolicyOptions`` keys; ``action_basis`` is set by
            ``second_action``: ``board_tilt`` or ``board_tilt+com_shift``).
    """

    horizon: int = 12
    node_dt: float = 0.2
    model: str = "linear"
    sqp_iterations: int = 2
    relinearize_cell: float = 0.5
    reduced_model: str = "fixed-body"
    gain_scale_kp: float = 1.0
    gain_scale_kd: float = 1.0
    solve_every: int = 1
    feature_filter_s: float = 0.03
    com_bias_time_s: float = 0.0
    model_anchor: str = "target"
    observer: str = "com_bias_input"
    observer_bias_noise: float = 0.001
    observer_board_bias: bool = False
    observer_input_noise: float = 0.01
    observer_process_scale: float = 1.0
    pose_state: bool = True
    board_state: str = "auto"
    action_bound: float = 0.1
    second_action: str = "none"
    second_action_bound: float = 0.02
    state_scale: tuple[float, ...] | None = None
    action_weight: float = 25.0
    action_rate_weight: float = 0.1
    decay: float = 0.9
    terminal_weight: float = 10.0
    roller_scale: float = ROLLER_SCALE
    reference: str = "balanced"
    scenarios: int = 0
    scenario_seed: int = 0
    scenario_mass_error: float = 0.25
    scenario_feedback: str = "lqr"
    adapt_roller_column: bool | str = False
    adapt_forgetting: float = 1.0
    adapt_prior: float = 1e-3
    adapt_max: float = 1.0
    adapt_gate: float = float("inf")
    adapt_scale: tuple[float, ...] = (0.0015, 0.010)
    adapt_holdoff: int = 0
    roller_column_factor: float = 1.0
    model_mass_bias: float = 0.0
    scenario_epsilon: float = 0.0
    model_mass_direction: str | None = None
    adapt_intercept: bool = False
    adapt_threshold: float = 0.01
    adapt_start_s: float = 2.0
    roller_damping: float = DEFAULT_ROLLER_DAMPING
    roller_damping_filter_s: float = 0.0
    task_state: str = "reduced"
    base: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, opts: dict[str, Any]) -> BongoOptions:
        valid = tuple(f.name for f in dataclasses.fields(cls))
        for key in opts:
            if key not in valid:
                raise InvalidChoice("rhc controller option", key, valid)
        return cls(**opts).validate()

    def validate(self) -> BongoOptions:
        if self.model not in MODEL_KINDS:
            raise InvalidChoice("rhc model", self.model, MODEL_KINDS)
        if not (isinstance(self.sqp_iterations, int) and 1 <= self.sqp_iterations <= 20):
            raise InvalidValue(f"sqp_iterations must be an integer in [1, 20], got {self.sqp_iterations!r}")
        if self.reduced_model not in REDUCED_MODELS:
            raise InvalidChoice("reduced model", self.reduced_model, tuple(REDUCED_MODELS))
        if self.model_anchor not in ("target", "model"):
            raise InvalidChoice("rhc model_anchor", self.model_anchor, ("target", "model"))
        if self.observer not in OBSERVERS:
            raise InvalidChoice("rhc observer", self.observer, OBSERVERS)
        if self.reference not in ("balanced", "stance"):
            raise InvalidChoice("rhc reference", self.reference, ("balanced", "stance"))
        if self.board_state not in BOARD_STATES:
            raise InvalidChoice("rhc board_state", self.board_state, BOARD_STATES)
        if self.task_state not in TASK_STATES:
            raise InvalidChoice("rhc task_state", self.task_state, TASK_STATES)
        if self.task_state == "full" and (
            self.model != "linear" or self.scenarios or self.adapt_roller_column is True or self.second_action != "none"
        ):
            raise InvalidValue(
                "rhc task_state='full' needs model='linear', scenarios=0, no roller-column adaptation and one action "
                f"(got model={self.model!r}, scenarios={self.scenarios}, adapt_roller_column={self.adapt_roller_column!r}, "
                f"second_action={self.second_action!r})"
            )
        if self.second_action not in SECOND_ACTIONS:
            raise InvalidChoice("rhc second_action", self.second_action, SECOND_ACTIONS)
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 100):
            raise InvalidValue(f"horizon must be an integer in [1, 100] nodes, got {self.horizon!r}")
        if not (isinstance(self.solve_every, int) and self.solve_every >= 1):
            raise InvalidValue(f"solve_every must be an integer >= 1, got {self.solve_every!r}")
        for name in (
            "node_dt",
            "gain_scale_kp",
            "gain_scale_kd",
            "action_bound",
            "second_action_bound",
            "observer_bias_noise",
            "observer_input_noise",
            "observer_process_scale",
            "relinearize_cell",
            "roller_scale",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidValue(f"rhc option {name} must be a positive number, got {v!r}")
        for name in ("action_weight", "action_rate_weight", "terminal_weight", "feature_filter_s", "com_bias_time_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidValue(f"rhc option {name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.decay, int | float) and 0 < self.decay <= 1):
            raise InvalidValue(f"rhc option decay must be in (0, 1], got {self.decay!r}")
        if not (isinstance(self.scenarios, int) and not isinstance(self.scenarios, bool) and 0 <= self.scenarios <= 32):
            raise InvalidValue(f"rhc option scenarios must be an integer in [0, 32] (0: off), got {self.scenarios!r}")
        if self.scenarios and self.model != "linear":
            raise InvalidValue(f"rhc option scenarios needs model='linear' (one QP per tick), got model={self.model!r}")
        if not (
            isinstance(self.scenario_seed, int) and not isinstance(self.scenario_seed, bool) and self.scenario_seed >= 0
        ):
            raise InvalidValue(f"rhc option scenario_seed must be an integer >= 0, got {self.scenario_seed!r}")
        if self.scenario_feedback not in SCENARIO_FEEDBACK:
            raise InvalidChoice("rhc scenario_feedback", self.scenario_feedback, SCENARIO_FEEDBACK)
        v = self.scenario_mass_error
        if not (isinstance(v, int | float) and 0 < v < 1):
            raise InvalidValue(f"rhc option scenario_mass_error must be in (0, 1), got {v!r}")
        if not (isinstance(self.adapt_roller_column, bool) or self.adapt_roller_column == "auto"):
            raise InvalidValue(
                f"rhc option adapt_roller_column must be true, false or auto, got {self.adapt_roller_column!r}"
            )
        if self.adapt_roller_column is True and (self.model != "linear" or self.observer == "none" or self.scenarios):
            raise InvalidValue(
                "rhc option adapt_roller_column needs model='linear', an observer (com_bias or com_bias_input) and "
                f"scenarios=0; got model={self.model!r}, observer={self.observer!r}, scenarios={self.scenarios!r}"
            )
        if not (isinstance(self.adapt_forgetting, int | float) and 0 < self.adapt_forgetting <= 1):
            raise InvalidValue(f"rhc option adapt_forgetting must be in (0, 1], got {self.adapt_forgetting!r}")
        if not (isinstance(self.adapt_gate, int | float) and self.adapt_gate > 0):
            raise InvalidValue(
                f"rhc option adapt_gate must be a positive number (inf: no gate), got {self.adapt_gate!r}"
            )
        sc = self.adapt_scale
        if not (
            isinstance(sc, list | tuple)
            and sc
            and all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in sc)
        ):
            raise InvalidValue(
                f"rhc option adapt_scale must be a list of positive numbers (one per CoM row), got {sc!r}"
            )
        if not (
            isinstance(self.adapt_holdoff, int) and not isinstance(self.adapt_holdoff, bool) and self.adapt_holdoff >= 0
        ):
            raise InvalidValue(f"rhc option adapt_holdoff must be an integer >= 0 (nodes), got {self.adapt_holdoff!r}")
        e = self.scenario_epsilon
        if not (isinstance(e, int | float) and math.isfinite(e) and 0 <= e < 0.5):
            raise InvalidValue(f"rhc option scenario_epsilon must be a number in [0, 0.5), got {e!r}")
        if e and (self.scenarios != 2 or not isinstance(self.model_mass_direction, str)):
            raise InvalidValue(
                "rhc option scenario_epsilon needs scenarios=2 and model_mass_direction (the two scenario models are "
                f"the task model's world shifted by ±scenario_epsilon along it); got scenarios={self.scenarios!r}, "
                f"model_mass_direction={self.model_mass_direction!r}"
            )
        b = self.model_mass_bias
        if not (isinstance(b, int | float) and math.isfinite(b) and abs(b) < 0.5):
            raise InvalidValue(f"rhc option model_mass_bias must be a number in (-0.5, 0.5), got {b!r}")
        if b and not isinstance(self.model_mass_direction, str):
            raise InvalidValue(
                "rhc option model_mass_bias needs model_mass_direction, the path of a JSON file written by "
                f"`python -m ipcontrol.experiments.bongo m`; got {self.model_mass_direction!r}"
            )
        v = self.roller_column_factor
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InvalidValue(f"rhc option roller_column_factor must be a positive number, got {v!r}")
        if v != 1.0 and self.model != "linear":
            raise InvalidValue(f"rhc option roller_column_factor needs model='linear', got model={self.model!r}")
        if not isinstance(self.observer_board_bias, bool):
            raise InvalidValue(
                f"rhc option observer_board_bias must be true or false, got {self.observer_board_bias!r}"
            )
        if not isinstance(self.adapt_intercept, bool):
            raise InvalidValue(f"rhc option adapt_intercept must be true or false, got {self.adapt_intercept!r}")
        for name in ("adapt_prior", "adapt_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidValue(f"rhc option {name} must be a positive number, got {v!r}")
        for name in ("adapt_threshold", "adapt_start_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidValue(f"rhc option {name} must be a finite number >= 0, got {v!r}")
        v = self.roller_damping
        if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
            raise InvalidValue(f"rhc option roller_damping must be a finite number >= 0 (0: off), got {v!r}")
        v = self.roller_damping_filter_s
        if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
            raise InvalidValue(f"rhc option roller_damping_filter_s must be a finite number >= 0 s, got {v!r}")
        if "action_basis" in self.base and self.base["action_basis"] != self.action_basis:
            raise InvalidValue(
                f"the rhc controller's base policy uses the {self.action_basis} basis (second_action="
                f"{self.second_action!r}), got base action_basis={self.base['action_basis']!r}"
            )
        return self

    @property
    def action_basis(self) -> str:
        """The base policy's action basis: ``board_tilt``, or ``board_tilt+com_shift``
        with ``second_action="com_shift"``."""
        return "board_tilt" if self.second_action == "none" else f"board_tilt+{self.second_action}"

    @property
    def n_actions(self) -> int:
        """The task policy's number of actions (1, or 2 with a second action)."""
        return 1 if self.second_action == "none" else 2

    @property
    def actions(self) -> tuple[str, ...]:
        """The task model's actions: ``("command.0",)`` or ``("command.0", "command.1")``."""
        return tuple(f"command.{i}" for i in range(self.n_actions))

    @property
    def action_bounds(self) -> float | tuple[float, float]:
        """The RHC's ``|u|`` bound: ``action_bound`` (one action) or the pair
        (``action_bound``, ``second_action_bound``)."""
        if self.n_actions == 1:
            return self.action_bound
        return (float(self.action_bound), float(self.second_action_bound))

    @property
    def action_weights(self) -> float | tuple[float, float]:
        """The RHC's action weight: ``action_weight`` (one action), or per action
        ``action_weight · (action_bound / bound)²`` so that each action at its bound
        costs the same (``R = diag``; the action-rate cost is scaled by ``R`` as well)."""
        if self.n_actions == 1:
            return self.action_weight
        ratio = float(self.action_bound) / float(self.second_action_bound)
        return (float(self.action_weight), float(self.action_weight) * ratio**2)

    def adapts_roller_column(self) -> bool:
        """Whether the task policy adapts ``A``'s roller column: ``adapt_roller_column``
        itself when a bool; ``"auto"``: on for the fixed-body reduced model with
        ``model="linear"``, an observer and no scenarios (the configuration it was
        chosen on, docs/rhc.md "Session 3c"), off for every other configuration."""
        if isinstance(self.adapt_roller_column, bool):
            return self.adapt_roller_column
        return (
            self.reduced_model == "fixed-body"
            and self.task_state == "reduced"
            and self.model == "linear"
            and self.observer != "none"
            and not self.scenarios
        )

    def base_options(self, reference_qpos: np.ndarray | None) -> BasePolicyOptions:
        """The base policy's options with the gain scales applied.

        Stiffness ×``gain_scale_kp`` (``Kp``); damping ×``gain_scale_kd``: the modal
        damping is ``Ks·2√(k m)``, so ``Ks`` is scaled by ``gain_scale_kd/√gain_scale_kp``."""
        opts = dict(self.base)
        opts["action_basis"] = self.action_basis
        b = BasePolicyOptions.from_dict(opts)
        ref = None if reference_qpos is None else tuple(float(x) for x in reference_qpos)
        return dataclasses.replace(
            b,
            Kp=b.Kp * self.gain_scale_kp,
            Ks=b.Ks * self.gain_scale_kd / math.sqrt(self.gain_scale_kp),
            reference_qpos=ref if ref is not None else b.reference_qpos,
        ).validate()


def roller_damper(world: World, options: BongoOptions) -> Any:
    """The rate damper of ``options.roller_damping`` (``u − c · roller.x_rate``) on
    ``world``, or None when the option is 0."""
    if not options.roller_damping:
        return None
    from ipcontrol.policies.damping import RateDamper

    c = float(options.roller_damping)
    # with a second action the damping goes through board_tilt only: K = [[c], [0]]
    gain: tuple[float, ...] | np.ndarray = (c,) if options.n_actions == 1 else np.array([[c], [0.0]])
    return RateDamper(world, ("roller.x_rate",), gain, time_constant=options.roller_damping_filter_s)


def task_loop(plant: PlantSystem, base: BasePosePolicy, options: BongoOptions) -> Any:
    """The closed loop beneath the task policy: ``plant`` closed by ``base``, and by
    the roller damper on the plant's world when ``options.roller_damping > 0`` (the
    loop the cascade reduces; for the scenario, relinearization and library models and
    the experiments' screens, which build it outside the cascade)."""
    from ipcontrol.systems import ClosedLoop

    loop = ClosedLoop(plant, base)
    damper = roller_damper(plant.world, options)
    return loop if damper is None else ClosedLoop(loop, damper)


def balanced_reference(world: World, tol: float = 1e-7) -> np.ndarray:
    """The reference pose: the pose closest to the stance (in the tangent-space norm)
    with the CoM over the roller (``com_rel_roller.x = 0``) and every constraint of
    ``world`` kept (feet on the board, rolling), at rest.

    Solved as the inflation of the one-feature target 0 (damped Gauss-Newton on the
    constraint manifold, :class:`~ipcontrol.models.reduce.Inflation`).

    Raises:
        InvalidValue: the search does not reach ``tol`` (message gives the residual).
    """
    system = PlantSystem(world)
    fmap = FeatureMap(world, resolve_features(world, ["com_rel_roller.x"]))
    start = system.reference_state()
    inf = Inflation(system, fmap, start, omega=1e-9, tol=tol, max_iter=30)
    x, res = inf(np.zeros(1))
    if res > tol * 10:
        raise InvalidValue(f"balanced_reference: the CoM could not be put over the roller (residual {res:.3g} m)")
    return np.array(x.qpos)


def board_angle_state(world: World, options: BongoOptions) -> bool:
    """Whether the task model gets the ``board.angle`` feature (``options.board_state``):
    never twice (the free-body and two-link sets have it)."""
    mode = options.board_state
    if mode == "off" or (mode == "auto" and world.plant != "contact"):
        return False
    names = [f.name for f in resolve_features(world, [REDUCED_MODELS[options.reduced_model]])]
    return "board.angle" not in names


def task_pose_features(world: World, options: BongoOptions, q_ref: np.ndarray) -> tuple[Feature, ...]:
    """The pose features of every action axis of ``options`` (:func:`pose_features`):
    ``pose.board_tilt`` and its rate, then, with ``second_action="com_shift"``,
    ``pose.com_shift`` and its rate (each axis's own projection ``Uᵢᵀ Δq / |Uᵢ|²``; the
    joint parts of the two columns have cosine -0.81, so each feature also reads the
    other axis's pose)."""
    feats: tuple[Feature, ...] = pose_features(world, board_tilt_basis(world), q_ref)
    if options.second_action == "com_shift":
        feats = (*feats, *pose_features(world, com_shift_basis(world), q_ref, 0, "com_shift"))
    return feats


def mass_bias_factors(world: World, options: BongoOptions, delta: float | None = None) -> np.ndarray:
    """Per-body mass factors ``1 + Δε · β / |β|²`` (``β``: the direction file's
    ``∂ε/∂f``, the minimum-norm change of the factors that moves ε by ``Δε`` to first
    order); bodies the file does not name keep factor 1."""
    import json
    from pathlib import Path

    path = Path(str(options.model_mass_direction))
    try:
        direction = json.loads(path.read_text())["direction"]
    except (OSError, ValueError, KeyError) as exc:
        raise InvalidValue(f"model_mass_direction {str(path)!r} is not a readable mass-direction JSON: {exc}") from None
    beta = np.zeros(world.model.nbody)
    for name, value in direction.items():
        try:
            beta[world.model.body(name).id] = float(value)
        except KeyError:
            raise InvalidValue(f"model_mass_direction names body {name!r}, which the world lacks") from None
    norm2 = float(beta @ beta)
    if not norm2 > 0:
        raise InvalidValue(f"model_mass_direction {str(path)!r} is all zero")
    d = options.model_mass_bias if delta is None else delta
    factors = 1.0 + d * beta / norm2
    if np.any(factors <= 0):
        raise InvalidValue(f"a mass shift of {d} along model_mass_direction makes a mass factor non-positive")
    return factors


def scale_roller_column(model: ReducedModel, factor: float) -> ReducedModel:
    """``model`` with ``A[com rows, roller.x] *= factor`` (the rows of the features
    named ``com...``).  The mass-error column errors of the §6.3 draws lie along this
    direction: ``A_plant − A_model ≈ ε · A[com rows, roller.x]`` (docs/rhc.md, "Session 4")."""
    if "roller.x" not in model.features:
        raise InvalidValue(f"roller_column_factor needs the roller.x feature; the model has {model.features}")
    rows = [i for i, f in enumerate(model.features) if f.startswith("com")]
    if not rows:
        raise InvalidValue(f"roller_column_factor needs a CoM feature (com...); the model has {model.features}")
    A = np.array(model.A, dtype=float)
    A[rows, model.features.index("roller.x")] *= factor
    return dataclasses.replace(model, A=A)


def _node_model(model: ReducedModel) -> Any:
    from ipcontrol.policies.rhc import NodeModel

    return NodeModel.from_reduced(model)


def state_weights(model: ReducedModel, options: BongoOptions) -> tuple[float, ...]:
    """Diagonal state cost ``1/scale²`` per feature (``options.state_scale`` or by unit)."""
    if options.state_scale is not None:
        scales = [float(x) for x in options.state_scale]
        if len(scales) != model.n_states or not all(math.isfinite(x) and x > 0 for x in scales):
            raise InvalidValue(
                f"state_scale needs {model.n_states} positive numbers ({', '.join(model.features)}), got {scales}"
            )
    else:
        scales = []
        second = float(options.second_action_bound) / float(options.action_bound)
        for name, unit in zip(model.features, model.feature_units, strict=True):
            if name.startswith("pose.com_shift"):  # the second axis: its command units are its bound's
                scales.append((1.0 if name.endswith("_rate") else 0.2) * second)
            elif name.startswith("pose."):
                scales.append(1.0 if name.endswith("_rate") else 0.2)
            elif name.startswith("com_rel_roller"):
                scales.append(0.1 if name.endswith("_rate") else 0.02)
            elif name == "roller.x":
                scales.append(options.roller_scale)
            else:
                scales.append(STATE_SCALES.get(unit, 0.1))
    return tuple(1.0 / s**2 for s in scales)


def _solver(
    node_model: Any,
    options: BongoOptions,
    x_target: np.ndarray,
    q_diag: tuple[float, ...],
    scenario_models: tuple[Any, ...] = (),
) -> Any:
    from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions

    linear = isinstance(node_model, NodeModel)

    opts = RHCOptions(
        state_weight=q_diag,
        horizon=options.horizon,
        node_dt=options.node_dt,
        action_weight=options.action_weights,
        action_rate_weight=options.action_rate_weight,
        decay=options.decay,
        terminal_weight=options.terminal_weight,
        action_bound=options.action_bounds,
        max_iterations=1 if linear else options.sqp_iterations,
    )
    if linear and scenario_models:
        from ipcontrol.policies.rhc.scenario import ScenarioRHC, lqr_gain

        K = None
        if options.scenario_feedback == "lqr":
            K = lqr_gain(node_model, np.diag(q_diag), np.diag(np.broadcast_to(options.action_weights, node_model.m)))
        return ScenarioRHC([node_model, *scenario_models], opts, x_target=x_target, feedback=K)
    if linear:
        return RecedingHorizonController(node_model, opts, x_target=x_target)
    return RecedingHorizonController(
        node_model, opts, x_target=x_target, n_state=len(q_diag), n_action=options.n_actions
    )


def _anchored_model(model: ReducedModel, x_target: np.ndarray) -> Any:
    """The reduced model's ``A``, ``B`` as a deviation model about the target state
    (``x_ref = x_next = x_target``): model errors change the predicted dynamics, not
    the equilibrium the features are measured against (thesis §6.3)."""
    from ipcontrol.policies.rhc import NodeModel

    return NodeModel(model.A, model.B, np.asarray(x_target, dtype=float), np.asarray(x_target, dtype=float))


def _observer(model: ReducedModel, node_model: Any, options: BongoOptions, control_dt: float) -> Any:
    """The offset-free CoM-bias observer of the task model (``options.observer``)."""
    from ipcontrol.policies.rhc.observer import BiasObserver, ObserverNoise

    idx = [i for i, f in enumerate(model.features) if f in BIAS_FEATURES]
    if not idx:
        raise InvalidValue(
            f"rhc observer {options.observer!r} needs one of the features {', '.join(BIAS_FEATURES)}; "
            f"the model has {', '.join(model.features)} (use observer=none)"
        )
    first = min(idx, key=lambda i: BIAS_FEATURES.index(model.features[i]))
    biased = [first]
    if options.observer_board_bias:
        if "board.angle" not in model.features:
            raise InvalidValue(
                "rhc option observer_board_bias needs the board.angle feature in the task model "
                f"(features {', '.join(model.features)}; use board_state=on)"
            )
        biased.append(model.features.index("board.angle"))
    units = model.feature_units
    # the RHC takes the input disturbance on a single linear model only (the SQP path of
    # relinearize/library plans without it): there the CoM-bias observer alone runs
    with_input = options.observer == "com_bias_input" and options.model == "linear"
    # per action: the second action's disturbance in its own units (× the bound ratio)
    ratios = (1.0,) if model.n_actions == 1 else (1.0, options.second_action_bound / options.action_bound)
    input_noise: float | tuple[float, ...] = options.observer_input_noise
    if model.n_actions > 1:
        input_noise = tuple(options.observer_input_noise * r for r in ratios)
    noise = ObserverNoise(
        measurement=tuple(OBSERVER_MEASUREMENT.get(u, 1e-3) for u in units),
        process=tuple(options.observer_process_scale * OBSERVER_PROCESS.get(u, 1e-3) for u in units),
        bias=options.observer_bias_noise,
        input=input_noise if with_input else None,
    )
    initial: tuple[float, ...] = (
        *(OBSERVER_INITIAL.get(u, 0.05) for u in units),
        *([OBSERVER_INITIAL_BIAS] * len(biased)),
    )
    if with_input:
        initial = (*initial, *(OBSERVER_INITIAL_INPUT * r for r in ratios))
    return BiasObserver(
        node_model, model.interval, control_dt, biased, noise, initial_std=initial, input_disturbance=with_input
    )


class _FeatureList(NamedTuple):
    """The feature names and units of a task state (what :func:`state_weights` reads)."""

    features: tuple[str, ...]
    feature_units: tuple[str, ...]
    n_states: int


class TaskPolicy:
    """Level 1: the receding-horizon policy on the reduced model of the loop beneath.

    Args:
        world: the world its features are evaluated on (the controller's model).
        model: the reduced model of the base-policy closed loop.
        options: the controller options.
        com_offset_x: offset added to the estimated lateral CoM [m] (features
            ``com*.x`` only).
        control_dt: control period [s] (the warm start shifts the plan by
            ``solve_every`` periods).
        features: the model's features (names or Feature objects; default: its
            feature names).
        target_qpos: the pose (at rest) whose features the cost pulls towards
            (default: the model's linearization state).
        node_model: the RHC's model (default: the single linear ``model``; a callable
            ``(x, u) -> NodeModel`` for ``relinearize``/``library``).
        scenario_models: reduced models of the scenario worlds (``options.scenarios``;
            the plan minimizes the summed cost, :class:`~ipcontrol.policies.rhc.scenario.ScenarioRHC`).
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
        scenario_models: tuple[ReducedModel, ...] = (),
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
        if node_model is not None:
            self.node_model = node_model
        elif options.model_anchor == "target":
            self.node_model = _anchored_model(model, self.x_target)
        else:
            self.node_model = _node_model(model)
        for sm in scenario_models:
            if sm.features != model.features:
                raise InvalidValue(
                    f"scenario model features {sm.features} differ from the task model's {model.features}"
                )
        anchor = _anchored_model if options.model_anchor == "target" else (lambda m, _x: _node_model(m))
        self.scenario_node_models = tuple(anchor(sm, self.x_target) for sm in scenario_models)
        self.solver = _solver(
            self.node_model, options, self.x_target, state_weights(model, options), self.scenario_node_models
        )
        self.command = np.zeros(model.n_actions)
        self.solution: Any = None
        self._tick = 0
        self._elapsed = options.solve_every * control_dt
        tau = options.feature_filter_s
        self._alpha = 1.0 if tau <= 0 else 1.0 - math.exp(-control_dt / tau)
        tb = options.com_bias_time_s
        self._beta = 0.0 if tb <= 0 else 1.0 - math.exp(-control_dt / tb)
        self.bias = 0.0
        self.input_disturbance = np.zeros(model.n_actions)
        com = [i for i, f in enumerate(model.features) if f in ("com_rel_roller.x", "com.x")]
        if self._beta > 0 and not com:
            raise InvalidValue(
                f"com_bias_time_s needs a CoM position feature (com_rel_roller.x or com.x); the model has {model.features}"
            )
        self._com = com[0] if com else -1
        self._started = False
        self.x_hat = np.array(self.x_target)
        linear = self.node_model if node_model is None else _node_model(model)
        self.observer: Any = None
        self.observer_error = ""
        if options.observer != "none":
            try:
                self.observer = _observer(model, linear, options, control_dt)
            except InvalidValue as exc:  # e.g. no continuous model: run with the low-pass
                if "no continuous model" not in str(exc):
                    raise
                self.observer_error = str(exc)
                LOG.warning(
                    "rhc observer off (the 30 ms feature low-pass instead): %s; the task model's spectral radius "
                    "is %.3g per node -- a task model like this usually comes from model-building rollouts that "
                    "blew up (check them: python -m ipcontrol.experiments.bongo g --plant PLANT)",
                    exc,
                    float(np.abs(np.linalg.eigvals(linear.A)).max()),
                )
        self.adapter: Any = None
        self.adapt_delta = np.zeros(0)
        self.adapt_recondense_s: list[float] = []
        if options.adapts_roller_column() and self.observer is not None:
            from ipcontrol.policies.rhc.adaptation import RollerColumnEstimator

            if "roller.x" not in model.features:
                raise InvalidValue(f"adapt_roller_column needs the roller.x feature; the model has {model.features}")
            self._adapt_rows = tuple(i for i, f in enumerate(model.features) if f.startswith("com"))
            if not self._adapt_rows:
                raise InvalidValue(f"adapt_roller_column needs a CoM feature (com...); the model has {model.features}")
            self._adapt_column = model.features.index("roller.x")
            self._adapt_base = self.node_model
            self.adapt_delta = np.zeros(len(self._adapt_rows))
            self.adapter = RollerColumnEstimator.from_observer(
                self.observer,
                self._adapt_rows,
                self._adapt_column,
                max(1, round(options.node_dt / control_dt)),
                forgetting=options.adapt_forgetting,
                prior=options.adapt_prior,
                max_delta=options.adapt_max,
                gate=options.adapt_gate,
                scale=options.adapt_scale,
                holdoff=options.adapt_holdoff,
                intercept=options.adapt_intercept,
                start_tick=round(options.adapt_start_s / control_dt),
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
        if observer is not None:
            est = observer.update(raw, self.command)  # the command applied since the last tick
            self.x_hat, self.bias, self._started = est.x, float(est.d[0]), True
            if est.d_u.size:
                self.input_disturbance = est.d_u
        else:
            if self._beta > 0:
                if not self._started:
                    self.bias = 0.0
                self.bias += self._beta * (float(raw[self._com]) - self.bias)
                raw = raw.copy()
                raw[self._com] -= self.bias
            if not self._started:
                self.x_hat, self._started = raw, True
            else:
                self.x_hat = self.x_hat + self._alpha * (raw - self.x_hat)
        if self._tick % self.options.solve_every == 0:
            off = self.input_disturbance if observer is not None and observer.n_input else None
            sol = self.solution = self.solver.solve(self.x_hat, elapsed=self._elapsed, action_offset=off)
            self.command = np.asarray(sol.u0, dtype=float)
        if self.adapter is not None:
            self._adapt()
        self._tick += 1
        return self.command

    def _adapt(self) -> None:
        """Feed the column estimator; re-condense with the corrected model when its
        estimate moved more than ``adapt_threshold`` (at most once per node)."""
        from ipcontrol.policies.rhc.adaptation import corrected_model, recondense

        est = self.adapter.update(self.x_hat, self.command + self.input_disturbance)
        if est is None or np.max(np.abs(est.delta - self.adapt_delta)) <= self.options.adapt_threshold:
            return
        t0 = time.perf_counter()
        self.node_model = corrected_model(self._adapt_base, self._adapt_rows, self._adapt_column, est.delta)
        recondense(self.solver, self.node_model)
        self.adapt_delta = est.delta
        self.adapt_recondense_s.append(time.perf_counter() - t0)

    def set_command(self, a: np.ndarray) -> None:  # the top level takes no command
        raise InvalidValue("the rhc task policy is the top of its cascade and takes no command")


class BongoRHCController:
    """Controller ``rhc`` (module docstring).

    Args:
        world: the controller's model instance.
        options: the options.
        com_offset_x: CoM-estimate offset [m].
        model_world: the world the task model is built on (default: an instance of
            ``world``; ``--mass-error-scope models`` passes the mass-perturbed one);
            ``options.model_mass_bias`` scales its masses in place.
        cache: model cache (share it to reuse models across controllers).
    """

    name = "rhc"

    def __init__(
        self,
        world: World,
        options: BongoOptions | None = None,
        com_offset_x: float = 0.0,
        model_world: World | None = None,
        cache: ModelCache | None = None,
    ) -> None:
        if not world.has_roller:
            raise InvalidValue(f"the rhc controller needs the bongo task (a roller), not {world.task!r}")
        self.world = world
        self.options = opt = (options or BongoOptions()).validate()
        self.model_world = world.instance() if model_world is None else model_world
        if opt.model_mass_bias:
            self.model_world.scale_masses(mass_bias_factors(self.model_world, opt))
        self.reference_qpos = self._reference(world)
        # the model building finds its own reference pose on its own (possibly
        # mass-perturbed) model, so that the task model is linearized at an
        # equilibrium of the model it describes (thesis §6.2.1, §6.3)
        self.model_reference_qpos = self._reference(self.model_world)
        self.cache = cache if cache is not None else ModelCache()
        self.nonlinear: Any = None
        self.nonlinear_stats: Any = None
        self.scenario_build_s = 0.0
        self.com_offset_x = float(com_offset_x)
        self.cascade = Cascade(
            world,
            [self._base_level(opt), *self._damper_levels(opt), self._task_level(opt)],
            model_world=self.model_world,
            cache=self.cache,
        )
        self._int: dict[str, float] = {}
        self._keys: list[str] = []
        self._keys_for: Any = None
        self._vals: list[float] = []
        self._internals_stale = False
        self._fill_internals()

    def _reference(self, world: World) -> np.ndarray:
        if self.options.reference == "balanced":
            return balanced_reference(world)
        return world.stance_qpos()

    def _base_level(self, opt: BongoOptions) -> Level:
        running = opt.base_options(self.reference_qpos)
        modelled = opt.base_options(self.model_reference_qpos)

        def make(w: World, _m: ReducedModel | None) -> BasePosePolicy:
            return BasePosePolicy(w, running if w is self.world else modelled)

        return Level("base", make)

    def _damper_levels(self, opt: BongoOptions) -> list[Level]:
        """The rate damper between the base and the task policy (``roller_damping > 0``),
        else none."""
        if not opt.roller_damping:
            return []

        def make(w: World, _m: ReducedModel | None) -> Any:
            return roller_damper(w, opt)

        return [Level("damper", make, needs_model=False)]  # it plans nothing

    def _task_spec(self, opt: BongoOptions) -> ModelSpec:
        feats: tuple[str | Feature, ...] = (REDUCED_MODELS[opt.reduced_model],)
        if board_angle_state(self.world, opt):
            feats = (*feats, "board.angle")
        if opt.pose_state:
            feats = (*feats, *task_pose_features(self.world, opt, self.reference_qpos))
        return ModelSpec(
            feats,
            opt.actions,
            interval=opt.node_dt,
            reference_qpos=tuple(float(x) for x in self.model_reference_qpos),
        )

    def _task_level(self, opt: BongoOptions) -> Level:
        spec = self._task_spec(opt)
        feats = spec.features
        if opt.task_state == "full":
            return Level("rhc", lambda w, _m: self._full_state_task(opt, w, feats), needs_model=False)

        def make(w: World, m: ReducedModel | None) -> TaskPolicy:
            assert m is not None
            if opt.roller_column_factor != 1.0:
                m = scale_roller_column(m, opt.roller_column_factor)
            node_model = self._nonlinear_model(opt, m, feats) if opt.model != "linear" else None
            scenarios = self._scenario_models(opt, feats) if opt.scenarios else ()
            return TaskPolicy(
                w,
                m,
                opt,
                self.com_offset_x,
                features=feats,
                target_qpos=self.reference_qpos,
                node_model=node_model,
                scenario_models=scenarios,
            )

        return Level("rhc", make, spec)

    def _full_state_task(self, opt: BongoOptions, w: World, feats: tuple[str | Feature, ...]) -> Any:
        """The full-state task policy (``task_state="full"``, :mod:`ipcontrol.cascade.bongo_full`):
        the loop beneath (plant + base policy + damper on the model world) linearized at
        its reference over one node, costed on ``feats`` with the reduced variant's weights."""
        from ipcontrol.cascade import bongo_full as bf
        from ipcontrol.policies.rhc import NodeModel

        mw = self.model_world
        ref = self.model_reference_qpos
        system = task_loop(PlantSystem(mw, 0.001), BasePosePolicy(mw, opt.base_options(ref)), opt)
        x_ref = system.project(SystemState(np.array(ref), np.zeros(mw.nv), system.reference_state().internal))
        fmap = FeatureMap(mw, resolve_features(mw, list(feats)))
        names, units = tuple(f.name for f in fmap.features), tuple(f.unit for f in fmap.features)
        weights = state_weights(_FeatureList(names, units, len(names)), opt)  # type: ignore[arg-type]
        fsm = bf.full_state_model(system, x_ref, fmap, weights, opt.node_dt)
        self.full_state_model = fsm
        zero = np.zeros(fsm.n_states)
        solver = _solver(NodeModel(fsm.A, fsm.B, zero, zero), opt, zero, fsm.weights)
        LOG.info("rhc: full-state task model (%d states) built in %.2f s", fsm.n_states, fsm.build_s)
        return bf.FullStateTaskPolicy(
            w, fsm, solver, self.com_offset_x, opt.feature_filter_s, solve_every=opt.solve_every
        )

    def _scenario_models(self, opt: BongoOptions, feats: tuple[str | Feature, ...]) -> tuple[ReducedModel, ...]:
        """The task models of ``opt.scenarios`` scenario worlds (copies of the model world
        with its masses perturbed again, :func:`~ipcontrol.policies.rhc.scenario.scenario_worlds`),
        each reduced as the cascade reduces the nominal one: the base policy on that
        world about its own balanced reference, the same features, actions and interval."""
        from ipcontrol.models.actions import resolve_actions
        from ipcontrol.policies.rhc.scenario import scenario_worlds

        t0 = time.perf_counter()
        out = []
        if opt.scenario_epsilon:  # the model world shifted both ways along ε's mass direction
            worlds = []
            for sign in (1.0, -1.0):
                w = self.model_world.instance()
                w.model.body_mass[:] = self.model_world.model.body_mass
                w.model.body_inertia[:] = self.model_world.model.body_inertia
                w.scale_masses(mass_bias_factors(w, opt, sign * opt.scenario_epsilon))
                worlds.append(w)
        else:
            worlds = scenario_worlds(self.model_world, opt.scenarios, opt.scenario_mass_error, opt.scenario_seed)
        for w in worlds:
            ref = self._reference(w)
            system = task_loop(PlantSystem(w, 0.001), BasePosePolicy(w, opt.base_options(ref)), opt)
            acts = resolve_actions(w, list(opt.actions), system.input_kind, system.input_size)
            x_ref = system.project(SystemState(np.array(ref), np.zeros(w.nv), system.reference_state().internal))
            out.append(
                self.cache.get(system, resolve_features(w, list(feats)), acts, x_ref=x_ref, interval=opt.node_dt)
            )
        self.scenario_build_s = time.perf_counter() - t0
        LOG.info("rhc: built %d scenario task models in %.2f s", len(out), self.scenario_build_s)
        return tuple(out)

    def _nonlinear_model(self, opt: BongoOptions, model: ReducedModel, feats: tuple[str | Feature, ...]) -> Any:
        """The ``relinearize``/``library`` node-model callable, on the model-building
        closed loop (the base policy on the model world, as the cascade reduces it)."""
        from ipcontrol.cascade import bongo_models as bm
        from ipcontrol.models.actions import resolve_actions
        from ipcontrol.policies.rhc import library_model

        mw = self.model_world
        system = task_loop(PlantSystem(mw, 0.001), BasePosePolicy(mw, opt.base_options(self.model_reference_qpos)), opt)
        fmap = FeatureMap(mw, resolve_features(mw, list(feats)))
        acts = resolve_actions(mw, list(opt.actions), system.input_kind, system.input_size)
        scales = np.array([1.0 / math.sqrt(q) for q in state_weights(model, opt)])
        if opt.model == "relinearize":
            self.nonlinear = bm.GridRelinearization(
                system, fmap, acts, opt.node_dt, model, opt.relinearize_cell * scales, cache=self.cache
            )
            self.nonlinear_stats = self.nonlinear.stats
            return self.nonlinear
        offsets = {model.features.index(f): o for f, o in LIBRARY_OFFSETS.items() if f in model.features}
        points = bm.library_points(model, offsets)
        self.nonlinear, self.nonlinear_stats = bm.build_library(
            system, fmap, acts, opt.node_dt, model, points, scales, cache=self.cache
        )
        return library_model(self.nonlinear)

    @classmethod
    def from_context(cls, context: Any) -> BongoRHCController:
        from ipcontrol.sim.runner import model_world_for

        opts = BongoOptions.from_dict(dict(context.config.controller_options))
        return cls(context.world, opts, float(context.com_offset[0]), model_world=model_world_for(context))

    # ------------------------------------------------------------------ re-tuning
    def set_gain_scale(self, kp: float, kd: float) -> list[Any]:
        """Re-tune the base policy (stiffness ×kp, damping ×kd); rebuilds the task
        model (exactly the model above the base level).  Returns the build events."""
        self.options = dataclasses.replace(self.options, gain_scale_kp=kp, gain_scale_kd=kd).validate()
        return self.cascade.replace(0, self._base_level(self.options))

    @property
    def task(self) -> TaskPolicy:
        return self.cascade.top  # type: ignore[no-any-return]

    @property
    def model(self) -> ReducedModel:
        m = self.cascade.models[-1]
        assert m is not None
        return m

    # ------------------------------------------------------------------ the tick
    def compute(self, state: EstimatedState) -> np.ndarray:
        tau = self.cascade.compute(state)
        self._internals_stale = True  # gathered when asked for (:meth:`internals`)
        return tau

    def _fill_internals(self) -> None:
        """Gather the last tick's diagnostics into one list of floats (the values of
        :meth:`internals`, in the order of its keys; the keys are built again only
        when the task policy or the number of values changes)."""
        task = self.cascade.policies[-1]
        sol = task.solution
        adapt = getattr(task, "adapt_delta", ())
        adapter = getattr(task, "adapter", None)
        x_hat = task.x_hat
        if len(x_hat) != len(task.model.features):
            raise ValueError(f"the task state has {len(x_hat)} values for the features {task.model.features}")
        stats = self.nonlinear_stats
        vals = x_hat.tolist()  # Python floats: float(v) of each
        two = len(task.command) > 1
        if two:  # the second action right after the first (the key list gets u1)
            vals += [float(task.command[0]), float(task.command[1])]
        else:
            vals.append(float(task.command[0]))
        if sol is None:
            vals += [-1.0, 0.0, 0.0, 0.0]
        else:
            vals += [
                _STATUS_CODE.get(sol.status, 9.0),
                float(sol.iterations),
                float(sol.cost),
                float(sol.solve_us),
            ]
        vals += [float(stats.builds), float(stats.failures)] if stats is not None else [0.0, 0.0]
        vals += [
            float(task.bias),
            float(task.input_disturbance[0]),
            *((float(task.input_disturbance[1]),) if two else ()),
            1.0 if getattr(task, "observer", None) is not None else 0.0,
        ]
        if len(adapt):
            vals += [float(v) for v in adapt]
        if adapter is not None:
            vals.append(float(adapter.rejected))
        base = self.cascade.base
        vals += [float(base.internal("qp_status")), float(base.internal("fallbacks"))]
        if task is not self._keys_for or len(vals) != len(self._keys):
            keys = [f"x.{name}" for name in task.model.features]
            keys += ["u0", "u1"] if two else ["u0"]
            keys += ["rhc_status", "rhc_iterations", "rhc_cost", "rhc_solve_us", "model_builds"]
            keys += ["model_failures", "com_bias", "input_disturbance"]
            keys += ["input_disturbance_1"] if two else []
            keys += ["observer_active"]
            keys += [f"adapt_delta.{i}" for i in range(len(adapt))]
            keys += ["adapt_rejected"] if adapter is not None else []
            keys += ["base_qp_status", "base_fallbacks"]
            self._keys, self._keys_for = keys, task
        self._vals = vals

    def internals(self) -> dict[str, float]:
        """The diagnostics of the last tick (gathered here, not in :meth:`compute`: the
        same values, read from the levels' state after the last tick)."""
        if self._internals_stale:
            self._fill_internals()
            self._internals_stale = False
        self._int.update(zip(self._keys, self._vals, strict=True))
        return dict(self._int)

    def internals_into(self, out: np.ndarray) -> None:
        """Write :meth:`internals`' values, in its key order, into ``out`` (e.g. the
        trace row's controller columns), without building the dictionary.  Valid while
        the keys are those :meth:`internals` returned (the runner checks once)."""
        if self._internals_stale:
            self._fill_internals()
            self._internals_stale = False
        out[:] = self._vals
