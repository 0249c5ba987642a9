"""A change beneath a level rebuilds every model above it, whatever its kind (thesis §4.5).

For each task-model kind of the ``rhc`` controller (``linear``, ``relinearize``,
``library``, ``full_state``), every option of every level beneath the task policy that
enters a model (the base policy's gains, gravity compensation, output QP and inflation;
the damper's gain and filter) is changed one at a time through
:meth:`~ipcontrol.tasks.bongo.BongoController.set_options`: the task model is built
again (new content hash, new loop hash), of the loop that carries the new option, and no
model at or below the changed level is requested.  A generic cascade checks the same
for a level with a model of its own kind between others.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ipcontrol.cascade import Cascade, Level, LoopBeneath, ModelSpec
from ipcontrol.models.cache import ModelCache
from ipcontrol.options import describe, from_dict, override
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy
from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.policies.damping import RateDamper
from ipcontrol.systems import ClosedLoop
from ipcontrol.tasks.bongo import BongoController, BongoOptions
from ipcontrol.tasks.bongo import models as bongo_models
from ipcontrol.world import World

FAST = {"rhc": {"node_dt": 0.005, "horizon": 4}, "observer": {"kind": "none"}}
"""Short nodes (every model is built of 5-tick rollouts), no observer to design."""
KINDS: dict[str, dict[str, Any]] = {
    "linear": {},
    "relinearize": {"task_model": {"kind": "relinearize"}},
    "library": {"task_model": {"kind": "library"}},
    "full_state": {"task_model": {"task_state": "full"}},
}
CHANGES: dict[str, Any] = {
    "base.gains.design": "diagonal",
    "base.gains.Kp": 12.0,
    "base.gains.Ks": 1.2,
    "base.gains.stiffness_per_kp": 11.0,
    "base.gains.soft_modes": 4,
    "base.gains.soft_scale": 0.6,
    "base.gains.heavy_modes": 2,
    "base.gains.heavy_damping_scale": 1.4,
    "base.gains.null_inertia": 0.5,
    "base.gains.lqr_q_vel": 1.0,
    "base.gravity.method": "min_norm",
    "base.gravity.support": False,
    "base.gravity.cop_margin_m": 0.025,
    "base.gravity.min_normal_force_n": 90.0,
    "base.output_qp.enabled": False,
    "base.output_qp.solver": "proxsuite",
    "base.output_qp.metric": "torque",
    "base.output_qp.cop_margin_m": 0.015,
    "base.output_qp.min_normal_force_n": 90.0,
    "base.inflation.correction": False,
    "base.inflation.extent": 0.12,
    "damper.gain": 0.7,
    "damper.filter_s": 0.01,
}
NOT_IN_A_MODEL = {
    "base.command.action_basis": "set by task_model.second_action",
    "base.command.action": "the level above sets the command",
    "base.command.step": "the level above sets the command",
    "base.command.step_time_s": "the level above sets the command",
    "base.reference_qpos": "set by task_model.reference",
}


def _options(kind: str) -> BongoOptions:
    return from_dict(BongoOptions, {**FAST, **KINDS[kind]})


def _policies(system: Any) -> list[Any]:
    """The policies of a closed loop, innermost (the base policy) first."""
    out = []
    while isinstance(system, ClosedLoop):
        out.append(system.policy)
        system = system.inner
    return out[::-1]


def _value(options: BongoOptions, key: str) -> Any:
    obj: Any = options
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


@pytest.fixture(scope="module")
def cache() -> ModelCache:
    return ModelCache()


def test_the_changes_cover_every_lower_level_option() -> None:
    lower = {i.key for i in describe(BongoOptions) if i.key.split(".")[0] in ("base", "damper")}
    assert lower == set(CHANGES) | set(NOT_IN_A_MODEL)
    defaults = BongoOptions()
    for key, value in CHANGES.items():
        assert _value(defaults, key) != value, key


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_lower_option_rebuilds_the_task_model_of_every_kind(
    world: World, cache: ModelCache, kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(bongo_models, "LIBRARY_OFFSETS", {"roller.x": (0.03,)})  # a library of two models
    ctrl = BongoController(world, _options(kind), cache=cache)
    top = len(ctrl.cascade.levels) - 1
    (before,) = ctrl.model_provenance()
    assert before["level"] == top and before["kind"] == kind
    seen = {before["fingerprint"]}
    defaults = ctrl.options
    for key, value in CHANGES.items():
        new = override(defaults, key, value)  # one option off the defaults (the last one back)
        events = ctrl.set_options(new)
        (after,) = ctrl.model_provenance()
        # the task model and only it was requested, built of a changed loop
        assert [e.level for e in events] == [len(ctrl.cascade.levels) - 1], (key, events)
        assert after["fingerprint"] not in seen, key
        assert after["loop_fingerprint"] != before["loop_fingerprint"], key
        assert after["kind"] == kind
        seen.add(after["fingerprint"])
        # the running levels and the model's loop carry the new option
        loop = ctrl.cascade.loop_beneath(len(ctrl.cascade.levels) - 1)
        assert loop.fingerprint() == after["loop_fingerprint"], key
        base = _policies(loop)[0]
        assert isinstance(base, BasePosePolicy)
        assert base.options == new.base_options(ctrl.model_reference_qpos), key
        assert ctrl.cascade.base.options == new.base_options(ctrl.reference_qpos), key
        damper = _policies(loop)[1]
        assert isinstance(damper, RateDamper)
        assert damper.gain[0, 0] == new.damper.gain and damper.time_constant == new.damper.filter_s
        if kind == "relinearize":  # the cells are rolled out on the loop that carries the option
            grid = ctrl.nonlinear
            assert _policies(grid.relinearizer.system)[0].options == base.options, key
            assert grid.system is grid.relinearizer.system
        if kind in ("linear", "relinearize", "library"):
            assert ctrl.model.system_fingerprint == after["loop_fingerprint"], key
        if kind == "library":
            assert len(ctrl.nonlinear) == 2
    ctrl.set_options(defaults)  # back: the model of the first loop again
    (back,) = ctrl.model_provenance()
    assert back["loop_fingerprint"] == before["loop_fingerprint"]
    assert back["fingerprint"] == before["fingerprint"]


@pytest.mark.slow
def test_a_gain_change_rolls_the_relinearized_cells_out_on_the_new_loop(world: World) -> None:
    """``set_gain_scale(2, 1)`` on the ``relinearize`` task model: the cells are built of
    a loop whose base policy has Kp = 20, and a cell built after the change differs from
    the same cell built before."""
    ctrl = BongoController(world, _options("relinearize"))
    grid = ctrl.nonlinear
    cell = (1,) + (0,) * (grid.cell.size - 1)
    before = grid.build(cell)
    ctrl.set_gain_scale(2.0, 1.0)
    new = ctrl.nonlinear
    assert new is not grid and new.stats.builds == 0
    assert ctrl.cascade.base.options.gains.Kp == pytest.approx(20.0)
    assert _policies(new.relinearizer.system)[0].options.gains.Kp == pytest.approx(20.0)
    after = new.build(cell)
    assert new.stats.builds == 1
    assert not np.allclose(after.B, before.B, rtol=1e-3)


class _Top:
    name = "top"

    def __init__(self, _world: World, model: Any) -> None:
        self.model = model

    def compute(self, state: Any) -> np.ndarray:
        return np.zeros(1)


class _Scaled:
    """A model of a kind of its own: the loop's linear model, tagged."""

    def __init__(self, loop: LoopBeneath) -> None:
        self.linear = loop.linear()
        self.loop_fingerprint = loop.fingerprint()
        self.fingerprint = "scaled:" + self.linear.fingerprint


class _Pass:
    """A middle level passing its command through, scaled by ``k``."""

    name = "pass"

    def __init__(self, k: float) -> None:
        self.k = k
        self.command = np.zeros(1)

    def set_command(self, c: np.ndarray) -> None:
        self.command = np.asarray(c, dtype=float).reshape(1)

    def compute(self, state: Any) -> np.ndarray:
        return self.k * self.command


def test_a_generic_cascade_rebuilds_models_above_a_change_and_keeps_those_at_and_below(world: World) -> None:
    opts = BasePolicyOptions(command=CommandOptions(action_basis="board_tilt"))
    base = Level("base", lambda w, _m: BasePosePolicy(w, opts))
    mid_spec = ModelSpec(("roller.x",), interval=0.05)
    top_spec = ModelSpec(("roller.x",), interval=0.05, kind="scaled", build=_Scaled)
    c = Cascade(world, [base, Level("mid", lambda _w, _m: _Pass(1.0), mid_spec), Level("top", _Top, top_spec)])
    mid, top = c.models[1], c.models[2]
    assert [(p["level"], p["kind"]) for p in c.provenance()] == [(1, "linear"), (2, "scaled")]
    assert top.loop_fingerprint == c.provenance()[1]["loop_fingerprint"] == c.loop_beneath(2).fingerprint()
    # a change at level 1: its own model (of the unchanged loop beneath) is kept, the one above rebuilt
    events = c.replace(1, Level("mid", lambda _w, _m: _Pass(0.5), mid_spec))
    assert [(e.level, e.event) for e in events] == [(1, "hit"), (2, "build")]
    assert c.models[1] is mid and c.models[2] is not top
    assert c.models[2].loop_fingerprint != top.loop_fingerprint
    assert not np.allclose(c.models[2].linear.B, top.linear.B)
    # the top replaced with the same spec object: its model is kept, no request made
    kept = c.models[2]
    assert c.replace(2, Level("top", _Top, top_spec)) == []
    assert c.models[2] is kept and c.top.model is kept
