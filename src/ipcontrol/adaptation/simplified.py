"""Simplified (lumped-mass) model adaptations (thesis §5.4.2).

The controller's CoM estimate is ``p_com = E_com m_com(q) + e_com`` (horizontal
components, world frame [m]): ``m_com`` from the rigid-body model,
:class:`LinearCoMErrorModel` the offline fit ``E_com``, :class:`CoMOffset` the
offset ``e_com`` that puts the CoM over the CoP observed at the start.  On top of
that, :class:`CoMKalmanFilter` estimates, per plane (coronal: world x, sagittal:
world y), the CoM position, velocity and a model-error state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]


class CoMOffset:
    """``e_com``: the offset that puts the model CoM over the observed CoP at the
    start (horizontal, world frame [m]); averaged over the samples given."""

    def __init__(self) -> None:
        self._sum = np.zeros(2)
        self._n = 0

    def add_sample(self, com_model_xy: FloatArray, cop_observed_xy: FloatArray) -> None:
        self._sum += np.asarray(cop_observed_xy, dtype=float)[:2] - np.asarray(com_model_xy, dtype=float)[:2]
        self._n += 1

    @property
    def offset(self) -> FloatArray:
        return self._sum / self._n if self._n else np.zeros(2)


@dataclass(frozen=True)
class LinearCoMErrorModel:
    """``p = E m + b``: a linear model of the CoM estimate's error (§5.4.2).

    Attributes:
        matrix: E (2 x 2), dimensionless.
        offset: b (2,) [m].
        rms_residual_m: RMS residual of the fit [m] (0 for the identity model).
        samples: number of samples it was fitted to.
    """

    matrix: FloatArray
    offset: FloatArray
    rms_residual_m: float = 0.0
    samples: int = 0

    @classmethod
    def identity(cls) -> LinearCoMErrorModel:
        return cls(np.eye(2), np.zeros(2))

    def apply(self, com_model_xy: FloatArray) -> FloatArray:
        """The corrected horizontal CoM [m]."""
        return self.matrix @ np.asarray(com_model_xy, dtype=float)[:2] + self.offset  # type: ignore[no-any-return]


def fit_com_error_model(com_model_xy: FloatArray, cop_observed_xy: FloatArray) -> LinearCoMErrorModel:
    """Least-squares fit of ``cop ≈ E com_model + b`` from quasi-static samples
    (n x 2 each, world frame [m]); at rest the CoM is over the CoP.

    Raises:
        InvalidValue: fewer than 3 samples, mismatched shapes, non-finite values, or
            samples that do not span the plane (E would be undetermined).
    """
    X = np.asarray(com_model_xy, dtype=float)
    Y = np.asarray(cop_observed_xy, dtype=float)
    if X.ndim != 2 or X.shape[1] != 2 or X.shape != Y.shape:
        raise InvalidValue(f"expected two (n, 2) arrays of the same shape, got {X.shape} and {Y.shape}")
    if len(X) < 3:
        raise InvalidValue(f"fitting a linear CoM error model needs at least 3 samples, got {len(X)}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise InvalidValue("CoM and CoP samples must be finite")
    A = np.hstack([X, np.ones((len(X), 1))])
    if np.linalg.matrix_rank(A) < 3:
        raise InvalidValue("the CoM samples do not span the plane; vary the CoM in both x and y")
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    resid = Y - A @ coef
    return LinearCoMErrorModel(
        matrix=coef[:2].T.copy(),
        offset=coef[2].copy(),
        rms_residual_m=float(np.sqrt(np.mean(resid**2))),
        samples=len(X),
    )


@dataclass(frozen=True)
class KalmanPlane:
    """Noise parameters of one plane's filter (per control tick).

    Attributes:
        position_noise: process noise std of the CoM position [m].
        velocity_noise: process noise std of the CoM velocity [m/s].
        error_noise: process noise std of the model-error state [m]: sets the
            response time (:func:`tune_kalman_response`).
        position_measurement: std of the model CoM position measurement [m].
        velocity_measurement: std of the model CoM velocity measurement [m/s].
        cop_measurement: std of the CoP as a measurement of the CoM position [m]
            (large: it stands for the dynamic CoP-CoM difference as well as noise).
    """

    position_noise: float = 1e-4
    velocity_noise: float = 1e-3
    error_noise: float = 1e-5
    position_measurement: float = 1e-3
    velocity_measurement: float = 1e-2
    cop_measurement: float = 2e-2

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise InvalidValue(f"KalmanPlane.{name} must be a finite number > 0, got {v!r}")


def _plane_matrices(dt: float) -> tuple[FloatArray, FloatArray]:
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    # observations: model CoM = true CoM - error; model CoM velocity; the CoP (≈ the CoM)
    C = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    return A, C


class CoMKalmanFilter:
    """Per-plane Kalman filters of the lumped-mass state (§5.4.2).

    State per plane: ``[x, ẋ, e]`` -- the (true) CoM position [m] and velocity
    [m/s] and the model error e [m] such that the rigid-body model's CoM is
    ``x - e``.  Process: constant velocity; the error is constant up to process
    noise.  Observations (§5.4.2): the model CoM position and velocity (from q, q̇)
    and the observed CoP, a noisy measurement of the true CoM position (exact at
    rest).  At rest the estimate
    converges to the CoM over the observed CoP, i.e. ``e → p - x_model`` (with a
    lateral umbilical force F at height h_F that is ``F h_F / (m g)``, §6.1.3).
    A steady-state (constant-gain) filter, from the discrete Riccati equation.

    Args:
        dt: filter period [s] (the control period).
        height: CoM height above the support [m].
        gravity: |g| [m/s²].
        noise: the noise parameters (both planes).
    """

    def __init__(self, dt: float, height: float, gravity: float = 9.81, noise: KalmanPlane | None = None) -> None:
        for name, v in (("dt", dt), ("height", height), ("gravity", gravity)):
            if not math.isfinite(v) or v <= 0:
                raise InvalidValue(f"CoMKalmanFilter {name} must be a finite number > 0, got {v!r}")
        self.dt, self.height, self.gravity = float(dt), float(height), float(gravity)
        self.noise = noise or KalmanPlane()
        self.A, self.C = _plane_matrices(self.dt)
        n = self.noise
        Q = np.diag([n.position_noise**2, n.velocity_noise**2, n.error_noise**2])
        R = np.diag([n.position_measurement**2, n.velocity_measurement**2, n.cop_measurement**2])
        P = scipy.linalg.solve_discrete_are(self.A.T, self.C.T, Q, R)
        S = self.C @ P @ self.C.T + R
        self.gain: FloatArray = P @ self.C.T @ np.linalg.inv(S)  # 3 x 3
        self.state = np.zeros((2, 3))  # plane (x, y) x [pos, vel, error]
        self._initialised = False

    def reset(self, com_model_xy: FloatArray, com_vel_xy: FloatArray, error_xy: FloatArray | None = None) -> None:
        e = np.zeros(2) if error_xy is None else np.asarray(error_xy, dtype=float)
        for i in range(2):
            self.state[i] = (com_model_xy[i] + e[i], com_vel_xy[i], e[i])
        self._initialised = True

    def update(self, com_model_xy: FloatArray, com_vel_xy: FloatArray, cop_xy: FloatArray) -> FloatArray:
        """One predict-correct step; returns the state (2 x 3)."""
        if not self._initialised:
            self.reset(com_model_xy, com_vel_xy)
        for i in range(2):
            s = self.A @ self.state[i]
            y = np.array([com_model_xy[i], com_vel_xy[i], cop_xy[i]])
            self.state[i] = s + self.gain @ (y - self.C @ s)
        return self.state

    @property
    def com(self) -> FloatArray:
        """Estimated CoM, horizontal [m]."""
        return self.state[:, 0].copy()

    @property
    def com_vel(self) -> FloatArray:
        return self.state[:, 1].copy()

    @property
    def error(self) -> FloatArray:
        """Estimated model error e (true CoM minus model CoM), horizontal [m]."""
        return self.state[:, 2].copy()


def kalman_response_time(kf: CoMKalmanFilter, horizon_s: float = 10.0) -> float:
    """Time [s] for the error estimate to reach 63.2 % of a model error, from a
    filter started at the model's CoM: the robot at rest with the model CoM at 0 and
    the observed CoP (under the true CoM) at ``step``; ``inf`` if it never does."""
    probe = CoMKalmanFilter(kf.dt, kf.height, kf.gravity, kf.noise)
    probe.reset(np.zeros(2), np.zeros(2))
    step = 0.01
    n = round(horizon_s / kf.dt)
    for k in range(n):
        probe.update(np.zeros(2), np.zeros(2), np.array([step, 0.0]))
        if probe.error[0] >= (1 - math.exp(-1)) * step:
            return (k + 1) * kf.dt
    return math.inf


def tune_kalman_response(
    dt: float, height: float, target_s: float = 0.5, gravity: float = 9.81, base: KalmanPlane | None = None
) -> CoMKalmanFilter:
    """A filter whose error estimate has response time ``target_s`` (±2 %), found by
    bisection on the error state's process noise (§5.4.2: ≈ 0.5 s on the robot).

    Raises:
        InvalidValue: a target outside what the other noise parameters allow.
    """
    if not math.isfinite(target_s) or not 0 < target_s <= 5:
        raise InvalidValue(f"target response time must be in (0, 5] s, got {target_s!r}")
    base = base or KalmanPlane()
    lo, hi = -12.0, 0.0  # log10 of the error process noise
    kf = CoMKalmanFilter(dt, height, gravity, base)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        noise = KalmanPlane(
            base.position_noise,
            base.velocity_noise,
            10.0**mid,
            base.position_measurement,
            base.velocity_measurement,
            base.cop_measurement,
        )
        kf = CoMKalmanFilter(dt, height, gravity, noise)
        t = kalman_response_time(kf, horizon_s=4 * target_s)
        if abs(t - target_s) <= 0.02 * target_s:
            return kf
        if t > target_s:
            lo = mid
        else:
            hi = mid
    raise InvalidValue(f"could not tune the CoM Kalman filter to a {target_s} s response time")
