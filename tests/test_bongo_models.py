"""The grid relinearization of the ``rhc`` controller (``--model relinearize``) and the
SQP's handling of a QP that fails after a first good iteration.

The grid is checked with its model building replaced by fakes (the reference model is
the real fixed-body reduced model, ≈ 1 s): the cells are confined to the box, a cell
whose model grows far faster than the reference's (the physically meaningless far cells
that made the condensed QP numerically indefinite, daqp exit −5) is rejected and
aliased to the nearest accepted cell, and aliases do not use up ``max_models``.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.policies.rhc.condensed import condense
from ipcontrol.tasks.bongo.models import GridRelinearization, spectral_radius


@pytest.fixture(scope="module")
def setup() -> Any:
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import FeatureMap, resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy, CommandOptions
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.world.world import World

    world = World.load("bongo", "ideal")
    opts = BasePolicyOptions(command=CommandOptions(action_basis="board_tilt"))
    system = ClosedLoop(PlantSystem(world), BasePosePolicy(world, opts))
    features = resolve_features(world, ["fixed_body"])
    actions = resolve_actions(world, ["command.0"], system.input_kind, system.input_size)
    base = reduce(system, features, actions, interval=0.2)
    return system, FeatureMap(world, features), actions, base


def _grid(setup: Any, **kw: Any) -> GridRelinearization:
    system, fmap, actions, base = setup
    cell = np.full(base.n_states, 0.01)
    g = GridRelinearization(system, fmap, actions, 0.2, base, cell, **kw)
    growth: dict[str, float] = {"scale": 1.0}

    def model_at(state: Any) -> Any:  # the reference model, its A scaled by growth["scale"]
        return SimpleNamespace(A=base.A * growth["scale"], B=base.B, x_hat_ref=state.x, x_hat_next=state.x + 0.0)

    g.inflation = lambda x: (SimpleNamespace(x=np.asarray(x, dtype=float)), 0.0)  # type: ignore[assignment]
    g.relinearizer.model_at = model_at  # type: ignore[method-assign]
    g.growth = growth  # type: ignore[attr-defined]
    return g


def test_cells_are_confined_to_the_box(setup: Any) -> None:
    g = _grid(setup, span=3)
    x0 = g.origin
    far = x0 + np.array([0.5, -0.5, 0.02, 1e6])
    assert g.key(far) == (3, -3, 2, 3)
    assert g.key(np.full(4, np.nan)) == (0,) * 4
    nm = g(far, np.zeros(1))
    assert (3, -3, 2, 3) in g.models and g.stats.builds == 1
    np.testing.assert_allclose(nm.x_ref, x0 + 0.01 * np.array([3, -3, 2, 3]))
    assert g(far + np.array([1.0, -1.0, 0.0, 1.0]), np.zeros(1)) is nm and g.stats.builds == 1  # the same edge cell


def test_a_cell_growing_far_faster_than_the_reference_is_rejected(setup: Any) -> None:
    g = _grid(setup, max_models=3, max_radius_ratio=1.5)
    good = g(g.origin + np.array([0.01, 0, 0, 0]), np.zeros(1))
    assert spectral_radius(good.A) == pytest.approx(g.base_radius)
    g.growth["scale"] = 2.0  # type: ignore[attr-defined]
    x_bad = g.origin + np.array([0.05, 0, 0, 0])
    used = g(x_bad, np.zeros(1))
    assert used is good  # the nearest accepted cell (1, 0, 0, 0) stands in for (5, 0, 0, 0)
    assert g.stats.failures == 1 and "spectral radius" in g.rejected[g.key(x_bad)]
    assert g(x_bad, np.zeros(1)) is good and g.stats.failures == 1  # not rebuilt
    # the alias does not count towards max_models: one more cell is still built
    g.growth["scale"] = 1.0  # type: ignore[attr-defined]
    x_new = g.origin + np.array([-0.01, 0, 0, 0])
    assert g(x_new, np.zeros(1)) is not good and g.stats.builds == 2 and len(g.models) == 3
    assert g(g.origin + np.array([-0.03, 0, 0, 0]), np.zeros(1)) is g.models[(-1, 0, 0, 0)]


def test_grid_options_name_the_bad_value(setup: Any) -> None:
    system, fmap, actions, base = setup
    with pytest.raises(InvalidValue, match="span"):
        GridRelinearization(system, fmap, actions, 0.2, base, np.ones(4), span=-1)
    with pytest.raises(InvalidValue, match="max_radius_ratio"):
        GridRelinearization(system, fmap, actions, 0.2, base, np.ones(4), max_radius_ratio=0.5)
    with pytest.raises(InvalidValue, match="cell needs 4"):
        GridRelinearization(system, fmap, actions, 0.2, base, np.ones(5))


def _pend(growth: float) -> NodeModel:
    A = np.array([[1.0, 0.2], [0.6, 1.0]]) * growth
    return NodeModel(A, np.array([[0.02], [0.2]]), np.zeros(2), np.zeros(2))


def test_a_failing_later_sqp_iteration_keeps_the_best_iterate_and_says_so() -> None:
    """Iteration 1 (plan 0, the sane model everywhere) solves; its plan leads the model
    into a region whose node model grows ×3000 per node: the condensed Hessian is then
    numerically indefinite (condition number beyond double precision), daqp
    fails, and the SQP returns iteration 1's plan (= the linear QP's), flagged."""
    sane, wild = _pend(1.0), _pend(3000.0)

    def model(x: np.ndarray, u: np.ndarray) -> NodeModel:
        return wild if abs(float(u[0])) > 1e-9 else sane

    opts = RHCOptions(horizon=12, max_iterations=3)
    x0 = np.array([0.1, 0.0])
    rhc = RecedingHorizonController(model, opts, np.zeros(2), n_state=2, n_action=1)
    qp = condense([wild] * 12, rhc.cost)
    ev = np.linalg.eigvalsh(qp.H)
    assert ev.min() < 1e-16 * ev.max()  # not positive definite to double precision
    s = rhc.solve(x0)
    assert s.status == "max_iterations" and not s.held
    assert "best iterate" in s.message and "SQP iteration 2" in s.message
    lin = RecedingHorizonController(sane, opts, np.zeros(2)).solve(x0)
    np.testing.assert_allclose(s.U, lin.U, rtol=1e-9, atol=1e-12)


def _unstable(A: np.ndarray) -> list[complex]:
    ev = np.linalg.eigvals(A)
    return sorted((complex(e) for e in ev if abs(e) > 1.05), key=abs, reverse=True)


@pytest.mark.slow
def test_the_board_angle_state_gives_the_contact_plant_the_ideal_plants_unstable_mode() -> None:
    """``task_model.board_state=auto``: on the contact plant the fixed-body features get
    ``board.angle`` (roller and CoM do not fix the board there: no rolling constraint)
    and the task model has one unstable mode, real, within 2 % of the ideal plant's,
    instead of two real ones (2.35, 1.23 per node); the ideal plant's model is unchanged."""
    from ipcontrol.options import InvalidOption, from_dict
    from ipcontrol.tasks.bongo import BongoController, BongoOptions
    from ipcontrol.tasks.bongo.reference import board_angle_state
    from ipcontrol.world.world import World

    def opts(**task_model: Any) -> BongoOptions:
        return from_dict(BongoOptions, {"observer": {"kind": "none"}, "task_model": task_model})

    ideal, contact = World.load("bongo", "ideal"), World.load("bongo", "contact")
    auto = opts()
    off = opts(board_state="off")
    m_ideal = BongoController(ideal, auto).model
    assert "board.angle" not in m_ideal.features and not board_angle_state(ideal, auto)
    assert board_angle_state(ideal, opts(board_state="on"))
    assert not board_angle_state(contact, opts(reduced_model="free-body"))  # has it already
    m_on = BongoController(contact, auto).model
    m_off = BongoController(contact, off).model
    assert "board.angle" in m_on.features and "board.angle" not in m_off.features
    lam_ideal = _unstable(m_ideal.A)
    assert len(lam_ideal) == 1 and abs(lam_ideal[0].imag) < 1e-9
    lam_off = _unstable(m_off.A)
    assert len(lam_off) == 2 and all(abs(e.imag) < 1e-9 for e in lam_off)
    lam_on = _unstable(m_on.A)
    assert len(lam_on) == 1 and abs(lam_on[0].imag) < 1e-9
    assert lam_on[0].real == pytest.approx(lam_ideal[0].real, rel=0.02)
    with pytest.raises(InvalidOption, match=r"task_model\.board_state"):
        opts(board_state="yes")


@pytest.mark.slow
def test_the_contact_plant_balances_with_the_board_angle_state_and_falls_without() -> None:
    """The nominal contact-plant trial (seed 0) for 5 s: with the default
    ``task_model.board_state=auto`` the board stays within 2 cm of roller travel; with
    ``board_state=off`` the fixed-body controller loses the board before 5 s (it did at
    4.02 s: docs/reproduction.md row (e))."""
    from ipcontrol.experiments import run_trial
    from ipcontrol.experiments.bongo import config

    on = run_trial(config("contact", 0, 5.0)).summary
    assert on["balanced"] and on["max_abs_roller_x_m"] < 0.02, on
    off = run_trial(config("contact", 0, 5.0, controller_options={"task_model": {"board_state": "off"}})).summary
    assert not off["balanced"] and off["failure_time_s"] < 5.0, off


def test_a_model_from_blown_up_rollouts_is_reported(caplog: pytest.LogCaptureFixture) -> None:
    """kd x2 on the contact plant: the model-building loop blows up (docs/reproduction.md
    row e, item g), the observer refuses the model, and the warning says why and how to
    check the rollouts."""
    import logging

    from ipcontrol.tasks.bongo import BongoController, BongoOptions
    from ipcontrol.world.world import World

    with caplog.at_level(logging.WARNING, logger="ipcontrol"):
        ctrl = BongoController(World.load("bongo", "contact"), BongoOptions().with_gain_scale(1.0, 2.0))
    assert ctrl.cascade.top.observer is None
    text = " ".join(r.getMessage() for r in caplog.records if "rhc observer off" in r.getMessage())
    assert "spectral radius" in text and "experiments.bongo g" in text
    radius = float(text.split("spectral radius is ")[1].split()[0])
    assert radius > 10  # far beyond the ≈ 1.9 of a sound model
