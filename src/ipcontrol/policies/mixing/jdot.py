"""``J̇c·v`` by the thesis's finite difference (§4.4.4): Euler-integrate the pose
forward by a tiny time step, recompute the contact Jacobian there, and difference.
:attr:`ipcontrol.dynamics.DynamicsState.jdot_v` is the analytic one; the tests
show the two agree."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsModel

FloatArray = NDArray[np.float64]


def jdot_v_finite_difference(
    dynamics: DynamicsModel, qpos: FloatArray, qvel: FloatArray, dt: float = 1e-8
) -> FloatArray:
    """``(Jc(q ⊕ v dt) - Jc(q)) v / dt`` (nc,) [m/s², rad/s²] (§4.4.4; the thesis used
    dt = 1e-8 s).  Uses a private MjData."""
    m = dynamics.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    mujoco.mj_fwdPosition(m, d)
    j0 = dynamics.constraints.evaluate(m, d).jacobian.copy()
    q1 = np.array(qpos, dtype=float)
    mujoco.mj_integratePos(m, q1, np.asarray(qvel, dtype=float), dt)
    d.qpos[:] = q1
    mujoco.mj_fwdPosition(m, d)
    j1 = dynamics.constraints.evaluate(m, d).jacobian
    return (j1 - j0) @ np.asarray(qvel, dtype=float) / dt  # type: ignore[no-any-return]
