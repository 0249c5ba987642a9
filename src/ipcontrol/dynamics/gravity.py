"""Constrained gravity compensation: the minimum-norm joint torques that hold a state
against the bias forces with the contact constraints carrying the unactuated rows
(thesis §3.2 eq. 3.1 with q̈ = 0)."""

from __future__ import annotations

import numpy as np

from ipcontrol.dynamics.state import DynamicsState


def gravity_compensation(
    state: DynamicsState,
    unactuated_dofs: np.ndarray,
    unactuated_weight: float = 1e6,
    bias: np.ndarray | None = None,
) -> np.ndarray:
    """Minimum-norm joint torques that hold the current state against the bias
    forces, with the contact constraints carrying the unactuated rows [N·m].

    With MuJoCo's sign convention (M q̈ + bias = Sᵀτ + Jcᵀλ) and q̈ = 0, the
    actuated rows give τ = bias_a − Jc_aᵀλ and the unactuated rows must satisfy
    Jc_uᵀλ = bias_u.  We minimise |τ|² + w |bias_u − Jc_uᵀλ|² over λ (a small
    normal-equation solve in the constraint space), so the unactuated rows hold in
    the least-squares sense even where the constraint set cannot carry them all.
    ``bias`` replaces ``state.bias`` (e.g. minus an external force's generalized
    force: the torques that hold it).  Assumes one actuator per actuated joint (S is
    a selection)."""
    S = state.actuation
    act = np.flatnonzero(np.any(S != 0.0, axis=1))
    Jc = state.jc
    Ja, Ju = Jc[:, act], Jc[:, unactuated_dofs]
    c = state.bias if bias is None else bias
    ga, gu = c[act], c[unactuated_dofs]
    w = unactuated_weight
    lhs = Ja @ Ja.T + w * (Ju @ Ju.T) + 1e-9 * np.eye(Jc.shape[0])
    lam = np.linalg.solve(lhs, Ja @ ga + w * (Ju @ gu))
    tau_joint = ga - Ja.T @ lam
    # map joint-space torques to actuator inputs (S restricted to the actuated rows)
    return np.linalg.solve(S[act], tau_joint)
