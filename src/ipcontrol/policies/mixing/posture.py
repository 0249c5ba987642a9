"""The body posture sub-policy of the mixing controller (thesis §4.4.2): a PD on a
subset of joints about a fixed reference or, on the seesaw, one interpolated between
the initial pose and its mirror image by the plank angle."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidChoice
from ipcontrol.policies.mixing import _kernels
from ipcontrol.policies.mixing.problem import ActionRows, Layout
from ipcontrol.policies.mixing.subpolicies import MixingTick, check_weight
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

USE_COMPILED_POSTURE: bool = _kernels.AVAILABLE
"""Compute the mirrored posture rows (all joints) in one compiled call
(:func:`ipcontrol.policies.mixing._kernels.posture_mirror_rows`) when numba is
installed; False: the NumPy expressions (bit for bit the same; tests compare)."""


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
    weights the other way round, which would start at the mirror image).  With
    ``follow_rate`` the reference's motion with the plank is fed forward: the
    damping acts on ``q̇ - (dq_des/dθ) θ̇`` and, in acceleration mode, the rows ask
    for ``q̈ - (dq_des/dθ) θ̈ = U_des`` with θ̈ the plank's acceleration in x
    (``board_dof``), so that the joints follow the plank whatever acceleration the
    mixer gives it (else a plank at 1 rad/s would be resisted by the damping of
    every joint that has to follow it, and the body would tilt with the plank).

    With ``shift_pose`` (the initial pose re-posed, feet and pelvis orientation kept,
    so that the CoM is over the pivot) and ``shift(tick)`` (the desired CoM as a
    fraction: 0 at the initial CoM, 1 over the pivot, 2 at its mirror image), the
    pose on the initial stop is ``q_init + shift (shift_pose - q_init)`` and the
    one on the other stop the mirror image of the pose for ``2 - shift``, so the
    reference has its CoM near the desired CoM while the CoM is moved on a resting
    plank too (S1), not only as the plank turns.  Without it a CoM shift over
    the stop is made by whatever joints the mixer finds (in S1 the knee of the
    raised leg bent 0.47 rad from its reference) and, once the stop row is dropped,
    the free plank is used to shave those posture errors.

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
    follow_rate: bool = True
    board_dof: int = -1
    shift_pose: FloatArray | None = None
    shift: Callable[[MixingTick], float] | None = None
    name: str = "posture"
    last_alpha: float = 0.0
    _template: tuple[tuple[object, ...], FloatArray] | None = field(default=None, repr=False, compare=False)
    _all: tuple[np.ndarray, int, bool] | None = field(default=None, repr=False, compare=False)
    _mirror_cache: tuple[tuple[object, ...], tuple[FloatArray, FloatArray, FloatArray, FloatArray]] | None = field(
        default=None, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.mode not in ("acceleration", "torque"):
            raise InvalidChoice("posture mode", self.mode, ("acceleration", "torque"))
        if self.reference not in ("fixed", "mirror"):
            raise InvalidChoice("posture reference", self.reference, ("fixed", "mirror"))

    def _ends(self, shift: float) -> tuple[FloatArray, FloatArray]:
        """The reference on the initial stop and on the other one, for a desired-CoM
        fraction ``shift`` (0: the initial CoM, 1: over the pivot, 2: its mirror)."""
        idx, sgn = self.mirror  # type: ignore[misc]
        q0 = self.q_init
        if self.shift_pose is None or shift == 0.0:
            return q0, sgn * q0[idx]
        dq = self.shift_pose - q0
        left = q0 + shift * dq
        right_src = q0 + (2.0 - shift) * dq
        return left, sgn * right_src[idx]

    def _mirrored(self) -> bool:
        return self.reference != "fixed" and self.mirror is not None and abs(self.board_init) >= 1e-3

    def reference_pose(self, board_angle: float, shift: float = 0.0) -> FloatArray:
        """q_des (all actuated joints) at plank angle ``board_angle`` [rad] (and with
        ``shift_pose``, desired-CoM fraction ``shift``, see :meth:`rows`)."""
        if not self._mirrored():
            self.last_alpha = 0.0
            return self.q_init
        # clip to [0, 1] (min/max: np.clip's overhead on a scalar is ~3 µs a tick)
        alpha = min(max(float((board_angle - self.board_init) / (-2.0 * self.board_init)), 0.0), 1.0)
        self.last_alpha = alpha
        left, right = self._ends(shift)
        return (1 - alpha) * left + alpha * right  # type: ignore[no-any-return]

    def reference_slope(self, shift: float = 0.0) -> FloatArray:
        """dq_des/dθ [rad/rad]: how the mirrored reference moves with the plank (zero
        for a fixed reference)."""
        if not self._mirrored():
            return np.zeros_like(self.q_init)
        left, right = self._ends(shift)
        return (right - left) / (-2.0 * self.board_init)  # type: ignore[no-any-return]

    def rows(self, tick: MixingTick) -> ActionRows:
        shift = float(self.shift(tick)) if self.shift is not None and self.shift_pose is not None else 0.0
        j = self.joints
        L = tick.layout
        J = self._selection(L).copy()
        if not self._mirrored():
            # a fixed reference: q_des = q_init, dq_des/dθ = 0 (the same values as the
            # general formula below, with fewer array operations)
            self.last_alpha = 0.0
            q0 = self.q_init
            if self._all_joints(len(q0)):
                u = -self.kp * (tick.joint_pos - q0) - self.kd * tick.joint_vel
            else:
                u = -self.kp * (tick.joint_pos[j] - q0[j]) - self.kd * tick.joint_vel[j]
            return ActionRows(
                self.name, J, u, self.weight, "rad/s²" if self.mode == "acceleration" else "N·m", self.mode == "torque"
            )
        # reference_pose and reference_slope with the two ends computed once
        alpha = min(max(float((tick.board_angle - self.board_init) / (-2.0 * self.board_init)), 0.0), 1.0)
        self.last_alpha = alpha
        if USE_COMPILED_POSTURE and self._all_joints(len(self.q_init)):
            # one compiled call with the mirror images precomputed (bit for bit the
            # NumPy expressions below: a mirror only permutes and flips signs)
            q0, dq, m0, mdq = self._mirror_parts()
            u, slope = _kernels.posture_mirror_rows(
                q0,
                dq,
                m0,
                mdq,
                shift,
                self.shift_pose is not None and shift != 0.0,
                alpha,
                self.board_init,
                self.follow_rate,
                self.kp,
                self.kd,
                tick.joint_pos,
                tick.joint_vel,
                tick.board_rate,
            )
            if self.mode == "acceleration":
                if self.board_dof >= 0 and self.follow_rate:
                    J[:, L.qacc.start + self.board_dof] = -slope
                return ActionRows(self.name, J, u, self.weight, "rad/s²", False)
            return ActionRows(self.name, J, u, self.weight, "N·m", True)
        left, right = self._ends(shift)
        q_des = (1 - alpha) * left + alpha * right
        slope = (right - left) / (-2.0 * self.board_init) if self.follow_rate else np.zeros(len(q_des))
        if self._all_joints(len(q_des)):  # (j = all joints in order: no fancy indexing)
            u = -self.kp * (tick.joint_pos - q_des) - self.kd * (tick.joint_vel - slope * tick.board_rate)
            if self.mode == "acceleration" and self.board_dof >= 0 and self.follow_rate:
                J[:, L.qacc.start + self.board_dof] = -slope
                return ActionRows(self.name, J, u, self.weight, "rad/s²", False)
            slope_j = slope
        else:
            u = -self.kp * (tick.joint_pos[j] - q_des[j]) - self.kd * (tick.joint_vel[j] - slope[j] * tick.board_rate)
            slope_j = slope[j]
        if self.mode == "acceleration":
            if self.board_dof >= 0 and self.follow_rate:
                # q̈_j - (dq_des/dθ)_j θ̈: follow whatever acceleration the plank gets
                J[:, L.qacc.start + self.board_dof] = -slope_j
            units = "rad/s²"
        else:
            units = "N·m"
        return ActionRows(self.name, J, u, self.weight, units, self.mode == "torque")

    def _mirror_parts(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(q0, dq, mirror(q0), mirror(dq)) with dq = shift_pose - q_init (zeros
        without a shift pose; the kernel then ignores them), rebuilt when q_init,
        shift_pose or the mirror is replaced (the controller replaces them at the
        switch and never writes into them; the cache holds them, so identity is safe)."""
        sp = self.shift_pose
        cached = self._mirror_cache
        if (
            cached is None
            or cached[0][0] is not self.q_init
            or cached[0][1] is not sp
            or cached[0][2] is not self.mirror
        ):
            idx, sgn = self.mirror  # type: ignore[misc]
            q0 = np.ascontiguousarray(self.q_init, dtype=float)
            dq = np.zeros_like(q0) if sp is None else np.asarray(sp - q0, dtype=float)
            parts = (q0, dq, sgn * q0[idx], sgn * dq[idx])
            cached = self._mirror_cache = ((self.q_init, sp, self.mirror), parts)
        return cached[1]

    def _all_joints(self, n: int) -> bool:
        """Whether ``joints`` is 0, 1, ..., n-1 (all actuated joints in order; cached
        per joints array)."""
        j = self.joints
        cached = self._all
        if cached is None or cached[0] is not j or cached[1] != n:
            cached = self._all = (j, n, len(j) == n and bool(np.array_equal(j, np.arange(n))))
        return cached[2]

    def _selection(self, L: Layout) -> FloatArray:
        """The constant part of the rows' Jacobian -- the selection of q̈_j (or τ_j) --
        built once per layout, joint set and mode (the rows copy it)."""
        j = self.joints
        key = (L, self.mode, j.tobytes(), self.actuated_dofs.tobytes())
        if self._template is None or self._template[0] != key:
            J = np.zeros((len(j), L.n))
            if self.mode == "acceleration":
                J[np.arange(len(j)), L.qacc.start + self.actuated_dofs[j]] = 1.0
            else:
                J[np.arange(len(j)), L.tau.start + j] = 1.0
            J.flags.writeable = False
            self._template = (key, J)
        return self._template[1]
