"""The inertial regressor and the legs' rotation model against MuJoCo (§5.1, §5.3)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ipcontrol.calibration.regressor import body_parameters, known_forces, regressor, set_body_parameters
from ipcontrol.calibration.rig import stand_rig
from ipcontrol.world.world import World

REGRESSOR_ATOL = 1e-9
"""Y φ against mj_inverse [N·m]: the same rigid-body arithmetic, to rounding."""


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("stand")


def _models(world: World) -> list[mujoco.MjModel]:
    rig = stand_rig(world).model
    free = World.load("stand", "contact").model
    for m in (rig, free):
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return [rig, free]


@pytest.mark.parametrize("which", [0, 1], ids=["fixed pelvis", "floating base"])
def test_regressor_matches_inverse_dynamics(world: World, which: int) -> None:
    m = _models(world)[which]
    d = mujoco.MjData(m)
    bodies = list(range(1, m.nbody))
    phi = body_parameters(m, bodies)
    rng = np.random.default_rng(7)
    for _ in range(4):
        q = m.qpos0.copy()
        if m.nq > m.nv:
            quat = rng.standard_normal(4)
            q[3:7] = quat / np.linalg.norm(quat)
            q[7:] += rng.uniform(-0.4, 0.4, m.nq - 7)
        else:
            q += rng.uniform(-0.4, 0.4, m.nq)
        v, a = rng.standard_normal(m.nv), rng.standard_normal(m.nv)
        Y = regressor(m, d, bodies, q, v, a)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, v, a
        mujoco.mj_inverse(m, d)
        np.testing.assert_allclose(Y @ phi + known_forces(m, v, a), d.qfrc_inverse, atol=REGRESSOR_ATOL * 1e3)
        # at rest the regressor gives MuJoCo's gravity forces
        Y0 = regressor(m, d, bodies, q, np.zeros(m.nv), np.zeros(m.nv))
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(Y0 @ phi, d.qfrc_bias, atol=REGRESSOR_ATOL * 1e3)


def test_body_parameters_round_trip(world: World) -> None:
    m = World.load("stand").model
    bodies = list(range(1, m.nbody))
    phi = body_parameters(m, bodies)
    scaled = phi * np.repeat(np.random.default_rng(1).uniform(0.8, 1.2, len(bodies)), 10)
    set_body_parameters(m, bodies, scaled)
    np.testing.assert_allclose(body_parameters(m, bodies), scaled, atol=1e-12)


def test_leg_chain_rotation_matches_kinematics(world: World) -> None:
    rig = stand_rig(world, 0.3)
    m = rig.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    pelvis = m.body("pelvis").id
    for _ in range(5):
        d.qpos[:] = rng.uniform(-0.6, 0.6, m.nq)
        mujoco.mj_kinematics(m, d)
        rp = d.xmat[pelvis].reshape(3, 3)
        for chain in rig.chains.values():
            rots = chain.link_rotations(d.qpos[chain.qpos][None])
            for name, rot in zip(chain.links, rots, strict=True):
                want = rp.T @ d.xmat[m.body(name).id].reshape(3, 3)
                np.testing.assert_allclose(rot[0], want, atol=1e-12)


def test_leg_chains_come_from_the_model(world: World) -> None:
    rig = stand_rig(world)
    assert set(rig.chains) == set(world.sole_sites)
    for chain in rig.chains.values():
        assert len(chain.joints) == 7
        assert all(j in world.actuated_joints for j in chain.joints)
        assert chain.links[-1] == rig.model.body(chain.foot_body).name
