"""Constrained gravity compensation: the minimum-norm joint torques that hold a state
against the bias forces with the contact constraints carrying the unactuated rows
(thesis §3.2 eq. 3.1 with q̈ = 0).

:class:`ConstrainedGravityCompensation` prepares what does not change between ticks
(the actuated rows, the map from joint torques to actuator inputs, the regularisation
matrix) once, for a controller that calls it every tick; :func:`gravity_compensation`
prepares it on its first call for a model's actuation and applies it.  Both give the same values bit for bit: the same
NumPy products on arrays of the same memory layout, the same LAPACK solve (NumPy's
``solve`` kernel called directly where the inputs are finite), and where the actuation is a unit selection the actuator inputs are the joint
torques reordered, which is what LAPACK's solve with that permutation matrix returns
(its LU factors are the identity).
"""

from __future__ import annotations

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

    def __call__(self, state: DynamicsState, bias: FloatArray | None = None) -> FloatArray:
        """The actuator inputs that hold ``state`` [N·m] (nu,).

        ``bias`` replaces ``state.bias`` (e.g. minus an external force's generalized
        force: the torques that hold it).

        Raises:
            InvalidValue: ``state`` of a model with another actuation.
        """
        if state.actuation is not self.actuation and not np.array_equal(state.actuation, self.actuation):
            raise InvalidValue("the state's actuation is not the one this gravity compensation was prepared for")
        act, unact, w = self._act, self.unactuated, self.weight
        Jc = state.jc
        nc = Jc.shape[0]
        if self._ridge.shape[0] != nc:
            self._ridge = 1e-9 * np.eye(nc)
        Ja, Ju = Jc[:, act], Jc[:, unact]
        c = state.bias if bias is None else bias
        ga, gu = c[act], c[unact]
        lhs = Ja @ Ja.T
        lhs += w * (Ju @ Ju.T)
        lhs += self._ridge
        rhs = Ja @ ga
        rhs += w * (Ju @ gu)
        lam = _solve(lhs, rhs)
        tau_joint: FloatArray = ga - Ja.T @ lam
        # map joint-space torques to actuator inputs (S restricted to the actuated rows)
        if self._identity:
            return tau_joint
        if self._order is not None:
            return tau_joint[self._order]
        return np.linalg.solve(self._S_a, tau_joint)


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
