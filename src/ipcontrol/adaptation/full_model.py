"""Full-model adaptations (thesis §5.4.1).

Sign convention (MuJoCo's, as in :mod:`ipcontrol.dynamics`)::

    M q̈ + c - f_passive = S τ + Jcᵀ λ

so the "right-hand side" the thesis corrects is ``c - f_passive``; each adaptation
here returns a generalized-force correction ``Δc`` (nv,) [N, N·m] that the
controller adds to ``c`` before solving (and, for the inertia modification, a
modified ``M``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsState
from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]


def _finite_nonneg(name: str, value: float) -> float:
    if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise InvalidValue(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


class RHSOffset:
    """The right-hand-side offset measured with the robot at rest (§5.4.1).

    At rest (q̈ = q̇ = 0) the observed joint torques τ and contact forces λ give the
    observed right-hand side ``S τ + Jcᵀ λ``; the model's is ``c - f_passive``.  Their
    difference, averaged over the samples given to :meth:`add_sample`, is
    subtracted from ``c`` for the rest of the trial (``correction = -RHS_err``), so
    at the initial pose zero desired acceleration commands the torques that
    actually held the robot there.

    Args:
        nv: number of generalized velocities.
        dofs: the dofs the offset applies to (default: all); on the seesaw the
            plank's row is left out (its end stop carries a load the feet's sensors
            do not see).
    """

    def __init__(self, nv: int, dofs: np.ndarray | None = None) -> None:
        self.nv = nv
        self.mask = np.zeros(nv, dtype=bool)
        self.mask[np.arange(nv) if dofs is None else np.asarray(dofs, dtype=int)] = True
        self._sum = np.zeros(nv)
        self._n = 0

    def add_sample(self, state: DynamicsState, tau_obs: FloatArray, lam_obs: FloatArray) -> None:
        """Accumulate one at-rest sample: measured torques (nu,) [N·m] and constraint
        forces λ (nc,) [N, N·m] (forces on the robot, world frame)."""
        observed = state.actuation @ tau_obs + state.jc.T @ lam_obs
        err = state.bias - state.passive - observed
        self._sum += np.where(self.mask, err, 0.0)
        self._n += 1

    @property
    def samples(self) -> int:
        return self._n

    @property
    def rhs_error(self) -> FloatArray:
        """``RHS_err`` = model minus observed right-hand side (nv,) [N, N·m]."""
        return self._sum / self._n if self._n else np.zeros(self.nv)

    @property
    def correction(self) -> FloatArray:
        """``Δc = -RHS_err`` (nv,)."""
        return -self.rhs_error


class InertiaModification:
    """Constant offset on the inertia matrix's diagonal and scaling of its
    off-diagonal terms (§5.4.1): ``M' = s M + (1 - s) diag(M) + c I_dofs``.

    Args:
        diagonal_offset: c [kg·m²/rad]; the thesis found 3 best on the seesaw.
        offdiag_scale: s, in [0, 1] (1 = unchanged; 0 = a decoupled diagonal model).
        dofs: the dofs whose diagonal entries get the offset (the actuated joints).
    """

    def __init__(self, diagonal_offset: float, offdiag_scale: float, dofs: np.ndarray) -> None:
        self.diagonal_offset = _finite_nonneg("inertia diagonal_offset", diagonal_offset)
        self.offdiag_scale = _finite_nonneg("inertia offdiag_scale", offdiag_scale)
        if self.offdiag_scale > 1:
            raise InvalidValue(f"inertia offdiag_scale must be in [0, 1], got {offdiag_scale!r}")
        self.dofs = np.asarray(dofs, dtype=int)

    def apply(self, mass_matrix: FloatArray) -> FloatArray:
        """The modified inertia matrix (a new array)."""
        M = np.array(mass_matrix, dtype=float)
        if self.offdiag_scale != 1.0:
            d = np.diag(M).copy()
            M *= self.offdiag_scale
            M[np.diag_indices_from(M)] = d
        M[self.dofs, self.dofs] += self.diagonal_offset
        return M


class ContactForceIntegrator:
    """Integrator of the contact-force model error (§5.4.1):
    ``τ̂_err = C_λ Jcᵀ Σ (λ_obs - λ_exp)``, added to the right-hand side.

    With MuJoCo's signs an unmodelled generalized force d makes the observed
    constraint forces exceed the expected ones by ``Jcᵀ(λ_obs - λ_exp) ≈ -d``, so
    the correction to ``c`` is ``+C_λ Jcᵀ Σλ_err`` (it converges when the expected
    forces match the observed ones).

    Args:
        gain: C_λ per control tick (the thesis: 0.01 to 0.001 at 1 kHz).
        limit: bound on each component of Σλ_err·C_λ [N, N·m] (anti-windup).
        dofs: the dofs the correction is applied to (default: all).
    """

    def __init__(self, gain: float, limit: float = 200.0, dofs: np.ndarray | None = None) -> None:
        self.gain = _finite_nonneg("contact integrator gain", gain)
        self.limit = _finite_nonneg("contact integrator limit", limit)
        self.dofs = None if dofs is None else np.asarray(dofs, dtype=int)
        self.integral: FloatArray = np.zeros(0)

    def update(self, lam_obs: FloatArray, lam_exp: FloatArray) -> None:
        """Add one tick's error ``λ_obs - λ_exp`` (nc,)."""
        err = np.asarray(lam_obs, dtype=float) - np.asarray(lam_exp, dtype=float)
        if self.integral.shape != err.shape:
            self.integral = np.zeros_like(err)
        self.integral = np.clip(self.integral + self.gain * err, -self.limit, self.limit)

    def correction(self, state: DynamicsState) -> FloatArray:
        """``Δc = Jcᵀ (C_λ Σλ_err)`` (nv,) [N, N·m] at this state."""
        if self.integral.shape != (state.nc,):
            return np.zeros(state.nv)
        out: FloatArray = state.jc.T @ self.integral
        if self.dofs is not None:
            masked = np.zeros_like(out)
            masked[self.dofs] = out[self.dofs]
            out = masked
        return out
