"""Action bases: reduced actions expressed as full-model actions (thesis §3.3.3, §3.6.1).

A reduced action û maps to the full-model input ``u = u_ref + U û``; the columns of
U are given in the *full model's* input space -- joint-pose displacements [rad] for a
system whose input is a pose command (a plant closed by a pose policy), actuator
torques [N·m] for the plant -- never in reduced coordinates.

Built-ins (:func:`builtin_actions`):

- ``board_tilt`` (bongo): the low-inertia mode of the constrained forward dynamics
  that rotates the board without moving the CoM or the roller much (Fig. 3.6,
  :func:`~ipcontrol.models.eigen.board_tilt_mode`); as a pose, the joint displacement
  per radian of board tilt; as a torque, the mode's unit torque direction;
- ``mode.<k>``: the k-th free mode of the constrained forward dynamics (k = 0 has the
  lowest effective inertia), as a unit joint displacement or unit torque;
- ``joint.<name>``: one actuated joint (1 rad of pose, or 1 N·m);
- ``command.<i>``: the i-th coordinate of a policy's own command (a policy whose
  command is already expressed in an action basis, like the base pose policy).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models.modes import modal_decomposition
from ipcontrol.systems.base import FloatArray
from ipcontrol.systems.fingerprint import combine
from ipcontrol.world.world import World

ACTION_KINDS: tuple[str, ...] = ("pose", "torque", "command")
"""``pose``: joint displacements [rad]; ``torque``: actuator torques [N·m]; ``command``:
coordinates of a policy's own command (e.g. the base pose policy's action basis)."""


@dataclass(frozen=True, eq=False)
class ActionBasis:
    """Full-model actions spanning the reduced action space.

    Attributes:
        names: one name per reduced action.
        kind: ``"pose"`` (columns are joint displacements [rad]), ``"torque"`` [N·m],
            or ``"command"`` (coordinates of a policy's own command).
        vectors: U (full input size x k).
    """

    names: tuple[str, ...]
    kind: str
    vectors: FloatArray

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise InvalidChoice("action kind", self.kind, ACTION_KINDS)
        U = np.array(self.vectors, dtype=float)
        if U.ndim == 1:
            U = U[:, None]
        if U.ndim != 2 or U.shape[1] != len(self.names) or U.shape[1] == 0:
            raise InvalidValue(f"an action basis needs one column per name ({len(self.names)}), got shape {U.shape}")
        if not np.all(np.isfinite(U)):
            raise InvalidValue(f"action basis {', '.join(self.names)} has non-finite entries")
        U.setflags(write=False)
        object.__setattr__(self, "vectors", U)

    @property
    def size(self) -> int:
        return int(self.vectors.shape[1])

    def expand(self, u_hat: FloatArray) -> FloatArray:
        """``U û``: the full-model action of a reduced action."""
        return self.vectors @ np.asarray(u_hat, dtype=float)  # type: ignore[no-any-return]

    def digest(self) -> str:
        return combine("actions", self.kind, repr(self.names), self.vectors.tobytes())

    @staticmethod
    def stack(bases: Iterable[ActionBasis]) -> ActionBasis:
        """Concatenate bases of one kind (columns in order)."""
        bs = list(bases)
        if not bs:
            raise InvalidValue("at least one action is needed")
        kinds = {b.kind for b in bs}
        if len(kinds) != 1:
            raise InvalidValue(f"cannot mix action kinds {sorted(kinds)}")
        names = tuple(n for b in bs for n in b.names)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InvalidValue(f"action(s) given twice: {', '.join(dup)}")
        return ActionBasis(names, bs[0].kind, np.hstack([b.vectors for b in bs]))


def action_choices(world: World) -> tuple[str, ...]:
    """Names accepted by :func:`builtin_action`."""
    names = ["board_tilt"] if world.has_roller and world._prop_joints else []
    names += [f"mode.{k}" for k in range(3)] + ["mode.<k>"]
    names += [f"joint.{j}" for j in world.actuated_joints]
    return tuple(names)


def builtin_action(world: World, name: str, kind: str, input_size: int | None = None) -> ActionBasis:
    """One built-in action of ``kind``; ``command.<i>`` (kind ``"command"``) is the
    unit vector on a policy's i-th command (``input_size`` entries).

    Raises:
        InvalidChoice: unknown name (the message lists the valid ones).
    """
    if kind not in ACTION_KINDS:
        raise InvalidChoice("action kind", kind, ACTION_KINDS)
    if kind == "command":
        n = int(input_size or 0)
        valid = tuple(f"command.{i}" for i in range(n))
        if name not in valid:
            raise InvalidChoice("action (for a policy command)", name, valid)
        vec = np.zeros(n)
        vec[int(name[8:])] = 1.0
        return ActionBasis((name,), kind, vec)
    nu = world.nu
    if name == "board_tilt" and "board_tilt" in action_choices(world):
        from ipcontrol.models.eigen import board_tilt_mode

        mode = board_tilt_mode(world)
        vec = mode.joint_direction if kind == "pose" else mode.torque_direction
        return ActionBasis((name,), kind, vec)
    if name.startswith("joint.") and name[6:] in world.actuated_joints:
        vec = np.zeros(nu)
        vec[world.actuated_joints.index(name[6:])] = 1.0
        return ActionBasis((name,), kind, vec)
    if name.startswith("mode.") and name[5:].isdigit():
        k = int(name[5:])
        dyn = DynamicsModel(world)
        md = modal_decomposition(dyn.state(world.stance_qpos(), np.zeros(world.nv)))
        if k >= md.rank:
            raise InvalidValue(f"mode.{k}: only modes 0..{md.rank - 1} are free at the stance of {world.task!r}")
        vec = md.U[:, k] if kind == "pose" else md.V[:, k]
        return ActionBasis((name,), kind, vec)
    raise InvalidChoice(f"action (task {world.task})", name, action_choices(world))


def resolve_actions(
    world: World, spec: Iterable[str | ActionBasis], kind: str, input_size: int | None = None
) -> ActionBasis:
    """An action basis from names and/or ActionBasis objects, all of ``kind``
    (``input_size``: the system's input size, needed for ``command.<i>``)."""
    parts: list[ActionBasis] = []
    for item in spec:
        if isinstance(item, ActionBasis):
            if item.kind != kind:
                raise InvalidValue(
                    f"action(s) {', '.join(item.names)} are {item.kind} actions; this system takes {kind}"
                )
            parts.append(item)
        else:
            parts.append(builtin_action(world, str(item), kind, input_size))
    return ActionBasis.stack(parts)
