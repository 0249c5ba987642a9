"""Options of the bongo-board controller ``rhc`` (thesis §4.6, §6.2.1).

Five groups (``--set GROUP.KEY=VALUE``; ``ipcontrol options rhc`` lists them):

- ``rhc``: the receding-horizon task policy (horizon, node spacing, costs, bounds, how
  often it solves);
- ``task_model``: the model it plans with (its kind, reduced feature set, extra states,
  second action, reference pose);
- ``observer``: the offset-free state estimate of the task features;
- ``damper``: the roller-rate damper between the task and the base policy;
- ``base``: the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePolicyOptions`;
  its gains under ``base.gains``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.options import InvalidOption, OptionGroup, option
from ipcontrol.policies.base_pose.policy import BasePolicyOptions

REDUCED_MODELS: dict[str, str] = {"fixed-body": "fixed_body", "free-body": "free_body", "two-link": "two_link"}
"""``task_model.reduced_model`` choices → feature sets (thesis Table 3.1)."""
MODEL_KINDS: tuple[str, ...] = ("linear", "relinearize", "library")
"""``task_model.kind``: the single linear model; SQP over relinearizations at the
predicted states (:class:`~ipcontrol.tasks.bongo.models.GridRelinearization`); SQP over
the LWR library (:func:`~ipcontrol.tasks.bongo.models.build_library`)."""
TASK_STATES: tuple[str, ...] = ("reduced", "full")
"""``task_model.task_state``: the reduced features or the full state of the loop (§6.2.1)."""
BOARD_STATES: tuple[str, ...] = ("auto", "on", "off")
"""``task_model.board_state``: add the board angle to a feature set that lacks it.
``auto``: on the ``contact`` plant only, where the board is held to the roller by friction
contacts, not a rolling constraint, so roller and CoM positions do not fix the board's
angle (without it that plant's fixed-body task model has two unstable real modes)."""
SECOND_ACTIONS: tuple[str, ...] = ("none", "com_shift")
"""``task_model.second_action``: one action (the base policy's ``board_tilt`` command), or a
second one, the least-inertia lateral CoM shift with the board level and the roller still
(thesis §6.2.1: "one or two dimensions, depending on the trial")."""
REFERENCES: tuple[str, ...] = ("balanced", "stance")
"""``task_model.reference``: the pose with the CoM over the roller
(:func:`~ipcontrol.tasks.bongo.reference.balanced_reference`), or the stance."""
OBSERVERS: tuple[str, ...] = ("com_bias_input", "com_bias", "none")
"""``observer.kind``: the offset-free CoM-bias Kalman filter with an input-disturbance
state; the CoM bias only; none (the low-passed features as measured)."""
ROLLER_SCALE = 0.02
"""Default state scale of the roller position [m]."""
DEFAULT_DAMPER_GAIN = 0.5
"""Default gain of the roller-rate damper [board_tilt command units per m/s]."""


@dataclass(frozen=True)
class HorizonOptions(OptionGroup):
    """The receding-horizon task policy (thesis §4.10, eqs. 4.2-4.5): group ``rhc``."""

    horizon: int = option(12, "receding-horizon nodes", lo=1, hi=100)
    node_dt: float = option(0.2, "node spacing = the task model's interval", unit="s", gt=0)
    action_bound: float = option(0.1, "|u| bound of the board-tilt action [command units]", gt=0)
    second_action_bound: float = option(0.02, "|u| bound of the second action (CoM shift)", unit="m", gt=0)
    action_weight: float = option(25.0, "action cost (R)", lo=0)
    action_rate_weight: float = option(0.1, "action-rate cost, relative to R", lo=0)
    decay: float = option(0.9, "per-node decay of the state cost", gt=0, hi=1)
    terminal_weight: float = option(10.0, "factor on the last node's state cost", lo=0)
    state_scale: tuple[float, ...] | None = option(
        None, "per-feature characteristic size, state cost 1/scale² (none: by feature unit)", gt=0
    )
    roller_scale: float = option(ROLLER_SCALE, "state scale of roller.x when state_scale is none", unit="m", gt=0)
    solve_every: int = option(1, "ticks between solves (the command is held between)", lo=1)
    sqp_iterations: int = option(2, "SQP iterations per solve (task_model.kind relinearize, library)", lo=1, hi=20)


@dataclass(frozen=True)
class TaskModelOptions(OptionGroup):
    """The model the task policy plans with: group ``task_model``."""

    kind: str = option("linear", "task-model variant", choices=MODEL_KINDS)
    reduced_model: str = option("fixed-body", "feature set of the reduced model (Table 3.1)", choices=REDUCED_MODELS)
    task_state: str = option("reduced", "plan on the reduced features or the full state (§6.2.1)", choices=TASK_STATES)
    pose_state: bool = option(True, "add the body's pose along each action axis and its rate to the features")
    board_state: str = option("auto", "add board.angle to a feature set without it", choices=BOARD_STATES)
    second_action: str = option("none", "a second action: the lateral CoM shift", choices=SECOND_ACTIONS)
    relinearize_cell: float = option(
        0.5, "kind relinearize: grid cell size, a multiple of each feature's state scale", gt=0
    )
    reference: str = option("balanced", "reference pose", choices=REFERENCES)

    def check(self) -> None:
        if self.task_state == "full" and self.kind != "linear":
            raise InvalidOption("kind", f"task_state 'full' needs kind 'linear', got {self.kind!r}", self.kind)
        if self.task_state == "full" and self.second_action != "none":
            raise InvalidOption(
                "second_action", f"task_state 'full' needs one action (none), got {self.second_action!r}"
            )


@dataclass(frozen=True)
class ObserverOptions(OptionGroup):
    """The offset-free estimate of the task state (:mod:`ipcontrol.policies.rhc.observer`): group ``observer``."""

    kind: str = option("com_bias_input", "observer of the task features", choices=OBSERVERS)
    bias_noise: float = option(0.001, "random walk of the CoM bias [feature units/√s]", gt=0)
    input_noise: float = option(0.01, "random walk of the input disturbance [command units/√s]", gt=0)
    process_scale: float = option(1.0, "factor on the per-unit process noise", gt=0)
    feature_filter_s: float = option(0.03, "low-pass on the measured features without an observer", unit="s", lo=0)


@dataclass(frozen=True)
class DamperOptions(OptionGroup):
    """The roller-rate damper ``u − gain · roller.x_rate`` between the task and the base
    policy (:class:`~ipcontrol.policies.damping.RateDamper`): group ``damper``."""

    gain: float = option(DEFAULT_DAMPER_GAIN, "damper gain [command units per m/s] (0: no damper, two levels)", lo=0)
    filter_s: float = option(0.0, "low-pass on the damped rate (0: none)", unit="s", lo=0)


@dataclass(frozen=True)
class BongoOptions(OptionGroup):
    """Options of the ``rhc`` controller (module docstring)."""

    rhc: HorizonOptions = option(factory=HorizonOptions, doc="the receding-horizon task policy")
    task_model: TaskModelOptions = option(factory=TaskModelOptions, doc="the task model")
    observer: ObserverOptions = option(factory=ObserverOptions, doc="the task-state observer")
    damper: DamperOptions = option(factory=DamperOptions, doc="the roller-rate damper")
    base: BasePolicyOptions = option(factory=BasePolicyOptions, doc="the base pose policy")

    def check(self) -> None:
        basis = self.base.command.action_basis
        if basis not in ("none", self.action_basis):
            raise InvalidOption(
                "base.command.action_basis",
                f"the rhc controller's base policy uses the {self.action_basis} basis (task_model.second_action="
                f"{self.task_model.second_action!r}); got {basis!r} (leave it none)",
                basis,
            )

    @property
    def action_basis(self) -> str:
        """The base policy's action basis: ``board_tilt``, or ``board_tilt+com_shift``."""
        second = self.task_model.second_action
        return "board_tilt" if second == "none" else f"board_tilt+{second}"

    @property
    def n_actions(self) -> int:
        """The task policy's number of actions (1, or 2 with a second action)."""
        return 1 if self.task_model.second_action == "none" else 2

    @property
    def actions(self) -> tuple[str, ...]:
        """The task model's actions: ``("command.0",)`` or ``("command.0", "command.1")``."""
        return tuple(f"command.{i}" for i in range(self.n_actions))

    @property
    def action_bounds(self) -> float | tuple[float, float]:
        """The RHC's ``|u|`` bound, one per action."""
        r = self.rhc
        return r.action_bound if self.n_actions == 1 else (r.action_bound, r.second_action_bound)

    @property
    def action_weights(self) -> float | tuple[float, float]:
        """The RHC's action weight; with two actions ``action_weight · (action_bound / bound)²``
        each, so that each action at its bound costs the same."""
        r = self.rhc
        if self.n_actions == 1:
            return r.action_weight
        ratio = r.action_bound / r.second_action_bound
        return (r.action_weight, r.action_weight * ratio**2)

    def base_options(self, reference_qpos: np.ndarray | None) -> BasePolicyOptions:
        """The base policy's options: the ``base`` group with the action basis of
        ``task_model.second_action`` and the reference pose ``reference_qpos``."""
        base = self.base.replace(command=self.base.command.replace(action_basis=self.action_basis))
        return base.with_reference(reference_qpos)

    def with_gain_scale(self, kp: float, kd: float) -> BongoOptions:
        """The options with the base policy's stiffness ×``kp`` and damping ×``kd``
        (:meth:`~ipcontrol.policies.base_pose.GainOptions.scaled`; thesis Fig. 6.5)."""
        return self.replace(base=self.base.replace(gains=self.base.gains.scaled(kp, kd)))
