"""The Policy Mixing controller (thesis §4.3–4.4) with the model adaptations of §5.4.

Per tick: the dynamics state of the controller's model → the adapted model (inertia
modification, RHS offset, contact-force integrator; CoM offset, linear CoM error
model, Kalman filter) → each sub-policy's rows → one solve over x = [q̈, λ, τ]
(``qr`` or ``qp``) → torques.  The first ``start.settle_s`` seconds run the stance PD
controller (the thesis starts from an initial stance controller) while the at-rest
offsets are measured; then the mixer takes over.  A failed or non-finite solve
falls back to the stance PD torques and is counted (``ctrl.fallbacks``).

Its options are :class:`~ipcontrol.policies.mixing.options.MixingOptions`; the
recorded internals are in :mod:`ipcontrol.policies.mixing.record`, the pose and plank
geometry in :mod:`ipcontrol.policies.mixing.geometry`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol._compiled import all_finite
from ipcontrol.adaptation import (
    ContactForceIntegrator,
    InertiaModification,
    LinearCoMErrorModel,
    RHSOffset,
    tune_kalman_response,
)
from ipcontrol.adaptation.names import ADAPTATIONS
from ipcontrol.adaptation.simplified import CoMOffset
from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidValue, IPControlError
from ipcontrol.estimation.kinematic import EstimatedState, KinematicEstimator
from ipcontrol.faults import FaultLog
from ipcontrol.options import from_dict
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.mixing.geometry import com_shift_pose, has_joint, plank_pivot_and_inertia
from ipcontrol.policies.mixing.jdot import jdot_v_finite_difference
from ipcontrol.policies.mixing.options import MixingOptions
from ipcontrol.policies.mixing.plank import PlankHandling
from ipcontrol.policies.mixing.posture import BodyPosture, mirror_map
from ipcontrol.policies.mixing.problem import FootInequalities, Layout, MixingProblem, dynamics_rows
from ipcontrol.policies.mixing.record import INTERNAL_KEYS, record_tick
from ipcontrol.policies.mixing.servo import UpperBodyServo, lower_body_joints
from ipcontrol.policies.mixing.solve import MixingSolution, QPSolver, solve_qr
from ipcontrol.policies.mixing.start import external_force_hold_torques
from ipcontrol.policies.mixing.subpolicies import (
    SIDES,
    BoardMotion,
    LumpedMassBalance,
    MixingTick,
    StaticContactLoad,
    joint_indices,
)
from ipcontrol.policies.pd import JointPDController
from ipcontrol.world.props import SEESAW_HALF_RANGE_RAD
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]


STOP_REST_WINDOW_RAD = 0.004
"""A plank resting on a stop stays on it within this of the stop [rad] (``stop_engage_hold``)."""


class MixingController(PlankHandling):
    """Policy Mixing control (§4.3–4.4) with model adaptation (§5.4).

    Args:
        world: the controller's model instance.
        options: see :class:`MixingOptions` (the joint names it gives are checked
            against ``world``).
        control_dt: control period [s].

    Raises:
        InvalidChoice: a joint of ``posture.joints`` or ``sensing.joint_zero_offsets``
            that ``world`` does not actuate.
    """

    name = "mixing"

    def __init__(self, world: World, options: MixingOptions | None = None, control_dt: float = 0.001) -> None:
        self.world = world
        self._tau_lo = -world.torque_limits  # the lower torque bounds, negated once
        self.options = o = options if options is not None else MixingOptions()
        joint_indices(world, o.posture.joints)
        joint_indices(world, list(o.sensing.joint_zero_offsets))
        self.dt = control_dt
        self.dynamics = DynamicsModel(world)
        self.stance_pd = JointPDController(world)
        self.enabled = {a: a not in o.adaptation.disable for a in ADAPTATIONS}
        m = world.model
        self.act_dofs = np.asarray(world.actuated_dofs, dtype=int)
        humanoid = [d for d in range(m.nv) if m.body_rootid[m.dof_bodyid[d]] == world.root_body]
        self.humanoid_dofs = np.array(humanoid, dtype=int)
        self.board_dof = (
            int(m.jnt_dofadr[m.joint("board_tilt").id]) if world.task == "seesaw" and has_joint(m, "board_tilt") else -1
        )
        # the plank's end stop: the hinge limit (ideal plant) or the floor under its end
        # (contact plant, whose hinge range is wider), whichever comes first
        self.board_limit = (
            min(float(m.jnt_range[m.joint("board_tilt").id][1]), SEESAW_HALF_RANGE_RAD)
            if self.board_dof >= 0
            else math.inf
        )
        self.board_qadr = int(m.jnt_qposadr[m.joint("board_tilt").id]) if self.board_dof >= 0 else -1
        self.nc_feet = self.dynamics.constraints.n
        self.layout = Layout(m.nv, self.nc_feet + (1 if self.board_dof >= 0 else 0), m.nu)
        self.foot_cols = dict(self.dynamics.constraints.foot_rows)
        # S a selection of dofs (joint motors): the dynamics row of each torque, handed
        # to the solvers with every problem (they need not re-detect it per tick)
        S = np.asarray(self.dynamics.actuation)
        nz = S != 0.0
        self._torque_rows: NDArray[np.intp] | None = None
        self._row_index: tuple[Layout, NDArray[np.intp], NDArray[np.intp]] | None = None
        G0, h0 = np.zeros((0, self.layout.n)), np.zeros(0)
        G0.flags.writeable = h0.flags.writeable = False
        self._no_inequalities = (G0, h0)  # QR mode: no G x <= h (empty, shared, read-only)
        if np.all(nz.sum(axis=0) == 1) and np.all(nz.sum(axis=1) <= 1):
            rows = np.argmax(nz, axis=0).astype(np.intp)
            if np.all(S[rows, np.arange(S.shape[1])] == 1.0):
                self._torque_rows = rows
        self.rhs = RHSOffset(m.nv, self.humanoid_dofs)
        self.inertia = InertiaModification(
            o.adaptation.inertia_offset if self.enabled["inertia_offset"] else 0.0,
            o.adaptation.offdiag_scale if self.enabled["offdiag_scale"] else 1.0,
            self.act_dofs,
        )
        self.integrator = ContactForceIntegrator(o.adaptation.contact_gain, dofs=self.humanoid_dofs)
        self.com_offset = CoMOffset()
        if o.adaptation.com_error_model is not None and self.enabled["com_error_model"]:
            E = np.array(o.adaptation.com_error_model, dtype=float)
            if E.shape != (3, 2) or not np.all(np.isfinite(E)):
                raise InvalidValue(
                    f"com_error_model must be [[e11, e12], [e21, e22], [b1, b2]], got {o.adaptation.com_error_model!r}"
                )
            self.com_model = LinearCoMErrorModel(E[:2], E[2])
        else:
            self.com_model = LinearCoMErrorModel.identity()
        stance = self.dynamics.state(world.stance_qpos(), np.zeros(m.nv))
        self.kalman = tune_kalman_response(
            control_dt, float(stance.com[2] - stance.support_plane[0][2]), o.adaptation.kalman_response_s
        )
        self.qp = QPSolver(method=o.solve.qp_method)
        # the QP mode's G x <= h, its per-controller constants built once
        self._foot_inequalities = FootInequalities(
            self.layout, self.foot_cols, self.world.sole_half_size, torque_limits=self.world.torque_limits
        )
        self.mirror = mirror_map(world)
        self._estimator = KinematicEstimator(world) if o.sensing.joint_zero_offsets else None
        self._offsets = np.zeros(m.nu)
        for name, v in o.sensing.joint_zero_offsets.items():
            self._offsets[list(world.actuated_joints).index(name)] = v
        self._est = EstimatedState(0.0, np.zeros(m.nq), np.zeros(m.nv), None)
        w = dataclasses.asdict(o.weights)
        self.pivot_x, self.plank_inertia = plank_pivot_and_inertia(world) if self.board_dof >= 0 else (0.0, 0.0)
        weight_n = float(np.linalg.norm(stance.gravity)) * float(stance.humanoid_mass)
        self.balance = LumpedMassBalance(
            w["balance"],
            o.balance.mode,
            o.balance.kp,
            o.balance.kd,
            o.balance.support_margin_m,
            target=self._com_target,
            plank_gain=self.plank_inertia / weight_n,
            plank_damping=o.seesaw.transit.damping,
            pivot_x=self.pivot_x,
            pivot_margin=o.seesaw.transit.pivot_margin_m,
            transit_margin=o.seesaw.transit.margin_m,
            transit_kp=o.seesaw.transit.kp,
            transit_kd=o.seesaw.transit.kd,
            transit_overshoot=o.seesaw.transit.overshoot_rad,
            plank_limit=self.board_limit if self.board_dof >= 0 else 0.0,
            land_blend=o.seesaw.transit.land_blend_s,
            land_blend_min_free=o.seesaw.transit.land_blend_min_free_s,
            land_rate=o.seesaw.transit.land_rate_rad_s,
            capture_gain=o.seesaw.transit.capture_gain,
            capture_margin=o.seesaw.transit.capture_margin_m,
            orientation_scale=o.balance.orientation_weight / max(w["balance"], 1e-9) if w["balance"] > 0 else 0.0,
            root_dof=int(m.jnt_dofadr[m.joint("root").id]),
            root_qadr=int(m.jnt_qposadr[m.joint("root").id]),
        )
        ref = o.posture.reference if o.posture.reference != "auto" else ("mirror" if self.board_dof >= 0 else "fixed")
        servo = o.posture.upper_body == "servo"
        joints = joint_indices(world, o.posture.joints if o.posture.joints or not servo else lower_body_joints(world))
        self.posture = BodyPosture(
            w["posture"],
            joints,
            np.full(len(joints), o.posture.kp),
            np.full(len(joints), o.posture.kd),
            o.posture.mode,
            ref,
            world.stance_joint_angles(),
            0.0,
            self.mirror,
            self.act_dofs,
            follow_rate=o.posture.follow_rate,
            board_dof=self.board_dof,
        )
        self.contact = StaticContactLoad(
            w["contact"],
            o.contact.axis,
            o.contact.mode,
            o.contact.value,
            share=o.contact.share,
            cop=lambda: self.balance.last_cop_des,
            loads=self._foot_loads,
        )
        self.board = BoardMotion(
            w["board"],
            o.seesaw.plank.kp,
            o.seesaw.plank.kd,
            board_dof=self.board_dof,
            limit=self.board_limit if self.board_dof >= 0 else 0.0,
            pivot_x=self.pivot_x,
            cop=(
                lambda: (
                    float(self.balance.last_cop_des[0])
                    + self._plank_ext * self.balance.plank_gain / max(self.plank_inertia, 1e-9)
                )
            )
            if o.seesaw.plank.mode == "cop"
            else None,
            plank_gain=self.balance.plank_gain,
        )
        self.policies: tuple[Any, ...] = (self.balance, self.posture, self.contact, self.board)
        # §6.1.1: the upper body on the stance PD servo, its torques given to the solve
        self.servo = UpperBodyServo.for_world(world, self.stance_pd, o.posture.servo_weight) if servo else None
        if self.servo is not None:
            self.policies = (*self.policies, self.servo)
        self._switched = False
        self._tipped_at: tuple[float, float] | None = None
        self._plank_ext = 0.0
        self._plank_rate_prev: float | None = None
        self._held = False
        self._held_x: float | None = None
        self._force_mean: FloatArray | None = None
        self._hand = 0.0
        self._hand_rate_prev: float | None = None
        self._last_target_x = 0.0
        self._free_until = -math.inf
        self._tau_prev: FloatArray | None = None
        self._com0 = np.zeros(2)
        self._last: MixingSolution | None = None
        self._loads = (1.0, 1.0)  # the feet's normal forces of the last solve [N] (contact.share)
        self._last_problem: MixingProblem | None = None
        self._fallbacks = 0
        self.fault_log = FaultLog("mixing controller")
        """Held torques and clipped ticks (:meth:`faults`; QP fallbacks: ``_fallbacks``)."""
        self._stop = 0.0
        self._engage_since: float | None = None  # since when the plank meets the stop's engage rule [s]
        self._internals = dict.fromkeys(INTERNAL_KEYS, 0.0)
        names = list(world.actuated_joints)
        left = world.robot.legs["left"]  # reported by role: left_ankle_pitch, left_ankle_roll
        roles = {f"left_{r}": left[r] for r in ("ankle_pitch", "ankle_roll")}
        self._report_joints = {k: names.index(n) for k, n in roles.items() if n in names}
        self.com_error = np.zeros(2)
        """An error added to the model's CoM (``TrialConfig.com_offset_m``), world x, y [m]."""
        self.umbilical_n = 0.0
        """The trial's umbilical, a lateral force at the pelvis (``TrialConfig.umbilical_n``) [N]:
        read only by the stance phase with ``start.hold_umbilical``."""
        self._pelvis = world.body_id("pelvis")

    @classmethod
    def from_context(cls, context: ControllerContext) -> MixingController:
        """The controller on ``context.world`` (the controller's whole model: the
        mixing controller builds no models of a loop) with ``context.options`` (its
        :class:`MixingOptions`), or the options read from
        ``context.config.controller_options`` when the context carries none.

        Raises:
            InvalidOption: an unknown key or a bad value (named, with what is valid).
        """
        options = context.options
        if not isinstance(options, MixingOptions):
            options = from_dict(MixingOptions, context.config.controller_options)
        ctrl = cls(context.world, options, context.config.control_dt)
        ctrl.com_error = np.asarray(context.com_offset, dtype=float)[:2].copy()  # the trial's CoM model error
        ctrl.umbilical_n = float(context.config.umbilical_n)
        return ctrl

    # ------------------------------------------------------------------ helpers
    def _observed_lambda(self, state: EstimatedState, dyn: DynamicsState) -> FloatArray | None:
        meas = state.measurement
        if meas is None:
            return None
        lam = np.zeros(self.layout.nc)
        for i, side in enumerate(SIDES):
            R = dyn.sole_mat[side]
            cols = self.foot_cols[side]
            lam[cols.start : cols.start + 3] = R @ meas.foot_force[i]
            lam[cols.start + 3 : cols.stop] = R @ meas.foot_moment[i]
        return lam

    def _state(self, state: EstimatedState) -> EstimatedState:
        if self._estimator is None or state.measurement is None:
            return state
        meas = dataclasses.replace(state.measurement, joint_pos=state.measurement.joint_pos + self._offsets)
        return self._estimator.estimate(meas, self._est)

    # ------------------------------------------------------------------ the tick
    def compute(self, state: EstimatedState) -> np.ndarray:
        state = self._state(state)
        if not math.isfinite(float(state.qpos @ state.qpos + state.qvel @ state.qvel)):
            # the fault policy (ipcontrol.faults): hold the last torques, skip every update
            self.fault_log.record("mixing.torques_held", "non-finite state estimate")
            return self._tau_prev.copy() if self._tau_prev is not None else np.zeros(self.world.nu)
        o = self.options
        # on the estimator's kinematics of this tick when it has them (the same values:
        # DynamicsModel.state runs only the remaining stages there)
        dyn = self.dynamics.state(state.qpos, state.qvel, state.time, state.kinematics)
        lam_obs = self._observed_lambda(state, dyn)
        board = float(state.qpos[self.board_qadr]) if self.board_qadr >= 0 else 0.0
        com_model = self.com_model.apply(dyn.com[:2] + self.com_error)
        if state.time < o.start.settle_s:
            tau = self._stance_torques(state, dyn)
            if state.time >= 0.5 * o.start.settle_s:
                tau_obs = state.measurement.joint_torque if state.measurement is not None else tau
                lam = lam_obs[: self.nc_feet] if lam_obs is not None else dyn.forward(tau).lam
                self.rhs.add_sample(dyn, tau_obs, lam)
                cop = dyn.center_of_pressure(lam)
                if all_finite(cop):
                    self.com_offset.add_sample(com_model, cop[:2])
            self._internals["phase"] = 0.0
            self._tau_prev = np.asarray(tau, dtype=float).copy()
            return tau
        if not self._switched:
            self._switch(state, dyn, board)
        e_com = self.com_offset.offset if self.enabled["com_offset"] else np.zeros(2)
        com_xy = com_model + e_com
        com_vel = dyn.com_vel[:2].copy()
        cop_obs = dyn.center_of_pressure(lam_obs[: self.nc_feet]) if lam_obs is not None else None
        if cop_obs is not None and lam_obs is not None and o.adaptation.kalman_dynamic_cop_s > 0:
            cop_obs = cop_obs.copy()
            cop_obs[:2] += self._dynamic_cop(dyn, lam_obs)
        if self.enabled["com_kalman"] and cop_obs is not None and all_finite(cop_obs):
            if self.board_dof >= 0 and o.seesaw.plank.kalman_hold and not self._stop:
                # plank off its stops: the CoP is steering the plank, not following the
                # CoM, so it is no observation of the CoM; hold the model-error estimate
                err = self.kalman.error
                self.kalman.reset(com_xy, com_vel, err)
            else:
                self.kalman.update(com_xy, com_vel, cop_obs[:2])
            com_xy, com_vel = self.kalman.com, self.kalman.com_vel
        if self.enabled["contact_integrator"] and lam_obs is not None and self._last is not None:
            lam_exp = self._last.lam.copy()
            obs = lam_obs.copy()
            obs[self.nc_feet :] = lam_exp[self.nc_feet :]
            self.integrator.update(obs, lam_exp)
        self._update_plank_observer(state)
        self._update_hand(state, dyn, lam_obs)
        problem = self.build_problem(dyn, state, com_xy, com_vel, board)
        try:
            sol = self._solve(problem)
            if (
                o.seesaw.plank.stop_release == "model"
                and self._stop
                and not self._held
                and sol.lam[-1] * -math.copysign(1.0, board) < 0
            ):
                # the end stop would have to pull the plank: it leaves the stop
                problem = self.build_problem(dyn, state, com_xy, com_vel, board, stop=False)
                sol = self._solve(problem)
            tau = sol.tau if self.servo is None else self.servo.apply(sol.tau)
            if not all_finite(tau):
                raise FloatingPointError("non-finite torques")
            self._last = sol
            if o.contact.share != "none":
                n_l, n_r = (float(dyn.sole_mat[sd][:, 2] @ sol.lam[self.foot_cols[sd]][:3]) for sd in SIDES)
                self._loads = (n_l, n_r)
        except (IPControlError, FloatingPointError, np.linalg.LinAlgError) as exc:
            self._fallbacks += 1
            self.fault_log.record("mixing.qp_fallback", f"stance PD torques: {type(exc).__name__}: {exc}")
            tau = self.stance_pd.compute(state)
            sol = None
        self._last_problem = problem
        if o.start.blend_s > 0 and state.time < o.start.settle_s + o.start.blend_s:
            beta = (state.time - o.start.settle_s) / o.start.blend_s
            tau = beta * tau + (1 - beta) * self._stance_torques(state, dyn)
        if (np.abs(tau) > self.world.torque_limits).any():
            self.fault_log.record("mixing.torques_clipped", "a torque beyond its limit, clipped")
        # np.clip's values (the limits are nonzero), without its overhead
        tau = np.minimum(np.maximum(tau, self._tau_lo), self.world.torque_limits)
        if o.solve.torque_slew_nm_per_s > 0 and self._tau_prev is not None:
            step = o.solve.torque_slew_nm_per_s * self.dt
            tau = self._tau_prev + np.clip(tau - self._tau_prev, -step, step)
        self._tau_prev = tau.copy()
        record_tick(self, dyn, sol, com_xy, board)
        return tau

    def _foot_loads(self) -> tuple[float, float]:
        """The feet's normal forces of the last solve [N] (``contact.share``; the
        weight shared equally before the first)."""
        return self._loads

    def _stance_torques(self, state: EstimatedState, dyn: DynamicsState) -> FloatArray:
        """The stance PD's torques, plus those that hold the umbilical with
        ``start.hold_umbilical`` (:mod:`ipcontrol.policies.mixing.start`)."""
        tau = np.asarray(self.stance_pd.compute(state), dtype=float)
        if self.options.start.hold_umbilical and self.umbilical_n:
            force = np.array([self.umbilical_n, 0.0, 0.0])
            tau = tau + external_force_hold_torques(dyn, self.stance_pd.unactuated, self._pelvis, force)
        return tau

    def _dynamic_cop(self, dyn: DynamicsState, lam_obs: FloatArray) -> FloatArray:
        """``adaptation.kalman_dynamic_cop_s``: the part of CoM - CoP that the CoM's acceleration
        makes (linear inverted pendulum: x = p + h ẍ / g = p + h ΔF_xy / F_z), from the
        measured foot forces minus their slow mean (the umbilical's static share
        stays in the model-error estimate, as in §6.1.3) [m]."""
        f = np.zeros(3)
        for side in SIDES:
            c = self.foot_cols[side]
            f += lam_obs[c.start : c.start + 3]
        if self._force_mean is None:
            self._force_mean = f[:2].copy()
        self._force_mean += min(1.0, self.dt / self.options.adaptation.kalman_dynamic_cop_s) * (
            f[:2] - self._force_mean
        )
        if abs(f[2]) < 1.0:
            return np.zeros(2)
        h = float(dyn.com[2] - dyn.support_plane[0][2])
        return np.asarray(h * (f[:2] - self._force_mean) / f[2], dtype=float)

    def internals(self) -> dict[str, float]:
        return dict(self._internals)

    def faults(self) -> dict[str, int]:
        """Fault counts (:mod:`ipcontrol.faults`): QP fallbacks to the stance PD
        torques, ticks whose torques were clipped to the limits, ticks that held the
        last torques on a non-finite state."""
        return {
            "mixing.torques_held": 0,
            "mixing.torques_clipped": 0,
            "mixing.qp_fallback": 0,
            **self.fault_log.counts(),
        }

    @property
    def last_solution(self) -> MixingSolution | None:
        """The last successful solve (None before the mixer takes over)."""
        return self._last

    @property
    def last_problem(self) -> MixingProblem | None:
        return self._last_problem

    def _solve(self, problem: MixingProblem) -> MixingSolution:
        if self.options.solve.mode == "qp":
            return self.qp.solve(problem)
        return solve_qr(problem, self.options.solve.dynamics_weight)

    def _switch(self, state: EstimatedState, dyn: DynamicsState, board: float) -> None:
        self._switched = True
        self.posture.q_init = state.qpos[self.world.actuated_qpos].copy()
        self.posture.board_init = board
        com_xy = self.com_model.apply(dyn.com[:2] + self.com_error) + (
            self.com_offset.offset if self.enabled["com_offset"] else 0.0
        )
        self._com0 = com_xy.copy()
        self.kalman.reset(com_xy, dyn.com_vel[:2])
        qa = self.balance.root_qadr
        self.balance.orientation_ref = np.array(state.qpos[qa + 3 : qa + 7], dtype=float)
        if (
            self.posture.reference == "mirror"
            and self.options.seesaw.plank.posture_shift
            and abs(self.pivot_x - com_xy[0]) > 0.01
        ):
            try:
                shifted = com_shift_pose(self.world, state.qpos, self.pivot_x - float(com_xy[0]))
                self.posture.shift_pose = shifted[self.world.actuated_qpos]
            except InvalidValue:
                self.posture.shift_pose = None
            c0, span = float(com_xy[0]), self.pivot_x - float(com_xy[0])
            self.posture.shift = lambda tick: min(max(float((self.balance.last_com_des[0] - c0) / span), -0.5), 2.5)

    def adapted_bias(self, dyn: DynamicsState) -> FloatArray:
        """``c`` with the RHS offset and the contact-force integrator's correction."""
        c = np.array(dyn.bias)
        if self.board_dof >= 0 and self._plank_ext and not self._stop:
            c[self.board_dof] -= self._plank_ext
        if self.enabled["rhs_offset"]:
            c += self.rhs.correction
        if self.enabled["contact_integrator"]:
            lam_dim = np.zeros(self.layout.nc)
            if self.integrator.integral.shape == (self.layout.nc,):
                lam_dim = self.integrator.integral
            c += self._jc(dyn).T @ lam_dim
        return c

    def _jc(self, dyn: DynamicsState) -> FloatArray:
        if self.board_dof < 0:
            return dyn.jc
        cached = getattr(self, "_jc_cache", None)
        if cached is not None and cached[0] is dyn:  # the same state: built once per tick
            return cached[1]  # type: ignore[no-any-return]
        nc = dyn.jc.shape[0]
        jc = np.zeros((nc + 1, dyn.nv))
        jc[:nc] = dyn.jc
        jc[nc, self.board_dof] = 1.0
        jc.flags.writeable = False
        self._jc_cache = (dyn, jc)  # holds dyn, so its id is not reused while cached
        return jc

    def _dynamics_rows(self, dyn: DynamicsState, jc: FloatArray, jdot: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:func:`dynamics_rows` with the inertia offset and the adapted bias, written
        straight into the rows (S a selection, off-diagonal scale 1: the general
        path is ``InertiaModification.apply`` + ``dynamics_rows``)."""
        L = self.layout
        nv, r = L.nv, L.nv + L.nc
        idx = self._row_index
        if idx is None or idx[0] != L:
            n = r + L.nu
            act = self.inertia.dofs
            tr = np.asarray(self._torque_rows)
            idx = self._row_index = (L, act * n + act, tr * n + r + np.arange(L.nu))
        _, diag, tau = idx
        A = np.zeros((r, r + L.nu))
        A[:nv, :nv] = dyn.mass_matrix
        Af = A.reshape(-1)
        if self.inertia.diagonal_offset:
            Af[diag] += self.inertia.diagonal_offset
        np.negative(jc.T, out=A[:nv, nv:r])
        Af[tau] = -1.0
        A[nv:, :nv] = jc
        b = np.empty(r)
        np.subtract(dyn.passive, self.adapted_bias(dyn), out=b[:nv])
        nj = len(jdot)
        np.negative(jdot, out=b[nv : nv + nj])
        b[nv + nj :] = 0.0  # the plank's end-stop row (J̇·v = 0), when jdot lacks it
        return A, b

    def build_problem(
        self,
        dyn: DynamicsState,
        state: EstimatedState,
        com_xy: FloatArray,
        com_vel: FloatArray,
        board: float,
        stop: bool | None = None,
    ) -> MixingProblem:
        """The mixing problem at this tick (inspectable; :meth:`compute` solves it).

        On the seesaw the plank's end stop is one more constraint row, ``q̈_board = 0``,
        while the plank rests on it (``stop`` None: when it is within 4 mrad of its
        limit and not moving away), else ``λ_stop = 0``."""
        o = self.options
        L = self.layout
        jc = self._jc(dyn)
        if o.solve.jdot == "finite_difference":
            jdot = jdot_v_finite_difference(self.dynamics, dyn.qpos, dyn.qvel)
        else:
            jdot = dyn.jdot_v
        if self._torque_rows is not None and self.inertia.offdiag_scale == 1.0:
            A, b = self._dynamics_rows(dyn, jc, jdot)  # (the end-stop row's J̇·v = 0 written there)
        else:
            if self.board_dof >= 0:
                jdot = np.concatenate([jdot, [0.0]])
            M = self.inertia.apply(dyn.mass_matrix)
            A, b = dynamics_rows(L, M, self.adapted_bias(dyn), dyn.passive, dyn.actuation, jc, jdot)
        if self.board_dof >= 0:
            rate = float(state.qvel[self.board_dof])
            resting = o.seesaw.plank.stop_engage_hold and self._stop > 0
            window = STOP_REST_WINDOW_RAD if resting else o.seesaw.plank.stop_engage_window_rad
            at_stop = (
                abs(board) >= self.board_limit - window
                and rate * math.copysign(1.0, board) > -0.02
                and (abs(rate) < o.seesaw.plank.stop_engage_rate_rad_s or resting)
            )
            if at_stop and not resting and o.seesaw.plank.stop_engage_dwell_s > 0:
                # coming onto the stop: only once the engage condition has held a while
                if self._engage_since is None:
                    self._engage_since = state.time
                at_stop = state.time - self._engage_since >= o.seesaw.plank.stop_engage_dwell_s - 1e-9
            elif not at_stop:
                self._engage_since = None
            if stop is not None:
                at_stop = at_stop and stop
            at_stop = at_stop or self._held
            self._stop = 1.0 if at_stop else 0.0
            if not at_stop:  # the end stop carries no load: λ_stop = 0 instead of q̈_board = 0
                A[-1] = 0.0
                A[-1, L.lam.stop - 1] = 1.0
                b[-1] = 0.0
        plane = dyn.support_plane
        tick = MixingTick(
            state=dyn,
            layout=L,
            foot_cols=self.foot_cols,
            com_xy=np.asarray(com_xy, dtype=float),
            com_vel_xy=np.asarray(com_vel, dtype=float),
            com_height=float(dyn.com[2] - plane[0][2]),
            board_angle=board,
            time=state.time,
            joint_pos=state.qpos[self.world.actuated_qpos],
            joint_vel=state.qvel[self.world.actuated_dofs],
            board_rate=float(state.qvel[self.board_dof]) if self.board_dof >= 0 else 0.0,
            board_side=int(math.copysign(1.0, board)) if self._stop and not self._held else 0,
            board_held=self._held,
            support_plane=plane,
        )
        rows = tuple(p.rows(tick) for p in self.policies)
        if self.board_dof >= 0 and o.seesaw.plank.free_weights:
            if not self._stop:
                self._free_until = state.time + o.seesaw.plank.free_hold_s
            if state.time <= self._free_until:
                rows = tuple(
                    r._replace(weight=o.seesaw.plank.free_weights.get(r.name, r.weight) if r.weight > 0 else 0.0)
                    for r in rows
                )
        if o.solve.mode == "qp":
            G, h = self._foot_inequalities(dict(dyn.sole_mat))
        else:
            G, h = self._no_inequalities
        return MixingProblem(
            L, (A, b), (("dynamics", L.nv), ("constraints", L.nc)), rows, (G, h), torque_rows=self._torque_rows
        )
