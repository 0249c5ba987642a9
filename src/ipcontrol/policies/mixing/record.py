"""The mixing controller's recorded internals (the trace's ``ctrl.*`` columns)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ipcontrol.dynamics import DynamicsState
    from ipcontrol.policies.mixing.controller import MixingController
    from ipcontrol.policies.mixing.solve import MixingSolution

FloatArray = NDArray[np.float64]

INTERNAL_KEYS: tuple[str, ...] = (
    "phase",
    "fallbacks",
    "board_stop",
    "alpha",
    "com_des.x",
    "com_des.y",
    "com_est.x",
    "com_est.y",
    "cop_des.x",
    "cop_des.y",
    "kf.error.x",
    "kf.error.y",
    "rhs_offset.norm",
    "lam_int.norm",
    "dyn_residual",
    "err.balance.x",
    "err.balance.y",
    "err.posture.left_ankle_pitch",
    "err.posture.left_ankle_roll",
    "err.posture_torque.left_ankle_pitch",
    "err.posture_torque.left_ankle_roll",
    "err.contact.left",
    "pivot_rule",
    "plank_ext",
    "hand",
    "held",
)
"""The keys of ``MixingController.internals()`` (the same every tick)."""


def _norm(x: FloatArray) -> float:
    """``float(np.linalg.norm(x))``: its computation (``sqrt(x·x)`` of ``x`` raveled in
    memory order; IEEE square roots are correctly rounded, so the same value bit for
    bit) without its dispatch."""
    v = x.ravel(order="K")
    return math.sqrt(float(v.dot(v)))


def record_tick(
    ctrl: MixingController, dyn: DynamicsState, sol: MixingSolution | None, com_xy: FloatArray, board: float
) -> None:
    """Write this tick's internals into ``ctrl``'s record (:data:`INTERNAL_KEYS`)."""
    r = ctrl._internals
    r["phase"] = 1.0
    r["fallbacks"] = float(ctrl._fallbacks)
    r["board_stop"] = ctrl._stop
    r["pivot_rule"] = float(ctrl.balance.last_pivot_rule)
    r["plank_ext"] = ctrl._plank_ext
    r["hand"] = ctrl._hand
    r["held"] = float(ctrl._held)
    r["alpha"] = ctrl.posture.last_alpha
    r["com_des.x"], r["com_des.y"] = (float(v) for v in ctrl.balance.last_com_des[:2])
    r["com_est.x"], r["com_est.y"] = (float(v) for v in com_xy[:2])
    r["cop_des.x"], r["cop_des.y"] = (float(v) for v in ctrl.balance.last_cop_des[:2])
    r["kf.error.x"], r["kf.error.y"] = (float(v) for v in ctrl.kalman.error)
    r["rhs_offset.norm"] = _norm(ctrl.rhs.correction)
    r["lam_int.norm"] = _norm(ctrl.integrator.integral) if ctrl.integrator.integral.size else 0.0
    if sol is None:
        return
    r["dyn_residual"] = sol.dynamics_residual
    eb = sol.action_errors["balance"]
    if ctrl.balance.mode == "cop":
        r["err.balance.x"], r["err.balance.y"] = float(eb[0]), float(eb[1])
    else:
        r["err.balance.x"], r["err.balance.y"] = float(eb[3]), float(eb[4])
    ep = sol.action_errors["posture"]
    jl = list(ctrl.posture.joints)
    for name, j in ctrl._report_joints.items():
        if j in jl:
            e = float(ep[jl.index(j)])
            r[f"err.posture.{name}"] = e
            dof = ctrl.act_dofs[j]
            r[f"err.posture_torque.{name}"] = (
                e * float(dyn.mass_matrix[dof, dof]) if ctrl.posture.mode == "acceleration" else e
            )
    ec = sol.action_errors["contact"]
    r["err.contact.left"] = float(ec[0])
