"""The thesis's bongo-board controller (§4.6, §6.2.1): controller ``rhc``.

A two-level :class:`~ipcontrol.cascade.Cascade`:

- level 0, the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePosePolicy`)
  with the ``board_tilt`` action basis, about a reference pose that puts the CoM over
  the roller (:func:`balanced_reference`);
- level 1, the receding-horizon task policy
  (:class:`ipcontrol.policies.rhc.RecedingHorizonController`) planning with the reduced
  model of the plant closed by level 0: the fixed-body features (roller position and
  lateral CoM relative to it, with their rates; thesis Table 3.1) and the board-tilt
  command, built once at configuration time through the model cache.

Per tick the task policy evaluates the features on the controller's estimate (plus
the configured CoM-estimate offset), solves its horizon every ``solve_every`` ticks
(default 1: every tick, warm-started) and sets ``u0`` as the base policy's command.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ipcontrol.cascade.core import Cascade, Level, ModelSpec
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import Feature, FeatureContext, FeatureMap, resolve_features
from ipcontrol.models.reduce import Inflation, ReducedModel
from ipcontrol.policies.base_pose.inflation import board_tilt_basis
from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy
from ipcontrol.systems import PlantSystem
from ipcontrol.systems.base import SystemState
from ipcontrol.world.world import World

REDUCED_MODELS: dict[str, str] = {"fixed-body": "fixed_body", "free-body": "free_body", "two-link": "two_link"}
"""``--reduced-model`` choices → feature sets (thesis Table 3.1)."""
MODEL_KINDS: tuple[str, ...] = ("linear",)
"""Task-model variants implemented (``relinearize`` and ``library`` are not yet)."""
MODEL_KINDS_PLANNED: tuple[str, ...] = ("relinearize", "library")

STATE_SCALES: dict[str, float] = {"m": 0.05, "rad": 0.05, "m/s": 0.2, "rad/s": 0.2}
"""Default characteristic size of a feature by its unit (the CoM-relative position,
tighter, gets 0.02 m and its rate 0.1 m/s)."""
_STATUS_CODE = {"optimal": 0.0, "max_iterations": 1.0, "infeasible_held": 2.0, "solver_failed_held": 3.0}


@dataclass(frozen=True)
class BongoOptions:
    """Options of the ``rhc`` controller (the ``controller_options`` keys).

    Attributes:
        horizon: RHC nodes.
        node_dt: node spacing = reduced-model interval [s].
        model: task-model variant (:data:`MODEL_KINDS`).
        reduced_model: feature set (:data:`REDUCED_MODELS`).
        gain_scale_kp, gain_scale_kd: factors on the base policy's stiffness and damping.
        solve_every: ticks between RHC solves (the command is held between).
        com_bias_time_s: time constant [s] of the CoM-estimate bias estimator (0: off,
            our addition): the bias is the low-passed CoM-relative feature, and it is
            subtracted from it -- balanced, the true CoM cannot stay off the roller, so
            the long-run mean of its estimate is the estimate's error.
        pose_state: add the body's pose along the command axis and its rate
            (:func:`pose_features`) to the reduced model's features.
        feature_filter_s: time constant of the first-order low-pass on the estimated
            features [s] (0: none).  The estimator's rate noise (≈ 0.03 m/s with the
            realistic sensor defaults) otherwise drives the action to its bounds.
        action_bound: |u| bound of the task policy [board_tilt command units].
        state_scale: per-feature characteristic size; the state cost is ``1/scale²``
            (default: :data:`STATE_SCALES` by feature unit).
        action_weight, action_rate_weight, decay, terminal_weight: RHC costs.
        reference: ``"balanced"`` (CoM over the roller, :func:`balanced_reference`) or ``"stance"``.
        base: base-policy options (``BasePolicyOptions`` keys; ``action_basis`` is board_tilt).
    """

    horizon: int = 12
    node_dt: float = 0.2
    model: str = "linear"
    reduced_model: str = "fixed-body"
    gain_scale_kp: float = 1.0
    gain_scale_kd: float = 1.0
    solve_every: int = 1
    feature_filter_s: float = 0.03
    com_bias_time_s: float = 0.0
    pose_state: bool = True
    action_bound: float = 0.1
    state_scale: tuple[float, ...] | None = None
    action_weight: float = 400.0
    action_rate_weight: float = 0.1
    decay: float = 0.9
    terminal_weight: float = 10.0
    reference: str = "balanced"
    base: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, opts: dict[str, Any]) -> BongoOptions:
        valid = tuple(f.name for f in dataclasses.fields(cls))
        for key in opts:
            if key not in valid:
                raise InvalidChoice("rhc controller option", key, valid)
        return cls(**opts).validate()

    def validate(self) -> BongoOptions:
        if self.model in MODEL_KINDS_PLANNED:
            raise InvalidValue(
                f"rhc model {self.model!r} is not implemented yet; implemented: {', '.join(MODEL_KINDS)}"
            )
        if self.model not in MODEL_KINDS:
            raise InvalidChoice("rhc model", self.model, MODEL_KINDS + MODEL_KINDS_PLANNED)
        if self.reduced_model not in REDUCED_MODELS:
            raise InvalidChoice("reduced model", self.reduced_model, tuple(REDUCED_MODELS))
        if self.reference not in ("balanced", "stance"):
            raise InvalidChoice("rhc reference", self.reference, ("balanced", "stance"))
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 100):
            raise InvalidValue(f"horizon must be an integer in [1, 100] nodes, got {self.horizon!r}")
        if not (isinstance(self.solve_every, int) and self.solve_every >= 1):
            raise InvalidValue(f"solve_every must be an integer >= 1, got {self.solve_every!r}")
        for name in ("node_dt", "gain_scale_kp", "gain_scale_kd", "action_bound"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidValue(f"rhc option {name} must be a positive number, got {v!r}")
        for name in ("action_weight", "action_rate_weight", "terminal_weight", "feature_filter_s", "com_bias_time_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidValue(f"rhc option {name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.decay, int | float) and 0 < self.decay <= 1):
            raise InvalidValue(f"rhc option decay must be in (0, 1], got {self.decay!r}")
        if "action_basis" in self.base and self.base["action_basis"] != "board_tilt":
            raise InvalidValue("the rhc controller's base policy uses the board_tilt basis")
        return self

    def base_options(self, reference_qpos: np.ndarray | None) -> BasePolicyOptions:
        """The base policy's options with the gain scales applied.

        Stiffness ×``gain_scale_kp`` (``Kp``); damping ×``gain_scale_kd``: the modal
        damping is ``Ks·2√(k m)``, so ``Ks`` is scaled by ``gain_scale_kd/√gain_scale_kp``."""
        opts = dict(self.base)
        opts["action_basis"] = "board_tilt"
        b = BasePolicyOptions.from_dict(opts)
        ref = None if reference_qpos is None else tuple(float(x) for x in reference_qpos)
        return dataclasses.replace(
            b,
            Kp=b.Kp * self.gain_scale_kp,
            Ks=b.Ks * self.gain_scale_kd / math.sqrt(self.gain_scale_kp),
            reference_qpos=ref if ref is not None else b.reference_qpos,
        ).validate()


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


def pose_features(world: World, basis: np.ndarray, q_ref: np.ndarray) -> tuple[Feature, Feature]:
    """The body's pose along the base policy's action axis and its rate.

    ``pose.board_tilt = Uⱼᵀ(q_j − q_ref,j)/|Uⱼ|²`` (the base policy's
    ``pose_displacement``: where the body *is* along the command axis, in command
    units) and its rate ``Uⱼᵀ q̇_j/|Uⱼ|²``.  Added to the fixed-body features, they give
    the task model the state of the base policy's pose response: a command changes
    the pose over ≈ 0.5 s, longer than one 0.2 s node, and a model without that state
    predicts the second and later nodes of a held command 40-60 % short (measured)."""
    u = np.asarray(basis, dtype=float)[world.actuated_dofs, 0]
    w = u / float(u @ u)
    qa = np.asarray(world.actuated_qpos)
    va = np.asarray(world.actuated_dofs)
    q0 = np.asarray(q_ref, dtype=float)[qa]

    def pos(ctx: FeatureContext) -> float:
        return float(w @ (ctx.data.qpos[qa] - q0))

    def rate(ctx: FeatureContext) -> float:
        return float(w @ ctx.data.qvel[va])

    return Feature.position("pose.board_tilt", pos, "cmd", "body pose along the board_tilt command axis", rate)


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
        for name, unit in zip(model.features, model.feature_units, strict=True):
            if name.startswith("pose."):
                scales.append(1.0 if name.endswith("_rate") else 0.2)
            elif name.startswith("com_rel_roller"):
                scales.append(0.1 if name.endswith("_rate") else 0.02)
            else:
                scales.append(STATE_SCALES.get(unit, 0.1))
    return tuple(1.0 / s**2 for s in scales)


def _solver(node_model: Any, options: BongoOptions, x_target: np.ndarray, q_diag: tuple[float, ...]) -> Any:
    from ipcontrol.policies.rhc import RecedingHorizonController, RHCOptions

    opts = RHCOptions(
        state_weight=q_diag,
        horizon=options.horizon,
        node_dt=options.node_dt,
        action_weight=options.action_weight,
        action_rate_weight=options.action_rate_weight,
        decay=options.decay,
        terminal_weight=options.terminal_weight,
        action_bound=options.action_bound,
        max_iterations=1,
    )
    return RecedingHorizonController(node_model, opts, x_target=x_target)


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
        self.solver = _solver(_node_model(model), options, self.x_target, state_weights(model, options))
        self.command = np.zeros(model.n_actions)
        self.solution: Any = None
        self._tick = 0
        self._elapsed = options.solve_every * control_dt
        tau = options.feature_filter_s
        self._alpha = 1.0 if tau <= 0 else 1.0 - math.exp(-control_dt / tau)
        tb = options.com_bias_time_s
        self._beta = 0.0 if tb <= 0 else 1.0 - math.exp(-control_dt / tb)
        self.bias = 0.0
        com = [i for i, f in enumerate(model.features) if f in ("com_rel_roller.x", "com.x")]
        if self._beta > 0 and not com:
            raise InvalidValue(
                f"com_bias_time_s needs a CoM position feature (com_rel_roller.x or com.x); the model has {model.features}"
            )
        self._com = com[0] if com else -1
        self._started = False
        self.x_hat = np.array(self.x_target)

    def features(self, state: EstimatedState) -> np.ndarray:
        """x̂ = R(estimate) + CoM-estimate offset (unfiltered)."""
        return self.fmap(SystemState(state.qpos, state.qvel)) + self.offset

    def internal_state(self) -> np.ndarray:
        """The feature filter's state: part of this level's closed-loop state (Fig. 4.5)
        if a level is stacked above it."""
        return self.x_hat.copy()

    def set_internal_state(self, x: np.ndarray) -> None:
        self.x_hat, self._started = np.array(x, dtype=float), True

    def compute(self, state: EstimatedState) -> np.ndarray:
        raw = self.features(state)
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
            self.solution = self.solver.solve(self.x_hat, elapsed=self._elapsed)
            self.command = np.asarray(self.solution.u0, dtype=float)
        self._tick += 1
        return self.command

    def set_command(self, a: np.ndarray) -> None:  # the top level takes no command
        raise InvalidValue("the rhc task policy is the top of its cascade and takes no command")


class BongoRHCController:
    """Controller ``rhc`` (module docstring).

    Args:
        world: the controller's model instance.
        options: the options.
        com_offset_x: CoM-estimate offset [m].
        model_world: the world the task model is built on (default: an instance of
            ``world``; ``--mass-error-scope models`` passes the mass-perturbed one).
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
        self.reference_qpos = self._reference(world)
        # the model building finds its own reference pose on its own (possibly
        # mass-perturbed) model, so that the task model is linearized at an
        # equilibrium of the model it describes (thesis §6.2.1, §6.3)
        self.model_reference_qpos = self._reference(self.model_world)
        self.cache = cache if cache is not None else ModelCache()
        self.com_offset_x = float(com_offset_x)
        self.cascade = Cascade(
            world,
            [self._base_level(opt), self._task_level(opt)],
            model_world=self.model_world,
            cache=self.cache,
        )
        self._int: dict[str, float] = {}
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

    def _task_level(self, opt: BongoOptions) -> Level:
        feats: tuple[str | Feature, ...] = (REDUCED_MODELS[opt.reduced_model],)
        if opt.pose_state:
            feats = (*feats, *pose_features(self.world, board_tilt_basis(self.world), self.reference_qpos))
        spec = ModelSpec(
            feats,
            ("command.0",),
            interval=opt.node_dt,
            reference_qpos=tuple(float(x) for x in self.model_reference_qpos),
        )

        def make(w: World, m: ReducedModel | None) -> TaskPolicy:
            assert m is not None
            return TaskPolicy(w, m, opt, self.com_offset_x, features=feats, target_qpos=self.reference_qpos)

        return Level("rhc", make, spec)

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
        self._fill_internals()
        return tau

    def _fill_internals(self) -> None:
        task = self.cascade.policies[-1]
        sol = task.solution
        for name, v in zip(task.model.features, task.x_hat, strict=True):
            self._int[f"x.{name}"] = float(v)
        self._int["u0"] = float(task.command[0])
        self._int["rhc_status"] = _STATUS_CODE.get(sol.status, 9.0) if sol is not None else -1.0
        self._int["rhc_iterations"] = float(sol.iterations) if sol is not None else 0.0
        self._int["rhc_cost"] = float(sol.cost) if sol is not None else 0.0
        self._int["com_bias"] = float(task.bias)
        base = self.cascade.base.internals()
        self._int["base_qp_status"] = float(base["qp_status"])
        self._int["base_fallbacks"] = float(base["fallbacks"])

    def internals(self) -> dict[str, float]:
        return dict(self._int)
