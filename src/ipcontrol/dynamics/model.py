"""The dynamics of one world instance: builds one :class:`DynamicsState` per tick.

:meth:`DynamicsModel.state` starts a tick: it checks ``(q, v)``, runs the MuJoCo
stages every quantity of the tick rests on, on the model's scratch ``MjData``, and
returns the :class:`~ipcontrol.dynamics.state.DynamicsState` that computes the rest on
first access.  The stages are ``mj_kinematics``, ``mj_comPos``, ``mj_crb``,
``mj_factorM`` (MuJoCo's sparse LDLᵀ of M), ``mj_comVel``, ``mj_passive`` and
``mj_rne`` (bias forces, no acceleration term): the parts of ``mj_fwdPosition`` and
``mj_fwdVelocity`` that M, c, f_passive, the Jacobians and the CoM depend on, with the
same values (tendons, transmission, collision and constraint assembly are skipped).
A world whose passive forces depend on the skipped stages (tendon damping or
stiffness, joint springs, fluid forces, gravity compensation) runs MuJoCo's full
stages instead.

Shared kinematics: given the estimator's
:class:`~ipcontrol.dynamics.kinematics.StateKinematics` of the same ``(q, v)``,
:meth:`DynamicsModel.state` runs only the remaining stages, on that ``MjData`` (the
same MuJoCo calls on the same inputs: the same values bit for bit); the state then
stops using that data once the estimator rewrites it.

The constraint rows of the feet (:attr:`DynamicsState.jc`, :attr:`DynamicsState.jdot_v`)
are written by ``mj_jac``/``mj_jacDot`` straight into the rows, the fixed-tendon rows
copied from a constant block, ``J̇c·v`` one matrix-vector product; on a moving support
the relative rows are one compiled call (:func:`_moving_support_rows`).  Worlds with
the contact plant's rolling rows use :meth:`ConstraintSet.evaluate
<ipcontrol.dynamics.constraints.ConstraintSet.evaluate>` for them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol import _compiled
from ipcontrol.dynamics.constraints import SIDES, ConstraintSet
from ipcontrol.dynamics.state import DynamicsState, _ro
from ipcontrol.errors import InvalidValue
from ipcontrol.world.world import World

if TYPE_CHECKING:
    from ipcontrol.dynamics.kinematics import StateKinematics

FloatArray = NDArray[np.float64]


def _moving_support_rows(J: Any, Js: Any, Jd: Any, Jds: Any, v: Any, rows: Any) -> Any:
    """``Jc = J − Js`` and ``J̇c·v`` of feet on a moving support: the support's
    material point under the sole moves with the sole point, so its ``jacp(p)·v``
    changes by ``ω_support × (ṗ − v_support(p))``, and ``ṗ − v_support(p)`` is the foot
    rows' relative velocity ``(jp_sole − jp_support)·v``."""
    Jc = J - Js
    jdot_v = (Jd - Jds) @ v
    sv = Js @ v
    jv = Jc @ v
    for r in rows:
        wx, wy, wz = sv[r + 3], sv[r + 4], sv[r + 5]
        rx, ry, rz = jv[r], jv[r + 1], jv[r + 2]
        jdot_v[r] -= wy * rz - wz * ry
        jdot_v[r + 1] -= wz * rx - wx * rz
        jdot_v[r + 2] -= wx * ry - wy * rx
    return Jc, jdot_v


def _finite_state(q: Any, v: Any) -> bool:
    """Whether ``qᵀq + vᵀv`` is finite (every entry finite and no overflow): the
    input check of :meth:`DynamicsModel.state` (a check only: no value computed here
    leaves it)."""
    return math.isfinite(float(q @ q) + float(v @ v))


if _compiled.AVAILABLE:  # pragma: no branch
    _moving_support_rows = _compiled.njit(_moving_support_rows)
    _finite_state = _compiled.njit(_finite_state)


class _Views(NamedTuple):
    """Persistent views of one ``MjData`` (MjData's attributes make a new array
    wrapper on every access) and the ``mj_jac``/``mj_jacDot`` arguments on it."""

    data: mujoco.MjData
    qpos: FloatArray
    qvel: FloatArray
    qfrc_bias: FloatArray
    qfrc_passive: FloatArray
    site_xpos: FloatArray
    site_xmat: FloatArray  # (nsite, 3, 3)
    subtree_com: FloatArray
    sole_calls: list[Any]
    support_calls: list[Any]


class DynamicsModel:
    """The dynamics of one world instance; builds a :class:`DynamicsState` per tick.

    Owns its scratch ``MjData`` (the caller's data, e.g. the plant's, is never
    touched): :meth:`state` writes ``(q, v)`` there and runs the stages (module
    docstring); a spare ``MjData`` serves states read after a later tick.

    Args:
        world: the world whose model is the controller's model of the robot.
        constraints: the constraint set; default :meth:`ConstraintSet.for_world`.

    Attributes:
        world, model: the world and its ``MjModel``.
        constraints: the constraint set; ``nc`` its number of rows, ``foot_rows``
            each foot's rows.
        actuation: S (nv x nu) from the actuator transmissions (joint motors: constant).
        pelvis: body id of the humanoid's root; ``humanoid_bodies`` its subtree.
        humanoid_mass, system_mass: [kg]; ``gravity`` [m/s²].
    """

    def __init__(self, world: World, constraints: ConstraintSet | None = None) -> None:
        self.world = world
        self.model = m = world.model
        self.constraints = cs = constraints if constraints is not None else ConstraintSet.for_world(world)
        if cs.nv != m.nv:
            raise InvalidValue(f"constraint set has nv={cs.nv}, the world nv={m.nv}")
        if tuple(f.side for f in cs.feet) != SIDES:
            raise InvalidValue(f"DynamicsModel expects the feet in the order {SIDES}")
        self.data = mujoco.MjData(m)
        self.pelvis = int(world.root_body)
        self.humanoid_bodies = world.humanoid_body_ids()
        self.sole_half_size = world.sole_half_size
        self.humanoid_mass = float(m.body_subtreemass[self.pelvis])
        self.system_mass = float(m.body_subtreemass[0])
        self.gravity = _ro(np.array(m.opt.gravity, dtype=float))
        self.nc = cs.n
        self.foot_rows = dict(cs.foot_rows)
        self.data.qpos[:] = world.stance_qpos()
        mujoco.mj_fwdPosition(m, self.data)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment, self.data.actuator_moment, self.data.moment_rownnz, self.data.moment_rowadr, self.data.moment_colind
        )
        self.actuation = _ro(moment.T)
        self._moving_bodies = np.array([b for b in range(1, m.nbody) if m.body_mass[b] > 0], dtype=int)
        hx, hy = world.sole_half_size
        # corner offsets in the sole frame: each foot counter-clockwise from above
        self._corner_offsets = np.array([[cx, cy, 0.0] for cx, cy in ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))])
        self._mshape = (m.nv, m.nv)
        self._qshape, self._vshape = (m.nq,), (m.nv,)
        # ---- the foot rows: a support welded to the world (the locked board: no dof
        # between it and the world) has zero Jacobians and J̇, treated as the world
        self._feet = [
            (f.sole_body, f.sole_site, f.support_body if int(m.body_weldid[f.support_body]) != 0 else 0, r)
            for f, r in ((f, cs.foot_rows[f.side].start) for f in cs.feet)
        ]
        self._moving_support = any(support != 0 for _b, _s, support, _r in self._feet)
        self._support_rows = np.array([r for _b, _s, support, r in self._feet if support != 0], dtype=np.int64)
        self._sites = np.array([f.sole_site for f in cs.feet], dtype=int)
        self._generic = cs._rolling is not None  # the contact plant's rolling rows: ConstraintSet.evaluate
        self._J = np.zeros((self.nc, m.nv))
        row = 6 * len(cs.feet)
        for _, coef, _ in cs._tendons:
            self._J[row] = coef
            row += 1
        self._Jd = np.zeros_like(self._J)
        self._Js = np.zeros_like(self._J)
        self._Jds = np.zeros_like(self._J)
        # mj_passive alone reproduces qfrc_passive when no passive force depends on the
        # tendon or actuator stages skipped here; otherwise run MuJoCo's full stages.
        self._lean_stages = not (
            (m.ntendon and (np.any(m.tendon_damping != 0) or np.any(m.tendon_stiffness != 0)))
            or np.any(m.jnt_stiffness != 0)
            or m.opt.density != 0
            or m.opt.viscosity != 0
            or np.any(m.body_gravcomp != 0)
        )
        self._tick = 0
        self._view_cache: list[_Views] = []
        self._own = self._views(self.data)
        self._spare = self._views(mujoco.MjData(m))
        self._spare_tick = -1
        self._shared: _Views | None = None  # the estimator's data, last used

    # ------------------------------------------------------------------ ticks
    def state_from(self, data: mujoco.MjData) -> DynamicsState:
        """The state at ``data``'s time, qpos and qvel (``data`` is only read)."""
        return self.state(data.qpos, data.qvel, float(data.time))

    def state(
        self, qpos: FloatArray, qvel: FloatArray, time: float = 0.0, kinematics: StateKinematics | None = None
    ) -> DynamicsState:
        """Start a tick at ``(qpos, qvel)``: the :class:`DynamicsState` there.

        Args:
            qpos: generalized positions (nq,) (copied).
            qvel: generalized velocities (nv,) (copied).
            time: the time to record [s] (for :meth:`DynamicsState.is_fresh`).
            kinematics: the estimator's shared kinematics of this tick
                (:attr:`EstimatedState.kinematics
                <ipcontrol.estimation.kinematic.EstimatedState.kinematics>`).  When
                they hold exactly ``(qpos, qvel)`` of this model (and the world needs
                only the lean stages), the remaining stages run on *their* ``MjData``:
                it gains ``qM``, its factor, ``crb``, ``qfrc_passive`` and
                ``qfrc_bias``, and none of its kinematic quantities change.

        Raises:
            InvalidValue: wrong shapes or non-finite values.
        """
        q = np.array(qpos, dtype=float)
        v = np.array(qvel, dtype=float)
        if q.shape != self._qshape or v.shape != self._vshape:
            raise InvalidValue(f"expected qpos {self._qshape} and qvel {self._vshape}, got {q.shape}, {v.shape}")
        if not _finite_state(q, v):
            raise InvalidValue("qpos and qvel must be finite")
        self._tick += 1
        time = float(time)
        if kinematics is not None and self._lean_stages and kinematics.matches(self.model, q, v):
            views = self._shared
            if views is None or views.data is not kinematics.data:
                views = self._shared = self._views(kinematics.data)
            self._remaining_stages(views.data, views.qfrc_bias)
            return DynamicsState(self, time, q, v, self._tick, views, kinematics)
        self.data.time = time
        self._stages(self._own, q, v)
        return DynamicsState(self, time, q, v, self._tick, self._own)

    def _stages(self, views: _Views, q: FloatArray, v: FloatArray) -> None:
        """Write ``(q, v)`` into ``views.data`` and run the stages there."""
        m, d = self.model, views.data
        views.qpos[:] = q
        views.qvel[:] = v
        if self._lean_stages:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_crb(m, d)
            mujoco.mj_factorM(m, d)
            mujoco.mj_comVel(m, d)
            mujoco.mj_passive(m, d)
            mujoco.mj_rne(m, d, 0, views.qfrc_bias)
        else:
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)

    def _remaining_stages(self, d: mujoco.MjData, qfrc_bias: FloatArray) -> None:
        """The stages after ``mj_kinematics``/``mj_comPos``/``mj_comVel`` (shared kinematics)."""
        m = self.model
        mujoco.mj_crb(m, d)
        mujoco.mj_factorM(m, d)
        mujoco.mj_passive(m, d)
        mujoco.mj_rne(m, d, 0, qfrc_bias)

    def _restage(self, state: DynamicsState) -> _Views:
        """The spare ``MjData`` (its views) with the stages at ``state``'s ``(q, v)``
        (for a state read after a later tick)."""
        views = self._spare
        if self._spare_tick != state.tick:
            self._spare_tick = -1
            views.data.time = state.time
            self._stages(views, state.qpos, state.qvel)
            self._spare_tick = state.tick
        return views

    def _views(self, d: mujoco.MjData) -> _Views:
        for views in self._view_cache:
            if views.data is d:
                return views
        sole = [
            (
                body,
                d.site_xpos[site],
                self._J[r : r + 3],
                self._J[r + 3 : r + 6],
                self._Jd[r : r + 3],
                self._Jd[r + 3 : r + 6],
            )
            for body, site, _support, r in self._feet
        ]
        support = [
            (
                sup,
                d.site_xpos[site],
                self._Js[r : r + 3],
                self._Js[r + 3 : r + 6],
                self._Jds[r : r + 3],
                self._Jds[r + 3 : r + 6],
            )
            for _body, site, sup, r in self._feet
            if sup != 0
        ]
        views = _Views(
            d,
            d.qpos,
            d.qvel,
            d.qfrc_bias,
            d.qfrc_passive,
            d.site_xpos,
            d.site_xmat.reshape(-1, 3, 3),
            d.subtree_com,
            sole,
            support,
        )
        if len(self._view_cache) >= 4:  # the own data, the spare and the estimators' data
            del self._view_cache[2]
        self._view_cache.append(views)
        return views

    # ------------------------------------------------------------------ constraint rows
    def _rows(self, state: DynamicsState) -> None:
        """Set ``state``'s ``jc`` and ``J̇c·v`` (module docstring)."""
        if self._generic:
            cv = state.constraints
            J, jdot_v = cv.jacobian, cv.jdot_v
        else:
            views = state._v()
            d = views.data
            m, v = self.model, views.qvel  # the state's qvel (writable: numba's fast argument path)
            jac, jacdot = mujoco.mj_jac, mujoco.mj_jacDot
            for body, p, jp, jr, dp, dr in views.sole_calls:
                jac(m, d, jp, jr, p, body)
                jacdot(m, d, dp, dr, p, body)
            if not self._moving_support:
                J, jdot_v = self._J.copy(), self._Jd @ v
            else:
                for body, p, jp, jr, dp, dr in views.support_calls:
                    jac(m, d, jp, jr, p, body)
                    jacdot(m, d, dp, dr, p, body)
                J, jdot_v = _moving_support_rows(self._J, self._Js, self._Jd, self._Jds, v, self._support_rows)
        state.__dict__["jc"] = J
        state.__dict__["jdot_v"] = jdot_v

    def com_jdot_v(self, qpos: FloatArray, qvel: FloatArray) -> FloatArray:
        """``J̇_com·v`` of the humanoid at ``(qpos, qvel)`` [m/s²] (a new tick)."""
        return self.state(qpos, qvel).com_jdot_v
