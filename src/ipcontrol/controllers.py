"""The controller registry: name → factory, options class and description.

A trial names its controller (``TrialConfig.controller``, ``--controller``);
:func:`ipcontrol.run_trial` resolves the name here.  Each entry has

- a factory ``ControllerContext -> Controller``;
- an options class: an :class:`~ipcontrol.options.OptionGroup` (frozen, nested, with
  units and docs); :func:`make_controller` builds ``context.options`` from
  ``config.controller_options`` with :func:`~ipcontrol.options.from_dict`, so a bad key
  or value raises :class:`~ipcontrol.options.InvalidOption` naming the key;
- a one-line description, and whether the controller builds models of the loop beneath
  it (``builds_models``: with ``mass_error_scope="models"`` its running model is then
  exact and only its model world carries the mass errors).

Built in: ``pd``, ``base``, ``mixing``, ``rhc``, ``switch`` (imported when first used, so listing
the names imports no controller).  A user registers their own with
:func:`register_controller` and runs it by name, or hands a controller object or factory
straight to :func:`ipcontrol.run_trial`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.options import OptionGroup, from_dict, to_dict
from ipcontrol.policies.base import Controller, ControllerContext, ControllerFactory

__all__ = [
    "NoOptions",
    "controller_builds_models",
    "controller_description",
    "controller_factory",
    "controller_names",
    "controller_options",
    "make_controller",
    "options_data",
    "register_controller",
    "resolve_options",
    "unregister_controller",
]


@dataclass(frozen=True)
class NoOptions(OptionGroup):
    """The options of a controller that has none."""


@dataclass(frozen=True)
class _Entry:
    factory: Callable[[], ControllerFactory]
    options: Callable[[], type]
    description: str
    builds_models: bool


_REGISTRY: dict[str, _Entry] = {}


def register_controller(
    name: str,
    factory: ControllerFactory,
    *,
    options: type[OptionGroup] | None,
    description: str,
    builds_models: bool = False,
    replace: bool = False,
) -> None:
    """Register a controller under ``name``.

    Args:
        name: the name trials give it (``TrialConfig.controller``); no whitespace.
        factory: ``ControllerContext -> Controller``; it reads its options from
            ``context.options`` (an instance of ``options``).
        options: its options class (None: :class:`NoOptions`).
        description: one line.
        builds_models: it builds models of the loop beneath it (module docstring).
        replace: replace an existing entry of that name (otherwise that is an error).

    Raises:
        InvalidValue: a bad name, a name already taken, a factory that is not callable
            or an options class that is not an OptionGroup.
    """
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise InvalidValue(f"a controller name must be a non-empty string without spaces, got {name!r}")
    if name in _REGISTRY and not replace:
        raise InvalidValue(f"controller {name!r} is already registered (pass replace=True to replace it)")
    if not callable(factory):
        raise InvalidValue(f"the factory of controller {name!r} must be callable, got {factory!r}")
    cls = NoOptions if options is None else options
    if not (isinstance(cls, type) and issubclass(cls, OptionGroup)):
        raise InvalidValue(f"the options of controller {name!r} must be an OptionGroup class, got {options!r}")
    _REGISTRY[name] = _Entry(lambda: factory, lambda: cls, str(description), bool(builds_models))


def unregister_controller(name: str) -> None:
    """Remove a registered controller.

    Raises:
        InvalidChoice: unknown name (the message lists the valid ones).
    """
    _entry(name)
    del _REGISTRY[name]


def _entry(name: str) -> _Entry:
    entry = _REGISTRY.get(name)
    if entry is None:
        raise InvalidChoice("controller", name, controller_names())
    return entry


def controller_names() -> tuple[str, ...]:
    """Names accepted by :func:`make_controller` (and ``--controller``)."""
    return tuple(_REGISTRY)


def controller_description(name: str) -> str:
    """One-line description of a controller."""
    return _entry(name).description


def controller_options(name: str) -> type[OptionGroup]:
    """The options class of a controller (its fields are the ``controller_options``
    keys)."""
    return _entry(name).options()  # type: ignore[return-value]


def controller_builds_models(name: str) -> bool:
    """Whether the controller builds models of the loop beneath it."""
    return _entry(name).builds_models


def resolve_options(name: str, data: Mapping[str, Any] | None = None) -> OptionGroup:
    """The controller's options from plain data (``config.controller_options``).

    Raises:
        InvalidChoice: unknown controller name.
        InvalidOption: an unknown key or a bad value.
    """
    return from_dict(controller_options(name), dict(data or {}))


def options_data(options: OptionGroup) -> dict[str, Any]:
    """What a trial records as its ``controller_options``: the resolved options
    (:func:`~ipcontrol.options.to_dict`)."""
    return to_dict(options)


def make_controller(name: str, context: ControllerContext, options: Any = None) -> Controller:
    """Build the controller ``name`` for ``context``, with ``context.options`` set to
    its resolved options (``options``, else :func:`resolve_options` of
    ``context.config.controller_options``).

    Raises:
        InvalidChoice: unknown name (the message lists the valid ones).
        InvalidOption: a bad option key or value (it names the key).
    """
    entry = _entry(name)
    if options is None:
        options = resolve_options(name, context.config.controller_options)
    return entry.factory()(dataclasses.replace(context, options=options))


def controller_factory(name: str, options: Any = None) -> ControllerFactory:
    """A factory ``ControllerContext -> Controller`` for the registered controller
    ``name`` (what :func:`ipcontrol.sim.simulate` is handed); its ``builds_models``
    attribute is the entry's."""
    entry = _entry(name)

    def build(context: ControllerContext) -> Controller:
        return make_controller(name, context, options)

    build.builds_models = entry.builds_models  # type: ignore[attr-defined]
    build.__qualname__ = build.__name__ = f"make_{name}"
    return build


# ---------------------------------------------------------------------- built-in controllers
def _pd() -> tuple[type, ControllerFactory]:
    from ipcontrol.policies.pd import JointPDController, PDOptions

    return PDOptions, JointPDController.from_context


def _base() -> tuple[type, ControllerFactory]:
    from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy

    return BasePolicyOptions, BasePosePolicy.from_context


def _mixing() -> tuple[type, ControllerFactory]:
    from ipcontrol.policies.mixing import MixingController, MixingOptions

    return MixingOptions, MixingController.from_context


def _rhc() -> tuple[type, ControllerFactory]:
    from ipcontrol.tasks.bongo import BongoController, BongoOptions

    return BongoOptions, BongoController.from_context


def _switch() -> tuple[type, ControllerFactory]:
    from ipcontrol.tasks.bongo.switch import SwitchController
    from ipcontrol.tasks.bongo.switch_options import SwitchOptions

    return SwitchOptions, SwitchController.from_context


def _builtin(name: str, load: Callable[[], tuple[type, ControllerFactory]], description: str, models: bool) -> None:
    _REGISTRY[name] = _Entry(lambda: load()[1], lambda: load()[0], description, models)


_builtin("pd", _pd, "gravity compensation plus stiff joint PD servo about the stance (thesis §6.1.1)", False)
_builtin(
    "base",
    _base,
    "base pose policy: modal PD, minimum-variance gravity compensation, CoP-constrained QP (thesis §4.6-4.9)",
    False,
)
_builtin(
    "mixing",
    _mixing,
    "Policy Mixing: lumped-mass balance, posture PD, contact load in one [q̈, λ, τ] solve (§4.3-4.4, §5.4)",
    False,
)
_builtin(
    "rhc",
    _rhc,
    "Informed Priority Control on the bongo-board: receding-horizon task policy over the reduced model "
    "of the base pose policy's closed loop (§4.5, §4.10, §6.2.1)",
    True,
)
_builtin(
    "switch",
    _switch,
    "Informed Priority Control on the bongo-board: mode-switching task policy (two mirrored poses, "
    "hybrid model, minimax DP, SVM plane) over the base pose policy (§4.11, §6.3.1)",
    True,
)
