"""The records of the dynamics: KKT and inverse-dynamics solutions, Baumgarte gains,
foot wrenches, the support polygon's hull, the stale-state error, and the descriptor
of the state's quantities computed on first access (see :mod:`ipcontrol.dynamics.state`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue, IPControlError

FloatArray = NDArray[np.float64]


class StaleStateError(IPControlError, RuntimeError):
    """A :class:`DynamicsState` was checked against a ``data`` it was not computed from."""


class KKTSolution(NamedTuple):
    """Constrained accelerations and constraint forces.

    Attributes:
        qacc: generalized accelerations q̈ (nv,) [m/s², rad/s²].
        lam: constraint forces λ (nc,), ordered as :attr:`DynamicsState.constraint_names`
            [N, N·m] (exerted on the robot by its supports).
    """

    qacc: FloatArray
    lam: FloatArray


class InverseSolution(NamedTuple):
    """Torques and constraint forces that produce a given q̈ (least-torque solution).

    Attributes:
        tau: actuator torques (nu,) [N·m].
        lam: constraint forces (nc,) [N, N·m].
        force_residual: ``S τ + Jcᵀ λ - (M q̈ + c - f_passive)`` (nv,) [N, N·m]; zero
            when q̈ is achievable (the unactuated rows can be balanced by λ).
        constraint_residual: ``Jc q̈ + J̇c v`` (nc,) [m/s², rad/s²]; zero when q̈ is
            consistent with the constraints.
    """

    tau: FloatArray
    lam: FloatArray
    force_residual: FloatArray
    constraint_residual: FloatArray


@dataclass(frozen=True)
class Baumgarte:
    """Baumgarte stabilisation of the constraints: ``Jc q̈ = -J̇c v - d·Jc v - k·r``.

    Attributes:
        stiffness: k [1/s²], acting on the residual r [m, rad].
        damping: d [1/s], acting on the constraint velocity Jc v.
    """

    stiffness: float = 0.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.stiffness) and np.isfinite(self.damping)) or self.stiffness < 0 or self.damping < 0:
            raise InvalidValue(f"Baumgarte gains must be finite and >= 0, got {self.stiffness}, {self.damping}")


@dataclass(frozen=True)
class FootWrench:
    """The wrench a support applies to one sole.

    Attributes:
        side: ``"left"`` or ``"right"``.
        force_world: force [N], world frame.
        moment_world: moment about the sole site [N·m], world frame.
        force_sole: the force in the sole frame (x forward along the foot, y to its
            left, z up out of the sole) [N].
        moment_sole: the moment about the sole site in the sole frame [N·m].
        cop_sole: centre of pressure in the sole frame, on the sole's underside
            (x forward, y left) [m]; NaN where the normal force is not positive.
        cop_world: the same point in the world frame [m] (NaN likewise).
    """

    side: str
    force_world: FloatArray
    moment_world: FloatArray
    force_sole: FloatArray
    moment_sole: FloatArray
    cop_sole: FloatArray
    cop_world: FloatArray

    @property
    def normal_force(self) -> float:
        """Force along the sole normal [N] (positive when the support pushes up)."""
        return float(self.force_sole[2])


def convex_hull_2d(points: FloatArray) -> FloatArray:
    """Convex hull of planar points, counter-clockwise, without repeated end point.

    Andrew's monotone chain; collinear points are dropped."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[FloatArray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[FloatArray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


_T = TypeVar("_T")


class _lazy(Generic[_T]):  # noqa: N801 - used as a decorator, like cached_property
    """A quantity computed on first access and kept in the instance's ``__dict__``
    (``functools.cached_property`` without its lock: a state belongs to one tick of
    one controller)."""

    def __init__(self, fn: Callable[[Any], _T]) -> None:
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, cls: type | None = None) -> _lazy[_T]: ...
    @overload
    def __get__(self, obj: object, cls: type | None = None) -> _T: ...
    def __get__(self, obj: object | None, cls: type | None = None) -> _T | _lazy[_T]:
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value
