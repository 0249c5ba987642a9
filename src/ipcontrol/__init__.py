"""ipcontrol: Informed Priority Control and automatic model reduction for
force-controlled humanoids, after S. O. Anderson, "The Design of Control
Architectures for Force-Controlled Humanoids Performing Dynamic Tasks"
(CMU-RI-TR-13-14, 2013).

The public entry points, importable from the package (loaded on first use):
:func:`run_trial`, :class:`TrialConfig`, :class:`Push`, :func:`register_controller`,
:func:`controller_names`, :class:`ControllerContext`.

The package is layered, bottom up: base (errors, options) → world → dynamics →
sensors, estimation → systems → models → policies → cascade → tasks and the controller
registry → sim → reports → experiments → cli.  A module imports only its own layer or
below; :data:`ipcontrol._layers.LAYERS` is the table (what each layer holds) and
``tests/test_layers.py`` checks the import graph against it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ipcontrol._version import __version__ as __version__
from ipcontrol.errors import InvalidChoice as InvalidChoice
from ipcontrol.errors import InvalidValue as InvalidValue
from ipcontrol.errors import IPControlError as IPControlError
from ipcontrol.errors import SimulationError as SimulationError

if TYPE_CHECKING:
    from ipcontrol.controllers import controller_names as controller_names
    from ipcontrol.controllers import register_controller as register_controller
    from ipcontrol.experiments.trial import run_trial as run_trial
    from ipcontrol.policies.base import ControllerContext as ControllerContext
    from ipcontrol.sim.config import Push as Push
    from ipcontrol.sim.config import TrialConfig as TrialConfig

_LAZY: dict[str, str] = {
    "run_trial": "ipcontrol.experiments.trial",
    "register_controller": "ipcontrol.controllers",
    "controller_names": "ipcontrol.controllers",
    "ControllerContext": "ipcontrol.policies.base",
    "TrialConfig": "ipcontrol.sim.config",
    "Push": "ipcontrol.sim.config",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ipcontrol' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
