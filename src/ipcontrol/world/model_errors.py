"""Model errors of a trial (thesis §6.3): the controller's model differs from the plant
by seeded link-mass factors and a CoM offset.

They are drawn once, by :func:`draw_model_errors`, into a frozen :class:`ModelErrors`
record; :meth:`ModelErrors.perturbed` gives a world instance carrying them.  The
simulation hands the record and the perturbed world to the controller it builds
(:class:`ipcontrol.policies.base.ControllerContext`), so whoever builds models uses the
same numbers without drawing them again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.world.world import World, refresh_subtree_masses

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
        identified: an identified model (:func:`load_identified_model`) that replaces
            the drawn masses: per body name, its mass [kg], CoM in the body frame [m],
            principal inertia [kg·m²] and the principal axes' quaternion; ``None``
            when the masses are drawn.  ``mass_factors`` are then its masses over the
            plant's.
        joint_offsets: identified encoder zero offsets by joint name [rad]
            (:func:`load_identified_offsets`), subtracted from the joint angles the
            controller reads; ``None``: none.
    """

    mass_error: float
    mass_factors: np.ndarray
    com_offset: np.ndarray
    scope: str
    seed: int
    identified: dict[str, dict[str, Any]] | None = field(default=None, repr=False)
    joint_offsets: dict[str, float] | None = None

    @property
    def masses_perturbed(self) -> bool:
        """Whether any link mass differs from the plant's."""
        return self.mass_error > 0 or self.identified is not None

    def perturbed(self, world: World) -> World:
        """A fresh instance of ``world``'s description with the mass factors applied
        (a plain instance when ``mass_error`` is 0), or with the identified model's
        inertias written in."""
        out = world.instance()
        if self.identified is not None:
            apply_identified(out, self.identified)
        elif self.masses_perturbed:
            out.scale_masses(self.mass_factors)
        return out


IDENTIFIED_MODEL_FILE = "identified_model.json"
"""The file ``ipcontrol calibrate inertial --out DIR`` writes the identified model to,
and ``run --model-from DIR`` reads."""
IDENTIFIED_OFFSETS_FILE = "recalibrate.json"
"""The file ``ipcontrol calibrate recalibrate --out DIR`` writes its fit to; ``run
--model-from DIR`` reads the recovered zero offsets from it."""


def load_identified_offsets(path: str | Path) -> dict[str, float]:
    """The encoder zero offsets a recalibration identified (joint name → [rad]), from
    ``path`` (a folder holding :data:`IDENTIFIED_OFFSETS_FILE`, or the file).

    Raises:
        InvalidValue: no such file, or not a recalibration's fit.
    """
    p = Path(path)
    if p.is_dir():
        p = p / IDENTIFIED_OFFSETS_FILE
    try:
        params = json.loads(p.read_text())["groups"]["zero_offset"]["parameters"]
        out = {str(j): float(v["recovered"]) for j, v in params.items()}
        if not all(np.isfinite(x) and abs(x) < 0.5 for x in out.values()):
            raise ValueError("offsets must be finite and within ±0.5 rad")
    except OSError as err:
        raise InvalidValue(f"cannot read the identified offsets {str(p)!r}: {err.strerror or err}") from None
    except (ValueError, KeyError, TypeError) as err:
        raise InvalidValue(f"{str(p)!r} is not a recalibration's fit ({type(err).__name__}: {err})") from None
    return out


def load_model_from(path: str | Path) -> tuple[dict[str, dict[str, Any]] | None, dict[str, float] | None]:
    """What a ``--model-from`` folder holds: the identified model
    (:data:`IDENTIFIED_MODEL_FILE`) and the identified zero offsets
    (:data:`IDENTIFIED_OFFSETS_FILE`), each ``None`` when its file is absent.

    Raises:
        InvalidValue: the folder holds neither, or a file that is not what it should be.
    """
    p = Path(path)
    if not p.is_dir():
        if p.name == IDENTIFIED_OFFSETS_FILE:
            return None, load_identified_offsets(p)
        return load_identified_model(p), None
    bodies = load_identified_model(p) if (p / IDENTIFIED_MODEL_FILE).is_file() else None
    offsets = load_identified_offsets(p) if (p / IDENTIFIED_OFFSETS_FILE).is_file() else None
    if bodies is None and offsets is None:
        raise InvalidValue(
            f"cannot read the identified model {str(p)!r}: it holds neither {IDENTIFIED_MODEL_FILE} "
            f"('ipcontrol calibrate inertial --out DIR') nor {IDENTIFIED_OFFSETS_FILE} "
            "('ipcontrol calibrate recalibrate --out DIR')"
        )
    return bodies, offsets


def load_identified_model(path: str | Path) -> dict[str, dict[str, Any]]:
    """The identified model in ``path`` (a folder holding :data:`IDENTIFIED_MODEL_FILE`,
    or the file): ``{"bodies": {name: {"mass", "ipos", "inertia", "iquat"}}}``'s bodies.

    Raises:
        InvalidValue: no such file, or not an identified model.
    """
    p = Path(path)
    if p.is_dir():
        p = p / IDENTIFIED_MODEL_FILE
    try:
        doc = json.loads(p.read_text())
        bodies = doc["bodies"]
        for name, b in bodies.items():
            if not (float(b["mass"]) > 0 and len(b["ipos"]) == 3 and len(b["inertia"]) == 3 and len(b["iquat"]) == 4):
                raise ValueError(name)
    except OSError as err:
        raise InvalidValue(f"cannot read the identified model {str(p)!r}: {err.strerror or err}") from None
    except (ValueError, KeyError, TypeError) as err:
        raise InvalidValue(f"{str(p)!r} is not an identified model ({type(err).__name__}: {err})") from None
    return dict(bodies)


def apply_identified(world: World, bodies: dict[str, dict[str, Any]]) -> None:
    """Write an identified model's inertias into ``world`` (in place), by body name.

    Raises:
        InvalidChoice: a body the world does not have.
    """
    m = world.model
    for name, b in bodies.items():
        bid = m.body(name).id if name in {m.body(i).name for i in range(m.nbody)} else -1
        if bid < 0:
            raise InvalidChoice("body", name, [m.body(i).name for i in range(1, m.nbody)])
        m.body_mass[bid] = float(b["mass"])
        m.body_ipos[bid] = np.asarray(b["ipos"], dtype=float)
        m.body_inertia[bid] = np.asarray(b["inertia"], dtype=float)
        m.body_iquat[bid] = np.asarray(b["iquat"], dtype=float)
    refresh_subtree_masses(m)


def draw_model_errors(
    world: World,
    *,
    seed: int,
    mass_error: float = 0.0,
    com_offset_m: float = 0.0,
    scope: str = "models",
    model_from: str = "",
) -> ModelErrors:
    """Draw a trial's model errors: every humanoid link mass scaled by a factor uniform
    in [1 - ``mass_error``, 1 + ``mass_error``] from :func:`model_error_stream`, and a
    lateral (world x) CoM offset of ``com_offset_m``.  With ``model_from`` (a folder
    or file, :func:`load_model_from`) the identified model replaces the drawn masses
    and the identified zero offsets are recorded.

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
    identified, joint_offsets = load_model_from(model_from) if model_from else (None, None)
    if joint_offsets is not None:
        for joint in joint_offsets:
            if joint not in world.actuated_joints:
                raise InvalidChoice("joint", joint, world.actuated_joints)
    if identified is not None:
        probe = world.instance()
        apply_identified(probe, identified)
        plant = world.model.body_mass
        factors = np.where(plant > 0, probe.model.body_mass / np.where(plant > 0, plant, 1.0), 1.0)
    elif mass_error > 0:
        ids = world.humanoid_body_ids()
        factors[ids] = model_error_stream(seed).uniform(1 - mass_error, 1 + mass_error, size=len(ids))
    factors.setflags(write=False)
    offset = np.array([com_offset_m, 0.0, 0.0])
    offset.setflags(write=False)
    return ModelErrors(float(mass_error), factors, offset, scope, int(seed), identified, joint_offsets)
