"""The rigid-body plant as a :class:`~ipcontrol.systems.base.System`.

Input: actuator torques [N·m], held (zero-order hold, clipped to the actuator limits)
over the whole interval; the interval may span many physics steps (e.g. the 0.2 s
node spacing of thesis §6.2.1 is 400 steps of 0.5 ms).  The plant simulated is the
MuJoCo model of the :class:`~ipcontrol.world.World` it is given -- for a controller's
models that is the *controller's* model instance, never the simulated plant of a
trial.  Equality constraints are the task's :class:`~ipcontrol.dynamics.ConstraintSet`
(feet on their support, rolling without slip); :meth:`PlantSystem.project` moves a
state onto them by the minimum-norm change in the mass metric
(:func:`~ipcontrol.dynamics.project_position`, :func:`~ipcontrol.dynamics.project_velocity`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
import scipy.linalg

from ipcontrol.dynamics import DynamicsModel, gravity_compensation, project_position, project_velocity
from ipcontrol.errors import InvalidValue, SimulationError
from ipcontrol.systems.base import ConstraintValues, FloatArray, SystemState
from ipcontrol.systems.fingerprint import combine, model_fingerprint
from ipcontrol.world.world import World


def steps_in(interval: float, dt: float, what: str = "interval") -> int:
    """Whole number of steps of ``dt`` in ``interval`` [s] (raises on a mismatch)."""
    if not (np.isfinite(interval) and interval > 0):
        raise InvalidValue(f"{what} must be a positive number of seconds, got {interval!r}")
    n = round(interval / dt)
    if n < 1 or abs(n * dt - interval) > 1e-9 * max(1.0, interval):
        raise InvalidValue(f"{what} {interval} s is not a whole number of steps of {dt} s")
    return int(n)


class PlantSystem:
    """The MuJoCo plant of ``world`` as a System with torque input.

    Args:
        world: the model instance to simulate (typically the controller's).
        control_dt: control period [s]; a ClosedLoop evaluates its policy once per
            period and the interval must be a whole number of periods.
        project: enforce the task constraints (projection, constraint basis); set
            False for a free model with no constraints (the plain MuJoCo transition).
    """

    input_kind = "torque"

    def __init__(self, world: World, control_dt: float = 0.001, project: bool = True) -> None:
        self.world = world
        self.model = world.model
        self.name = "plant"
        self.data = mujoco.MjData(self.model)
        self.dynamics = DynamicsModel(world)
        self.control_dt = float(control_dt)
        self.substeps = steps_in(self.control_dt, float(self.model.opt.timestep), "control_dt")
        self.enforce_constraints = bool(project)
        self.input_size = int(self.model.nu)
        self.tangent_size = 2 * int(self.model.nv)
        self._lo = -world.torque_limits
        self._hi = world.torque_limits
        m = self.model
        lim = [
            (i, n)
            for i, n in enumerate(world.actuated_joints)
            if m.jnt_limited[m.joint(n).id] and m.jnt_range[m.joint(n).id][0] < m.jnt_range[m.joint(n).id][1]
        ]
        self._limited = np.array([i for i, _ in lim], dtype=int)
        self._limited_names = tuple(n for _, n in lim)
        self._range = np.array([m.jnt_range[m.joint(n).id] for _, n in lim]).reshape(-1, 2)

    # ------------------------------------------------------------------ reference
    def reference_state(self) -> SystemState:
        q = self.world.stance_qpos()
        s = SystemState(q, np.zeros(self.model.nv))
        return self.project(s)

    def reference_input(self) -> FloatArray:
        """Torques holding the stance: the minimum-norm constrained gravity compensation."""
        ref = self.reference_state()
        st = self.dynamics.state(ref.qpos, ref.qvel)
        unact = np.setdiff1d(np.arange(self.model.nv), self.world.actuated_dofs)
        return np.asarray(gravity_compensation(st, unact), dtype=float)

    # ------------------------------------------------------------------ stepping
    def load(self, state: SystemState) -> None:
        """Reset the scratch data to ``state`` (deterministic: no warm start)."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        d.time = state.time

    def advance(self, torque: FloatArray, physics_steps: int) -> None:
        """Apply ``torque`` (clipped) for ``physics_steps`` steps from the loaded state."""
        d = self.data
        ctrl = d.ctrl
        np.maximum(torque, self._lo, out=ctrl)  # np.clip's arithmetic, without its dispatch
        np.minimum(ctrl, self._hi, out=ctrl)
        if physics_steps > 0:
            mujoco.mj_step(self.model, d, physics_steps)  # the same steps, repeated in C

    def read(self, internal: FloatArray | None = None) -> SystemState:
        """The loaded data's current state."""
        t, q, v = self.read_arrays()
        return SystemState(q, v, np.zeros(0) if internal is None else internal, t)

    def read_arrays(self) -> tuple[float, FloatArray, FloatArray]:
        """``(time, qpos, qvel)`` of the loaded data: copies, checked finite (what
        :meth:`read` returns, without building a state; the closed loop's tick)."""
        d = self.data
        q, v = d.qpos.copy(), d.qvel.copy()
        # a sum is non-finite iff an entry is (or |entries| near 1e308 overflow it)
        if not math.isfinite(q.sum() + v.sum()):
            raise SimulationError(f"the plant's state became non-finite at t={d.time:.6g} s")
        return float(d.time), q, v

    def _check_input(self, u: FloatArray) -> FloatArray:
        u = np.asarray(u, dtype=float)
        if u.shape != (self.input_size,):
            raise InvalidValue(f"{self.name}: expected an input of shape ({self.input_size},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise InvalidValue(f"{self.name}: the input has non-finite entries")
        return u

    def step(self, state: SystemState, u: FloatArray, interval: float) -> SystemState:
        u = self._check_input(u)
        n = steps_in(interval, float(self.model.opt.timestep))
        self.load(state)
        self.advance(u, n)
        return self.read()

    def rollout(self, state: SystemState, torque_of: Callable[[SystemState], FloatArray], ticks: int) -> SystemState:
        """Run ``ticks`` control periods with ``torque = torque_of(state)`` each period."""
        self.load(state)
        s = state
        for _ in range(ticks):
            self.advance(torque_of(s), self.substeps)
            s = self.read()
        return s

    def derivative(self, state: SystemState, u: FloatArray) -> FloatArray:
        u = self._check_input(u)
        self.load(state)
        np.clip(u, self._lo, self._hi, out=self.data.ctrl)
        mujoco.mj_forward(self.model, self.data)
        return np.concatenate([self.data.qvel, self.data.qacc])

    # ------------------------------------------------------------------ tangent space
    def difference(self, state: SystemState, origin: SystemState) -> FloatArray:
        dq = np.zeros(self.model.nv)
        mujoco.mj_differentiatePos(self.model, dq, 1.0, origin.qpos, state.qpos)
        return np.concatenate([dq, state.qvel - origin.qvel])

    def displace(self, state: SystemState, delta: FloatArray) -> SystemState:
        delta = np.asarray(delta, dtype=float)
        nv = self.model.nv
        q = np.array(state.qpos)
        mujoco.mj_integratePos(self.model, q, delta[:nv], 1.0)
        return SystemState(q, state.qvel + delta[nv : 2 * nv], state.internal, state.time)

    # ------------------------------------------------------------------ constraints
    def project(self, state: SystemState) -> SystemState:
        if not self.enforce_constraints:
            return state
        q = project_position(self.dynamics, state.qpos)
        v = project_velocity(self.dynamics.state(q, state.qvel), state.qvel)
        return SystemState(q, v, state.internal, state.time)

    def constraint_violation(self, state: SystemState) -> float:
        if not self.enforce_constraints:
            return 0.0
        st = self.dynamics.state(state.qpos, state.qvel)
        if st.nc == 0:
            return 0.0
        r = st.constraints.residual[st.holonomic]
        return float(max(np.max(np.abs(r)) if r.size else 0.0, np.max(np.abs(st.constraint_velocity))))

    def constraint_tangent_basis(self, state: SystemState) -> FloatArray:
        nv = self.model.nv
        if not self.enforce_constraints:
            return np.eye(2 * nv)
        st = self.dynamics.state(state.qpos, state.qvel)
        if st.nc == 0:
            return np.eye(2 * nv)
        Nq = scipy.linalg.null_space(st.jc[st.holonomic]) if np.any(st.holonomic) else np.eye(nv)
        Nv = scipy.linalg.null_space(st.jc)
        out = np.zeros((2 * nv, Nq.shape[1] + Nv.shape[1]))
        out[:nv, : Nq.shape[1]] = Nq
        out[nv:, Nq.shape[1] :] = Nv
        return out

    def torque_constraints(self, state: SystemState, torque: FloatArray) -> ConstraintValues:
        """Constraints for a given torque: equality rows (holonomic residual, constraint
        velocity), inequality rows (joint-limit margins [rad], torque-limit margins [N·m])."""
        eq_vals: list[FloatArray] = []
        eq_names: list[str] = []
        if self.enforce_constraints:
            st = self.dynamics.state(state.qpos, state.qvel)
            names = st.constraint_names
            h = st.holonomic
            eq_vals += [st.constraints.residual[h], st.constraint_velocity]
            eq_names += [f"pos.{n}" for n, k in zip(names, h, strict=True) if k] + [f"vel.{n}" for n in names]
        q = state.qpos[self.world.actuated_qpos][self._limited]
        lo, hi = self._range[:, 0], self._range[:, 1]
        tau = np.asarray(torque, dtype=float)
        ineq = np.concatenate([q - lo, hi - q, self._hi - tau, tau - self._lo])
        ineq_names = (
            tuple(f"joint_min.{n}" for n in self._limited_names)
            + tuple(f"joint_max.{n}" for n in self._limited_names)
            + tuple(f"torque_max.{n}" for n in self.world.actuated_joints)
            + tuple(f"torque_min.{n}" for n in self.world.actuated_joints)
        )
        return ConstraintValues(np.concatenate(eq_vals) if eq_vals else np.zeros(0), ineq, tuple(eq_names), ineq_names)

    def constraints(self, state: SystemState, u: FloatArray) -> ConstraintValues:
        return self.torque_constraints(state, self._check_input(u))

    def fingerprint(self) -> str:
        return combine(
            "PlantSystem",
            self.world.description.xml,
            model_fingerprint(self.model),
            repr((self.control_dt, self.enforce_constraints)),
        )
