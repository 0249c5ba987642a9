"""The context a trial's controller is built from: the worlds and the model errors.

:func:`controller_context` draws the trial's model errors once
(:func:`ipcontrol.world.model_errors.draw_model_errors`) and builds the controller's
world and the model-building world from them, following ``config.mass_error_scope``:

=====================  ==========================  ===================================
scope                  controller's world           model world (``model_world``)
=====================  ==========================  ===================================
``"controller"``       perturbed masses             perturbed masses
``"models"``, builds   exact masses                 perturbed masses
models
``"models"``, builds   perturbed masses             perturbed masses
no models
=====================  ==========================  ===================================

Every world is its own instance of the trial's description (none is the plant's).
"""

from __future__ import annotations

from ipcontrol.policies.base import ControllerContext
from ipcontrol.sim.config import TrialConfig
from ipcontrol.world.model_errors import ModelErrors, draw_model_errors
from ipcontrol.world.world import World
from ipcontrol.world.worlds import world_xml


def plant_world_for(config: TrialConfig) -> World:
    """The plant's world of a trial (task, plant fidelity and physics settings)."""
    return World(world_xml(config.task, config.plant, config.physics, robot=config.robot))


def model_errors_for(config: TrialConfig, world: World | None = None) -> ModelErrors:
    """The model errors of the trial ``config`` (the numbers :func:`controller_context`
    hands its controller): :func:`~ipcontrol.world.model_errors.draw_model_errors` with
    the trial's seed, mass error, CoM offset and scope, on ``world`` (default: the
    trial's plant world)."""
    world = world if world is not None else plant_world_for(config)
    return draw_model_errors(
        world,
        seed=config.seed,
        mass_error=config.mass_error,
        com_offset_m=config.com_offset_m,
        scope=config.mass_error_scope,
        model_from=config.model_from,
    )


def controller_context(
    config: TrialConfig, plant_world: World | None = None, *, builds_models: bool = False
) -> ControllerContext:
    """The context a trial builds its controller from (``options`` left None: the
    registry's :func:`ipcontrol.controllers.make_controller` resolves them).

    Args:
        config: the trial.
        plant_world: the plant's world (default: :func:`plant_world_for`); only its
            description is used.
        builds_models: the controller builds models of the loop beneath it; with
            ``mass_error_scope="models"`` only its model world carries the mass errors.
    """
    world = plant_world if plant_world is not None else plant_world_for(config)
    errors = model_errors_for(config, world)
    models_only = errors.scope == "models" and builds_models
    controller_world = world.instance() if models_only else errors.perturbed(world)
    return ControllerContext(
        world=controller_world,
        config=config,
        com_offset=errors.com_offset.copy(),
        model_world=errors.perturbed(world),
        model_errors=errors,
    )
