"""Model errors of a trial (thesis §6.3): the controller's model differs from the plant
by seeded link-mass factors and a CoM offset.

They are drawn once, by :func:`draw_model_errors`, into a frozen :class:`ModelErrors`
record; :meth:`ModelErrors.perturbed` gives a world instance carrying them.  The
simulation hands the record and the perturbed world to the controller it builds
(:class:`ipcontrol.policies.base.ControllerContext`), so whoever builds models uses the
same numbers without drawing them again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.world.world import World

MASS_ERROR_SCOPES: tuple[str, ...] = ("models", "controller")
"""Who sees the perturbed link masses: ``"models"`` -- only the model building of a
controller that builds models (its running model is exact; a controller that builds no
models sees them in its whole model); ``"controller"`` -- the controller's whole model."""


def model_error_stream(seed: int) -> np.random.Generator:
    """The generator the mass factors are drawn from: the first of the three streams
    spawned from ``numpy.random.SeedSequence(seed)`` (the simulation's sensor noise uses
    the second), so a trial seed gives the same masses whatever else the trial draws."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])


@dataclass(frozen=True)
class ModelErrors:
    """What was drawn for one trial.

    Attributes:
        mass_error: the half-width of the uniform mass factors (0: exact masses).
        mass_factors: one factor per body of the world (``nbody``; 1 for bodies that are
            not the humanoid's, and everywhere when ``mass_error`` is 0); read-only.
        com_offset: offset added to the controller's CoM estimate, world frame [m].
        scope: who sees the perturbed masses (:data:`MASS_ERROR_SCOPES`).
        seed: the trial seed the factors were drawn from.
    """

    mass_error: float
    mass_factors: np.ndarray
    com_offset: np.ndarray
    scope: str
    seed: int

    @property
    def masses_perturbed(self) -> bool:
        """Whether any link mass differs from the plant's."""
        return self.mass_error > 0

    def perturbed(self, world: World) -> World:
        """A fresh instance of ``world``'s description with the mass factors applied
        (a plain instance when ``mass_error`` is 0)."""
        out = world.instance()
        if self.masses_perturbed:
            out.scale_masses(self.mass_factors)
        return out


def draw_model_errors(
    world: World,
    *,
    seed: int,
    mass_error: float = 0.0,
    com_offset_m: float = 0.0,
    scope: str = "models",
) -> ModelErrors:
    """Draw a trial's model errors: every humanoid link mass scaled by a factor uniform
    in [1 - ``mass_error``, 1 + ``mass_error``] from :func:`model_error_stream`, and a
    lateral (world x) CoM offset of ``com_offset_m``.

    Raises:
        InvalidValue: ``mass_error`` outside [0, 0.9] or a non-finite offset.
        InvalidChoice: an unknown scope (the message lists :data:`MASS_ERROR_SCOPES`).
    """
    if scope not in MASS_ERROR_SCOPES:
        raise InvalidChoice("mass error scope", scope, MASS_ERROR_SCOPES)
    if not np.isfinite(mass_error) or not 0.0 <= mass_error <= 0.9:
        raise InvalidValue(f"mass_error must be a finite number in [0, 0.9], got {mass_error!r}")
    if not np.isfinite(com_offset_m):
        raise InvalidValue(f"com_offset_m must be a finite number [m], got {com_offset_m!r}")
    factors = np.ones(world.model.nbody)
    if mass_error > 0:
        ids = world.humanoid_body_ids()
        factors[ids] = model_error_stream(seed).uniform(1 - mass_error, 1 + mass_error, size=len(ids))
    factors.setflags(write=False)
    offset = np.array([com_offset_m, 0.0, 0.0])
    offset.setflags(write=False)
    return ModelErrors(float(mass_error), factors, offset, scope, int(seed))
