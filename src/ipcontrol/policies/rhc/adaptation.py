"""Online adaptation of the task model's roller-position column (thesis §5.4 in spirit).

The linear robustness screen (docs/rhc.md) locates the model error that matters on the
§6.3 mass-error trials in ``A``'s ``roller.x`` column, in the CoM-relative rows.  This
module estimates a correction ``δ`` (one entry per adapted row) to those entries online
and rebuilds the condensed QP with the corrected node model.

Per node (``node_ticks`` ticks) the estimator predicts the node's end state from its start
state with the controller's own per-tick model (the observer's ``F``, ``G``, ``g``, with the
commands actually applied, input disturbance included), so that the residual at the end of
the node is what the model did not explain::

    r = x̂_{k+1} − Π(x̂_k, u_k … u_{k+1})  ≈  δ · φ_k,   φ_k = x̂_k[j] − x_ref[j]

(the regressor is the roller position's deviation at the node start; exact for a command
held over the node and an error in exactly that column of the node ``A``).  Each row's
``δ`` is recursive least squares with exponential forgetting ``λ`` per node and a
ridge prior ``ρ`` towards 0::

    S ← λ S + φ²,   T ← λ T + φ r,   δ = clip(T / (S + ρ), ±δ_max)

An external disturbance (a push) is not a column error, but it enters the residual all
the same: one 50 N push at the start of a node moved δ to 20 times its plausible size and
toppled the robot (docs/rhc.md, "Session 4").  So a node whose residual no column error
within the clip can explain, ``|r_i| > δ_max·|φ| + gate·σ_i`` in any adapted row (``σ``:
the per-row residual scale of an undisturbed trial), is left out of the fit and counted
in ``rejected``.  The test does not use the current estimate: a gate on the a-priori
error ``r − δ·φ`` locks itself out once δ is wrong (every informative node is then
rejected; ``tests/test_rhc_adaptation.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc.condensed import condense
from ipcontrol.policies.rhc.model import NodeModel

FloatArray = np.ndarray


@dataclass(frozen=True)
class ColumnEstimate:
    """One node's result: ``delta`` (per adapted row), the node's regressor ``phi`` and
    residual ``residual`` (adapted rows), and ``nodes`` (nodes used so far)."""

    delta: FloatArray
    phi: float
    residual: FloatArray
    nodes: int


class RollerColumnEstimator:
    """Recursive least squares (with forgetting) of a correction to one column of ``A``.

    Args:
        F, G, g: the per-tick model of deviations about ``x_ref``
            (``δx' = F δx + G u + g``; :class:`~ipcontrol.policies.rhc.observer.BiasObserver`'s).
        x_ref: (n,) the model's reference state.
        rows: the adapted rows of ``A``.
        column: the adapted column (``roller.x``).
        node_ticks: ticks per node.
        forgetting: ``λ`` in (0, 1] per node.
        prior: ``ρ`` > 0, the ridge weight [column units² · nodes].
        max_delta: clip ``|δ|`` to this.
        start_tick: ticks before the first node (observer start transient).
        gate: reject a node whose residual exceeds ``max_delta·|φ| + gate·scale`` in
            a row (``inf``: no gate).
        scale: (len(rows),) the residual scale ``σ`` per adapted row (needed with a
            finite ``gate``).
        holdoff: nodes left out after a rejected one (the observer's own transient
            after a disturbance).
        intercept: fit ``r ≈ δ φ + c`` per row, with a constant ``c`` that is not a
            column error and is not used by the plan (an unmodelled constant residual,
            which the plain fit attributes to δ with the sign of φ).
        intercept_prior: ridge weight on ``c`` [nodes].
    """

    def __init__(
        self,
        F: FloatArray,
        G: FloatArray,
        g: FloatArray,
        x_ref: FloatArray,
        rows: Sequence[int],
        column: int,
        node_ticks: int,
        forgetting: float = 0.98,
        prior: float = 1e-4,
        max_delta: float = 0.5,
        start_tick: int = 0,
        gate: float = float("inf"),
        scale: Sequence[float] | None = None,
        holdoff: int = 0,
        intercept: bool = False,
        intercept_prior: float = 1e-6,
    ) -> None:
        self.F, self.G = np.asarray(F, dtype=float), np.asarray(G, dtype=float)
        self.g = np.asarray(g, dtype=float)
        n = self.F.shape[0]
        self.x_ref = np.asarray(x_ref, dtype=float)
        self.rows = tuple(int(r) for r in rows)
        self.column = int(column)
        if not self.rows or not all(0 <= r < n for r in self.rows) or not 0 <= self.column < n:
            raise InvalidValue(f"rows {rows!r} and column {column!r} must be state indices in [0, {n - 1}]")
        if not (isinstance(node_ticks, int) and node_ticks >= 1):
            raise InvalidValue(f"node_ticks must be an integer >= 1, got {node_ticks!r}")
        if not 0 < forgetting <= 1:
            raise InvalidValue(f"forgetting must be in (0, 1], got {forgetting!r}")
        if not (prior > 0 and max_delta > 0):
            raise InvalidValue(f"prior and max_delta must be > 0, got {prior!r}, {max_delta!r}")
        self.node_ticks, self.lam, self.prior, self.max_delta = (
            node_ticks,
            float(forgetting),
            float(prior),
            float(max_delta),
        )
        self.start_tick = int(start_tick)
        if not gate > 0:
            raise InvalidValue(f"gate must be > 0, got {gate!r}")
        self.gate = float(gate)
        if scale is None and np.isfinite(self.gate):
            raise InvalidValue("a finite gate needs the residual scale of each adapted row")
        self.scale = np.ones(len(self.rows)) if scale is None else np.asarray(scale, dtype=float).reshape(-1)
        if self.scale.shape != (len(self.rows),) or not np.all(self.scale > 0):
            raise InvalidValue(f"scale must be {len(self.rows)} positive numbers (one per row), got {scale!r}")
        self.rejected = 0
        if not (isinstance(holdoff, int) and holdoff >= 0):
            raise InvalidValue(f"holdoff must be an integer >= 0, got {holdoff!r}")
        if not intercept_prior > 0:
            raise InvalidValue(f"intercept_prior must be > 0, got {intercept_prior!r}")
        self.holdoff, self.intercept = holdoff, bool(intercept)
        self._skip = 0
        self.offset = np.zeros(len(self.rows))  # c, with intercept=True
        # normal equations over the regressor (φ, 1) (the second only with the intercept)
        self._H = np.zeros((2, 2))
        self._HT = np.zeros((2, len(self.rows)))
        self._ridge = np.diag([self.prior, float(intercept_prior)])
        self.delta = np.zeros(len(self.rows))
        self._S = 0.0
        self._T = np.zeros(len(self.rows))
        self._tick = 0
        self._z: FloatArray | None = None
        self._phi = 0.0
        self.nodes = 0

    @classmethod
    def from_observer(
        cls, observer: Any, rows: Sequence[int], column: int, node_ticks: int, **kw: Any
    ) -> RollerColumnEstimator:
        """On a :class:`~ipcontrol.policies.rhc.observer.BiasObserver`'s per-tick model."""
        return cls(observer.F, observer.G, observer.g, observer.x_ref, rows, column, node_ticks, **kw)

    def update(self, x: FloatArray, u: FloatArray) -> ColumnEstimate | None:
        """Tick with the state estimate ``x`` (absolute) and the command ``u`` that will
        be applied until the next tick (the model's input: command + input disturbance).
        Returns the estimate at the end of a node, else None."""
        dx = np.asarray(x, dtype=float) - self.x_ref
        out = None
        t = self._tick
        self._tick += 1
        if t < self.start_tick:
            return None
        if self._z is not None and (t - self.start_tick) % self.node_ticks == 0:
            r = (dx - self._z)[list(self.rows)]
            phi = self._phi
            if self._skip > 0:  # held off after a disturbance
                self._skip -= 1
            elif np.all(np.abs(r) <= self.max_delta * abs(phi) + self.gate * self.scale):
                if self.intercept:
                    z = np.array([phi, 1.0])
                    self._H = self.lam * self._H + np.outer(z, z)
                    self._HT = self.lam * self._HT + np.outer(z, r)
                    theta = np.linalg.solve(self._H + self._ridge, self._HT)
                    self.delta = np.clip(theta[0], -self.max_delta, self.max_delta)
                    self.offset = theta[1]
                else:
                    self._S = self.lam * self._S + phi * phi
                    self._T = self.lam * self._T + phi * r
                    self.delta = np.clip(self._T / (self._S + self.prior), -self.max_delta, self.max_delta)
                self.nodes += 1
            else:  # not explained by a column error: a disturbance
                self.rejected += 1
                self._skip = self.holdoff
            out = ColumnEstimate(self.delta.copy(), phi, r, self.nodes)
        if (t - self.start_tick) % self.node_ticks == 0:
            self._z = dx.copy()
            self._phi = float(dx[self.column])
        assert self._z is not None
        self._z = self.F @ self._z + self.G @ np.asarray(u, dtype=float) + self.g
        return out


def corrected_model(model: NodeModel, rows: Sequence[int], column: int, delta: FloatArray) -> NodeModel:
    """``model`` with ``A[rows, column] += delta`` (same ``B``, ``x_ref``, ``x_next``)."""
    A = np.array(model.A)
    A[list(rows), column] += np.asarray(delta, dtype=float)
    return NodeModel(A, model.B, model.x_ref, model.x_next)


def recondense(solver: Any, model: NodeModel) -> None:
    """Replace a single-linear-model :class:`~ipcontrol.policies.rhc.RecedingHorizonController`'s
    model and re-condense its QP (same costs and bounds; the warm start and active set
    are kept: the QP's size is unchanged)."""
    if getattr(solver, "_qp", None) is None or (model.n, model.m) != (solver.n, solver.m):
        raise InvalidValue("recondense needs a single-linear-model RecedingHorizonController of the same size")
    solver._fixed = [model] * solver.options.horizon
    solver._qp = condense(solver._fixed, solver.cost, solver._stacked)
