"""Reference tracking for the receding-horizon controller: the steady state of a target.

A target on some features, e.g. ``com.x = 0.03``, is met without offset only if the
cost pulls towards a state the model can *hold*, with the action that holds it: the
steady state ``(x_ss, u_ss)`` of the node model ``x' = x_next + A (x − x_ref) + B u``
(:class:`~ipcontrol.policies.rhc.model.NodeModel`) with the target rows met,

    x_ss = x_next + A (x_ss − x_ref) + B u_ss,      x_ss[i] = r_i  (i: the targeted features),

optionally with some actions fixed too (``u_ss[j] = s_j``).  In the deviations
``ξ = x_ss − x_ref`` this is the linear system

    [ I − A   −B ] [ξ   ]   [ x_next − x_ref ]
    [ S_x      0 ] [u_ss] = [ r − S_x x_ref  ]
    [ 0       S_u]          [ s              ]

(the target calculation of offset-free MPC, e.g. Muske & Badgwell 2002; Rawlings &
Mayne §1.5).  :func:`steady_state` solves it by least squares: the solution when it is
unique, the minimum-norm ``(ξ, u_ss)`` when it is not (fewer targets than the model has
actions to spare), and :class:`UnreachableTarget` when no state and action meet it (the
residual names the rows that cannot be met).  The receding-horizon cost then penalises
``x − x_ss`` and ``u − u_ss`` (:meth:`RecedingHorizonController.set_reference
<ipcontrol.policies.rhc.controller.RecedingHorizonController.set_reference>`,
:meth:`~ipcontrol.policies.rhc.controller.RecedingHorizonController.track`), so the
closed loop settles at the target with no steady-state error on the model.

:class:`~ipcontrol.policies.rhc.tracking_policy.TrackingPolicy` is a cascade level built
on this: the RHC over the reduced model of the loop beneath it, holding its features at
a target (the task policy of the CoM-shift example in docs/cascade.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.rhc.model import NodeModel

FloatArray = np.ndarray


Target = Mapping[str, float] | Mapping[int, float] | Mapping[str | int, float]
"""A target: feature (or action) → value, keyed by name or by index."""


class UnreachableTarget(InvalidValue):
    """No steady state of the model meets the target."""


@dataclass(frozen=True)
class SteadyState:
    """A steady state ``(x, u)`` of a node model meeting a target.

    Attributes:
        x: (n,) the state (feature coordinates, absolute).
        u: (m,) the action that holds it.
        unique: whether the target fixes the steady state (else it is the minimum-norm
            one in the deviations ``(x − x_ref, u)``).
        residual: largest residual of the steady-state equations and the target rows.
    """

    x: FloatArray
    u: FloatArray
    unique: bool
    residual: float


def _rows(target: Target, names: Sequence[str] | None, size: int, what: str) -> list[tuple[int, float]]:
    """``[(index, value)]`` of a target keyed by index or by name."""
    out: list[tuple[int, float]] = []
    for key, value in target.items():
        if isinstance(key, str):
            if names is None:
                raise InvalidValue(f"a {what} target by name ({key!r}) needs the {what} names")
            if key not in names:
                raise InvalidChoice(f"{what} of the target", key, tuple(names))
            i = list(names).index(key)
        elif isinstance(key, int | np.integer) and 0 <= int(key) < size:
            i = int(key)
        else:
            raise InvalidValue(f"{what} target index {key!r} is not in [0, {size - 1}]")
        v = float(value)
        if not np.isfinite(v):
            raise InvalidValue(f"{what} target {key!r} = {value!r} is not finite")
        if any(j == i for j, _ in out):
            raise InvalidValue(f"{what} {key!r} is targeted twice")
        out.append((i, v))
    return out


def single_model(models: Sequence[NodeModel] | None) -> NodeModel:
    """The one linear model of a fixed horizon (``models``: one per node, all equal).

    Raises:
        InvalidValue: no fixed models (a callable model) or a time-varying horizon:
            a steady state is that of one linear model.
    """
    if models:
        first = models[0]
        same = all(
            m is first or all(np.array_equal(getattr(m, k), getattr(first, k)) for k in ("A", "B", "x_ref", "x_next"))
            for m in models
        )
        if same:
            return first
    raise InvalidValue("a steady state needs one fixed linear model; give the reference as set_reference(x, u)")


def steady_state(
    model: NodeModel,
    target: Target,
    names: Sequence[str] | None = None,
    action_target: Target | None = None,
    action_names: Sequence[str] | None = None,
    tol: float = 1e-9,
) -> SteadyState:
    """The steady state of ``model`` with ``target`` met (module docstring).

    Args:
        model: the node model.
        target: feature → value (absolute, the features' units), keyed by feature name
            (with ``names``) or index.
        names: the model's feature names (e.g. a reduced model's ``features``).
        action_target: action → value, for actions to hold at a given value.
        action_names: the model's action names (for ``action_target`` by name).
        tol: the largest residual, relative to the right-hand side's size, of a target
            that counts as met.

    Raises:
        UnreachableTarget: no steady state meets the target (the message names the
            rows that cannot be met and by how much).
        InvalidValue, InvalidChoice: a bad key or value.
    """
    n, m = model.n, model.m
    xs = _rows(target, names, n, "feature")
    us = _rows(action_target or {}, action_names, m, "action")
    if not xs and not us:
        raise InvalidValue("a target needs at least one feature (or action) value")
    A, B = model.A, model.B
    rows = [np.hstack([np.eye(n) - A, -B])]
    rhs = [model.x_next - model.x_ref]
    labels = [f"steady state of {names[i] if names else f'x[{i}]'}" for i in range(n)]
    for i, v in xs:
        row = np.zeros(n + m)
        row[i] = 1.0
        rows.append(row[None, :])
        rhs.append(np.array([v - model.x_ref[i]]))
        labels.append(f"target {names[i] if names else f'x[{i}]'} = {v:g}")
    for j, v in us:
        row = np.zeros(n + m)
        row[n + j] = 1.0
        rows.append(row[None, :])
        rhs.append(np.array([v]))
        labels.append(f"action target {action_names[j] if action_names else f'u[{j}]'} = {v:g}")
    E, b = np.vstack(rows), np.concatenate(rhs)
    z, _res, rank, _sv = np.linalg.lstsq(E, b, rcond=None)
    miss = np.abs(E @ z - b)
    scale = max(1.0, float(np.max(np.abs(b))))
    worst = float(np.max(miss))
    if not np.all(np.isfinite(z)) or worst > tol * scale:
        bad = [f"{labels[k]} (by {miss[k]:.3g})" for k in np.flatnonzero(miss > tol * scale)]
        raise UnreachableTarget(
            "no steady state of the model meets the target: "
            + "; ".join(bad)
            + " -- target fewer features, or features the actions can move and hold"
        )
    return SteadyState(model.x_ref + z[:n], z[n:].copy(), bool(rank == n + m), worst)
