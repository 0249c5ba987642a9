"""Names of the switchable model adaptations (the mixing controller's ``adaptation.disable``)."""

from __future__ import annotations

from collections.abc import Iterable

from ipcontrol.errors import InvalidChoice

ADAPTATION_DESCRIPTIONS: dict[str, str] = {
    "rhs_offset": "full model: right-hand-side offset measured at rest (§5.4.1)",
    "inertia_offset": "full model: constant offset on the inertia matrix diagonal, 3 kg·m²/rad (§5.4.1)",
    "offdiag_scale": "full model: scaling of the inertia matrix's off-diagonal terms (§5.4.1; default scale 1)",
    "contact_integrator": "full model: contact-force error integrator C_λ Jcᵀ Σλ_err (§5.4.1)",
    "com_offset": "simplified model: CoM offset putting the CoM over the CoP observed at the start (§5.4.2)",
    "com_error_model": "simplified model: linear CoM-error model fitted offline (§5.4.2)",
    "com_kalman": "simplified model: per-plane Kalman filter of CoM position, velocity, model error (§5.4.2)",
}
ADAPTATIONS: tuple[str, ...] = tuple(ADAPTATION_DESCRIPTIONS)
"""Every adaptation's name, in the order of §5.4."""


def check_adaptation_names(names: Iterable[str]) -> tuple[str, ...]:
    """Validate adaptation names; returns them as a tuple.

    Raises:
        InvalidChoice: an unknown name (the message lists the valid ones).
    """
    out = []
    for name in names:
        if name not in ADAPTATION_DESCRIPTIONS:
            raise InvalidChoice("adaptation", name, ADAPTATIONS)
        out.append(name)
    return tuple(out)
