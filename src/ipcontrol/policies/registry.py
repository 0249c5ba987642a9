"""Controller registry: name → factory.  Errors list the valid names."""

from __future__ import annotations

from collections.abc import Callable

from ipcontrol.errors import InvalidChoice
from ipcontrol.policies.base import Controller, ControllerContext
from ipcontrol.policies.base_pose.policy import BasePosePolicy
from ipcontrol.policies.mixing import MixingController
from ipcontrol.policies.pd import JointPDController


def _rhc_from_context(context: ControllerContext) -> Controller:
    from ipcontrol.tasks.bongo import BongoController  # the task imports the policies

    return BongoController.from_context(context)


_FACTORIES: dict[str, Callable[[ControllerContext], Controller]] = {
    "pd": JointPDController.from_context,
    "base": BasePosePolicy.from_context,
    "mixing": MixingController.from_context,
    "rhc": _rhc_from_context,
}
_DESCRIPTIONS: dict[str, str] = {
    "pd": "gravity compensation plus stiff joint PD servo about the stance (thesis §6.1.1)",
    "base": "base pose policy: modal PD, minimum-variance gravity compensation, CoP-constrained QP (thesis §4.6-4.9)",
    "mixing": "Policy Mixing: lumped-mass balance, posture PD, contact load in one [q̈, λ, τ] solve (§4.3-4.4, §5.4)",
    "rhc": "Informed Priority Control on the bongo-board: receding-horizon task policy over the reduced model "
    "of the base pose policy's closed loop (§4.5, §4.10, §6.2.1)",
}


def controller_names() -> tuple[str, ...]:
    """Names accepted by :func:`make_controller` (and ``--controller``)."""
    return tuple(_FACTORIES)


def controller_description(name: str) -> str:
    """One-line description of a controller."""
    return _DESCRIPTIONS[name]


def make_controller(name: str, context: ControllerContext) -> Controller:
    """Build the controller ``name`` for ``context``.

    Raises:
        InvalidChoice: unknown name (the message lists the valid ones).
    """
    if name not in _FACTORIES:
        raise InvalidChoice("controller", name, controller_names())
    return _FACTORIES[name](context)
