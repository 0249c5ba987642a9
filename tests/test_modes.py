"""Modes of the constrained forward dynamics (thesis §3.7.1, §4.7)."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.models import constrained_forward_dynamics, modal_decomposition
from ipcontrol.world import World


@pytest.fixture(scope="module", params=["stand", "bongo"])
def state(request: pytest.FixtureRequest):
    world = World.load(request.param, "ideal")
    return DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))


def test_forward_map_matches_the_kkt_solution(state) -> None:
    F = constrained_forward_dynamics(state)
    rng = np.random.default_rng(0)
    act = np.flatnonzero(np.any(np.asarray(state.actuation) != 0, axis=1))
    for _ in range(3):
        tau = rng.normal(size=F.shape[0]) * 20
        # the KKT solve with the bias removed: forward(tau) includes −bias, so
        # subtract the zero-torque solution
        qacc = state.forward(tau).qacc - state.forward(np.zeros_like(tau)).qacc
        np.testing.assert_allclose(F @ tau, qacc[act], rtol=1e-7, atol=1e-9)


def test_forward_map_is_symmetric_psd_and_the_feet_remove_six_modes(state) -> None:
    modes = modal_decomposition(state)
    # the symmetry is the physics', not the symmetrisation's: the KKT forward dynamics'
    # response to each unit torque, column by column, is symmetric (measured 2e-13 with
    # |F|max 48.7) and equals the decomposition's F (measured 3e-13; bounds 1e-11)
    S = np.asarray(state.actuation)
    act = np.flatnonzero(np.any(S != 0, axis=1))
    z = state.forward(np.zeros(S.shape[1])).qacc
    raw = np.array([(state.forward(e).qacc - z)[act] for e in np.eye(S.shape[1])]).T
    np.testing.assert_allclose(raw, raw.T, rtol=0, atol=1e-11)
    np.testing.assert_allclose(modes.forward, raw, rtol=0, atol=1e-11)
    assert np.all(np.linalg.eigvalsh(modes.forward) > -1e-9)
    # 34 joints; each foot's 6 rows fix it to its support and the free pelvis takes
    # up 6 of the 12, so joint motion loses 6 directions (§4.7: "the six modes with
    # the largest apparent inertia correspond to the null space of Jc").  On the
    # bongo-board the plank moves too, but the feet are fixed to it, so still 6.
    assert modes.n_constrained == 6
    inertia = modes.effective_inertia
    assert np.all(np.diff(inertia[: modes.rank]) >= 0)
    assert np.all(np.isinf(inertia[modes.rank :]))
    # torque directions produce orthogonal accelerations
    acc = modes.forward @ modes.V[:, : modes.rank]
    gram = acc.T @ acc
    np.testing.assert_allclose(gram, np.diag(np.diag(gram)), atol=1e-9 * np.max(gram))
