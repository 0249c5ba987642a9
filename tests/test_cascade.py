"""The cascade API (thesis §4.5): models of the loop beneath through the cache,
exactly the models above a changed level rebuilt, internal state in the model above."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ipcontrol.cascade import Cascade, Level, ModelSpec
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models import ModelCache, ReducedModel
from ipcontrol.policies.base_pose import BasePolicyOptions, BasePosePolicy, GainOptions
from ipcontrol.policies.base_pose.policy import CommandOptions
from ipcontrol.world import World

FEATURES = ModelSpec(("fixed_body",))


class Recorder:
    """A top-level policy that keeps the model it was given and commands zero."""

    name = "recorder"

    def __init__(self, model: ReducedModel | None) -> None:
        self.model = model

    def compute(self, state: EstimatedState) -> np.ndarray:
        return np.zeros(1)


class Lag:
    """A middle level with internal state: its output follows its command through a
    first-order lag ``ż = (c − z)/τ`` (one Euler step per control tick)."""

    name = "lag"

    def __init__(self, tau: float = 0.1, dt: float = 0.001) -> None:
        self.tau, self.dt = tau, dt
        self.command = np.zeros(1)
        self._z = np.zeros(1)

    def set_command(self, c: np.ndarray) -> None:
        self.command = np.asarray(c, dtype=float).reshape(1)

    def compute(self, state: EstimatedState) -> np.ndarray:
        self._z = self._z + self.dt / self.tau * (self.command - self._z)
        return self._z.copy()

    def internal_state(self) -> np.ndarray:
        return self._z.copy()

    def set_internal_state(self, z: np.ndarray) -> None:
        self._z = np.asarray(z, dtype=float).reshape(1).copy()


def base_level(**changes: Any) -> Level:
    opts = BasePolicyOptions(command=CommandOptions(action_basis="board_tilt"), gains=GainOptions(**changes))
    return Level("base", lambda w, _m: BasePosePolicy(w, opts))


def top_level() -> Level:
    return Level("top", lambda _w, m: Recorder(m), FEATURES)


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("bongo", "ideal")


def test_a_gain_change_rebuilds_exactly_the_model_above(world: World) -> None:
    cache = ModelCache()
    c = Cascade(world, [base_level(), top_level()], cache=cache)
    assert [(b.level, b.event) for b in c.builds] == [(1, "build")]
    first = c.models[1]
    assert first is not None and c.top.model is first
    # the same configuration again: served from the cache, nothing rebuilt
    events = c.replace(0, base_level())
    assert [(e.level, e.event) for e in events] == [(1, "hit")]
    assert c.models[1] is first
    # stiffness doubled: the model above is rebuilt (and timed), and it differs
    events = c.replace(0, base_level(Kp=20.0))
    assert [(e.level, e.event) for e in events] == [(1, "build")]
    assert events[0].build_s > 0
    second = c.models[1]
    assert second is not None and second.fingerprint != first.fingerprint
    assert not np.allclose(second.B, first.B, rtol=0.02)
    assert c.base.options.gains.Kp == 20.0
    assert cache.builds == 2


def test_internal_state_joins_the_state_above_and_only_higher_models_rebuild(world: World) -> None:
    cache = ModelCache()
    lag_spec = ModelSpec(("fixed_body",))
    levels = [base_level(), Level("lag", lambda _w, _m: Lag(0.1), lag_spec), top_level()]
    c = Cascade(world, levels, cache=cache)
    assert [(b.level, b.event) for b in c.builds] == [(1, "build"), (2, "build")]
    two, three = c.models[1], c.models[2]
    assert two is not None and three is not None
    # the lag's internal state is part of the state the top model was built from
    assert two.x_ref.internal.shape == (0,) and three.x_ref.internal.shape == (1,)
    # a 0.1 s lag in front of the base policy: less motion after one 0.2 s interval
    # (first-order lag: the integral of the command reaching the base is 0.2 − 0.1(1 − e⁻²))
    ratio = np.abs(three.B[:, 0]) / np.abs(two.B[:, 0])
    assert np.all(ratio < 0.8), ratio
    # replace the middle level: its own model (of the loop beneath it) is a cache hit,
    # the model above it is rebuilt
    events = c.replace(1, Level("lag", lambda _w, _m: Lag(0.05), lag_spec))
    assert [(e.level, e.event) for e in events] == [(1, "hit"), (2, "build")]
    assert c.models[1] is two and c.models[2] is not three
    # the running cascade runs every level top-down
    state = EstimatedState(0.0, world.stance_qpos(), np.zeros(world.nv), None)
    tau = c.compute(state)
    assert tau.shape == (world.nu,) and np.all(np.isfinite(tau))


def test_bad_cascades_are_errors(world: World) -> None:
    with pytest.raises(InvalidValue, match="at least one level"):
        Cascade(world, [])
    with pytest.raises(InvalidValue, match="needs a ModelSpec"):
        Cascade(world, [base_level(), Level("top", lambda _w, m: Recorder(m))])
    with pytest.raises(InvalidValue, match="interval"):
        ModelSpec(("fixed_body",), interval=0.0)
