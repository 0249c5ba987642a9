"""The simulated plant: a MuJoCo world stepped at its physics rate under the
control loop, with external disturbances (pushes and the hydraulic umbilical).

The plant is its own :class:`~ipcontrol.world.World` instance; the controller never
sees it (it gets a separate instance, possibly with model errors).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.sim.config import Hold, Push, TrialConfig
from ipcontrol.world.world import World


class Disturbances:
    """External forces: pushes on named bodies over time windows, and the umbilical
    (a constant lateral force at the pelvis, thesis §1 and §6.1.3).

    Forces act along a world axis (default lateral, world x, the robot's right is +),
    through ``xfrc_applied`` at each body's centre of mass, plus the moment of a
    push applied off the centre of mass (``Push.offset_m`` along the body's x axis).

    A :class:`~ipcontrol.sim.config.Hold` is a hand on the plank: a vertical force at
    ``Hold.offset_m`` along the plank whose moment about the pivot servos the plank's
    angle to the hand's target (state-dependent, read from ``data`` at each call)."""

    def __init__(
        self, world: World, pushes: tuple[Push, ...], umbilical_n: float, holds: tuple[Hold, ...] = ()
    ) -> None:
        self.world = world
        self._pushes = [(world.body_id(p.target), p, "xyz".index(p.axis)) for p in pushes]
        self._pelvis = world.body_id("pelvis")
        self._umbilical = float(umbilical_n)
        self._holds = [(world.body_id(h.target), h) for h in holds]
        self._hold_from: dict[int, float] = {}  # the plank's angle when each hand took hold
        self.hold_force_n = 0.0
        """The hands' total vertical force at the last :meth:`apply` [N] (for the trace)."""
        # forces that depend on the state (holds, off-centre pushes) are recomputed at
        # every call; otherwise the forces only change when the set of active pushes does
        self._state_dependent = bool(holds) or any(p.offset_m for p in pushes)
        self._written: tuple[int, tuple[bool, ...]] | None = None  # (id(data), active pushes) last written

    @staticmethod
    def hold_target(hold: Hold, time: float, angle_at_start: float) -> float:
        """The hand's target plank angle at ``time`` [rad] (smoothstep from the angle at
        ``hold.start_s`` to ``hold.angle_rad`` over ``hold.move_s``, then held)."""
        s = min(max((time - hold.start_s) / hold.move_s, 0.0), 1.0)
        return angle_at_start + (hold.angle_rad - angle_at_start) * s * s * (3.0 - 2.0 * s)

    def _apply_holds(self, data: mujoco.MjData, time: float) -> None:
        self.hold_force_n = 0.0
        for i, (bid, h) in enumerate(self._holds):
            if not h.start_s <= time < h.end_s:
                continue
            prop = self.world.prop_state(data)
            start = self._hold_from.setdefault(i, prop.board_angle)
            moment = -h.stiffness_nm_per_rad * (prop.board_angle - self.hold_target(h, time, start))
            moment -= h.damping_nms_per_rad * prop.board_rate
            arm = data.xmat[bid].reshape(3, 3)[:, 0] * h.offset_m
            # a vertical force F at arm has the moment -arm_x F about y
            fz = float(np.clip(-moment / arm[0], -h.max_force_n, h.max_force_n))
            force = np.array([0.0, 0.0, fz])
            data.xfrc_applied[bid, :3] += force
            data.xfrc_applied[bid, 3:] += np.cross(arm, force)
            self.hold_force_n += fz

    def apply(self, data: mujoco.MjData, time: float) -> None:
        """Write the forces active at ``time`` [s] into ``data.xfrc_applied``.

        ``xfrc_applied`` belongs to this object: when the forces do not depend on the
        state and the same pushes are active as at the last call on the same data, the
        array already holds these values and is left as it is (the same values bit for
        bit; ``tests/test_sim_fast_paths.py``)."""
        if not self._state_dependent:
            active = (
                tuple(p.start_s <= time < p.start_s + p.duration_s for _, p, _ in self._pushes) if self._pushes else ()
            )
            key = (id(data), active)
            if key == self._written:
                return
            self._written = key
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
        if self._holds:
            self._apply_holds(data, time)

    def lateral_force(self, time: float, body: int) -> float:
        """Total applied force on ``body`` at ``time``, summed over the pushes' axes
        [N] (for the trace)."""
        f = self._umbilical if body == self._pelvis else 0.0
        for bid, p, _ in self._pushes:
            if bid == body and p.start_s <= time < p.start_s + p.duration_s:
                f += p.force_n
        return f


_STAGE_NONE = mujoco.mjtStage.mjSTAGE_NONE
_STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL
_BADQPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)
_BADQVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


def _integrator(model: mujoco.MjModel) -> Callable[[mujoco.MjModel, mujoco.MjData], None] | None:
    """The integration step ``mj_step`` runs after ``mj_forward`` for ``model``'s
    integrator (None: unknown, use ``mj_step``)."""
    kind = mujoco.mjtIntegrator
    if model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_FWDINV:
        return None  # mj_step also compares forward and inverse dynamics
    if model.opt.integrator == kind.mjINT_EULER:
        return mujoco.mj_Euler
    if model.opt.integrator in (kind.mjINT_IMPLICIT, kind.mjINT_IMPLICITFAST):
        return mujoco.mj_implicit
    if model.opt.integrator == kind.mjINT_RK4:
        return lambda m, d: mujoco.mj_RungeKutta(m, d, 4)
    return None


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
        self.disturbances = Disturbances(world, config.pushes, config.umbilical_n, config.holds)
        self._lo = -world.torque_limits
        self._hi = world.torque_limits
        self._integrate = _integrator(self.model)
        self._refreshed: tuple[float, bytes, bytes, int] | None = None
        self._warnings = self.data.warning.number  # a live view of MuJoCo's warning counters
        self._qpos, self._qvel = self.data.qpos, self.data.qvel  # live views, made once

    def _reset_count(self) -> int:
        """MuJoCo's count of bad-state resets (``mj_checkPos``/``mj_checkVel`` warnings)."""
        w = self._warnings
        return int(w[_BADQPOS] + w[_BADQVEL])

    def refresh(self) -> None:
        """Recompute every derived quantity (kinematics, forces, sensors) at the
        current state, so that sensors read the state the controller acts on."""
        d = self.data
        self.disturbances.apply(d, float(d.time))
        mujoco.mj_forward(self.model, d)
        self._refreshed = (float(d.time), self._qpos.tobytes(), self._qvel.tobytes(), self._reset_count())

    def step(self, torque: np.ndarray) -> None:
        """Apply joint torques [N·m] (clipped to the actuator limits) for one control
        period, sub-stepping the physics.

        Right after :meth:`refresh` (the trial loop's order; the state untouched in
        between) the first physics step reuses the position and velocity stages
        :meth:`refresh` computed at the same state: it re-applies the external
        forces, recomputes only the force-dependent stage (``mj_forwardSkip`` from
        ``mjSTAGE_VEL``) and integrates -- the same computation as ``mj_step``
        (``tests/test_sim_fast_paths.py`` checks the trajectories bit for bit), ≈ 15 µs
        less per tick.  No sub-step evaluates the sensors: nothing reads them before the
        next :meth:`refresh` recomputes them at the new state (MuJoCo's sensors do not
        feed back into the dynamics), ≈ 2 µs less per sub-step."""
        d, m = self.data, self.model
        np.minimum(np.maximum(torque, self._lo, out=d.ctrl), self._hi, out=d.ctrl)  # np.clip's values
        first = 0
        if self._integrate is not None and self._refreshed is not None and self._unchanged_since_refresh():
            first = 1
            # the forces may read the refreshed poses (an off-centre push), as in mj_step
            self.disturbances.apply(d, float(d.time))
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            if self._reset_count() == self._refreshed[3]:  # the checks left the state alone
                mujoco.mj_forwardSkip(m, d, _STAGE_VEL, 1)
            else:  # pragma: no cover - a state MuJoCo reset (bad qpos/qvel)
                mujoco.mj_forwardSkip(m, d, _STAGE_NONE, 1)
            mujoco.mj_checkAcc(m, d)
            self._integrate(m, d)
        self._refreshed = None
        integrate = self._integrate
        for _ in range(first, self.substeps):
            self.disturbances.apply(d, float(d.time))
            if integrate is None:
                mujoco.mj_step(m, d)
            else:  # mj_step without the sensor stage
                mujoco.mj_checkPos(m, d)
                mujoco.mj_checkVel(m, d)
                mujoco.mj_forwardSkip(m, d, _STAGE_NONE, 1)
                mujoco.mj_checkAcc(m, d)
                integrate(m, d)

    def _unchanged_since_refresh(self) -> bool:
        assert self._refreshed is not None
        d = self.data
        t, q, v, _ = self._refreshed
        return float(d.time) == t and self._qpos.tobytes() == q and self._qvel.tobytes() == v

    def unstable(self) -> bool:
        """Whether MuJoCo flagged a numerical problem during the last steps."""
        w = self._warnings
        return bool(w[_BADQACC] or w[_BADQPOS] or w[_BADQVEL])
