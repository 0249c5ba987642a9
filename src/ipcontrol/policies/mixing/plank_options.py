"""The mixing controller's options for a plank that tilts under the feet (the seesaw).

One group, :class:`SeesawOptions` (``MixingOptions.seesaw``), in four parts; the
controller reads it only where the world has a ``board_tilt`` joint.  The seesaw
task's scenarios (``ipcontrol.tasks.seesaw``) set these values; the defaults leave
every behaviour of a plank off its stops at its simplest (docs/policy_mixing.md,
"The plank" and "A hand on the plank"):

``plank``     the plank-motion row and the end stops
``transit``   the lateral CoP while the plank moves between its stops, and on a stop
``hand``      a plank held by an outside agent (a hand, §6.1.2 S2/S3)
``crossing``  the desired CoM's crossing of the pivot (S1, §6.1.2)
``rock``      the desired CoM taken over the pivot and back, stop to stop (§1.1, §6.1.2;
              :class:`~ipcontrol.policies.mixing.rocking.RockingTarget`)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ipcontrol.options import OptionGroup, option

__all__ = [
    "SUB_POLICIES",
    "CrossingOptions",
    "HandOptions",
    "PlankOptions",
    "RockOptions",
    "SeesawOptions",
    "TransitOptions",
]

SUB_POLICIES: tuple[str, ...] = ("balance", "posture", "contact", "board")
"""Names of the sub-policies (the fields of ``MixingOptions.weights``)."""


@dataclass(frozen=True)
class PlankOptions(OptionGroup):
    """The plank-motion row and the plank's end stops."""

    mode: str = option(
        "pd",
        "the plank row's desired acceleration: pd (towards the stop on the CoM's side) or cop (the one the "
        "balance policy's desired CoP gives the plank)",
        choices=("pd", "cop"),
    )
    kp: float = option(4.0, "pd mode: the plank row's stiffness", unit="1/s²", lo=0)
    kd: float = option(4.0, "pd mode: the plank row's damping", unit="1/s", lo=0)
    free_weights: dict[str, float] = option(
        factory=dict,
        doc="weights that replace the sub-policies' while the plank is off its stops (empty: no change)",
        choices=SUB_POLICIES,
        lo=0,
    )
    free_hold_s: float = option(0.3, "free_weights are kept this long after the plank lands", unit="s", lo=0)
    observer_gain: float = option(
        0.0,
        "per-tick gain of the plank-moment observer: the external moment the model lacks, from the measured "
        "minus the planned plank acceleration (0: off)",
        lo=0,
    )
    kalman_hold: bool = option(True, "the Kalman model-error estimate is held while the plank is off its stops")
    posture_shift: bool = option(True, "the mirrored posture reference also follows the desired CoM (IK pose)")
    stop_release: str = option(
        "model",
        "when the end-stop row is dropped: model (also when its solved load would pull) or measured (only once "
        "the plank is seen to leave the stop)",
        choices=("model", "measured"),
    )
    stop_engage_rate_rad_s: float = option(
        math.inf, "the plank rests on a stop only while slower than this", unit="rad/s", gt=0, finite=False
    )
    stop_engage_window_rad: float = option(
        0.004,
        "the plank comes onto a stop only within this of it (with stop_engage_hold, one resting there stays on it "
        "within 4 mrad)",
        unit="rad",
        gt=0,
    )
    stop_engage_dwell_s: float = option(
        0.0,
        "the plank comes onto a stop only once stop_engage_window_rad and stop_engage_rate_rad_s have held this "
        "long without a break (the plank IMU's noise puts a plank 2 mrad short inside a 1 mrad window for a tick)",
        unit="s",
        lo=0,
    )
    stop_engage_hold: bool = option(
        False,
        "stop_engage_rate_rad_s applies only to coming onto a stop: a plank already resting there stays on it "
        "while it does not move off it (a stop's chatter into it does not release it)",
    )


@dataclass(frozen=True)
class TransitOptions(OptionGroup):
    """The balance policy's lateral CoP around the pivot."""

    kp: float = option(
        0.0,
        "plank off its stops: the CoP gives the plank a PD acceleration towards just past the stop the desired "
        "CoM is over (0: the LIPM CoP with damping instead)",
        unit="1/s²",
        lo=0,
    )
    kd: float = option(0.0, "that PD's damping", unit="1/s", lo=0)
    overshoot_rad: float = option(0.02, "how far past the stop the PD aims (sets the landing speed)", unit="rad", lo=0)
    damping: float = option(
        0.0, "plank off its stops, without kp: the CoP moves by -(I/W)·damping·θ̇ (0: off)", unit="1/s", lo=0
    )
    margin_m: float = option(
        0.002,
        "plank off its stops, without kp: the CoP kept this far on the desired CoM's side of the pivot",
        unit="m",
        lo=0,
    )
    pivot_margin_m: float = option(
        0.005,
        "plank on the stop the desired CoM is on: the CoP kept this far on the stop's side of the pivot",
        unit="m",
        lo=0,
    )
    land_blend_s: float = option(
        0.3, "after the plank lands, the CoP is handed back to the CoM policy over this time", unit="s", lo=0
    )
    land_blend_min_free_s: float = option(
        0.0,
        "the hand-back follows only a flight off the stops at least this long (a plank that leaves its stop "
        "for a few ticks and comes straight back keeps the CoM policy's CoP)",
        unit="s",
        lo=0,
    )
    land_rate_rad_s: float = option(
        0.0, "the plank is brought down on a stop at this rate over its last 0.03 rad (0: off)", unit="rad/s", lo=0
    )
    capture_gain: float = option(
        0.0, "plank on a stop: the CoP also keeps the CoM's capture point off the pivot rule's edge (0: off)", lo=0
    )
    capture_margin_m: float = option(0.01, "how far the capture point is kept from that edge", unit="m", lo=0)


@dataclass(frozen=True)
class HandOptions(OptionGroup):
    """A plank held by an outside agent (§6.1.2 S2/S3): a constraint in the model."""

    detect_nm: float = option(
        0.0,
        "the plank is held while the moment on it that neither the feet nor its weight explain exceeds this (0: off)",
        unit="N·m",
        lo=0,
    )
    filter_s: float = option(0.03, "low-pass time constant of that moment", unit="s", lo=0)
    release_rate_rad_s: float = option(
        0.0, "let go below half detect_nm once the plank moves faster than this", unit="rad/s", lo=0
    )
    com_speed_m_s: float = option(
        0.0, "while held, the desired CoM moves towards the pivot at this speed (0: it does not)", unit="m/s", lo=0
    )
    com_margin_m: float = option(0.01, "it stops this far on its side of the pivot", unit="m", lo=0)


@dataclass(frozen=True)
class CrossingOptions(OptionGroup):
    """The desired CoM's crossing of the pivot (``com.target = shift``)."""

    speed_m_s: float = option(
        0.0, "the desired CoM crosses the pivot at this speed (0: one smooth shift)", unit="m/s", lo=0
    )
    offset_m: float = option(0.003, "the shift first comes to rest this far short of the pivot", unit="m", lo=0)
    settle_s: float = option(2.0, "after the plank tips, the shift to the end point takes this long", unit="s", lo=0)
    hysteresis_m: float = option(0.02, "extra desired-CoM shift once the plank has tipped", unit="m", lo=0)


@dataclass(frozen=True)
class RockOptions(OptionGroup):
    """Rocking the plank from stop to stop (``com.target = rock``): each switch is the
    S1 crossing of ``seesaw.crossing`` from a rest point on one side of the pivot to
    one on the other; the next switch starts only once the robot has settled."""

    switches: int = option(0, "how many times the plank is taken to the other stop", lo=0, hi=100)
    rest_m: float | None = option(
        None,
        "between switches the desired CoM rests this far from the pivot, plus crossing.hysteresis_m on the side "
        "the plank has tipped to (none: as far as it started, S1's mirror image)",
        unit="m",
        gt=0,
        hi=0.3,
    )
    approach_speed_m_s: float = option(
        0.04,
        "peak speed of the smooth shift from a rest point to crossing.offset_m short of the pivot",
        unit="m/s",
        gt=0,
    )
    dwell_s: float = option(1.0, "the next switch starts no sooner than this after the plank lands", unit="s", lo=0)
    settle_m: float = option(
        0.015, "... and only once the CoM estimate is this close to the desired CoM", unit="m", gt=0
    )
    settle_m_s: float = option(0.03, "... and moves slower than this", unit="m/s", gt=0)
    rock_back: bool = option(
        False,
        "once the plank has landed, a CoM capture point short of the CoP's pivot edge (transit.pivot_margin_m "
        "on the stop's side of the pivot) takes the desired CoM back over the pivot: the plank rocks back (§6.1.2)",
    )


@dataclass(frozen=True)
class SeesawOptions(OptionGroup):
    """A plank that tilts under the feet (module docstring)."""

    plank: PlankOptions = option(factory=PlankOptions, doc="the plank row and the end stops")
    transit: TransitOptions = option(factory=TransitOptions, doc="the lateral CoP around the pivot")
    hand: HandOptions = option(factory=HandOptions, doc="a plank held by a hand")
    crossing: CrossingOptions = option(factory=CrossingOptions, doc="the desired CoM's crossing of the pivot")
    rock: RockOptions = option(factory=RockOptions, doc="rocking the plank from stop to stop")
