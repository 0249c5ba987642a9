"""The inertial regressor of thesis §5.3: ``τ = Y(q, q̇, q̈) φ``, linear in the link
parameters [An et al., 1988], built exactly from a MuJoCo model.

Each body's ten parameters, in its own frame about its origin:
``φ_b = (m, m·c_x, m·c_y, m·c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` (mass [kg],
first moments [kg·m], inertia about the body origin [kg·m²]).  The body's Newton-Euler
wrench about its origin, in its frame, is linear in ``φ_b`` given its angular velocity
ω, angular acceleration α and the acceleration of its origin less gravity ã:

    f = m ã + α × h + ω × (ω × h),   n = I α + ω × (I ω) + h × ã,   h = m c,

and the generalized forces are ``Σ_b J_bᵀ R_b (f, n)`` with ``J_b`` the body origin's
Jacobian (MuJoCo's ``mj_jacBody``; ``mj_jacDot`` gives the velocity-product terms).
:func:`regressor` returns the (nv, 10·bodies) matrix; the armature and joint damping of
the model are known and not part of it (:func:`known_forces`).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ipcontrol.world.world import refresh_subtree_masses

PARAMS_PER_BODY = 10
PARAM_NAMES: tuple[str, ...] = ("m", "hx", "hy", "hz", "ixx", "ixy", "ixz", "iyy", "iyz", "izz")
"""Names of a body's parameters, in :func:`regressor`'s column order."""


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _inertia_map(v: np.ndarray) -> np.ndarray:
    """``L(v)`` with ``I v = L(v) (ixx, ixy, ixz, iyy, iyz, izz)``."""
    x, y, z = v
    return np.array([[x, y, z, 0.0, 0.0, 0.0], [0.0, x, 0.0, y, z, 0.0], [0.0, 0.0, x, 0.0, y, z]])


def body_parameters(model: mujoco.MjModel, bodies: Sequence[int]) -> np.ndarray:
    """``φ`` of ``bodies`` from the model's mass, CoM and principal inertia: (10·n,)."""
    out = []
    for b in bodies:
        m = float(model.body_mass[b])
        c = model.body_ipos[b].copy()
        flat = np.zeros(9)
        mujoco.mju_quat2Mat(flat, model.body_iquat[b])
        rot = flat.reshape(3, 3)
        i_com = rot @ np.diag(model.body_inertia[b]) @ rot.T
        i_o = i_com + m * (c @ c * np.eye(3) - np.outer(c, c))
        out.append([m, *(m * c), i_o[0, 0], i_o[0, 1], i_o[0, 2], i_o[1, 1], i_o[1, 2], i_o[2, 2]])
    return np.array(out, dtype=float).ravel()


def set_body_parameters(model: mujoco.MjModel, bodies: Sequence[int], phi: np.ndarray) -> None:
    """Write ``φ`` into the model's mass, CoM and principal inertia (in place).  Where a
    body's parameters are not physical (mass ≤ 0, or an inertia about the CoM that is
    not positive definite) its mass and CoM are written and the inertia about the CoM
    is kept (scaled by the mass ratio)."""
    phi = np.asarray(phi, dtype=float).reshape(len(bodies), PARAMS_PER_BODY)
    for b, p in zip(bodies, phi, strict=True):
        m = float(p[0])
        if m <= 1e-6:
            continue
        old_m = float(model.body_mass[b])
        c = p[1:4] / m
        ixx, ixy, ixz, iyy, iyz, izz = p[4:]
        i_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        i_com = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))
        w, v = np.linalg.eigh(i_com)
        model.body_mass[b] = m
        model.body_ipos[b] = c
        if np.all(w > 1e-9) and w[0] + w[1] >= w[2] * (1 - 1e-9):
            if np.linalg.det(v) < 0:
                v[:, 0] = -v[:, 0]
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, v.ravel())
            model.body_inertia[b] = w
            model.body_iquat[b] = q
        else:
            model.body_inertia[b] *= m / old_m
    refresh_subtree_masses(model)


def regressor(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    bodies: Sequence[int],
    qpos: np.ndarray,
    qvel: np.ndarray,
    qacc: np.ndarray,
) -> np.ndarray:
    """``Y`` at one state: (nv, 10·len(bodies)), so that the generalized forces the
    rigid bodies need are ``Y @ body_parameters(model, bodies)`` (gravity from
    ``model.opt.gravity``).  ``data`` is scratch space."""
    d = data
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    mujoco.mj_comVel(model, d)
    nv = model.nv
    jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
    jpd, jrd = np.zeros((3, nv)), np.zeros((3, nv))
    out = np.zeros((nv, PARAMS_PER_BODY * len(bodies)))
    g = model.opt.gravity
    for k, b in enumerate(bodies):
        mujoco.mj_jacBody(model, d, jp, jr, b)
        mujoco.mj_jacDot(model, d, jpd, jrd, d.xpos[b], b)
        rot = d.xmat[b].reshape(3, 3)
        w = rot.T @ (jr @ qvel)
        a = rot.T @ (jr @ qacc + jrd @ qvel)
        acc = rot.T @ (jp @ qacc + jpd @ qvel - g)
        block = np.zeros((6, PARAMS_PER_BODY))
        block[0:3, 0] = acc
        block[0:3, 1:4] = _skew(a) + _skew(w) @ _skew(w)
        block[3:6, 1:4] = -_skew(acc)
        block[3:6, 4:10] = _inertia_map(a) + _skew(w) @ _inertia_map(w)
        out[:, PARAMS_PER_BODY * k : PARAMS_PER_BODY * (k + 1)] = (jp.T @ rot) @ block[0:3] + (jr.T @ rot) @ block[3:6]
    return out


def known_forces(model: mujoco.MjModel, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """The generalized forces the model's armature and joint damping add to ``Y φ``."""
    return model.dof_armature * qacc + model.dof_damping * qvel


def point_mass_parameters(mass_kg: float, position: np.ndarray) -> np.ndarray:
    """``φ`` of a point mass at ``position`` in a body's frame (a bolted-on load)."""
    p = np.asarray(position, dtype=float)
    i_o = mass_kg * (p @ p * np.eye(3) - np.outer(p, p))
    return np.array([mass_kg, *(mass_kg * p), i_o[0, 0], i_o[0, 1], i_o[0, 2], i_o[1, 1], i_o[1, 2], i_o[2, 2]])
