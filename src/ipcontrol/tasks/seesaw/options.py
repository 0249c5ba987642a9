"""The mixing controller's settings in the seesaw scenarios of thesis §6.1.2.

Each setting is a dotted ``MixingOptions`` key (as ``--set`` addresses it) and a
value; :func:`mixing_options` applies a scenario's settings to the defaults.

``PLANK``  the scenarios in which the plank leaves its stop (S1-S3)
``S1``     the desired CoM moved to its mirror image about the pivot
``S23``    the desired CoM held 2 cm left of the pivot while a hand moves the plank
           (S2 holds it, S3 lets go at once), and the held-plank logic
``ROCK``   the plank rocked from stop to stop (§1.1, §6.1.2): S1's crossing, repeated
           (:func:`rock_options`)
S4 and S5 run the defaults.  :mod:`ipcontrol.tasks.seesaw.scenarios` holds the
rest of each scenario (its disturbance, the hardware troubles, its duration).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ipcontrol.errors import InvalidChoice
from ipcontrol.options import apply_overrides
from ipcontrol.policies.mixing.options import MixingOptions

__all__ = ["PLANK", "ROCK", "S1", "S23", "S23_COM_M", "SETTINGS", "mixing_options", "rock_options", "settings"]

PLANK: dict[str, Any] = {
    # the plank off its stops (docs/policy_mixing.md, "The plank"): the plank row asks
    # for the acceleration the balance policy's CoP gives it; the lateral CoP carries
    # the plank to the stop the desired CoM is over with a PD (ω = 8 rad/s, ζ = 1)
    # aimed 8 mrad past the stop
    "seesaw.plank.mode": "cop",
    "seesaw.transit.kp": 64.0,
    "seesaw.transit.kd": 16.0,
    "seesaw.transit.overshoot_rad": 0.008,
    "weights.balance": 30.0,
    "weights.posture": 5.0,
    "weights.contact": 3.0,
    "weights.board": 30.0,
    # the +3 kg·m²/rad inertia offset makes the solver's model of a free, light plank
    # wrong by an order of magnitude (at release: 4.5 rad/s² planned, 70 rad/s² got)
    "adaptation.inertia_offset": 0.0,
}
"""The settings of the scenarios in which the plank leaves its stop (S1-S3)."""

S1: dict[str, Any] = {
    **PLANK,
    "com.target": "shift",
    # the desired CoM comes to rest 3 mm short of the pivot after 4 s, then creeps over
    # it at 1 cm/s: its momentum at the pivot would go into the light plank
    "com.shift_duration_s": 4.0,
    "seesaw.crossing.speed_m_s": 0.01,
}
"""S1: the desired CoM moved to its mirror image about the pivot (§6.1.2)."""

S23_COM_M = -0.02
"""S2/S3: the desired CoM is first moved to 2 cm left of the pivot (over 3 s) [m]."""

S23: dict[str, Any] = {
    **PLANK,
    "com.target": "shift",
    "com.shift_to_m": S23_COM_M,
    "com.shift_duration_s": 3.0,
    "seesaw.crossing.hysteresis_m": 0.0,
    # a plank pressed onto a stop by a hand stays a stop while it is seen not to move
    "seesaw.plank.stop_release": "measured",
    # the hand (docs/policy_mixing.md, "A hand on the plank"): a plank moved by a
    # moment that neither the feet nor its weight explain (> 4 N·m) is held -- a
    # constraint in the model, no pivot rules, the desired CoM brought to 5 mm from
    # the pivot at 3 cm/s (so that a release starts slowly); it is let go once that
    # moment is below 2 N·m and the plank moves (> 0.05 rad/s)
    "seesaw.hand.detect_nm": 4.0,
    "seesaw.hand.release_rate_rad_s": 0.05,
    "seesaw.hand.com_speed_m_s": 0.03,
    "seesaw.hand.com_margin_m": 0.005,
    # back on its stop the CoP keeps the CoM's capture point 2 cm short of the pivot
    # rule's edge (else the CoM's return overshoots the pivot and lifts the plank)
    "seesaw.transit.capture_gain": 3.0,
    "seesaw.transit.capture_margin_m": 0.02,
    # the Kalman filter's CoP observation is corrected by the CoM acceleration's share
    # of CoM - CoP (measured foot forces minus their 2 s mean): after the plank comes
    # back the CoM moves fast and the plain CoP pulls the model-error estimate away
    # from the umbilical's offset
    "adaptation.kalman_dynamic_cop_s": 2.0,
    # come down on a stop at 0.03 rad/s (the ideal plant's hinge limit and welded
    # feet turn even a 0.1 rad/s landing into an impulse that puts a sole's CoP
    # outside it for a tick); a plank faster than 0.05 rad/s is not resting on a stop
    "seesaw.transit.land_rate_rad_s": 0.03,
    "seesaw.plank.stop_engage_rate_rad_s": 0.05,
}
"""S2/S3: the desired CoM held 2 cm left of the pivot, the plank carried back to its
stop by S1's transit plan, plus the held-plank logic."""

ROCK: dict[str, Any] = {
    **PLANK,
    "com.target": "rock",
    # each switch is S1's crossing (3 mm short of the pivot, then 1 cm/s across it) to a
    # rest point 4 cm + the 2 cm hysteresis from the pivot: after a landing the CoM
    # estimate swings out past the desired CoM and back by about 2 cm, which leaves it
    # well on the stop's side; S1's end point (the start mirrored, 11.6 cm + 2 cm) makes
    # every approach 13.3 cm long, 5 s at 4 cm/s, and a switch 7.4-10.3 s
    "seesaw.crossing.speed_m_s": 0.01,
    "seesaw.rock.rest_m": 0.04,
    "seesaw.rock.switches": 1,
    # a plank that lands under a CoM it cannot hold (the capture point short of the
    # pivot rule's edge) is rocked back, and the switch made again
    "seesaw.rock.rock_back": True,
    # S2/S3's dynamic-CoP correction of the Kalman filter: without it the CoM oscillates
    # about its target after each landing (±6 cm, 0.6 Hz) and a switch waits ≈ 3.5 s
    # for it to settle (on the contact plant a foot rolls after the first landing)
    "adaptation.kalman_dynamic_cop_s": 2.0,
    # land on the stop, do not be put on it early: the plank rests on a stop only once
    # slower than 0.03 rad/s (else the stop rule's CoP, applied within 4 mrad of the
    # stop while the plank still comes down at 0.06 rad/s, slams it onto the ideal
    # plant's hinge limit at 0.1 rad/s and the impulse rolls the raised foot); a plank
    # resting there stays on it while it does not move off it (the contact plant's
    # stop chatters into it at up to 0.06 rad/s), and a blip off the stop shorter than
    # 50 ms does not restart the CoP's hand-back from the transit plan
    "seesaw.plank.stop_engage_rate_rad_s": 0.03,
    "seesaw.plank.stop_engage_hold": True,
    "seesaw.transit.land_blend_min_free_s": 0.05,
    # ... and only on the stop: within 1 mrad of it for 10 ms without a break (a plank
    # that slows below 0.03 rad/s 2-3 mrad short of the stop is not put on it early,
    # and the plank IMU's 1 mrad noise does not put it there for a tick)
    "seesaw.plank.stop_engage_window_rad": 0.001,
    "seesaw.plank.stop_engage_dwell_s": 0.01,
    # a faster transit (ω = 16 rad/s, ζ = 1, aimed 2 mrad past the stop: it lands at
    # ≈ 0.03 rad/s): the CoM, left to drift while the plank is free, drifts 1.2 cm
    # instead of 2.7 cm and does not land running out
    "seesaw.transit.kp": 256.0,
    "seesaw.transit.kd": 32.0,
    "seesaw.transit.overshoot_rad": 0.002,
}
"""Rocking: the desired CoM over the pivot and back, ``seesaw.rock.switches`` times
(the S1 settings with ``com.target = rock``)."""

SETTINGS: dict[str, Mapping[str, Any]] = {"S1": S1, "S2": S23, "S3": S23, "S4": {}, "S5": {}}
"""Each scenario's settings (S4 and S5 hold the CoM on the stop with the defaults;
the S5 analysis of Fig. 6.1 runs the S1 trial)."""


def settings(scenario: str) -> Mapping[str, Any]:
    """The settings of ``scenario`` (``S1``..``S5``).

    Raises:
        InvalidChoice: an unknown scenario.
    """
    if scenario not in SETTINGS:
        raise InvalidChoice("seesaw scenario", scenario, tuple(SETTINGS))
    return SETTINGS[scenario]


def mixing_options(scenario: str, base: MixingOptions | None = None, keep: Any = ()) -> MixingOptions:
    """``base`` (default: the defaults) with the settings of ``scenario``, except
    those whose key is in ``keep`` (keys a user set)."""
    chosen = {k: v for k, v in settings(scenario).items() if k not in set(keep)}
    return apply_overrides(base if base is not None else MixingOptions(), chosen)


def rock_options(switches: int, base: MixingOptions | None = None, keep: Any = ()) -> MixingOptions:
    """``base`` (default: the defaults) with the :data:`ROCK` settings for ``switches``
    end switches, except those whose key is in ``keep`` (keys a user set).

    Raises:
        InvalidOption: ``switches`` outside 0..100.
    """
    chosen = {k: v for k, v in {**ROCK, "seesaw.rock.switches": switches}.items() if k not in set(keep)}
    return apply_overrides(base if base is not None else MixingOptions(), chosen)
