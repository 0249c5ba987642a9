"""Pose and plank geometry of the mixing controller's world: the CoM-shift pose of
the seesaw's mirrored posture reference, the plank's pivot and effective inertia."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]


def com_shift_pose(world: World, qpos: FloatArray, dx: float, iterations: int = 40) -> FloatArray:
    """``qpos`` re-posed so that the humanoid's CoM moves by ``dx`` [m] along world x,
    both soles, the pelvis orientation and the upper body kept (minimum-norm
    Gauss-Newton on the pelvis and leg coordinates, the prop fixed).  Returns the
    full qpos.

    Raises:
        InvalidValue: no such pose within the iterations (residual > 1e-6).
    """
    import mujoco

    m = world.model
    d = mujoco.MjData(m)
    q = np.array(qpos, dtype=float)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    pelvis = world.root_body
    root = int(m.jnt_dofadr[m.joint("root").id])
    legs = [int(m.jnt_dofadr[m.joint(n).id]) for n in world.robot.leg_joints]
    var = np.array(list(range(root, root + 6)) + legs, dtype=int)
    soles = {
        side: (np.array(d.site_xpos[sid]), np.array(d.site_xmat[sid]).reshape(3, 3))
        for side, sid in world.sole_sites.items()
    }
    pelvis_rot = np.array(d.xmat[pelvis]).reshape(3, 3)
    com_target = np.array(d.subtree_com[pelvis]) + np.array([dx, 0.0, 0.0])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    jcom = np.zeros((3, m.nv))
    err = np.inf
    for _ in range(iterations):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rows, res = [], []
        for side, sid in world.sole_sites.items():
            p0, r0 = soles[side]
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            rot_err = _rotation_error(r0, np.array(d.site_xmat[sid]).reshape(3, 3))
            rows += [jacp[:, var].copy(), jacr[:, var].copy()]
            res += [p0 - d.site_xpos[sid], rot_err]
        mujoco.mj_jacBody(m, d, jacp, jacr, pelvis)
        rows.append(jacr[:, var].copy())
        res.append(_rotation_error(pelvis_rot, np.array(d.xmat[pelvis]).reshape(3, 3)))
        mujoco.mj_jacSubtreeCom(m, d, jcom, pelvis)
        rows.append(jcom[:2, var].copy())
        res.append(com_target[:2] - d.subtree_com[pelvis][:2])
        J, r = np.vstack(rows), np.concatenate(res)
        err = float(np.max(np.abs(r)))
        if err < 1e-9:
            break
        step = np.linalg.lstsq(J, r, rcond=None)[0]
        dq = np.zeros(m.nv)
        dq[var] = step
        mujoco.mj_integratePos(m, q, dq, 1.0)
    if err > 1e-6:
        raise InvalidValue(f"no pose with the CoM moved by {dx!r} m (residual {err:.3g})")
    return q


def _rotation_error(want: FloatArray, have: FloatArray) -> FloatArray:
    """World-frame rotation vector taking ``have`` to ``want`` (3x3 matrices)."""
    import mujoco

    qw, qh = np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(qw, want.ravel())
    mujoco.mju_mat2Quat(qh, have.ravel())
    e = np.zeros(3)
    mujoco.mju_subQuat(e, qw, qh)  # in the frame of ``have``
    return have @ e  # type: ignore[no-any-return]


def plank_pivot_and_inertia(world: World) -> tuple[float, float]:
    """The seesaw pivot's world x [m] and the plank's effective inertia about it
    [kg·m²]: the plank's own (its mass-matrix entry) plus the feet and soles, which
    rotate with it while they are on it (point masses at their centres of mass)."""
    import mujoco

    m = world.model
    d = world.new_data()
    d.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(m, d)
    jid = m.joint("board_tilt").id
    anchor = np.array(d.xanchor[jid])
    dof = int(m.jnt_dofadr[jid])
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    inertia = float(full[dof, dof])
    for side in ("left", "right"):
        sole = int(world.sole_bodies[side])
        for b in (int(m.body_parentid[sole]), sole):  # the foot and its sole plate
            if b > 0:
                r = np.array(d.xipos[b]) - anchor
                inertia += float(m.body_mass[b]) * float(r[0] ** 2 + r[2] ** 2)
    return float(anchor[0]), inertia


def has_body(model: Any, name: str) -> bool:
    try:
        model.body(name)
    except KeyError:
        return False
    return True


def has_joint(model: Any, name: str) -> bool:
    try:
        model.joint(name)
    except KeyError:
        return False
    return True
