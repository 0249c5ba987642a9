"""The task's constraint set ``Jc`` (thesis §3.2, eq. 3.1), computed from kinematics.

The rows are built here from body Jacobians (``mj_jac``/``mj_jacDot``) and the fixed
tendons' coefficients -- never read back from MuJoCo's constraint solver
(``efc_J``) -- so they form a model of the constraints that is independent of how the
simulated plant enforces them.

Row sets (every row is named ``<group>.<component>``; the component names the
matching entry of the constraint force ``λ``):

``<side>_foot.{fx,fy,fz,mx,my,mz}`` (every task and plant)
    The sole is fixed to its support: the world on ``stand``, the ``board`` body on
    ``seesaw`` and ``bongo``.  Rows 0-2 are the velocity of the sole site's point
    relative to the support's material point at the same place, rows 3-5 the angular
    velocity of the sole relative to the support; both in the **world frame**, taken
    at the sole site (the centre of the sole's underside).  In the ``ideal`` plant
    these are the weld constraints the plant enforces; in the ``contact`` plant they
    are the "feet flat on their support" assumption of the controller.
``floor_rolling``, ``board_rolling`` (``bongo``, ``ideal``)
    The roller rolls without slipping on the floor (``x = R·φ``) and under the plank
    (``s = R·(φ - θ)``): rows of the two fixed tendons, whose length is held at its
    reference value.
``roller_floor.{fx,fy,fz,mx,mz}``, ``roller_board.{fx,fy,fz,mx,mz}`` (``bongo``, ``contact``)
    The free roller and free plank of the contact plant, reduced to the thesis's
    planar rolling model: the roller's material point at the contact line has no
    velocity relative to the floor (``fx, fy, fz`` in the world frame) and the roller
    only spins about its own axis relative to the floor (``mx, mz``: angular velocity
    about world x and z is zero); likewise between roller and plank, with the
    translational rows in the **plank frame** (x along the plank, y along the
    roller axis, z the plank normal) and the rotational rows about the plank's x and
    z axes.  The contact point moves over both bodies as the roller rolls (its motion
    enters ``J̇c·v``).  The slip rows (``fx``, ``fy``) are velocity-level only
    (:attr:`ConstraintSet.holonomic` is False for them, and their residual is 0).

``J̇c·v`` is the exact time derivative of ``Jc(q)`` along the motion, times ``v``
(finite-difference tests check it), so ``Jc·q̈ + J̇c·v = d/dt (Jc·v)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue
from ipcontrol.world.props import FORCE_PLATE_PROUD_M, ROLLER_RADIUS_M
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

SIDES: tuple[str, str] = ("left", "right")
"""Foot order of the foot rows (left first)."""
FOOT_COMPONENTS: tuple[str, ...] = ("fx", "fy", "fz", "mx", "my", "mz")
"""Names of a foot's six rows: force then moment components."""
ROLLING_COMPONENTS: tuple[str, ...] = ("fx", "fy", "fz", "mx", "mz")
"""Names of the five rows of a contact-plant rolling contact."""


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of two float 3-vectors: the same products and differences in
    the same order (so the same values bit for bit) without ``np.cross``'s axis
    handling (≈ 10 µs a call for single vectors)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rotvec(mat: np.ndarray) -> np.ndarray:
    """Rotation vector (axis·angle) [rad] of a 3x3 rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat).ravel())
    out = np.zeros(3)
    mujoco.mju_quat2Vel(out, quat, 1.0)
    return out


class ConstraintValues(NamedTuple):
    """The constraint set evaluated at one state.

    Attributes:
        jacobian: ``Jc`` (nc x nv); ``Jc @ v`` is the constraint velocity [m/s, rad/s].
        jdot_v: ``J̇c·v`` (nc,) [m/s², rad/s²].
        residual: position-level violation (nc,) [m, rad]; 0 for the velocity-level
            rows (see :attr:`ConstraintSet.holonomic`).
        names: row names.
    """

    jacobian: FloatArray
    jdot_v: FloatArray
    residual: FloatArray
    names: tuple[str, ...]


@dataclass(frozen=True)
class FootConstraint:
    """One sole held fixed to its support.

    Attributes:
        side: ``"left"`` or ``"right"``.
        sole_body: body id of the sole plate.
        sole_site: site id of the sole site (centre of the sole's underside; site
            frame x forward along the foot, y to the foot's left, z up out of the sole).
        support_body: body id of the support (0 = world, or the board).
        anchor_pos: the sole site's target position in the support body frame [m].
        anchor_mat: the sole site's target orientation in the support body frame (3x3).
    """

    side: str
    sole_body: int
    sole_site: int
    support_body: int
    anchor_pos: FloatArray
    anchor_mat: FloatArray


class ConstraintSet:
    """The constraint set of a task world (thesis §3.2): names, sizes, evaluation.

    Build it once per :class:`~ipcontrol.world.World` with :meth:`for_world`;
    :meth:`evaluate` computes ``Jc``, ``J̇c·v`` and the residual from a ``data``
    whose position and velocity stages are current (``mj_fwdPosition`` and
    ``mj_fwdVelocity``, or ``mj_forward``).
    """

    def __init__(
        self,
        feet: tuple[FootConstraint, ...],
        tendons: tuple[tuple[str, FloatArray, float], ...],
        rolling_contact: tuple[int, int] | None,
        nv: int,
        qpos_of_dof: NDArray[np.int_],
        roller_radius: float = ROLLER_RADIUS_M,
    ) -> None:
        self.feet = feet
        self.roller_radius = float(roller_radius)  # [m] (the world's props)
        self._tendons = tendons  # (name, dense row (nv,), reference length)
        self._rolling = rolling_contact  # (roller body, board body) for the contact plant
        self.nv = nv
        self._qpos_of_dof = qpos_of_dof
        names: list[str] = []
        hol: list[bool] = []
        self.foot_rows: dict[str, slice] = {}
        for foot in feet:
            start = len(names)
            names += [f"{foot.side}_foot.{c}" for c in FOOT_COMPONENTS]
            hol += [True] * 6
            self.foot_rows[foot.side] = slice(start, start + 6)
        for name, _, _ in tendons:
            names.append(name)
            hol.append(True)
        if rolling_contact is not None:
            for group in ("roller_floor", "roller_board"):
                names += [f"{group}.{c}" for c in ROLLING_COMPONENTS]
                hol += [False, False, True, True, True]
        self.names: tuple[str, ...] = tuple(names)
        self.holonomic: NDArray[np.bool_] = _readonly(np.array(hol, dtype=bool))

    # ------------------------------------------------------------------ building
    @classmethod
    def for_world(cls, world: World, data: mujoco.MjData | None = None) -> ConstraintSet:
        """The constraint set of ``world``.

        Args:
            world: the task world.
            data: where to read the feet's targets on the ``contact`` plant (which
                has no anchor sites): the sole poses relative to their support at
                this data's qpos are the targets (``data`` is only read).  Defaults to the stance
                (:meth:`World.new_data`).  On the ``ideal`` plant the targets are the
                ``<side>_sole_anchor`` sites of the welds.
        """
        m = world.model
        if data is None:
            data = world.new_data()
        else:  # read only: kinematics in a scratch copy
            scratch = mujoco.MjData(m)
            scratch.qpos[:] = data.qpos
            mujoco.mj_kinematics(m, scratch)
            data = scratch
        support = m.body("board").id if world.has_board else 0
        feet: list[FootConstraint] = []
        for side in SIDES:
            site = world.sole_sites[side]
            anchor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{side}_sole_anchor")
            if anchor >= 0:
                if int(m.site_bodyid[anchor]) != support:
                    raise InvalidValue(
                        f"{side}_sole_anchor is on body {m.body(int(m.site_bodyid[anchor])).name!r}, "
                        f"expected the support {m.body(support).name!r}"
                    )
                pos = np.array(m.site_pos[anchor], dtype=float)
                mat = np.zeros(9)
                mujoco.mju_quat2Mat(mat, m.site_quat[anchor])
                rot = mat.reshape(3, 3)
            else:
                sup_pos, sup_mat = data.xpos[support], data.xmat[support].reshape(3, 3)
                pos = sup_mat.T @ (data.site_xpos[site] - sup_pos)
                rot = sup_mat.T @ data.site_xmat[site].reshape(3, 3)
            feet.append(
                FootConstraint(
                    side=side,
                    sole_body=int(world.sole_bodies[side]),
                    sole_site=int(site),
                    support_body=int(support),
                    anchor_pos=_readonly(np.array(pos, dtype=float)),
                    anchor_mat=_readonly(np.array(rot, dtype=float)),
                )
            )
        tendons: list[tuple[str, FloatArray, float]] = []
        for eq in range(m.neq):
            if int(m.eq_type[eq]) != int(mujoco.mjtEq.mjEQ_TENDON):
                continue
            if m.eq_obj2id[eq] >= 0:
                raise InvalidValue(f"tendon equality {m.eq(eq).name!r} couples two tendons; only one is supported")
            ten = int(m.eq_obj1id[eq])
            row = np.zeros(m.nv)
            for w in range(m.tendon_adr[ten], m.tendon_adr[ten] + m.tendon_num[ten]):
                if int(m.wrap_type[w]) != int(mujoco.mjtWrap.mjWRAP_JOINT):
                    raise InvalidValue(f"tendon {m.tendon(ten).name!r} is not a fixed tendon")
                row[m.jnt_dofadr[m.wrap_objid[w]]] += m.wrap_prm[w]
            # MuJoCo's tendon equality: L - L0 = polycoef[0] (no second tendon).
            target = float(m.tendon_length0[ten] + m.eq_data[eq, 0])
            tendons.append((m.eq(eq).name or m.tendon(ten).name, _readonly(row), target))
        rolling: tuple[int, int] | None = None
        roller_moves = world.has_roller and int(m.body_dofnum[m.body("roller").id]) > 0
        if roller_moves and world.plant == "contact":  # not when the board is locked
            rolling = (m.body("roller").id, m.body("board").id)
        qpos_of_dof = np.full(m.nv, -1, dtype=int)
        for j in range(m.njnt):
            if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                qpos_of_dof[m.jnt_dofadr[j]] = m.jnt_qposadr[j]
        return cls(tuple(feet), tuple(tendons), rolling, int(m.nv), qpos_of_dof, world.props.roller_radius)

    @property
    def n(self) -> int:
        """Number of constraint rows."""
        return len(self.names)

    def rows(self, prefix: str) -> NDArray[np.int_]:
        """Indices of the rows whose name starts with ``prefix`` (e.g. ``"left_foot"``)."""
        idx = [i for i, name in enumerate(self.names) if name.startswith(prefix)]
        if not idx:
            groups = sorted({name.split(".")[0] for name in self.names})
            raise InvalidValue(f"no constraint rows named {prefix!r}; groups: {', '.join(groups)}")
        return np.array(idx, dtype=int)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> ConstraintValues:
        """``Jc``, ``J̇c·v`` and the residual at ``data`` (position and velocity
        stages must be current)."""
        if model.nv != self.nv:
            raise InvalidValue(f"model has nv={model.nv}, the constraint set was built for nv={self.nv}")
        v = np.asarray(data.qvel, dtype=float)
        J = np.zeros((self.n, self.nv))
        a = np.zeros(self.n)
        r = np.zeros(self.n)
        row = 0
        for foot in self.feet:
            self._foot(model, data, v, foot, J[row : row + 6], a[row : row + 6], r[row : row + 6])
            row += 6
        for _, coef, target in self._tendons:
            J[row] = coef
            a[row] = 0.0  # fixed tendon: constant Jacobian
            r[row] = self._tendon_length(data, coef) - target
            row += 1
        if self._rolling is not None:
            roller, board = self._rolling
            self._rolling_rows(model, data, v, roller, board, J[row : row + 10], a[row : row + 10], r[row : row + 10])
            row += 10
        return ConstraintValues(_readonly(J), _readonly(a), _readonly(r), self.names)

    def _tendon_length(self, data: mujoco.MjData, coef: FloatArray) -> float:
        nz = np.flatnonzero(coef)
        adr = self._qpos_of_dof[nz]
        return float(coef[nz] @ data.qpos[adr])

    @staticmethod
    def _point_rows(
        model: mujoco.MjModel,
        data: mujoco.MjData,
        v: FloatArray,
        body: int,
        point: FloatArray,
        point_vel: FloatArray | None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Jacobians at a world ``point`` of ``body`` and their derivatives times v.

        ``point_vel`` is the velocity of the (moving) point; None means the point is
        attached to ``body``.  Returns ``(jacp, jacr, d/dt(jacp)·v, d/dt(jacr)·v)``."""
        nv = model.nv
        jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
        if body == 0:
            return jp, jr, np.zeros(3), np.zeros(3)
        dp, dr = np.zeros((3, nv)), np.zeros((3, nv))
        pt = np.ascontiguousarray(point, dtype=float)
        mujoco.mj_jac(model, data, jp, jr, pt, body)
        mujoco.mj_jacDot(model, data, dp, dr, pt, body)
        ap, ar = dp @ v, dr @ v
        if point_vel is not None:
            # jacp(p) v = v_o + ω × (p - o): moving p by δ adds ω × δ.
            ap = ap + cross3(jr @ v, point_vel - jp @ v)
        return jp, jr, ap, ar

    def _foot(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        v: FloatArray,
        foot: FootConstraint,
        J: FloatArray,
        a: FloatArray,
        r: FloatArray,
    ) -> None:
        p = data.site_xpos[foot.sole_site].copy()
        jp_s, jr_s, ap_s, ar_s = self._point_rows(model, data, v, foot.sole_body, p, None)
        p_dot = jp_s @ v
        jp_b, jr_b, ap_b, ar_b = self._point_rows(model, data, v, foot.support_body, p, p_dot)
        J[0:3] = jp_s - jp_b
        J[3:6] = jr_s - jr_b
        a[0:3] = ap_s - ap_b
        a[3:6] = ar_s - ar_b
        sup_pos = data.xpos[foot.support_body]
        sup_mat = data.xmat[foot.support_body].reshape(3, 3)
        anchor_pos = sup_pos + sup_mat @ foot.anchor_pos
        anchor_mat = sup_mat @ foot.anchor_mat
        r[0:3] = p - anchor_pos
        r[3:6] = _rotvec(data.site_xmat[foot.sole_site].reshape(3, 3) @ anchor_mat.T)

    def _rolling_rows(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        v: FloatArray,
        roller: int,
        board: int,
        J: FloatArray,
        a: FloatArray,
        r: FloatArray,
    ) -> None:
        R = self.roller_radius
        z = np.array([0.0, 0.0, 1.0])
        c = data.xpos[roller].copy()
        jp_c, jr_r, _, _ = self._point_rows(model, data, v, roller, c, None)
        c_dot = jp_c @ v
        w_r = jr_r @ v
        roller_mat = data.xmat[roller].reshape(3, 3)
        axis = roller_mat[:, 1]  # roller axis (its body y; the cylinder's zaxis is 0 1 0)

        # roller on the force plate (its top, the plane z = FORCE_PLATE_PROUD_M):
        # contact at c - R z.
        p = c - R * z
        jp, jr, ap, ar = self._point_rows(model, data, v, roller, p, c_dot)
        J[0:3] = jp
        a[0:3] = ap
        J[3] = jr[0]
        J[4] = jr[2]
        a[3] = ar[0]
        a[4] = ar[2]
        r[2] = c[2] - R - FORCE_PLATE_PROUD_M
        r[3] = axis[2]
        r[4] = -axis[0]

        # plank on the roller: contact at c + R n (n = plank normal, its z axis).
        b_pos = data.xpos[board].copy()
        b_mat = data.xmat[board].reshape(3, 3).copy()
        n = b_mat[:, 2]
        _, jr_b, _, _ = self._point_rows(model, data, v, board, b_pos, None)
        w_b = jr_b @ v
        p = c + R * n
        p_dot = c_dot + R * cross3(w_b, n)
        jp1, jr1, ap1, ar1 = self._point_rows(model, data, v, roller, p, p_dot)
        jp2, jr2, ap2, ar2 = self._point_rows(model, data, v, board, p, p_dot)
        jrel = jp1 - jp2
        w_rel_p = jrel @ v
        J[5:8] = b_mat.T @ jrel
        a[5:8] = b_mat.T @ (ap1 - ap2 - cross3(w_b, w_rel_p))
        w_rel = w_r - w_b
        for k, col in ((8, 0), (9, 2)):
            e = b_mat[:, col]
            J[k] = e @ (jr1 - jr2)
            a[k] = e @ (ar1 - ar2) + cross3(w_b, e) @ w_rel
        axis_b = b_mat.T @ axis
        r[7] = n @ (c - b_pos) + R
        r[8] = axis_b[2]
        r[9] = -axis_b[0]
