"""Result types shared by the calibration procedures: recovered against true values
per parameter group, with the bound the tests hold the error to."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ParameterGroup:
    """One group of identified parameters (e.g. the joint scales).

    Attributes:
        name: the group's name.
        unit: the unit of its values and of :attr:`error`.
        labels: one label per parameter (joint, body or axis names).
        true: the simulated truth.
        recovered: what the procedure identified.
        prior: the value the procedure started from.
        observable: which parameters the data determine (the rest stay at the prior
            and are left out of :attr:`error`).
        tolerance: the bound on :attr:`error` (docs/calibration.md states each).
    """

    name: str
    unit: str
    labels: tuple[str, ...]
    true: np.ndarray
    recovered: np.ndarray
    prior: np.ndarray
    observable: np.ndarray
    tolerance: float

    @property
    def error(self) -> float:
        """Largest recovered-vs-true error over the observable parameters."""
        obs = np.asarray(self.observable, dtype=bool)
        if not obs.any():
            return 0.0
        return float(np.max(np.abs(self.recovered[obs] - self.true[obs])))

    @property
    def prior_error(self) -> float:
        """Largest prior-vs-true error over the same parameters."""
        obs = np.asarray(self.observable, dtype=bool)
        if not obs.any():
            return 0.0
        return float(np.max(np.abs(self.prior[obs] - self.true[obs])))

    @property
    def within_tolerance(self) -> bool:
        return self.error <= self.tolerance

    def unobservable(self) -> tuple[str, ...]:
        return tuple(label for label, o in zip(self.labels, self.observable, strict=True) if not o)

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "error": self.error,
            "prior_error": self.prior_error,
            "tolerance": self.tolerance,
            "within_tolerance": self.within_tolerance,
            "unobservable": list(self.unobservable()),
            "parameters": {
                label: {"true": float(t), "recovered": float(r), "prior": float(p), "observable": bool(o)}
                for label, t, r, p, o in zip(
                    self.labels, self.true, self.recovered, self.prior, self.observable, strict=True
                )
            },
        }


@dataclass(frozen=True)
class CalibrationResult:
    """What one procedure identified.

    Attributes:
        procedure: its name (``kinematic``, ``recalibrate``, ...).
        thesis: the section it follows.
        groups: the parameter groups.
        metrics: further numbers (residuals, CoM errors, sweeps), plain data.
        data: the recorded data, one table of equal-length columns per name.
    """

    procedure: str
    thesis: str
    groups: tuple[ParameterGroup, ...]
    metrics: dict[str, Any] = field(default_factory=dict)
    data: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)

    def group(self, name: str) -> ParameterGroup:
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(name)

    @property
    def within_tolerance(self) -> bool:
        return all(g.within_tolerance for g in self.groups)

    def to_dict(self) -> dict[str, Any]:
        return {
            "procedure": self.procedure,
            "thesis": self.thesis,
            "within_tolerance": self.within_tolerance,
            "groups": {g.name: g.to_dict() for g in self.groups},
            "metrics": self.metrics,
        }

    def table(self) -> str:
        """Recovered vs true per group, one line each."""
        lines = [f"{self.procedure} ({self.thesis})"]
        for g in self.groups:
            unobs = g.unobservable()
            note = f"; unobservable: {', '.join(unobs)}" if unobs else ""
            ok = "ok" if g.within_tolerance else "OVER"
            lines.append(
                f"  {g.name:<24} error {g.error:.3g} {g.unit} (prior {g.prior_error:.3g}, "
                f"tolerance {g.tolerance:g}) {ok}{note}"
            )
        return "\n".join(lines)
