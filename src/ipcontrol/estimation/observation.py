"""A learned observation model of one sensor reading (thesis §6.4.1).

§6.4.1: the roller-position error of the hardware's force plate is "one of a large
class of sensing errors in which the observed state can be expressed as a linear
function of the true state and the control input", and the thesis proposes to learn
that observation matrix from data with a second source of ground truth (motion
capture).  :class:`ObservationModel` is that linear map for the plate's roller reading:

    reading = a · x_true + h · φ + b,

``x_true`` the quantity the sensor is meant to read (the roller's lateral position),
``φ`` the regressors (:func:`regressor_names`): the foot load cells' forces and moments
and the plank's tilt and rate from its IMU, each held at the sensor's own sampling
instants (:class:`SampleHold`, the force plate's 200 Hz).  The plate's error follows
the roller's acceleration, which the feet's wrench on the plank drives; that wrench is
itself linear in the state and the joint torques about the balanced pose, so the map
is the thesis's "linear function of the true state and the control input" seen through
the sensors that measure it.  :func:`fit_observation_model` fits
``a``, ``h``, ``b`` by ridge-regularized least squares, the ridge weight chosen by
leave-one-trial-out cross-validation; an estimator inverts the map:
``x = (reading − h · φ − b) / a`` (:meth:`ObservationModel.invert`).

A model is a folder: ``model.json`` (the map) and ``residuals.json`` (the fit's
residuals and cross-validation), :func:`save_observation_model` /
:func:`load_observation_model`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]

MODEL_FILE = "model.json"
RESIDUALS_FILE = "residuals.json"
RIDGE_WEIGHTS: tuple[float, ...] = (1e-6, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
"""The ridge weights tried (on standardized regressors, per sample)."""


_SIDES = ("left", "right")


def regressor_names() -> tuple[str, ...]:
    """The regressors ``φ``: the six-axis foot load cells' forces and moments (sole
    frames, left then right; the wrench that drives plank and roller, itself a linear
    function of the state and the joint torques near the balanced pose), then the
    plank's tilt and tilt rate."""
    return (
        *(f"foot_force.{s}.{a}" for s in _SIDES for a in "xyz"),
        *(f"foot_moment.{s}.{a}" for s in _SIDES for a in "xyz"),
        "board.angle",
        "board.rate",
    )


def board_tilt(quat: FloatArray, gyro: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The plank's tilt about the world y axis and its rate from the plank IMU's
    orientation ``quat`` (w, x, y, z; (..., 4)) and body-frame rate ``gyro`` ((..., 3)):
    ``atan2(−R₂₀, R₀₀)`` and ``(R ω)_y`` -- the kinematic estimator's formulas."""
    q = np.asarray(quat, dtype=float)
    g = np.asarray(gyro, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r20 = 2.0 * (x * z - w * y)
    r10, r11, r12 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)
    angle = np.arctan2(-r20, r00)
    rate = r10 * g[..., 0] + r11 * g[..., 1] + r12 * g[..., 2]
    return np.asarray(angle, dtype=float), np.asarray(rate, dtype=float)


class SampleHold:
    """A sensor's zero-order hold: :meth:`due` is True at the first tick at or after
    each sampling instant ``k · period`` (the force plate's rule)."""

    def __init__(self, period_s: float) -> None:
        self.period = float(period_s)
        self._next = 0.0

    def reset(self) -> None:
        self._next = 0.0

    def due(self, time: float) -> bool:
        if self.period <= 0.0:
            return True
        if time + 1e-12 >= self._next:
            while self._next <= time + 1e-12:
                self._next += self.period
            return True
        return False


def held(values: FloatArray, time: FloatArray, period_s: float) -> FloatArray:
    """``values`` (rows per tick) held at the sampling instants of :class:`SampleHold`."""
    hold = SampleHold(period_s)
    out = np.empty_like(np.asarray(values, dtype=float))
    last = np.asarray(values[0], dtype=float)
    for i, t in enumerate(np.asarray(time, dtype=float)):
        if hold.due(float(t)):
            last = values[i]
        out[i] = last
    return out


@dataclass(frozen=True)
class ObservationModel:
    """``reading = a · x_true + h · φ + b`` (module docstring).

    Attributes:
        reading: the sensor reading modelled (``"plate_cop.x"``).
        regressors: the names of ``φ`` (:func:`regressor_names`).
        coef_truth: ``a``.
        coef: ``h``, one per regressor.
        offset: ``b`` [m].
        hold_period_s: the regressors are held at multiples of this period (the
            sensor's sampling; 0: every tick).
        ridge: the ridge weight the cross-validation chose.
        fit: the fit's residual statistics (also in ``residuals.json``).
    """

    reading: str
    regressors: tuple[str, ...]
    coef_truth: float
    coef: tuple[float, ...]
    offset: float
    hold_period_s: float
    ridge: float
    fit: dict[str, Any] = field(default_factory=dict)

    def predict(self, truth: FloatArray, phi: FloatArray) -> FloatArray:
        """The reading the model predicts for the true values ``truth`` and regressors
        ``phi`` (rows)."""
        return np.asarray(self.coef_truth * np.asarray(truth) + np.asarray(phi) @ np.asarray(self.coef) + self.offset)

    def invert(self, reading: float, phi: FloatArray) -> float:
        """The true value the model puts behind ``reading`` given ``phi``."""
        return float((reading - float(np.dot(self.coef, phi)) - self.offset) / self.coef_truth)

    def to_dict(self) -> dict[str, Any]:
        return {
            "reading": self.reading,
            "regressors": list(self.regressors),
            "coef_truth": self.coef_truth,
            "coef": list(self.coef),
            "offset": self.offset,
            "hold_period_s": self.hold_period_s,
            "ridge": self.ridge,
        }


def _ridge(x: FloatArray, y: FloatArray, lam: float, mean: FloatArray, scale: FloatArray) -> FloatArray:
    """Ridge least squares of ``y`` on ``[x, 1]`` with the columns standardized by
    ``mean``/``scale`` (neither the intercept nor the first column, the truth,
    penalized: the ridge tames the collinear regressors only); coefficients in the raw
    units, the intercept last."""
    z = (x - mean) / scale
    n = z.shape[0]
    ym = float(y.mean())
    zc = z - z.mean(axis=0)
    penalty = np.ones(z.shape[1])
    penalty[0] = 0.0
    gram = zc.T @ zc + lam * n * np.diag(penalty)
    w = np.linalg.solve(gram, zc.T @ (y - ym))
    intercept = ym - float(z.mean(axis=0) @ w)
    coef = w / scale
    return np.concatenate([coef, [intercept - float(mean / scale @ w)]])


def fit_observation_model(
    reading: Sequence[FloatArray],
    truth: Sequence[FloatArray],
    phi: Sequence[FloatArray],
    regressors: Sequence[str],
    *,
    reading_name: str = "plate_cop.x",
    hold_period_s: float = 0.0,
    ridge_weights: Sequence[float] = RIDGE_WEIGHTS,
) -> ObservationModel:
    """Fit ``reading ≈ a · truth + h · φ + b`` on several trials (one array per trial:
    readings (n,), truth (n,), regressors (n, p)).

    The ridge weight is the one of ``ridge_weights`` with the least leave-one-trial-out
    RMS residual (with a single trial: its first and second halves); the model is then
    refitted on every trial with it.  ``fit`` reports the RMS of ``reading − truth``
    (the raw error), of the residual on the training data and held out, R² of the error
    explained, and the sample count.

    Raises:
        InvalidValue: mismatched sizes, or too few samples for the regressors.
    """
    if not (len(reading) == len(truth) == len(phi)) or not reading:
        raise InvalidValue(f"need the same number (≥ 1) of reading, truth and regressor trials, got {len(reading)}")
    if any(np.asarray(r).size == 0 for r in reading):
        raise InvalidValue("a trial has no readings to fit")
    ys = [np.asarray(r, dtype=float).ravel() for r in reading]
    ts = [np.asarray(t, dtype=float).ravel() for t in truth]
    ps = [np.asarray(p, dtype=float).reshape(len(y), -1) for p, y in zip(phi, ys, strict=True)]
    p_dim = len(regressors)
    for y, t, p in zip(ys, ts, ps, strict=True):
        if t.shape != y.shape or p.shape[1] != p_dim:
            raise InvalidValue(f"a trial's truth {t.shape} or regressors {p.shape} do not match its {y.shape} readings")
    n_total = sum(y.size for y in ys)
    if n_total <= 2 * (p_dim + 2):
        raise InvalidValue(f"{n_total} samples are too few for {p_dim + 2} coefficients")
    if len(ys) == 1:  # two halves as the folds
        h = ys[0].size // 2
        ys, ts, ps = [ys[0][:h], ys[0][h:]], [ts[0][:h], ts[0][h:]], [ps[0][:h], ps[0][h:]]

    def design(t: FloatArray, p: FloatArray) -> FloatArray:
        return np.column_stack([t, p])

    x_all = np.vstack([design(t, p) for t, p in zip(ts, ps, strict=True)])
    y_all = np.concatenate(ys)
    mean = x_all.mean(axis=0)
    scale = x_all.std(axis=0)
    scale[scale < 1e-12] = 1.0
    cv: dict[float, float] = {}
    for lam in ridge_weights:
        sq, count = 0.0, 0
        for k in range(len(ys)):
            train = [i for i in range(len(ys)) if i != k]
            xt = np.vstack([design(ts[i], ps[i]) for i in train])
            yt = np.concatenate([ys[i] for i in train])
            beta = _ridge(xt, yt, lam, mean, scale)
            res = ys[k] - design(ts[k], ps[k]) @ beta[:-1] - beta[-1]
            sq += float(res @ res)
            count += res.size
        cv[lam] = float(np.sqrt(sq / count))
    best = min(cv, key=lambda lam: cv[lam])
    beta = _ridge(x_all, y_all, best, mean, scale)
    res = y_all - x_all @ beta[:-1] - beta[-1]
    err = y_all - np.concatenate(ts)
    fit = {
        "samples": int(y_all.size),
        "trials": len(reading),
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "rms_residual_m": float(np.sqrt(np.mean(res**2))),
        "rms_residual_held_out_m": cv[best],
        "error_explained_r2": float(1.0 - res.var() / err.var()) if err.var() > 0 else 0.0,
        "cross_validation_rms_m": {f"{lam:g}": v for lam, v in cv.items()},
    }
    return ObservationModel(
        reading=reading_name,
        regressors=tuple(regressors),
        coef_truth=float(beta[0]),
        coef=tuple(float(c) for c in beta[1:-1]),
        offset=float(beta[-1]),
        hold_period_s=float(hold_period_s),
        ridge=float(best),
        fit=fit,
    )


def save_observation_model(model: ObservationModel, folder: Path | str, extra: dict[str, Any] | None = None) -> Path:
    """Write ``model.json`` and ``residuals.json`` (``fit`` and ``extra``) into ``folder``."""
    from ipcontrol._files import atomic_path

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    texts = {
        MODEL_FILE: json.dumps(model.to_dict(), indent=1) + "\n",
        RESIDUALS_FILE: json.dumps({**model.fit, **(extra or {})}, indent=1, default=float) + "\n",
    }
    for name, text in texts.items():
        with atomic_path(out / name) as tmp:
            tmp.write_text(text)
    return out


def load_observation_model(folder: Path | str) -> ObservationModel:
    """The model in ``folder`` (its ``model.json``).

    Raises:
        InvalidValue: no such folder, no ``model.json`` in it, or not a model.
    """
    path = Path(folder)
    if not path.is_dir():
        raise InvalidValue(
            f"observation model folder {str(folder)!r} does not exist (write one with 'ipcontrol observation-model --out DIR')"
        )
    file = path / MODEL_FILE
    if not file.is_file():
        raise InvalidValue(
            f"observation model folder {str(folder)!r} has no {MODEL_FILE} (write one with 'ipcontrol observation-model --out DIR')"
        )
    try:
        d = json.loads(file.read_text())
        residuals = path / RESIDUALS_FILE
        fit = json.loads(residuals.read_text()) if residuals.is_file() else {}
        model = ObservationModel(
            reading=str(d["reading"]),
            regressors=tuple(str(r) for r in d["regressors"]),
            coef_truth=float(d["coef_truth"]),
            coef=tuple(float(c) for c in d["coef"]),
            offset=float(d["offset"]),
            hold_period_s=float(d["hold_period_s"]),
            ridge=float(d["ridge"]),
            fit=fit,
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise InvalidValue(f"{file} is not an observation model ({type(exc).__name__}: {exc})") from None
    if len(model.coef) != len(model.regressors) or not np.isfinite(model.coef_truth) or abs(model.coef_truth) < 1e-6:
        raise InvalidValue(
            f"{file} is not a usable observation model ({len(model.coef)} coefficients for "
            f"{len(model.regressors)} regressors, coefficient of the truth {model.coef_truth:g})"
        )
    return model
