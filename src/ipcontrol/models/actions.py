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
- ``com_shift.x``, ``com_shift.y`` (every task; pose only): the joint displacement per
  metre of humanoid CoM shift along a world axis with the prop held, the joint part of
  :func:`design_basis` ``{"com.x": 1}`` (the base pose policy's CoM-shift action);
- ``mode.<k>``: the k-th free mode of the constrained forward dynamics (k = 0 has the
  lowest effective inertia), as a unit joint displacement or unit torque;
- ``joint.<name>``: one actuated joint (1 rad of pose, or 1 N·m);
- ``command.<i>``: the i-th coordinate of a policy's own command (a policy whose
  command is already expressed in an action basis, like the base pose policy).

:func:`min_inertia_basis` builds a full-model displacement by the rule of thesis §3.7
and §4.6 (Fig. 3.6, "board rotation without significant mass displacement"): the
least-inertia displacement ``min δqᵀ M δq`` that keeps the contact constraints at
first order (``Jc δq = 0``) and meets the task's conditions -- a coordinate or the
CoM moved by a given amount, chosen coordinates held -- on any world.
:func:`design_basis` applies it on a task's design model (the ideal plant, board free)
so that every variant of the task (locked board, contact plant) shares one action; the
base pose policy's action bases
(:func:`~ipcontrol.policies.base_pose.inflation.board_tilt_basis`,
:func:`~ipcontrol.policies.base_pose.inflation.com_shift_basis`) and ``com_shift.<axis>``
are this rule with their conditions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models.modes import modal_decomposition
from ipcontrol.systems.base import FloatArray
from ipcontrol.systems.fingerprint import combine
from ipcontrol.world.world import World
from ipcontrol.world.worlds import world_xml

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


COM_CONDITIONS: tuple[str, ...] = ("com.x", "com.y", "com.z")
"""Conditions of :func:`min_inertia_basis` on the humanoid's centre of mass (world axes) [m]."""


def condition_choices(world: World) -> tuple[str, ...]:
    """Names :func:`min_inertia_basis` accepts as conditions on ``world``: the CoM axes
    and every one-degree-of-freedom (hinge or slide) joint, props included."""
    m = world.model
    simple = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    joints = tuple(m.joint(j).name for j in range(m.njnt) if int(m.jnt_type[j]) in simple)
    return (*COM_CONDITIONS, *joints)


def prop_coordinates(world: World) -> tuple[str, ...]:
    """The prop's independent coordinates in ``world`` (joint names): the plank's tilt
    and the roller's lateral position where they are joints (``bongo``: both;
    ``seesaw``: the tilt; ``stand`` or a locked board: none).  The other prop joints
    follow from these through the rolling constraints."""
    return tuple(j for j in ("board_tilt", "roller_x") if j in world._prop_joints)


def min_inertia_basis(
    world: World,
    targets: Mapping[str, float],
    hold: Iterable[str] = (),
    *,
    qpos: FloatArray | None = None,
) -> FloatArray:
    """The least-inertia displacement (nv x 1) meeting ``targets`` (thesis §3.7, §4.6).

    Solves ``min δqᵀ M δq`` subject to ``Jc δq = 0`` (the world's contact constraints
    at first order), ``c(δq) = value`` for every ``(c, value)`` of ``targets`` and
    ``c(δq) = 0`` for every ``c`` in ``hold``, at ``qpos`` (default: the stance) with
    the world's mass matrix M: one KKT system, in MuJoCo's tangent space.

    A condition is a one-degree-of-freedom joint's name (its displacement [m or rad])
    or ``com.x``, ``com.y``, ``com.z`` (the humanoid's CoM along a world axis [m]).
    Examples: ``{"com.x": 1.0}`` on ``stand`` (one metre of lateral CoM shift per unit);
    ``{"board_tilt": 1.0, "com.x": 0.0}`` with ``hold=("roller_x",)`` on ``bongo`` (the
    plank tilted one radian with neither CoM nor roller moving).

    Raises:
        InvalidChoice: an unknown condition (the message lists those of ``world``).
        InvalidValue: a condition given twice, a non-finite value or pose, or
            conditions that cannot all be met together with the constraints.
    """
    valid = condition_choices(world)
    conditions = [(str(k), float(v)) for k, v in targets.items()] + [(str(k), 0.0) for k in hold]
    if not conditions:
        raise InvalidValue(
            f"min_inertia_basis needs at least one condition; valid on {world.task!r}: {', '.join(valid)}"
        )
    names = [c for c, _ in conditions]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise InvalidValue(f"condition(s) given twice (as a target or held): {', '.join(dup)}")
    for c, v in conditions:
        if c not in valid:
            raise InvalidChoice(f"min-inertia condition (task {world.task})", c, valid)
        if not np.isfinite(v):
            raise InvalidValue(f"condition {c} = {v!r} is not finite")
    q0 = world.stance_qpos() if qpos is None else np.asarray(qpos, dtype=float)
    if q0.shape != (world.nq,) or not np.all(np.isfinite(q0)):
        raise InvalidValue(f"qpos must be {world.nq} finite values, got shape {q0.shape}")
    m = world.model
    st = DynamicsModel(world).state(q0, np.zeros(world.nv))
    # rows: the constraints, then the joint conditions, then the CoM conditions (in order)
    joints = [(int(m.jnt_dofadr[m.joint(c).id]), v) for c, v in conditions if c not in COM_CONDITIONS]
    coms = [(COM_CONDITIONS.index(c), v) for c, v in conditions if c in COM_CONDITIONS]
    row_names = [c for c in names if c not in COM_CONDITIONS] + [c for c in names if c in COM_CONDITIONS]
    rows = [st.jc]
    if joints:
        rows.append(np.eye(world.nv)[[j for j, _ in joints]])
    if coms:
        rows.append(st.com_jacobian[[k for k, _ in coms]])
    C = np.vstack(rows)
    d = np.zeros(C.shape[0])
    for i, (_, v) in enumerate(joints + coms):
        if v:
            d[st.nc + i] = v
    n = world.nv
    K = np.block([[st.mass_matrix, C.T], [C, -1e-12 * np.eye(C.shape[0])]])
    dq = np.linalg.solve(K, np.concatenate([np.zeros(n), d]))[:n]
    miss = np.abs(C @ dq - d)
    scale = max(1.0, float(np.max(np.abs(d)))) * max(1.0, float(np.max(np.abs(C))) * float(np.linalg.norm(dq)))
    if not np.all(np.isfinite(dq)) or float(np.max(miss)) > 1e-8 * scale:
        worst = int(np.argmax(miss)) if np.all(np.isfinite(miss)) else 0
        what = st.constraint_names[worst] if worst < st.nc else row_names[worst - st.nc]
        raise InvalidValue(
            f"the conditions {', '.join(f'{c}={v:g}' for c, v in conditions)} cannot all be met with the "
            f"constraints of {world.task!r} (row {what!r} misses by {float(miss[worst]):.3g}); drop or change one"
        )
    return dq[:, None]


def complete_displacement(world: World, qpos: FloatArray, joint_displacement: FloatArray) -> FloatArray:
    """A full tangent displacement (nv,) with the given actuated-joint part that keeps
    the constraints at first order (``Jc δq = 0``), with the least unactuated motion
    in the inertia metric among those (least squares on the unactuated coordinates)."""
    dyn = DynamicsModel(world)
    st = dyn.state(qpos, np.zeros(world.nv))
    a = world.actuated_dofs
    u = np.setdiff1d(np.arange(world.nv), a)
    dq = np.zeros(world.nv)
    dq[a] = joint_displacement
    if u.size:
        Ju = st.jc[:, u]
        dq[u] = np.linalg.lstsq(Ju, -st.jc[:, a] @ dq[a], rcond=None)[0]
    return dq


def design_world(world: World) -> World:
    """The ideal-plant model of ``world``'s task with the board free: the model the
    action bases are defined on."""
    phys = dataclasses.replace(world.description.physics, board_locked=False)
    return World(world_xml(world.task, "ideal", phys, robot=world.description.robot))


def design_basis(world: World, targets: Mapping[str, float], hold: Iterable[str] | None = None) -> FloatArray:
    """:func:`~ipcontrol.models.actions.min_inertia_basis` of ``targets`` and ``hold``
    for ``world`` (nv x 1), defined on its design model: the ideal plant of its task
    with the board free, at the stance.  ``hold`` defaults to the prop's coordinates
    that are not targets (:func:`~ipcontrol.models.actions.prop_coordinates`).  A world
    of another size (a locked board, the contact plant) gets the joint part, the
    unactuated coordinates completed by :func:`complete_displacement`, so every variant
    of a task shares one action."""
    goal = tuple((str(k), float(v)) for k, v in targets.items())
    held = None if hold is None else tuple(str(j) for j in hold)
    d = world.description
    key = (d.task, d.robot, d.xml, repr(d.physics), goal, held)
    found = _DESIGN_BASES.get(key)
    if found is None:
        free = design_world(world)
        h = tuple(j for j in prop_coordinates(free) if j not in targets) if held is None else held
        found = (_frozen(min_inertia_basis(free, dict(goal), h)), int(free.nv), free.actuated_dofs)
        while len(_DESIGN_BASES) >= _DESIGN_BASES_MAX:
            _DESIGN_BASES.pop(next(iter(_DESIGN_BASES)))
        _DESIGN_BASES[key] = found
    dq, nv_free, actuated_free = found
    if world.nv == nv_free:
        return dq.copy()
    joint_part = dq[actuated_free, 0]
    return complete_displacement(world, world.stance_qpos(), joint_part)[:, None]


_DESIGN_BASES: dict[tuple[object, ...], tuple[FloatArray, int, Any]] = {}
""":func:`design_basis`'s design-model solutions, by what determines them (the world's
task, robot, MJCF and physics options; the targets and held coordinates): the design
model is compiled and solved once per process, not once per policy built."""
_DESIGN_BASES_MAX = 64


def _frozen(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def action_choices(world: World) -> tuple[str, ...]:
    """Names accepted by :func:`builtin_action`."""
    names = ["board_tilt"] if world.has_roller and world._prop_joints else []
    names += ["com_shift.x", "com_shift.y"]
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
    if name in ("com_shift.x", "com_shift.y"):
        if kind != "pose":
            raise InvalidValue(f"{name} is a pose action (joint displacement per metre); this system takes {kind}")
        vec = design_basis(world, {f"com.{name[-1]}": 1.0})[world.actuated_dofs, 0]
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
    world: World, spec: str | Iterable[str | ActionBasis], kind: str, input_size: int | None = None
) -> ActionBasis:
    """An action basis from names and/or ActionBasis objects, all of ``kind``
    (``input_size``: the system's input size, needed for ``command.<i>``); a string is
    a comma-separated list of names.

    Raises:
        InvalidValue: an empty list or entry, or an action given twice.
    """
    from ipcontrol.models.features import split_names

    items = split_names(spec, "action") if isinstance(spec, str) else list(spec)
    named = [str(i) for i in items if not isinstance(i, ActionBasis)]
    dup = sorted({n for n in named if named.count(n) > 1})
    if dup:
        raise InvalidValue(f"action(s) given twice: {', '.join(dup)}")
    parts: list[ActionBasis] = []
    for item in items:
        if isinstance(item, ActionBasis):
            if item.kind != kind:
                raise InvalidValue(
                    f"action(s) {', '.join(item.names)} are {item.kind} actions; this system takes {kind}"
                )
            parts.append(item)
        else:
            parts.append(builtin_action(world, str(item), kind, input_size))
    return ActionBasis.stack(parts)
