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

from dataclasses import dataclass

import numpy as np

from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.base import ControllerContext
from ipcontrol.world.world import World


@dataclass(frozen=True)
class PDGains:
    """Options of :class:`JointPDController` (``controller_options`` keys).

    Attributes:
        kp_per_limit: stiffness per unit of torque limit [1/rad].
        damping_ratio: ζ of each joint's PD loop about its own inertia.
        gravity_compensation: add the constrained gravity compensation torques.
        reference: ``"initial"`` holds the joint angles measured at the first tick
            (the pose the trial starts in); ``"stance"`` holds the world's stance.
    """

    kp_per_limit: float = 2.0
    damping_ratio: float = 1.0
    gravity_compensation: bool = True
    reference: str = "initial"


def gravity_compensation(
    state: DynamicsState, unactuated_dofs: np.ndarray, unactuated_weight: float = 1e6
) -> np.ndarray:
    """Minimum-norm joint torques that hold the current state against the bias
    forces, with the contact constraints carrying the unactuated rows [N·m].

    With MuJoCo's sign convention (M q̈ + bias = Sᵀτ + Jcᵀλ) and q̈ = 0, the
    actuated rows give τ = bias_a − Jc_aᵀλ and the unactuated rows must satisfy
    Jc_uᵀλ = bias_u.  We minimise |τ|² + w |bias_u − Jc_uᵀλ|² over λ (a small
    normal-equation solve in the constraint space), so the unactuated rows hold in
    the least-squares sense even where the constraint set cannot carry them all.
    Assumes one actuator per actuated joint (S is a selection)."""
    S = state.actuation
    act = np.flatnonzero(np.any(S != 0.0, axis=1))
    Jc = state.jc
    Ja, Ju = Jc[:, act], Jc[:, unactuated_dofs]
    ga, gu = state.bias[act], state.bias[unactuated_dofs]
    w = unactuated_weight
    lhs = Ja @ Ja.T + w * (Ju @ Ju.T) + 1e-9 * np.eye(Jc.shape[0])
    lam = np.linalg.solve(lhs, Ja @ ga + w * (Ju @ gu))
    tau_joint = ga - Ja.T @ lam
    # map joint-space torques to actuator inputs (S restricted to the actuated rows)
    return np.linalg.solve(S[act], tau_joint)


class JointPDController:
    """Joint PD servo about the stance with constrained gravity compensation.

    Args:
        world: the controller's model instance.
        gains: controller options.
    """

    name = "pd"

    def __init__(self, world: World, gains: PDGains | None = None) -> None:
        self.world = world
        self.gains = gains or PDGains()
        g = self.gains
        if not np.isfinite(g.kp_per_limit) or g.kp_per_limit < 0:
            raise InvalidValue(f"kp_per_limit must be a finite non-negative number, got {g.kp_per_limit!r}")
        if not np.isfinite(g.damping_ratio) or g.damping_ratio < 0:
            raise InvalidValue(f"damping_ratio must be a finite non-negative number, got {g.damping_ratio!r}")
        if g.reference not in ("initial", "stance"):
            raise InvalidChoice("pd reference", g.reference, ("initial", "stance"))
        self._hold_first = g.reference == "initial"
        self.dynamics = DynamicsModel(world)
        self.unactuated = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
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
        if delta.shape != self._command.shape or not np.all(np.isfinite(delta)):
            raise InvalidValue(f"pose command must be {self._command.shape[0]} finite numbers [rad], got {delta.shape}")
        self._command = delta.copy()

    @classmethod
    def from_context(cls, context: ControllerContext) -> JointPDController:
        opts = dict(context.config.controller_options)
        valid = tuple(PDGains.__dataclass_fields__)
        for key in opts:
            if key not in valid:
                raise InvalidChoice("pd controller option", key, valid)
        return cls(context.world, PDGains(**opts))

    def compute(self, state: EstimatedState) -> np.ndarray:
        w = self.world
        q = state.qpos[w.actuated_qpos]
        v = state.qvel[w.actuated_dofs]
        if self._hold_first:
            self.q_ref = q.copy()
            self._hold_first = False
        err = self.q_ref + self._command - q
        tau = self.kp * err - self.kd * v
        if self.gains.gravity_compensation:
            dyn = self.dynamics.state(state.qpos, state.qvel, state.time)
            tau_g = gravity_compensation(dyn, self.unactuated)
            tau = tau + tau_g
            self._last_gravity_norm = float(np.linalg.norm(tau_g))
        self._last_error_norm = float(np.linalg.norm(err))
        return tau

    def internals(self) -> dict[str, float]:
        return {"pose_error_norm": self._last_error_norm, "gravity_torque_norm": self._last_gravity_norm}
