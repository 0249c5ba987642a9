"""A trial's model errors: drawn once (:func:`ipcontrol.world.model_errors.draw_model_errors`),
from the seed stream the §6.3 trials use, and handed on the controller's context in
either scope (:func:`ipcontrol.sim.context.controller_context`)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.sim import TrialConfig, controller_context, model_errors_for
from ipcontrol.world import World
from ipcontrol.world.model_errors import draw_model_errors


@pytest.fixture(scope="module")
def bongo() -> World:
    return World.load("bongo", "ideal")


def test_the_factors_are_the_first_seed_stream_over_the_humanoid(bongo: World) -> None:
    ids = bongo.humanoid_body_ids()
    for seed in range(100, 120):  # the §6.3 trial seeds
        errors = draw_model_errors(bongo, seed=seed, mass_error=0.25)
        rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])
        expected = np.ones(bongo.model.nbody)
        expected[ids] = rng.uniform(0.75, 1.25, size=len(ids))
        np.testing.assert_array_equal(errors.mass_factors, expected)
    assert errors.mass_factors[bongo.body_id("board")] == 1.0
    assert not errors.mass_factors.flags.writeable and not errors.com_offset.flags.writeable


def test_no_mass_error_draws_nothing(bongo: World) -> None:
    errors = draw_model_errors(bongo, seed=4, com_offset_m=0.01)
    assert not errors.masses_perturbed
    np.testing.assert_array_equal(errors.mass_factors, np.ones(bongo.model.nbody))
    np.testing.assert_array_equal(errors.com_offset, [0.01, 0.0, 0.0])
    world = errors.perturbed(bongo)
    assert world is not bongo
    np.testing.assert_array_equal(world.model.body_mass, bongo.model.body_mass)


def test_perturbed_scales_a_fresh_instance_once(bongo: World) -> None:
    errors = draw_model_errors(bongo, seed=101, mass_error=0.25, scope="controller")
    a, b = errors.perturbed(bongo), errors.perturbed(bongo)
    np.testing.assert_array_equal(a.model.body_mass, bongo.model.body_mass * errors.mass_factors)
    np.testing.assert_array_equal(a.model.body_mass, b.model.body_mass)
    np.testing.assert_array_equal(a.model.body_inertia, bongo.model.body_inertia * errors.mass_factors[:, None])


@pytest.mark.parametrize(
    ("scope", "builds_models", "running_exact"),
    [("controller", True, False), ("controller", False, False), ("models", True, True), ("models", False, False)],
)
def test_who_sees_the_mass_errors(scope: str, builds_models: bool, running_exact: bool) -> None:
    config = TrialConfig(task="bongo", seed=101, mass_error=0.25, mass_error_scope=scope, com_offset_m=-0.02)
    context = controller_context(config, builds_models=builds_models)
    nominal = World.load("bongo", "ideal").model.body_mass
    perturbed = nominal * context.model_errors.mass_factors
    np.testing.assert_array_equal(context.model_world.model.body_mass, perturbed)
    np.testing.assert_array_equal(context.world.model.body_mass, nominal if running_exact else perturbed)
    assert context.world is not context.model_world
    assert context.model_errors.scope == scope and context.model_errors.seed == 101
    np.testing.assert_array_equal(context.com_offset, [-0.02, 0.0, 0.0])
    np.testing.assert_array_equal(context.model_errors.mass_factors, model_errors_for(config).mass_factors)


def test_bad_model_errors_name_the_value(bongo: World) -> None:
    with pytest.raises(InvalidChoice, match="models, controller"):
        draw_model_errors(bongo, seed=0, scope="plant")
    with pytest.raises(InvalidValue, match=r"mass_error .*\[0, 0.9\]"):
        draw_model_errors(bongo, seed=0, mass_error=1.5)
    with pytest.raises(InvalidValue, match="com_offset_m"):
        draw_model_errors(bongo, seed=0, com_offset_m=float("nan"))


def _descendants(model, root: int) -> list[int]:
    out = [root]
    for b in range(root + 1, model.nbody):
        if model.body_parentid[b] in out:
            out.append(b)
    return out


def test_scaled_masses_move_the_subtree_com_and_its_jacobian(bongo: World) -> None:
    """MuJoCo's ``subtree_com`` and ``mj_jacSubtreeCom`` use the compiled subtree masses:
    after scaling, both must equal the mass-weighted sums over the new link masses."""
    import mujoco

    errors = draw_model_errors(bongo, seed=101, mass_error=0.25)
    world = errors.perturbed(bongo)
    m = world.model
    d = world.new_data()
    d.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(m, d)
    pelvis = world.root_body
    bodies = _descendants(m, pelvis)
    mass = m.body_mass[bodies]
    np.testing.assert_allclose(m.body_subtreemass[pelvis], mass.sum(), rtol=1e-12)
    np.testing.assert_allclose(m.body_subtreemass[0], m.body_mass.sum(), rtol=1e-12)
    np.testing.assert_allclose(d.subtree_com[pelvis], mass @ d.xipos[bodies] / mass.sum(), atol=1e-12)
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jac, pelvis)
    ref = np.zeros((3, m.nv))
    jb = np.zeros((3, m.nv))
    for b, mb in zip(bodies, mass, strict=True):
        mujoco.mj_jacBodyCom(m, d, jb, None, b)
        ref += mb * jb
    np.testing.assert_allclose(jac, ref / mass.sum(), atol=1e-12)
    # the unscaled subtree com differs by millimetres: the check above can fail
    d0 = bongo.new_data()
    d0.qpos[:] = world.stance_qpos()
    mujoco.mj_forward(bongo.model, d0)
    assert np.linalg.norm(d0.subtree_com[pelvis] - d.subtree_com[pelvis]) > 1e-3
