"""A lean per-tick dynamics state for fast control loops (beside :class:`DynamicsState`).

:meth:`DynamicsModel.state` computes everything any policy may want (CoM, momentum,
energies, support polygon, ...) and costs ≈ 150 µs in Python.  A 1 kHz base policy
needs only ``M``, ``c``, ``f_passive``, ``Jc``, ``J̇c·v`` and the sole frames, plus
mass-matrix solves.  :class:`LeanDynamics` computes exactly those, with the same
mathematics and the same values (tested against :class:`DynamicsState` to rounding):

- only the MuJoCo stages they need: ``mj_kinematics``, ``mj_comPos``, ``mj_crb``,
  ``mj_factorM`` (MuJoCo's sparse LDLᵀ of M), ``mj_comVel``, ``mj_passive`` and
  ``mj_rne`` (bias forces, no acceleration term) instead of ``mj_fwdPosition`` +
  ``mj_fwdVelocity`` (which add tendons, transmission, collision and constraint
  assembly);
- the foot rows of ``Jc`` written by ``mj_jac``/``mj_jacDot`` straight into the rows,
  the fixed-tendon rows copied from a constant block, ``J̇c·v`` as one matrix-vector
  product (worlds with the contact plant's rolling rows use
  :meth:`ConstraintSet.evaluate`);
- mass-matrix solves with MuJoCo's own factorization (``mj_solveM``), no dense
  Cholesky.

Freshness: a :class:`LeanState` is tied to its model's scratch ``MjData`` (the
factorization of M and the kinematics live there).  Each :meth:`LeanDynamics.state`
call starts a new tick; :meth:`LeanState.mass_solve` and :attr:`LeanState.data`
raise :class:`StaleStateError` once a later tick has been computed, so a consumer
(e.g. feature evaluation reusing the base policy's kinematics) can never read another
tick's data by mistake.  :meth:`LeanState.full` gives the complete
:class:`DynamicsState` at the same ``(q, v, t)`` when something else is needed.

Shared kinematics: given the estimator's
:class:`~ipcontrol.dynamics.kinematics.StateKinematics` of the same state,
:meth:`LeanDynamics.state` runs only the remaining stages, on that ``MjData`` (the same
values bit for bit; the state then also goes stale when the estimator rewrites it).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol import _compiled
from ipcontrol.dynamics.constraints import SIDES, ConstraintSet
from ipcontrol.dynamics.state import DynamicsModel, DynamicsState, StaleStateError
from ipcontrol.errors import InvalidValue

if TYPE_CHECKING:
    from ipcontrol.dynamics.kinematics import StateKinematics

FloatArray = NDArray[np.float64]

_numba: Any = _compiled._numba
_F64 = np.dtype(np.float64)


def _moving_support_rows(J: Any, Js: Any, Jd: Any, Jds: Any, v: Any, rows: Any) -> Any:
    """``Jc = J − Js`` and ``J̇c·v`` of feet on a moving support (the arithmetic of
    :meth:`LeanDynamics._feet_rows`, one compiled call when numba is installed)."""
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
    """Whether ``qᵀq + vᵀv`` is finite (every entry finite and no overflow): the input
    check of :meth:`LeanDynamics.state`, one compiled call when numba is installed
    (a check only: no value computed here leaves it)."""
    return math.isfinite(float(q @ q) + float(v @ v))


if _numba is not None:  # pragma: no branch
    _moving_support_rows = _compiled.njit(_moving_support_rows)
    _finite_state = _compiled.njit(_finite_state)


class LeanState(NamedTuple):
    """The dynamics quantities of one tick that a fast control loop needs (immutable
    by convention: the arrays are fresh per tick and must not be written).

    Attributes:
        time: the time the state was computed for [s].
        qpos: generalized positions (nq,) (a copy).
        qvel: generalized velocities (nv,) (a copy).
        mass_matrix: dense M (nv x nv), armature included (same values as
            :attr:`DynamicsState.mass_matrix`).
        bias: c = ``qfrc_bias`` (nv,) [N, N·m].
        passive: ``qfrc_passive`` (nv,) [N, N·m].
        jc: ``Jc`` (nc x nv), rows as :attr:`DynamicsState.constraint_names`.
        jdot_v: ``J̇c·v`` (nc,) [m/s², rad/s²].
        sole_pos: sole site positions, ``(2, 3)`` array, left then right [m].
        sole_mat: sole frames, ``(2, 3, 3)`` array (columns: sole x, y, z in world).
        foot_rows: the rows of each foot in ``jc``.
        tick: serial number of this tick in its :class:`LeanDynamics`.
        source: the :class:`LeanDynamics` that computed it.
        mjdata: the ``MjData`` it was computed on (``None``: ``source.data``).
        kinematics: the estimator's shared kinematics it was computed on (``None``:
            its own), and ``stamp`` their state stamp then (the state goes stale when
            the estimator rewrites them).
    """

    time: float
    qpos: FloatArray
    qvel: FloatArray
    mass_matrix: FloatArray
    bias: FloatArray
    passive: FloatArray
    jc: FloatArray
    jdot_v: FloatArray
    sole_pos: FloatArray
    sole_mat: FloatArray
    foot_rows: dict[str, slice]
    tick: int
    source: LeanDynamics
    mjdata: mujoco.MjData | None = None
    kinematics: StateKinematics | None = None
    stamp: bytes | None = None

    @property
    def nv(self) -> int:
        return int(self.qvel.shape[0])

    @property
    def nc(self) -> int:
        return int(self.jc.shape[0])

    def is_current(self) -> bool:
        """Whether no later tick has been computed by the same :class:`LeanDynamics`
        (and, on shared kinematics, the estimator has not rewritten them since)."""
        return self.source.tick == self.tick and (self.kinematics is None or self.kinematics.stamp is self.stamp)

    def require_current(self) -> None:
        """Raise :class:`StaleStateError` unless :meth:`is_current`."""
        if self.source.tick != self.tick:
            raise StaleStateError(
                f"LeanState of tick {self.tick} (t={self.time:.6g} s) is stale: tick {self.source.tick} has been "
                "computed since; its MjData and mass-matrix factor belong to the newer tick"
            )
        if self.kinematics is not None and self.kinematics.stamp is not self.stamp:
            raise StaleStateError(
                f"LeanState of tick {self.tick} (t={self.time:.6g} s) is stale: the shared kinematics it was "
                "computed on have been rewritten (a new estimate)"
            )

    @property
    def data(self) -> mujoco.MjData:
        """The scratch ``MjData`` whose position and velocity quantities (kinematics,
        ``cvel``, ``qM`` and its factor, ``qfrc_bias``) are this tick's: read-only for
        consumers, valid until the next tick (checked)."""
        self.require_current()
        return self.source.data if self.mjdata is None else self.mjdata

    def mass_solve(self, rows: FloatArray) -> FloatArray:
        """``M⁻¹ x`` for each row ``x`` of ``rows`` (k x nv, or one vector (nv,)) with
        MuJoCo's sparse factorization of this tick's M (``mj_solveM``)."""
        src, kin = self.source, self.kinematics
        if src.tick != self.tick or (kin is not None and kin.stamp is not self.stamp):
            self.require_current()
        d = src.data if self.mjdata is None else self.mjdata
        # the fast path: a C-contiguous native float64 matrix (``is``: NumPy's float64
        # dtype singleton; any other dtype object takes the converting path below)
        if rows.ndim == 2 and rows.dtype is _F64 and rows.flags.c_contiguous:
            out = np.empty(rows.shape)
            mujoco.mj_solveM(src.model, d, out, rows)
            return out
        x = np.ascontiguousarray(rows, dtype=float)
        out = np.empty_like(x)
        mujoco.mj_solveM(src.model, d, out.reshape(-1, x.shape[-1]), x.reshape(-1, x.shape[-1]))
        return out

    def full(self) -> DynamicsState:
        """The complete :class:`DynamicsState` at the same ``(q, v, t)`` (computed now,
        in the full model's own scratch data)."""
        return self.source.dynamics.state(self.qpos, self.qvel, self.time)


class LeanDynamics:
    """Computes :class:`LeanState` per tick for one :class:`DynamicsModel`.

    Args:
        dynamics: the full model (its world, constraint set and actuation map).

    The model's ``MjData`` is its own (``dynamics.data`` is not touched).
    """

    def __init__(self, dynamics: DynamicsModel) -> None:
        self.dynamics = dynamics
        self.model = m = dynamics.model
        self.constraints: ConstraintSet = dynamics.constraints
        self.data = mujoco.MjData(m)
        self.tick = 0
        cs = self.constraints
        self.nc = cs.n
        self.foot_rows = dict(cs.foot_rows)
        # A support welded to the world (the locked board: no dof between it and the
        # world) has zero Jacobians and J̇: treated as the world, as mj_jac would give.
        self._feet = [
            (f.sole_body, f.sole_site, f.support_body if int(m.body_weldid[f.support_body]) != 0 else 0, r)
            for f, r in ((f, cs.foot_rows[f.side].start) for f in cs.feet)
        ]
        if tuple(f.side for f in cs.feet) != SIDES:
            raise InvalidValue(f"LeanDynamics expects the feet in the order {SIDES}")
        self._moving_support = any(support != 0 for _b, _s, support, _r in self._feet)
        self._sites = np.array([f.sole_site for f in cs.feet], dtype=int)
        self._generic = cs._rolling is not None  # contact plant's rolling rows: ConstraintSet.evaluate
        self._const_rows = np.zeros((self.nc, m.nv))
        row = 6 * len(cs.feet)
        for _, coef, _ in cs._tendons:
            self._const_rows[row] = coef
            row += 1
        # persistent views of the scratch data and Jacobian buffers (the per-tick arrays
        # handed out are copies)
        d = self.data
        self._qpos, self._qvel = d.qpos, d.qvel
        self._bias, self._passive = d.qfrc_bias, d.qfrc_passive
        self._site_xpos, self._site_xmat = d.site_xpos, d.site_xmat.reshape(-1, 3, 3)
        self._qshape, self._vshape, self._mshape = (m.nq,), (m.nv,), (m.nv, m.nv)
        self._J = self._const_rows.copy()
        self._Jd = np.zeros_like(self._J)
        self._Js = np.zeros_like(self._J)
        self._Jds = np.zeros_like(self._J)
        self._sole_calls, self._support_calls = self._calls(d)
        # the estimator's data, and its views: the mj_jac/mj_jacDot arguments,
        # qfrc_bias, qfrc_passive, site_xpos and site_xmat as (nsite, 3, 3)
        self._shared: tuple[mujoco.MjData, Any, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        self._support_rows = [r for _body, _site, support, r in self._feet if support != 0]
        self._support_rows_arr = np.array(self._support_rows, dtype=np.int64)
        # mj_passive alone reproduces qfrc_passive when no passive force depends on the
        # tendon or actuator stages skipped here; otherwise run MuJoCo's full stages.
        self._lean_stages = not (
            (m.ntendon and (np.any(m.tendon_damping != 0) or np.any(m.tendon_stiffness != 0)))
            or np.any(m.jnt_stiffness != 0)
            or m.opt.density != 0
            or m.opt.viscosity != 0
            or np.any(m.body_gravcomp != 0)
        )

    def _calls(self, d: mujoco.MjData) -> tuple[list[Any], list[Any]]:
        """The ``mj_jac``/``mj_jacDot`` arguments of the sole and support rows on ``d``
        (views of ``d``'s site positions and of the Jacobian buffers)."""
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
        return sole, support

    def state(
        self, qpos: FloatArray, qvel: FloatArray, time: float = 0.0, kinematics: StateKinematics | None = None
    ) -> LeanState:
        """The lean state at ``(qpos, qvel)`` (a new tick; earlier states become stale).

        ``kinematics``: the estimator's shared kinematics of this tick
        (:attr:`EstimatedState.kinematics <ipcontrol.estimation.kinematic.EstimatedState.kinematics>`).
        When they hold exactly ``(qpos, qvel)`` of this model (and only the lean stages
        are needed), the mass-matrix, passive and bias stages run on *their* ``MjData``
        after its ``mj_kinematics``/``mj_comPos``/``mj_comVel`` instead of repeating
        those on this object's own data: the same MuJoCo calls on the same inputs, the
        same values bit for bit (``tests/test_lean_shared.py``), one ``MjData``
        touched per tick instead of two.  It adds ``qM``, its factor, ``crb``,
        ``qfrc_passive`` and ``qfrc_bias`` to that data and changes none of its
        kinematic quantities.  The state then also goes stale when the estimator
        rewrites the kinematics.  Otherwise (``None``, another state, the full stages
        needed) this object's own data is used.

        Raises:
            InvalidValue: wrong shapes or non-finite values.
        """
        m, d = self.model, self.data
        q = np.array(qpos, dtype=float)
        v = np.array(qvel, dtype=float)
        if q.shape != self._qshape or v.shape != self._vshape:
            raise InvalidValue(f"expected qpos {self._qshape} and qvel {self._vshape}, got {q.shape}, {v.shape}")
        if not _finite_state(q, v):
            raise InvalidValue("qpos and qvel must be finite")
        self.tick += 1
        if kinematics is not None and self._lean_stages and kinematics.matches(m, q, v):
            return self._state_shared(q, v, float(time), kinematics)
        d.time = time
        self._qpos[:] = q
        self._qvel[:] = v
        if self._lean_stages:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_crb(m, d)
            mujoco.mj_factorM(m, d)
            mujoco.mj_comVel(m, d)
            mujoco.mj_passive(m, d)
            mujoco.mj_rne(m, d, 0, self._bias)
        else:
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)
        M = np.empty(self._mshape)
        mujoco.mj_fullM(m, d, M)
        if self._generic:
            cv = self.constraints.evaluate(m, d)
            J, jdot_v = cv.jacobian, cv.jdot_v
        else:
            J, jdot_v = self._feet_rows(v, self._sole_calls, self._support_calls)
        return LeanState(
            float(time),
            q,
            v,
            M,
            self._bias.copy(),
            self._passive.copy(),
            J,
            jdot_v,
            self._site_xpos.take(self._sites, 0),
            self._site_xmat.take(self._sites, 0),
            self.foot_rows,
            self.tick,
            self,
        )

    def _state_shared(self, q: FloatArray, v: FloatArray, time: float, kin: StateKinematics) -> LeanState:
        """:meth:`state` on the estimator's data (its kinematics already at ``(q, v)``)."""
        m, d = self.model, kin.data
        shared = self._shared
        if shared is None or shared[0] is not d:
            shared = self._shared = (
                d,
                self._calls(d),
                d.qfrc_bias,
                d.qfrc_passive,
                d.site_xpos,
                d.site_xmat.reshape(-1, 3, 3),
            )
        _d, (sole_calls, support_calls), d_bias, d_passive, site_xpos, site_xmat = shared
        mujoco.mj_crb(m, d)
        mujoco.mj_factorM(m, d)
        mujoco.mj_passive(m, d)
        bias = np.empty(self._vshape)
        mujoco.mj_rne(m, d, 0, bias)
        d_bias[:] = bias
        M = np.empty(self._mshape)
        mujoco.mj_fullM(m, d, M)
        if self._generic:
            cv = self.constraints.evaluate(m, d)
            J, jdot_v = cv.jacobian, cv.jdot_v
        else:
            J, jdot_v = self._feet_rows(v, sole_calls, support_calls, d)
        return LeanState(
            time,
            q,
            v,
            M,
            bias,
            d_passive.copy(),
            J,
            jdot_v,
            site_xpos.take(self._sites, 0),
            site_xmat.take(self._sites, 0),
            self.foot_rows,
            self.tick,
            self,
            d,
            kin,
            kin.stamp,
        )

    def _feet_rows(
        self, v: FloatArray, sole_calls: list[Any], support_calls: list[Any], d: mujoco.MjData | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """``Jc`` and ``J̇c·v`` of the foot rows (plus the constant tendon rows) on ``d``
        (default: the own data); the same construction as :meth:`ConstraintSet._foot`."""
        m = self.model
        if d is None:
            d = self.data
        jac, jacdot = mujoco.mj_jac, mujoco.mj_jacDot
        for body, p, jp, jr, dp, dr in sole_calls:
            jac(m, d, jp, jr, p, body)
            jacdot(m, d, dp, dr, p, body)
        if not self._moving_support:
            return self._J.copy(), self._Jd @ v
        for body, p, jp, jr, dp, dr in support_calls:
            jac(m, d, jp, jr, p, body)
            jacdot(m, d, dp, dr, p, body)
        # The support's material point under the sole moves with the sole point: its
        # jacp(p)·v changes by ω_support × (ṗ − v_support(p)), and ṗ − v_support(p) is
        # the foot rows' relative velocity (jp_sole − jp_support)·v.
        J, jdot_v = _moving_support_rows(self._J, self._Js, self._Jd, self._Jds, v, self._support_rows_arr)
        return J, jdot_v
