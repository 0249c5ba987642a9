"""The state estimators by name (a trial's ``estimator``; docs/failure_analysis.md)."""

from __future__ import annotations

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import KinematicEstimator
from ipcontrol.world.world import World

ESTIMATORS: tuple[str, ...] = ("sensors", "truth", "learned", "no-roller-sensor")
"""``sensors``: :class:`KinematicEstimator` (the plate reads the roller); ``truth``: the
simulator's state; ``learned``: the plate read through a learned observation model
(:class:`~ipcontrol.estimation.roller.LearnedObservationEstimator`, §6.4.1);
``no-roller-sensor``: the roller from the foot loads and the plank's inertia
(:class:`~ipcontrol.estimation.roller.ForceRollerEstimator`, §6.4.1)."""
ROLLER_ESTIMATORS: tuple[str, ...] = ("learned", "no-roller-sensor")
"""The estimators that need the bongo-board."""


def check_estimator(kind: str, observation_model: str, task: str) -> None:
    """Refuse a bad combination of estimator, observation model folder and task.

    Raises:
        InvalidChoice: an unknown estimator.
        InvalidValue: ``learned`` without a model folder (or a folder without a model),
            a model folder with another estimator, or a roller estimator off the
            bongo-board.
    """
    if kind not in ESTIMATORS:
        raise InvalidChoice("estimator", kind, ESTIMATORS)
    if not isinstance(observation_model, str):
        raise InvalidValue(f"observation_model must be a folder (a string), got {observation_model!r}")
    if kind in ROLLER_ESTIMATORS and task != "bongo":
        raise InvalidValue(f"estimator {kind!r} needs the bongo task (a roller), got task {task!r}")
    if kind == "learned":
        if not observation_model:
            raise InvalidValue(
                "estimator 'learned' needs an observation model folder (--observation-model DIR, "
                "written by 'ipcontrol observation-model --out DIR')"
            )
        from ipcontrol.estimation.observation import load_observation_model

        load_observation_model(observation_model)
    elif observation_model:
        raise InvalidValue(
            f"an observation model ({observation_model!r}) is read by estimator 'learned' only, not {kind!r}"
        )


def make_estimator(
    kind: str, world: World, observation_model: str = "", joint_velocity_cutoff_hz: float = 0.0
) -> KinematicEstimator | None:
    """The estimator ``kind`` on the controller's ``world`` (None for ``truth``, which
    reads no sensor: ``joint_velocity_cutoff_hz`` does not apply to it)."""
    if kind not in ESTIMATORS:
        raise InvalidChoice("estimator", kind, ESTIMATORS)
    if kind == "truth":
        return None
    if kind == "learned":
        from ipcontrol.estimation.observation import load_observation_model
        from ipcontrol.estimation.roller import LearnedObservationEstimator

        return LearnedObservationEstimator(
            world, load_observation_model(observation_model), joint_velocity_cutoff_hz=joint_velocity_cutoff_hz
        )
    if kind == "no-roller-sensor":
        from ipcontrol.estimation.roller import ForceRollerEstimator

        return ForceRollerEstimator(world, joint_velocity_cutoff_hz=joint_velocity_cutoff_hz)
    return KinematicEstimator(world, joint_velocity_cutoff_hz=joint_velocity_cutoff_hz)
