"""Foot load-cell calibration (thesis §5.2.2).

Each foot's load cell has eight strain-gauge bridges for the six components of the
sole's wrench (:class:`~ipcontrol.sensors.calibration.FootBridges`: ``e = P w + noise``,
``P`` the unknown truth).  The foot is clamped to a calibrated force plate and loaded;
the plate's wrench and the eight excitations are recorded, and the 6×8 calibration
matrix ``C`` (``w ≈ C e``) is fitted by ridge regression,

    C = W Eᵀ (E Eᵀ + λ I)⁻¹,

``λ`` the ridge weight.  Eight bridges over-determine six axes, so two directions of
the excitations carry only noise and small nonlinearities; without the ridge term
(``λ = 0``) the fit spends very large coefficients on them and the held-out wrench error
grows -- the thesis's observation.  :func:`ridge_sweep` gives the held-out error and the
largest coefficient against ``λ``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.calibration.result import CalibrationResult, ParameterGroup
from ipcontrol.options import OptionGroup, option
from ipcontrol.sensors.calibration import BRIDGES_PER_FOOT, WRENCH_SCALE, FootBridges, wrench_from_bridges
from ipcontrol.world.world import World

SIDE_STREAM = 522
"""The foot-load rig's seed stream; each foot's cell is drawn from ``[seed, 522, i]``
(:func:`foot_cells_truth`), the recordings from ``[seed, 522]``."""

WRENCH_TOLERANCE = 0.01
"""Bound on the held-out wrench error with the chosen ridge weight, as a fraction of
full scale (:data:`~ipcontrol.sensors.calibration.WRENCH_SCALE`), held by the tests."""
BLOWUP_FACTOR = 5.0
"""Without the ridge term the largest coefficient exceeds the ridge fit's by at least
this factor (the tests hold it)."""
RIDGE_WEIGHTS: tuple[float, ...] = tuple(float(x) for x in np.logspace(-12, 0, 25))
"""The ridge weights swept (excitations in volts, wrenches in full-scale units)."""


@dataclass(frozen=True)
class FootLoadOptions(OptionGroup):
    """The bridges and the force-plate recording (§5.2.2)."""

    noise_v: float = option(2e-5, "white noise on each bridge excitation", unit="V", lo=0)
    nonlinearity: float = option(0.0002, "quadratic cross-talk relative to the linear part", lo=0, hi=0.1)
    samples: int = option(12, "loads applied on the force plate per foot", lo=6, hi=100000)
    held_out: int = option(500, "held-out loads the fit is judged on", lo=10)
    plate_noise: float = option(1e-3, "force plate noise, fraction of full scale", lo=0)
    ridge: float = option(1e-6, "the ridge weight used for the calibration", lo=0)
    sensitivity_error: float = option(
        0.05, "each bridge's sensitivity off the cell's design (norm per bridge)", lo=0, hi=0.5
    )


def foot_cells_truth(sides: tuple[str, ...], opts: FootLoadOptions, seed: int) -> dict[str, FootBridges]:
    """The true bridges of each foot of the robot of ``seed`` (``sides`` in the world's
    sole order): what :func:`calibrate_foot_load` calibrates, and what a trial's feet
    carry (:mod:`ipcontrol.calibration.sensor_loop`)."""
    return {
        side: FootBridges.drawn(
            np.random.default_rng(np.random.SeedSequence([seed, SIDE_STREAM, i])),
            opts.noise_v,
            opts.nonlinearity,
            opts.sensitivity_error,
        )
        for i, side in enumerate(sides)
    }


def _loads(rng: np.random.Generator, n: int) -> np.ndarray:
    """Loads in full-scale units: a vertical load of 0.1-1 of full scale, shear and
    moments within ±0.3."""
    u = rng.uniform(-0.3, 0.3, (n, 6))
    u[:, 2] = rng.uniform(0.1, 1.0, n)
    return u


def fit_ridge(excitations: np.ndarray, wrench_fs: np.ndarray, ridge: float) -> np.ndarray:
    """The (6, 8) calibration matrix from excitations (n, 8) and wrenches in full-scale
    units (n, 6), ridge weight ``ridge`` (0: ordinary least squares)."""
    e = np.asarray(excitations)
    gram = e.T @ e + ridge * np.eye(e.shape[1])
    return np.linalg.solve(gram, e.T @ np.asarray(wrench_fs)).T


def ridge_sweep(
    bridges: FootBridges,
    opts: FootLoadOptions,
    rng: np.random.Generator,
    weights: tuple[float, ...] = RIDGE_WEIGHTS,
) -> dict[str, np.ndarray]:
    """Calibrate on ``opts.samples`` plate loads, judge on ``opts.held_out`` others, for
    each ridge weight: RMS held-out error (fraction of full scale) and the largest
    coefficient."""
    w_train = _loads(rng, opts.samples)
    e_train = bridges.excitations(w_train * WRENCH_SCALE, rng)
    plate = w_train + opts.plate_noise * rng.standard_normal(w_train.shape)
    w_test = _loads(rng, opts.held_out)
    e_test = bridges.excitations(w_test * WRENCH_SCALE, rng)
    err, coef = [], []
    for lam in (0.0, *weights):
        c = fit_ridge(e_train, plate, lam)
        pred = wrench_from_bridges(c, e_test) / WRENCH_SCALE
        err.append(float(np.sqrt(np.mean((pred - w_test) ** 2))))
        coef.append(float(np.max(np.abs(c))))
    return {"ridge": np.array((0.0, *weights)), "held_out_rms": np.array(err), "max_coefficient": np.array(coef)}


def calibrate_foot_load(world: World, opts: FootLoadOptions | None = None, *, seed: int = 0) -> CalibrationResult:
    """Run §5.2.2 for each foot of ``world``'s robot (its sole sites)."""
    opts = opts or FootLoadOptions()
    rng = np.random.default_rng(np.random.SeedSequence([seed, SIDE_STREAM]))
    cells = foot_cells_truth(tuple(world.sole_sites), opts, seed)
    groups = []
    metrics: dict[str, object] = {}
    tables: dict[str, dict[str, np.ndarray]] = {}
    for side in world.sole_sites:
        bridges = cells[side]
        sweep = ridge_sweep(bridges, opts, rng)
        chosen = ridge_sweep(bridges, opts, np.random.default_rng(rng.integers(2**31)), (opts.ridge,))
        err_ridge, err_ols = float(chosen["held_out_rms"][1]), float(chosen["held_out_rms"][0])
        coef_ridge, coef_ols = float(chosen["max_coefficient"][1]), float(chosen["max_coefficient"][0])
        # the calibration's quality as a group: per wrench axis, the held-out RMS error
        w_test = _loads(rng, opts.held_out)
        e_test = bridges.excitations(w_test * WRENCH_SCALE, rng)
        w_train = _loads(rng, opts.samples)
        e_train = bridges.excitations(w_train * WRENCH_SCALE, rng)
        c = fit_ridge(e_train, w_train + opts.plate_noise * rng.standard_normal(w_train.shape), opts.ridge)
        pred = wrench_from_bridges(c, e_test) / WRENCH_SCALE
        rms_axis = np.sqrt(np.mean((pred - w_test) ** 2, axis=0))
        groups.append(
            ParameterGroup(
                f"{side}_wrench_error",
                "fraction of full scale",
                ("fx", "fy", "fz", "mx", "my", "mz"),
                np.zeros(6),
                rms_axis,
                np.ones(6),
                np.ones(6, dtype=bool),
                WRENCH_TOLERANCE,
            )
        )
        metrics[side] = {
            "held_out_rms_ridge": err_ridge,
            "held_out_rms_no_ridge": err_ols,
            "max_coefficient_ridge": coef_ridge,
            "max_coefficient_no_ridge": coef_ols,
            "coefficient_blowup": coef_ols / coef_ridge,
            "ridge": opts.ridge,
            "bridges": BRIDGES_PER_FOOT,
        }
        tables[f"{side}_sweep"] = sweep
        metrics[f"{side}_calibration_matrix"] = c.tolist()
    return CalibrationResult("foot-load", "§5.2.2", tuple(groups), metrics, tables)
