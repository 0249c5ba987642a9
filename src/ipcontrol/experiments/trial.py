"""Run a trial: the controller named by the configuration (through the registry,
:mod:`ipcontrol.controllers`), or a controller object or factory handed in."""

from __future__ import annotations

from ipcontrol.controllers import controller_builds_models, controller_factory, controller_names, options_data
from ipcontrol.controllers import resolve_options as _resolve_options
from ipcontrol.policies.base import Controller, ControllerFactory
from ipcontrol.sim.config import TrialConfig
from ipcontrol.sim.result import TrialResult
from ipcontrol.sim.runner import simulate
from ipcontrol.tasks.seesaw.rocking import rocking_summary


def _task_summary(result: TrialResult) -> TrialResult:
    """``result`` with its task's own summary entries: on the seesaw the plank's end
    switches and rock-backs (:func:`ipcontrol.tasks.seesaw.rocking.rocking_summary`)."""
    if result.config.task == "seesaw" and len(result.trace):
        result.summary.update(rocking_summary(result.trace))
    return result


def resolve_config(config: TrialConfig) -> TrialConfig:
    """``config`` with its ``controller_options`` resolved: every option of the named
    controller with its value (:func:`ipcontrol.controllers.options_data`), so that the
    config re-runs the trial exactly however its options were given.

    Raises:
        InvalidChoice: an unknown controller name (the message lists the valid ones).
        InvalidOption: a bad option key or value (it names the key).
    """
    config.validate(controller_names())
    options = _resolve_options(config.controller, config.controller_options)
    return config.replace(controller_options=options_data(options))


def run_trial(
    config: TrialConfig,
    controller: Controller | ControllerFactory | None = None,
    *,
    progress: bool = False,
) -> TrialResult:
    """Run one trial and return its (resolved) config, trace and summary.

    Args:
        config: the trial (validated here).
        controller: None -- the registered controller ``config.controller`` with
            ``config.controller_options`` (the result's config records the resolved
            options); else a controller object or a factory ``ControllerContext ->
            Controller`` (:func:`ipcontrol.sim.simulate`), and ``config.controller`` is
            only the name the trial is recorded under.
        progress: draw a progress bar on stderr.

    On the seesaw the summary also has ``board_end_switches``, ``board_rock_backs``
    and ``board_rest_sides`` (:func:`ipcontrol.tasks.seesaw.rocking.rocking_summary`).

    Raises:
        InvalidValue, InvalidChoice: a bad configuration.
        InvalidOption: a bad controller option (it names the key).
    """
    if controller is not None:
        return _task_summary(simulate(config, controller, progress=progress))
    config.validate(controller_names())
    options = _resolve_options(config.controller, config.controller_options)
    config = config.replace(controller_options=options_data(options))
    factory = controller_factory(config.controller, options)
    result = simulate(config, factory, builds_models=controller_builds_models(config.controller), progress=progress)
    return _task_summary(result)
