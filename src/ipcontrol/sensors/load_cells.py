"""The load cells in the loop: raw readings read through a calibration (thesis §5.2).

A trial's sensor suite (:class:`ipcontrol.sim.sensors.SensorSuite`) gives the joint
torques and the feet's wrenches in calibrated units.  :class:`LoadCellStage` puts the
cells' raw signals between those values and the controller:

* **joint load cells** (§5.2.1): each cell of :attr:`LoadCellStage.joints` reads
  ``raw = (τ − offset) / scale`` (its true calibration,
  :class:`~ipcontrol.sensors.calibration.LinearCalibration`), and the controller reads
  ``scale_c · raw + offset_c`` through the calibration it was given -- the identity
  (uncalibrated) or a fitted one;
* **foot load cells** (§5.2.2): each foot's eight bridges give ``e = P w + noise``
  (:class:`~ipcontrol.sensors.calibration.FootBridges`, ``P`` the truth) and the
  controller reads ``w ≈ C e`` through a 6×8 matrix ``C`` -- the cell design's nominal
  matrix or a fitted one.

The stage keeps the RMS difference between what the controller reads and what an
exactly calibrated cell would have read (:meth:`LoadCellStage.report`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.sensors.calibration import WRENCH_SCALE, FootBridges, LinearCalibration, wrench_from_bridges
from ipcontrol.sensors.measurement import Measurement


@dataclass
class LoadCellStage:
    """The joint and foot load cells between the sensor suite and the controller.

    Attributes:
        joint_index: the cells' places in the measurement's ``joint_torque`` vector.
        joints: their joint names (for the report).
        torque_truth: the cells' true calibration (how a true torque becomes raw).
        torque_read: the calibration the controller reads the raw values through.
        bridges: each foot's bridges (left, right), the truth; empty: feet exact.
        foot_read: each foot's (6, 8) calibration matrix the controller reads with.
        rng: the bridges' noise.
        labels: where each calibration came from (``"nominal"``, or a file), for the
            report.
    """

    joint_index: np.ndarray
    joints: tuple[str, ...]
    torque_truth: LinearCalibration
    torque_read: LinearCalibration
    bridges: tuple[FootBridges, ...]
    foot_read: tuple[np.ndarray, ...]
    rng: np.random.Generator
    labels: dict[str, str] = field(default_factory=dict)
    _sq: dict[str, float] = field(
        init=False, default_factory=lambda: {"joint_torque": 0.0, "foot_force": 0.0, "foot_moment": 0.0}
    )
    _n: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if len(self.bridges) != len(self.foot_read):
            raise InvalidValue("a foot calibration matrix is needed for each foot's bridges")
        for c in self.foot_read:
            if np.shape(c) != (6, 8) or not np.all(np.isfinite(c)):
                raise InvalidValue(f"a foot calibration matrix is 6 x 8 and finite, got shape {np.shape(c)}")
        n = len(self.joint_index)
        if self.torque_truth.scale.shape != (n,) or self.torque_read.scale.shape != (n,):
            raise InvalidValue(f"the joint load cells need {n} scales and offsets")

    def read(self, meas: Measurement) -> Measurement:
        """``meas`` with its joint torques and foot wrenches read through the cells."""
        tau = meas.joint_torque.copy()
        exact = tau[self.joint_index]
        tau[self.joint_index] = self.torque_read.value(self.torque_truth.raw(exact))
        self._sq["joint_torque"] += float(np.sum((tau[self.joint_index] - exact) ** 2))
        force, moment = meas.foot_force.copy(), meas.foot_moment.copy()
        for i, (cell, c) in enumerate(zip(self.bridges, self.foot_read, strict=True)):
            w = np.concatenate([meas.foot_force[i], meas.foot_moment[i]])
            read = wrench_from_bridges(c, cell.excitations(w, self.rng))[0]
            force[i], moment[i] = read[:3], read[3:]
            self._sq["foot_force"] += float(np.sum((read[:3] - w[:3]) ** 2))
            self._sq["foot_moment"] += float(np.sum((read[3:] - w[3:]) ** 2))
        self._n += 1
        return replace(meas, joint_torque=tau, foot_force=force, foot_moment=moment)

    def report(self) -> dict[str, object]:
        """RMS per channel of (read − exactly calibrated) over the ticks read: joint
        torques [N·m] over the cells, foot forces [N] and moments [N·m] over the axes
        of both feet; and where the calibrations came from."""
        n = max(self._n, 1)
        nj, nf = max(len(self.joint_index), 1), max(3 * len(self.bridges), 1)
        return {
            "joint_torque_rms_error_nm": float(np.sqrt(self._sq["joint_torque"] / (n * nj))),
            "foot_force_rms_error_n": float(np.sqrt(self._sq["foot_force"] / (n * nf))),
            "foot_moment_rms_error_nm": float(np.sqrt(self._sq["foot_moment"] / (n * nf))),
            "joints": list(self.joints),
            "calibration": dict(self.labels),
        }


def nominal_foot_matrix(design: np.ndarray) -> np.ndarray:
    """The (6, 8) matrix that reads a cell of sensitivity ``design`` (8, 6) exactly: its
    pseudo-inverse (excitations to full-scale units, as
    :func:`~ipcontrol.sensors.calibration.wrench_from_bridges` expects)."""
    return np.asarray(np.linalg.pinv(np.asarray(design)))


__all__ = ["WRENCH_SCALE", "LoadCellStage", "nominal_foot_matrix"]
