"""The Policy Mixing controller (thesis §4.3–4.4) with the model adaptations of §5.4.

Per tick: the dynamics state of the controller's model → the adapted model (inertia
modification, RHS offset, contact-force integrator; CoM offset, linear CoM error
model, Kalman filter) → each sub-policy's rows → one solve over x = [q̈, λ, τ]
(``qr`` or ``qp``) → torques.  The first ``settle_s`` seconds run the stance PD
controller (the thesis starts from an initial stance controller) while the at-rest
offsets are measured; then the mixer takes over.  A failed or non-finite solve
falls back to the stance PD torques and is counted (``ctrl.fallbacks``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.adaptation import (
    ContactForceIntegrator,
    InertiaModification,
    LinearCoMErrorModel,
    RHSOffset,
    check_adaptation_names,
    tune_kalman_response,
)
from ipcontrol.adaptation.simplified import CoMOffset
from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue, IPControlError
from ipcontrol.estimation.kinematic import EstimatedState, KinematicEstimator
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.mixing.jdot import jdot_v_finite_difference
from ipcontrol.policies.mixing.lean_tick import MixingDynamics, TickDynamics
from ipcontrol.policies.mixing.problem import FootInequalities, Layout, MixingProblem, dynamics_rows
from ipcontrol.policies.mixing.solve import QP_METHODS, MixingSolution, QPSolver, check_mode, solve_qr
from ipcontrol.policies.mixing.subpolicies import (
    SIDES,
    BoardMotion,
    BodyPosture,
    LumpedMassBalance,
    MixingTick,
    StaticContactLoad,
    check_gain,
    check_weight,
    joint_indices,
    mirror_map,
)
from ipcontrol.policies.pd import JointPDController
from ipcontrol.world.props import SEESAW_HALF_RANGE_RAD
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

SUB_POLICIES: tuple[str, ...] = ("balance", "posture", "contact", "board")
"""Names of the sub-policies (keys of ``MixingOptions.weights``)."""
COM_TARGETS: tuple[str, ...] = ("hold", "shift")
"""``hold``: the CoM at the start; ``shift``: S1, moved slowly to its mirror image
about the pivot (x → -x), with hysteresis once the plank has tipped."""


@dataclass(frozen=True)
class MixingOptions:
    """Options of :class:`MixingController` (``controller_options`` keys).

    Attributes:
        solve_mode: ``qr`` (§4.3.3) or ``qp``.
        dynamics_weight: weight of the dynamics and constraint rows in ``qr``.
        weights: weight per sub-policy (:data:`SUB_POLICIES`), finite and >= 0.
        balance_mode: ``cop`` or ``load``.
        balance_kp, balance_kd: CoM feedback [1/s²], [1/s].
        support_margin_m: CoP kept this far inside the support box [m].
        posture_joints: joint names of the posture policy (None: all 34).
        posture_kp, posture_kd: [1/s²], [1/s] (acceleration mode) or N·m/rad (torque).
        posture_mode: ``acceleration`` or ``torque``.
        posture_reference: ``auto`` (mirror on the seesaw, else fixed), ``fixed``, ``mirror``.
        contact_axis, contact_mode, contact_value: the static contact load policy.
        settle_s: stance-PD phase at the start, when the at-rest offsets are measured [s].
        blend_s: after it, the torques blend linearly from the stance PD's to the mixer's [s].
        disable_adaptation: adaptation names switched off (:data:`ipcontrol.adaptation.ADAPTATIONS`).
        inertia_offset: diagonal inertia offset [kg·m²/rad] (thesis: 3).
        offdiag_scale: off-diagonal inertia scale in [0, 1].
        contact_gain: C_λ per tick (thesis: 0.01 to 0.001 at 1 kHz).
        kalman_response_s: response time of the Kalman model-error estimate [s].
        com_error_model: ``[[e11, e12], [e21, e22], [b1, b2]]`` fitted offline, or None (identity).
        com_target: :data:`COM_TARGETS`.
        com_shift_start_s, com_shift_duration_s: the S1 ramp [s].
        com_shift_to_m: S1 end point of the desired CoM x [m] (None: mirror of the start).
        hysteresis_m: extra desired-CoM shift once the plank has tipped (S1) [m].
        com_cross_speed_m_s, com_cross_offset_m, com_settle_s: S1 on the seesaw, see
            :meth:`MixingController._com_target` (speed 0: one smooth shift).
        jdot: ``analytic`` (DynamicsState.jdot_v) or ``finite_difference`` (§4.4.4).
        free_board_weights: weights that replace ``weights`` while the plank is off
            its stops (seesaw; empty: no change), and for ``free_board_hold_s`` [s]
            after it lands on one.
        board_kp, board_kd: the plank-motion row's gains [1/s²], [1/s] (seesaw).
        board_mode: the plank row's desired acceleration: ``pd`` (towards the stop on
            the CoM's side, ``board_kp``/``board_kd``) or ``cop`` (the acceleration the
            balance policy's desired CoP gives the plank, consistent with it).
        plank_damping: seesaw, plank off its stops: the balance policy's lateral CoP
            moves by ``-(I/W) · plank_damping · θ̇`` [1/s] (0: off).
        pivot_margin_m: seesaw, plank on the stop the desired CoM is on: the lateral
            CoP is kept this far on the stop's side of the pivot [m].
        transit_margin_m: seesaw, plank off its stops: the lateral CoP is kept this far
            on the side of the pivot the desired CoM is on [m] (without ``transit_kp``).
        transit_kp, transit_kd: seesaw, plank off its stops: the lateral CoP gives the
            plank a PD acceleration towards just past the stop the desired CoM is over
            [1/s²], [1/s] (0: the LIPM CoP with ``plank_damping`` instead).
        transit_overshoot_rad: how far past the stop that point is [rad] (it sets the
            landing speed, ≈ transit_kd · overshoot / e for a critically damped PD).
        posture_follow_rate: the mirrored posture reference's motion with the plank is
            fed forward (rate and, in acceleration mode, the plank's acceleration).
        kalman_hold_free_plank: seesaw: while the plank is off its stops the Kalman
            filter's model-error estimate is held (the CoP steers the plank then and
            is no observation of the CoM).
        land_blend_s: seesaw: after the plank lands, the lateral CoP is handed back
            from the transit plan to the CoM policy over this time [s].
        stop_release: seesaw: when the end-stop row is dropped: ``model`` (also as soon
            as the solved stop load would have to pull) or ``measured`` (only once the
            plank is seen to leave the stop: a plank held there by a hand stays a
            stop in the model).
        stop_engage_rate_rad_s: seesaw: the plank counts as resting on a stop only
            while slower than this [rad/s] (a plank coming down on it stays free, so the
            transit plan can slow it).
        land_rate_rad_s: seesaw: the transit plan brings the plank down on the stop
            at this rate over its last 0.03 rad (0: off).
        plank_observer_gain: seesaw: an online adaptation of the plank's row while it is
            off its stops: ``τ_ext += g · I (θ̈_measured - θ̈_planned)`` per tick, the
            external moment (a hand on the plank) the model lacks, added to the plank's
            row and to the plank row's desired acceleration (0: off; reset on a stop).
        orientation_weight: weight of the lumped-mass policy's key-body orientation
            rows (the pelvis, §4.4.1's θ): ``ω̇ = kp e - kd ω`` towards its orientation at
            the switch, 100 s⁻², 20 s⁻¹ [rad/s²] (0: no such rows).
        posture_shift: seesaw: the posture reference also follows the desired CoM
            (a pose with the CoM over the pivot, found by IK at the switch; see
            :class:`~ipcontrol.policies.mixing.subpolicies.BodyPosture`).
        torque_slew_nm_per_s: limit on each torque's rate of change [N·m/s] (0: none).
        hand_detect_nm: seesaw: the plank counts as *held* by an outside agent (a hand,
            §6.1.2 S2/S3) while the moment on it that neither the feet nor its own
            weight explain -- ``I θ̈ + c - f_p - (Jcᵀ λ_obs)_plank``, from the measured
            plank acceleration and foot loads, low-passed over ``hand_filter_s`` [s]
            -- exceeds this [N·m] (it is let go below half of it once the plank moves
            faster than ``hand_release_rate_rad_s`` [rad/s]; 0: off).  A held
            plank is a constraint in the model (``q̈_plank = 0``, its load the hand's
            moment), the balance policy's pivot rules are off and the desired CoM
            moves to the pivot at ``held_com_speed_m_s`` [m/s] (0: it does not; see
            ``_com_target``).
        capture_gain, capture_margin_m: seesaw, plank on the stop the desired CoM is
            on: the CoP also keeps the CoM's capture point ``capture_margin_m`` on the
            stop's side of the pivot rule's edge (``LumpedMassBalance``; 0: off).
        kalman_dynamic_cop_s: the Kalman filter's CoP observation is corrected by the
            CoM acceleration's share of CoM - CoP, from the measured foot forces minus
            their mean over this time constant [s] (0: off, the CoP as is).
        injected_joint_zero_offsets: a *simulated calibration error*: radians added to
            the named joints' encoder readings before the controller's own state
            estimate (the thesis's 0.02 rad ankle zero-offset, §6.1.3).
        fast: after the settle phase, compute each tick's dynamics on the lean path
            (:class:`~ipcontrol.policies.mixing.lean_tick.MixingDynamics`, the same
            values as :class:`DynamicsState` to rounding, ≈ 25 instead of ≈ 115 µs);
            False: the full :class:`DynamicsState` every tick (the reference).
        qp_method: how the ``qp`` mode solves (:data:`~ipcontrol.policies.mixing.solve.QP_METHODS`):
            ``equality_first`` (default: the equality-constrained optimum when it
            violates no inequality, else DAQP) or ``daqp`` (every tick, the reference).
    """

    solve_mode: str = "qr"
    dynamics_weight: float = 1e4
    weights: dict[str, float] = field(
        default_factory=lambda: {"balance": 30.0, "posture": 1.0, "contact": 3.0, "board": 10.0}
    )
    balance_mode: str = "cop"
    balance_kp: float = 12.0
    balance_kd: float = 6.0
    support_margin_m: float = 0.02
    posture_joints: tuple[str, ...] | None = None
    posture_kp: float = 100.0
    posture_kd: float = 20.0
    posture_mode: str = "acceleration"
    posture_reference: str = "auto"
    contact_axis: str = "x"
    contact_mode: str = "each"
    contact_value: float = 0.0
    settle_s: float = 0.2
    blend_s: float = 0.0
    disable_adaptation: tuple[str, ...] = ()
    inertia_offset: float = 3.0
    offdiag_scale: float = 1.0
    contact_gain: float = 0.002
    kalman_response_s: float = 0.5
    com_error_model: tuple[tuple[float, float], ...] | None = None
    com_target: str = "hold"
    com_shift_start_s: float = 1.0
    com_shift_duration_s: float = 6.0
    com_shift_to_m: float | None = None
    hysteresis_m: float = 0.02
    com_cross_speed_m_s: float = 0.0
    com_cross_offset_m: float = 0.003
    com_settle_s: float = 2.0
    jdot: str = "analytic"
    torque_slew_nm_per_s: float = 0.0
    board_kp: float = 4.0
    free_board_weights: dict[str, float] = field(default_factory=dict)
    free_board_hold_s: float = 0.3
    board_kd: float = 4.0
    plank_damping: float = 0.0
    board_mode: str = "pd"
    pivot_margin_m: float = 0.005
    transit_margin_m: float = 0.002
    transit_kp: float = 0.0
    transit_kd: float = 0.0
    transit_overshoot_rad: float = 0.02
    posture_follow_rate: bool = True
    posture_shift: bool = True
    kalman_hold_free_plank: bool = True
    land_blend_s: float = 0.3
    stop_release: str = "model"
    stop_engage_rate_rad_s: float = math.inf
    land_rate_rad_s: float = 0.0
    plank_observer_gain: float = 0.0
    orientation_weight: float = 0.0
    hand_detect_nm: float = 0.0
    hand_filter_s: float = 0.03
    held_com_speed_m_s: float = 0.0
    hand_release_rate_rad_s: float = 0.0
    held_com_margin_m: float = 0.01
    capture_gain: float = 0.0
    capture_margin_m: float = 0.01
    kalman_dynamic_cop_s: float = 0.0
    injected_joint_zero_offsets: dict[str, float] = field(default_factory=dict)
    fast: bool = True
    qp_method: str = "equality_first"

    def validate(self, world: World) -> MixingOptions:
        check_mode(self.solve_mode)
        if self.qp_method not in QP_METHODS:
            raise InvalidChoice("QP solve method", self.qp_method, QP_METHODS)
        check_gain("dynamics_weight", self.dynamics_weight)
        for name, w in (*self.weights.items(), *self.free_board_weights.items()):
            if name not in SUB_POLICIES:
                raise InvalidChoice("sub-policy", name, SUB_POLICIES)
            check_weight(name, w)
        for key in (
            "balance_kp",
            "balance_kd",
            "posture_kp",
            "posture_kd",
            "settle_s",
            "blend_s",
            "contact_gain",
            "hysteresis_m",
            "com_cross_speed_m_s",
            "com_cross_offset_m",
            "com_settle_s",
            "torque_slew_nm_per_s",
            "board_kp",
            "board_kd",
            "plank_damping",
            "pivot_margin_m",
            "transit_margin_m",
            "transit_kp",
            "transit_kd",
            "transit_overshoot_rad",
            "land_blend_s",
            "land_rate_rad_s",
            "plank_observer_gain",
            "hand_detect_nm",
            "hand_filter_s",
            "held_com_speed_m_s",
            "hand_release_rate_rad_s",
            "held_com_margin_m",
            "capture_gain",
            "capture_margin_m",
            "kalman_dynamic_cop_s",
            "orientation_weight",
        ):
            check_gain(key, getattr(self, key))
        if self.posture_reference not in ("auto", "fixed", "mirror"):
            raise InvalidChoice("posture reference", self.posture_reference, ("auto", "fixed", "mirror"))
        if self.com_target not in COM_TARGETS:
            raise InvalidChoice("com target", self.com_target, COM_TARGETS)
        if not self.stop_engage_rate_rad_s > 0:
            raise InvalidValue(f"stop_engage_rate_rad_s must be > 0, got {self.stop_engage_rate_rad_s!r}")
        if self.stop_release not in ("model", "measured"):
            raise InvalidChoice("stop release", self.stop_release, ("model", "measured"))
        if self.board_mode not in ("pd", "cop"):
            raise InvalidChoice("board mode", self.board_mode, ("pd", "cop"))
        if self.jdot not in ("analytic", "finite_difference"):
            raise InvalidChoice("jdot", self.jdot, ("analytic", "finite_difference"))
        check_adaptation_names(self.disable_adaptation)
        joint_indices(world, self.posture_joints)
        joint_indices(world, list(self.injected_joint_zero_offsets))
        for name, v in self.injected_joint_zero_offsets.items():
            if not math.isfinite(v) or abs(v) > 0.2:
                raise InvalidValue(f"injected zero offset of {name!r} must be finite and within ±0.2 rad, got {v!r}")
        if not math.isfinite(self.kalman_response_s) or not 0 < self.kalman_response_s <= 5:
            raise InvalidValue(f"kalman_response_s must be in (0, 5], got {self.kalman_response_s!r}")
        return self


class MixingController:
    """Policy Mixing control (§4.3–4.4) with model adaptation (§5.4).

    Args:
        world: the controller's model instance.
        options: see :class:`MixingOptions`.
        control_dt: control period [s].
    """

    name = "mixing"

    def __init__(self, world: World, options: MixingOptions | None = None, control_dt: float = 0.001) -> None:
        self.world = world
        self.options = (options or MixingOptions()).validate(world)
        o = self.options
        self.dt = control_dt
        self.dynamics = DynamicsModel(world)
        self.lean = MixingDynamics(self.dynamics) if o.fast else None
        self.stance_pd = JointPDController(world)
        self.enabled = {a: a not in o.disable_adaptation for a in _all_adaptations()}
        m = world.model
        self.act_dofs = np.asarray(world.actuated_dofs, dtype=int)
        humanoid = [d for d in range(m.nv) if m.body_rootid[m.dof_bodyid[d]] == m.body("pelvis").id]
        self.humanoid_dofs = np.array(humanoid, dtype=int)
        self.board_dof = (
            int(m.jnt_dofadr[m.joint("board_tilt").id])
            if world.task == "seesaw" and _has_joint(m, "board_tilt")
            else -1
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
            o.inertia_offset if self.enabled["inertia_offset"] else 0.0,
            o.offdiag_scale if self.enabled["offdiag_scale"] else 1.0,
            self.act_dofs,
        )
        self.integrator = ContactForceIntegrator(o.contact_gain, dofs=self.humanoid_dofs)
        self.com_offset = CoMOffset()
        if o.com_error_model is not None and self.enabled["com_error_model"]:
            E = np.array(o.com_error_model, dtype=float)
            if E.shape != (3, 2) or not np.all(np.isfinite(E)):
                raise InvalidValue(
                    f"com_error_model must be [[e11, e12], [e21, e22], [b1, b2]], got {o.com_error_model!r}"
                )
            self.com_model = LinearCoMErrorModel(E[:2], E[2])
        else:
            self.com_model = LinearCoMErrorModel.identity()
        stance = self.dynamics.state(world.stance_qpos(), np.zeros(m.nv))
        self.kalman = tune_kalman_response(
            control_dt, float(stance.com[2] - stance.support_plane[0][2]), o.kalman_response_s
        )
        self.qp = QPSolver(method=o.qp_method)
        # the QP mode's G x <= h, its per-controller constants built once
        self._foot_inequalities = FootInequalities(
            self.layout, self.foot_cols, self.world.sole_half_size, torque_limits=self.world.torque_limits
        )
        self.mirror = mirror_map(world)
        self._estimator = KinematicEstimator(world) if o.injected_joint_zero_offsets else None
        self._offsets = np.zeros(m.nu)
        for name, v in o.injected_joint_zero_offsets.items():
            self._offsets[list(world.actuated_joints).index(name)] = v
        self._est = EstimatedState(0.0, np.zeros(m.nq), np.zeros(m.nv), None)
        w = dict({"balance": 30.0, "posture": 1.0, "contact": 3.0, "board": 10.0})
        w.update(o.weights)
        self.pivot_x, self.plank_inertia = _plank_pivot_and_inertia(world) if self.board_dof >= 0 else (0.0, 0.0)
        weight_n = float(np.linalg.norm(stance.gravity)) * float(stance.humanoid_mass)
        self.balance = LumpedMassBalance(
            w["balance"],
            o.balance_mode,
            o.balance_kp,
            o.balance_kd,
            o.support_margin_m,
            target=self._com_target,
            plank_gain=self.plank_inertia / weight_n,
            plank_damping=o.plank_damping,
            pivot_x=self.pivot_x,
            pivot_margin=o.pivot_margin_m,
            transit_margin=o.transit_margin_m,
            transit_kp=o.transit_kp,
            transit_kd=o.transit_kd,
            transit_overshoot=o.transit_overshoot_rad,
            plank_limit=self.board_limit if self.board_dof >= 0 else 0.0,
            land_blend=o.land_blend_s,
            land_rate=o.land_rate_rad_s,
            capture_gain=o.capture_gain,
            capture_margin=o.capture_margin_m,
            orientation_scale=o.orientation_weight / max(w["balance"], 1e-9) if w["balance"] > 0 else 0.0,
            root_dof=int(m.jnt_dofadr[m.joint("root").id]),
            root_qadr=int(m.jnt_qposadr[m.joint("root").id]),
        )
        ref = o.posture_reference if o.posture_reference != "auto" else ("mirror" if self.board_dof >= 0 else "fixed")
        joints = joint_indices(world, o.posture_joints)
        self.posture = BodyPosture(
            w["posture"],
            joints,
            np.full(len(joints), o.posture_kp),
            np.full(len(joints), o.posture_kd),
            o.posture_mode,
            ref,
            world.stance_joint_angles(),
            0.0,
            self.mirror,
            self.act_dofs,
            follow_rate=o.posture_follow_rate,
            board_dof=self.board_dof,
        )
        self.contact = StaticContactLoad(w["contact"], o.contact_axis, o.contact_mode, o.contact_value)
        self.board = BoardMotion(
            w["board"],
            o.board_kp,
            o.board_kd,
            board_dof=self.board_dof,
            limit=self.board_limit if self.board_dof >= 0 else 0.0,
            pivot_x=self.pivot_x,
            cop=(
                lambda: (
                    float(self.balance.last_cop_des[0])
                    + self._plank_ext * self.balance.plank_gain / max(self.plank_inertia, 1e-9)
                )
            )
            if o.board_mode == "cop"
            else None,
            plank_gain=self.balance.plank_gain,
        )
        self.policies = (self.balance, self.posture, self.contact, self.board)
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
        self._last_problem: MixingProblem | None = None
        self._fallbacks = 0
        self._stop = 0.0
        self._internals = dict.fromkeys(_INTERNAL_KEYS, 0.0)
        names = list(world.actuated_joints)
        self._report_joints = {n: names.index(n) for n in ("left_ankle_pitch", "left_ankle_roll") if n in names}

    @classmethod
    def from_context(cls, context: ControllerContext) -> MixingController:
        opts = dict(context.config.controller_options)
        valid = tuple(f.name for f in dataclasses.fields(MixingOptions))
        for key in opts:
            if key not in valid:
                raise InvalidChoice("mixing controller option", key, valid)
        for key in ("disable_adaptation", "posture_joints"):
            if key in opts and opts[key] is not None:
                opts[key] = tuple(opts[key])
        if "com_error_model" in opts and opts["com_error_model"] is not None:
            opts["com_error_model"] = tuple(tuple(r) for r in opts["com_error_model"])
        return cls(context.world, MixingOptions(**opts), context.config.control_dt)

    # ------------------------------------------------------------------ helpers
    def _com_target(self, tick: MixingTick) -> FloatArray:
        """The desired CoM of :meth:`_com_target_nominal`; while a hand holds the plank
        (``hand_detect_nm``) it moves towards the pivot, to ``held_com_margin_m`` on its
        side of it, at ``held_com_speed_m_s`` (a plank let go there starts slowly; a
        little load stays on the hand, so that it is still seen) and afterwards back at
        ``com_cross_speed_m_s`` (or the same speed)."""
        target = self._com_target_nominal(tick)
        o = self.options
        if o.hand_detect_nm <= 0 or o.held_com_speed_m_s <= 0 or self.board_dof < 0:
            return target
        if self._held_x is None and not self._held:
            return target
        nominal = float(target[0])
        side = math.copysign(1.0, nominal - self.pivot_x)
        goal = self.pivot_x + side * min(o.held_com_margin_m, abs(nominal - self.pivot_x)) if self._held else nominal
        x = float(target[0]) if self._held_x is None else self._held_x
        speed = o.held_com_speed_m_s if self._held else (o.com_cross_speed_m_s or o.held_com_speed_m_s)
        x += float(np.clip(goal - x, -speed * self.dt, speed * self.dt))
        self._held_x = None if (not self._held and x == goal) else x
        return np.array([x, target[1]])

    def _com_target_nominal(self, tick: MixingTick) -> FloatArray:
        """The desired CoM.  ``shift`` (S1) on the seesaw: (a) a smooth shift from the
        start to ``com_cross_offset_m`` short of the pivot over ``com_shift_duration_s``,
        arriving at rest; (b) then across the pivot at ``com_cross_speed_m_s`` until the
        plank has tipped (past half way to the other stop); (c) then a smooth shift to
        the end point plus the hysteresis over ``com_settle_s``.  The CoM has to reach
        the pivot slowly: its momentum there goes into the light plank.  Without a
        plank (or with ``com_cross_speed_m_s`` = 0) one smooth shift to the end."""
        o = self.options
        c0 = self._com0
        if o.com_target == "hold":
            return c0
        c1x = -c0[0] if o.com_shift_to_m is None else o.com_shift_to_m
        direction = math.copysign(1.0, c1x - c0[0]) if c1x != c0[0] else 0.0
        tipped = bool(direction) and tick.board_angle * direction > 0.5 * self.board_limit
        t = tick.time - o.com_shift_start_s
        if self.board_dof < 0 or o.com_cross_speed_m_s <= 0 or not direction:
            s = float(np.clip(t / max(o.com_shift_duration_s, 1e-9), 0.0, 1.0))
            x = c0[0] + (c1x - c0[0]) * s * s * (3 - 2 * s)
            if tipped:
                x += direction * o.hysteresis_m
            return np.array([x, c0[1]])
        if tipped and self._tipped_at is None:
            self._tipped_at = (tick.time, self._last_target_x)
        if self._tipped_at is not None:
            t_tip, x_tip = self._tipped_at
            s = float(np.clip((tick.time - t_tip) / max(o.com_settle_s, 1e-9), 0.0, 1.0))
            x = x_tip + (c1x + direction * o.hysteresis_m - x_tip) * s * s * (3 - 2 * s)
        else:
            xa = self.pivot_x - direction * o.com_cross_offset_m
            s = float(np.clip(t / max(o.com_shift_duration_s, 1e-9), 0.0, 1.0))
            x = c0[0] + (xa - c0[0]) * s * s * (3 - 2 * s)
            if t > o.com_shift_duration_s:
                x = xa + direction * o.com_cross_speed_m_s * (t - o.com_shift_duration_s)
                if (x - c1x) * direction > 0:
                    x = c1x
        self._last_target_x = x
        return np.array([x, c0[1]])

    def _observed_lambda(self, state: EstimatedState, dyn: TickDynamics) -> FloatArray | None:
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
        o = self.options
        dyn: TickDynamics
        if self.lean is not None and state.time >= o.settle_s:
            dyn = self.lean.state(state.qpos, state.qvel, state.time)
        else:
            dyn = self.dynamics.state(state.qpos, state.qvel, state.time)
        lam_obs = self._observed_lambda(state, dyn)
        board = float(state.qpos[self.board_qadr]) if self.board_qadr >= 0 else 0.0
        com_model = self.com_model.apply(dyn.com[:2])
        if state.time < o.settle_s:
            tau = self.stance_pd.compute(state)
            if state.time >= 0.5 * o.settle_s:
                tau_obs = state.measurement.joint_torque if state.measurement is not None else tau
                assert isinstance(dyn, DynamicsState)
                lam = lam_obs[: self.nc_feet] if lam_obs is not None else dyn.forward(tau).lam
                self.rhs.add_sample(dyn, tau_obs, lam)
                cop = dyn.center_of_pressure(lam)
                if np.all(np.isfinite(cop)):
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
        if cop_obs is not None and lam_obs is not None and o.kalman_dynamic_cop_s > 0:
            cop_obs = cop_obs.copy()
            cop_obs[:2] += self._dynamic_cop(dyn, lam_obs)
        if self.enabled["com_kalman"] and cop_obs is not None and np.all(np.isfinite(cop_obs)):
            if self.board_dof >= 0 and o.kalman_hold_free_plank and not self._stop:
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
                o.stop_release == "model"
                and self._stop
                and not self._held
                and sol.lam[-1] * -math.copysign(1.0, board) < 0
            ):
                # the end stop would have to pull the plank: it leaves the stop
                problem = self.build_problem(dyn, state, com_xy, com_vel, board, stop=False)
                sol = self._solve(problem)
            tau = sol.tau
            if not np.all(np.isfinite(tau)):
                raise FloatingPointError("non-finite torques")
            self._last = sol
        except (IPControlError, FloatingPointError, np.linalg.LinAlgError):
            self._fallbacks += 1
            tau = self.stance_pd.compute(state)
            sol = None
        self._last_problem = problem
        if o.blend_s > 0 and state.time < o.settle_s + o.blend_s:
            beta = (state.time - o.settle_s) / o.blend_s
            tau = beta * tau + (1 - beta) * self.stance_pd.compute(state)
        tau = np.clip(tau, -self.world.torque_limits, self.world.torque_limits)
        if o.torque_slew_nm_per_s > 0 and self._tau_prev is not None:
            step = o.torque_slew_nm_per_s * self.dt
            tau = self._tau_prev + np.clip(tau - self._tau_prev, -step, step)
        self._tau_prev = tau.copy()
        self._record(dyn, sol, com_xy, board)
        return tau

    def _update_plank_observer(self, state: EstimatedState) -> None:
        """The plank-moment observer (``plank_observer_gain``): while the plank is free,
        the measured plank acceleration minus the one the last solve planned, times the
        plank's inertia, integrated with the gain; zero while it rests on a stop."""
        gain = self.options.plank_observer_gain
        if self.board_dof < 0 or gain <= 0:
            return
        rate = float(state.qvel[self.board_dof])
        prev, self._plank_rate_prev = self._plank_rate_prev, rate
        if self._stop or prev is None or self._last is None:
            self._plank_ext = 0.0
            return
        measured = (rate - prev) / self.dt
        planned = float(self._last.qacc[self.board_dof])
        self._plank_ext += gain * self.plank_inertia * (measured - planned)
        self._plank_ext = float(np.clip(self._plank_ext, -200.0, 200.0))

    def _dynamic_cop(self, dyn: TickDynamics, lam_obs: FloatArray) -> FloatArray:
        """``kalman_dynamic_cop_s``: the part of CoM - CoP that the CoM's acceleration
        makes (linear inverted pendulum: x = p + h ẍ / g = p + h ΔF_xy / F_z), from the
        measured foot forces minus their slow mean (the umbilical's static share
        stays in the model-error estimate, as in §6.1.3) [m]."""
        f = np.zeros(3)
        for side in SIDES:
            c = self.foot_cols[side]
            f += lam_obs[c.start : c.start + 3]
        if self._force_mean is None:
            self._force_mean = f[:2].copy()
        self._force_mean += min(1.0, self.dt / self.options.kalman_dynamic_cop_s) * (f[:2] - self._force_mean)
        if abs(f[2]) < 1.0:
            return np.zeros(2)
        h = float(dyn.com[2] - dyn.support_plane[0][2])
        return np.asarray(h * (f[:2] - self._force_mean) / f[2], dtype=float)

    def _update_hand(self, state: EstimatedState, dyn: TickDynamics, lam_obs: FloatArray | None) -> None:
        """The held-plank detector (``hand_detect_nm``): the plank's equation of motion
        with the measured plank acceleration and foot loads leaves the moment of an
        outside agent (and, on a stop, the stop's, so it is judged only off the stops
        or while already held, when the model's constraint load is added back)."""
        o = self.options
        if self.board_dof < 0 or o.hand_detect_nm <= 0 or lam_obs is None:
            return
        b = self.board_dof
        rate = float(state.qvel[b])
        prev, self._hand_rate_prev = self._hand_rate_prev, rate
        if prev is None:
            return
        acc = (rate - prev) / self.dt
        lam = lam_obs.copy()
        lam[self.nc_feet :] = 0.0
        raw = float(dyn.mass_matrix[b, b]) * acc + float(dyn.bias[b] - dyn.passive[b])
        raw -= float(self._jc(dyn)[:, b] @ lam)
        board = float(state.qpos[self.board_qadr])
        on_stop = abs(board) >= self.board_limit - 0.004 and rate * math.copysign(1.0, board) > -0.02
        if on_stop:
            # the stop's load is not told apart from a hand's there; a plank held on
            # its stop is the stop's row in the model anyway
            raw, self._held = 0.0, False
        self._hand += min(1.0, self.dt / max(o.hand_filter_s, 1e-9)) * (raw - self._hand)
        if not self._held and abs(self._hand) > o.hand_detect_nm and not on_stop:
            self._held = True
        elif self._held and abs(self._hand) < 0.5 * o.hand_detect_nm and abs(rate) >= o.hand_release_rate_rad_s:
            # let go: nothing pushes and the plank moves (a plank at rest with no load on
            # the hand is the same as a held one)
            self._held = False

    def internals(self) -> dict[str, float]:
        return dict(self._internals)

    @property
    def last_solution(self) -> MixingSolution | None:
        """The last successful solve (None before the mixer takes over)."""
        return self._last

    @property
    def last_problem(self) -> MixingProblem | None:
        return self._last_problem

    def _solve(self, problem: MixingProblem) -> MixingSolution:
        if self.options.solve_mode == "qp":
            return self.qp.solve(problem)
        return solve_qr(problem, self.options.dynamics_weight)

    def _switch(self, state: EstimatedState, dyn: TickDynamics, board: float) -> None:
        self._switched = True
        self.posture.q_init = state.qpos[self.world.actuated_qpos].copy()
        self.posture.board_init = board
        com_xy = self.com_model.apply(dyn.com[:2]) + (self.com_offset.offset if self.enabled["com_offset"] else 0.0)
        self._com0 = com_xy.copy()
        self.kalman.reset(com_xy, dyn.com_vel[:2])
        qa = self.balance.root_qadr
        self.balance.orientation_ref = np.array(state.qpos[qa + 3 : qa + 7], dtype=float)
        if self.posture.reference == "mirror" and self.options.posture_shift and abs(self.pivot_x - com_xy[0]) > 0.01:
            try:
                shifted = com_shift_pose(self.world, state.qpos, self.pivot_x - float(com_xy[0]))
                self.posture.shift_pose = shifted[self.world.actuated_qpos]
            except InvalidValue:
                self.posture.shift_pose = None
            c0, span = float(com_xy[0]), self.pivot_x - float(com_xy[0])
            self.posture.shift = lambda tick: min(max(float((self.balance.last_com_des[0] - c0) / span), -0.5), 2.5)

    def adapted_bias(self, dyn: TickDynamics) -> FloatArray:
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

    def _jc(self, dyn: TickDynamics) -> FloatArray:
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

    def _dynamics_rows(self, dyn: TickDynamics, jc: FloatArray, jdot: FloatArray) -> tuple[FloatArray, FloatArray]:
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
        dyn: TickDynamics,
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
        if o.jdot == "finite_difference":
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
            at_stop = (
                abs(board) >= self.board_limit - 0.004
                and rate * math.copysign(1.0, board) > -0.02
                and abs(rate) < o.stop_engage_rate_rad_s
            )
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
        if self.board_dof >= 0 and o.free_board_weights:
            if not self._stop:
                self._free_until = state.time + o.free_board_hold_s
            if state.time <= self._free_until:
                rows = tuple(
                    r._replace(weight=o.free_board_weights.get(r.name, r.weight) if r.weight > 0 else 0.0) for r in rows
                )
        if o.solve_mode == "qp":
            G, h = self._foot_inequalities(dict(dyn.sole_mat))
        else:
            G, h = self._no_inequalities
        return MixingProblem(
            L, (A, b), (("dynamics", L.nv), ("constraints", L.nc)), rows, (G, h), torque_rows=self._torque_rows
        )

    def _record(self, dyn: TickDynamics, sol: MixingSolution | None, com_xy: FloatArray, board: float) -> None:
        r = self._internals
        r["phase"] = 1.0
        r["fallbacks"] = float(self._fallbacks)
        r["board_stop"] = self._stop
        r["pivot_rule"] = float(self.balance.last_pivot_rule)
        r["plank_ext"] = self._plank_ext
        r["hand"] = self._hand
        r["held"] = float(self._held)
        r["alpha"] = self.posture.last_alpha
        r["com_des.x"], r["com_des.y"] = (float(v) for v in self.balance.last_com_des[:2])
        r["com_est.x"], r["com_est.y"] = (float(v) for v in com_xy[:2])
        r["cop_des.x"], r["cop_des.y"] = (float(v) for v in self.balance.last_cop_des[:2])
        r["kf.error.x"], r["kf.error.y"] = (float(v) for v in self.kalman.error)
        r["rhs_offset.norm"] = float(np.linalg.norm(self.rhs.correction))
        r["lam_int.norm"] = float(np.linalg.norm(self.integrator.integral)) if self.integrator.integral.size else 0.0
        if sol is None:
            return
        r["dyn_residual"] = sol.dynamics_residual
        eb = sol.action_errors["balance"]
        if self.balance.mode == "cop":
            r["err.balance.x"], r["err.balance.y"] = float(eb[0]), float(eb[1])
        else:
            r["err.balance.x"], r["err.balance.y"] = float(eb[3]), float(eb[4])
        ep = sol.action_errors["posture"]
        jl = list(self.posture.joints)
        for name, j in self._report_joints.items():
            if j in jl:
                e = float(ep[jl.index(j)])
                r[f"err.posture.{name}"] = e
                dof = self.act_dofs[j]
                r[f"err.posture_torque.{name}"] = (
                    e * float(dyn.mass_matrix[dof, dof]) if self.posture.mode == "acceleration" else e
                )
        ec = sol.action_errors["contact"]
        r["err.contact.left"] = float(ec[0])


_INTERNAL_KEYS = (
    "phase",
    "fallbacks",
    "board_stop",
    "alpha",
    "com_des.x",
    "com_des.y",
    "com_est.x",
    "com_est.y",
    "cop_des.x",
    "cop_des.y",
    "kf.error.x",
    "kf.error.y",
    "rhs_offset.norm",
    "lam_int.norm",
    "dyn_residual",
    "err.balance.x",
    "err.balance.y",
    "err.posture.left_ankle_pitch",
    "err.posture.left_ankle_roll",
    "err.posture_torque.left_ankle_pitch",
    "err.posture_torque.left_ankle_roll",
    "err.contact.left",
    "pivot_rule",
    "plank_ext",
    "hand",
    "held",
)


def _all_adaptations() -> tuple[str, ...]:
    from ipcontrol.adaptation import ADAPTATIONS

    return ADAPTATIONS


def com_shift_pose(world: World, qpos: FloatArray, dx: float, iterations: int = 40) -> FloatArray:
    """``qpos`` re-posed so that the humanoid's CoM moves by ``dx`` [m] along world x,
    both soles, the pelvis orientation and the upper body kept (minimum-norm
    Gauss-Newton on the pelvis and leg coordinates, the prop fixed).  Returns the
    full qpos.

    Raises:
        InvalidValue: no such pose within the iterations (residual > 1e-6).
    """
    import mujoco

    m = world.model
    d = mujoco.MjData(m)
    q = np.array(qpos, dtype=float)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    pelvis = m.body("pelvis").id
    root = int(m.jnt_dofadr[m.joint("root").id])
    legs = [
        int(m.jnt_dofadr[m.joint(n).id]) for n in world.actuated_joints if any(k in n for k in ("hip", "knee", "ankle"))
    ]
    var = np.array(list(range(root, root + 6)) + legs, dtype=int)
    soles = {
        side: (np.array(d.site_xpos[sid]), np.array(d.site_xmat[sid]).reshape(3, 3))
        for side, sid in world.sole_sites.items()
    }
    pelvis_rot = np.array(d.xmat[pelvis]).reshape(3, 3)
    com_target = np.array(d.subtree_com[pelvis]) + np.array([dx, 0.0, 0.0])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    jcom = np.zeros((3, m.nv))
    err = np.inf
    for _ in range(iterations):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rows, res = [], []
        for side, sid in world.sole_sites.items():
            p0, r0 = soles[side]
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            rot_err = _rotation_error(r0, np.array(d.site_xmat[sid]).reshape(3, 3))
            rows += [jacp[:, var].copy(), jacr[:, var].copy()]
            res += [p0 - d.site_xpos[sid], rot_err]
        mujoco.mj_jacBody(m, d, jacp, jacr, pelvis)
        rows.append(jacr[:, var].copy())
        res.append(_rotation_error(pelvis_rot, np.array(d.xmat[pelvis]).reshape(3, 3)))
        mujoco.mj_jacSubtreeCom(m, d, jcom, pelvis)
        rows.append(jcom[:2, var].copy())
        res.append(com_target[:2] - d.subtree_com[pelvis][:2])
        J, r = np.vstack(rows), np.concatenate(res)
        err = float(np.max(np.abs(r)))
        if err < 1e-9:
            break
        step = np.linalg.lstsq(J, r, rcond=None)[0]
        dq = np.zeros(m.nv)
        dq[var] = step
        mujoco.mj_integratePos(m, q, dq, 1.0)
    if err > 1e-6:
        raise InvalidValue(f"no pose with the CoM moved by {dx!r} m (residual {err:.3g})")
    return q


def _rotation_error(want: FloatArray, have: FloatArray) -> FloatArray:
    """World-frame rotation vector taking ``have`` to ``want`` (3x3 matrices)."""
    import mujoco

    qw, qh = np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(qw, want.ravel())
    mujoco.mju_mat2Quat(qh, have.ravel())
    e = np.zeros(3)
    mujoco.mju_subQuat(e, qw, qh)  # in the frame of ``have``
    return have @ e  # type: ignore[no-any-return]


def _plank_pivot_and_inertia(world: World) -> tuple[float, float]:
    """The seesaw pivot's world x [m] and the plank's effective inertia about it
    [kg·m²]: the plank's own (its mass-matrix entry) plus the feet and soles, which
    rotate with it while they are on it (point masses at their centres of mass)."""
    import mujoco

    m = world.model
    d = world.new_data()
    d.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(m, d)
    jid = m.joint("board_tilt").id
    anchor = np.array(d.xanchor[jid])
    dof = int(m.jnt_dofadr[jid])
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    inertia = float(full[dof, dof])
    for side in ("left", "right"):
        for body in (f"{side}_foot", f"{side}_sole"):
            if _has_body(m, body):
                b = m.body(body).id
                r = np.array(d.xipos[b]) - anchor
                inertia += float(m.body_mass[b]) * float(r[0] ** 2 + r[2] ** 2)
    return float(anchor[0]), inertia


def _has_body(model: Any, name: str) -> bool:
    try:
        model.body(name)
    except KeyError:
        return False
    return True


def _has_joint(model: Any, name: str) -> bool:
    try:
        model.joint(name)
    except KeyError:
        return False
    return True
