"""The base pose policy ``P_b(x, a) = −K (x − inflate(a)) + G(x)``, then the output QP
(thesis §4.6–4.9).

Per control tick:

1. one :class:`~ipcontrol.dynamics.DynamicsState` of the controller's model;
2. the desired pose ``inflate(a)`` for the current command ``a`` (:class:`PoseInflation`;
   ``q_ref`` when there is no action basis);
3. ``τ_d = −Kp (q − q_des) − Kd q̇ + G(x)`` on the actuated joints (modal gains,
   :mod:`.modal_gains`; gravity compensation, :mod:`.gravity`);
4. the torques closest to ``τ_d`` that keep both CoPs inside their soles and every
   torque within its limit (:class:`OutputQP`).

Commands: :meth:`BasePosePolicy.set_command` (for a cascade), or a step schedule in the
options (``command.action`` until ``command.step_time_s``, ``command.step`` from then on) for
step-response experiments.

Safe fallbacks (never a NaN torque): a non-finite state estimate, a failed dynamics
evaluation or a failed QP make the tick return the last good torques (or the
unconstrained torques clipped to the limits when the QP alone failed), logged on the
``ipcontrol.policies.base_pose`` logger and counted in the ``fallbacks`` internal.

The module is a little over 600 lines because it holds the one class with its three
tick paths (the straightforward reference, the NumPy path and the compiled path) that
the tests compare bit for bit; they stay together so that they change together.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidValue, IPControlError, SimulationError
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.modes import modal_decomposition
from ipcontrol.options import from_dict
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.base_pose import _kernels
from ipcontrol.policies.base_pose.gravity import GravityCompensator, TorqueErrorModel
from ipcontrol.policies.base_pose.inflation import PoseInflation, board_tilt_basis, com_shift_basis
from ipcontrol.policies.base_pose.modal_gains import FeedbackGains, design_gains
from ipcontrol.policies.base_pose.options import ACTION_BASES as ACTION_BASES
from ipcontrol.policies.base_pose.options import QP_METRICS as QP_METRICS
from ipcontrol.policies.base_pose.options import BasePolicyOptions as BasePolicyOptions
from ipcontrol.policies.base_pose.options import CommandOptions as CommandOptions
from ipcontrol.policies.base_pose.options import GravityOptions as GravityOptions
from ipcontrol.policies.base_pose.options import InflationOptions as InflationOptions
from ipcontrol.policies.base_pose.options import OutputQPOptions as OutputQPOptions
from ipcontrol.policies.base_pose.output_qp import (
    OutputQP,
    OutputQPResult,
    WrenchRows,
    acceleration_metric,
    constraint_force_map,
    cop_constraints,
    cop_row_names,
    cop_wrench_rows,
    sole_wrench_selector,
    wrench_map,
)
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

log = logging.getLogger("ipcontrol.policies.base_pose")

_QP_STATUS = {"unconstrained": 0.0, "solved": 1.0, "fallback": 2.0, "soft": 3.0, "off": -1.0}


REFERENCE_TOLERANCE_M = 1e-4
"""Largest constraint violation accepted in a reference pose [m, rad]: 0.1 mm, well
above the contact plant's 10 µm start-up preload and far below a misplaced foot."""


class BasePosePolicy:
    """The base pose policy (module docstring).

    Args:
        world: the controller's model instance.
        options: the options (:class:`BasePolicyOptions`; default: its defaults).
        basis: action basis U (nv x k) of full-model pose displacements; overrides
            ``options.command.action_basis``.
        correction: learned at-rest torque-error model added to G (§5.4.2).

    Each tick computes one :class:`DynamicsState` (on the estimator's shared
    kinematics when the estimate carries them), then the null-space gravity QP and the
    six-variable wrench-space output QP in the compiled kernels of :mod:`._kernels`
    (:attr:`path` ``"compiled"``).  Where those do not apply (non-contiguous joints, no
    gravity compensation) the tick takes the NumPy form of the same arithmetic
    (``"numpy"``, :meth:`_torques_fast`), and for an actuation map that is not a
    selection of dofs the straightforward computation (``"reference"``,
    :meth:`torques`: :meth:`GravityCompensator.solve`, :func:`cop_constraints`,
    :meth:`OutputQP.solve`), which also stays for the tests that compare the paths
    (:meth:`_select_path`): all three give the same torques.

    The :attr:`last_state` property gives the latest tick's state (kinematics for
    reuse).

    Raises:
        InvalidValue: bad gains, a reference pose that violates the constraints, or
            a reference state at which the output constraints are infeasible.
    """

    name = "base"

    def __init__(
        self,
        world: World,
        options: BasePolicyOptions | None = None,
        basis: FloatArray | None = None,
        correction: TorqueErrorModel | None = None,
    ) -> None:
        self.world = world
        self.options = opt = options or BasePolicyOptions()
        self.dynamics = DynamicsModel(world)
        nv, nu = world.nv, world.nu
        q_ref = world.stance_qpos() if opt.reference_qpos is None else np.array(opt.reference_qpos, dtype=float)
        if q_ref.shape != (world.nq,):
            raise InvalidValue(f"reference_qpos must have nq={world.nq} values, got {q_ref.shape[0]}")
        ref = self.dynamics.state(q_ref, np.zeros(nv))
        resid = ref.constraints.residual[ref.holonomic]
        worst = float(np.max(np.abs(resid))) if resid.size else 0.0
        if worst > REFERENCE_TOLERANCE_M:
            row = ref.constraint_names[int(np.flatnonzero(ref.holonomic)[np.argmax(np.abs(resid))])]
            raise InvalidValue(
                f"the reference pose violates the constraints by {worst:.3g} (row {row!r}); "
                "give a pose whose feet are on their supports (e.g. project it with ipcontrol.dynamics.project_position)"
            )
        self.q_ref = q_ref
        self.reference = ref
        self.unactuated = np.setdiff1d(np.arange(nv), world.actuated_dofs)
        self.modes = modal_decomposition(ref)
        self.gains: FeedbackGains = design_gains(self.modes, opt.gains)
        support = (
            (world.sole_half_size, opt.gravity.cop_margin_m, opt.gravity.min_normal_force_n)
            if opt.gravity.support
            else None
        )
        self.gravity = GravityCompensator(
            ref, self.unactuated, opt.gravity.method, correction=correction, support=support
        )
        hessian = acceleration_metric(self.modes.forward) if opt.output_qp.metric == "acceleration" else None
        self.qp = (
            OutputQP(world.torque_limits, opt.output_qp.solver, hessian=hessian) if opt.output_qp.enabled else None
        )

        if basis is None and opt.command.action_basis == "board_tilt":
            basis = board_tilt_basis(world)
        elif basis is None and opt.command.action_basis == "board_tilt+com_shift":
            basis = np.hstack([board_tilt_basis(world), com_shift_basis(world)])
        self.basis = None if basis is None else np.asarray(basis, dtype=float)
        k = 0 if self.basis is None else self.basis.shape[1]
        self.inflation = (
            None
            if self.basis is None
            else PoseInflation(
                self.dynamics,
                q_ref,
                self.basis,
                extent=max(opt.inflation.extent, 1e-3),
                correct=opt.inflation.correction,
            )
        )
        cmd = np.zeros(k) if not opt.command.action else np.array(opt.command.action, dtype=float)
        step = cmd if opt.command.step is None else np.array(opt.command.step, dtype=float)
        if cmd.shape != (k,) or step.shape != (k,):
            raise InvalidValue(f"command and command_step need {k} values (the action basis has {k} columns)")
        self._command = cmd
        self._command_step = step
        self._override: FloatArray | None = None
        q_des = self._desired_joints(cmd, exact=True)
        self._basis_joints = None if self.basis is None else self.basis[world.actuated_dofs]

        # configuration-time feasibility of the output constraints at the reference
        tau_g = self.gravity(ref)
        if self.qp is not None:
            qo = opt.output_qp
            cons = cop_constraints(ref, world.sole_half_size, qo.cop_margin_m, qo.min_normal_force_n)
            bad = np.flatnonzero(cons.G @ tau_g > cons.h + 1e-9)
            if bad.size or np.any(np.abs(tau_g) > world.torque_limits):
                names = ", ".join(cons.names[i] for i in bad) or "torque limits"
                raise InvalidValue(
                    f"the output QP is infeasible at the reference pose: the gravity torques violate {names}; "
                    f"lower output_qp.cop_margin_m ({qo.cop_margin_m}) or output_qp.min_normal_force_n ({qo.min_normal_force_n}), "
                    "or choose a reference pose with its weight over both feet"
                )
        self._last_tau = np.clip(tau_g, -world.torque_limits, world.torque_limits)
        self._q_des = q_des
        # ---- the per-tick path (same mathematics as torques(); see _torques_fast)
        self._last_state: DynamicsState | None = None
        aq = np.asarray(world.actuated_qpos)
        self._aq: slice | NDArray[np.int_] = (
            slice(int(aq[0]), int(aq[0]) + aq.size) if np.array_equal(aq, np.arange(aq[0], aq[0] + aq.size)) else aq
        )
        self._q_ref_aq = self.q_ref[self._aq]  # the reference joints (a view for contiguous joints)
        self._ad = self.gravity._a_sel
        self._gains_for: FeedbackGains | None = None
        self._nkp = -self.gains.kp
        self._kd = np.ascontiguousarray(self.gains.kd)
        self._fast = self._accelerate = False
        per_tick = self.gravity._Sa_identity
        self._select_path("compiled" if self._compiled_applies() else ("numpy" if per_tick else "reference"))
        self._zeros_nu = np.zeros(nu)
        self._zeros_0 = np.zeros(0)
        self._pose_displacement: float | None = None  # this tick's, from the one-call compiled tick
        self._out_ws: tuple[FloatArray, ...] | None = None  # the compiled tick's workspace
        self._lim = np.ascontiguousarray(world.torque_limits, dtype=float)
        hx, hy = world.sole_half_size
        m = opt.output_qp.cop_margin_m
        self._out_rows, self._out_bound = cop_wrench_rows(hx - m, hy - m, opt.output_qp.min_normal_force_n)
        self._row_names = cop_row_names()
        self._u_disp = None
        if self._basis_joints is not None:
            u0 = self._basis_joints[:, 0]
            self._u_disp = u0 / float(u0 @ u0)
        self._fallbacks = 0
        self._held_ticks = 0
        self._soft_ticks = 0
        self._int = {
            "command": 0.0,
            "pose_displacement": 0.0,
            "pose_error_norm": 0.0,
            "gravity_torque_norm": float(np.linalg.norm(tau_g)),
            "qp_status": -1.0,
            "qp_active": 0.0,
            "qp_correction_norm": 0.0,
            "cop_margin_pred.left": 0.0,
            "cop_margin_pred.right": 0.0,
            "fallbacks": 0.0,
        }
        del nu

    def _compiled_applies(self) -> bool:
        return bool(
            _kernels.AVAILABLE
            and self.gravity._Sa_identity
            and isinstance(self._ad, slice)
            and self.gravity.method != "none"
        )

    def _select_path(self, path: str) -> None:
        """Run the ticks on ``path`` (``"compiled"``, ``"numpy"`` or ``"reference"``; the
        class docstring): for the tests and benchmarks that compare them.

        Raises:
            InvalidValue: an unknown path, or ``"compiled"``/``"numpy"`` where the
                per-tick path does not apply (the compiled one also needs numba).
        """
        if path not in ("compiled", "numpy", "reference"):
            raise InvalidValue(f"unknown tick path {path!r}; valid: compiled, numpy, reference")
        if path == "compiled" and not self._compiled_applies():
            raise InvalidValue("the compiled tick needs numba, contiguous actuated joints and gravity compensation")
        if path == "numpy" and not self.gravity._Sa_identity:
            raise InvalidValue("the per-tick path needs the gravity compensator's identity actuator map")
        self._fast = path != "reference"
        self._accelerate = path == "compiled"
        if self.qp is not None:
            self.qp.use_kernels = self._accelerate
        if self.inflation is not None:
            self.inflation.compiled = self._accelerate

    @property
    def path(self) -> str:
        """The per-tick computation in use: ``"compiled"``, ``"numpy"`` or ``"reference"``."""
        return "compiled" if self._accelerate else ("numpy" if self._fast else "reference")

    @classmethod
    def from_context(cls, context: ControllerContext) -> BasePosePolicy:
        options = context.options
        if not isinstance(options, BasePolicyOptions):  # a factory called outside the registry
            options = from_dict(BasePolicyOptions, dict(context.config.controller_options))
        return cls(context.world, options)

    @property
    def last_state(self) -> DynamicsState | None:
        """The :class:`~ipcontrol.dynamics.DynamicsState` of the latest tick
        (``None`` before the first one).  Its ``data`` holds that tick's kinematics
        (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``, ``qM``) for reuse, e.g. by
        feature evaluation.  A property, so that the policy's fingerprint (its public
        configuration) does not depend on the last state."""
        return self._last_state

    # ------------------------------------------------------------------ commands
    def set_command(self, a: FloatArray | None) -> None:
        """Set the action ``a`` (k,) directly (overrides the step schedule); ``None``
        returns to the schedule."""
        if a is None:
            self._override = None
            return
        arr = np.asarray(a, dtype=float).reshape(-1)
        # finiteness on Python floats (the cascade sets a command every tick)
        if arr.shape != self._command.shape or not all(map(math.isfinite, arr.tolist())):
            raise InvalidValue(f"command must be {self._command.shape[0]} finite values, got {a!r}")
        self._override = arr

    def command_at(self, time: float) -> FloatArray:
        """The action in force at ``time`` [s]."""
        if self._override is not None:
            return self._override
        return self._command_step if time >= self.options.command.step_time_s else self._command

    def _desired_joints(self, a: FloatArray, exact: bool = False) -> FloatArray:
        """The desired joint angles for action ``a``: ``inflate(a)`` on the joints
        (``exact``: through the full-pose :meth:`PoseInflation.inflate`, the reference
        path; else :meth:`PoseInflation.joints`, the same values to rounding)."""
        if self.inflation is None:
            return self.q_ref[self.world.actuated_qpos]
        if exact:
            return self.inflation.inflate(a)[self.world.actuated_qpos]
        return self.inflation.joints(a)

    def pose_displacement(self, joint_angles: FloatArray) -> float:
        """Joint displacement from the reference projected on the first action axis
        (``Uⱼᵀ(q − q_ref)/|Uⱼ|²``, the ordinate of thesis Fig. 6.15), 0 without a basis."""
        if self._u_disp is None:
            return 0.0
        return float(self._u_disp @ (np.asarray(joint_angles) - self.q_ref[self._aq]))

    # ------------------------------------------------------------------ the tick
    def torques(self, st: DynamicsState, a: FloatArray) -> tuple[FloatArray, OutputQPResult | None, FloatArray]:
        """``(final τ, QP result, unconstrained τ_d)`` at a dynamics state (no fallbacks)."""
        w = self.world
        q_des = self._desired_joints(a, exact=True)
        self._q_des = q_des
        err = st.qpos[w.actuated_qpos] - q_des
        v = st.qvel[w.actuated_dofs]
        tau_g = self.gravity(st)
        tau_d = -self.gains.kp @ err - self.gains.kd @ v + tau_g
        self._int["pose_error_norm"] = float(np.linalg.norm(err))
        self._int["gravity_torque_norm"] = float(np.linalg.norm(tau_g))
        if self.qp is None:
            return np.clip(tau_d, -w.torque_limits, w.torque_limits), None, tau_d
        fmap = constraint_force_map(st)
        qo = self.options.output_qp
        cons = cop_constraints(st, w.sole_half_size, qo.cop_margin_m, qo.min_normal_force_n, fmap)
        res = self.qp.solve(tau_d, cons)
        lam = fmap[0] @ res.tau + fmap[1]
        hx, hy = w.sole_half_size
        for side in ("left", "right"):
            sl = st.foot_rows[side]
            R = st.sole_mat[side]
            f, m = R.T @ lam[sl][:3], R.T @ lam[sl][3:]
            # CoP in the sole frame (−m_y/f_z, m_x/f_z); −inf margin when the foot is unloaded
            margin = min(hx - abs(m[1] / f[2]), hy - abs(m[0] / f[2])) if f[2] > 0 else -np.inf
            self._int[f"cop_margin_pred.{side}"] = float(margin)
        return res.tau, res, tau_d

    def _torques_fast(self, ls: DynamicsState, a: FloatArray) -> tuple[FloatArray, OutputQPResult | None]:
        """the per-tick form of :meth:`torques` in NumPy: the same quantities, computed with
        :meth:`GravityCompensator.solve_lean`, :func:`wrench_map` and
        :meth:`OutputQP.solve_wrench`."""
        w = self.world
        if self.gains is not self._gains_for:
            self._nkp = -self.gains.kp
            self._gains_for = self.gains
        q_des = self._desired_joints(a)
        self._q_des = q_des
        err = ls.qpos[self._aq] - q_des
        vel = ls.qvel[self._ad]
        selector = sole_wrench_selector(ls)
        tau_g, _ = self.gravity.solve_lean(ls, selector)
        corr = self.gravity.correction
        if corr is not None:
            tau_g = tau_g + corr.predict(ls.qpos[corr.qpos_index])
        tau_d = self._nkp @ err - self.gains.kd @ vel + tau_g
        self._int["pose_error_norm"] = math.sqrt(float(err @ err))
        self._int["gravity_torque_norm"] = math.sqrt(float(tau_g @ tau_g))
        if self.qp is None:
            return np.clip(tau_d, -w.torque_limits, w.torque_limits), None
        omega, w0 = wrench_map(ls, selector, self._ad)
        rows = WrenchRows(omega, w0, self._out_rows, self._out_bound, self._row_names)
        res, wf = self.qp.solve_wrench(tau_d, rows)
        self._cop_margins(wf)
        return res.tau, res

    def _output_buffers(self, na: int) -> tuple[np.ndarray, ...]:
        """The output-QP kernel's buffers for ``na`` actuated joints: the work arrays
        reused across ticks (violations, ``OH``, ``P6``, ``A6``), then fresh arrays for
        what leaves the tick (``τ_d``, the wrench map ``Ω``, ``w0``, ``w_d``)."""
        ws = self._out_ws
        if ws is None or ws[1].shape[1] != na:
            ws = self._out_ws = (np.empty(10), np.empty((6, na)), np.empty((6, 6)), np.empty((10, 6)))
        return (*ws, np.empty(na), np.empty((6, na)), np.empty(6), np.empty(6))

    def _torques_compiled(self, ls: DynamicsState, a: FloatArray) -> tuple[FloatArray, OutputQPResult | None]:
        """:meth:`_torques_fast` with its arithmetic in the compiled kernels (numba):
        with the output QP and contiguous joints one call,
        :func:`~._kernels.base_tick_into` (gravity, pose error, output preparation;
        the internal-wrench QP, when the gravity torques need it, between two calls)."""
        if self.gains is not self._gains_for:
            self._nkp = -self.gains.kp
            self._kd = np.ascontiguousarray(self.gains.kd)
            self._gains_for = self.gains
        # the state's quantities first, while its MuJoCo data is fresh in the cache
        Yt = ls.mass_solve_rows(ls.jc)
        q_des = self._desired_joints(a)
        self._q_des = q_des
        ad = self._ad
        if not isinstance(ad, slice):  # excluded by the constructor (the kernels need contiguous dofs)
            raise InvalidValue("the compiled tick needs contiguous actuated dofs")
        corr_model = self.gravity.correction
        corr = self._zeros_nu if corr_model is None else corr_model.predict(ls.qpos[corr_model.qpos_index])
        qp = self.qp
        if qp is None or not isinstance(self._aq, slice):
            return self._torques_compiled_steps(ls, q_des, corr, Yt)
        grav = self.gravity
        gws = grav.compiled_workspace(ls)
        starts, H, g, A, b, tau_p, P, z, selector = gws
        na = ad.stop - ad.start
        viol, OH, P6, A6, tau_d, omega, w0, w_d = self._output_buffers(na)
        u_disp = self._zeros_0 if self._u_disp is None else self._u_disp
        g_ok, done, ee, gg, excess, six, ok, vv, vmax, pdisp = _kernels.base_tick_into(
            ls.mass_matrix,
            ls.bias,
            ls.jc,
            ls.jdot_v,
            grav._u_idx,
            ad.start,
            na,
            grav._rank,
            grav.weights,
            ls.sole_frames,
            starts,
            grav._cop_rows,
            grav._cop_bound,
            H,
            g,
            A,
            b,
            tau_p,
            P,
            z,
            selector,
            grav.support is not None,
            ls.qpos,
            self._aq.start,
            q_des,
            u_disp,
            self._q_ref_aq,
            ls.qvel,
            corr,
            self._nkp,
            self._kd,
            Yt,
            ls.passive,
            ls.bias,
            self._lim,
            self._out_rows,
            self._out_bound,
            qp._Hinv,
            tau_d,
            omega,
            w0,
            w_d,
            viol,
            OH,
            P6,
            A6,
        )
        if not g_ok:
            raise grav.factorization_error(ls)
        self._int["pose_error_norm"] = math.sqrt(ee)
        self._pose_displacement = pdisp  # of ls.qpos, a copy of the estimate's: compute() uses it
        if not done:  # the gravity torques need the internal-wrench QP: solve it, then prepare
            z = grav.support_qp(gws)
            bufs = (tau_d, omega, w0, w_d, viol, OH, P6, A6)
            gg, excess, six, ok, vv, vmax = self._output_prep_into(
                ls, qp, tau_p, P, z, corr, ls.qpos[self._aq] - q_des, ls.qvel[ad], Yt, selector, bufs
            )
        return self._finish_compiled(ls, qp, ok, gg, tau_d, omega, w0, w_d, viol, excess, six, OH, P6, A6, vv, vmax)

    def _torques_compiled_steps(
        self, ls: DynamicsState, q_des: FloatArray, corr: FloatArray, Yt: FloatArray
    ) -> tuple[FloatArray, OutputQPResult | None]:
        """:meth:`_torques_compiled` in separate calls (gravity, then the output
        preparation): without the output QP, or with non-contiguous joints."""
        w = self.world
        ad = self._ad
        assert isinstance(ad, slice)
        err = ls.qpos[self._aq] - q_des
        vel = ls.qvel[ad]
        tau_p, P, z, selector = self.gravity.solve_lean_compiled(ls)
        self._int["pose_error_norm"] = math.sqrt(float(err @ err))
        qp = self.qp
        if qp is None:
            tau_g = tau_p - P @ z + corr
            self._int["gravity_torque_norm"] = math.sqrt(float(tau_g @ tau_g))
            tau_d = self._nkp @ err - self._kd @ vel + tau_g
            return np.clip(tau_d, -w.torque_limits, w.torque_limits), None
        na = ad.stop - ad.start
        viol, OH, P6, A6, tau_d, omega, w0, w_d = self._output_buffers(na)
        bufs = (tau_d, omega, w0, w_d, viol, OH, P6, A6)
        gg, excess, six, ok, vv, vmax = self._output_prep_into(ls, qp, tau_p, P, z, corr, err, vel, Yt, selector, bufs)
        return self._finish_compiled(ls, qp, ok, gg, tau_d, omega, w0, w_d, viol, excess, six, OH, P6, A6, vv, vmax)

    def _output_prep_into(
        self,
        ls: DynamicsState,
        qp: OutputQP,
        tau_p: FloatArray,
        P: FloatArray,
        z: FloatArray,
        corr: FloatArray,
        err: FloatArray,
        vel: FloatArray,
        Yt: FloatArray,
        selector: FloatArray,
        bufs: tuple[FloatArray, ...],
    ) -> tuple[Any, ...]:
        """:func:`_kernels.output_prep_into` with this policy's gains, limits and output
        rows (``bufs``: ``tau_d, omega, w0, w_d, viol, OH, P6, A6``, written in place)."""
        ad = self._ad
        assert isinstance(ad, slice)
        return _kernels.output_prep_into(  # type: ignore[no-any-return]
            tau_p,
            P,
            z,
            corr,
            err,
            vel,
            self._nkp,
            self._kd,
            ls.jc,
            Yt,
            ls.passive,
            ls.bias,
            ls.jdot_v,
            selector,
            ad.start,
            ad.stop - ad.start,
            self._lim,
            self._out_rows,
            self._out_bound,
            qp._Hinv,
            *bufs,
        )

    def _finish_compiled(
        self,
        ls: DynamicsState,
        qp: OutputQP,
        ok: bool,
        gg: float,
        tau_d: FloatArray,
        omega: FloatArray,
        w0: FloatArray,
        w_d: FloatArray,
        viol: FloatArray,
        excess: float,
        six: bool,
        OH: FloatArray,
        P6: FloatArray,
        A6: FloatArray,
        viol_sq: float,
        viol_max: float,
    ) -> tuple[FloatArray, OutputQPResult]:
        """The output QP from the compiled preparation, and the predicted CoP margins."""
        if not ok:
            raise SimulationError(
                f"the constraint Jacobian is rank deficient at t={ls.time:.6g} s (Jc M⁻¹ Jcᵀ is singular)"
            )
        self._int["gravity_torque_norm"] = math.sqrt(gg)
        rows = WrenchRows(omega, w0, self._out_rows, self._out_bound, self._row_names)
        if six:
            res, wf = qp.solve_prepared(tau_d, rows, w_d, viol, excess, OH, P6, A6, viol_sq=viol_sq, viol_max=viol_max)
        else:
            res, wf = qp.solve_prepared(tau_d, rows, w_d, viol, excess, viol_sq=viol_sq, viol_max=viol_max)
        self._cop_margins(wf)
        return res.tau, res

    def _cop_margins(self, wf: FloatArray) -> None:
        """The predicted CoP margins (internals) from the soles' final wrench."""
        hx, hy = self.world.sole_half_size
        mx_l, my_l, fz_l, mx_r, my_r, fz_r = wf.tolist()
        # CoP in the sole frame (−m_y/f_z, m_x/f_z); −inf margin when the foot is unloaded
        self._int["cop_margin_pred.left"] = min(hx - abs(my_l / fz_l), hy - abs(mx_l / fz_l)) if fz_l > 0 else -math.inf
        self._int["cop_margin_pred.right"] = (
            min(hx - abs(my_r / fz_r), hy - abs(mx_r / fz_r)) if fz_r > 0 else -math.inf
        )

    def compute(self, state: EstimatedState) -> np.ndarray:
        a = self.command_at(state.time)
        self._int["command"] = float(a[0]) if a.size else 0.0
        self._pose_displacement = None
        try:
            st = self.dynamics.state(state.qpos, state.qvel, state.time, state.kinematics)
            self._last_state = st
            if not self._fast:
                tau, res, _ = self.torques(st, a)
            elif self._accelerate:
                tau, res = self._torques_compiled(st, a)
            else:
                tau, res = self._torques_fast(st, a)
        except (IPControlError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return self._fallback(f"{type(exc).__name__}: {exc}")
        pd = self._pose_displacement
        self._int["pose_displacement"] = self.pose_displacement(state.qpos[self._aq]) if pd is None else pd
        if res is not None:
            self._int["qp_status"] = _QP_STATUS[res.status]
            self._int["qp_active"] = float(res.n_active)
            self._int["qp_correction_norm"] = res.correction_norm
            if res.status == "fallback":
                self._fallbacks += 1
                self._int["fallbacks"] = float(self._fallbacks)
            elif res.status == "soft":
                self._soft_ticks += 1
        if not math.isfinite(tau.dot(tau)):
            return self._fallback("non-finite torques")
        self._last_tau = tau
        return tau

    def _fallback(self, why: str) -> np.ndarray:
        self._fallbacks += 1
        self._held_ticks += 1
        self._int["fallbacks"] = float(self._fallbacks)
        self._int["qp_status"] = _QP_STATUS["fallback"]
        if self._fallbacks <= 10 or self._fallbacks % 1000 == 0:
            log.warning("base policy fallback #%d (%s): holding the last good torques", self._fallbacks, why)
        return self._last_tau.copy()

    def internals(self) -> dict[str, float]:
        return dict(self._int)

    def faults(self) -> dict[str, int]:
        """Fault counts (:mod:`ipcontrol.faults`): ticks that held the last good
        torques, output-QP fallbacks, internal-wrench (CoP-constrained gravity) QP
        failures answered by the unconstrained solution, output QPs solved with soft
        CoP rows."""
        return {
            "base.torques_held": self._held_ticks,
            "base.output_qp_fallback": self._fallbacks - self._held_ticks,
            "base.output_qp_soft": self._soft_ticks,
            "base.gravity_qp_failure": self.gravity.support_failures,
        }

    def internal(self, key: str) -> float:
        """One value of :meth:`internals` (without copying the dictionary)."""
        return self._int[key]
