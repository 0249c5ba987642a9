"""The thesis's bongo-board controller (§4.6, §6.2.1): controller ``rhc``.

A three-level :class:`~ipcontrol.cascade.Cascade` (the thesis's two levels with
``damper.gain=0``):

- level 0, the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePosePolicy`)
  with the ``board_tilt`` action basis, about a reference pose that puts the CoM over
  the roller (:func:`~ipcontrol.tasks.bongo.reference.balanced_reference`);
- level 1 (default; not in the thesis), the roller-rate damper
  (:class:`~ipcontrol.policies.damping.RateDamper`, ``u − c · roller.x_rate``): it damps
  the rocking mode of roller and body that the plan alone damps only within a ±10 %
  window of model error (docs/rhc.md); it asks for no model;
- level 2, the receding-horizon task policy
  (:class:`~ipcontrol.tasks.bongo.task_policy.TaskPolicy`) planning with a model of the
  loop closed by the levels beneath: the fixed-body features (roller position and
  lateral CoM relative to it, with their rates; thesis Table 3.1), the pose along the
  command and the board-tilt command.  The model's kind (``task_model.kind``,
  ``task_model.task_state``) is one of the cascade's model kinds: the single linear
  reduced model, relinearized cells (:func:`~ipcontrol.tasks.bongo.models.relinearized_model`),
  the LWR library (:func:`~ipcontrol.tasks.bongo.models.library_task_model`) or the
  full-state linearization (:func:`~ipcontrol.tasks.bongo.full_state.full_state_task_model`);
  the cascade builds each of them of the loop beneath, so a change beneath the task
  policy (:meth:`BongoController.set_options`, :meth:`BongoController.set_gain_scale`)
  rebuilds it, whatever its kind.

With ``task_model.second_action="com_shift"`` the action space has two dimensions
(thesis §6.2.1: "one or two dimensions, depending on the trial"): the board tilt and the
least-inertia lateral CoM shift; see docs/cascade.md.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ipcontrol.cascade.core import Cascade, Level, ModelSpec
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.faults import fault_counts, merge_counts
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.options import from_dict
from ipcontrol.policies.base import ControllerContext
from ipcontrol.policies.base_pose.policy import BasePosePolicy
from ipcontrol.policies.damping import RateDamper
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.tasks.bongo.full_state import FullStateModel, FullStateTaskPolicy, full_state_task_model
from ipcontrol.tasks.bongo.models import LibraryTaskModel, library_task_model, relinearized_model
from ipcontrol.tasks.bongo.options import BongoOptions
from ipcontrol.tasks.bongo.reference import reference_pose, task_features
from ipcontrol.tasks.bongo.task_policy import TaskPolicy, make_solver
from ipcontrol.world.world import World

LOG = logging.getLogger("ipcontrol.tasks.bongo")

_STATUS_CODE = {"optimal": 0.0, "max_iterations": 1.0, "infeasible_held": 2.0, "solver_failed_held": 3.0}


def roller_damper(world: World, options: BongoOptions) -> RateDamper | None:
    """The rate damper of ``options.damper`` (``u − c · roller.x_rate``) on ``world``, or
    None when its gain is 0.  With a second action it acts through ``board_tilt`` only
    (gain ``[[c], [0]]``)."""
    c = float(options.damper.gain)
    if not c:
        return None
    gain: tuple[float, ...] | np.ndarray = (c,) if options.n_actions == 1 else np.array([[c], [0.0]])
    return RateDamper(world, ("roller.x_rate",), gain, time_constant=options.damper.filter_s)


class BongoController:
    """Controller ``rhc`` (module docstring).

    Args:
        world: the controller's model instance.
        options: the options (default: :class:`BongoOptions`'s defaults).
        com_offset_x: CoM-estimate offset [m].
        model_world: the world the models are built on, carrying the trial's model
            errors (default: an instance of ``world``).
        cache: model cache (share it to reuse models across controllers).
    """

    name = "rhc"

    def __init__(
        self,
        world: World,
        options: BongoOptions | None = None,
        com_offset_x: float = 0.0,
        model_world: World | None = None,
        cache: ModelCache | None = None,
    ) -> None:
        if not world.has_roller:
            raise InvalidValue(f"the rhc controller needs the bongo task (a roller), not {world.task!r}")
        self.world = world
        self.options = opt = options or BongoOptions()
        self.model_world = world.instance() if model_world is None else model_world
        self.com_offset_x = float(com_offset_x)
        # the running policies pull towards the reference of the controller's model; the
        # model building finds its own reference on its own (possibly mass-perturbed)
        # model, so that the task model is linearized at an equilibrium of the model it
        # describes (thesis §6.2.1, §6.3)
        self.reference_qpos = reference_pose(world, opt)
        self.model_reference_qpos = reference_pose(self.model_world, opt)
        self.cache = cache if cache is not None else ModelCache()
        self.cascade = Cascade(world, self._levels(opt), model_world=self.model_world, cache=self.cache)
        self._int: dict[str, float] = {}
        self._keys: list[str] = []
        self._keys_for: Any = None
        self._vals: list[float] = []
        self._internals_stale = False
        self._fill_internals()

    @classmethod
    def from_context(cls, context: ControllerContext) -> BongoController:
        """The controller of a trial: its options (``context.options``) and the world
        its models are built on (``context.model_world``, with the trial's model errors)."""
        options = context.options
        if not isinstance(options, BongoOptions):  # a factory called outside the registry
            options = from_dict(BongoOptions, dict(context.config.controller_options))
        model_world = context.model_world
        return cls(context.world, options, float(context.com_offset[0]), model_world=model_world)

    # ------------------------------------------------------------------ the levels
    def _levels(self, opt: BongoOptions) -> list[Level]:
        damper = [self._damper_level(opt)] if opt.damper.gain else []
        return [self._base_level(opt), *damper, self._task_level(opt)]

    def _base_level(self, opt: BongoOptions) -> Level:
        running = opt.base_options(self.reference_qpos)
        modelled = opt.base_options(self.model_reference_qpos)

        def make(w: World, _m: Any) -> BasePosePolicy:
            return BasePosePolicy(w, running if w is self.world else modelled)

        return Level("base", make)

    def _damper_level(self, opt: BongoOptions) -> Level:
        return Level("damper", lambda w, _m: roller_damper(w, opt), needs_model=False)  # it plans nothing

    def _task_level(self, opt: BongoOptions) -> Level:
        feats = task_features(self.world, opt, self.reference_qpos)
        tm = opt.task_model
        spec_args: dict[str, Any] = {
            "actions": opt.actions,
            "interval": opt.rhc.node_dt,
            "reference_qpos": tuple(float(x) for x in self.model_reference_qpos),
        }
        if tm.task_state == "full":
            spec = ModelSpec(feats, kind="full_state", build=lambda loop: full_state_task_model(loop, opt), **spec_args)
            return Level("rhc", lambda w, m: self._full_state_task(opt, w, m), spec)
        if tm.kind == "relinearize":
            spec = ModelSpec(feats, kind="relinearize", build=lambda loop: relinearized_model(loop, opt), **spec_args)
        elif tm.kind == "library":
            spec = ModelSpec(feats, kind="library", build=lambda loop: library_task_model(loop, opt), **spec_args)
        else:
            spec = ModelSpec(feats, **spec_args)

        def make(w: World, m: Any) -> TaskPolicy:
            base, node_model = _linear_and_node_model(m)
            return TaskPolicy(
                w, base, opt, self.com_offset_x, features=feats, target_qpos=self.reference_qpos, node_model=node_model
            )

        return Level("rhc", make, spec)

    def _full_state_task(self, opt: BongoOptions, w: World, fsm: FullStateModel) -> FullStateTaskPolicy:
        zero = np.zeros(fsm.n_states)
        solver = make_solver(NodeModel(fsm.A, fsm.B, zero, zero), opt, zero, fsm.weights)
        LOG.info("rhc: full-state task model (%d states) built in %.2f s", fsm.n_states, fsm.build_s)
        return FullStateTaskPolicy(
            w, fsm, solver, self.com_offset_x, opt.observer.feature_filter_s, solve_every=opt.rhc.solve_every
        )

    # ------------------------------------------------------------------ re-tuning
    def set_options(self, options: BongoOptions) -> list[Any]:
        """Re-configure with ``options``: the lowest level whose options changed is
        replaced and every level above it rebuilt, with its model (whatever its kind)
        built of the new loop beneath.  Returns the cascade's model requests."""
        old, self.options = self.options, options
        if old.task_model.reference != options.task_model.reference:
            self.reference_qpos = reference_pose(self.world, options)
            self.model_reference_qpos = reference_pose(self.model_world, options)
            first = 0
        elif old.base != options.base or old.task_model.second_action != options.task_model.second_action:
            first = 0
        elif old.damper != options.damper:
            first = 1
        elif old != options:
            first = len(self.cascade.levels) - 1
        else:
            return []
        events = self.cascade.replace_from(first, self._levels(options)[first:])
        self._internals_stale = True
        return events

    def set_gain_scale(self, kp: float, kd: float) -> list[Any]:
        """Re-tune the base policy: stiffness ×kp, damping ×kd from the current gains
        (:meth:`BongoOptions.with_gain_scale`); every model above it is rebuilt.
        Returns the cascade's model requests."""
        return self.set_options(self.options.with_gain_scale(kp, kd))

    def model_provenance(self) -> list[dict[str, Any]]:
        """The models of the cascade: per level with a model, its kind, content hash and
        the hash of the loop it was built from (:meth:`Cascade.provenance`)."""
        return self.cascade.provenance()

    # ------------------------------------------------------------------ views
    @property
    def task(self) -> Any:
        """The task policy (the cascade's top level)."""
        return self.cascade.top

    @property
    def task_model(self) -> Any:
        """The top level's model as built (a ReducedModel, GridRelinearization,
        LibraryTaskModel or FullStateModel)."""
        return self.cascade.models[-1]

    @property
    def model(self) -> ReducedModel:
        """The linear reduced task model (the reference cell of the nonlinear kinds)."""
        base, _ = _linear_and_node_model(self.task_model)
        return base

    @property
    def nonlinear(self) -> Any:
        """The relinearization grid or the model library (None for the linear kinds)."""
        m = self.task_model
        return m.library if isinstance(m, LibraryTaskModel) else (m if hasattr(m, "relinearizer") else None)

    @property
    def nonlinear_stats(self) -> Any:
        """The builds of the nonlinear task model (None for the linear kinds)."""
        return getattr(self.task_model, "stats", None)

    @property
    def full_state_model(self) -> FullStateModel | None:
        m = self.task_model
        return m if isinstance(m, FullStateModel) else None

    # ------------------------------------------------------------------ the tick
    def compute(self, state: EstimatedState) -> np.ndarray:
        tau = self.cascade.compute(state)
        self._internals_stale = True  # gathered when asked for (:meth:`internals`)
        return tau

    def _fill_internals(self) -> None:
        """Gather the last tick's diagnostics into one list of floats (the values of
        :meth:`internals`, in the order of its keys; the keys are built again only
        when the task policy or the number of values changes)."""
        task = self.cascade.policies[-1]
        sol = task.solution
        x_hat = task.x_hat
        if len(x_hat) != len(task.model.features):
            raise ValueError(f"the task state has {len(x_hat)} values for the features {task.model.features}")
        stats = self.nonlinear_stats
        vals = x_hat.tolist()  # Python floats: float(v) of each
        two = len(task.command) > 1
        if two:  # the second action right after the first (the key list gets u1)
            vals += [float(task.command[0]), float(task.command[1])]
        else:
            vals.append(float(task.command[0]))
        if sol is None:
            vals += [-1.0, 0.0, 0.0, 0.0]
        else:
            vals += [_STATUS_CODE.get(sol.status, 9.0), float(sol.iterations), float(sol.cost), float(sol.solve_us)]
        vals += [float(stats.builds), float(stats.failures)] if stats is not None else [0.0, 0.0]
        vals += [
            float(task.bias),
            float(task.input_disturbance[0]),
            *((float(task.input_disturbance[1]),) if two else ()),
            1.0 if getattr(task, "observer", None) is not None else 0.0,
        ]
        base = self.cascade.base
        vals += [float(base.internal("qp_status")), float(base.internal("fallbacks"))]
        if task is not self._keys_for or len(vals) != len(self._keys):
            keys = [f"x.{name}" for name in task.model.features]
            keys += ["u0", "u1"] if two else ["u0"]
            keys += ["rhc_status", "rhc_iterations", "rhc_cost", "rhc_solve_us", "model_builds"]
            keys += ["model_failures", "com_bias", "input_disturbance"]
            keys += ["input_disturbance_1"] if two else []
            keys += ["observer_active", "base_qp_status", "base_fallbacks"]
            self._keys, self._keys_for = keys, task
        self._vals = vals

    def faults(self) -> dict[str, int]:
        """Fault counts of every level (:mod:`ipcontrol.faults`)."""
        return merge_counts(fault_counts(p) for p in self.cascade.policies)

    def internals(self) -> dict[str, float]:
        """The diagnostics of the last tick (gathered here, not in :meth:`compute`: the
        same values, read from the levels' state after the last tick)."""
        if self._internals_stale:
            self._fill_internals()
            self._internals_stale = False
        self._int.update(zip(self._keys, self._vals, strict=True))
        return dict(self._int)

    def internals_into(self, out: np.ndarray) -> None:
        """Write :meth:`internals`' values, in its key order, into ``out`` (e.g. the
        trace row's controller columns), without building the dictionary.  Valid while
        the keys are those :meth:`internals` returned (the runner checks once)."""
        if self._internals_stale:
            self._fill_internals()
            self._internals_stale = False
        out[:] = self._vals


def _linear_and_node_model(model: Any) -> tuple[ReducedModel, Any]:
    """(the linear reduced model, the RHC's node model or None) of a task model."""
    if isinstance(model, ReducedModel):
        return model, None
    if isinstance(model, LibraryTaskModel):
        return model.base, model.node_model
    base = getattr(model, "base", None)
    if isinstance(base, ReducedModel):  # the relinearization grid: itself the node model
        return base, model
    raise InvalidValue(f"not a reduced task model: {type(model).__name__}")
