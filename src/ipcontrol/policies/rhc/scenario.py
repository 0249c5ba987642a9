"""A scenario (multi-model) receding-horizon plan (issue 5 item c; docs/rhc.md).

One action sequence ``U`` for the nominal model *and* ``K`` scenario models: the plan
minimizes the sum of the condensed horizon costs (eq. 4.5) of all ``K + 1`` models under
the same bounds.  In condensed form each model's predicted states are linear in ``U``
(``X_i = Φ_i x_0 + G_i U + d_i``), so the summed cost is one QP of the size of the
single-model one (:func:`~ipcontrol.policies.rhc.condensed.sum_condensed`: Hessian and
gradient terms summed, built once); the per-tick work is the single-model controller's.

The scenario models come from the controller's *own* model world with its link masses
perturbed again (:func:`scenario_worlds`, a fixed design seed, never a trial's draw):
the controller does not know its model error, only its size.

The prediction, the logged cost, the state bounds and the warm start are the nominal
model's; the observer that feeds the plan stays on the nominal model.

**Open-loop vs pre-stabilised prediction.**  Planned open loop (``feedback=None``), one
action sequence for several *unstable* models is a poor compromise: their predictions
part as ``1.87^k`` per node, and the summed cost is dominated by the spread of the far
nodes, which no common plan can remove (measured on the bongo task model: the
unconstrained first-action gain changes sign and the loop grows at 8/s with ±25 %
scenarios, 0.5/s even with ±3 %; docs/rhc.md).  With ``feedback=K`` each model's
prediction is pre-stabilised: ``v_k = −K x_k^{(i)} + c_k`` with a common decision
``c`` (the first action ``−K x_0 + c_0`` is common, the later ones react to each
model's own states), so each model predicts through ``A_i − B_i K``.  The cost stays
quadratic in ``c``; the action bounds are imposed on the nominal model's actions
(general rows ``|P x_0 + M c + r| ≤ ū``).  With every scenario equal to the nominal
model the plan is the single-model plan (``c ↔ U`` is a bijection for one model).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc.condensed import CondensedQP, StackedCost, condense, predict_matrices, sum_condensed
from ipcontrol.policies.rhc.controller import _DAQP_INFEASIBLE, RecedingHorizonController, RHCOptions, RHCSolution
from ipcontrol.policies.rhc.model import NodeModel
from ipcontrol.world.world import World


class ScenarioRHC(RecedingHorizonController):
    """A :class:`RecedingHorizonController` whose plan minimizes the summed cost of
    several single linear models (module docstring).

    Args:
        models: the nominal model first, then the scenario models (each a single
            :class:`NodeModel` used at every node; the same ``(n, m)``).
        options, x_target, state_cost, action_cost: as for
            :class:`RecedingHorizonController` (one cost for every model).
        feedback: None (open-loop prediction) or a gain ``K`` (m, n) that pre-stabilises
            every model's prediction (module docstring; :func:`lqr_gain` of the nominal
            model is the usual choice).  With a gain the state bounds are not supported.

    Attributes:
        scenario_qps: the per-model condensed QPs (nominal first); the controller solves
            their sum.
    """

    def __init__(
        self,
        models: Sequence[NodeModel],
        options: RHCOptions | None = None,
        x_target: np.ndarray | None = None,
        *,
        state_cost: np.ndarray | None = None,
        action_cost: np.ndarray | None = None,
        feedback: np.ndarray | None = None,
    ) -> None:
        models = list(models)
        if not models or not all(isinstance(m, NodeModel) for m in models):
            raise InvalidValue(
                f"ScenarioRHC needs a non-empty sequence of NodeModels (nominal first); got {len(models)} items "
                f"of types {sorted({type(m).__name__ for m in models})}"
            )
        n, m = models[0].n, models[0].m
        for i, mod in enumerate(models):
            if (mod.n, mod.m) != (n, m):
                raise InvalidValue(f"scenario model {i} has (n, m) = ({mod.n}, {mod.m}); the nominal has ({n}, {m})")
        options = RHCOptions() if options is None else options
        super().__init__(models[0], options, x_target, state_cost=state_cost, action_cost=action_cost)
        N = options.horizon
        nominal = self._qp
        assert nominal is not None
        self.models: tuple[NodeModel, ...] = tuple(models)
        self.scenario_qps: tuple[CondensedQP, ...] = (
            nominal,
            *(condense([mod] * N, self.cost, self._stacked) for mod in models[1:]),
        )
        self._qp = sum_condensed(self.scenario_qps)
        self.feedback: np.ndarray | None = None
        self._pre: PrestabilisedQP | None = None
        if feedback is not None:
            K = np.asarray(feedback, dtype=float)
            if K.shape != (m, n) or not np.all(np.isfinite(K)):
                raise InvalidValue(f"ScenarioRHC feedback must be a finite ({m}, {n}) gain; got shape {K.shape}")
            if np.any(np.isfinite(self.cost.state_bound)):
                raise InvalidValue("ScenarioRHC with a feedback gain does not support state bounds (state_bound)")
            self.feedback = K
            parts = [prestabilised_terms(mod, K, N, self._stacked) for mod in models]
            self._pre = PrestabilisedQP.sum(parts, self.cost.action_bound, N)

    def _solve_fixed(self, x0: np.ndarray, elapsed: float | None, t0: float) -> RHCSolution:
        if self._pre is None:
            return super()._solve_fixed(x0, elapsed, t0)
        import daqp

        pre = self._pre
        m = self.m
        f = pre.L_x @ x0 + pre.L_u @ (self._u_applied + self._offset) + pre.f_0
        shift = pre.P0 @ x0 + pre.r0 - np.tile(self._offset, pre.N)  # u = v − d on the nominal model
        bu, bl = pre.u_hi - shift, -pre.u_hi - shift
        c, _fval, flag, _info = daqp.solve(pre.H, f, pre.M0, bu, bl, np.zeros(bu.shape[0], dtype=np.int32))
        if flag < 1:
            status = "infeasible_held" if flag == _DAQP_INFEASIBLE else "solver_failed_held"
            return self._held(x0, status, f"daqp exit flag {flag}", t0, 1)
        c = np.asarray(c, dtype=float)
        V = pre.P0 @ x0 + pre.M0 @ c + pre.r0
        X = np.empty((pre.N + 1, self.n))
        X[0] = x0
        X[1:] = (pre.Phi0 @ x0 + pre.G0 @ c + pre.d0).reshape(-1, self.n)
        return self._accept(x0, X, V.reshape(-1, m) - self._offset, "optimal", 1, t0)

    def unconstrained_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """``(k_x, k_u)`` of the first action of the unconstrained plan (``u_0 = −k_x x_0
        − k_u u_{−1}`` without an input offset), for the linear robustness screen."""
        if self._pre is None:
            Hi = np.linalg.inv(self._qp.H)  # type: ignore[union-attr]
            return (Hi @ self._qp.L_x)[: self.m], (Hi @ self._qp.L_u)[: self.m]  # type: ignore[union-attr]
        pre = self._pre
        Hi = np.linalg.inv(pre.H)
        # v_0 = −K x_0 + c_0 (P0[:m] = −K, r0[:m] = 0)
        return (Hi @ pre.L_x)[: self.m] - pre.P0[: self.m], (Hi @ pre.L_u)[: self.m]

    @property
    def n_scenarios(self) -> int:
        """The number of scenario models besides the nominal one."""
        return len(self.models) - 1


def lqr_gain(model: NodeModel, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The discrete LQR gain ``K`` (m, n) of ``model`` under ``Q``, ``R`` per node
    (``u = −K x`` stabilises ``A − B K``)."""
    P = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
    B = model.B
    return np.asarray(np.linalg.solve(R + B.T @ P @ B, B.T @ P @ model.A))


@dataclass(frozen=True)
class PrestabilisedQP:
    """``min ½ cᵀ H c + fᵀ c`` with ``f = L_x x_0 + L_u v_{−1} + f_0`` and the bounds
    ``|P0 x_0 + M0 c + r0 − d| ≤ ū`` on the nominal model's actions (rows of ``M0``);
    ``Phi0``, ``G0``, ``d0``: the nominal's predicted states."""

    H: np.ndarray
    L_x: np.ndarray
    L_u: np.ndarray
    f_0: np.ndarray
    P0: np.ndarray
    M0: np.ndarray
    r0: np.ndarray
    Phi0: np.ndarray
    G0: np.ndarray
    d0: np.ndarray
    u_hi: np.ndarray
    N: int

    @staticmethod
    def sum(parts: Sequence[dict[str, np.ndarray]], action_bound: np.ndarray, N: int) -> PrestabilisedQP:
        H = np.sum([p["H"] for p in parts], axis=0)
        nominal = parts[0]
        return PrestabilisedQP(
            H=0.5 * (H + H.T),
            L_x=np.sum([p["L_x"] for p in parts], axis=0),
            L_u=np.sum([p["L_u"] for p in parts], axis=0),
            f_0=np.sum([p["f_0"] for p in parts], axis=0),
            P0=nominal["P"],
            M0=nominal["M"],
            r0=nominal["r"],
            Phi0=nominal["Phi"],
            G0=nominal["G"],
            d0=nominal["d"],
            u_hi=np.tile(np.where(np.isfinite(action_bound), action_bound, 1e30), N),
            N=N,
        )


def prestabilised_terms(model: NodeModel, K: np.ndarray, N: int, sc: StackedCost) -> dict[str, np.ndarray]:
    """One model's horizon under ``v_k = −K x_k + c_k``: states ``X = Φ x_0 + G c + d``
    (through ``A − B K``), actions ``V = P x_0 + M c + r`` and the cost's quadratic
    form in ``c`` (the terms of :func:`~ipcontrol.policies.rhc.condensed.condense`
    with ``V`` in place of ``U``)."""
    n, m = model.n, model.m
    closed = NodeModel(model.A - model.B @ K, model.B, model.x_ref, model.x_next - model.B @ K @ model.x_ref)
    pred = predict_matrices([closed] * N)
    Phi, G, d = pred.Phi, pred.G, pred.d
    # [x_0; x_1 … x_{N−1}] = E x_0 + S X
    E = np.zeros((N * n, n))
    E[:n] = np.eye(n)
    S = np.eye(N * n, k=-n)
    Kb = np.kron(np.eye(N), K)
    P = -Kb @ (E + S @ Phi)
    M = np.eye(N * m) - Kb @ S @ G
    r = -Kb @ S @ d
    GtPx = G.T @ sc.Px
    MtPu = M.T @ sc.Pu
    return {
        "H": 2.0 * (GtPx @ G + MtPu @ M),
        "L_x": 2.0 * (GtPx @ Phi - G.T @ sc.Sx0 + MtPu @ P),
        "L_u": -2.0 * M.T @ sc.Su0,
        "f_0": 2.0 * (GtPx @ d - G.T @ sc.WxXt + MtPu @ r),
        "P": P,
        "M": M,
        "r": r,
        "Phi": Phi,
        "G": G,
        "d": d,
    }


def scenario_mass_factors(world: World, count: int, mass_error: float, seed: int) -> list[np.ndarray]:
    """``count`` independent per-body mass factors for the humanoid's links, each uniform
    in ``[1 − mass_error, 1 + mass_error]`` (the distribution of the §6.3 trials'
    errors, :func:`ipcontrol.sim.runner.build_worlds`), drawn from a generator of its own
    seeded by ``seed`` (a design seed: independent of any trial's draw)."""
    if not (isinstance(count, int) and count >= 0):
        raise InvalidValue(f"scenario count must be an integer >= 0, got {count!r}")
    if not (0 < mass_error < 1):
        raise InvalidValue(f"scenario mass_error must be in (0, 1), got {mass_error!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 5]))
    ids = world.humanoid_body_ids()
    out = []
    for _ in range(count):
        f = np.ones(world.model.nbody)
        f[ids] = rng.uniform(1 - mass_error, 1 + mass_error, size=len(ids))
        out.append(f)
    return out


def scenario_worlds(world: World, count: int, mass_error: float, seed: int) -> list[World]:
    """``count`` copies of ``world`` -- with its current masses and inertias, i.e. the
    controller's own (possibly already wrong) model -- each with its link masses
    perturbed again by :func:`scenario_mass_factors`."""
    worlds = []
    for f in scenario_mass_factors(world, count, mass_error, seed):
        w = world.instance()
        w.model.body_mass[:] = world.model.body_mass
        w.model.body_inertia[:] = world.model.body_inertia
        w.scale_masses(f)
        worlds.append(w)
    return worlds
