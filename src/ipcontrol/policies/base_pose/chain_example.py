"""Thesis Fig. 4.8's three-actuator chain: the minimum-norm and minimum-variance
gravity compensation of :mod:`.gravity` on a system small enough to check by hand
(§4.8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidChoice
from ipcontrol.policies.base_pose.gravity import FloatArray, GravityQPSolution, solve_gravity_qp, variance_weights


@dataclass(frozen=True)
class ChainExample:
    """Thesis Fig. 4.8 as a two-body system with three actuators.

    A heavy body B (mass ``heavy_kg``) and a light body C (``light_kg``) move
    vertically.  Actuator ``a`` pushes B up from the ground, ``b`` pushes B up from C
    (and C down), ``c`` pushes C up from the ground.  Gravity compensation needs
    ``a + b = m_B g`` and ``c − b = m_C g`` (10 g and 1 g for the defaults): one free
    internal force ``t·(1, −1, −1)``.

    Attributes:
        mass_matrix: diag(m_B, m_C) [kg].
        actuation: S (2 x 3).
        bias: the gravity load c = (m_B g, m_C g) [N].
        forward: A = M⁻¹ S: accelerations per unit actuator force [1/kg].
    """

    heavy_kg: float = 10.0
    light_kg: float = 1.0
    g: float = 9.81

    @property
    def mass_matrix(self) -> FloatArray:
        return np.diag([self.heavy_kg, self.light_kg])

    @property
    def actuation(self) -> FloatArray:
        return np.array([[1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])

    @property
    def bias(self) -> FloatArray:
        return np.array([self.heavy_kg, self.light_kg]) * self.g

    @property
    def forward(self) -> FloatArray:
        out: FloatArray = np.asarray(np.linalg.solve(self.mass_matrix, self.actuation), dtype=np.float64)
        return out

    def solve(self, method: str) -> GravityQPSolution:
        """The compensation torques for ``min_norm`` or ``min_variance``."""
        if method not in ("min_norm", "min_variance"):
            raise InvalidChoice("gravity compensation method", method, ("min_norm", "min_variance"))
        w = np.ones(3) if method == "min_norm" else variance_weights(self.forward)
        return solve_gravity_qp(self.mass_matrix, self.bias, self.actuation, w)
