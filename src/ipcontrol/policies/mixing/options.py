"""The options of the Policy Mixing controller: nested, frozen option groups.

:class:`MixingOptions` groups them by the part of the controller they set (keys as
``--set`` addresses them, e.g. ``balance.kp``, ``adaptation.disable``):

``solve``       the one weighted solve over x = [q̈, λ, τ] (§4.3.3)
``weights``     the weight of each sub-policy (§4.3)
``balance``     the lumped-mass balance policy (§4.4.1)
``posture``     the body posture policy (§4.4.2)
``contact``     the static contact load policy (§4.4.3)
``start``       the stance-PD phase before the mixer takes over
``adaptation``  the model adaptations of §5.4
``com``         the desired CoM (held, or shifted along world x)
``sensing``     a simulated encoder calibration error (§6.1.3)
``seesaw``      the handling of a plank that tilts under the feet, with end stops
                (:class:`~ipcontrol.policies.mixing.plank_options.SeesawOptions`;
                read only where the world has a ``board_tilt`` joint)

``ipcontrol options mixing`` lists every field with its type, default, unit and range.
"""

from __future__ import annotations

from dataclasses import dataclass

from ipcontrol.adaptation.names import ADAPTATIONS
from ipcontrol.options import InvalidOption, OptionGroup, option
from ipcontrol.policies.mixing.plank_options import SUB_POLICIES, SeesawOptions
from ipcontrol.policies.mixing.servo import UPPER_BODY_MODES
from ipcontrol.policies.mixing.solve import QP_METHODS, SOLVE_MODES
from ipcontrol.policies.mixing.subpolicies import CONTACT_SHARES

__all__ = [
    "COM_TARGETS",
    "SUB_POLICIES",
    "AdaptationOptions",
    "BalanceOptions",
    "CoMOptions",
    "ContactOptions",
    "MixingOptions",
    "PostureOptions",
    "SensingOptions",
    "SolveOptions",
    "StartOptions",
    "Weights",
]

COM_TARGETS: tuple[str, ...] = ("hold", "shift", "rock")
"""``hold``: the CoM at the start; ``shift``: moved slowly along world x (to
``com.shift_to_m``, or to its mirror image about x = 0), on the seesaw with the
crossing of ``seesaw.crossing``; ``rock`` (seesaw): over the pivot and back,
``seesaw.rock.switches`` times (``seesaw.rock``)."""


@dataclass(frozen=True)
class SolveOptions(OptionGroup):
    """The weighted solve (§4.3.3)."""

    mode: str = option(
        "qr", "qr: stacked weighted least squares (§4.3.3); qp: with the foot inequalities", choices=SOLVE_MODES
    )
    dynamics_weight: float = option(1e4, "weight of the dynamics and constraint rows in qr mode", lo=0)
    qp_method: str = option(
        "equality_first",
        "qp mode: equality_first (the equality-constrained optimum when it violates no inequality, else DAQP) "
        "or daqp (every tick)",
        choices=QP_METHODS,
    )
    jdot: str = option(
        "analytic",
        "J̇·v of the contact constraints: analytic or finite_difference (§4.4.4)",
        choices=("analytic", "finite_difference"),
    )
    torque_slew_nm_per_s: float = option(0.0, "limit on each torque's rate of change (0: none)", unit="N·m/s", lo=0)


@dataclass(frozen=True)
class Weights(OptionGroup):
    """The weight of each sub-policy's rows (0 switches it off)."""

    balance: float = option(30.0, "lumped-mass balance policy", lo=0)
    posture: float = option(1.0, "body posture policy", lo=0)
    contact: float = option(3.0, "static contact load policy", lo=0)
    board: float = option(10.0, "plank-motion row (seesaw)", lo=0)


@dataclass(frozen=True)
class BalanceOptions(OptionGroup):
    """The lumped-mass balance policy (§4.4.1)."""

    mode: str = option("cop", "cop: a desired CoP; load: a desired net contact load", choices=("cop", "load"))
    kp: float = option(12.0, "CoM feedback stiffness", unit="1/s²", lo=0)
    kd: float = option(6.0, "CoM feedback damping", unit="1/s", lo=0)
    support_margin_m: float = option(0.02, "the CoP kept this far inside the support box", unit="m", lo=0)
    orientation_weight: float = option(
        0.0,
        "weight of the pelvis orientation rows (towards its orientation at the switch, 100 s⁻², 20 s⁻¹; 0: none)",
        lo=0,
    )


@dataclass(frozen=True)
class PostureOptions(OptionGroup):
    """The body posture policy (§4.4.2)."""

    joints: tuple[str, ...] | None = option(
        None, "joints of the posture policy (none: all the robot's actuated joints; checked against the robot)"
    )
    kp: float = option(100.0, "stiffness: 1/s² (acceleration mode) or N·m/rad (torque mode)", lo=0)
    kd: float = option(20.0, "damping: 1/s (acceleration mode) or N·m·s/rad (torque mode)", lo=0)
    mode: str = option("acceleration", "what the rows ask for", choices=("acceleration", "torque"))
    reference: str = option("auto", "auto: mirror on the seesaw, else fixed", choices=("auto", "fixed", "mirror"))
    follow_rate: bool = option(True, "the mirrored reference's motion with the plank is fed forward")
    upper_body: str = option(
        "mixed",
        "mixed: every joint in the solve; servo: only the legs' joints (the posture policy's default joints), "
        "the rest held by the stance PD servo (§6.1.1)",
        choices=UPPER_BODY_MODES,
    )
    servo_weight: float = option(1000.0, "upper_body = servo: weight of the rows τ = τ_servo", lo=0)


@dataclass(frozen=True)
class ContactOptions(OptionGroup):
    """The static contact load policy (§4.4.3)."""

    axis: str = option("x", "the sole-frame axis of the feet's moments", choices=("x", "y", "z"))
    mode: str = option(
        "each",
        "each: every foot's moment equals value; difference: their difference does",
        choices=("each", "difference"),
    )
    value: float = option(0.0, "the desired moment", unit="N·m")
    share: str = option(
        "none",
        "load: more rows share the balance moment and the tangential force between the feet in proportion "
        "to their loads (each foot's CoP at the desired CoP's along the sole, the same shear-to-load ratio); "
        "none: the split is left to the posture rows",
        choices=CONTACT_SHARES,
    )


@dataclass(frozen=True)
class StartOptions(OptionGroup):
    """The stance-PD phase at the start (the thesis starts from a stance controller)."""

    settle_s: float = option(0.2, "stance-PD phase, when the at-rest offsets are measured", unit="s", lo=0)
    blend_s: float = option(
        0.0, "after it, the torques blend linearly from the stance PD's to the mixer's", unit="s", lo=0
    )
    hold_umbilical: bool = option(
        False,
        "the stance PD also holds the trial's umbilical force, so that the trial begins at rest under it "
        "(§5.4.1; the mixer measures it through the at-rest offsets)",
    )


@dataclass(frozen=True)
class AdaptationOptions(OptionGroup):
    """The model adaptations of §5.4 (``ipcontrol.adaptation``)."""

    disable: tuple[str, ...] = option((), "adaptations switched off", choices=ADAPTATIONS)
    inertia_offset: float = option(3.0, "diagonal inertia offset (thesis: 3)", unit="kg·m²/rad", lo=0)
    offdiag_scale: float = option(1.0, "scale of the inertia matrix's off-diagonal terms", lo=0, hi=1)
    contact_gain: float = option(0.002, "C_λ per tick (thesis: 0.01 to 0.001 at 1 kHz)", lo=0)
    kalman_response_s: float = option(0.5, "response time of the Kalman model-error estimate", unit="s", gt=0, hi=5)
    kalman_dynamic_cop_s: float = option(
        0.0,
        "the Kalman filter's CoP observation corrected by the CoM acceleration's share of CoM - CoP, "
        "from the foot forces minus their mean over this time constant (0: off)",
        unit="s",
        lo=0,
    )
    com_error_model: tuple[tuple[float, float], ...] | None = option(
        None, "linear CoM-error model [[e11, e12], [e21, e22], [b1, b2]] fitted offline (none: identity)"
    )

    def check(self) -> None:
        if self.com_error_model is not None and len(self.com_error_model) != 3:
            raise InvalidOption(
                "com_error_model", "must be [[e11, e12], [e21, e22], [b1, b2]] (3 rows of 2)", self.com_error_model
            )


@dataclass(frozen=True)
class CoMOptions(OptionGroup):
    """The desired CoM."""

    target: str = option(
        "hold",
        "hold: the CoM at the start; shift: moved along world x; rock: over the pivot and back (seesaw.rock)",
        choices=COM_TARGETS,
    )
    shift_start_s: float = option(1.0, "shift: when it starts", unit="s")
    shift_duration_s: float = option(6.0, "shift: how long it takes", unit="s", lo=0)
    shift_to_m: float | None = option(
        None, "shift: the end point of the desired CoM x (none: mirror of the start)", unit="m"
    )


@dataclass(frozen=True)
class SensingOptions(OptionGroup):
    """A simulated calibration error of the controller's own state estimate."""

    joint_zero_offsets: dict[str, float] = option(
        factory=dict,
        doc="radians added to the named joints' encoder readings (the thesis's ankle zero-offset, §6.1.3; "
        "joints checked against the robot)",
        unit="rad",
        lo=-0.2,
        hi=0.2,
    )


@dataclass(frozen=True)
class MixingOptions(OptionGroup):
    """Options of :class:`~ipcontrol.policies.mixing.controller.MixingController`
    (module docstring; ``TrialConfig.controller_options`` holds them as nested tables)."""

    solve: SolveOptions = option(factory=SolveOptions, doc="the weighted solve")
    weights: Weights = option(factory=Weights, doc="the sub-policies' weights")
    balance: BalanceOptions = option(factory=BalanceOptions, doc="the lumped-mass balance policy")
    posture: PostureOptions = option(factory=PostureOptions, doc="the body posture policy")
    contact: ContactOptions = option(factory=ContactOptions, doc="the static contact load policy")
    start: StartOptions = option(factory=StartOptions, doc="the stance-PD phase at the start")
    adaptation: AdaptationOptions = option(factory=AdaptationOptions, doc="the model adaptations of §5.4")
    com: CoMOptions = option(factory=CoMOptions, doc="the desired CoM")
    sensing: SensingOptions = option(factory=SensingOptions, doc="a simulated calibration error")
    seesaw: SeesawOptions = option(factory=SeesawOptions, doc="a plank that tilts under the feet")
