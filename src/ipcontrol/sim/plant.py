"""The simulated plant: a MuJoCo world stepped at its physics rate under the
control loop, with external disturbances (pushes and the hydraulic umbilical).

The plant is its own :class:`~ipcontrol.world.World` instance; the controller never
sees it (it gets a separate instance, possibly with model errors).
"""

from __future__ import annotations

import mujoco
import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.sim.config import Push, TrialConfig
from ipcontrol.world.world import World


class Disturbances:
    """External forces: pushes on named bodies over time windows, and the umbilical
    (a constant lateral force at the pelvis, thesis §1 and §6.1.3).

    Forces act along a world axis (default lateral, world x, the robot's right is +),
    through ``xfrc_applied`` at each body's centre of mass, plus the moment of a
    push applied off the centre of mass (``Push.offset_m`` along the body's x axis)."""

    def __init__(self, world: World, pushes: tuple[Push, ...], umbilical_n: float) -> None:
        self.world = world
        self._pushes = [(world.body_id(p.target), p, "xyz".index(p.axis)) for p in pushes]
        self._pelvis = world.body_id("pelvis")
        self._umbilical = float(umbilical_n)

    def apply(self, data: mujoco.MjData, time: float) -> None:
        """Write the forces active at ``time`` [s] into ``data.xfrc_applied``."""
        xfrc = data.xfrc_applied
        xfrc[:] = 0.0
        xfrc[self._pelvis, 0] += self._umbilical
        for bid, p, axis in self._pushes:
            if p.start_s <= time < p.start_s + p.duration_s:
                force = np.zeros(3)
                force[axis] = p.force_n
                xfrc[bid, :3] += force
                if p.offset_m:
                    arm = data.xmat[bid].reshape(3, 3)[:, 0] * p.offset_m
                    xfrc[bid, 3:] += np.cross(arm, force)

    def lateral_force(self, time: float, body: int) -> float:
        """Total applied force on ``body`` at ``time``, summed over the pushes' axes
        [N] (for the trace)."""
        f = self._umbilical if body == self._pelvis else 0.0
        for bid, p, _ in self._pushes:
            if bid == body and p.start_s <= time < p.start_s + p.duration_s:
                f += p.force_n
        return f


class Plant:
    """The simulated robot and its world.

    Args:
        world: the plant's own world instance.
        config: the trial configuration (rates, disturbances).
    """

    def __init__(self, world: World, config: TrialConfig) -> None:
        self.world = world
        self.model = world.model
        self.data = world.new_data()
        if config.initial_board_angle_rad or config.initial_roller_x_m:
            self.data.qpos[:] = world.stance_qpos_at(config.initial_board_angle_rad, config.initial_roller_x_m)
            mujoco.mj_forward(self.model, self.data)
        ratio = config.control_dt / self.model.opt.timestep
        self.substeps = round(ratio)
        if self.substeps < 1:
            raise InvalidValue(f"physics timestep {self.model.opt.timestep} s exceeds the control period")
        self.disturbances = Disturbances(world, config.pushes, config.umbilical_n)
        self._lo = -world.torque_limits
        self._hi = world.torque_limits

    def refresh(self) -> None:
        """Recompute every derived quantity (kinematics, forces, sensors) at the
        current state, so that sensors read the state the controller acts on."""
        self.disturbances.apply(self.data, float(self.data.time))
        mujoco.mj_forward(self.model, self.data)

    def step(self, torque: np.ndarray) -> None:
        """Apply joint torques [N·m] (clipped to the actuator limits) for one control
        period, sub-stepping the physics."""
        d = self.data
        np.clip(torque, self._lo, self._hi, out=d.ctrl)
        for _ in range(self.substeps):
            self.disturbances.apply(d, float(d.time))
            mujoco.mj_step(self.model, d)

    def unstable(self) -> bool:
        """Whether MuJoCo flagged a numerical problem during the last steps."""
        w = self.data.warning
        return bool(w[mujoco.mjtWarning.mjWARN_BADQACC].number or w[mujoco.mjtWarning.mjWARN_BADQPOS].number) or bool(
            w[mujoco.mjtWarning.mjWARN_BADQVEL].number
        )
