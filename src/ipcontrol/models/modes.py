"""Modes of the constrained forward dynamics (thesis §3.7.1, §4.7).

Ignoring the right-hand-side forces, the constrained equations of motion

    [ M   Jcᵀ ] [ q̈ ]   [ Sτ ]
    [ Jc  0   ] [ λ ] = [ 0  ]

give, on the actuated joints, q̈_j = F τ with F = s D⁻¹ sᵀ, where D is the KKT matrix
and s selects the actuated joints' rows (§4.7).  F is symmetric positive
semi-definite; its singular value decomposition F = U Σ Vᵀ (here U = V) gives
independent modes: a torque along column k of V produces a joint acceleration
along column k of U scaled by σ_k, so 1/σ_k is the mode's *effective inertia*.

With both feet fixed, Jc removes directions of joint motion (the null space of Jc
restricted to the joints is what remains); those directions have σ = 0
("infinite inertia") and are reported as constrained modes.  §4.7 treats them as
moderately stiff unconstrained modes when designing gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics.state import DynamicsState

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ModalDecomposition:
    """SVD of the constrained joint-space forward dynamics at one state.

    Attributes:
        forward: F (nu x nu): joint accelerations per unit joint torque [1/(kg·m²)].
        U: joint-acceleration directions of the modes (columns), by decreasing σ.
        sigma: singular values σ_k [1/(kg·m²)]: acceleration per unit torque.
        V: joint-torque directions of the modes (columns).
        rank: number of modes with σ above the relative tolerance (free modes);
            the remaining ``nu - rank`` are constrained by Jc.
    """

    forward: FloatArray
    U: FloatArray
    sigma: FloatArray
    V: FloatArray
    rank: int

    @property
    def effective_inertia(self) -> FloatArray:
        """1/σ_k for the free modes, ``inf`` for the constrained ones [kg·m²]."""
        out = np.full(self.sigma.shape, np.inf)
        out[: self.rank] = 1.0 / self.sigma[: self.rank]
        return out

    @property
    def n_constrained(self) -> int:
        """Number of modes the constraints remove."""
        return int(self.sigma.shape[0] - self.rank)


def constrained_forward_dynamics(state: DynamicsState, rcond: float = 1e-9) -> FloatArray:
    """F = s D⁻¹ sᵀ: actuated-joint accelerations per unit actuator torque
    (right-hand-side forces ignored), from the KKT system at ``state`` (§4.7).

    Computed by a Schur complement with the mass matrix's Cholesky factor; a
    rank-deficient Jc (redundant constraint rows) is handled by a pseudo-inverse
    with relative cut-off ``rcond``."""
    M = np.asarray(state.mass_matrix)
    Jc = np.asarray(state.jc)
    S = np.asarray(state.actuation)  # (nv, nu)
    L = np.linalg.cholesky(M)
    Minv_S = np.linalg.solve(L.T, np.linalg.solve(L, S))
    Minv_JcT = np.linalg.solve(L.T, np.linalg.solve(L, Jc.T))
    schur = Jc @ Minv_JcT
    # q̈ = M⁻¹Sτ − M⁻¹Jcᵀ (Jc M⁻¹ Jcᵀ)⁺ Jc M⁻¹ S τ
    correction = Minv_JcT @ np.linalg.pinv(schur, rcond=rcond, hermitian=True) @ (Jc @ Minv_S)
    qacc_per_tau = Minv_S - correction  # (nv, nu)
    act = np.flatnonzero(np.any(S != 0.0, axis=1))
    F = qacc_per_tau[act]
    return 0.5 * (F + F.T)


def modal_decomposition(state: DynamicsState, rtol: float = 1e-8) -> ModalDecomposition:
    """Modes of :func:`constrained_forward_dynamics`, sorted by decreasing σ
    (increasing effective inertia); σ below ``rtol · σ_max`` count as constrained."""
    F = constrained_forward_dynamics(state)
    U, sigma, Vt = np.linalg.svd(F, hermitian=True)
    rank = int(np.sum(sigma > rtol * sigma[0]))
    return ModalDecomposition(forward=F, U=U, sigma=sigma, V=Vt.T, rank=rank)
