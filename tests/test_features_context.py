"""The ``rhc`` task policy's per-tick glue against reference code it
replaces, bit for bit: the feature map's persistent contexts (renewed per state, the
prop values split into :meth:`FeatureContext.board` and :meth:`FeatureContext.roller`)
against a verbatim copy of the reference context, closures and evaluation; the pose
features' slice-and-``dot`` reads against their reference fancy-index-and-``@`` form; the
receding-horizon controller's argument checks against the reference ``solve`` prologue;
:meth:`RHCSolution._new` against the dataclass constructor."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import pytest

from ipcontrol import _compiled
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.estimation import EstimatedState
from ipcontrol.models import features as FEAT
from ipcontrol.models.features import FeatureMap, builtin_features, pose_features
from ipcontrol.models.features import consecutive_index as _consecutive
from ipcontrol.policies.base_pose.inflation import board_tilt_basis
from ipcontrol.policies.rhc import NodeModel, RecedingHorizonController, RHCOptions
from ipcontrol.policies.rhc import controller as CTL
from ipcontrol.policies.rhc.controller import RHCSolution
from ipcontrol.systems.base import SystemState
from ipcontrol.world import World


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


# ---------------------------------------------------------------------- the reference feature code
class _OldContext:
    """``FeatureContext`` as it was: kinematics computed per context, ``com`` a new
    view on each access, the four prop values in one call."""

    def __init__(self, world: World, data: mujoco.MjData, velocities: bool = True) -> None:
        self.world, self.model, self.data = world, world.model, data
        self._ids = FEAT.body_ids(world)
        self._pelvis = self._ids[0]
        self._prop: tuple[float, float, float, float] | None = None
        mujoco.mj_kinematics(world.model, data)
        mujoco.mj_comPos(world.model, data)
        if velocities:
            mujoco.mj_comVel(world.model, data)
            mujoco.mj_subtreeVel(world.model, data)

    def body(self, name: str) -> int:
        return self.world.body_id(name)

    @property
    def com(self) -> np.ndarray:
        return np.asarray(self.data.subtree_com[self._pelvis])

    @property
    def com_vel(self) -> np.ndarray:
        return np.asarray(self.data.subtree_linvel[self._pelvis])

    def prop(self) -> tuple[float, float, float, float]:
        if self._prop is None:
            self._prop = _old_prop_values(self.world, self.data, self._ids)
        return self._prop


def _old_prop_values(world: World, data: mujoco.MjData, ids: tuple[int, int, int]) -> tuple[float, ...]:
    if not world.has_board:
        return 0.0, 0.0, 0.0, 0.0
    _, board, roller = ids
    bmat = data.xmat[board]
    angle = float(np.arctan2(-bmat[6], bmat[0]))
    vel = np.empty(6)
    mujoco.mj_objectVelocity(world.model, data, mujoco.mjtObj.mjOBJ_BODY, board, vel, 0)
    rate = float(vel[1])
    if not world.has_roller:
        return angle, rate, 0.0, 0.0
    roller_x = float(data.xpos[roller, 0])
    mujoco.mj_objectVelocity(world.model, data, mujoco.mjtObj.mjOBJ_BODY, roller, vel, 0)
    return angle, rate, roller_x, float(vel[3])


_OLD_PROP_FEATURES: dict[str, Callable[[Any], float]] = {
    "roller.x": lambda c: c.prop()[2],
    "roller.x_rate": lambda c: c.prop()[3],
    "com_rel_roller.x": lambda c: float(c.com[0]) - c.prop()[2],
    "com_rel_roller.x_rate": lambda c: float(c.com_vel[0]) - c.prop()[3],
    "board.angle": lambda c: c.prop()[0],
    "board.angle_rate": lambda c: c.prop()[1],
}
"""The reference closures of the features that now read ``board()``/``roller()``; the
others (CoM, joints, torso, pendulum) are unchanged and run on the old context."""


def _old_pose_features(world: World, q_ref: np.ndarray) -> dict[str, Callable[[Any], float]]:
    u = np.asarray(board_tilt_basis(world), dtype=float)[world.actuated_dofs, 0]
    w = u / float(u @ u)
    qa = np.asarray(world.actuated_qpos)
    va = np.asarray(world.actuated_dofs)
    q0 = np.asarray(q_ref, dtype=float)[qa]
    return {
        "pose.board_tilt": lambda ctx: float(w @ (ctx.data.qpos[qa] - q0)),
        "pose.board_tilt_rate": lambda ctx: float(w @ ctx.data.qvel[va]),
    }


def _old_evaluate(world: World, fmap: FeatureMap, q_ref: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """The reference ``fmap(state)``: a new context on new data, then each feature."""
    table = {**_OLD_PROP_FEATURES, **(_old_pose_features(world, q_ref) if world.has_roller else {})}
    data = mujoco.MjData(world.model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    ctx = _OldContext(world, data)
    aux = mujoco.MjData(world.model)
    out = np.empty(len(fmap.features))
    for i, f in enumerate(fmap.features):
        if f.name in table:
            out[i] = table[f.name](ctx)
        elif f.fn is not None:
            out[i] = f.fn(ctx)  # type: ignore[arg-type]
        else:
            assert f.rate_of is not None
            vals = []
            for sign in (1.0, -1.0):
                aux.qpos[:] = qpos
                mujoco.mj_integratePos(world.model, aux.qpos, qvel, sign * fmap._h)
                vals.append(f.rate_of(_OldContext(world, aux, velocities=False)))  # type: ignore[arg-type]
            out[i] = float((vals[0] - vals[1]) / (2 * fmap._h))
    return out


def _states(world: World, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joint and prop states along a swaying motion (each differs from the last)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = world.stance_qpos()
        q[world.actuated_qpos] += 0.03 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.2 * rng.standard_normal(world.nu)
        if world.has_board:
            t = 0.01 * k
            world.set_prop_coordinates(
                q, v, 0.02 * math.sin(20 * t), 0.05 + 0.01 * k, 0.01 * math.cos(30 * t), -0.1 + 0.02 * k
            )
        out.append((q, v))
    return out


CASES = [("bongo", "ideal"), ("bongo", "contact"), ("seesaw", "ideal"), ("stand", "ideal")]


@pytest.mark.parametrize(("task", "plant"), CASES)
def test_feature_map_equals_the_reference_evaluation(task: str, plant: str) -> None:
    """Every built-in feature (with the pose features on the bongo-board), on a sequence
    of states through one map: the shared-kinematics context and the own-data context,
    each renewed per state, give the reference values bit for bit (stale prop values of
    the previous state would differ)."""
    world = World.load(task, plant)
    q_ref = world.stance_qpos()
    feats = list(builtin_features(world).values())
    if world.has_roller:
        feats += pose_features(world, board_tilt_basis(world), q_ref)
    fmap = FeatureMap(world, feats)
    kin = StateKinematics(world)
    prev = None
    for q, v in _states(world, 6, seed=len(task) + len(plant)):
        ref = _old_evaluate(world, fmap, q_ref, q, v)
        state = EstimatedState(0.0, q, v, None, kinematics=kin.compute(q, v))
        shared = fmap.at(state)
        assert fmap._shared is not None and fmap._shared.data is kin.data
        own = fmap(SystemState(q, v))
        assert _bits(shared) == _bits(ref), [n for n, a, b in zip(fmap.names, shared, ref, strict=True) if a != b]
        assert _bits(own) == _bits(ref)
        if prev is not None and world.has_roller:
            assert shared[fmap.names.index("roller.x_rate")] != prev[fmap.names.index("roller.x_rate")]
        prev = shared


@pytest.mark.parametrize(("task", "plant"), CASES)
def test_split_prop_values_equal_the_reference_prop(task: str, plant: str) -> None:
    world = World.load(task, plant)
    data = world.new_data()
    ctx = FEAT.FeatureContext(world, data, computed=True)
    for q, v in _states(world, 4, seed=5):
        data.qpos[:], data.qvel[:] = q, v
        ctx.renew()
        other = mujoco.MjData(world.model)
        other.qpos[:], other.qvel[:] = q, v
        old = _OldContext(world, other)
        assert ctx.prop() == old.prop() == (*ctx.board(), *ctx.roller())
        assert ctx.com is ctx.com and _bits(ctx.com) == _bits(old.com)
        assert _bits(ctx.com_vel) == _bits(old.com_vel)
        assert np.shares_memory(ctx.qpos, data.qpos) and np.shares_memory(ctx.qvel, data.qvel)


def test_a_user_feature_on_the_persistent_context() -> None:
    """A user feature reads the context like any other; the map's contexts follow
    every new state."""
    world = World.load("bongo", "ideal")
    shin = world.body_id("left_shank")
    knee = FEAT.Feature.position("knee_height", lambda c: float(c.data.xpos[c.body("left_shank")][2]))
    fmap = FeatureMap(world, [*knee, builtin_features(world)["roller.x"]])
    for q, v in _states(world, 3, seed=9):
        data = mujoco.MjData(world.model)
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(world.model, data)
        got = fmap(SystemState(q, v))
        assert got[0] == float(data.xpos[shin][2])
        assert _bits(got) == _bits(_old_evaluate(world, fmap, world.stance_qpos(), q, v))


def test_consecutive_index_is_a_slice_with_the_same_values() -> None:
    q = np.random.default_rng(0).standard_normal(50)
    for index in (np.arange(7, 41), np.array([3]), np.array([4, 5, 7]), np.array([9, 8]), np.zeros(0, dtype=int)):
        sel = _consecutive(index)
        consecutive = index.size > 0 and bool(np.all(np.diff(index) == 1))
        assert isinstance(sel, slice) == consecutive
        assert _bits(q[sel]) == _bits(q[index])


def test_pose_features_equal_the_fancy_index_form() -> None:
    world = World.load("bongo", "ideal")
    q_ref = world.stance_qpos() + 0.01
    pos, rate = pose_features(world, board_tilt_basis(world), q_ref)
    old = _old_pose_features(world, q_ref)
    data = world.new_data()
    ctx = FEAT.FeatureContext(world, data, computed=True)
    for q, v in _states(world, 20, seed=2):
        data.qpos[:], data.qvel[:] = q, v
        assert pos.fn is not None and rate.fn is not None
        assert _bits(pos.fn(ctx)) == _bits(old["pose.board_tilt"](ctx))
        assert _bits(rate.fn(ctx)) == _bits(old["pose.board_tilt_rate"](ctx))


def test_vector_dot_equals_matmul() -> None:
    """``ndarray.dot`` and ``@`` of two vectors: the same BLAS call, the same bits."""
    rng = np.random.default_rng(4)
    for n in (1, 5, 16, 34, 35, 100):
        for _ in range(200):
            a, b = rng.standard_normal(n) * 1e3, rng.standard_normal(n + 3)[3:]
            assert _bits(a.dot(b)) == _bits(a @ b)


# ---------------------------------------------------------------------- the RHC prologue
class _OldPrologue(RecedingHorizonController):
    """``solve`` with its reference argument checks and bookkeeping (copied)."""

    def solve(
        self, x: np.ndarray, elapsed: float | None = None, action_offset: np.ndarray | None = None
    ) -> RHCSolution:
        import time

        t0 = time.perf_counter()
        self._pending_plan = (self._U, self._has_plan, elapsed)
        self._pending_shift_value = None
        self._pending_uprev = self._u_applied.copy()
        x0 = np.asarray(x, dtype=float).reshape(-1)
        if x0.shape != (self.n,) or not np.isfinite(x0).all():
            return self._held(x0, "solver_failed_held", f"bad state {x!r} (need {self.n} finite entries)", t0, 0)
        off = np.zeros(self.m) if action_offset is None else np.asarray(action_offset, dtype=float).reshape(-1)
        if off.shape != (self.m,) or not np.isfinite(off).all():
            return self._held(x0, "solver_failed_held", f"bad action_offset {action_offset!r} (need {self.m})", t0, 0)
        if self._qp is None and np.any(off != 0):
            return self._held(x0, "solver_failed_held", "action_offset needs a fixed (linear) model", t0, 0)
        self._offset = off
        try:
            if self._qp is not None:
                return self._solve_fixed(x0, elapsed, t0)
            return self._solve_sqp(x0, t0)
        except Exception as exc:
            return self._held(x0, "solver_failed_held", f"{type(exc).__name__}: {exc}", t0, 0)


def _model(n: int, seed: int) -> NodeModel:
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    x_ref = 0.1 * rng.standard_normal(n)
    return NodeModel(A, rng.standard_normal((n, 1)), x_ref, x_ref + 0.01 * rng.standard_normal(n))


def _inputs(model: NodeModel, k: int, rng: np.random.Generator) -> tuple[Any, Any]:
    """A state and an offset, every few calls a bad or unusual one."""
    x: Any = model.x_ref + 0.2 * rng.standard_normal(model.n)
    off: Any = np.array([0.01 * math.cos(k)])
    kind = k % 9
    if kind == 1:
        x[2] = np.nan
    elif kind == 2:
        x = list(x)  # a sequence, converted
    elif kind == 3:
        x = x[:-1]  # the wrong length
    elif kind == 4:
        off = None
    elif kind == 5:
        off = np.array([np.inf])
    elif kind == 6:
        x = x.reshape(1, -1)  # 2-D, flattened
    elif kind == 7:
        off = [0.02]
    elif kind == 8:
        x = x.astype(np.float32)
    return x, off


@pytest.mark.parametrize("numba", [True, False])
def test_solve_prologue_equals_the_reference_checks(numba: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same plans, statuses and messages over a sequence with bad states and
    offsets (held) between good ones; ``numba=False``: the NumPy finiteness check."""
    if not numba:
        monkeypatch.setattr(_compiled, "all_finite", _compiled._all_finite_numpy)
    model = _model(6, seed=3)
    opts = RHCOptions(horizon=12, state_weight=(1.0, 2.0, 3.0, 1.0, 0.5, 0.2), action_weight=5.0, action_bound=0.1)
    new, old = RecedingHorizonController(model, opts), _OldPrologue(model, opts)
    rng = np.random.default_rng(1)
    held = 0
    for k in range(90):
        x, off = _inputs(model, k, rng)
        a, b = new.solve(x, elapsed=0.001, action_offset=off), old.solve(x, elapsed=0.001, action_offset=off)
        assert (a.status, a.message, a.iterations) == (b.status, b.message, b.iterations), k
        assert _bits(a.cost) == _bits(b.cost), k
        for name in ("u0", "U", "X"):
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), (k, name)
        held += a.held
    assert 0 < held < 90


def test_all_finite_equals_isfinite() -> None:
    rng = np.random.default_rng(0)
    kernels = [_compiled.all_finite, _compiled._all_finite_numpy]
    for n in (0, 1, 6, 13):
        for bad in (None, np.nan, np.inf, -np.inf):
            for pos in range(max(n, 1)):
                x = rng.standard_normal(n)
                if bad is not None and n:
                    x[pos] = bad
                for fn in kernels:
                    assert fn(x) == bool(np.isfinite(x).all()), (n, bad, pos, fn)


def test_as_vector_is_asarray_reshape() -> None:
    a = np.arange(4.0)
    assert CTL._as_vector(a) is a
    for x in ([1, 2, 3], a.reshape(2, 2), a.astype(np.float32), np.float64(2.0), a[::2], (0.5,)):
        got, ref = CTL._as_vector(x), np.asarray(x, dtype=float).reshape(-1)
        assert got.dtype == ref.dtype and got.shape == ref.shape and _bits(got) == _bits(ref)


def test_fast_solution_constructor_equals_the_dataclass() -> None:
    args: tuple[Any, ...] = (np.zeros(1), np.ones((3, 1)), np.ones((4, 2)), "optimal", 1, 12.5, 0.25)
    for extra in ((), ("held because",)):
        fast, slow = RHCSolution._new(*args, *extra), RHCSolution(*args, *extra)
        assert type(fast) is RHCSolution
        assert vars(fast).keys() == vars(slow).keys()
        for f in dataclasses.fields(RHCSolution):
            assert getattr(fast, f.name) is getattr(slow, f.name)
        assert repr(fast) == repr(slow) and fast.held == slow.held
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.status = "x"  # type: ignore[misc]


@pytest.mark.skipif(_compiled._numba is None, reason="numba not installed")
def test_the_compiled_finiteness_check_is_the_kernel() -> None:
    assert _compiled.all_finite is not _compiled._all_finite_numpy
