"""The thesis's seesaw configuration (§6.1.1): "actively controlled only the fourteen
joints in the lower body. The upper body was controlled by a stiff PD-servo policy
that maintained a nearly constant pose."

With ``posture.upper_body = "servo"`` the mixing controller's posture policy acts on
the legs' joints only (:func:`lower_body_joints`), and every other joint gets the
stance PD servo's torque (``ipcontrol.policies.pd.JointPDController``: Kp = 2 × its
torque limit per rad, critically damped, constrained gravity compensation, about the
pose the trial starts in).  The solve knows those torques: :class:`UpperBodyServo`
adds rows ``τ_j = τ_servo,j`` on them with a high weight, and the torques sent are the
servo's exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics.gravity import gravity_compensation
from ipcontrol.policies.mixing.problem import ActionRows
from ipcontrol.policies.mixing.subpolicies import MixingTick, check_weight
from ipcontrol.policies.pd import JointPDController
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

__all__ = ["UPPER_BODY_MODES", "UpperBodyServo", "lower_body_joints"]

UPPER_BODY_MODES: tuple[str, ...] = ("mixed", "servo")
"""``mixed``: every joint in the solve; ``servo``: only the legs' (§6.1.1)."""


def lower_body_joints(world: World) -> tuple[str, ...]:
    """The actuated joints on the chains from the humanoid's root body down to its
    soles (the legs), in actuated order, read off the world's kinematic tree."""
    m = world.model
    on_chain: set[int] = set()
    for body in world.sole_bodies.values():
        b = int(body)
        while b > 0:
            on_chain.add(b)
            b = int(m.body_parentid[b])
    return tuple(name for name in world.actuated_joints if int(m.jnt_bodyid[m.joint(name).id]) in on_chain)


@dataclass
class UpperBodyServo:
    """Rows ``τ_j = τ_servo,j`` (N·m) on the joints a stiff PD servo holds, and the
    servo's torques (module docstring).

    Args:
        joints: actuated joint indices the servo holds.
        pd: the stance PD servo (its gains, its reference: the first tick's pose).
        weight: the rows' weight (high: the solve takes the servo's torques as given).
    """

    joints: NDArray[np.intp]
    pd: JointPDController
    weight: float = 1000.0
    name: str = "servo"
    last_tau: FloatArray = field(default_factory=lambda: np.zeros(0))
    _unactuated: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        self._unactuated = np.asarray(self.pd.unactuated, dtype=np.intp)

    @classmethod
    def for_world(cls, world: World, pd: JointPDController, weight: float = 1000.0) -> UpperBodyServo:
        """The servo on every actuated joint of ``world`` that is not a leg's."""
        legs = set(lower_body_joints(world))
        joints = np.array([i for i, n in enumerate(world.actuated_joints) if n not in legs], dtype=np.intp)
        return cls(joints, pd, weight)

    def torques(self, tick: MixingTick) -> FloatArray:
        """The servo's torques on its joints at this tick [N·m]."""
        j = self.joints
        q, v = tick.joint_pos[j], tick.joint_vel[j]
        tau = self.pd.kp[j] * (self.pd.q_ref[j] - q) - self.pd.kd[j] * v
        if self.pd.options.gravity_compensation:
            tau = tau + gravity_compensation(tick.state, self._unactuated)[j]
        return np.asarray(tau, dtype=float)

    def rows(self, tick: MixingTick) -> ActionRows:
        L = tick.layout
        self.last_tau = self.torques(tick)
        J = np.zeros((len(self.joints), L.n))
        J[np.arange(len(self.joints)), L.tau.start + self.joints] = 1.0
        return ActionRows(self.name, J, self.last_tau, self.weight, "N·m", True)

    def apply(self, tau: FloatArray) -> FloatArray:
        """``tau`` with the servo's torques on its joints (those of the last rows)."""
        out = np.array(tau, dtype=float)
        if self.last_tau.shape == self.joints.shape:
            out[self.joints] = self.last_tau
        return out
