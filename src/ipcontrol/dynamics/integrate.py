"""An accurate integrator of the KKT dynamics of thesis eq. 3.1 (reference, not the plant).

Fourth-order Runge-Kutta on ``(q, v)`` with the constrained accelerations of
:meth:`DynamicsState.forward`, in the Runge-Kutta-Munthe-Kaas form for the floating
base: positions are advanced with ``mj_integratePos`` from the step's start (the
quaternion stays on the unit sphere) and the stage slopes of the rotational
coordinates are corrected by the inverse differential of the exponential map, so
the method keeps its fourth order on the rotation group.  After each step the state can be
projected back onto the constraint manifold (positions by mass-weighted Gauss-Newton
on the holonomic rows, velocities by the mass-orthogonal projection onto ``Jc v = 0``),
and optional Baumgarte terms damp drift between projections.

Used to check energy conservation of the model and as a reference for the plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics.model import DynamicsModel
from ipcontrol.dynamics.state import Baumgarte, DynamicsState
from ipcontrol.errors import InvalidValue, SimulationError

FloatArray = NDArray[np.float64]
TorqueFunction = Callable[[DynamicsState], FloatArray]
"""A policy ``τ = P(state)`` for the reference integrator [N·m]."""


def project_velocity(state: DynamicsState, qvel: FloatArray) -> FloatArray:
    """Mass-orthogonal projection of ``qvel`` onto ``Jc v = 0`` at ``state``'s q.

    ``v - M⁻¹Jcᵀ (Jc M⁻¹ Jcᵀ)⁻¹ Jc v``: the closest admissible velocity in the
    kinetic-energy metric (it never adds kinetic energy)."""
    qvel = np.asarray(qvel, dtype=float)
    if state.nc == 0:
        return qvel.copy()
    # The KKT system with force M v and Jc q̈ = 0 returns exactly v + M⁻¹Jcᵀλ, Jc(·) = 0.
    return state.solve_kkt(state.mass_matrix @ qvel, np.zeros(state.nc)).qacc


def project_position(
    dynamics: DynamicsModel,
    qpos: FloatArray,
    tol: float = 1e-12,
    max_iter: int = 20,
) -> FloatArray:
    """Move ``qpos`` onto the holonomic constraints (residual below ``tol`` [m, rad]).

    Mass-weighted Gauss-Newton: ``δq = -M⁻¹ Jhᵀ (Jh M⁻¹ Jhᵀ)⁻¹ r``, integrated with
    ``mj_integratePos``.

    Raises:
        SimulationError: the residual did not fall below ``tol`` in ``max_iter`` steps.
    """
    m = dynamics.model
    q = np.array(qpos, dtype=float)
    zero_v = np.zeros(m.nv)
    resid = np.inf
    for _ in range(max_iter):
        st = dynamics.state(q, zero_v)
        h = st.holonomic
        r = st.constraints.residual[h]
        resid = float(np.max(np.abs(r))) if r.size else 0.0
        if resid <= tol:
            return q
        Jh = st.constraints.jacobian[h]
        minv_jt = st.mass_solve(Jh.T)
        dq = -minv_jt @ np.linalg.solve(Jh @ minv_jt, r)
        mujoco.mj_integratePos(m, q, dq, 1.0)
    raise SimulationError(
        f"position projection did not converge: residual {resid:.3g} > {tol:.3g} after {max_iter} steps"
    )


@dataclass(frozen=True)
class Trajectory:
    """A reference rollout of the KKT dynamics.

    Attributes:
        time: sample times (n,) [s].
        qpos: positions (n x nq).
        qvel: velocities (n x nv).
        kinetic_energy, potential_energy: (n,) [J].
        max_residual: largest holonomic constraint residual at each sample [m, rad].
        max_constraint_velocity: largest ``|Jc v|`` at each sample [m/s, rad/s].
        dt: integration step [s].
    """

    time: FloatArray
    qpos: FloatArray
    qvel: FloatArray
    kinetic_energy: FloatArray
    potential_energy: FloatArray
    max_residual: FloatArray
    max_constraint_velocity: FloatArray
    dt: float

    @property
    def total_energy(self) -> FloatArray:
        return self.kinetic_energy + self.potential_energy  # type: ignore[no-any-return]


class KKTIntegrator:
    """RK4 on the constrained dynamics ``(q, v) ↦ (v, q̈(q, v, τ))``.

    Args:
        dynamics: the model to integrate.
        dt: step [s].
        baumgarte: drift stabilisation inside the accelerations (default none).
        project: project ``(q, v)`` onto the constraints after every step.
    """

    def __init__(
        self,
        dynamics: DynamicsModel,
        dt: float,
        baumgarte: Baumgarte | None = None,
        project: bool = True,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidValue(f"dt must be a positive number of seconds, got {dt}")
        self.dynamics = dynamics
        self.dt = float(dt)
        m = dynamics.model
        rot: list[int] = []
        for j in range(m.njnt):
            jt = int(m.jnt_type[j])
            if jt == int(mujoco.mjtJoint.mjJNT_FREE):
                rot.append(int(m.jnt_dofadr[j]) + 3)
            elif jt == int(mujoco.mjtJoint.mjJNT_BALL):
                rot.append(int(m.jnt_dofadr[j]))
        self._rotation_dofs = tuple(rot)  # first of three local-frame angular dofs
        self.baumgarte = baumgarte
        self.project = project

    def _dexpinv(self, increment: FloatArray, qvel: FloatArray) -> FloatArray:
        """Tangent-space slope at q0 for velocity ``qvel`` at ``q0 ⊕ increment``.

        With ``q = q0 ⊗ exp(ξ)`` and body angular velocity ω (MuJoCo's free/ball
        convention), ``ξ̇ = ω + ½ ξ×ω + (1/12) ξ×(ξ×ω) + O(|ξ|³|ω|)``; other
        coordinates are unchanged."""
        if not self._rotation_dofs:
            return qvel
        out = np.array(qvel, dtype=float)
        for i in self._rotation_dofs:
            xi, w = increment[i : i + 3], qvel[i : i + 3]
            c = np.cross(xi, w)
            out[i : i + 3] = w + 0.5 * c + np.cross(xi, c) / 12.0
        return out

    def _accel(
        self, q: FloatArray, v: FloatArray, t: float, torque: TorqueFunction | None
    ) -> tuple[FloatArray, DynamicsState]:
        st = self.dynamics.state(q, v, t)
        tau = np.zeros(st.nu) if torque is None else torque(st)
        return st.forward(tau, self.baumgarte).qacc, st

    def step(
        self,
        qpos: FloatArray,
        qvel: FloatArray,
        time: float = 0.0,
        torque: TorqueFunction | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """One RK4 step from ``(qpos, qvel)`` at ``time``; returns the new ``(qpos, qvel)``.

        ``torque`` is evaluated at each stage (zero torque when None)."""
        m = self.dynamics.model
        h = self.dt
        q0 = np.asarray(qpos, dtype=float)
        v0 = np.asarray(qvel, dtype=float)

        def moved(dq: FloatArray) -> FloatArray:
            q = q0.copy()
            mujoco.mj_integratePos(m, q, dq, 1.0)
            return q

        # Runge-Kutta-Munthe-Kaas: stage slopes in the tangent space at q0
        # (velocities corrected by dexp⁻¹ on the rotational dofs of free/ball joints).
        a1, _ = self._accel(q0, v0, time, torque)
        k1 = v0
        x2 = 0.5 * h * k1
        v2 = v0 + 0.5 * h * a1
        a2, _ = self._accel(moved(x2), v2, time + 0.5 * h, torque)
        k2 = self._dexpinv(x2, v2)
        x3 = 0.5 * h * k2
        v3 = v0 + 0.5 * h * a2
        a3, _ = self._accel(moved(x3), v3, time + 0.5 * h, torque)
        k3 = self._dexpinv(x3, v3)
        x4 = h * k3
        v4 = v0 + h * a3
        a4, _ = self._accel(moved(x4), v4, time + h, torque)
        k4 = self._dexpinv(x4, v4)
        q1 = moved(h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0)
        v1 = v0 + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0
        if not (np.all(np.isfinite(q1)) and np.all(np.isfinite(v1))):
            raise SimulationError(f"KKT integration produced a non-finite state at t={time + h:.6g} s")
        if self.project:
            q1 = project_position(self.dynamics, q1)
            v1 = project_velocity(self.dynamics.state(q1, v1, time + h), v1)
        return q1, v1

    def rollout(
        self,
        qpos: FloatArray,
        qvel: FloatArray,
        duration: float,
        torque: TorqueFunction | None = None,
        sample_every: int = 1,
    ) -> Trajectory:
        """Integrate for ``duration`` [s], recording every ``sample_every`` steps."""
        if not (np.isfinite(duration) and duration > 0) or sample_every < 1:
            raise InvalidValue(f"duration must be > 0 s and sample_every >= 1, got {duration}, {sample_every}")
        steps = round(duration / self.dt)
        q = np.array(qpos, dtype=float)
        v = np.array(qvel, dtype=float)
        rows: list[tuple[float, FloatArray, FloatArray, float, float, float, float]] = []

        def record(t: float) -> None:
            st = self.dynamics.state(q, v, t)
            res = st.constraints.residual[st.holonomic]
            rows.append(
                (
                    t,
                    q.copy(),
                    v.copy(),
                    st.kinetic_energy,
                    st.potential_energy,
                    float(np.max(np.abs(res))) if res.size else 0.0,
                    float(np.max(np.abs(st.constraint_velocity))) if st.nc else 0.0,
                )
            )

        record(0.0)
        for k in range(steps):
            q, v = self.step(q, v, k * self.dt, torque)
            if (k + 1) % sample_every == 0:
                record((k + 1) * self.dt)
        cols = list(zip(*rows, strict=True))
        return Trajectory(
            time=np.array(cols[0]),
            qpos=np.array(cols[1]),
            qvel=np.array(cols[2]),
            kinetic_energy=np.array(cols[3]),
            potential_energy=np.array(cols[4]),
            max_residual=np.array(cols[5]),
            max_constraint_velocity=np.array(cols[6]),
            dt=self.dt,
        )
