"""The hybrid linear model of a two-pose switching policy (thesis §4.11, Fig. 4.10).

Two mirrored output poses P± and a fixed-length transition between them:

- the **flow**: with the pose held at P+, ``x_{j+1} = F x_j + f`` per step ``dt``
  (an affine model of the reduced state);
- the **transition**: the command moves from P+ to P− and settles, ``x⁺ = T x + c``
  over ``transition_s`` [s], fitted by least squares to simulated start states
  (:func:`fit_affine`);
- the **mirror** ``x → M x`` (``M = −I`` for a laterally symmetric task) maps the P−
  side onto the P+ side, so one flow and one transition serve both poses.

:meth:`HybridModel.affine` is the model the DP runs on: the flow, and the transition
followed by the mirror, ``x⁺ = M T x + M c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.switching.grid import AffineHybrid
from ipcontrol.systems.base import FloatArray


@dataclass(frozen=True)
class AffineFit:
    """``y ≈ T x + c`` fitted by least squares.

    Attributes:
        T (n x n), c (n,): the model.
        residual_rms: per output, the RMS of ``y − (T x + c)`` over the samples.
        residual_max: per output, the largest absolute residual.
        output_rms: per output, the RMS of ``y − mean(y)`` (the residual's scale).
        samples: the number of samples.
    """

    T: FloatArray
    c: FloatArray
    residual_rms: FloatArray
    residual_max: FloatArray
    output_rms: FloatArray
    samples: int

    @property
    def relative_residual(self) -> FloatArray:
        """``residual_rms / output_rms`` per output (1: no better than the mean)."""
        return self.residual_rms / np.maximum(self.output_rms, 1e-300)


def fit_affine(X: FloatArray, Y: FloatArray) -> AffineFit:
    """Least-squares ``Y[s] ≈ T X[s] + c`` over samples ``s`` (rows).

    Raises:
        InvalidValue: mismatched or non-finite samples, or fewer than ``n + 1`` of them.
    """
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    if X.ndim != 2 or Y.shape[0] != X.shape[0] or Y.ndim != 2:
        raise InvalidValue(f"fit_affine: X and Y need one row per sample, got {X.shape}, {Y.shape}")
    if X.shape[0] < X.shape[1] + 1:
        raise InvalidValue(f"fit_affine: {X.shape[1] + 1} samples at least, got {X.shape[0]}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise InvalidValue("fit_affine: the samples have non-finite entries")
    A = np.hstack([X, np.ones((X.shape[0], 1))])
    sol = np.asarray(np.linalg.lstsq(A, Y, rcond=None)[0], dtype=np.float64)
    res = Y - A @ sol
    return AffineFit(
        T=sol[:-1].T.copy(),
        c=sol[-1].copy(),
        residual_rms=np.sqrt(np.mean(res**2, axis=0)),
        residual_max=np.max(np.abs(res), axis=0),
        output_rms=np.sqrt(np.mean((Y - Y.mean(axis=0)) ** 2, axis=0)),
        samples=int(X.shape[0]),
    )


@dataclass(frozen=True)
class HybridModel:
    """The flow, the transition and the mirror (module docstring).

    Attributes:
        features: the reduced state's feature names.
        F, f: the flow with the pose held at P+, over ``dt``.
        dt: the flow step [s] (the decision period of the DP).
        T, c: the transition from P+ to P− over ``transition_s``.
        transition_s: the transition's duration [s].
        mirror: M (n x n).
    """

    features: tuple[str, ...]
    F: FloatArray
    f: FloatArray
    dt: float
    T: FloatArray
    c: FloatArray
    transition_s: float
    mirror: FloatArray

    def __post_init__(self) -> None:
        n = len(self.features)
        for name in ("F", "T", "mirror"):
            if np.asarray(getattr(self, name)).shape != (n, n):
                raise InvalidValue(f"hybrid model: {name} must be ({n}, {n})")
        for name in ("f", "c"):
            if np.asarray(getattr(self, name)).shape != (n,):
                raise InvalidValue(f"hybrid model: {name} must have {n} entries")

    @property
    def n(self) -> int:
        return len(self.features)

    def affine(self) -> AffineHybrid:
        """The DP's model: the flow, and the transition followed by the mirror."""
        M = np.asarray(self.mirror, dtype=float)
        return AffineHybrid(self.F, self.f, M @ self.T, M @ self.c, self.dt, self.transition_s)

    def flow_rate(self) -> tuple[FloatArray, FloatArray]:
        """The flow's continuous-time eigenvalues [1/s] and eigenvectors (columns),
        from ``log(eig F) / dt``; the first is the fastest-growing."""
        ev, vec = np.linalg.eig(np.asarray(self.F, dtype=float))
        rate = np.log(ev.astype(complex)) / self.dt
        order = np.argsort(-rate.real)
        return rate[order], vec[:, order]

    def unstable_direction(self) -> FloatArray:
        """The unit eigenvector of the flow's fastest-growing real mode."""
        _rate, vec = self.flow_rate()
        v = np.real(vec[:, 0])
        return v / np.linalg.norm(v)


@dataclass(frozen=True)
class WaitFeedback:
    """A wait chosen as an affine function of the state after each transition,
    ``t = t0 + k · (x − x*)``, about the period-one orbit with wait ``t0``.

    Attributes:
        wait_s: t0 [s].
        post: x*, the orbit's state after a transition.
        gain: k [s per state unit], chosen to minimise the spectral radius of the
            linearised return map ``A + b kᵀ``.
        open_radius: the return map's spectral radius at the fixed wait t0.
        radius: with the feedback.
        basin: per start offset [m on positions, ×10 m/s on rates], the fraction of
            seeded starts that return to the orbit (within 1 mm after 40 transitions)
            on the hybrid model, waits continuous in time.
    """

    wait_s: float
    post: FloatArray
    gain: FloatArray
    open_radius: float
    radius: float
    basin: dict[float, float]


def wait_feedback(
    model: AffineHybrid,
    wait_s: float,
    offsets: tuple[float, ...] = (3e-4, 1e-3, 3e-3),
    starts: int = 20,
    seed: int = 0,
) -> WaitFeedback:
    """The best linear wait feedback about the orbit with wait ``wait_s`` (a deterministic
    reference for the DP: what a switching rule can do on this model without the grid's
    uncertainty), and its basin on the hybrid model."""
    from scipy.linalg import expm, logm
    from scipy.optimize import minimize

    n = model.n
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n], M[n, n] = model.F, model.f, 1.0
    Mc = np.real(logm(M)) / model.dt
    Fc, fc = Mc[:n, :n], Mc[:n, n]

    def flow(t: float) -> tuple[FloatArray, FloatArray]:
        E = expm(Mc * t)
        return E[:n, :n], E[:n, n]

    Phi, d = flow(wait_s)
    A = model.G @ Phi
    post = np.asarray(np.linalg.solve(np.eye(n) - A, model.G @ d + model.g), dtype=np.float64)
    b = model.G @ (Fc @ (Phi @ post + d) + fc)

    def radius(k: FloatArray) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(A + np.outer(b, k)))))

    rng = np.random.default_rng(seed)
    best = min(
        (
            minimize(radius, 10 * rng.standard_normal(n), method="Nelder-Mead", options={"maxiter": 4000})
            for _ in range(5)
        ),
        key=lambda r: float(r.fun),
    )
    k = np.asarray(best.x, dtype=float)
    basin = {}
    scale = np.array([1.0] * (n // 2) + [10.0] * (n - n // 2))
    for off in offsets:
        ok = 0
        for s in range(starts):
            x = post + off * scale * np.random.default_rng(seed + s).standard_normal(n)
            for _ in range(40):
                t = min(max(0.0, wait_s + float(k @ (x - post))), 2.0)
                P, q = flow(t)
                x = model.G @ (P @ x + q) + model.g
                if not np.all(np.isfinite(x)) or np.max(np.abs(x - post)) > 1.0:
                    break
            ok += bool(np.max(np.abs(x - post)) < 1e-3)
        basin[off] = ok / starts
    return WaitFeedback(float(wait_s), post, k, float(np.max(np.abs(np.linalg.eigvals(A)))), radius(k), basin)
