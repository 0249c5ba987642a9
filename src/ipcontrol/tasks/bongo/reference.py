"""The bongo-board task's reference pose, features and state costs (thesis §6.2.1, Table 3.1)."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.models.features import Feature, FeatureMap, pose_features, resolve_features
from ipcontrol.models.reduce import Inflation
from ipcontrol.policies.base_pose.inflation import board_tilt_basis, com_shift_basis
from ipcontrol.systems import PlantSystem
from ipcontrol.tasks.bongo.options import REDUCED_MODELS, BongoOptions
from ipcontrol.world.world import World

STATE_SCALES: dict[str, float] = {"m": 0.05, "rad": 0.05, "m/s": 0.2, "rad/s": 0.2}
"""Default characteristic size of a feature by its unit (the CoM-relative position,
tighter, gets 0.02 m and its rate 0.1 m/s; the roller position ``rhc.roller_scale``)."""


def balanced_reference(world: World, tol: float = 1e-7) -> np.ndarray:
    """The reference pose: the pose closest to the stance (in the tangent-space norm)
    with the CoM over the roller (``com_rel_roller.x = 0``) and every constraint of
    ``world`` kept (feet on the board, rolling), at rest.

    Solved as the inflation of the one-feature target 0 (damped Gauss-Newton on the
    constraint manifold, :class:`~ipcontrol.models.reduce.Inflation`).

    Raises:
        InvalidValue: the search does not reach ``tol`` (message gives the residual).
    """
    system = PlantSystem(world)
    fmap = FeatureMap(world, resolve_features(world, ["com_rel_roller.x"]))
    start = system.reference_state()
    inf = Inflation(system, fmap, start, omega=1e-9, tol=tol, max_iter=30)
    x, res = inf(np.zeros(1))
    if res > tol * 10:
        raise InvalidValue(f"balanced_reference: the CoM could not be put over the roller (residual {res:.3g} m)")
    return np.array(x.qpos)


def reference_pose(world: World, options: BongoOptions) -> np.ndarray:
    """The reference pose of ``task_model.reference`` on ``world``."""
    if options.task_model.reference == "balanced":
        return balanced_reference(world)
    return np.array(world.stance_qpos())


def board_angle_state(world: World, options: BongoOptions) -> bool:
    """Whether the task model gets the ``board.angle`` feature (``task_model.board_state``):
    never twice (the free-body and two-link sets have it)."""
    mode = options.task_model.board_state
    if mode == "off" or (mode == "auto" and world.plant != "contact"):
        return False
    names = [f.name for f in resolve_features(world, [REDUCED_MODELS[options.task_model.reduced_model]])]
    return "board.angle" not in names


def task_pose_features(world: World, options: BongoOptions, q_ref: np.ndarray) -> tuple[Feature, ...]:
    """The pose features of every action axis (:func:`~ipcontrol.models.features.pose_features`):
    ``pose.board_tilt`` and its rate, then, with ``second_action="com_shift"``,
    ``pose.com_shift`` and its rate (each axis's own projection ``Uᵢᵀ Δq / |Uᵢ|²``; the
    joint parts of the two columns have cosine -0.81, so each feature also reads the
    other axis's pose)."""
    feats: tuple[Feature, ...] = pose_features(world, board_tilt_basis(world), q_ref)
    if options.task_model.second_action == "com_shift":
        feats = (*feats, *pose_features(world, com_shift_basis(world), q_ref, 0, "com_shift"))
    return feats


def task_features(world: World, options: BongoOptions, q_ref: np.ndarray) -> tuple[str | Feature, ...]:
    """The task model's features: the reduced feature set, ``board.angle`` where
    :func:`board_angle_state` says so, and the pose features (``task_model.pose_state``)."""
    tm = options.task_model
    feats: tuple[str | Feature, ...] = (REDUCED_MODELS[tm.reduced_model],)
    if board_angle_state(world, options):
        feats = (*feats, "board.angle")
    if tm.pose_state:
        feats = (*feats, *task_pose_features(world, options, q_ref))
    return feats


class FeatureList(Protocol):
    """What :func:`state_weights` reads of a model: its feature names and units."""

    @property
    def features(self) -> tuple[str, ...]: ...

    @property
    def feature_units(self) -> tuple[str, ...]: ...

    @property
    def n_states(self) -> int: ...


def state_weights(model: FeatureList, options: BongoOptions) -> tuple[float, ...]:
    """Diagonal state cost ``1/scale²`` per feature (``rhc.state_scale`` or by unit)."""
    r = options.rhc
    if r.state_scale is not None:
        scales = [float(x) for x in r.state_scale]
        if len(scales) != model.n_states or not all(math.isfinite(x) and x > 0 for x in scales):
            raise InvalidValue(
                f"option rhc.state_scale needs {model.n_states} positive numbers "
                f"({', '.join(model.features)}), got {scales}"
            )
    else:
        scales = []
        second = r.second_action_bound / r.action_bound
        for name, unit in zip(model.features, model.feature_units, strict=True):
            if name.startswith("pose.com_shift"):  # the second axis: its command units are its bound's
                scales.append((1.0 if name.endswith("_rate") else 0.2) * second)
            elif name.startswith("pose."):
                scales.append(1.0 if name.endswith("_rate") else 0.2)
            elif name.startswith("com_rel_roller"):
                scales.append(0.1 if name.endswith("_rate") else 0.02)
            elif name == "roller.x":
                scales.append(r.roller_scale)
            else:
                scales.append(STATE_SCALES.get(unit, 0.1))
    return tuple(1.0 / s**2 for s in scales)
