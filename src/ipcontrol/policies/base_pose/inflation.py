"""Pose inflation of the base policy (thesis §4.6) and its action bases.

``inflate(a)`` turns a task action ``a`` (k,) into a full pose: the linear part
``q_ref ⊕ U a`` (``U``: nv x k full-model pose displacements in MuJoCo's tangent
space, ``⊕`` = ``mj_integratePos``) violates the nonlinear foot constraints at second
order, so a kinematic correction is added: poses near span(U) that satisfy the
constraints are precomputed on a grid of actions (each linear pose projected onto the
holonomic constraints by :func:`ipcontrol.dynamics.project_position`, the closest pose
in the inertia metric), their offsets from the linear poses stored, and at run time
the offset at ``a`` is interpolated by locally weighted (linear) regression with a
Gaussian kernel [Atkeson et al. 1997].
The per-tick form :meth:`PoseInflation.joints` gives the same fit on the actuated
joints only, in closed form for one action axis (a compiled kernel when numba is
installed): the cascade's task policy sends a new command every tick.

:func:`board_tilt_basis` builds the action the thesis used on the bongo-board
(Fig. 3.6: "board rotation without significant mass displacement") directly: the
least-inertia displacement (min δqᵀMδq) that satisfies the constraints, tilts the
plank by one radian and moves neither the roller nor the humanoid's lateral CoM;
:func:`com_shift_basis` moves the CoM by one metre with the prop held (on any task:
on the bongo-board the optional second action of the ``rhc`` controller, thesis
§6.2.1, "one or two dimensions"; on ``stand`` a CoM-shift task's action).  Both are
the one rule of :func:`~ipcontrol.models.actions.min_inertia_basis` with their
conditions, on the task's design model (:func:`~ipcontrol.models.actions.design_basis`).

It is *not* the same vector as the ``board_tilt`` action of ``ipcontrol.models``
(:func:`ipcontrol.models.eigen.board_tilt_mode`: the free mode of ``F`` with the
largest board acceleration among those that move CoM and roller by < 5 %), so it is
kept: at the free-board stance the two joint displacements per radian of tilt have
norms 5.34 and 8.43 rad and cosine 0.47; the mode moves the roller by 2.4 % and the
lateral CoM by 0.3 % of the plank end's motion, this basis by 0 (by construction).
The eigenmode exists only with the board free, while this basis is also defined for
the locked board (its joint part, base completed); the cascade, the base policy's
experiments and their committed results all use this one.
"""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsModel, project_position
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.models.actions import complete_displacement as complete_displacement
from ipcontrol.models.actions import design_basis as design_basis
from ipcontrol.policies.base_pose import _kernels
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]


def board_tilt_basis(world: World) -> FloatArray:
    """The board-tilt action (nv x 1) for ``world`` (``bongo`` or ``seesaw``; locked or
    free board, either plant).

    :func:`~ipcontrol.models.actions.min_inertia_basis` on the world's design model
    (:func:`~ipcontrol.models.actions.design_basis`): minimise δqᵀ M δq subject to ``Jc δq = 0``, plank tilt
    δθ = 1 rad, humanoid lateral CoM δx = 0 and the other prop coordinates held (the
    roller's δx = 0 on the bongo-board).

    Raises:
        InvalidValue: ``world`` has no board.
    """
    if not world.has_board:
        raise InvalidValue(f"the board_tilt action needs a board (bongo or seesaw), not {world.task!r}")
    return design_basis(world, {"board_tilt": 1.0, "com.x": 0.0})


def com_shift_basis(world: World, axis: str = "x") -> FloatArray:
    """The CoM-shift action (nv x 1) for ``world`` (any task, locked or free board,
    either plant): one action unit is one metre of humanoid CoM shift along ``axis``
    with the prop held (on the bongo-board the optional second action of the ``rhc``
    controller, thesis §6.2.1: "one or two dimensions").

    :func:`~ipcontrol.models.actions.min_inertia_basis` on the world's design model
    (:func:`~ipcontrol.models.actions.design_basis`): minimise δqᵀ M δq subject to ``Jc δq = 0``, CoM
    δ``axis`` = +1 m and every prop coordinate held (plank tilt and roller δx = 0 on
    the bongo-board, plank tilt on the seesaw, nothing on ``stand``).

    Raises:
        InvalidChoice: ``axis`` is not x, y or z.
    """
    if axis not in ("x", "y", "z"):
        raise InvalidChoice("CoM-shift axis", axis, ("x", "y", "z"))
    return design_basis(world, {f"com.{axis}": 1.0})


class PoseInflation:
    """``inflate(a)``: the linear basis plus the LWR kinematic correction (module docstring).

    Args:
        dynamics: the controller's dynamics model (its world's constraints).
        q_ref: reference pose (nq,).
        basis: U (nv x k), full-model pose displacements per unit action.
        extent: the correction grid covers ``[-extent, extent]`` per action axis.
        points_per_axis: grid points per axis (odd, so the reference is on it).
        bandwidth: Gaussian kernel width in action units (default: half a grid spacing).
        correct: precompute and apply the kinematic correction (else linear only).

    Raises:
        InvalidValue: bad shapes or non-finite values, or a grid pose that cannot be
            projected onto the constraints.
    """

    def __init__(
        self,
        dynamics: DynamicsModel,
        q_ref: FloatArray,
        basis: FloatArray,
        extent: float = 0.1,
        points_per_axis: int = 13,
        bandwidth: float | None = None,
        correct: bool = True,
    ) -> None:
        world = dynamics.world
        U = np.asarray(basis, dtype=float)
        if U.ndim != 2 or U.shape[0] != world.nv or not np.all(np.isfinite(U)):
            raise InvalidValue(f"action basis must be a finite (nv={world.nv} x k) array, got shape {U.shape}")
        if not np.isfinite(extent) or extent <= 0 or points_per_axis < 3:
            raise InvalidValue(f"inflation grid needs extent > 0 and >= 3 points, got {extent!r}, {points_per_axis!r}")
        self.dynamics = dynamics
        self.model = world.model
        self.q_ref = np.array(q_ref, dtype=float)
        self.U = U
        self.k = U.shape[1]
        self.correct = correct
        axis = np.linspace(-extent, extent, points_per_axis)
        self.bandwidth = float(bandwidth) if bandwidth is not None else 0.5 * float(axis[1] - axis[0])
        self.grid = np.array(list(itertools.product(axis, repeat=self.k)), dtype=float)
        self.offsets = np.zeros((len(self.grid), world.nv))
        if correct:
            for i, a in enumerate(self.grid):
                q_lin = self.linear(a)
                try:
                    q_ok = project_position(dynamics, q_lin, tol=1e-10, max_iter=30)
                except Exception as exc:
                    raise InvalidValue(
                        f"inflation grid pose a={a} cannot be made constraint-satisfying: {exc}"
                    ) from exc
                mujoco.mj_differentiatePos(self.model, self.offsets[i], 1.0, q_lin, q_ok)
        self._lwr0 = self._lwr(np.zeros(self.k)) if correct else np.zeros(world.nv)
        self._last_a: FloatArray | None = None
        self._last_q: FloatArray | None = None
        self._last_key = b""
        # the per-tick form (``joints``): one action and hinge/slide joints only, where
        # ``⊕`` on the joints is an addition and the LWR a 2 x 2 closed form
        dofs = np.asarray(world.actuated_dofs, dtype=int)
        self._joint_qpos = np.asarray(world.actuated_qpos, dtype=int)
        jtypes = self.model.jnt_type[self.model.dof_jntid[dofs]]
        simple = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        self._closed_form = self.k == 1 and bool(np.all(np.isin(jtypes, simple)))
        self._gx = np.ascontiguousarray(self.grid[:, 0]) if self.k == 1 else np.zeros(0)
        self._inv2h2 = 0.5 / self.bandwidth**2
        self._off_j = np.ascontiguousarray(self.offsets[:, dofs] if correct else np.zeros((len(self.grid), dofs.size)))
        self._qref_j = np.ascontiguousarray(self.q_ref[self._joint_qpos])
        self._u_j = np.ascontiguousarray(U[dofs, 0]) if self.k == 1 else np.zeros(0)
        self._c0_j = np.ascontiguousarray(self._lwr0[dofs])
        self._last_aj = math.nan
        self._last_qj = self._qref_j.copy()
        self.compiled = _kernels.AVAILABLE

    def linear(self, a: FloatArray) -> FloatArray:
        """``q_ref ⊕ U a`` (nq,)."""
        q = self.q_ref.copy()
        mujoco.mj_integratePos(self.model, q, self.U @ np.asarray(a, dtype=float), 1.0)
        return q

    def correction(self, a: FloatArray) -> FloatArray:
        """The LWR-interpolated tangent offset (nv,) at ``a``, less its value at 0
        (the reference pose satisfies the constraints, so ``inflate(0) = q_ref``)."""
        if not self.correct:
            return np.zeros(self.U.shape[0])
        return self._lwr(np.asarray(a, dtype=float)) - self._lwr0

    def _lwr(self, a: FloatArray) -> FloatArray:
        X = self.grid - a
        w = np.exp(-0.5 * np.sum(X * X, axis=1) / self.bandwidth**2)
        Phi = np.hstack([np.ones((len(X), 1)), X])
        PhW = Phi.T * w
        beta = np.linalg.solve(PhW @ Phi + 1e-12 * np.eye(self.k + 1), PhW @ self.offsets)
        return beta[0]  # type: ignore[no-any-return]

    def inflate(self, a: FloatArray) -> FloatArray:
        """The full pose (nq,) for action ``a`` (cached for repeated ``a``)."""
        a = np.asarray(a, dtype=float).reshape(self.k)
        key = a.tobytes()
        if self._last_q is not None and key == self._last_key:
            return self._last_q
        q = self.q_ref.copy()
        mujoco.mj_integratePos(self.model, q, self.U @ a + self.correction(a), 1.0)
        self._last_a, self._last_q, self._last_key = a.copy(), q, key
        return q

    def joints(self, a: FloatArray) -> FloatArray:
        """``inflate(a)`` on the actuated joints (nu,), the per-tick form.

        With one action axis and hinge/slide joints (the board-tilt basis) the LWR's
        normal equations are 2 x 2 and solved in closed form (a compiled kernel when
        numba is installed, else NumPy): the same fit as :meth:`inflate`, to rounding
        (``tests/test_base_inflation.py``: ≤ 1e-12 rad over the command range), at
        ≈ 1 µs instead of ≈ 30 µs.  Otherwise ``inflate(a)[actuated_qpos]``.
        The result is fresh (or the previous one for the same ``a``): do not write it."""
        if not self._closed_form:
            return self.inflate(a)[self._joint_qpos]
        x = float(a[0])
        if x == self._last_aj:
            return self._last_qj
        if self.compiled:
            q = _kernels.lwr1_joints(x, self._gx, self._inv2h2, self._off_j, self._qref_j, self._u_j, self._c0_j)
        else:
            q = self._joints_numpy(x)
        self._last_aj, self._last_qj = x, q
        return q  # type: ignore[no-any-return]

    def _joints_numpy(self, a: float) -> FloatArray:
        """:meth:`joints` in NumPy (the kernel's arithmetic)."""
        X = self._gx - a
        w = np.exp(-(X * X) * self._inv2h2)
        wx = w * X
        s0 = float(w.sum()) + 1e-12
        s1 = float(wx.sum())
        s2 = float(wx @ X) + 1e-12
        det = s0 * s2 - s1 * s1
        beta0 = (s2 / det) * (w @ self._off_j) - (s1 / det) * (wx @ self._off_j)
        return self._qref_j + self._u_j * a + (beta0 - self._c0_j)  # type: ignore[no-any-return]

    def constraint_residual(self, qpos: FloatArray) -> float:
        """Largest holonomic constraint violation at ``qpos`` [m, rad]."""
        st = self.dynamics.state(qpos, np.zeros(self.U.shape[0]))
        r = st.constraints.residual[st.holonomic]
        return float(np.max(np.abs(r))) if r.size else 0.0
