"""The hardware's error budget: one named preset of every error the thesis reports for
the Sarcos Primus on the seesaw, each with its source, applied to a trial.

:data:`HARDWARE_BUDGET` (``"hardware"``), part by part:

==========================  ==========================  ==========================================
part                        value                       source
==========================  ==========================  ==========================================
umbilical                   40 N lateral at the pelvis  §6.1.3: "suppose that the hydraulic
                                                        umbilical is applying 40N of lateral
                                                        force ... representative of the lateral
                                                        force magnitude we have observed"
ankle zero offsets          0.02 rad, both ankle rolls  §6.1.3: "A calibration error in the ankle
                                                        zero-offset on the order of 0.02 radians
                                                        would also be typical"
mass error                  every link ±25 % (seeded,   §6.3: "altered masses were uniformly
                            uniform), the controller's  distributed within twenty five percent"
                            whole model
CoM model error             2.5 cm lateral, the model's §5.4.2: the rigid-body model predicts the
                            CoM on the side away from   CoP at rest with "errors of two or three
                            the umbilical's CoP shift   centimeters"; §6.1.3: the errors add up
                                                        to "six centimeters".  The ±25 % masses
                                                        alone move the model's CoM by 0.2-1.2 cm
joint torque output scale   every joint ±10 % (seeded,  §6.3: "constant offsets and scaling in the
                            uniform; the plant applies  estimated center of mass and joint torque
                            the scaled torque)          outputs"; §4.8 designs against constant
                                                        torque-scale errors.  The thesis gives no
                                                        magnitude: 10 % is ours
sensor delays               the plank's IMU:            §6.4, Fig. 6.20: "the IMU orientation
                            orientation 4 ms, angular   signal was delayed by four milliseconds
                            rate 20 ms                  ... the IMU angular rate signal was
                                                        delayed by twenty milliseconds.  Longer
                                                        delays produced immediate failure" (the
                                                        thesis's simulated delays; it measured
                                                        none on the hardware).  On the seesaw
                                                        that IMU is the plank's: "we used a
                                                        3DM-GX2 IMU to sense the angle and
                                                        velocity of the seesaw" (§6.1.1).  Left
                                                        out: the same delays on the robot's own
                                                        IMU (its 20 ms rate delay fails the
                                                        complete controller, a foot lifts at
                                                        2.0 s: S4, ideal plant, seed 0), the
                                                        figure's 20 ms joint velocity delay (with
                                                        even 1 ms of it a foot rolls at 0.002 s,
                                                        in the stance PD phase of the trial's
                                                        first 0.2 s) and its 10 ms force plate
                                                        delay (the seesaw has no force plate)
sensor noise                the library's defaults      none in the thesis
                            (:func:`~ipcontrol.sim.      (:func:`ipcontrol.sim.config.
                            config.realistic_signals`)  realistic_signals`)
==========================  ==========================  ==========================================

The preset is plain data; ``ipcontrol.experiments.seesaw_budget.apply_budget`` puts
it on a trial configuration (the torque output scale needs
``TrialConfig.torque_scale_error``, the fault injection of ``ipcontrol.sim``; where the
configuration has no such field that part is left out and reported so).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ipcontrol.errors import InvalidChoice

__all__ = ["BUDGETS", "HARDWARE_BUDGET", "ErrorBudget", "budget"]


@dataclass(frozen=True)
class ErrorBudget:
    """A set of hardware errors for a seesaw trial (module docstring).

    Attributes:
        name: the preset's name.
        umbilical_n: constant lateral force at the pelvis [N].
        ankle_zero_offset_rad: encoder zero offset on both ankle rolls [rad].
        mass_error: half-width of the seeded uniform link-mass factors of the
            controller's model.
        com_error_m: lateral error of the model's CoM (``TrialConfig.com_offset_m``) [m].
        torque_scale_error: half-width of the seeded uniform per-joint torque output
            factors of the plant.
        delays_ms: transport delay per sensor signal group [ms].
        sources: the thesis source of each part (part → one line).
    """

    name: str
    umbilical_n: float
    ankle_zero_offset_rad: float
    mass_error: float
    com_error_m: float
    torque_scale_error: float
    delays_ms: dict[str, float] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)


HARDWARE_BUDGET = ErrorBudget(
    name="hardware",
    umbilical_n=40.0,
    ankle_zero_offset_rad=0.02,
    mass_error=0.25,
    com_error_m=-0.025,
    torque_scale_error=0.10,
    delays_ms={"board_orientation": 4.0, "board_gyro": 20.0},
    sources={
        "umbilical_n": "§6.1.3: 40 N lateral umbilical force, as observed on a force plate",
        "ankle_zero_offset_rad": "§6.1.3: ankle zero-offset calibration error of about 0.02 rad",
        "mass_error": "§6.3: link masses uniform within 25 %",
        "com_error_m": "§5.4.2: the model predicts the CoP at rest with errors of 2-3 cm; §6.1.3: they add up",
        "torque_scale_error": "§6.3: scaling in the joint torque outputs (no magnitude given; 10 % is ours)",
        "delays_ms": "§6.4, Fig. 6.20: IMU orientation 4 ms, IMU rate 20 ms, on the plank's IMU (§6.1.1: the "
        "seesaw's IMU); not on the robot's IMU nor the joint velocities (the controller fails with them)",
        "signals": "sensor noise: the library's realistic_signals (the thesis gives none)",
    },
)
"""The hardware's error budget (module docstring)."""

BUDGETS: dict[str, ErrorBudget] = {HARDWARE_BUDGET.name: HARDWARE_BUDGET}
"""The named presets."""


def budget(name: str) -> ErrorBudget:
    """The preset called ``name``.

    Raises:
        InvalidChoice: an unknown name (the message lists the presets).
    """
    if name not in BUDGETS:
        raise InvalidChoice("error budget", name, tuple(BUDGETS))
    return BUDGETS[name]
