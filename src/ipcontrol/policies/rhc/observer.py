"""Offset-free estimation for the receding-horizon policy: a steady-state Kalman filter
on the reduced model augmented with constant measurement-bias states.

The idea is the standard offset-free MPC construction (Muske & Badgwell 2002,
"Disturbance modeling for offset-free linear model predictive control", J. Process
Control 12; Pannocchia & Rawlings 2003, AIChE J. 49): augment the plant model with a
constant disturbance ``d`` (here: a bias on chosen measured features, ``y = x + E d``),
estimate ``(x, d)`` with an observer, and give the controller the disturbance-corrected
state.  With an output bias the corrected equilibrium is the nominal one, so the
controller's target is unchanged; what the controller sees is ``x̂ = y − E d̂`` filtered
through the model.  It is the thesis's §5.4.2 Kalman filter "with the difference
between the observed center of mass and the true center of mass treated as an
additional state, assumed constant except for process noise", applied to the reduced
model of the base-policy loop rather than to the single-mass model.

The reduced model is discrete over one node (0.2 s); the filter runs every control tick
(1 ms), so the node model ``x' = x_next + A (x − x_ref) + B u`` is converted to the
continuous affine model it samples (the matrix logarithm of the augmented transition
``[[A, B, c], [0, I, 0], [0, 0, 1]]``, zero-order hold on ``u``) and re-sampled at the
tick.  The steady-state gain comes from the discrete algebraic Riccati equation for the
stated noise levels (:class:`ObserverNoise`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sl

from ipcontrol import _compiled
from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc.model import NodeModel

FloatArray = np.ndarray


def _steady_loops(
    M: FloatArray, N: FloatArray, K: FloatArray, c: FloatArray, z: FloatArray, u: FloatArray, dy: FloatArray
) -> FloatArray:
    """``M z + N u + K Δy + c`` written out (compiled by numba): the steady-state update
    of :meth:`BiasObserver.update` in one call instead of four mat-vecs and three sums."""
    na = z.shape[0]
    out = np.empty(na)
    for i in range(na):
        s = 0.0
        for j in range(na):
            s += M[i, j] * z[j]
        t = 0.0
        for j in range(u.shape[0]):
            t += N[i, j] * u[j]
        r = 0.0
        for j in range(dy.shape[0]):
            r += K[i, j] * dy[j]
        out[i] = s + t + r + c[i]
    return out


_steady_kernel = _compiled.njit_or_none(_steady_loops)


@dataclass(frozen=True)
class ObserverNoise:
    """Noise levels that set the steady-state gain (standard deviations).

    Attributes:
        measurement: per feature, of one measurement (feature units).
        process: per feature, of the model's one-tick prediction error, per √s
            (feature units / √s; multiplied by √dt for one tick).
        bias: of the bias random walk, per √s (feature units / √s): larger values make
            the bias estimate faster and noisier.
        input: of the input-disturbance random walk, per √s (action units / √s), for
            an observer with ``input_disturbance=True`` (required there, ignored
            otherwise); a tuple gives one value per action.
    """

    measurement: tuple[float, ...]
    process: tuple[float, ...]
    bias: float
    input: float | tuple[float, ...] | None = None

    def validate(self, n: int) -> ObserverNoise:
        for name in ("measurement", "process"):
            v = getattr(self, name)
            if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
                raise InvalidValue(f"ObserverNoise.{name} needs {n} positive numbers, got {v!r}")
        if not (math.isfinite(self.bias) and self.bias > 0):
            raise InvalidValue(f"ObserverNoise.bias must be a positive number, got {self.bias!r}")
        values = () if self.input is None else self.input if isinstance(self.input, tuple) else (self.input,)
        if self.input is not None and not (values and all(math.isfinite(x) and x > 0 for x in values)):
            raise InvalidValue(
                f"ObserverNoise.input must be a positive number (or one per action) or None, got {self.input!r}"
            )
        return self


def continuous_from_node(
    model: NodeModel, interval: float, min_eigenvalue: float = 1e-3
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(Ac, Bc, gc)`` of ``δẋ = Ac δx + Bc u + gc`` (``δx = x − x_ref``) whose
    zero-order-hold sampling over ``interval`` is the node model.

    A real eigenvalue of ``A`` in ``(−min_eigenvalue, min_eigenvalue)`` (a mode that
    dies within one node; round-off can make it slightly negative, e.g. the heavily
    damped pose mode with the base policy's damping doubled) is set to
    ``min_eigenvalue`` first (a continuous rate of ``ln(min_eigenvalue)/interval``,
    −35 s⁻¹ at 0.2 s); the sampling then reproduces ``A`` to within that.

    Raises:
        InvalidValue: the node model has no real logarithm (a real eigenvalue
            ``<= −min_eigenvalue``, or a complex logarithm).
    """
    n, m = model.n, model.m
    A = np.array(model.A)
    ev, V = np.linalg.eig(A)
    real = np.abs(ev.imag) < 1e-12
    if np.any(real & (ev.real <= -min_eigenvalue)):
        raise InvalidValue(f"the node model has a real eigenvalue <= 0 ({ev.real.min():.3g}); no continuous model")
    dead = real & (ev.real < min_eigenvalue)
    if np.any(dead):  # modes that die within one node (|λ| < min_eigenvalue, round-off may make λ < 0)
        ev = np.where(dead, min_eigenvalue, ev)
        A = np.real(V @ np.diag(ev) @ np.linalg.inv(V))
    M = np.eye(n + m + 1)
    M[:n, :n] = A
    M[:n, n : n + m] = model.B
    M[:n, n + m] = model.x_next - model.x_ref
    L = sl.logm(M)
    if np.max(np.abs(np.imag(L))) > 1e-8:
        raise InvalidValue("the node model's matrix logarithm is not real; no continuous model")
    L = np.real(L) / interval
    return L[:n, :n], L[:n, n : n + m], L[:n, n + m]


@dataclass(frozen=True)
class ObserverStep:
    """One observer update: the corrected state estimate, the measurement-bias
    estimate and the input-disturbance estimate (empty without one)."""

    x: FloatArray
    d: FloatArray
    d_u: FloatArray = field(default_factory=lambda: np.zeros(0))


def disturbance_observability_rank(
    F: FloatArray, G: FloatArray, E: FloatArray, input_disturbance: bool
) -> tuple[int, int]:
    """``(rank, needed)`` of the offset-free detectability test for the constant
    disturbances (Pannocchia & Rawlings 2003, Prop. 1; all states measured, ``C = I``)::

        rank [[F − I, 0, G_d], [I, E, 0]] = n + n_d

    with ``G_d = G`` for an input disturbance (none: the column block is empty).  With
    ``(F, I)`` observable this is the condition for the augmented pair to be observable
    (the disturbance modes sit at eigenvalue 1)."""
    n = F.shape[0]
    b = E.shape[1]
    Gd = G if input_disturbance else np.zeros((n, 0))
    top = np.hstack([F - np.eye(n), np.zeros((n, b)), Gd])
    bot = np.hstack([np.eye(n), E, np.zeros((n, Gd.shape[1]))])
    M = np.vstack([top, bot])
    return int(np.linalg.matrix_rank(M)), n + b + Gd.shape[1]


class BiasObserver:
    """Steady-state Kalman filter on the node model augmented with measurement biases
    and, optionally, a constant input disturbance.

    Model per tick ``dt`` (δx = x − x_ref)::

        δx' = F δx + G (u + d_u) + g + w,   d' = d + w_d,   d_u' = d_u + w_u,
        y = x + E d + v

    with ``E`` the unit columns of the biased features; ``d_u`` (one per action) only
    with ``input_disturbance=True`` -- an error on the input side (e.g. a wrong gravity
    compensation in the loop beneath, which moves the pose as a command offset
    would).  The augmented pair must pass :func:`disturbance_observability_rank`.

    Args:
        model: the node model (absolute feature coordinates).
        interval: its node interval [s].
        dt: the observer's tick [s].
        bias_features: indices of the features whose measurement carries a constant bias.
        noise: :class:`ObserverNoise` (sets the gain).
        initial_std: prior spreads (features, then biases, then input disturbances).
        transient_s: length of the precomputed time-varying start transient [s].
        input_disturbance: add the input-disturbance states (``noise.input`` needed).

    Attributes:
        F, G, g: the per-tick model; K: the steady-state gain ((n+b) × n);
        bias_time_s: time constant of the slowest estimation-error mode [s] (the time
            in which the bias estimate closes 63 % of a step in the true bias).
    """

    def __init__(
        self,
        model: NodeModel,
        interval: float,
        dt: float,
        bias_features: Sequence[int],
        noise: ObserverNoise,
        initial_std: Sequence[float] | None = None,
        transient_s: float = 2.0,
        input_disturbance: bool = False,
    ) -> None:
        n, m = model.n, model.m
        self.n, self.m = n, m
        if not (dt > 0 and interval > 0):
            raise InvalidValue(f"dt and interval must be > 0 [s], got {dt!r}, {interval!r}")
        idx = [int(i) for i in bias_features]
        if not idx or len(set(idx)) != len(idx) or not all(0 <= i < n for i in idx):
            raise InvalidValue(f"bias_features must be distinct feature indices in [0, {n - 1}], got {bias_features!r}")
        self.noise = noise.validate(n)
        self.bias_features = tuple(idx)
        self.x_ref = np.array(model.x_ref)
        self.dt = float(dt)
        Ac, Bc, gc = continuous_from_node(model, interval)
        S = np.zeros((n + m + 1, n + m + 1))
        S[:n, :n], S[:n, n : n + m], S[:n, n + m] = Ac, Bc, gc
        E = sl.expm(S * dt)
        self.F, self.G, self.g = E[:n, :n], E[:n, n : n + m], E[:n, n + m]
        b = len(idx)
        self.E = np.zeros((n, b))
        self.E[idx, range(b)] = 1.0
        self.n_bias = b
        self.n_input = mu = m if input_disturbance else 0
        if input_disturbance and noise.input is None:
            raise InvalidValue("input_disturbance=True needs ObserverNoise.input (the disturbance random walk)")
        rank, need = disturbance_observability_rank(self.F, self.G, self.E, input_disturbance)
        if rank < need:
            raise InvalidValue(
                f"the disturbances are not observable: rank {rank} < {need} "
                f"(bias features {self.bias_features}, input disturbance {input_disturbance})"
            )
        na = n + b + mu
        Fa = np.eye(na)
        Fa[:n, :n] = self.F
        Fa[:n, n + b :] = self.G if mu else np.zeros((n, 0))
        H = np.hstack([np.eye(n), self.E, np.zeros((n, mu))])
        walk = [np.square(noise.process) * dt, np.full(b, noise.bias**2 * dt)]
        if mu and isinstance(noise.input, tuple):  # one random walk per action
            if len(noise.input) != mu:
                raise InvalidValue(f"ObserverNoise.input needs {mu} values (one per action), got {noise.input!r}")
            walk.append(np.square(np.asarray(noise.input, dtype=float)) * dt)
        elif mu:
            walk.append(np.full(mu, float(noise.input) ** 2 * dt))  # type: ignore[arg-type]
        Qw = np.diag(np.concatenate(walk))
        Rv = np.diag(np.square(noise.measurement))
        try:
            P = sl.solve_discrete_are(Fa.T, H.T, Qw, Rv)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise InvalidValue(
                f"no steady-state bias observer for these noise levels (bias {noise.bias!r}, "
                f"input {noise.input!r}): {exc}; use a larger bias (or input) noise"
            ) from exc
        self.K = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rv)
        self._H = H
        self._Fa = Fa
        self._Ga = np.vstack([self.G, np.zeros((b + mu, m))])
        self._ga = np.concatenate([self.g, np.zeros(b + mu)])
        IKH = np.eye(na) - self.K @ H
        self._M, self._N, self._c = IKH @ Fa, IKH @ self._Ga, IKH @ self._ga
        # the time-varying gains of the start transient do not depend on the data:
        # precomputed from the prior (the Riccati recursion), then the steady-state gain
        self.gains: list[FloatArray] = []
        if initial_std is not None:
            s0 = np.asarray(initial_std, dtype=float)
            if s0.shape != (na,) or not np.all(np.isfinite(s0)) or np.any(s0 <= 0):
                raise InvalidValue(
                    f"initial_std needs {na} positive numbers (features, then biases"
                    f"{', then input disturbances' if mu else ''}), got {initial_std!r}"
                )
            Pk = np.diag(s0**2)
            for _ in range(max(1, round(transient_s / dt))):
                Kk = Pk @ H.T @ np.linalg.inv(H @ Pk @ H.T + Rv)
                self.gains.append(Kk)
                Pk = Fa @ (Pk - Kk @ H @ Pk) @ Fa.T + Qw
        err = (np.eye(na) - self.K @ H) @ Fa  # estimation-error transition per tick
        rho = float(np.max(np.abs(np.linalg.eigvals(err))))
        if not rho < 1:
            raise InvalidValue(f"the observer is not stable (error spectral radius {rho:.6f})")
        self.bias_time_s = -dt / math.log(rho)
        self._z: FloatArray | None = None
        self._k = 0
        self.skipped = 0
        """Updates whose measurement was not finite (predicted only)."""
        self.bad_commands = 0
        """Updates whose command was not finite (taken as zero)."""
        self.held = 0
        """Ticks predicted only because the input was held (:meth:`predict`)."""
        self.compiled = True
        """Run the steady-state update as one compiled call (numba; equal to the NumPy
        mat-vecs to round-off, ``tests/test_rhc_observer.py``); False: NumPy."""

    def reset(self) -> None:
        self._z = None
        self._k = 0

    @property
    def started(self) -> bool:
        return self._z is not None

    def update(self, y: FloatArray, u_prev: FloatArray) -> ObserverStep:
        """Predict one tick with the command applied since the last call, correct with
        the measurement ``y``; the first call starts from ``x̂ = y`` and ``d̂ = 0``.

        A non-finite ``y`` skips the correction (the fault policy of
        :mod:`ipcontrol.faults`): the estimate is only predicted (from the prior before
        the first finite measurement) and the tick is counted in :attr:`skipped`; a
        non-finite command counts as zero (:attr:`bad_commands`)."""
        y = np.asarray(y, dtype=float)
        dy = y - self.x_ref
        if not math.isfinite(float(dy @ dy)):
            self.skipped += 1
            return self._predict_only(u_prev)
        if not all(map(math.isfinite, u_prev)):
            self.bad_commands += 1
            u_prev = np.zeros(self.m)
        if self._z is None:
            self._k = 0
            if not self.gains:
                z = np.concatenate([dy, np.zeros(self.n_bias + self.n_input)])
                self._z = z
                return self._step(z)
            z = np.zeros(self._H.shape[1])  # the prior: x = x_ref, d = 0 (spreads: initial_std)
        elif self._k >= len(self.gains):  # steady state: z' = M z + N u + K Δy + c
            u = np.asarray(u_prev, dtype=float)
            if _steady_kernel is not None and self.compiled:  # the same sum, to round-off
                z = _steady_kernel(self._M, self._N, self.K, self._c, self._z, u, dy)
            else:
                z = self._M @ self._z + self._N @ u + self.K @ dy + self._c
            self._z = z
            return self._step(z)
        else:
            z = self._Fa @ self._z + self._Ga @ np.asarray(u_prev, dtype=float) + self._ga
        K = self.gains[self._k] if self._k < len(self.gains) else self.K
        self._k += 1
        z = z + K @ (dy - self._H @ z)
        self._z = z
        return self._step(z)

    def predict(self, u_prev: FloatArray) -> ObserverStep:
        """One tick predicted only, the correction skipped: the tick's measurement is
        held (a stale or non-finite reading replaced by the last good one, the fault
        policy of :mod:`ipcontrol.faults`), so correcting with it would count the same
        reading twice.  Counted in :attr:`held`; a non-finite command counts as zero."""
        self.held += 1
        return self._predict_only(u_prev)

    def _predict_only(self, u_prev: FloatArray) -> ObserverStep:
        if self._z is None:
            return self._step(np.zeros(self._H.shape[1]))
        u = np.asarray(u_prev, dtype=float)
        if not math.isfinite(float(u @ u)):
            u = np.zeros(self.m)
        self._z = self._Fa @ self._z + self._Ga @ u + self._ga
        return self._step(self._z)

    def faults(self) -> dict[str, int]:
        """Fault counts (:mod:`ipcontrol.faults`): the corrections skipped for a
        non-finite measurement and for a held input, and the non-finite commands taken
        as zero."""
        return {
            "observer.non_finite_skipped": self.skipped,
            "observer.non_finite_command": self.bad_commands,
            "observer.held_input_skipped": self.held,
        }

    def _step(self, z: FloatArray) -> ObserverStep:
        n, b = self.n, self.n_bias
        return ObserverStep(self.x_ref + z[:n], z[n : n + b].copy(), z[n + b :].copy())

    def internal_state(self) -> FloatArray:
        return np.zeros(self.n + self.n_bias + self.n_input) if self._z is None else self._z.copy()

    def set_internal_state(self, z: FloatArray) -> None:
        self._z = np.array(z, dtype=float)
