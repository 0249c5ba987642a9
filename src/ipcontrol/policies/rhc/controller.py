"""The receding-horizon task policy (thesis §4.10, §6.2.1): SQP over the condensed QP.

One :meth:`RecedingHorizonController.solve` per call: warm start from the previous plan
shifted by one node (or by ``elapsed`` seconds when called every control tick), the
nonlinear rollout of eq. 4.3, per-node linearization, the condensed QP of eqs. 4.4–4.5
(:mod:`~ipcontrol.policies.rhc.condensed`) solved with daqp (warm-started from the shifted
active set), repeated until the plan moves less than ``tolerance`` or ``max_iterations``.

With a single :class:`NodeModel` (or one per node, fixed) the QP is exact and built once;
each call then costs two small matrix-vector products and one daqp solve.

Reference tracking: :meth:`RecedingHorizonController.track` solves the steady state
``(x_ss, u_ss)`` of a target on some features (:mod:`~ipcontrol.policies.rhc.tracking`)
and :meth:`~RecedingHorizonController.set_reference` makes the cost penalise ``x − x_ss``
and ``u − u_ss``, so a non-zero target is reached without offset.

Failures never raise: an infeasible QP holds the previous plan's next action
(``infeasible_held``), a solver or model error likewise (``solver_failed_held``, with the
reason in :attr:`RHCSolution.message`); an SQP that has not converged returns its best
iterate (``max_iterations``; when a later iteration's QP failed, the reason is in
:attr:`RHCSolution.message`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ipcontrol import _compiled
from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc.condensed import (
    CondensedQP,
    CostSpec,
    condense,
    cost_weights,
    fixed_plan,
    horizon_cost,
    interior_plan,
    stack_cost,
    trajectory_cost_compiled,
)
from ipcontrol.policies.rhc.model import NodeModel
from ipcontrol.policies.rhc.tracking import SteadyState, Target, single_model, steady_state

FloatArray = np.ndarray
ModelFn = Callable[[np.ndarray, np.ndarray], NodeModel]

STATUSES: tuple[str, ...] = ("optimal", "max_iterations", "infeasible_held", "solver_failed_held")
_DAQP_INFEASIBLE = -1
_ACTIVE, _LOWER = 1, 2  # daqp constraint-state bits
_BIG = 1e30


@dataclass(frozen=True)
class RHCOptions:
    """Options of the receding-horizon controller.

    Attributes:
        horizon: nodes N (10–17 in the thesis).
        node_dt: node spacing [s]; the node models must cover this interval (the controller
            uses it only to convert ``elapsed`` into a plan shift).
        state_weight: diag of Q, one per feature (None: identity).
        action_weight: diag of R (a scalar applies to every action).
        state_rate_weight: ρ_x, penalty on consecutive-state differences (scaled by Q).
        action_rate_weight: ρ_u, penalty on consecutive-action differences (scaled by R);
            the first difference is taken from the last applied action.
        decay: factor per node on future costs (§6.2.1), in (0, 1].
        terminal_weight: multiplier of Q on the last node's state.
        state_bound: ``|x − x_target|`` per feature (None: none; inf entries: none).
        action_bound: ``|u|`` bound (scalar or per action; inf: none).
        max_iterations: SQP iterations (a fixed linear model always uses 1).
        tolerance: SQP convergence, largest change of the plan between iterations.
    """

    horizon: int = 12
    node_dt: float = 0.2
    state_weight: tuple[float, ...] | None = None
    action_weight: float | tuple[float, ...] = 1.0
    state_rate_weight: float = 0.0
    action_rate_weight: float = 0.1
    decay: float = 0.9
    terminal_weight: float = 10.0
    state_bound: tuple[float, ...] | None = None
    action_bound: float | tuple[float, ...] = 0.1
    max_iterations: int = 3
    tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise InvalidValue(f"RHCOptions.horizon must be an integer >= 1 (nodes); got {self.horizon!r}")
        if not self.node_dt > 0:
            raise InvalidValue(f"RHCOptions.node_dt must be > 0 [s]; got {self.node_dt!r}")
        if not 0 < self.decay <= 1:
            raise InvalidValue(f"RHCOptions.decay must be in (0, 1]; got {self.decay!r}")
        for name in ("state_rate_weight", "action_rate_weight", "terminal_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidValue(f"RHCOptions.{name} must be finite and >= 0; got {v!r}")
        if not isinstance(self.max_iterations, (int, np.integer)) or self.max_iterations < 1:
            raise InvalidValue(f"RHCOptions.max_iterations must be an integer >= 1; got {self.max_iterations!r}")
        if not self.tolerance > 0:
            raise InvalidValue(f"RHCOptions.tolerance must be > 0; got {self.tolerance!r}")


@dataclass(frozen=True)
class RHCSolution:
    """One solve.

    Attributes:
        u0: (m,) the action to apply now.
        U: (N, m) planned actions; X: (N+1, n) predicted states (X[0] = the given state).
        status: one of :data:`STATUSES`.
        iterations: QP solves (SQP iterations).
        solve_us: wall time of the call [µs].
        cost: J of (X, U) (eq. 4.2 with penalties and decay); nan when held without a model.
        message: why an action was held, or why the SQP stopped at its best iterate
            ("" otherwise).
    """

    u0: FloatArray
    U: FloatArray
    X: FloatArray
    status: str
    iterations: int
    solve_us: float
    cost: float
    message: str = field(default="")

    @property
    def held(self) -> bool:
        return self.status.endswith("_held")

    @classmethod
    def _new(
        cls,
        u0: FloatArray,
        U: FloatArray,
        X: FloatArray,
        status: str,
        iterations: int,
        solve_us: float,
        cost: float,
        message: str = "",
    ) -> RHCSolution:
        """``RHCSolution(u0, U, X, ...)`` -- an equal, equally frozen object -- with the
        fields set in one dictionary update instead of the frozen dataclass's
        ``object.__setattr__`` per field (the solver builds one per call;
        ``tests/test_features_context.py`` compares the two)."""
        sol = object.__new__(cls)
        sol.__dict__.update(
            u0=u0, U=U, X=X, status=status, iterations=iterations, solve_us=solve_us, cost=cost, message=message
        )
        return sol


def _as_vector(x: object) -> FloatArray:
    """``np.asarray(x, dtype=float).reshape(-1)``; a 1-D float64 array is that already
    (the same memory: ``reshape`` would give a view of it) and is returned as is."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1:
        return x
    return np.asarray(x, dtype=float).reshape(-1)


def _vector(value: float | Sequence[float], size: int, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise InvalidValue(f"RHCOptions.{name} needs {size} entries (or one scalar); got {value!r}")
    return arr


class RecedingHorizonController:
    """SQP receding-horizon controller over node models (thesis §4.10).

    Args:
        model: one :class:`NodeModel` (a single linear model), a sequence of ``horizon``
            node models (a fixed time-varying horizon), or a callable ``(x, u) -> NodeModel``
            evaluated at every node of every SQP iteration (relinearization, LWR blending);
            the callable's model must predict ``F(x, u)`` at the point it was asked about.
        options: :class:`RHCOptions`.
        x_target: the state the cost pulls towards (default: the single model's
            ``x_ref``, else zeros).
        state_cost, action_cost: full Q (n, n) and R (m, m) overriding the diagonal
            weights of ``options`` (e.g. a reduced model's ``Q_hat``, ``R_hat``).
        n_state, n_action: dimensions for a callable model (inferred from the model
            at ``(x_target or 0, 0)`` when omitted).
    """

    def __init__(
        self,
        model: NodeModel | Sequence[NodeModel] | ModelFn,
        options: RHCOptions = RHCOptions(),
        x_target: np.ndarray | None = None,
        *,
        state_cost: np.ndarray | None = None,
        action_cost: np.ndarray | None = None,
        n_state: int | None = None,
        n_action: int | None = None,
    ) -> None:
        self.options = options
        N = options.horizon
        self._model_fn: ModelFn | None = None
        self._fixed: list[NodeModel] | None = None
        if isinstance(model, NodeModel):
            self._fixed = [model] * N
            probe = model
        elif isinstance(model, Sequence) and not isinstance(model, (str, bytes)):
            models = list(model)
            if len(models) != N or not all(isinstance(mm, NodeModel) for mm in models):
                raise InvalidValue(f"a sequence model needs exactly horizon={N} NodeModels; got {len(models)} items")
            self._fixed = models
            probe = models[0]
        elif callable(model):
            self._model_fn = model
            if n_state is None or n_action is None:
                x0 = np.zeros(n_state or 0) if x_target is None else np.asarray(x_target, dtype=float)
                probe = model(x0, np.zeros(n_action or 1))
            else:
                probe = None  # type: ignore[assignment]
        else:
            raise InvalidValue(
                f"model must be a NodeModel, a sequence of NodeModels or a callable (x, u) -> NodeModel; "
                f"got {type(model).__name__}"
            )
        n = probe.n if probe is not None else int(n_state)  # type: ignore[arg-type]
        m = probe.m if probe is not None else int(n_action)  # type: ignore[arg-type]
        if self._fixed is not None and any((mm.n, mm.m) != (n, m) for mm in self._fixed):
            raise InvalidValue(f"all node models must have the same (n, m) = ({n}, {m})")
        self.n, self.m = n, m
        if x_target is None:
            xt = model.x_ref.copy() if isinstance(model, NodeModel) else np.zeros(n)
        else:
            xt = np.asarray(x_target, dtype=float)
            if xt.shape != (n,) or not np.all(np.isfinite(xt)):
                raise InvalidValue(f"x_target must be a finite vector of {n} entries; got {x_target!r}")
        Q = (
            np.diag(_vector(1.0 if options.state_weight is None else options.state_weight, n, "state_weight"))
            if state_cost is None
            else np.asarray(state_cost, dtype=float)
        )
        R = (
            np.diag(_vector(options.action_weight, m, "action_weight"))
            if action_cost is None
            else np.asarray(action_cost, dtype=float)
        )
        if Q.shape != (n, n) or R.shape != (m, m):
            raise InvalidValue(f"state_cost must be ({n}, {n}) and action_cost ({m}, {m}); got {Q.shape}, {R.shape}")
        if np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < -1e-12):
            raise InvalidValue("the state cost Q must be positive semidefinite")
        if np.any(np.linalg.eigvalsh(0.5 * (R + R.T)) <= 0):
            raise InvalidValue("the action cost R must be positive definite (choose action_weight > 0)")
        sb = np.full(n, np.inf) if options.state_bound is None else _vector(options.state_bound, n, "state_bound")
        ab = _vector(options.action_bound, m, "action_bound")
        if np.any(sb <= 0) or np.any(ab <= 0):
            raise InvalidValue(f"bounds must be > 0 (inf: none); got state_bound={sb}, action_bound={ab}")
        self.cost = CostSpec(
            Q=0.5 * (Q + Q.T),
            R=0.5 * (R + R.T),
            decay=float(options.decay),
            terminal_weight=float(options.terminal_weight),
            state_rate_weight=float(options.state_rate_weight),
            action_rate_weight=float(options.action_rate_weight),
            x_target=xt,
            state_bound=sb,
            action_bound=ab,
        )
        self._stacked = stack_cost(self.cost, N)
        self._qp: CondensedQP | None = (
            condense(self._fixed, self.cost, self._stacked) if self._fixed is not None else None
        )
        self._n_simple = N * m
        self._w, self._wq = cost_weights(N, self.cost)
        self._shift_cache: dict[float, tuple[np.ndarray, np.ndarray, FloatArray, FloatArray]] = {}
        self._chol: tuple[CondensedQP, FloatArray | None] | None = None
        self._no_offset = np.zeros(self.m)  # the offset without ``action_offset`` (read only)
        self._u_target: FloatArray | None = None  # the action reference (set_reference); None: zero
        self.interior = True
        """Skip daqp when the QP's unconstrained minimiser satisfies every bound strictly
        (:func:`~ipcontrol.policies.rhc.condensed.interior_plan`; the same solution to
        round-off); False: daqp on every call."""
        self.interior_solves = 0
        """How many solves took that path (kept across :meth:`reset`)."""
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the previous plan, action and active set (cold start)."""
        self._U = np.zeros((self.options.horizon, self.m))
        self._u_applied = np.zeros(self.m)
        self._offset = np.zeros(self.m)
        self._sense: np.ndarray | None = None
        self._has_plan = False
        self._pending_plan: tuple[FloatArray, bool, float | None] = (self._U, False, None)
        self._pending_shift_value: FloatArray | None = None
        self.last: RHCSolution | None = None

    @property
    def x_target(self) -> FloatArray:
        return self.cost.x_target

    @property
    def is_linear(self) -> bool:
        """True for a fixed model (one QP per call)."""
        return self._qp is not None

    # ------------------------------------------------------------------ reference tracking
    @property
    def u_target(self) -> FloatArray:
        """The action the cost pulls towards (zeros unless :meth:`set_reference` set one)."""
        return np.zeros(self.m) if self._u_target is None else self._u_target.copy()

    def set_reference(self, x_target: FloatArray, u_target: FloatArray | None = None) -> None:
        """Make the cost pull towards ``x_target`` (n,) and ``u_target`` (m,; default
        zeros): ``(x − x*)ᵀ Q (x − x*) + (u − u*)ᵀ R (u − u*)`` per node, the bounds
        ``|x − x*| ≤ x̄``, ``|u| ≤ ū``.  A fixed model plans in ``v = u − u*`` (its affine
        term takes ``B u*``) and is condensed again; the warm start keeps its plan.

        Raises:
            InvalidValue: wrong sizes or non-finite values, or a non-zero ``u_target``
                with a callable (nonlinear) model.
        """
        xt = np.asarray(x_target, dtype=float)
        if xt.shape != (self.n,) or not np.all(np.isfinite(xt)):
            raise InvalidValue(f"x_target must be a finite vector of {self.n} entries; got {x_target!r}")
        ut = np.zeros(self.m) if u_target is None else np.asarray(u_target, dtype=float)
        if ut.shape != (self.m,) or not np.all(np.isfinite(ut)):
            raise InvalidValue(f"u_target must be a finite vector of {self.m} entries; got {u_target!r}")
        if self._fixed is None and np.any(ut != 0):
            raise InvalidValue("an action target (u_target) needs a fixed (linear) model")
        self.cost = dataclasses.replace(self.cost, x_target=xt.copy())
        self._stacked = stack_cost(self.cost, self.options.horizon)
        self._u_target = ut.copy() if np.any(ut != 0) else None
        if self._fixed is not None:
            models = self._fixed
            if self._u_target is not None:
                models = [NodeModel(mm.A, mm.B, mm.x_ref, mm.x_next + mm.B @ ut) for mm in self._fixed]
            self._qp = condense(models, self.cost, self._stacked)
        self._chol = None
        self._sense = None

    def track(
        self, target: Target, names: Sequence[str] | None = None, action_target: Target | None = None
    ) -> SteadyState:
        """Solve the steady state of ``target`` on the fixed model
        (:func:`~ipcontrol.policies.rhc.tracking.steady_state`: feature → value by
        index, or by name with ``names``; ``action_target``: actions held at a value),
        :meth:`set_reference` to it and return it.

        Raises:
            UnreachableTarget: no steady state meets the target.
            InvalidValue: a callable or time-varying model.
        """
        ss = steady_state(single_model(self._fixed), target, names, action_target)
        self.set_reference(ss.x, ss.u)
        return ss

    # ------------------------------------------------------------------ helpers
    def _shifted(self, elapsed: float | None) -> FloatArray:
        """The previous plan advanced by one node (or by ``elapsed`` [s])."""
        return self._shift_plan(self._U, self._has_plan, elapsed)

    def _shift_plan(self, U: FloatArray, has_plan: bool, elapsed: float | None) -> FloatArray:
        if not has_plan:
            return U.copy()
        s = 1.0 if elapsed is None else max(0.0, float(elapsed) / self.options.node_dt)
        if s == 1.0:
            return np.vstack([U[1:], U[-1:]])
        cached = self._shift_cache.get(s)
        if cached is None or cached[0].shape[0] != U.shape[0]:
            # the interpolation depends on the shift only (one per controller in practice)
            k = np.arange(U.shape[0]) + s
            lo = np.minimum(np.floor(k).astype(int), U.shape[0] - 1)
            hi = np.minimum(lo + 1, U.shape[0] - 1)
            a = (k - np.floor(k))[:, None]
            cached = (lo, hi, a, 1 - a)
            self._shift_cache[s] = cached
        lo, hi, a, b = cached
        return b * U[lo] + a * U[hi]

    @property
    def _pending_shift(self) -> FloatArray:
        """The plan of the call in progress shifted for its warm start (computed when
        first needed: the fixed-model path needs it only when it holds an action)."""
        if self._pending_shift_value is None:
            self._pending_shift_value = self._shift_plan(*self._pending_plan)
        return self._pending_shift_value

    def _shifted_sense(self, rows: int, elapsed: float | None) -> np.ndarray | None:
        if self._sense is None or self._sense.shape[0] != rows:
            return None
        if elapsed is not None and elapsed < 0.5 * self.options.node_dt:
            return self._sense.copy()
        m, r = self.m, self._qp.rows_per_node if self._qp is not None else 0
        s = self._sense
        simple = np.concatenate([s[m : self._n_simple], s[self._n_simple - m : self._n_simple]])
        state = s[self._n_simple :]
        if r:
            state = np.concatenate([state[r:], state[-r:]])
        return np.concatenate([simple, state]).astype(np.int32)

    def _qp_solve(
        self, qp: CondensedQP, x0: FloatArray, sense: np.ndarray | None
    ) -> tuple[FloatArray | None, int, np.ndarray | None]:
        """daqp on the condensed QP; (U or None, exitflag, active-set sense)."""
        import daqp

        m = self.m
        f = qp.linear_term(x0, self._u_applied + self._offset)
        if m == 1:  # the offset broadcast over the nodes: np.tile's values, without the copy
            bu_u, bl_u = qp.u_hi + self._offset, qp.u_lo + self._offset
        else:
            bu_u = (qp.u_hi.reshape(-1, m) + self._offset).reshape(-1)
            bl_u = (qp.u_lo.reshape(-1, m) + self._offset).reshape(-1)
        if qp.G_s.shape[0]:
            lo_s, hi_s = qp.state_rows(x0)
            bu, bl = np.concatenate([bu_u, hi_s]), np.concatenate([bl_u, lo_s])
        else:  # no state bounds: the simple bounds alone
            bu, bl = bu_u, bl_u
        rows = bu.shape[0]
        warm = sense is not None
        sense_in = sense if warm else np.zeros(rows, dtype=np.int32)
        U, _fval, flag, info = daqp.solve(qp.H, f, qp.G_s, bu, bl, sense_in)
        if flag < 1 and warm:  # a stale active set must not cause a failure: retry cold
            U, _fval, flag, info = daqp.solve(qp.H, f, qp.G_s, bu, bl, np.zeros(rows, dtype=np.int32))
        if flag < 1:
            return None, int(flag), None
        lam = np.asarray(info["lam"], dtype=float)[:rows]
        new_sense = np.zeros(rows, dtype=np.int32)
        new_sense[lam != 0] = _ACTIVE
        new_sense[lam < 0] = _ACTIVE | _LOWER
        return np.asarray(U, dtype=float), int(flag), new_sense

    def _rollout(self, x0: FloatArray, U: FloatArray) -> tuple[FloatArray, list[NodeModel]]:
        """Eq. 4.3 with the node models (and the models met along the way)."""
        N = U.shape[0]
        X = np.empty((N + 1, self.n))
        X[0] = x0
        models: list[NodeModel] = []
        for k in range(N):
            mod = self._fixed[k] if self._fixed is not None else self._model_fn(X[k], U[k])  # type: ignore[misc]
            models.append(mod)
            X[k + 1] = mod.x_next + mod.A @ (X[k] - mod.x_ref) + mod.B @ U[k]
        return X, models

    def _held(self, x0: FloatArray, status: str, message: str, t0: float, iterations: int) -> RHCSolution:
        U = np.clip(self._pending_shift, -self.cost.action_bound, self.cost.action_bound)
        try:
            X, _ = self._rollout(x0, U) if np.all(np.isfinite(x0)) else (np.full((U.shape[0] + 1, self.n), np.nan), [])
            cost = horizon_cost(x0, X[1:], U, self._u_applied, self.cost)
        except Exception:
            X, cost = np.full((U.shape[0] + 1, self.n), np.nan), float("nan")
        self._U = U
        self._sense = None
        self._u_applied = U[0].copy()
        sol = RHCSolution._new(
            U[0].copy(), U, X, status, iterations, (time.perf_counter() - t0) * 1e6, float(cost), message
        )
        self.last = sol
        return sol

    def _accept(
        self, x0: FloatArray, X: FloatArray, U: FloatArray, status: str, it: int, t0: float, message: str = ""
    ) -> RHCSolution:
        ab = self.cost.action_bound
        U = np.minimum(np.maximum(U, -ab), ab)  # remove the solver's 1e-12-level bound violations
        self._U = U
        self._has_plan = True
        self._u_applied = U[0].copy()
        if X.shape[0] == U.shape[0] + 1 and U.shape[0] == self._w.shape[0]:
            cost = trajectory_cost_compiled(X, U, self._pending_uprev, self._offset, self.cost, self._w, self._wq)
        else:  # pragma: no cover - every plan has the horizon's length
            cost = horizon_cost(x0, X[1:], U + self._offset, self._pending_uprev + self._offset, self.cost)
        sol = RHCSolution._new(U[0].copy(), U, X, status, it, (time.perf_counter() - t0) * 1e6, cost, message)
        self.last = sol
        return sol

    # ------------------------------------------------------------------ solve
    def solve(
        self, x: np.ndarray, elapsed: float | None = None, action_offset: np.ndarray | None = None
    ) -> RHCSolution:
        """Plan from the state ``x`` (n,) and return the action to apply now.

        Args:
            x: current reduced state (feature coordinates, absolute).
            elapsed: seconds since the previous call, for the warm start (None: one node,
                ``node_dt``; a controller that re-plans every tick passes its tick).
            action_offset: (m,) a constant input disturbance ``d`` (the plant sees
                ``u + d``; an offset-free observer's estimate), fixed models only.  The
                plan is made in ``v = u + d`` (the model's own input, cost ``R v²``:
                the steady-state target is ``u = −d``, the target calculation of
                offset-free MPC) with the bounds ``|u| ≤ ū``; the returned plan and
                ``u0`` are in ``u``, ``cost`` is the cost in ``v``.

        Never raises on a bad state, an infeasible QP or a failing model: see the statuses.
        """
        t0 = time.perf_counter()
        self._pending_plan = (self._U, self._has_plan, elapsed)
        self._pending_shift_value = None
        self._pending_uprev = self._u_applied  # never written in place: every solve assigns a new array
        x0 = _as_vector(x)
        if x0.shape != (self.n,) or not _compiled.all_finite(x0):
            return self._held(x0, "solver_failed_held", f"bad state {x!r} (need {self.n} finite entries)", t0, 0)
        off = self._no_offset if action_offset is None else _as_vector(action_offset)
        if off.shape != (self.m,) or not _compiled.all_finite(off):
            return self._held(x0, "solver_failed_held", f"bad action_offset {action_offset!r} (need {self.m})", t0, 0)
        if self._qp is None and np.any(off != 0):
            return self._held(x0, "solver_failed_held", "action_offset needs a fixed (linear) model", t0, 0)
        self._offset = off if self._u_target is None else off - self._u_target
        try:
            if self._qp is not None:
                return self._solve_fixed(x0, elapsed, t0)
            return self._solve_sqp(x0, t0)
        except Exception as exc:
            return self._held(x0, "solver_failed_held", f"{type(exc).__name__}: {exc}", t0, 0)

    def _solve_fixed(self, x0: FloatArray, elapsed: float | None, t0: float) -> RHCSolution:
        qp = self._qp
        assert qp is not None
        rows = self._n_simple + qp.G_s.shape[0]
        chol = self._cholesky(qp) if self.interior else None
        if chol is not None:  # no bound active: daqp would return this minimiser, every multiplier zero
            fast = interior_plan(qp, chol, x0, self._offset, self._pending_uprev, self.cost, self._w, self._wq)
            if fast is not None:
                self.interior_solves += 1
                self._sense = np.zeros(rows, dtype=np.int32)
                return self._planned(*fast, t0)
        U, flag, sense = self._qp_solve(qp, x0, self._shifted_sense(rows, elapsed))
        if U is None:
            status = "infeasible_held" if flag == _DAQP_INFEASIBLE else "solver_failed_held"
            return self._held(x0, status, f"daqp exit flag {flag}", t0, 1)
        self._sense = sense
        plan = fixed_plan(qp, U, x0, self._offset, self._pending_uprev, self.cost, self._w, self._wq)
        if plan is not None:  # compiled: the same plan, its prediction and cost to round-off
            return self._planned(*plan, t0)
        X = np.empty((U.shape[0] // self.m + 1, self.n))
        X[0] = x0
        X[1:] = qp.states(x0, U).reshape(-1, self.n)
        Um = U.reshape(-1, self.m) - self._offset
        return self._accept(x0, X, Um, "optimal", 1, t0)

    def _planned(self, U: FloatArray, X: FloatArray, cost: float, t0: float) -> RHCSolution:
        """Adopt a fixed model's optimal plan ``U`` (N, m) with its prediction and cost."""
        self._U = U
        self._has_plan = True
        self._u_applied = U[0].copy()
        sol = RHCSolution._new(U[0].copy(), U, X, "optimal", 1, (time.perf_counter() - t0) * 1e6, cost)
        self.last = sol
        return sol

    def _cholesky(self, qp: CondensedQP) -> FloatArray | None:
        """The lower Cholesky factor of ``qp.H``, computed once per QP (the fixed model's
        QP is replaced when the model is re-condensed); None if ``H`` is not positive
        definite (daqp then solves every call)."""
        if self._chol is None or self._chol[0] is not qp:
            try:
                L: FloatArray | None = np.linalg.cholesky(qp.H)
            except np.linalg.LinAlgError:
                L = None
            self._chol = (qp, L)
        return self._chol[1]

    def _solve_sqp(self, x0: FloatArray, t0: float) -> RHCSolution:
        opts = self.options
        ab = self.cost.action_bound
        U = np.clip(self._pending_shift, -ab, ab)
        best: tuple[float, FloatArray, FloatArray] | None = None
        converged = False
        it = 0
        failed = ""
        X, models = self._rollout(x0, U)
        while it < opts.max_iterations:
            qp = condense(models, self.cost, self._stacked)
            Unew, flag, _ = self._qp_solve(qp, x0, None)
            it += 1
            if Unew is None:
                if best is not None:
                    failed = f"daqp exit flag {flag} at SQP iteration {it}: best iterate kept"
                    break  # keep the best iterate found so far
                status = "infeasible_held" if flag == _DAQP_INFEASIBLE else "solver_failed_held"
                return self._held(x0, status, f"daqp exit flag {flag} at SQP iteration {it}", t0, it)
            Unew = Unew.reshape(-1, self.m)
            step = float(np.max(np.abs(Unew - U)))
            U = Unew
            X, models = self._rollout(x0, U)
            c = horizon_cost(x0, X[1:], U, self._pending_uprev, self.cost)
            if self._state_ok(X) and (best is None or c < best[0]):
                best = (c, X, U)
            if step < opts.tolerance:
                converged = True
                break
        if converged:
            return self._accept(x0, X, U, "optimal", it, t0)
        if best is not None:
            return self._accept(x0, best[1], best[2], "max_iterations", it, t0, failed)
        return self._accept(x0, X, U, "max_iterations", it, t0)

    def _state_ok(self, X: FloatArray) -> bool:
        sb = self.cost.state_bound
        return bool(np.all(np.abs(X[1:] - self.cost.x_target) <= sb * (1 + 1e-6) + 1e-9))
