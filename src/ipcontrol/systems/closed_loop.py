"""A System closed by a policy: its input is the policy's command (thesis eq. 4.1).

``ClosedLoop(plant, base_policy)`` is a System whose input is the base policy's
command (for :class:`~ipcontrol.policies.pd.JointPDController`: a joint-pose
displacement added to its reference, ``q_ref = stance + command``); closing that
again with a higher policy gives ``f_n(x, a_n) = f_{n-1}(x, P_{n-1}(x, a_n))``.
The policy runs once per control period inside every step, exactly as in a trial,
on the *true* state of the model being simulated (no sensors: the model describes
the system the policy controls, not the estimator).

A policy with internal state (an integrator, a filter) exposes it through
``internal_state() -> array`` and ``set_internal_state(array)``; it then becomes
part of the closed loop's state (thesis Fig. 4.5), appended after the inner
system's internal state.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.systems.base import ConstraintValues, FloatArray, SystemState
from ipcontrol.systems.fingerprint import combine, object_fingerprint
from ipcontrol.systems.plant import PlantSystem, steps_in
from ipcontrol.world.world import World


def _command_of(policy: object) -> FloatArray:
    """The command a policy currently tracks (``command``, else ``command_at(0)``)."""
    if hasattr(policy, "command"):
        return np.array(policy.command, dtype=np.float64)
    return np.array(policy.command_at(0.0), dtype=np.float64)  # type: ignore[attr-defined]


@runtime_checkable
class CommandPolicy(Protocol):
    """A policy that takes a command: ``compute(state)`` returns the input of the
    system below (actuator torques for a base policy); ``set_command`` sets the
    command it tracks; ``command`` (or ``command_at(time)``) reads it;
    ``command_kind`` names what the command is: ``"pose"`` for a joint-pose
    displacement, otherwise ``"command"`` (coordinates of the policy's own action
    basis).  The closed loop sets the command, so give it a policy instance of its
    own (built on the controller's model)."""

    name: str

    def set_command(self, delta_q: np.ndarray) -> None: ...

    def compute(self, state: EstimatedState) -> np.ndarray: ...


class ClosedLoop:
    """``system`` closed by ``policy``; the input is the policy's command.

    Args:
        system: the system below (a :class:`PlantSystem` or another ClosedLoop).
        policy: a :class:`CommandPolicy` whose output is ``system``'s input.
    """

    def __init__(self, system: PlantSystem | ClosedLoop, policy: CommandPolicy) -> None:
        for attr in ("compute", "set_command"):
            if not hasattr(policy, attr):
                raise InvalidValue(
                    f"policy {getattr(policy, 'name', type(policy).__name__)!r} has no {attr!r}: a closed loop needs "
                    "a policy that takes a command (compute, set_command, and command or command_at)"
                )
        if not (hasattr(policy, "command") or callable(getattr(policy, "command_at", None))):
            raise InvalidValue(
                f"policy {getattr(policy, 'name', type(policy).__name__)!r} has neither 'command' nor 'command_at': "
                "a closed loop needs a policy that takes a command (compute, set_command, and command or command_at)"
            )
        self.inner: PlantSystem | ClosedLoop = system
        self.policy = policy
        self.world: World = system.world
        self.plant: PlantSystem = system if isinstance(system, PlantSystem) else system.plant
        inner_name: str = system.name
        inner_size: int = system.tangent_size
        self.name: str = f"{getattr(policy, 'name', type(policy).__name__)}∘{inner_name}"
        self.input_kind = str(getattr(policy, "command_kind", "command"))
        if self.input_kind not in ("pose", "command"):
            self.input_kind = "command"
        self.input_size = int(_command_of(policy).shape[0])
        self._n_own = int(np.asarray(self._get_internal()).shape[0])
        self._n_inner = int(inner_size - 2 * self.world.nv)
        self.tangent_size: int = int(inner_size + self._n_own)

    # ------------------------------------------------------------------ internal state
    def _get_internal(self) -> FloatArray:
        get = getattr(self.policy, "internal_state", None)
        return np.asarray(get(), dtype=float) if callable(get) else np.zeros(0)

    def _set_internal(self, internal: FloatArray) -> None:
        if isinstance(self.inner, ClosedLoop):
            self.inner._set_internal(internal[: self._n_inner])
        setter = getattr(self.policy, "set_internal_state", None)
        if callable(setter):
            setter(internal[self._n_inner :])

    def _read_internal(self) -> FloatArray:
        inner = self.inner._read_internal() if isinstance(self.inner, ClosedLoop) else np.zeros(0)
        return np.concatenate([inner, self._get_internal()])

    def torque_for(self, state: SystemState, u: FloatArray) -> FloatArray:
        """Actuator torques the cascade down from here produces at ``state`` for
        command ``u`` (runs every policy once; internal states advance)."""
        return self._torque_at(EstimatedState(state.time, state.qpos, state.qvel, None), u)

    def _torque_at(self, est: EstimatedState, u: FloatArray) -> FloatArray:
        """:meth:`torque_for` of the policies' view of the state (one for every level)."""
        self.policy.set_command(u)
        lower = np.asarray(self.policy.compute(est), dtype=float)
        if isinstance(self.inner, ClosedLoop):
            return self.inner._torque_at(est, lower)
        return lower

    # ------------------------------------------------------------------ System
    def reference_state(self) -> SystemState:
        s = self.inner.reference_state()
        return SystemState(s.qpos, s.qvel, np.concatenate([s.internal, self._get_internal()]), s.time)

    def reference_input(self) -> FloatArray:
        return np.zeros(self.input_size)

    def _check_input(self, u: FloatArray) -> FloatArray:
        u = np.asarray(u, dtype=float)
        if u.shape != (self.input_size,):
            raise InvalidValue(f"{self.name}: expected a command of shape ({self.input_size},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise InvalidValue(f"{self.name}: the command has non-finite entries")
        return u

    def step(self, state: SystemState, u: FloatArray, interval: float) -> SystemState:
        u = self._check_input(u)
        plant = self.plant
        ticks = steps_in(interval, plant.control_dt)
        saved = _command_of(self.policy)
        try:
            self._set_internal(state.internal)
            plant.load(state)
            t, q, v = state.time, state.qpos, state.qvel
            substeps, advance, read, torque_at = plant.substeps, plant.advance, plant.read_arrays, self._torque_at
            for _ in range(ticks):
                advance(torque_at(EstimatedState(t, q, v, None), u), substeps)
                t, q, v = read()
            return SystemState(q, v, self._read_internal(), t)
        finally:
            self.policy.set_command(saved)

    def derivative(self, state: SystemState, u: FloatArray) -> FloatArray:
        u = self._check_input(u)
        saved = _command_of(self.policy)
        try:
            self._set_internal(state.internal)
            tau = self.torque_for(state, u)
            after = self._read_internal()
            d = self.plant.derivative(SystemState(state.qpos, state.qvel), tau)
            d_int = (after - state.internal) / self.plant.control_dt  # one-tick rate of the internal state
            return np.concatenate([d, d_int])
        finally:
            self.policy.set_command(saved)

    def difference(self, state: SystemState, origin: SystemState) -> FloatArray:
        base = self.plant.difference(state, origin)
        return np.concatenate([base, state.internal - origin.internal])

    def displace(self, state: SystemState, delta: FloatArray) -> SystemState:
        delta = np.asarray(delta, dtype=float)
        n = 2 * self.world.nv
        s = self.plant.displace(state, delta[:n])
        return SystemState(s.qpos, s.qvel, state.internal + delta[n:], state.time)

    def project(self, state: SystemState) -> SystemState:
        return self.plant.project(state)

    def constraint_violation(self, state: SystemState) -> float:
        return self.plant.constraint_violation(state)

    def constraint_tangent_basis(self, state: SystemState) -> FloatArray:
        base = self.plant.constraint_tangent_basis(state)
        ni = self.tangent_size - base.shape[0]
        out = np.zeros((self.tangent_size, base.shape[1] + ni))
        out[: base.shape[0], : base.shape[1]] = base
        out[base.shape[0] :, base.shape[1] :] = np.eye(ni)
        return out

    def constraints(self, state: SystemState, u: FloatArray) -> ConstraintValues:
        u = self._check_input(u)
        saved = _command_of(self.policy)
        try:
            self._set_internal(state.internal)
            tau = self.torque_for(state, u)
        finally:
            self.policy.set_command(saved)
        return self.plant.torque_constraints(state, tau)

    def fingerprint(self) -> str:
        return combine("ClosedLoop", self.inner.fingerprint(), object_fingerprint(self.policy))
