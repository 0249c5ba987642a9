"""The controller registry: name → factory, description and options class.

A minimal version over :mod:`ipcontrol.policies.registry` (``controller_names``,
``controller_description``, ``make_controller``) plus :func:`controller_options`."""

from __future__ import annotations

from typing import Any

from ipcontrol.errors import InvalidChoice
from ipcontrol.policies.registry import controller_description as controller_description
from ipcontrol.policies.registry import controller_names as controller_names
from ipcontrol.policies.registry import make_controller as make_controller


def controller_options(name: str) -> type[Any]:
    """The options class of the controller ``name``.

    Raises:
        InvalidChoice: an unknown name (the message lists the valid ones).
    """
    if name == "pd":
        from ipcontrol.policies.pd import PDGains

        return PDGains
    if name == "base":
        from ipcontrol.policies.base_pose.policy import BasePolicyOptions

        return BasePolicyOptions
    if name == "mixing":
        from ipcontrol.policies.mixing.options import MixingOptions

        return MixingOptions
    if name == "rhc":
        from ipcontrol.cascade.bongo import BongoOptions

        return BongoOptions
    raise InvalidChoice("controller", name, controller_names())
