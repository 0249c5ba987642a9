"""The receding-horizon controller on the real fixed-body reduced model of the bongo-board
closed by the base policy (built here with ``reduce``, ≈ 2 s): ``NodeModel.from_reduced``,
the matrices embedded in tests/test_rhc.py, and the closed loop on the model with the
reduced model's own cost (Q̂, R̂) as well as the diagonal weights."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from test_rhc import BONGO_A, BONGO_B


@pytest.fixture(scope="module")
def reduced():  # type: ignore[no-untyped-def]
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.world.world import World

    world = World.load("bongo", "ideal")
    system = ClosedLoop(
        PlantSystem(world), BasePosePolicy(world, BasePolicyOptions(command=CommandOptions(action_basis="board_tilt")))
    )
    features = resolve_features(world, ["fixed_body"])
    actions = resolve_actions(world, ["command.0"], system.input_kind, system.input_size)
    return reduce(system, features, actions, interval=0.2)


def test_from_reduced_and_embedded_matrices(reduced) -> None:  # type: ignore[no-untyped-def]
    nm = NodeModel.from_reduced(reduced)
    np.testing.assert_array_equal(nm.A, reduced.A)
    np.testing.assert_array_equal(nm.B, reduced.B)
    np.testing.assert_array_equal(nm.x_ref, reduced.x_hat_ref)
    np.testing.assert_array_equal(nm.x_next, reduced.x_hat_next)
    # the constants of tests/test_rhc.py are this model (update them if the base policy changes)
    np.testing.assert_allclose(reduced.A, BONGO_A, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(reduced.B, BONGO_B, rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("cost", ["diagonal", "reduced_Q_R"])
def test_closed_loop_on_the_real_reduced_model(reduced, cost: str) -> None:  # type: ignore[no-untyped-def]
    nm = NodeModel.from_reduced(reduced)
    u_max = 0.1
    kwargs = {"state_cost": reduced.Q_hat, "action_cost": reduced.R_hat} if cost == "reduced_Q_R" else {}
    opts = RHCOptions(horizon=12, state_weight=(100, 100, 1, 1), action_bound=u_max)
    ev, W = np.linalg.eig(nm.A.T)
    k = int(np.argmax(np.abs(ev)))
    lam, w = float(ev[k].real), W[:, k].real
    z_max = abs(float(w @ nm.B[:, 0])) * u_max / (lam - 1.0)
    rng = np.random.default_rng(11)
    tried = 0
    while tried < 10:
        x = nm.x_ref + np.concatenate([rng.uniform(-0.01, 0.01, 2), rng.uniform(-0.02, 0.02, 2)])
        if abs(float(w @ (x - nm.x_ref))) > 0.9 * z_max:
            continue  # unrecoverable by any |u| <= u_max controller (see test_rhc.py)
        tried += 1
        c = RecedingHorizonController(nm, opts, **kwargs)
        for _ in range(40):
            s = c.solve(x)
            assert s.status == "optimal" and abs(s.u0[0]) <= u_max
            x = nm.predict(x, s.u0)
        assert np.all(np.abs(x - nm.x_ref) < 1e-4), (cost, x)
