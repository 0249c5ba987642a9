"""The System abstraction (DESIGN.md, "The central abstraction"; thesis eq. 4.1).

A :class:`System` maps a state and an input held over an interval to the next state.
The plant is a System whose input is the joint torque vector
(:class:`~ipcontrol.systems.plant.PlantSystem`); a plant closed by a policy is again a
System whose input is the policy's command
(:class:`~ipcontrol.systems.closed_loop.ClosedLoop`), and so on up a cascade.

States are :class:`SystemState` objects (positions, velocities, and the internal state
of any policies inside the system).  Differences between states live in a *tangent
space* of dimension ``2 nv + n_internal``: position differences use MuJoCo's
``mj_differentiatePos`` (the floating base's quaternion is never subtracted),
velocity and internal-state differences are plain subtractions.  Linearization and
model reduction (:mod:`ipcontrol.models`) only use this interface, so they work on
any System.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]


def _frozen(a: object) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class SystemState:
    """The state of a System.

    Attributes:
        qpos: generalized positions (nq,) [m, rad, quaternion].
        qvel: generalized velocities (nv,) [m/s, rad/s].
        internal: internal state of the policies inside the system (ni,); empty for
            a plant or a closed loop whose policies are stateless (thesis Fig. 4.5).
        time: time [s].
    """

    qpos: FloatArray
    qvel: FloatArray
    internal: FloatArray = field(default_factory=lambda: _frozen(np.zeros(0)))
    time: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "qpos", _frozen(self.qpos))
        object.__setattr__(self, "qvel", _frozen(self.qvel))
        object.__setattr__(self, "internal", _frozen(self.internal))

    def is_finite(self) -> bool:
        """Whether every entry is finite."""
        return bool(
            np.all(np.isfinite(self.qpos)) and np.all(np.isfinite(self.qvel)) and np.all(np.isfinite(self.internal))
        )

    def digest_bytes(self) -> bytes:
        """The state's numbers as bytes (for content hashes)."""
        return self.qpos.tobytes() + self.qvel.tobytes() + self.internal.tobytes() + np.float64(self.time).tobytes()


@dataclass(frozen=True)
class ConstraintValues:
    """Equality and inequality constraints of a System at one (state, input).

    Attributes:
        eq: equality constraint values (zero when satisfied) [m, rad, m/s, rad/s].
        ineq: inequality constraint values (non-negative when satisfied).
        eq_names, ineq_names: their names.
    """

    eq: FloatArray
    ineq: FloatArray
    eq_names: tuple[str, ...]
    ineq_names: tuple[str, ...]


@runtime_checkable
class System(Protocol):
    """Anything with a state, an input and a step over an interval.

    Attributes:
        name: short name (e.g. ``"plant"``, ``"pd∘plant"``).
        world: the model instance the system simulates (features read it).
        input_kind: what the input is: ``"torque"`` (actuator torques [N·m]) or
            ``"pose"`` (a joint-pose displacement added to a policy's reference [rad]).
        input_size: length of the input vector.
        tangent_size: dimension of the state's tangent space (``2 nv + n_internal``).
    """

    name: str
    world: World
    input_kind: str
    input_size: int
    tangent_size: int

    def reference_state(self) -> SystemState:
        """The system's default reference: the stance at rest, on the constraints."""
        ...

    def reference_input(self) -> FloatArray:
        """The input that holds :meth:`reference_state` (zeros for a pose command)."""
        ...

    def step(self, state: SystemState, u: FloatArray, interval: float) -> SystemState:
        """The state after holding input ``u`` for ``interval`` [s]."""
        ...

    def derivative(self, state: SystemState, u: FloatArray) -> FloatArray:
        """The state's time derivative in tangent coordinates (continuous time)."""
        ...

    def difference(self, state: SystemState, origin: SystemState) -> FloatArray:
        """``state ⊖ origin`` in tangent coordinates (tangent_size,)."""
        ...

    def displace(self, state: SystemState, delta: FloatArray) -> SystemState:
        """``state ⊕ delta`` (delta in tangent coordinates)."""
        ...

    def project(self, state: SystemState) -> SystemState:
        """The state moved onto the constraint manifold by the minimum-norm change."""
        ...

    def constraints(self, state: SystemState, u: FloatArray) -> ConstraintValues:
        """Equality and inequality constraints at ``(state, u)``."""
        ...

    def constraint_tangent_basis(self, state: SystemState) -> FloatArray:
        """Orthonormal basis (tangent_size x k) of the tangent directions that keep
        the (linearized) equality constraints at ``state``."""
        ...

    def constraint_violation(self, state: SystemState) -> float:
        """Largest equality-constraint residual at ``state`` [m, rad, m/s]."""
        ...

    def fingerprint(self) -> str:
        """Content hash of everything the system's behaviour depends on."""
        ...
