"""Raw-signal models of the sensors that ch. 5 of the thesis calibrates.

* :class:`LinearCalibration`: a per-channel linear map from raw readings to units,
  ``value = scale · raw + offset`` -- the joint potentiometers (§5.1) and the joint
  load cells (§5.2.1).  Its inverse, :meth:`LinearCalibration.raw`, is how a
  simulated sensor produces raw readings from the true values.
* :class:`FootBridges`: a foot load cell's strain-gauge bridges (§5.2.2): excitations
  ``e = P w + noise`` of the sole's wrench ``w`` for an unknown 8×6 matrix ``P``; the
  fitted 6×8 calibration matrix ``C`` turns them back into a wrench, ``w ≈ C e``.

The trial's :class:`ipcontrol.sim.sensors.SensorSuite` reads calibrated units; these
models are used by the calibration rigs (:mod:`ipcontrol.calibration`) and, in a trial
with ``calibration_from``, by :class:`ipcontrol.sensors.load_cells.LoadCellStage`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidValue

BRIDGES_PER_FOOT = 8
"""Strain-gauge bridges in each foot load cell (§5.2.2)."""
WRENCH_SCALE = np.array([1000.0, 1000.0, 1000.0, 50.0, 50.0, 50.0])
"""Nominal full scale of a foot wrench (force [N], moment [N·m]): the bridges'
sensitivities are drawn per unit of full scale."""
DESIGN_SEED = 5220
"""Seed of :func:`bridge_design`: every foot cell is built to one design."""


def bridge_design() -> np.ndarray:
    """The foot cell's design sensitivity (8, 6): each bridge senses a fixed mix of the
    six wrench axes (unit rows; the cell is over-determined by two bridges).  Its
    pseudo-inverse is the cell's nominal calibration."""
    p = np.random.default_rng(DESIGN_SEED).standard_normal((BRIDGES_PER_FOOT, 6))
    return np.asarray(p / np.linalg.norm(p, axis=1, keepdims=True))


@dataclass(frozen=True)
class LinearCalibration:
    """``value = scale · raw + offset`` per channel.

    Attributes:
        scale: per-channel scale (unit per raw unit), non-zero.
        offset: per-channel zero offset (value at raw 0), in the value's unit.
    """

    scale: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        s, o = np.asarray(self.scale, dtype=float), np.asarray(self.offset, dtype=float)
        if s.shape != o.shape or not np.all(np.isfinite(s)) or not np.all(np.isfinite(o)) or np.any(s == 0):
            raise InvalidValue("a linear calibration needs finite, non-zero scales and finite offsets of one shape")
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "offset", o)

    @classmethod
    def identity(cls, n: int) -> LinearCalibration:
        return cls(np.ones(n), np.zeros(n))

    @classmethod
    def drawn(cls, n: int, scale_std: float, offset_std: float, rng: np.random.Generator) -> LinearCalibration:
        """Scales ``1 + N(0, scale_std)`` and offsets ``N(0, offset_std)``."""
        return cls(1.0 + scale_std * rng.standard_normal(n), offset_std * rng.standard_normal(n))

    def value(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated values of raw readings (channels last)."""
        return self.scale * np.asarray(raw) + self.offset

    def raw(self, value: np.ndarray) -> np.ndarray:
        """The raw readings a sensor with this calibration gives for true values."""
        return (np.asarray(value) - self.offset) / self.scale


@dataclass(frozen=True)
class FootBridges:
    """One foot load cell's bridges: ``e = P (w / WRENCH_SCALE) + noise``
    (+ a small quadratic cross-talk, the "small nonlinearities" of §5.2.2).

    Attributes:
        sensitivity: ``P``, (8, 6) excitation per unit of full-scale wrench [V].
        noise_std: white noise on each excitation [V].
        nonlinearity: size of the quadratic cross-talk, relative to the linear part.
        crosstalk: (8, 6) directions of the quadratic term (drawn with ``P``).
    """

    sensitivity: np.ndarray
    noise_std: float
    nonlinearity: float
    crosstalk: np.ndarray

    @classmethod
    def drawn(
        cls,
        rng: np.random.Generator,
        noise_std: float = 1e-3,
        nonlinearity: float = 0.005,
        sensitivity_error: float = 0.05,
    ) -> FootBridges:
        """A cell built to :func:`bridge_design` whose sensitivities are off it by
        ``sensitivity_error`` (each row moved by a random vector of about that norm:
        the gauges' bonding and gauge factors), with its cross-talk directions."""
        p = bridge_design() + sensitivity_error / np.sqrt(6.0) * rng.standard_normal((BRIDGES_PER_FOOT, 6))
        return cls(p, float(noise_std), float(nonlinearity), rng.standard_normal((BRIDGES_PER_FOOT, 6)))

    def excitations(self, wrench: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Bridge excitations [V] for wrenches ((n, 6), [N, N·m]): (n, 8)."""
        u = np.atleast_2d(wrench) / WRENCH_SCALE
        e = u @ self.sensitivity.T + self.nonlinearity * (u**2) @ self.crosstalk.T
        return e + self.noise_std * rng.standard_normal(e.shape)


def wrench_from_bridges(calibration: np.ndarray, excitations: np.ndarray) -> np.ndarray:
    """Foot wrenches [N, N·m] read through a fitted (6, 8) calibration matrix (which
    maps excitations to full-scale units, :data:`WRENCH_SCALE`)."""
    return (np.atleast_2d(excitations) @ np.asarray(calibration).T) * WRENCH_SCALE
