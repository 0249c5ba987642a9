"""The seesaw scenarios of thesis §6.1 as plain data: what each one does to the trial.

``S1``  the desired CoM moves slowly to its mirror image about the pivot; the plank
        should tip to the other stop (§6.1.2), with hysteresis in the desired CoM.
``S2``  a hand pushes the plank up off its stop and holds it there, ``S3`` the same
        push let go at once (§6.1.2).
``S4``  ablations: each adaptation of §5.4 removed in turn, unperturbed and perturbed.
``S5``  policy dominance (Fig. 6.1): each sub-policy's desired minus achieved action.

Every scenario runs on a plant with the hardware's troubles (§6.1.3,
:data:`TROUBLES`).  The controller's settings are in
:mod:`ipcontrol.tasks.seesaw.options`; ``ipcontrol.experiments.seesaw`` turns a
scenario into a trial configuration and runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ABLATED",
    "PERTURBATION",
    "PLANK_HOLD",
    "PLANK_PUSH",
    "S5_ANALYSE_S",
    "SCENARIOS",
    "TROUBLES",
    "HandHold",
    "HardwareTroubles",
    "PelvisPush",
    "PlankPush",
    "Scenario",
    "default_scenario",
]


@dataclass(frozen=True)
class HardwareTroubles:
    """The hardware's troubles of §6.1.3.

    Attributes:
        umbilical_n: a constant lateral force at the pelvis [N].
        ankle_zero_offset_rad: a zero-offset error on both ankle roll encoders (the
            joints that tilt the feet in the plank's plane) [rad].
        mass_error: a seeded uniform error of every link mass of the controller's
            model, this fraction either way.
        start_angle_rad: the plank starts on its left stop [rad].
    """

    umbilical_n: float = 40.0
    ankle_zero_offset_rad: float = 0.02
    mass_error: float = 0.1
    start_angle_rad: float = -0.1745


TROUBLES = HardwareTroubles()
"""The troubles every scenario runs with."""


@dataclass(frozen=True)
class HandHold:
    """A hand that pushes the plank's raised end down to ``angle_rad`` in ``move_s``
    from ``start_s`` and holds it there for ``hold_s`` (``ipcontrol.sim.Hold``)."""

    angle_rad: float
    start_s: float
    move_s: float
    hold_s: float


@dataclass(frozen=True)
class PlankPush:
    """A constant force on the plank's raised end (``ipcontrol.sim.Push`` on
    ``board`` along z at ``offset_m``)."""

    force_n: float
    start_s: float
    duration_s: float
    offset_m: float


@dataclass(frozen=True)
class PelvisPush:
    """A lateral push at the pelvis (``ipcontrol.sim.Push``)."""

    force_n: float
    start_s: float
    duration_s: float


PLANK_HOLD: dict[str, HandHold] = {
    # the hand pushes the plank's raised end down from the left stop (-0.1745 rad) to
    # about half its travel in 0.5 s; S2 holds it there for 1.5 s, S3 lets go at once
    "S2": HandHold(-0.09, 5.0, 0.5, 1.5),
    "S3": HandHold(-0.09, 5.0, 0.5, 0.0),
}
"""The S2/S3 hand (§6.1.2: the experimenter held the plank in place)."""

PLANK_PUSH: dict[str, PlankPush] = {
    # with the CoP 2 cm left of the pivot the robot holds the plank on its stop with
    # W·0.02 = 18 N·m; 55 N at 0.4 m is 22 N·m, 1.2 times that, so the plank tips to
    # the other stop (slowly: the 4 N·m excess gives the 0.65 kg·m² plank ≈ 6 rad/s²).
    # S2 presses for 1.5 s (the plank reaches the other stop after ≈ 1.2 s and is held
    # there); S3 lets go after 0.9 s, with the plank moving, ≈ 0.06 rad off its stop
    "S2": PlankPush(-55.0, 5.0, 1.5, 0.4),
    "S3": PlankPush(-55.0, 5.0, 0.9, 0.4),
}
"""A constant-force press on the plank's raised end, the alternative to the hand
(``--push board:-55:5:1.5:z:0.4``)."""

PERTURBATION = PelvisPush(80.0, 3.0, 0.3)
"""S4's perturbed trials: an 80 N lateral push at the pelvis at 3 s for 0.3 s."""

ABLATED: tuple[str, ...] = ("rhs_offset", "com_offset", "inertia_offset", "contact_integrator", "com_kalman")
"""The adaptations S4 removes in turn (those the thesis names, §6.1.2)."""


@dataclass(frozen=True)
class Scenario:
    """One scenario: its name, what it shows, its trial length [s], its hand, and
    (S5) how much of the S1 trial its analysis runs [s]."""

    name: str
    description: str
    duration_s: float
    hold: HandHold | None = None
    analyse_s: float | None = None


S5_ANALYSE_S = 4.0
"""S5's analysis runs the S1 trial up to here [s] (the CoM has moved 11 cm; the plank
tips at ≈ 4.45 s)."""

SCENARIOS: dict[str, Scenario] = {
    "S1": Scenario("S1", "the desired CoM moved to its mirror image about the pivot: the plank tips", 10.0),
    "S2": Scenario("S2", "a hand moves the plank half way and holds it for 1.5 s", 9.0, PLANK_HOLD["S2"]),
    "S3": Scenario("S3", "a hand moves the plank half way and lets go at once", 9.0, PLANK_HOLD["S3"]),
    "S4": Scenario("S4", "the CoM held on the stop, each adaptation removed in turn", 6.0),
    "S5": Scenario(
        "S5", "policy dominance (Fig. 6.1) in the S1 trial before the plank tips", 6.0, analyse_s=S5_ANALYSE_S
    ),
}
"""The scenarios of §6.1.2 (S5's analysis runs the S1 trial up to 4 s: the CoM has
moved 11 cm; the plank tips at ≈ 4.45 s)."""


def default_scenario(plank_disturbed: bool) -> str:
    """The scenario whose settings ``ipcontrol run seesaw --controller mixing`` takes:
    S2/S3's (``S2``) when a hand or a push acts on the plank, else S1's."""
    return "S2" if plank_disturbed else "S1"
