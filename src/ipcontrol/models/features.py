"""Features R(x): named scalar functions of the full state (thesis §3.6.1, Table 3.1).

A :class:`Feature` reads a :class:`FeatureContext` -- one MjData with kinematics,
centre of mass and body velocities computed at the state -- and returns a number.
Built-ins (:func:`builtin_features`):

- ``com.x``, ``com.y``, ``com.z``: the humanoid's centre of mass (world frame: x
  lateral, y forward, z up) [m]; ``com.x_rate`` ... its velocity [m/s];
- ``roller.x``, ``roller.x_rate``: the roller's lateral position [m] and velocity;
- ``board.angle``, ``board.angle_rate``: the plank's tilt about world y [rad, rad/s];
- ``com_rel_roller.x``, ``com_rel_roller.x_rate``: lateral CoM relative to the roller;
- ``torso.inclination``: lateral lean of the torso's z axis from vertical [rad];
- ``pendulum.angle``: lean of the line from the plank's centre to the CoM [rad];
- ``joint.<name>``, ``joint.<name>_rate``: any actuated joint angle [rad] and rate.

Feature sets name tuples of features and are declared with their task
(:func:`register_feature_set`): ``lateral_com`` and ``com`` on every world, the
bongo-board's ``fixed_body``, ``free_body`` and ``two_link`` (thesis Table 3.1) on
``bongo`` only; :func:`feature_sets` lists those valid on a world.  The pose of a
base policy along its action axes is a generic feature too (:func:`pose_features`).

Every position feature has a ``_rate``; where no closed form is given the rate is the
exact directional derivative ``d/dh R(q ⊕ h v)`` by a centred difference.  Add your
own with :meth:`Feature.position` (its rate comes with it)::

    knee = Feature.position("left_knee_height", lambda ctx: float(ctx.data.xpos[ctx.body("left_shin")][2]))
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from ipcontrol import _compiled
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.systems.base import FloatArray, SystemState
from ipcontrol.systems.fingerprint import combine
from ipcontrol.world.world import World
from ipcontrol.world.worlds import TASKS


class FeatureContext:
    """Kinematics of one state for feature functions (computed once per state).

    Args:
        world: the model the state belongs to.
        data: an ``MjData`` at the state (``qpos``, ``qvel`` set).
        velocities: also compute body velocities (``mj_comVel``, ``mj_subtreeVel``).
        computed: the kinematics (and, with ``velocities``, the velocities) are already
            on ``data`` -- e.g. the tick's shared
            :class:`~ipcontrol.estimation.kinematics.StateKinematics` -- and are only read.
        ids: :func:`body_ids` of ``world`` (looked up when omitted).

    Attributes:
        world, model, data: the model and its data at the state.
        qpos, qvel: ``data.qpos``, ``data.qvel`` (views, looked up once).
    """

    def __init__(
        self,
        world: World,
        data: mujoco.MjData,
        velocities: bool = True,
        computed: bool = False,
        ids: tuple[int, int, int] | None = None,
    ) -> None:
        self.world = world
        self.model = world.model
        self.data = data
        self._ids = body_ids(world) if ids is None else ids
        self._pelvis = self._ids[0]
        # views into ``data`` (MjData's arrays are its memory: they follow every new state)
        self.qpos, self.qvel = data.qpos, data.qvel
        self._com = data.subtree_com[self._pelvis]
        self._com_vel = data.subtree_linvel[self._pelvis]
        self._roller_pos = data.xpos[self._ids[2]] if world.has_roller else None
        self._vel = np.empty(6)
        self._board: tuple[float, float] | None = None
        self._roller: tuple[float, float] | None = None
        if not computed:
            self._compute(velocities)

    def renew(self, velocities: bool = True, computed: bool = False) -> None:
        """Make the context describe the state now on ``data`` (its ``qpos``, ``qvel``):
        forget the values of the previous state (:meth:`prop`) and, unless ``computed``,
        compute the kinematics as the constructor does.  The same context as a new
        ``FeatureContext(world, data, velocities, computed)`` without building one (a
        :class:`FeatureMap` keeps one per MjData it reads)."""
        self._board = self._roller = None
        if not computed:
            self._compute(velocities)

    def _compute(self, velocities: bool) -> None:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        if velocities:
            mujoco.mj_comVel(m, d)
            mujoco.mj_subtreeVel(m, d)

    def body(self, name: str) -> int:
        """A body id by name or alias."""
        return self.world.body_id(name)

    @property
    def com(self) -> FloatArray:
        """Humanoid centre of mass [m] (a view into ``data``)."""
        return self._com

    @property
    def com_vel(self) -> FloatArray:
        """Its velocity [m/s] (a view into ``data``)."""
        return self._com_vel

    def prop(self) -> tuple[float, float, float, float]:
        """(board angle, board rate, roller x, roller x rate), evaluated once per context.

        The same numbers as :meth:`World.prop_state <ipcontrol.world.World.prop_state>`
        (the same expressions; ``tests/test_features_shared.py`` checks them bit for bit),
        without its geometry checks (lowest plank corner, roller position on the plank)."""
        return (*self.board(), *self.roller())

    def board(self) -> tuple[float, float]:
        """(board angle, board rate): :meth:`prop`'s first two values (evaluated once per
        context; zeros without a board)."""
        if self._board is None:
            self._board = _board_values(self.world, self.data, self._ids[1], self._vel)
        return self._board

    def roller(self) -> tuple[float, float]:
        """(roller x, roller x rate): :meth:`prop`'s last two values (evaluated once per
        context, without the board's; zeros without a board or a roller)."""
        if self._roller is None:
            self._roller = _roller_values(self.world, self.data, self._ids[2], self._roller_pos, self._vel)
        return self._roller


def body_ids(world: World) -> tuple[int, int, int]:
    """(pelvis, board, roller) body ids of ``world`` (-1 where absent): what a
    :class:`FeatureContext` reads; pass them in to save the lookups per state."""
    m = world.model
    return (
        int(world.root_body),
        int(m.body("board").id) if world.has_board else -1,
        int(m.body("roller").id) if world.has_roller else -1,
    )


def _board_values(world: World, data: mujoco.MjData, board: int, vel: FloatArray) -> tuple[float, float]:
    """(board angle, board rate); ``vel``: a (6,) scratch buffer."""
    if not world.has_board:
        return 0.0, 0.0
    bmat = data.xmat[board]  # row-major 3 x 3: [6] = R[2, 0], [0] = R[0, 0]
    angle = float(np.arctan2(-bmat[6], bmat[0]))
    mujoco.mj_objectVelocity(world.model, data, _OBJ_BODY, board, vel, 0)
    return angle, float(vel[1])


def _roller_values(
    world: World, data: mujoco.MjData, roller: int, pos: FloatArray | None, vel: FloatArray
) -> tuple[float, float]:
    """(roller x, roller x rate); ``pos``: ``data.xpos[roller]``, ``vel``: a (6,) scratch buffer."""
    if pos is None or not world.has_board:
        return 0.0, 0.0
    roller_x = float(pos[0])
    mujoco.mj_objectVelocity(world.model, data, _OBJ_BODY, roller, vel, 0)
    return roller_x, float(vel[3])


_OBJ_BODY = mujoco.mjtObj.mjOBJ_BODY


FeatureFunction = Callable[[FeatureContext], float]


@dataclass(frozen=True)
class Feature:
    """A named scalar function of the full state.

    Attributes:
        name: unique name (used in model outputs and on the command line).
        fn: ``fn(ctx) -> float``; None for a rate computed from ``rate_of``.
        unit: unit of the value.
        description: one line.
        rate_of: for a rate feature without a closed form: the position function
            whose directional derivative along the velocity it is.
    """

    name: str
    fn: FeatureFunction | None
    unit: str = ""
    description: str = ""
    rate_of: FeatureFunction | None = field(default=None, repr=False)

    @property
    def is_rate(self) -> bool:
        return self.name.endswith("_rate")

    @staticmethod
    def position(
        name: str, fn: FeatureFunction, unit: str = "", description: str = "", rate: FeatureFunction | None = None
    ) -> tuple[Feature, Feature]:
        """A position feature and its rate (closed form ``rate`` or a directional derivative)."""
        pos = Feature(name, fn, unit, description)
        r_unit = f"{unit}/s" if unit else "1/s"
        r = Feature(f"{name}_rate", rate, r_unit, f"rate of {name}", rate_of=None if rate else fn)
        return pos, r

    def digest(self) -> str:
        """Hash of the feature's name and code (so an edited feature invalidates caches)."""
        parts: list[str | bytes] = [self.name, self.unit]
        for f in (self.fn, self.rate_of):
            code = getattr(f, "__code__", None)
            if code is not None:
                parts += [code.co_code, repr(code.co_consts)]
        return combine(*parts)


def _torso_inclination(ctx: FeatureContext) -> float:
    R = ctx.data.xmat[ctx.body("torso")].reshape(3, 3)
    return float(np.arctan2(R[0, 2], R[2, 2]))


def _pendulum_angle(ctx: FeatureContext) -> float:
    b = ctx.data.xpos[ctx.body("board")] if ctx.world.has_board else np.zeros(3)
    c = ctx.com
    return float(np.arctan2(c[0] - b[0], c[2] - b[2]))


def _com_component(k: int) -> FeatureFunction:
    return lambda c: float(c.com[k])


def _com_vel_component(k: int) -> FeatureFunction:
    return lambda c: float(c.com_vel[k])


def _qpos_entry(adr: int) -> FeatureFunction:
    return lambda c: float(c.data.qpos[adr])


def _qvel_entry(adr: int) -> FeatureFunction:
    return lambda c: float(c.data.qvel[adr])


def builtin_features(world: World) -> dict[str, Feature]:
    """The built-in features available in ``world`` (props only where they exist)."""
    out: list[Feature] = []
    for k, axis in enumerate("xyz"):
        out += Feature.position(
            f"com.{axis}",
            _com_component(k),
            "m",
            f"humanoid centre of mass, world {axis}",
            rate=_com_vel_component(k),
        )
    if world.has_roller:
        out += Feature.position(
            "roller.x", lambda c: c.roller()[0], "m", "roller axis, lateral", rate=lambda c: c.roller()[1]
        )
        out += Feature.position(
            "com_rel_roller.x",
            lambda c: float(c.com[0]) - c.roller()[0],
            "m",
            "lateral CoM relative to the roller",
            rate=lambda c: float(c.com_vel[0]) - c.roller()[1],
        )
    if world.has_board:
        out += Feature.position(
            "board.angle", lambda c: c.board()[0], "rad", "plank tilt about world y", rate=lambda c: c.board()[1]
        )
        out += Feature.position("pendulum.angle", _pendulum_angle, "rad", "lean of plank-centre→CoM from vertical")
    out += Feature.position("torso.inclination", _torso_inclination, "rad", "lateral lean of the torso")
    m = world.model
    for name in world.actuated_joints:
        qa, da = int(m.jnt_qposadr[m.joint(name).id]), int(m.jnt_dofadr[m.joint(name).id])
        out += Feature.position(
            f"joint.{name}",
            _qpos_entry(qa),
            "rad",
            f"joint angle {name}",
            rate=_qvel_entry(da),
        )
    return {f.name: f for f in out}


@dataclass(frozen=True)
class FeatureSet:
    """A named tuple of feature names, declared with the task it belongs to.

    Attributes:
        name: the set's name (what :func:`resolve_features` and a
            :class:`~ipcontrol.cascade.ModelSpec` accept in place of its features).
        features: the built-in feature names, in state order.
        task: the task whose worlds the set is valid on; None: every world that has
            all of its features.
        description: one line.
    """

    name: str
    features: tuple[str, ...]
    task: str | None = None
    description: str = ""

    def valid_on(self, world: World, table: dict[str, Feature] | None = None) -> bool:
        """Whether the set is valid on ``world``: its task (if any) and all its features."""
        if self.task is not None and world.task != self.task:
            return False
        names = builtin_features(world) if table is None else table
        return all(n in names for n in self.features)


_SETS: dict[str, FeatureSet] = {}

FEATURE_SETS: dict[str, tuple[str, ...]] = {}
"""Every declared set's features by name (all tasks; read only): :func:`feature_sets`
gives those valid on one world."""


def register_feature_set(
    name: str, features: Sequence[str], *, task: str | None = None, description: str = ""
) -> FeatureSet:
    """Declare a feature set for the task ``task`` (None: every world with its
    features); declaring it again identically is a no-op.

    Raises:
        InvalidValue: an empty or dotted name (dots are for feature names), no
            features, a feature given twice, or a name taken by a different set.
        InvalidChoice: an unknown task.
    """
    if not isinstance(name, str) or not name or "." in name:
        raise InvalidValue(f"a feature-set name must be a non-empty name without dots, got {name!r}")
    feats = tuple(str(f) for f in features)
    if not feats:
        raise InvalidValue(f"feature set {name!r} needs at least one feature")
    dup = sorted({f for f in feats if feats.count(f) > 1})
    if dup:
        raise InvalidValue(f"feature set {name!r} names feature(s) twice: {', '.join(dup)}")
    if task is not None and task not in TASKS:
        raise InvalidChoice("task of a feature set", task, TASKS)
    new = FeatureSet(name, feats, task, description)
    old = _SETS.get(name)
    if old is not None and (old.features, old.task) != (new.features, new.task):
        raise InvalidValue(
            f"feature set {name!r} is already declared ({', '.join(old.features)}; task {old.task}); choose another name"
        )
    if old is None:
        _SETS[name] = new
        FEATURE_SETS[name] = feats
    return _SETS[name]


def feature_sets(world: World) -> dict[str, tuple[str, ...]]:
    """The feature sets valid on ``world`` (name → features), in declaration order."""
    table = builtin_features(world)
    return {n: s.features for n, s in _SETS.items() if s.valid_on(world, table)}


def feature_set(name: str) -> FeatureSet:
    """The declaration of a feature set.

    Raises:
        InvalidChoice: no set has this name (the message lists them all).
    """
    if name not in _SETS:
        raise InvalidChoice("feature set", name, tuple(_SETS))
    return _SETS[name]


# the bongo-board's reduced models of thesis Table 3.1 (Fig. 3.4), on the same full model
register_feature_set(
    "fixed_body",
    ("roller.x", "com_rel_roller.x", "roller.x_rate", "com_rel_roller.x_rate"),
    task="bongo",
    description="thesis Table 3.1, fixed body: roller and CoM relative to the roller",
)
register_feature_set(
    "free_body",
    (
        "roller.x",
        "board.angle",
        "com.x",
        "torso.inclination",
        "roller.x_rate",
        "board.angle_rate",
        "com.x_rate",
        "torso.inclination_rate",
    ),
    task="bongo",
    description="thesis Table 3.1, free body: roller, board angle, CoM and torso inclination",
)
register_feature_set(
    "two_link",
    (
        "roller.x",
        "board.angle",
        "pendulum.angle",
        "roller.x_rate",
        "board.angle_rate",
        "pendulum.angle_rate",
    ),
    task="bongo",
    description="thesis Table 3.1, 2-link pendulum: roller, board angle, plank-centre-to-CoM angle",
)
# generic sets: every world
register_feature_set("lateral_com", ("com.x", "com.x_rate"), description="the humanoid's lateral CoM and its rate")
register_feature_set(
    "com",
    ("com.x", "com.y", "com.x_rate", "com.y_rate"),
    description="the humanoid's horizontal CoM (lateral, forward) and its rates",
)


def feature_choices(world: World) -> tuple[str, ...]:
    """Names accepted by :func:`resolve_features` on ``world`` (the sets valid on it,
    then non-joint features, then joints)."""
    names = [n for n in builtin_features(world) if not n.startswith("joint.")]
    return (*feature_sets(world), *names, "joint.<actuated joint>", "joint.<actuated joint>_rate")


def split_names(text: str, what: str) -> list[str]:
    """The names of a comma-separated list (``"roller.x, roller.x_rate"``).

    Raises:
        InvalidValue: the list is empty or has an empty entry (``"a,,b"``).
    """
    names = [t.strip() for t in text.split(",")]
    if not any(names):
        raise InvalidValue(f"no {what} given (an empty list {text!r}); name at least one")
    for i, name in enumerate(names, 1):
        if not name:
            raise InvalidValue(f"{what} {i} of {text!r} is empty (two commas, or a comma at an end)")
    return names


def resolve_features(world: World, spec: str | Iterable[str | Feature]) -> tuple[Feature, ...]:
    """Features from names, feature-set names (:func:`feature_sets` of ``world``) or
    Feature objects; a string is a comma-separated list of names
    (:func:`split_names`).

    Raises:
        InvalidChoice: an unknown name, or a set not valid on ``world`` (the message
            lists the valid ones; for a set declared for another task it says so).
        InvalidValue: no features, or a name given twice.
    """
    table = builtin_features(world)
    out: list[Feature] = []
    for item in split_names(spec, "feature") if isinstance(spec, str) else spec:
        if isinstance(item, Feature):
            out.append(item)
        elif item in _SETS and _SETS[item].valid_on(world, table):
            out += [table[n] for n in _SETS[item].features]
        elif item in table:
            out.append(table[item])
        elif item in _SETS:
            fs = _SETS[item]
            where = f"the {fs.task} task's" if fs.task is not None and fs.task != world.task else "a"
            raise InvalidChoice(
                f"feature (task {world.task}; {item!r} is {where} feature set, not valid here)",
                item,
                feature_choices(world),
            )
        else:
            raise InvalidChoice(f"feature (task {world.task})", item, feature_choices(world))
    if not out:
        raise InvalidValue("at least one feature is needed")
    names = [f.name for f in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InvalidValue(f"feature(s) given twice: {', '.join(dup)}")
    return tuple(out)


class FeatureMap:
    """R(x): evaluates a tuple of features on system states (its own MjData).

    Args:
        world: the model the states belong to.
        features: the features, in output order.
        rate_step: step h of the directional derivative for rates without closed form.

    ``fmap(state)`` computes the kinematics of ``state`` on the map's own data;
    :meth:`at` reads them from the tick's shared
    :class:`~ipcontrol.estimation.kinematics.StateKinematics` when the state carries
    fresh ones (the same numbers, bit for bit), and :meth:`evaluate` reads any
    context whose kinematics are already computed.
    """

    def __init__(self, world: World, features: Sequence[Feature], rate_step: float = 1e-6) -> None:
        self.world = world
        self.features = tuple(features)
        self.names = tuple(f.name for f in self.features)
        self._calls = tuple((f.fn, f.rate_of) for f in self.features)
        self._data = mujoco.MjData(world.model)
        self._aux = mujoco.MjData(world.model)
        self._h = float(rate_step)
        self._ids = body_ids(world)
        # one context per MjData read, renewed for each state (FeatureContext.renew)
        self._own = FeatureContext(world, self._data, computed=True, ids=self._ids)
        self._aux_ctx = FeatureContext(world, self._aux, computed=True, ids=self._ids)
        self._shared: FeatureContext | None = None

    def __len__(self) -> int:
        return len(self.features)

    def digest(self) -> str:
        return combine("features", *(f.digest() for f in self.features))

    def __call__(self, state: SystemState) -> FloatArray:
        return self._evaluate_own(state.qpos, state.qvel)

    def at(self, state: _HasState) -> FloatArray:
        """R at ``state`` (anything with ``qpos`` and ``qvel``, e.g. an
        :class:`~ipcontrol.estimation.kinematic.EstimatedState`).

        Reads ``state.kinematics`` (the tick's shared kinematics) when it holds
        exactly this state of this map's model; otherwise computes them like
        ``fmap(state)``."""
        kin = getattr(state, "kinematics", None)
        if kin is not None and kin.matches(self.world.model, state.qpos, state.qvel):
            ctx = self._shared
            if ctx is None or ctx.data is not kin.data:
                ctx = self._shared = FeatureContext(self.world, kin.data, computed=True, ids=self._ids)
            else:
                ctx.renew(computed=True)
            return self.evaluate(ctx, state.qpos, state.qvel)
        return self._evaluate_own(state.qpos, state.qvel)

    def _evaluate_own(self, qpos: FloatArray, qvel: FloatArray) -> FloatArray:
        """R with the kinematics of ``(qpos, qvel)`` computed on the map's own data."""
        d = self._data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        self._own.renew()
        return self.evaluate(self._own, qpos, qvel)

    def evaluate(self, ctx: FeatureContext, qpos: FloatArray, qvel: FloatArray) -> FloatArray:
        """R from a context whose kinematics (and velocities) are computed at
        ``(qpos, qvel)`` -- the state is needed again only by rates without a closed
        form (directional derivatives on the map's second MjData).

        Raises:
            InvalidValue: a feature is not finite at the state (the message names it).
        """
        out = np.empty(len(self._calls))
        for i, (fn, rate_of) in enumerate(self._calls):
            if fn is not None:
                out[i] = fn(ctx)
            elif rate_of is not None:
                out[i] = self._directional(rate_of, qpos, qvel)
            else:  # pragma: no cover - constructor contract
                raise InvalidValue(f"feature {self.names[i]!r} has neither a function nor a position function")
        if not _compiled.all_finite(out):
            bad = [n for n, v in zip(self.names, out, strict=True) if not np.isfinite(v)]
            raise InvalidValue(f"feature(s) {', '.join(bad)} are not finite at this state")
        return out

    def _directional(self, fn: FeatureFunction, qpos: FloatArray, qvel: FloatArray) -> float:
        m, a, h, ctx = self.world.model, self._aux, self._h, self._aux_ctx
        vals = []
        for sign in (1.0, -1.0):
            a.qpos[:] = qpos
            mujoco.mj_integratePos(m, a.qpos, qvel, sign * h)
            ctx.renew(velocities=False)
            vals.append(fn(ctx))
        return float((vals[0] - vals[1]) / (2 * h))


class _HasState(Protocol):
    qpos: FloatArray
    qvel: FloatArray


def pose_features(
    world: World, basis: np.ndarray, q_ref: np.ndarray, column: int = 0, name: str = "board_tilt"
) -> tuple[Feature, Feature]:
    """The body's pose along the base policy's action axis ``column`` (named ``name``)
    and its rate (``pose.<name>``, ``pose.<name>_rate``; default: the first axis,
    ``pose.board_tilt``).

    ``pose.board_tilt = Uⱼᵀ(q_j − q_ref,j)/|Uⱼ|²`` (the base policy's
    ``pose_displacement``: where the body *is* along the command axis, in command
    units) and its rate ``Uⱼᵀ q̇_j/|Uⱼ|²``.  Added to the fixed-body features, they give
    the task model the state of the base policy's pose response: a command changes
    the pose over ≈ 0.5 s, longer than one 0.2 s node, and a model without that state
    predicts the second and later nodes of a held command 40-60 % short (measured).

    The joints are read through a slice where their addresses are consecutive (a view:
    the same values as the index array's copy) and the products are ``ndarray.dot``
    (the BLAS dot that ``@`` calls for two vectors, with less dispatch): the numbers of
    ``w @ (q[qa] − q0)``, ``w @ q̇[va]`` bit for bit."""
    u = np.asarray(basis, dtype=float)[world.actuated_dofs, column]
    w = u / float(u @ u)
    qa = consecutive_index(np.asarray(world.actuated_qpos))
    va = consecutive_index(np.asarray(world.actuated_dofs))
    q0 = np.asarray(q_ref, dtype=float)[qa]

    def pos(ctx: FeatureContext) -> float:
        return float(w.dot(ctx.qpos[qa] - q0))

    def rate(ctx: FeatureContext) -> float:
        return float(w.dot(ctx.qvel[va]))

    return Feature.position(f"pose.{name}", pos, "cmd", f"body pose along the {name} command axis", rate)


def consecutive_index(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when its entries are consecutive (indexing with it then gives
    a view with the same values), else ``index`` itself."""
    if index.ndim == 1 and index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index
