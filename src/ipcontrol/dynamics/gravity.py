"""Constrained gravity compensation: the minimum-norm joint torques that hold a state
against the bias forces with the contact constraints carrying the unactuated rows
(thesis §3.2 eq. 3.1 with q̈ = 0).

:class:`ConstrainedGravityCompensation` prepares what does not change between ticks
(the actuated rows, the map from joint torques to actuator inputs, the regularisation
matrix) once, for a controller that calls it every tick; :func:`gravity_compensation`
prepares it on its first call for a model's actuation and applies it.

With numba a tick is one compiled call (:func:`_gravity_loops`: the normal equations
written out and solved by Cholesky); without it, or where that Cholesky fails, the
NumPy path: the products and LAPACK's LU solve of commit fbbb828's code, the same
values bit for bit (NumPy's ``solve`` kernel called directly where the inputs are
finite; where the actuation is a unit selection, the actuator inputs are the joint
torques reordered, which is what LAPACK's solve with that permutation matrix returns).
The two paths differ by round-off only: the normal equations (the unactuated weight
1e6) have a condition number of 5e7-2e8 on the stand and bongo states, so each path's
torques are within ≈ 5e-7 N·m of the exact solution (``tests/test_gravity_compensation.py``
checks both against exact rational arithmetic and the compiled one against the
recorded NumPy torques within :data:`COMPILED_BOUND_NM`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol import _compiled
from ipcontrol.dynamics.state import DynamicsState
from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]

_solve1: Any
try:  # NumPy's gufunc behind ``np.linalg.solve`` for one right-hand side
    from numpy.linalg import _umath_linalg

    _solve1 = _umath_linalg.solve1
except (ImportError, AttributeError):  # pragma: no cover - another NumPy layout
    _solve1 = None


def _solve(lhs: FloatArray, rhs: FloatArray) -> FloatArray:
    """``np.linalg.solve(lhs, rhs)`` (the same LAPACK call, the same values) without
    the rest of its Python wrapper when the inputs are finite; otherwise, or when the
    kernel flags a singular matrix, the wrapper itself (its error: ``LinAlgError``)."""
    if _solve1 is not None and _compiled.all_finite(lhs.ravel()) and _compiled.all_finite(rhs):
        try:
            with np.errstate(invalid="raise", over="ignore", divide="ignore", under="ignore"):
                x: FloatArray = _solve1(lhs, rhs, signature="dd->d")
            return x
        except FloatingPointError:
            pass
    out: FloatArray = np.linalg.solve(lhs, rhs).astype(np.float64, copy=False)
    return out


RIDGE = 1e-9
"""The regularisation added to the normal equations' diagonal."""
COMPILED_BOUND_NM = 2e-6
"""The bound on the compiled path's difference from the NumPy path [N·m] (measured on
the recorded states: ≤ 7e-7 N·m; both are round-off of the same normal equations)."""


def _gravity_loops(Jc: Any, c: Any, act: Any, unact: Any, w: float, ridge: float, tau: Any) -> bool:
    """The joint torques ``τ = c_a − Jc_aᵀλ`` into ``tau``, ``λ`` from the normal
    equations ``(Jc_a Jc_aᵀ + w Jc_u Jc_uᵀ + ridge I) λ = Jc_a c_a + w Jc_u c_u``
    (lower triangle only, solved by Cholesky): written out for numba, one call instead
    of ≈ 15 NumPy and LAPACK calls.  False (``tau`` unset) where the matrix is not
    positive definite to rounding or holds a NaN."""
    nc = Jc.shape[0]
    L = np.empty((nc, nc))
    lam = np.empty(nc)
    for i in range(nc):
        for j in range(i + 1):
            sa = 0.0
            for k in act:
                sa += Jc[i, k] * Jc[j, k]
            su = 0.0
            for k in unact:
                su += Jc[i, k] * Jc[j, k]
            L[i, j] = sa + w * su
        L[i, i] += ridge
        ra = 0.0
        for k in act:
            ra += Jc[i, k] * c[k]
        ru = 0.0
        for k in unact:
            ru += Jc[i, k] * c[k]
        lam[i] = ra + w * ru
    for j in range(nc):  # Cholesky in place: L Lᵀ
        s = L[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, nc):
            t = L[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    for i in range(nc):  # L y = rhs
        t = lam[i]
        for k in range(i):
            t -= L[i, k] * lam[k]
        lam[i] = t / L[i, i]
    for i in range(nc - 1, -1, -1):  # Lᵀ λ = y
        t = lam[i]
        for k in range(i + 1, nc):
            t -= L[k, i] * lam[k]
        lam[i] = t / L[i, i]
    for a in range(act.shape[0]):
        k = act[a]
        t = c[k]
        for i in range(nc):
            t -= Jc[i, k] * lam[i]
        tau[a] = t
    return True


_kernel: Any = _compiled.njit_or_none(_gravity_loops)
"""The compiled :func:`_gravity_loops` (None without numba: the NumPy path)."""


class ConstrainedGravityCompensation:
    """The constrained gravity compensation of one model's actuation, its
    state-independent parts prepared once (module docstring).

    With MuJoCo's sign convention (M q̈ + bias = Sᵀτ + Jcᵀλ) and q̈ = 0, the
    actuated rows give τ = bias_a − Jc_aᵀλ and the unactuated rows must satisfy
    Jc_uᵀλ = bias_u.  We minimise |τ|² + w |bias_u − Jc_uᵀλ|² over λ (a small
    normal-equation solve in the constraint space), so the unactuated rows hold in
    the least-squares sense even where the constraint set cannot carry them all.
    Assumes one actuator per actuated joint (S restricted to the actuated rows is
    square and invertible).

    Args:
        actuation: S (nv x nu), the model's :attr:`DynamicsState.actuation`.
        unactuated_dofs: indices of the unactuated coordinates (floating base, props).
        unactuated_weight: w, the weight of the unactuated rows' residual.

    Raises:
        InvalidValue: an index out of ``range(nv)``, or S not square on its actuated
            rows.
    """

    def __init__(self, actuation: FloatArray, unactuated_dofs: Any, unactuated_weight: float = 1e6) -> None:
        S = np.asarray(actuation, dtype=float)
        unact = np.asarray(unactuated_dofs)
        nv = S.shape[0]
        if unact.ndim != 1 or (unact.size and (unact.dtype.kind not in "iu" or unact.min() < 0 or unact.max() >= nv)):
            raise InvalidValue(f"unactuated_dofs must be indices in range({nv}), got {unactuated_dofs!r}")
        self.actuation = actuation
        self.unactuated = unact
        self.weight = float(unactuated_weight)
        self._act = np.flatnonzero(np.any(S != 0.0, axis=1))
        S_a = S[self._act]
        if S_a.shape[0] != S_a.shape[1]:
            raise InvalidValue(
                f"the actuation must have one actuator per actuated joint: {S_a.shape[0]} actuated rows, "
                f"{S_a.shape[1]} actuators"
            )
        self._S_a = S_a
        # a unit selection (each row and column one entry 1.0): the inputs are the joint
        # torques reordered, u[j] = τ[i] where S_a[i, j] = 1
        rows, cols = np.nonzero(S_a)
        unit = rows.size == S_a.shape[0] and np.array_equal(np.sort(cols), np.arange(S_a.shape[1]))
        unit = unit and bool(np.all(S_a[rows, cols] == 1.0)) and np.array_equal(rows, np.arange(S_a.shape[0]))
        self._order: NDArray[np.intp] | None = None
        self._identity = False
        if unit:
            order = np.empty(S_a.shape[0], dtype=np.intp)
            order[cols] = rows
            self._identity = bool(np.array_equal(order, np.arange(order.size)))
            self._order = order
        self._ridge: FloatArray = np.zeros((0, 0))
        self._unact = np.ascontiguousarray(unact, dtype=np.intp)

    def __call__(self, state: DynamicsState, bias: FloatArray | None = None) -> FloatArray:
        """The actuator inputs that hold ``state`` [N·m] (nu,).

        ``bias`` replaces ``state.bias`` (e.g. minus an external force's generalized
        force: the torques that hold it).

        Raises:
            InvalidValue: ``state`` of a model with another actuation.
        """
        if state.actuation is not self.actuation and not np.array_equal(state.actuation, self.actuation):
            raise InvalidValue("the state's actuation is not the one this gravity compensation was prepared for")
        Jc = state.jc
        c = state.bias if bias is None else np.asarray(bias, dtype=float)
        tau_joint = None
        if _kernel is not None and Jc.dtype == np.float64:
            tau_joint = np.empty(self._act.shape[0])
            if not _kernel(Jc, c, self._act, self._unact, self.weight, RIDGE, tau_joint):
                tau_joint = None
        if tau_joint is None:
            tau_joint = self._numpy_joint_torques(Jc, c)
        # map joint-space torques to actuator inputs (S restricted to the actuated rows)
        if self._identity:
            return tau_joint
        if self._order is not None:
            return tau_joint[self._order]
        return np.linalg.solve(self._S_a, tau_joint)

    def _numpy_joint_torques(self, Jc: FloatArray, c: FloatArray) -> FloatArray:
        """The joint torques with NumPy's products and LAPACK's LU solve (the path
        without numba, and where the kernel's Cholesky fails)."""
        act, unact, w = self._act, self.unactuated, self.weight
        nc = Jc.shape[0]
        if self._ridge.shape[0] != nc:
            self._ridge = RIDGE * np.eye(nc)
        Ja, Ju = Jc[:, act], Jc[:, unact]
        ga, gu = c[act], c[unact]
        lhs = Ja @ Ja.T
        lhs += w * (Ju @ Ju.T)
        lhs += self._ridge
        rhs = Ja @ ga
        rhs += w * (Ju @ gu)
        lam = _solve(lhs, rhs)
        tau_joint: FloatArray = ga - Ja.T @ lam
        return tau_joint


_PREPARED: dict[tuple[int, bytes, float], ConstrainedGravityCompensation] = {}
"""The one-call form's prepared objects, by the actuation's identity (read-only arrays
only: a model's actuation never changes; the entry holds the array, so the identity is
not reused), the unactuated indices and the weight."""
_PREPARED_MAX = 16


def gravity_compensation(
    state: DynamicsState,
    unactuated_dofs: np.ndarray,
    unactuated_weight: float = 1e6,
    bias: np.ndarray | None = None,
) -> np.ndarray:
    """Minimum-norm joint torques that hold the current state against the bias
    forces, with the contact constraints carrying the unactuated rows [N·m]:
    :class:`ConstrainedGravityCompensation` for ``state``'s actuation, prepared on the
    first call for a read-only actuation (a model's) and kept.  ``bias`` replaces
    ``state.bias`` (e.g. minus an external force's generalized force: the torques that
    hold it)."""
    S = state.actuation
    if S.flags.writeable:
        return ConstrainedGravityCompensation(S, unactuated_dofs, unactuated_weight)(state, bias)
    unact = np.asarray(unactuated_dofs)
    key = (id(S), unact.dtype.str.encode() + unact.tobytes(), float(unactuated_weight))
    prep = _PREPARED.get(key)
    if prep is None or prep.actuation is not S:
        if len(_PREPARED) >= _PREPARED_MAX:
            _PREPARED.clear()
        prep = _PREPARED[key] = ConstrainedGravityCompensation(S, unact.copy(), unactuated_weight)
    return prep(state, bias)
