"""Modal PD gains (thesis §4.7, §6.4's Kp/Ks knobs) and the alternatives (per-joint,
LQR in mode space, §7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.models.modes import ModalDecomposition, modal_decomposition
from ipcontrol.options import InvalidOption
from ipcontrol.policies.base_pose import GainOptions, design_gains, diagonal_gains, modal_gains, modal_lqr_gains
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml


@pytest.fixture(scope="module")
def modes() -> ModalDecomposition:
    world = World(world_xml("bongo", "ideal", PhysicsOptions(board_locked=True)))
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    return modal_decomposition(st)


def test_free_modes_get_the_same_natural_frequency(modes: ModalDecomposition) -> None:
    """Independent check through F: the closed loop q̈ = −F Kp e has eigenvalue ω² on
    every free mode that is not scaled."""
    opt = GainOptions(Kp=10.0, stiffness_per_kp=10.0)
    g = modal_gains(modes, opt)
    F = modes.forward
    r = modes.rank
    for k in range(opt.soft_modes, r):
        u = modes.U[:, k]
        assert u @ F @ g.kp @ u == pytest.approx(100.0, rel=1e-6)
    for k in range(opt.soft_modes):
        u = modes.U[:, k]
        assert u @ F @ g.kp @ u == pytest.approx(50.0, rel=1e-6)  # halved (thesis: first five modes)


def test_damping_ratio_is_ks_and_the_heavy_modes_get_25_percent_more(modes: ModalDecomposition) -> None:
    g = modal_gains(modes, GainOptions(Ks=0.6))
    r = modes.rank
    F = modes.forward
    for k in range(r):
        u = modes.U[:, k]
        omega = math.sqrt(u @ F @ g.kp @ u)
        zeta = (u @ F @ g.kd @ u) / (2 * omega)
        expected = 0.6 * (1.25 if k >= r - 3 else 1.0)
        assert zeta == pytest.approx(expected, rel=1e-6)


def test_knobs_scale_the_gains(modes: ModalDecomposition) -> None:
    base = modal_gains(modes, GainOptions(Kp=10.0, Ks=1.0))
    stiffer = modal_gains(modes, GainOptions(Kp=40.0, Ks=1.0))
    less_damped = modal_gains(modes, GainOptions(Kp=10.0, Ks=0.5))
    np.testing.assert_allclose(stiffer.kp, 4.0 * base.kp, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(stiffer.kd, 2.0 * base.kd, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(less_damped.kd, 0.5 * base.kd, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(less_damped.kp, base.kp)


def test_constrained_modes_get_a_moderate_uniform_inertia(modes: ModalDecomposition) -> None:
    assert modes.n_constrained == 6
    g = modal_gains(modes)
    free = modes.effective_inertia[: modes.rank]
    null = g.mode_inertia[modes.rank :]
    assert np.all(null == null[0]) and null[0] == pytest.approx(np.median(free))
    # gains act in the null space of Jc too (not zero, as 1/σ = ∞ would make them)
    for k in range(modes.rank, modes.U.shape[1]):
        u = modes.U[:, k]
        assert u @ g.kp @ u == pytest.approx(100.0 * null[0], rel=1e-6)
    g2 = modal_gains(modes, GainOptions(null_inertia=0.5))
    assert np.all(g2.mode_inertia[modes.rank :] == 0.5)


def test_gain_matrices_have_the_designed_modes(modes: ModalDecomposition) -> None:
    """Each design's K_p, K_d act on its basis as the per-mode stiffness and damping:
    ``K B = B diag(k)`` with ``B`` orthonormal (so K is symmetric positive definite with
    exactly those eigenvalues).  Measured 2e-15 relative; bound 1e-12."""
    for design in ("modal", "diagonal", "lqr"):
        g = design_gains(modes, GainOptions(design=design))
        B = g.basis
        np.testing.assert_allclose(B.T @ B, np.eye(B.shape[1]), rtol=0, atol=1e-12)
        for K, k in ((g.kp, g.mode_stiffness), (g.kd, g.mode_damping)):
            assert np.all(k > 0)
            np.testing.assert_allclose(K @ B, B * k, rtol=0, atol=1e-12 * np.max(np.abs(K)))
            np.testing.assert_allclose(np.linalg.eigvalsh(K), np.sort(k), rtol=1e-10)


def test_diagonal_design_uses_the_inertia_seen_at_each_joint(modes: ModalDecomposition) -> None:
    g = diagonal_gains(modes, GainOptions(Kp=10.0, Ks=1.0))
    assert np.count_nonzero(g.kp - np.diag(np.diag(g.kp))) == 0
    m = 1.0 / np.diag(modes.forward)
    np.testing.assert_allclose(np.diag(g.kp), 100.0 * m)
    np.testing.assert_allclose(np.diag(g.kd), 2.0 * np.sqrt(100.0 * m * m))


def test_modal_lqr_matches_the_double_integrator_riccati_solution(modes: ModalDecomposition) -> None:
    """Closed form for ẍ = u/m with cost m(q x² + q_v ẋ²) + u²/m: k = m√q, d = m√(q_v + 2√q)."""
    opt = GainOptions(design="lqr", Kp=10.0, stiffness_per_kp=10.0, lqr_q_vel=30.0)
    g = modal_lqr_gains(modes, opt)
    q = 100.0**2
    np.testing.assert_allclose(g.mode_stiffness, g.mode_inertia * math.sqrt(q), rtol=1e-6)
    np.testing.assert_allclose(g.mode_damping, g.mode_inertia * math.sqrt(30.0 + 2 * math.sqrt(q)), rtol=1e-6)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"Kp": float("nan")}, r"option Kp: nan is out of range; valid: > 0"),
        ({"Kp": -1.0}, r"option Kp: -1\.0 is out of range; valid: > 0"),
        ({"Ks": -0.5}, r"option Ks: -0\.5 is out of range; valid: >= 0"),
        ({"Ks": float("inf")}, r"option Ks: inf is out of range"),
        ({"Kp": 0.0}, r"option Kp: 0\.0 is out of range; valid: > 0"),
        ({"soft_modes": -1}, r"option soft_modes: -1 is out of range; valid: >= 0"),
        ({"soft_modes": 1.5}, r"option soft_modes: must be an integer, got 1\.5"),
        ({"null_inertia": 0.0}, r"option null_inertia: 0\.0 is out of range; valid: > 0"),
    ],
)
def test_bad_gains_are_rejected_naming_the_option(change: dict[str, float], message: str) -> None:
    with pytest.raises(InvalidOption, match=message):
        GainOptions(**change)  # type: ignore[arg-type]


def test_unknown_design_lists_the_choices() -> None:
    with pytest.raises(InvalidOption, match="option design: 'pid' is not valid; valid: modal, diagonal, lqr"):
        GainOptions(design="pid")
