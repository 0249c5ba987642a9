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
from ipcontrol.policies.mixing import _kernels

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
        acts_on_torque: whether ``jacobian`` has non-zero τ columns, when the
            sub-policy knows (None: the solvers look).
    """

    name: str
    jacobian: FloatArray
    desired: FloatArray
    weight: float
    units: str = ""
    acts_on_torque: bool | None = None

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
        torque_rows: the equality rows ``... - τ_j = b_j``, one per torque in torque
            order, when the builder knows S is a selection of dofs (the controller
            checks it once); None: the solvers detect the structure themselves.
    """

    layout: Layout
    equality: tuple[FloatArray, FloatArray]
    equality_names: tuple[tuple[str, int], ...]
    policies: tuple[ActionRows, ...]
    inequality: tuple[FloatArray, FloatArray]
    regularization: float = 1e-3
    torque_rows: NDArray[np.intp] | None = None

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
    r = nv + nc
    A = np.zeros((r, r + nu))
    A[:nv, :nv] = mass_matrix
    np.negative(jc.T, out=A[:nv, nv:r])
    np.negative(actuation, out=A[:nv, r:])
    A[nv:, :nv] = jc
    b = np.empty(r)
    np.subtract(passive, bias, out=b[:nv])
    np.negative(jdot_v, out=b[nv:])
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
    force_coef, moment_coef = _foot_coefficients(half_size, cop_margin, friction)
    nf = 9 * len(foot_cols)
    nt = 2 * layout.nu if torque_limits is not None else 0
    G = np.zeros((nf + nt, layout.n))
    h = np.zeros(nf + nt)
    for k, (side, cols) in enumerate(foot_cols.items()):
        Rt = np.asarray(sole_mat[side]).T
        lam0 = layout.nv + cols.start
        G[9 * k : 9 * k + 9, lam0 : lam0 + 3] = force_coef @ Rt
        G[9 * k : 9 * k + 9, lam0 + 3 : lam0 + 6] = moment_coef @ Rt
        h[9 * k] = -min_normal_force
    if torque_limits is not None:
        i = np.arange(layout.nu)
        G[nf + i, layout.tau.start + i] = 1.0
        G[nf + layout.nu + i, layout.tau.start + i] = -1.0
        h[nf:] = np.concatenate([torque_limits, torque_limits])
    return G, h


def _foot_coefficients(
    half_size: tuple[float, float], cop_margin: float, friction: float
) -> tuple[FloatArray, FloatArray]:
    """Per foot, the 9 rows' coefficients on the sole-frame force and moment:
    ``f_z >= f_min``, then for s = +1, -1: ``s m_x <= ay f_z``, ``s m_y <= ax f_z``,
    ``s f_x <= μ f_z``, ``s f_y <= μ f_z``; the sole-frame components are R.T @ (world vector)."""
    hx, hy = half_size
    ax, ay = max(hx - cop_margin, 0.0), max(hy - cop_margin, 0.0)
    mu = friction
    force_coef = np.array(
        [
            [0.0, 0.0, -1.0],
            [0.0, 0.0, -ay],
            [0.0, 0.0, -ax],
            [1.0, 0.0, -mu],
            [0.0, 1.0, -mu],
            [0.0, 0.0, -ay],
            [0.0, 0.0, -ax],
            [-1.0, 0.0, -mu],
            [0.0, -1.0, -mu],
        ]
    )
    moment_coef = np.zeros((9, 3))
    moment_coef[[1, 2, 5, 6], [0, 1, 0, 1]] = (1.0, 1.0, -1.0, -1.0)
    return force_coef, moment_coef


class FootInequalities:
    """:func:`foot_inequalities` with what is constant per controller precomputed:
    the torque-limit rows, h and the coefficients are built once, so a tick only
    copies the template and writes each foot's two 9 × 3 blocks (the sole frames
    change).  Equal to :func:`foot_inequalities` bit for bit
    (``tests/test_mixing_qp_fast.py``).  The h returned is shared and read-only."""

    def __init__(
        self,
        layout: Layout,
        foot_cols: dict[str, slice],
        half_size: tuple[float, float],
        *,
        min_normal_force: float = 10.0,
        cop_margin: float = 0.01,
        friction: float = 0.8,
        torque_limits: FloatArray | None = None,
    ) -> None:
        eye = {side: np.eye(3) for side in foot_cols}
        G, h = foot_inequalities(
            layout,
            foot_cols,
            eye,
            half_size,
            min_normal_force=min_normal_force,
            cop_margin=cop_margin,
            friction=friction,
            torque_limits=torque_limits,
        )
        self.sides = tuple(foot_cols)
        # (row, first λ column) of each foot's blocks; the template with them zeroed
        self._blocks = tuple((9 * k, layout.nv + cols.start) for k, cols in enumerate(foot_cols.values()))
        for r, c in self._blocks:
            G[r : r + 9, c : c + 6] = 0.0
        self._G0 = G
        h.flags.writeable = False
        self.h = h
        fc, mc = _foot_coefficients(half_size, cop_margin, friction)
        self._coef = np.stack([fc, mc])  # (2, 9, 3)
        self._r0 = np.array([r for r, _ in self._blocks], dtype=np.intp)
        self._c0 = np.array([c for _, c in self._blocks], dtype=np.intp)

    def __call__(self, sole_mat: dict[str, FloatArray]) -> tuple[FloatArray, FloatArray]:
        """(G, h) for the soles' frames ``sole_mat`` (columns x, y, z, world frame)."""
        if _kernels.AVAILABLE:
            R = tuple([np.ascontiguousarray(sole_mat[side], dtype=float) for side in self.sides])
            return _kernels.foot_rows(self._G0, self._coef, R, self._r0, self._c0), self.h
        G = self._G0.copy()
        coef = self._coef
        for side, (r, c) in zip(self.sides, self._blocks, strict=True):
            blk = np.matmul(coef, np.asarray(sole_mat[side]).T)
            G[r : r + 9, c : c + 3] = blk[0]
            G[r : r + 9, c + 3 : c + 6] = blk[1]
        return G, self.h
