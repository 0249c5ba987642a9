"""Energy behaviour of the KKT dynamics (thesis eq. 3.1) on the ideal bongo-board.

With no torques, no damping and no joint limits the constrained system is
conservative: the reference integrator must keep kinetic + potential energy constant
while the robot (welded to the plank, which rolls on the roller) collapses under
gravity.  With torques, the energy must change by exactly the actuators' work.
"""

from __future__ import annotations

from functools import cache

import mujoco
import numpy as np

from ipcontrol.dynamics import DynamicsModel, DynamicsState, KKTIntegrator, project_position, project_velocity
from ipcontrol.world import PhysicsOptions, World, world_xml

DURATION_S = 2.0
"""Length of the conservation run [s]."""
DT_S = 0.002
"""Integration step [s]."""
ARMATURE = 0.1
"""Reflected actuator inertia [kg·m²]; keeps the light distal links (hands, feet)
from whipping at > 200 rad/s as the limp robot falls, which only makes the step
size matter more."""
ENERGY_DRIFT_TOL = 0.01
"""Largest |E(t) - E(0)| allowed, as a fraction of the peak kinetic energy (the brief
asks for 1 %; observed: about 1e-5)."""
CONSTRAINT_TOL_M = 1e-4
"""Largest holonomic constraint violation allowed [m, rad] (observed: ~1e-12, the
projection's tolerance)."""


@cache
def conservative_bongo() -> DynamicsModel:
    physics = PhysicsOptions(joint_limits=False, joint_damping=0.0, armature=ARMATURE)
    return DynamicsModel(World(world_xml("bongo", "ideal", physics)))


def perturbed_start(dm: DynamicsModel, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The stance with seeded small joint-angle and velocity perturbations, projected
    onto the constraints."""
    m = dm.model
    rng = np.random.default_rng(seed)
    q = dm.world.stance_qpos()
    dq = rng.normal(size=m.nv) * 0.02  # [rad]
    dq[:6] = 0.0  # floating base: placed by the projection
    mujoco.mj_integratePos(m, q, dq, 1.0)
    q = project_position(dm, q)
    v = rng.normal(size=m.nv) * 0.1  # [rad/s]
    return q, project_velocity(dm.state(q, v), v)


def test_zero_torque_energy_is_conserved() -> None:
    dm = conservative_bongo()
    q0, v0 = perturbed_start(dm, seed=1)
    tr = KKTIntegrator(dm, DT_S).rollout(q0, v0, DURATION_S, sample_every=5)
    energy = tr.total_energy
    peak_ke = float(np.max(tr.kinetic_energy))
    drift = float(np.max(np.abs(energy - energy[0])))
    # the test is not vacuous: the robot really falls (hundreds of joules exchanged)
    assert peak_ke > 1000.0
    assert float(np.max(tr.potential_energy) - np.min(tr.potential_energy)) > 1000.0
    assert drift < ENERGY_DRIFT_TOL * peak_ke
    assert float(np.max(tr.max_residual)) < CONSTRAINT_TOL_M
    assert float(np.max(tr.max_constraint_velocity)) < 1e-9


def test_energy_changes_by_actuator_work() -> None:
    """E(T) - E(0) = ∫ τ·(Sᵀ v) dt with constant random torques (the constraint
    forces do no work).  Also a check that the zero-torque test can fail: the torques'
    work is large compared with its tolerance."""
    dm = conservative_bongo()
    q0, v0 = perturbed_start(dm, seed=2)
    tau = np.random.default_rng(3).normal(size=dm.world.nu) * 20.0  # [N·m]

    def torque(_: DynamicsState) -> np.ndarray:
        return tau

    duration, dt = 0.4, 0.001
    tr = KKTIntegrator(dm, dt).rollout(q0, v0, duration, torque=torque, sample_every=1)
    power = (tr.qvel @ dm.actuation) @ tau  # [W]
    work = float(np.sum(0.5 * (power[1:] + power[:-1])) * dt)
    gained = float(tr.total_energy[-1] - tr.total_energy[0])
    assert abs(work) > 10.0
    assert abs(gained - work) < 1e-5 * abs(work)  # observed: 6e-7
