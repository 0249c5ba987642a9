"""The sub-policies of the seesaw controller (thesis §4.4): lumped-mass balance
(§4.4.1), body posture PD (§4.4.2) and static contact load (§4.4.3).

Each is a small object with a ``name``, a ``weight`` and ``rows(tick)`` returning
:class:`~ipcontrol.policies.mixing.problem.ActionRows` over x = [q̈, λ, τ].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.mixing.problem import ActionRows, Layout
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]
SIDES = ("left", "right")


def check_weight(name: str, weight: float) -> float:
    """A sub-policy weight must be a finite number >= 0 (0 switches it off)."""
    if isinstance(weight, bool) or not isinstance(weight, int | float) or not math.isfinite(weight) or weight < 0:
        raise InvalidValue(f"weight of sub-policy {name!r} must be a finite number >= 0, got {weight!r}")
    return float(weight)


def check_gain(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise InvalidValue(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass
class MixingTick:
    """What the sub-policies see in one tick.

    Attributes:
        state: the (adapted) dynamics state.
        layout: block sizes of x.
        foot_cols: each foot's six columns within λ.
        com_xy: the CoM estimate the balance policy uses (adapted), world [m].
        com_vel_xy: its velocity [m/s].
        com_height: CoM height above the support plane [m].
        board_angle: plank tilt [rad] (0 without a plank).
        time: [s].
        joint_pos, joint_vel: actuated joint angles [rad] and rates [rad/s].
    """

    state: DynamicsState
    layout: Layout
    foot_cols: dict[str, slice]
    com_xy: FloatArray
    com_vel_xy: FloatArray
    com_height: float
    board_angle: float
    time: float
    joint_pos: FloatArray
    joint_vel: FloatArray
    notes: dict[str, float] = field(default_factory=dict)


def _plane_tangents(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Tangents of the support plane: t_y along world y (the plank's hinge axis) and
    t_x = t_y × n (≈ world x)."""
    ty = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
    ty /= np.linalg.norm(ty)
    n = normal
    tx = np.array([ty[1] * n[2] - ty[2] * n[1], ty[2] * n[0] - ty[0] * n[2], ty[0] * n[1] - ty[1] * n[0]])
    return tx, ty


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def wrench_about(tick: MixingTick, point: FloatArray) -> FloatArray:
    """Rows (6 x n): the total foot force and its moment about ``point`` from x's λ."""
    J = np.zeros((6, tick.layout.n))
    for side in SIDES:
        c = tick.layout.nv + tick.foot_cols[side].start
        J[:3, c : c + 3] = np.eye(3)
        J[3:, c : c + 3] = _skew(tick.state.sole_pos[side] - point)
        J[3:, c + 3 : c + 6] = np.eye(3)
    return J


@dataclass
class LumpedMassBalance:
    """Lumped-mass balance (§4.4.1): a linear policy on the CoM state producing a
    desired CoP (``mode="cop"``) or a desired total CoM load (``mode="load"``),
    kept inside the support region.

    Desired CoM acceleration ``a = -kp (c - c_des) - kd ċ`` (horizontal); the CoP
    of the linear inverted pendulum that produces it, ``p = c - (h/g) a``, clipped
    into the support polygon's bounding box shrunk by ``support_margin``.

    ``cop``: U_err = the total foot moment about the desired CoP, its two
    components tangent to the support plane [N·m] (eq. in §4.4.1).
    ``load``: U_err = [Σf - m(a - g); Σ m + (p_i - c) × f_i] [N, N·m].

    Args:
        weight: w >= 0.
        mode: ``cop`` or ``load``.
        kp, kd: [1/s²], [1/s].
        support_margin: [m].
        target: the desired CoM (horizontal) as a function of the tick.
    """

    weight: float = 100.0
    mode: str = "cop"
    kp: float = 20.0
    kd: float = 8.0
    support_margin: float = 0.02
    target: Callable[[MixingTick], FloatArray] | None = None
    name: str = "balance"
    last_cop_des: FloatArray = field(default_factory=lambda: np.zeros(3))
    last_com_des: FloatArray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.mode not in ("cop", "load"):
            raise InvalidChoice("lumped-mass balance mode", self.mode, ("cop", "load"))
        check_gain("balance kp", self.kp)
        check_gain("balance kd", self.kd)
        check_gain("balance support_margin", self.support_margin)

    def rows(self, tick: MixingTick) -> ActionRows:
        st = tick.state
        g = float(np.linalg.norm(st.gravity))
        c_des = self.target(tick) if self.target is not None else tick.com_xy
        self.last_com_des = np.asarray(c_des, dtype=float).copy()
        a = -self.kp * (tick.com_xy - c_des) - self.kd * tick.com_vel_xy
        cop = tick.com_xy - (tick.com_height / g) * a
        corners = st.support_corners[:, :2]  # the box of the support polygon = the box of its corners
        lo = corners.min(axis=0) + self.support_margin
        hi = corners.max(axis=0) - self.support_margin
        cop = np.clip(cop, lo, np.maximum(hi, lo))
        a = (tick.com_xy - cop) * g / tick.com_height  # the acceleration the clipped CoP gives
        o, n = st.support_plane
        # the CoP point on the support plane
        z = o[2] - (n[0] * (cop[0] - o[0]) + n[1] * (cop[1] - o[1])) / n[2]
        point = np.array([cop[0], cop[1], z])
        self.last_cop_des = point
        W = wrench_about(tick, point)
        if self.mode == "cop":
            tx, ty = _plane_tangents(n)
            J = np.vstack([tx @ W[3:], ty @ W[3:]])
            return ActionRows(self.name, J, np.zeros(2), self.weight, "N·m")
        com3 = np.array([tick.com_xy[0], tick.com_xy[1], st.com[2]])
        Wc = wrench_about(tick, com3)
        m = st.humanoid_mass
        force = m * (np.array([a[0], a[1], 0.0]) - st.gravity)
        return ActionRows(self.name, Wc, np.concatenate([force, np.zeros(3)]), self.weight, "N, N·m")


def mirror_map(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The mirror image in the robot's sagittal plane (x → -x) of actuated joint
    angles: ``mirror(q)[i] = sign[i] * q[index[i]]``.  Left and right joints swap;
    the sign comes from reflecting each joint's world axis at the stance (an axial
    vector a maps to ``-P a``, P = diag(-1, 1, 1))."""
    import mujoco

    m = world.model
    d = world.new_data()
    d.qpos[:] = world.stance_qpos()
    mujoco.mj_kinematics(m, d)
    names = list(world.actuated_joints)
    index = np.zeros(len(names), dtype=int)
    sign = np.ones(len(names))
    P = np.diag([-1.0, 1.0, 1.0])
    for i, name in enumerate(names):
        partner = (
            "right_" + name[5:]
            if name.startswith("left_")
            else "left_" + name[6:]
            if name.startswith("right_")
            else name
        )
        j = names.index(partner)
        a_i = d.xaxis[m.joint(name).id]
        a_j = d.xaxis[m.joint(partner).id]
        index[i] = j
        sign[i] = 1.0 if float(-(P @ a_j) @ a_i) > 0 else -1.0
    return index, sign


@dataclass
class BodyPosture:
    """Body posture PD (§4.4.2): ``U_des = -H K [q - q_des; q̇]`` on a subset of
    joints, as desired accelerations (U_err = q̈_j - U_des [rad/s²]) or torques
    (U_err = τ_j - U_des [N·m]).

    The reference is fixed (``q_init``), or on the seesaw interpolated between the
    initial pose and its mirror image by the plank angle:
    ``q_des = (1 - α) q_init + α mirror(q_init)``, ``α = clip((θ - θ_init) / (-2 θ_init), 0, 1)``
    (so α = 0 at the initial angle and 1 at its inverse; the thesis prints the
    weights the other way round, which would start at the mirror image).

    Args:
        joints: actuated joint indices the policy acts on.
        kp, kd: [1/s²], [1/s] (acceleration mode) or [N·m/rad], [N·m·s/rad] (torque).
    """

    weight: float
    joints: np.ndarray
    kp: FloatArray
    kd: FloatArray
    mode: str = "acceleration"
    reference: str = "fixed"
    q_init: FloatArray = field(default_factory=lambda: np.zeros(0))
    board_init: float = 0.0
    mirror: tuple[np.ndarray, np.ndarray] | None = None
    actuated_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    name: str = "posture"
    last_alpha: float = 0.0

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.mode not in ("acceleration", "torque"):
            raise InvalidChoice("posture mode", self.mode, ("acceleration", "torque"))
        if self.reference not in ("fixed", "mirror"):
            raise InvalidChoice("posture reference", self.reference, ("fixed", "mirror"))

    def reference_pose(self, board_angle: float) -> FloatArray:
        """q_des (all actuated joints) at plank angle ``board_angle`` [rad]."""
        if self.reference == "fixed" or self.mirror is None or abs(self.board_init) < 1e-3:
            self.last_alpha = 0.0
            return self.q_init
        idx, sgn = self.mirror
        alpha = float(np.clip((board_angle - self.board_init) / (-2.0 * self.board_init), 0.0, 1.0))
        self.last_alpha = alpha
        return (1 - alpha) * self.q_init + alpha * (sgn * self.q_init[idx])  # type: ignore[no-any-return]

    def rows(self, tick: MixingTick) -> ActionRows:
        q_des = self.reference_pose(tick.board_angle)
        j = self.joints
        u = -self.kp * (tick.joint_pos[j] - q_des[j]) - self.kd * tick.joint_vel[j]
        L = tick.layout
        J = np.zeros((len(j), L.n))
        if self.mode == "acceleration":
            J[np.arange(len(j)), L.qacc.start + self.actuated_dofs[j]] = 1.0
            units = "rad/s²"
        else:
            J[np.arange(len(j)), L.tau.start + j] = 1.0
            units = "N·m"
        return ActionRows(self.name, J, u, self.weight, units)


@dataclass
class StaticContactLoad:
    """Static contact load (§4.4.3): each foot's moment about a sole axis equal to
    a constant (``mode="each"``: U_err = [G m_l - c; G m_r - c]), or the difference
    of the two constant (``mode="difference"``: U_err = G(m_l - m_r) - c) [N·m].
    The seesaw used zero moment about the soles' x axes (forward).

    Args:
        axis: sole-frame axis ``x``, ``y`` or ``z``.
        value: c [N·m].
    """

    weight: float = 10.0
    axis: str = "x"
    mode: str = "each"
    value: float = 0.0
    name: str = "contact"

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.axis not in ("x", "y", "z"):
            raise InvalidChoice("contact-load axis", self.axis, ("x", "y", "z"))
        if self.mode not in ("each", "difference"):
            raise InvalidChoice("contact-load mode", self.mode, ("each", "difference"))
        if not math.isfinite(self.value):
            raise InvalidValue(f"contact-load value must be finite, got {self.value!r}")

    def rows(self, tick: MixingTick) -> ActionRows:
        k = "xyz".index(self.axis)
        L = tick.layout
        per = {}
        for side in SIDES:
            r = np.zeros(L.n)
            c = L.nv + tick.foot_cols[side].start + 3
            r[c : c + 3] = tick.state.sole_mat[side][:, k]
            per[side] = r
        if self.mode == "each":
            return ActionRows(
                self.name, np.vstack([per["left"], per["right"]]), np.full(2, self.value), self.weight, "N·m"
            )
        return ActionRows(self.name, (per["left"] - per["right"])[None, :], np.array([self.value]), self.weight, "N·m")


def joint_indices(world: World, names: Sequence[str] | None) -> np.ndarray:
    """Actuated-joint indices of ``names`` (all joints for None).

    Raises:
        InvalidChoice: an unknown joint name (lists the valid ones)."""
    joints = list(world.actuated_joints)
    if names is None:
        return np.arange(len(joints))
    out = []
    for n in names:
        if n not in joints:
            raise InvalidChoice("joint", n, joints)
        out.append(joints.index(n))
    return np.array(out, dtype=int)


@dataclass
class BoardMotion:
    """Seesaw only: the plank's motion between its end stops (the plank is part of
    the reduced seesaw model, Fig. 4.2).  While the plank is off its stops it is
    light (I ≈ 0.37 kg·m²) and a centimetre of CoP offset from the pivot gives it
    ≈ 25 rad/s²; this row asks for ``θ̈ = -kp (θ - θ_target) - kd θ̇`` with the target
    the stop on the side of the estimated CoM, so the mixer moves the CoP to carry
    the plank over at a controlled rate.  U_err = q̈_board - θ̈_des [rad/s²]."""

    weight: float = 10.0
    kp: float = 30.0
    kd: float = 11.0
    board_dof: int = -1
    limit: float = 0.1745
    pivot_x: float = 0.0
    name: str = "board"
    last_target: float = 0.0

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)

    def rows(self, tick: MixingTick) -> ActionRows:
        L = tick.layout
        J = np.zeros((1, L.n))
        if self.board_dof < 0:
            return ActionRows(self.name, J, np.zeros(1), 0.0, "rad/s²")
        side = math.copysign(1.0, float(tick.com_xy[0]) - self.pivot_x)
        target = side * self.limit
        self.last_target = target
        rate = float(tick.state.qvel[self.board_dof])
        J[0, L.qacc.start + self.board_dof] = 1.0
        u = -self.kp * (tick.board_angle - target) - self.kd * rate
        weight = self.weight
        return ActionRows(self.name, J, np.array([u]), weight, "rad/s²")
