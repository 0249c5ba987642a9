"""Gravity compensation plus stiff joint PD about the stance: the "stiff PD-servo"
of thesis §6.1.1, and the first controller of the library.

τ = Kp (q_ref − q) − Kd q̇ + τ_g, where τ_g cancels gravity and velocity-product
forces at the actuated joints with the task's contact constraints taking the load
on the unactuated coordinates (floating base, props): the minimum-norm solution of
Sᵀτ_g + Jcᵀλ = bias(q, q̇) in the least-squares sense over the unactuated rows
(§3.2 eq. 3.1 with q̈ = 0).  Kp_i = ``kp_per_limit`` × (torque limit of joint i);
Kd_i = 2 ζ sqrt(Kp_i M_ii) from the inertia matrix at the stance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ipcontrol import _compiled
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.dynamics.gravity import ConstrainedGravityCompensation
from ipcontrol.dynamics.gravity import gravity_compensation as gravity_compensation
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.options import OptionGroup, from_dict, option
from ipcontrol.policies.base import ControllerContext
from ipcontrol.systems import ClosedLoop, PlantSystem
from ipcontrol.world.world import World

PD_REFERENCES: tuple[str, ...] = ("initial", "stance")
"""What the servo holds: ``"initial"`` -- the joint angles measured at the first tick
(the pose the trial starts in); ``"stance"`` -- the world's stance."""


@dataclass(frozen=True)
class PDOptions(OptionGroup):
    """Options of :class:`JointPDController` (the ``pd`` controller's options)."""

    kp_per_limit: float = option(2.0, "joint stiffness per unit of the joint's torque limit", unit="1/rad", lo=0)
    damping_ratio: float = option(1.0, "damping ratio of each joint's PD loop about its own inertia", lo=0)
    gravity_compensation: bool = option(True, "add the constrained gravity-compensation torques")
    reference: str = option(
        "initial", "the pose held: the first tick's joint angles, or the stance", choices=PD_REFERENCES
    )


class JointPDController:
    """Joint PD servo about the stance with constrained gravity compensation.

    Args:
        world: the controller's model instance.
        options: its options (default: :class:`PDOptions`'s defaults).
    """

    name = "pd"

    def __init__(self, world: World, options: PDOptions | None = None) -> None:
        self.world = world
        self.options = options if options is not None else PDOptions()
        g = self.options
        self._hold_first = g.reference == "initial"
        self.dynamics = DynamicsModel(world)
        self.unactuated = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
        self._gravity = ConstrainedGravityCompensation(self.dynamics.actuation, self.unactuated)
        self.q_ref = world.stance_joint_angles()
        self.kp = g.kp_per_limit * world.torque_limits
        stance = self.dynamics.state(world.stance_qpos(), np.zeros(world.nv))
        m_diag = np.diag(stance.mass_matrix)[world.actuated_dofs]
        self.kd = 2.0 * g.damping_ratio * np.sqrt(self.kp * m_diag)
        self._last_gravity_norm = 0.0
        self._last_error_norm = 0.0
        self._command = np.zeros(len(self.q_ref))

    command_kind = "pose"
    """The command is a joint-pose displacement added to the reference [rad]."""

    @property
    def command(self) -> np.ndarray:
        """The current pose command: displacement of ``q_ref`` [rad] (zeros by default)."""
        return self._command.copy()

    def set_command(self, delta_q: np.ndarray) -> None:
        """Set the pose command: the servo tracks ``q_ref + delta_q`` [rad] (actuated-joint order)."""
        delta = np.asarray(delta_q, dtype=float)
        if delta.shape != self._command.shape or not _compiled.all_finite(delta):
            raise InvalidValue(f"pose command must be {self._command.shape[0]} finite numbers [rad], got {delta.shape}")
        self._command = delta.copy()

    @classmethod
    def from_context(cls, context: ControllerContext) -> JointPDController:
        """On the context's world, with ``context.options`` (else the options read from
        ``context.config.controller_options``)."""
        options = context.options
        if not isinstance(options, PDOptions):
            options = from_dict(PDOptions, context.config.controller_options)
        return cls(context.world, options)

    def compute(self, state: EstimatedState) -> np.ndarray:
        w = self.world
        q = state.qpos[w.actuated_qpos]
        v = state.qvel[w.actuated_dofs]
        if self._hold_first:
            self.q_ref = q.copy()
            self._hold_first = False
        err = self.q_ref + self._command - q
        tau = self.kp * err - self.kd * v
        if self.options.gravity_compensation:
            dyn = self.dynamics.state(state.qpos, state.qvel, state.time)
            tau_g = self._gravity(dyn)
            tau = tau + tau_g
            # |x| as np.linalg.norm computes it (sqrt of x·x), without its wrapper
            self._last_gravity_norm = math.sqrt(float(tau_g.dot(tau_g)))
        self._last_error_norm = math.sqrt(float(err.dot(err)))
        return tau

    def internals(self) -> dict[str, float]:
        return {"pose_error_norm": self._last_error_norm, "gravity_torque_norm": self._last_gravity_norm}


def pd_closed_loop(world: World, control_dt: float = 0.001, **options: object) -> ClosedLoop:
    """The plant of ``world`` closed by the joint PD servo (:class:`JointPDController`);
    input: a joint-pose displacement of its reference.

    The PD holds the world's stance (``reference="stance"`` unless given), so that the
    model does not depend on the state the first rollout starts from.  ``options`` are
    :class:`PDOptions` fields."""
    fields = {"reference": "stance", **options}
    return ClosedLoop(PlantSystem(world, control_dt), JointPDController(world, PDOptions(**fields)))  # type: ignore[arg-type]
