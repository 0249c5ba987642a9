"""The System abstraction: the plant over an interval, closed loops, tangent space."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.pd import JointPDController, PDOptions
from ipcontrol.systems import ClosedLoop, PlantSystem, System, SystemState
from ipcontrol.world import World


@pytest.fixture(scope="module")
def bongo() -> World:
    return World.load("bongo", "ideal")


def test_plant_step_over_many_physics_steps_matches_plain_mujoco(bongo: World) -> None:
    plant = PlantSystem(bongo)
    x = plant.reference_state()
    tau = plant.reference_input() + np.random.default_rng(0).normal(size=bongo.nu)
    got = plant.step(x, tau, 0.05)
    # independent reference: a fresh MjData stepped by hand
    m = bongo.instance().model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = x.qpos, x.qvel
    d.ctrl[:] = np.clip(tau, -bongo.torque_limits, bongo.torque_limits)
    for _ in range(100):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(got.qpos, d.qpos, atol=1e-12)
    np.testing.assert_allclose(got.qvel, d.qvel, atol=1e-10)
    assert got.time == pytest.approx(0.05)
    assert isinstance(plant, System)


def test_interval_must_be_whole_steps(bongo: World) -> None:
    plant = PlantSystem(bongo)
    with pytest.raises(InvalidValue, match="whole number of steps"):
        plant.step(plant.reference_state(), np.zeros(bongo.nu), 0.00075)
    with pytest.raises(InvalidValue, match="positive number of seconds"):
        plant.step(plant.reference_state(), np.zeros(bongo.nu), float("nan"))
    with pytest.raises(InvalidValue, match="non-finite"):
        plant.step(plant.reference_state(), np.full(bongo.nu, np.inf), 0.01)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tangent_space_round_trip_on_the_floating_base(bongo: World, seed: int) -> None:
    plant = PlantSystem(bongo)
    x = plant.reference_state()
    delta = np.random.default_rng(seed).normal(size=plant.tangent_size) * 0.1
    y = plant.displace(x, delta)
    assert np.linalg.norm(y.qpos[3:7]) == pytest.approx(1.0, abs=1e-12)  # quaternion stays unit
    np.testing.assert_allclose(plant.difference(y, x), delta, atol=1e-10)


def test_projection_and_tangent_basis(bongo: World) -> None:
    plant = PlantSystem(bongo)
    x = plant.reference_state()
    assert plant.constraint_violation(x) < 1e-10
    off = plant.displace(x, np.random.default_rng(3).normal(size=plant.tangent_size) * 0.01)
    assert plant.constraint_violation(off) > 1e-4
    back = plant.project(off)
    assert plant.constraint_violation(back) < 1e-9
    N = plant.constraint_tangent_basis(x)
    np.testing.assert_allclose(N.T @ N, np.eye(N.shape[1]), atol=1e-10)
    # 44 dofs, 14 constraints (12 foot + 2 rolling): 30 position and 30 velocity directions
    assert N.shape == (88, 60)
    # a small move along the basis stays on the constraints to second order
    moved = plant.displace(x, 1e-4 * N[:, 0])
    assert plant.constraint_violation(moved) < 1e-7


def test_closed_loop_matches_a_hand_written_control_loop(bongo: World) -> None:
    pd = JointPDController(bongo, PDOptions(reference="stance"))
    loop = ClosedLoop(PlantSystem(bongo), pd)
    assert loop.input_kind == "pose" and loop.input_size == bongo.nu
    x = loop.reference_state()
    cmd = np.zeros(bongo.nu)
    cmd[bongo.actuated_joints.index("left_hip_roll")] = 0.02
    got = loop.step(x, cmd, 0.02)
    # reference: an independent PD on its own model instance, driven tick by tick
    world2 = bongo.instance()
    pd2 = JointPDController(world2, PDOptions(reference="stance"))
    pd2.set_command(cmd)
    m, d = world2.model, mujoco.MjData(world2.model)
    d.qpos[:], d.qvel[:] = x.qpos, x.qvel
    for _ in range(20):
        tau = pd2.compute(EstimatedState(float(d.time), d.qpos.copy(), d.qvel.copy(), None))
        d.ctrl[:] = np.clip(tau, -world2.torque_limits, world2.torque_limits)
        for _ in range(2):
            mujoco.mj_step(m, d)
    np.testing.assert_allclose(got.qpos, d.qpos, atol=1e-10)
    # the loop restores the policy's own command afterwards
    np.testing.assert_array_equal(pd.command, np.zeros(bongo.nu))


class _IntegratingPD:
    """A PD with an integral term: internal state = the integrated pose error."""

    name = "pid"
    command_kind = "pose"

    def __init__(self, world: World) -> None:
        self.pd = JointPDController(world, PDOptions(reference="stance"))
        self.world = world
        self.ki = 5.0
        self._z = np.zeros(world.nu)

    @property
    def command(self) -> np.ndarray:
        return self.pd.command

    def set_command(self, delta_q: np.ndarray) -> None:
        self.pd.set_command(delta_q)

    def internal_state(self) -> np.ndarray:
        return self._z.copy()

    def set_internal_state(self, z: np.ndarray) -> None:
        self._z = np.array(z, dtype=float)

    def compute(self, state: EstimatedState) -> np.ndarray:
        err = self.pd.q_ref + self.pd.command - state.qpos[self.world.actuated_qpos]
        self._z = self._z + err * 0.001
        return self.pd.compute(state) + self.ki * self.pd.kp * self._z


def test_a_policy_with_internal_state_adds_it_to_the_closed_loop_state(bongo: World) -> None:
    loop = ClosedLoop(PlantSystem(bongo), _IntegratingPD(bongo))
    assert loop.tangent_size == 2 * bongo.nv + bongo.nu
    x = loop.reference_state()
    assert x.internal.shape == (bongo.nu,)
    cmd = np.zeros(bongo.nu)
    cmd[0] = 0.05
    y = loop.step(x, cmd, 0.01)
    # the integrator advanced by the error sum over 10 ticks (≈ 10 ms × 0.05 rad at the start)
    assert 0.0 < y.internal[0] < 0.05 * 0.01 + 1e-9
    # the internal state enters the dynamics: a different integrator state gives a different step
    z = np.zeros(bongo.nu)
    z[0] = 0.01
    y2 = loop.step(SystemState(x.qpos, x.qvel, z), cmd, 0.01)
    assert not np.allclose(y2.qpos, y.qpos)
    N = loop.constraint_tangent_basis(x)
    assert N.shape == (loop.tangent_size, 60 + bongo.nu)


def test_closed_loop_rejects_a_policy_without_a_command(bongo: World) -> None:
    class Bare:
        name = "bare"

        def compute(self, state: EstimatedState) -> np.ndarray:
            return np.zeros(34)

    with pytest.raises(InvalidValue, match="takes a command"):
        ClosedLoop(PlantSystem(bongo), Bare())  # type: ignore[arg-type]
    loop = ClosedLoop(PlantSystem(bongo), JointPDController(bongo, PDOptions(reference="stance")))
    with pytest.raises(InvalidValue, match="shape"):
        loop.step(loop.reference_state(), np.zeros(3), 0.01)


def test_fingerprint_tracks_gains_and_masses_but_not_scratch_values(bongo: World) -> None:
    world = bongo.instance()
    pd = JointPDController(world, PDOptions(reference="stance"))
    loop = ClosedLoop(PlantSystem(world), pd)
    f0 = loop.fingerprint()
    loop.step(loop.reference_state(), np.zeros(world.nu), 0.01)  # changes the PD's last-tick scratch values
    assert loop.fingerprint() == f0
    pd.kp = pd.kp * 1.1
    f1 = loop.fingerprint()
    assert f1 != f0
    world.model.body_mass[world.body_id("torso")] *= 1.05
    assert loop.fingerprint() not in (f0, f1)


@pytest.mark.parametrize("where", ["qpos", "qvel"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_reading_a_non_finite_plant_state_raises(where: str, bad: float) -> None:
    """The closed loop's tick reads the plant through ``read_arrays``: one non-finite
    entry anywhere raises; a finite state comes back as copies of the data."""
    from ipcontrol.errors import SimulationError

    plant = PlantSystem(World.load("stand", "ideal"))
    x = plant.reference_state()
    plant.load(x)
    t, q, v = plant.read_arrays()
    assert t == x.time and np.array_equal(q, x.qpos) and np.array_equal(v, x.qvel)
    q[0] += 1.0  # a copy: the data keeps its value
    assert plant.data.qpos[0] == x.qpos[0]
    getattr(plant.data, where)[3] = bad
    with pytest.raises(SimulationError, match="non-finite"):
        plant.read_arrays()
    with pytest.raises(SimulationError, match="non-finite"):
        plant.read()
