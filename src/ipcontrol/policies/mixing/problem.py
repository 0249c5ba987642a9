"""The stacked policy-mixing problem over x = [q̈, λ, τ] (thesis §4.3).

Each sub-policy contributes :class:`ActionRows` -- a desired action ``U_des``,
its Jacobian ``J_act = ∂U/∂x`` and a weight w -- with the action error
``U_err = J_act x - U_des`` (§4.3.2).  The dynamics (eq. 3.1, MuJoCo's signs)
and the contact constraints are the rows

    [ M   -Jcᵀ  -S ] x = f_passive - c           (nv rows)
    [ Jc    0    0 ] x = -J̇c v                   (nc rows)

and, in the QP mode, the inequalities ``G x <= h`` keep each foot's CoP inside its
sole, its normal force above a minimum, its tangential force inside a friction
pyramid and the torques inside their limits.  :func:`build_problem` assembles the
problem from a tick's quantities; :mod:`~ipcontrol.policies.mixing.solve` solves it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]


class Layout(NamedTuple):
    """Sizes of the blocks of x = [q̈ (nv), λ (nc), τ (nu)]."""

    nv: int
    nc: int
    nu: int

    @property
    def n(self) -> int:
        return self.nv + self.nc + self.nu

    @property
    def qacc(self) -> slice:
        return slice(0, self.nv)

    @property
    def lam(self) -> slice:
        return slice(self.nv, self.nv + self.nc)

    @property
    def tau(self) -> slice:
        return slice(self.nv + self.nc, self.n)


class ActionRows(NamedTuple):
    """One sub-policy's rows: ``U_err = jacobian @ x - desired``, weighted by ``weight``.

    Attributes:
        name: the sub-policy's name.
        jacobian: J_act (k x n).
        desired: U_des (k,).
        weight: w >= 0 (rows are multiplied by w, so the cost is Σ w² |U_err|²).
        units: the unit of the action error (for reports).
    """

    name: str
    jacobian: FloatArray
    desired: FloatArray
    weight: float
    units: str = ""

    def error(self, x: FloatArray) -> FloatArray:
        """``U_err`` at x."""
        return self.jacobian @ x - self.desired  # type: ignore[no-any-return]


@dataclass(frozen=True)
class MixingProblem:
    """An inspectable mixing problem.

    Attributes:
        layout: the block sizes of x.
        equality: the dynamics and constraint rows (A, b): ``A x = b``.
        equality_names: a name per block of equality rows with its row count.
        policies: the weighted sub-policy rows.
        inequality: ``G x <= h`` (QP mode only; empty arrays if none).
        regularization: weight of the small ``|x|`` rows that make the solution unique.
    """

    layout: Layout
    equality: tuple[FloatArray, FloatArray]
    equality_names: tuple[tuple[str, int], ...]
    policies: tuple[ActionRows, ...]
    inequality: tuple[FloatArray, FloatArray]
    regularization: float = 1e-3

    def action_errors(self, x: FloatArray) -> dict[str, FloatArray]:
        """Each sub-policy's ``U_err`` at x."""
        return {p.name: p.error(x) for p in self.policies}

    def dynamics_residual(self, x: FloatArray) -> FloatArray:
        A, b = self.equality
        return A @ x - b  # type: ignore[no-any-return]


def dynamics_rows(
    layout: Layout,
    mass_matrix: FloatArray,
    bias: FloatArray,
    passive: FloatArray,
    actuation: FloatArray,
    jc: FloatArray,
    jdot_v: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The equality rows ``[M, -Jcᵀ, -S] x = f_p - c`` and ``[Jc, 0, 0] x = -J̇c v``."""
    nv, nc, nu = layout
    if mass_matrix.shape != (nv, nv) or jc.shape != (nc, nv) or actuation.shape != (nv, nu):
        raise InvalidValue(
            f"shapes do not match the layout {layout}: M {mass_matrix.shape}, Jc {jc.shape}, S {actuation.shape}"
        )
    A = np.zeros((nv + nc, layout.n))
    A[:nv, layout.qacc] = mass_matrix
    A[:nv, layout.lam] = -jc.T
    A[:nv, layout.tau] = -actuation
    A[nv:, layout.qacc] = jc
    b = np.concatenate([passive - bias, -jdot_v])
    return A, b


def foot_inequalities(
    layout: Layout,
    foot_cols: dict[str, slice],
    sole_mat: dict[str, FloatArray],
    half_size: tuple[float, float],
    *,
    min_normal_force: float = 10.0,
    cop_margin: float = 0.01,
    friction: float = 0.8,
    torque_limits: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``G x <= h`` for the CoP-inside-support constraints (per foot, sole frame):
    ``f_z >= f_min``, ``|m_x| <= (hy - margin) f_z``, ``|m_y| <= (hx - margin) f_z``,
    ``|f_x|, |f_y| <= μ f_z``, and ``|τ| <= τ_max``.

    ``foot_cols`` gives each foot's 6 columns of λ (force then moment, world frame,
    moment about the sole site); ``sole_mat`` the sole frames (columns x, y, z)."""
    hx, hy = half_size
    ax, ay = max(hx - cop_margin, 0.0), max(hy - cop_margin, 0.0)
    rows, rhs = [], []
    for side, cols in foot_cols.items():
        R = sole_mat[side]
        fx, fy, fz = R.T  # rows: sole-frame force components from world force
        mx, my = R.T[0], R.T[1]
        lam0 = layout.nv + cols.start

        def row(force: FloatArray, moment: FloatArray, lam0: int = lam0) -> FloatArray:
            r = np.zeros(layout.n)
            r[lam0 : lam0 + 3] = force
            r[lam0 + 3 : lam0 + 6] = moment
            return r

        z3 = np.zeros(3)
        rows.append(row(-fz, z3))
        rhs.append(-min_normal_force)
        for s in (1.0, -1.0):
            rows.append(row(-ay * fz, s * mx))  # s m_x - ay f_z <= 0
            rhs.append(0.0)
            rows.append(row(-ax * fz, s * my))
            rhs.append(0.0)
            rows.append(row(s * fx - friction * fz, z3))
            rhs.append(0.0)
            rows.append(row(s * fy - friction * fz, z3))
            rhs.append(0.0)
    G = np.array(rows)
    h = np.array(rhs)
    if torque_limits is not None:
        T = np.zeros((2 * layout.nu, layout.n))
        T[: layout.nu, layout.tau] = np.eye(layout.nu)
        T[layout.nu :, layout.tau] = -np.eye(layout.nu)
        G = np.vstack([G, T])
        h = np.concatenate([h, torque_limits, torque_limits])
    return G, h
