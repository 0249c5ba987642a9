"""The bongo-board experiments of thesis §6.3 with the ``rhc`` controller (IPC cascade).

Items (data-producing functions; plots are separate):

``a``  Fig. 6.4: 10 s with a 50 N, 0.2 s lateral push on the roller at t = 2 s and a
       1 cm offset in the estimated CoM (seeds 0-2), the offset alone (seeds 0-2), a
       -1 cm offset with the push, the push alone, and the push + 1 cm without the
       offset-free observer (``observer.kind=none``).
``b``  Fig. 6.5: the base policy's stiffness and damping each doubled and halved
       (4 runs); the task model is rebuilt by the cascade, nothing else changes.
``c``  Fig. 6.6: 20 trials, every link mass perturbed by a seeded uniform factor within
       ±25 %, seen by the model building only (``mass_error_scope="models"``), then
       the same 20 seeds with the whole controller's model perturbed, with the CoM-bias
       observer alone (``observer.kind=com_bias``), then both again with the default
       input-disturbance observer (``com_bias_input``; ideal plant only).
       ``c --design default|two_level [--seeds trials|tune|tune2] [--scope S]``: the
       defaults or the thesis's two-level cascade (no roller damper, :data:`DESIGNS`) in
       both scopes (or one) with the default observer, on the trial seeds 100-119 or the
       independent draws 200-219 / 220-239 (``bongo_c_<plant>_<design>_<seeds>.json``).
``d``  Table 3.1: each of the three reduced models (fixed-body, free-body, two-link).
``e``  items a-d on the ``contact`` plant (c with 5 seeds per scope to bound run time),
       with the contact plant's default ``task_model.board_state="auto"`` (the board
       angle in the fixed-body task model).
``f``  the task-model variants (``task_model.kind`` = linear, relinearize, library;
       §4.10, §3.6.2): nominal and push + 1 cm offset, seeds 0-2, with the RHC solve
       time per tick and the relinearization's cell builds and rejected cells.

``g``  the model-building rollouts themselves: for each base-policy gain scale of item
       ``b`` and each task feature, the closed loop (plant + base policy) from the
       reference displaced by ± 1 mm (one unit × 1e-3) along the feature's inflation
       direction, over one node: peak speed and base-policy fallbacks -- where a task
       model comes out broken, whether its rollouts were (``bongo_g_<plant>.json``).

``r``  the linear robustness screen of the two-level cascade's task policy (no
       simulation): for mass-error draws (tuning seeds 200-239, validation seeds
       240-299, and the §6.3 trial seeds 100-119) the task model built on the perturbed
       model world, the RHC and observer designed on it, closed around the nominal task
       model (:func:`ipcontrol.policies.rhc.robustness.closed_loop_spectrum`): the growth
       rate of the dominant mode per seed (``bongo_r_<plant>.json``).

``s``  the base loop at rest under mass errors (no task policy): for each mass-error
       draw of the trial seeds 100-119 and the independent seeds 200-219, the plant
       and the base policy built on the perturbed world, started at rest at its
       balanced reference, for 0.3 s; the peak joint speed, with the defaults' base
       gains and with ``--set``'s (``bongo_s_<plant>[_<NAME>].json``).  A loop that
       blows up here gives the task policy a model built on diverging rollouts.

``w``  the roller-column window of the linear screen (no simulation): the nominal task
       model's ``roller.x`` entries in the CoM-relative rows scaled by ``f`` (0.80-1.20),
       the RHC and observer designed on it, closed around the nominal model; per design
       of :data:`WINDOW_DESIGNS` (the two-level cascade, with the exact state, and the
       defaults), the range of ``f`` with a decaying loop (growth < 0 and < −0.1/s)
       (``bongo_w_<plant>.json``, ``docs/figures/bongo_w_<plant>.png``).

Run ``python -m ipcontrol.experiments.bongo a|b|c|d|e|f|g|r|s|w [--plant ideal] [--jobs 2]``;
results go to ``benchmarks/results/bongo_<item>_<plant>.json`` and figures to
``docs/figures/bongo_<item>_<plant>.png``.  ``--set KEY=VALUE`` (repeatable, ``ipcontrol
run --set`` keys) runs the trial items ``a``, ``b``, ``c``, ``d``, ``f`` (and the screen ``s``) with another design of the
controller on top of each trial's own options; ``--name NAME`` (required with ``--set``)
names its files ``bongo_<item>_<plant>_<NAME>``.  (One module of about 800 lines: the items share
their configurations, runner and figures.)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.estimation.kinematic import check_joint_velocity_cutoff
from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.sweep_backends import ExecutionSettings, map_items
from ipcontrol.sim.config import Push, TrialConfig

ITEMS: tuple[str, ...] = ("a", "b", "c", "d", "e", "f", "g", "r", "s", "w")
TRIAL_SET_ITEMS: tuple[str, ...] = ("a", "b", "c", "d", "f")
"""The trial items ``--set`` applies to (their trials differ from the defaults in options only)."""
SET_ITEMS: tuple[str, ...] = (*TRIAL_SET_ITEMS, "s")
"""The items ``--set`` applies to: the trial items and the base-loop screen."""
MODEL_KINDS: tuple[str, ...] = ("linear", "relinearize", "library")
PUSH = Push("roller", 50.0, 2.0, 0.2)
GAIN_SCALES: tuple[tuple[str, float, float], ...] = (
    ("kp x2", 2.0, 1.0),
    ("kp x0.5", 0.5, 1.0),
    ("kd x2", 1.0, 2.0),
    ("kd x0.5", 1.0, 0.5),
)
MC_SEEDS: tuple[int, ...] = tuple(range(100, 120))
TUNE_SEEDS: tuple[int, ...] = tuple(range(200, 220))
"""Independent mass-error draws (never the trial seeds)."""
TUNE2_SEEDS: tuple[int, ...] = tuple(range(220, 240))
"""Further independent draws."""
C_SEED_SETS: dict[str, tuple[int, ...]] = {"trials": MC_SEEDS, "tune": TUNE_SEEDS, "tune2": TUNE2_SEEDS}
TWO_LEVEL: dict[str, Any] = {"damper": {"gain": 0.0}}
"""The thesis's two-level cascade: no roller damper between the task and the base policy."""
DESIGNS: dict[str, dict[str, Any]] = {"default": {}, "two_level": TWO_LEVEL}
"""Item ``c --design``: controller options on top of the defaults."""
A_SEEDS: tuple[int, ...] = (0, 1, 2)


def gain_scale_options(kp: float, kd: float, design: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``rhc`` options with the base policy's stiffness ×kp and damping ×kd
    (:meth:`~ipcontrol.policies.base_pose.GainOptions.scaled`) of the default gains, or
    of those of the controller options ``design`` (nested plain data)."""
    from ipcontrol.options import from_dict
    from ipcontrol.policies.base_pose import GainOptions

    gains = ((design or {}).get("base") or {}).get("gains") or {}
    g = from_dict(GainOptions, gains).scaled(kp, kd)
    return {"base": {"gains": {"Kp": g.Kp, "Ks": g.Ks}}}


def merge_options(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Nested controller options ``base`` with ``extra`` on top (groups merged)."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = (
            merge_options(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
        )
    return out


def config(plant: str = "ideal", seed: int = 0, duration_s: float = 10.0, **changes: Any) -> TrialConfig:
    """The ``rhc`` trial on the bongo-board (free board and roller)."""
    opts = changes.pop("controller_options", {})
    return TrialConfig(
        task="bongo",
        plant=plant,
        controller="rhc",
        duration_s=duration_s,
        seed=seed,
        controller_options=opts,
        **changes,
    )


def with_options(cfg: TrialConfig, options: dict[str, Any]) -> TrialConfig:
    """``cfg`` with ``options`` on top of its controller options (a run's own options,
    e.g. ``observer.kind=none``, are kept where the design does not name them)."""
    import dataclasses

    return dataclasses.replace(cfg, controller_options=merge_options(dict(cfg.controller_options or {}), options))


def design_configs(
    design: str,
    seed_set: str = "trials",
    plant: str = "ideal",
    scopes: Sequence[str] = ("models", "controller"),
    options: dict[str, Any] | None = None,
) -> list[tuple[str, TrialConfig]]:
    """Item ``c`` for one design (:data:`DESIGNS`) on one seed set
    (:data:`C_SEED_SETS`): both scopes (or ``scopes``), 20 seeds each; ``options``
    (``--set``) under the design's own."""
    if design not in DESIGNS:
        raise InvalidChoice("item c design", design, tuple(DESIGNS))
    if seed_set not in C_SEED_SETS:
        raise InvalidChoice("item c seed set", seed_set, tuple(C_SEED_SETS))
    opts = merge_options(dict(options or {}), DESIGNS[design])
    return [
        (f"{scope} seed {s}", config(plant, s, mass_error=0.25, mass_error_scope=scope, controller_options=dict(opts)))
        for scope in scopes
        for s in C_SEED_SETS[seed_set]
    ]


def item_configs(
    item: str, plant: str = "ideal", design: dict[str, Any] | None = None
) -> list[tuple[str, TrialConfig]]:
    """The labelled trials of one item; with ``design`` (controller options, ``--set``)
    the trials of the items in :data:`TRIAL_SET_ITEMS` run on it, each trial's own options on
    top (item ``b``'s gain scales multiply the design's gains).

    Raises:
        InvalidChoice: ``design`` for an item not in :data:`TRIAL_SET_ITEMS`."""
    if design:
        if item not in TRIAL_SET_ITEMS:
            raise InvalidChoice("item with --set", item, TRIAL_SET_ITEMS)
        if item == "b":
            out = [("nominal", config(plant, 0, controller_options=dict(design)))]
            for label, kp, kd in GAIN_SCALES:
                opts = merge_options(design, gain_scale_options(kp, kd, design))
                out.append((label, config(plant, 0, controller_options=opts)))
            return out
        return [
            (label, replace(cfg, controller_options=merge_options(design, dict(cfg.controller_options or {}))))
            for label, cfg in item_configs(item, plant)
        ]
    if item == "a":
        out = []
        for s in A_SEEDS:
            out.append((f"push 50 N + 1 cm CoM offset, seed {s}", config(plant, s, pushes=(PUSH,), com_offset_m=0.01)))
            out.append((f"1 cm CoM offset only, seed {s}", config(plant, s, com_offset_m=0.01)))
        out.append(("push 50 N + -1 cm CoM offset, seed 0", config(plant, 0, pushes=(PUSH,), com_offset_m=-0.01)))
        out.append(("push 50 N only, seed 0", config(plant, 0, pushes=(PUSH,))))
        none = {"observer": {"kind": "none"}}
        out.append(
            (
                "push 50 N + 1 cm, no observer, seed 0",
                config(plant, 0, pushes=(PUSH,), com_offset_m=0.01, controller_options=none),
            )
        )
        return out
    if item == "b":
        out = [("nominal", config(plant, 0))]
        for label, kp, kd in GAIN_SCALES:
            out.append((label, config(plant, 0, controller_options=gain_scale_options(kp, kd))))
        return out
    if item == "c":
        seeds = MC_SEEDS if plant == "ideal" else MC_SEEDS[:5]
        out = []
        bias = {"observer": {"kind": "com_bias"}}  # the CoM-bias observer alone
        for scope in ("models", "controller"):
            for s in seeds:
                cfg = config(plant, s, mass_error=0.25, mass_error_scope=scope, controller_options=bias)
                out.append((f"{scope} seed {s}", cfg))
        inp = {"observer": {"kind": "com_bias_input"}}  # the default
        for scope in ("models", "controller") if plant == "ideal" else ():
            for s in seeds:
                cfg = config(plant, s, mass_error=0.25, mass_error_scope=scope, controller_options=inp)
                out.append((f"input {scope} seed {s}", cfg))
        return out
    if item == "d":
        return [
            (m, config(plant, 0, controller_options={"task_model": {"reduced_model": m}}))
            for m in ("fixed-body", "free-body", "two-link")
        ]
    if item == "f":
        out = []
        for kind in MODEL_KINDS:
            opts = {"task_model": {"kind": kind}}
            for s in A_SEEDS:
                out.append((f"{kind}, nominal, seed {s}", config(plant, s, controller_options=opts)))
                push = config(plant, s, pushes=(PUSH,), com_offset_m=0.01, controller_options=opts)
                out.append((f"{kind}, push + 1 cm, seed {s}", push))
        return out
    raise InvalidChoice("bongo experiment item", item, ITEMS)


SCREEN_SEEDS: dict[str, tuple[int, ...]] = {
    "tuning": tuple(range(200, 240)),
    "validation": tuple(range(240, 300)),
    "trials": MC_SEEDS,
}
"""Item ``r``: designs are chosen on ``tuning``, checked on ``validation`` (both
independent of the §6.3 trial seeds) and reported on ``trials``."""
SCREEN_DESIGNS: dict[str, dict[str, Any]] = {"two-level cascade (defaults, damper.gain=0)": TWO_LEVEL}
"""Item ``r``: the designs screened (controller options on top of the defaults); the
screen builds the two-level cascade's models and closes the loop with the observer."""


SCREEN_MARGIN = -0.1
"""Growth rate [1/s] above which a seed is flagged: on the trial seeds the loops of every
seed that failed in the simulation (either scope) grew faster than this, not all > 0."""


def _options(changes: dict[str, Any] | None = None) -> Any:
    from ipcontrol.options import from_dict
    from ipcontrol.tasks.bongo import BongoOptions

    return from_dict(BongoOptions, changes or {})


def _mass_world(world: Any, seed: int, scope: str, mass_error: float = 0.25) -> Any:
    """An instance of ``world`` with the mass errors :func:`run_trial` draws for ``seed``."""
    from ipcontrol.sim.context import model_errors_for

    cfg = config(world.plant, seed, mass_error=mass_error, mass_error_scope=scope)
    return model_errors_for(cfg, world).perturbed(world)


def controller_scope_plant(world: Any, seed: int, options: Any = None, mass_error: float = 0.25) -> Any:
    """The reduced model of the *true* loop beneath the task policy in the controller
    scope of ``seed``: the plant ``world`` closed by the levels beneath the task policy
    built on the mass-perturbed world (about that world's balanced reference), with the
    features as the controller evaluates them (on the perturbed world: its CoM estimate)."""
    from ipcontrol.models.actions import resolve_actions
    from ipcontrol.models.features import Feature, FeatureMap, resolve_features
    from ipcontrol.models.reduce import reduce
    from ipcontrol.policies.base_pose.policy import BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.systems.base import SystemState
    from ipcontrol.tasks.bongo import balanced_reference, roller_damper, task_features

    opts = options or _options()
    wc = _mass_world(world, seed, "controller", mass_error)
    ref = balanced_reference(wc)
    system: Any = ClosedLoop(PlantSystem(world, 0.001), BasePosePolicy(wc, opts.base_options(ref)))
    damper = roller_damper(world, opts)
    system = system if damper is None else ClosedLoop(system, damper)
    estimated = FeatureMap(wc, resolve_features(wc, list(task_features(wc, opts, ref))))

    def on_controller_model(i: int) -> Any:
        return lambda ctx: float(estimated(SystemState(np.array(ctx.data.qpos), np.array(ctx.data.qvel)))[i])

    feats = [
        Feature(f.name, on_controller_model(i), f.unit, f"{f.name} (controller estimate)")
        for i, f in enumerate(estimated.features)
    ]
    acts = resolve_actions(world, list(opts.actions), system.input_kind, system.input_size)
    x_ref = system.project(SystemState(np.array(ref), np.zeros(world.nv), system.reference_state().internal))
    return reduce(system, feats, acts, x_ref, interval=opts.rhc.node_dt, workers=1)


def rollout_check(plant: str = "ideal", eps: float = 1e-3) -> dict[str, Any]:
    """Item ``g`` (module docstring)."""
    from ipcontrol.policies.base_pose.policy import BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.systems.base import SystemState
    from ipcontrol.tasks.bongo import BongoController
    from ipcontrol.world import World

    world = World.load("bongo", plant)
    cases = [("nominal", 1.0, 1.0), *GAIN_SCALES]
    out: dict[str, Any] = {"item": "g", "plant": plant, "eps": eps, "cases": {}}
    for label, kp, kd in cases:
        opts = _options(merge_options(gain_scale_options(kp, kd), TWO_LEVEL))  # the base loop alone
        ctrl = BongoController(world, opts)
        model, ref = ctrl.model, ctrl.model_reference_qpos
        rows: dict[str, Any] = {"spectral_radius": float(np.abs(np.linalg.eigvals(model.A)).max()), "features": {}}
        for j, name in enumerate(model.features):
            runs = []
            for sign in (1.0, -1.0):
                policy = BasePosePolicy(ctrl.model_world, opts.base_options(ref))
                system = ClosedLoop(PlantSystem(world, 0.001), policy)
                x0 = system.project(SystemState(np.array(ref), np.zeros(world.nv), system.reference_state().internal))
                x = system.project(system.displace(x0, sign * eps * model.inflation_jacobian[:, j]))
                u = system.reference_input()
                peak = 0.0
                for _ in range(round(opts.rhc.node_dt / 0.001)):
                    x = system.step(x, u, 0.001)
                    peak = max(peak, float(np.abs(x.qvel).max()))
                runs.append({"sign": sign, "peak_speed": peak, "fallbacks": int(policy.internals()["fallbacks"])})
            rows["features"][name] = runs
        out["cases"][label] = rows
    return out


REST_SCREEN_SEEDS: tuple[int, ...] = MC_SEEDS + TUNE_SEEDS
"""Item ``s``'s mass-error draws: the §6.3 trial seeds and the independent ones."""
BLOW_UP_SPEED = 50.0
"""Item ``s``: a peak joint speed above this [rad/s] counts as a loop that blew up (a
loop at rest peaks at 0.5-5 rad/s in its start transient)."""


def rest_screen(
    plant: str = "ideal",
    options: dict[str, Any] | None = None,
    seeds: Sequence[int] = REST_SCREEN_SEEDS,
    duration_s: float = 0.3,
) -> dict[str, Any]:
    """Item ``s`` (module docstring): peak joint speed [rad/s] of the base loop at rest on
    each mass-perturbed world, with the defaults' base options and with ``options``'."""
    from ipcontrol.policies.base_pose.policy import BasePosePolicy
    from ipcontrol.systems import ClosedLoop, PlantSystem
    from ipcontrol.systems.base import SystemState
    from ipcontrol.tasks.bongo import balanced_reference
    from ipcontrol.world import World

    world = World.load("bongo", plant)
    designs = {"defaults": _options(), "design": _options(options)}
    out: dict[str, Any] = {"item": "s", "plant": plant, "duration_s": duration_s, "options": options or {}}
    for name, opts in designs.items():
        peaks: dict[str, float] = {}
        for seed in seeds:
            mw = _mass_world(world, seed, "models")
            ref = balanced_reference(mw)
            system = ClosedLoop(PlantSystem(mw, 0.001), BasePosePolicy(mw, opts.base_options(ref)))
            x = system.project(SystemState(np.array(ref), np.zeros(world.nv), system.reference_state().internal))
            u, peak = system.reference_input(), 0.0
            for _ in range(round(duration_s / 0.001)):
                x = system.step(x, u, 0.001)
                peak = max(peak, float(np.abs(x.qvel).max()))
            peaks[str(seed)] = peak
        blown = [int(s) for s, v in peaks.items() if not v <= BLOW_UP_SPEED]
        out[name] = {"peak_joint_speed": peaks, "blew_up": blown, "median_peak": float(np.median(list(peaks.values())))}
    return out


def column_factor(model: Any, plant: Any) -> float:
    """Item ``w``'s ``f`` of a model against a plant: the least-squares factor between
    the two models' ``roller.x`` entries in the CoM-relative rows of ``A`` (model / plant)."""
    col = plant.features.index("roller.x")
    rows = [plant.features.index("com_rel_roller.x"), plant.features.index("com_rel_roller.x_rate")]
    a_plant, a_model = plant.A[rows, col], model.A[rows, col]
    return float(a_model @ a_plant / (a_plant @ a_plant))


def robustness_screen(plant: str = "ideal") -> dict[str, Any]:
    """Item ``r`` (module docstring): per design and seed group, the dominant growth rate
    [1/s] of the linearised loop, the unstable seeds, the largest growth."""
    from ipcontrol.policies.rhc import NodeModel
    from ipcontrol.policies.rhc.robustness import closed_loop_spectrum
    from ipcontrol.tasks.bongo import BongoController, state_weights
    from ipcontrol.tasks.bongo.observer import make_observer
    from ipcontrol.tasks.bongo.task_policy import make_solver
    from ipcontrol.world import World

    world = World.load("bongo", plant)
    two = _options(TWO_LEVEL)  # the two-level cascade (module docstring)
    nominal = BongoController(world, two)
    zero = np.zeros(nominal.model.n_states)
    true = make_observer(nominal.model, NodeModel(nominal.model.A, nominal.model.B, zero, zero), two, 0.001)
    models = {}
    for group, seeds in SCREEN_SEEDS.items():
        for s in seeds:
            mw = _mass_world(world, s, "models")
            models[(group, s)] = BongoController(world, two, model_world=mw, cache=nominal.cache).model
    # the controller scope's true loop: the nominal plant closed by the base policy built
    # on the perturbed world, its features as the controller estimates them (tuning seeds)
    plants = {("controller tuning", s): controller_scope_plant(world, s, two) for s in SCREEN_SEEDS["tuning"]}
    for _, s in plants:
        models[("controller tuning", s)] = models[("tuning", s)]
    out: dict[str, Any] = {"item": "r", "plant": plant, "observer": "com_bias_input", "designs": {}}
    out["column_factor"] = {}  # the models' f against the loop each is closed around
    for (group, s), m in models.items():
        out["column_factor"].setdefault(group, {})[s] = column_factor(m, plants.get((group, s), nominal.model))
    for name, design in SCREEN_DESIGNS.items():
        opts = _options(design)
        rows: dict[str, dict[int, dict[str, float]]] = {}
        for (group, s), m in models.items():
            nm = NodeModel(m.A, m.B, zero, zero)
            rhc = make_solver(nm, opts, zero, state_weights(m, opts))
            loop = true
            if (group, s) in plants:
                pm = plants[(group, s)]
                loop = make_observer(pm, NodeModel(pm.A, pm.B, zero, zero), two, 0.001)
            spec = closed_loop_spectrum(rhc, make_observer(m, nm, opts, 0.001), loop.F, loop.G)
            rows.setdefault(group, {})[s] = {"growth_per_s": spec.growth_per_s, "frequency_hz": spec.frequency_hz}
        out["designs"][name] = {
            g: {
                "unstable": [s for s, r in rs.items() if r["growth_per_s"] > 0],
                f"growth_above_{SCREEN_MARGIN}": [s for s, r in rs.items() if r["growth_per_s"] > SCREEN_MARGIN],
                "max_growth_per_s": max(r["growth_per_s"] for r in rs.values()),
                "seeds": rs,
            }
            for g, rs in rows.items()
        }
    return out


WINDOW_DESIGNS: dict[str, dict[str, Any]] = {
    "two-level cascade (the thesis's; damper.gain=0)": TWO_LEVEL,
    "exact state, no observer": {**TWO_LEVEL, "observer": {"kind": "none"}},
    "exact state, each action held for its 0.2 s node": {**TWO_LEVEL, "execution": "node"},
    "defaults (roller damper 0.5)": {},
}
"""Designs of item ``w`` (controller options on top of the defaults; ``observer.kind=none``:
the exact state fed back every tick; ``execution="node"``: the exact state, and each
action held for its node as the plan assumes, the loop sampled per node)."""
WINDOW_FACTORS: tuple[float, ...] = tuple(round(0.80 + 0.01 * i, 2) for i in range(41))


def column_window(plant: str = "ideal", designs: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Item ``w`` (module docstring); ``designs``: default :data:`WINDOW_DESIGNS`."""
    from ipcontrol.policies.rhc import NodeModel
    from ipcontrol.policies.rhc.robustness import closed_loop_spectrum, unconstrained_gains
    from ipcontrol.tasks.bongo import BongoController, state_weights
    from ipcontrol.tasks.bongo.observer import make_observer
    from ipcontrol.tasks.bongo.task_policy import make_solver
    from ipcontrol.world import World

    world = World.load("bongo", plant)
    nominal: dict[tuple[float, float], Any] = {}
    out: dict[str, Any] = {"item": "w", "plant": plant, "factors": list(WINDOW_FACTORS), "designs": {}}
    for name, design in (WINDOW_DESIGNS if designs is None else designs).items():
        opts = _options({k: v for k, v in design.items() if k != "execution"})
        key = (opts.rhc.node_dt, opts.damper.gain)  # what the task model depends on here
        if key not in nominal:
            base = _options({"rhc": {"node_dt": opts.rhc.node_dt}, "damper": {"gain": opts.damper.gain}})
            nominal[key] = BongoController(world, base).model
        m0 = nominal[key]
        zero = np.zeros(m0.n_states)
        true = make_observer(m0, NodeModel(m0.A, m0.B, zero, zero), opts, 0.001)
        col = m0.features.index("roller.x")
        rows = [m0.features.index("com_rel_roller.x"), m0.features.index("com_rel_roller.x_rate")]
        growth = []
        for f in WINDOW_FACTORS:
            A = m0.A.copy()
            A[rows, col] *= f
            nm = NodeModel(A, m0.B, zero, zero)
            rhc = make_solver(nm, opts, zero, state_weights(m0, opts))
            if opts.observer.kind == "none":  # the exact state fed back every tick
                g = closed_loop_spectrum(rhc, None, true.F, true.G, dt=0.001).growth_per_s
            elif design.get("execution") == "node":  # exact state, each action held for its node
                kx, ku = unconstrained_gains(rhc)
                T = np.block([[m0.A - m0.B @ kx, -m0.B @ ku], [-kx, -ku]])
                g = float(np.log(np.abs(np.linalg.eigvals(T)).max()) / opts.rhc.node_dt)
            else:
                g = closed_loop_spectrum(rhc, make_observer(m0, nm, opts, 0.001), true.F, true.G).growth_per_s
            growth.append(g)

        def span(limit: float, g: list[float] = growth) -> list[float] | None:
            ok = [f for f, x in zip(WINDOW_FACTORS, g, strict=True) if x < limit]
            return [min(ok), max(ok)] if ok else None

        out["designs"][name] = {
            "options": design,
            "growth_per_s": growth,
            "window": span(0.0),
            "window_margin": span(-0.1),
        }
    return out


def _run(job: tuple[str, TrialConfig]) -> dict[str, Any]:
    from ipcontrol.experiments.trial import run_trial

    label, cfg = job
    t0 = time.perf_counter()
    try:
        res = run_trial(cfg)
    except Exception as exc:  # a configuration that cannot be built is a result too
        return {"label": label, "seed": cfg.seed, "error": f"{type(exc).__name__}: {exc}", "balanced": False}
    tr = res.trace
    step = 20  # 50 Hz series
    timing: dict[str, Any] = {}
    if "ctrl.rhc_solve_us" in tr:
        us = tr["ctrl.rhc_solve_us"]
        timing = {
            "rhc_solve_us_median": float(np.median(us)),
            "rhc_solve_us_p99": float(np.percentile(us, 99)),
            "rhc_solve_us_max": float(np.max(us)),
        }
    if "ctrl.model_builds" in tr:
        timing["model_builds"] = float(tr["ctrl.model_builds"][-1])
    if "ctrl.model_failures" in tr:
        timing["model_failures"] = float(tr["ctrl.model_failures"][-1])
    if "ctrl.switches" in tr:  # the switch controller: when its level switched
        sw = np.asarray(tr["ctrl.switches"])
        timing["switch_times_s"] = [float(tr["time"][i]) for i in np.nonzero(np.diff(sw))[0] + 1]
    return {
        **timing,
        "label": label,
        "seed": cfg.seed,
        "summary": res.summary,
        "balanced": bool(res.summary["balanced"]),
        "wall_s": time.perf_counter() - t0,
        "series": {
            k: tr[k][::step].tolist() for k in ("time", "board.angle", "roller.x", "com.x", "ctrl.u0") if k in tr
        },
    }


def set_options(texts: Sequence[str]) -> dict[str, Any]:
    """Nested controller options from ``KEY=VALUE`` texts (``ipcontrol run --set``),
    each checked against the ``rhc`` controller's options.

    Raises:
        InvalidOption: a text without ``=``, an unknown key or a bad value (named, with
            the valid keys or values)."""
    from ipcontrol.options import apply_overrides, parse_assignment
    from ipcontrol.tasks.bongo.options import BongoOptions

    apply_overrides(BongoOptions(), list(texts))  # raises on a bad key or value
    out: dict[str, Any] = {}
    for text in texts:
        key, value = parse_assignment(text)
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def run_item(
    item: str,
    plant: str = "ideal",
    jobs: int | None = None,
    design: str | None = None,
    seed_set: str = "trials",
    scopes: Sequence[str] = ("models", "controller"),
    options: dict[str, Any] | None = None,
    joint_velocity_cutoff_hz: float = 0.0,
) -> dict[str, Any]:
    """Run one item; returns its JSON-ready result (item ``c`` with ``design``: that
    design on ``seed_set``, :func:`design_configs`); ``joint_velocity_cutoff_hz``
    (> 0) sets every trial's estimator low-pass
    (:attr:`~ipcontrol.sim.config.TrialConfig.joint_velocity_cutoff_hz`).  The trials run on ``jobs`` local
    workers, or (None) on the settings of the enclosing
    :func:`ipcontrol.experiments.sweep_backends.execution` block (``ipcontrol reproduce
    --workers``), else on 2 (:func:`~ipcontrol.experiments.sweep_backends.map_items`)."""
    if item == "e":
        return {f"{sub}": run_item(sub, "contact", jobs) for sub in ("a", "b", "c", "d")}
    if design is not None and item != "c":
        raise InvalidChoice("item with --design", item, ("c",))
    if options and item not in TRIAL_SET_ITEMS:
        raise InvalidChoice("item with --set", item, TRIAL_SET_ITEMS)
    if design is not None:
        runs = design_configs(design, seed_set, plant, scopes, options)
    else:
        runs = item_configs(item, plant, options)
    if joint_velocity_cutoff_hz:
        runs = [(label, cfg.replace(joint_velocity_cutoff_hz=joint_velocity_cutoff_hz)) for label, cfg in runs]
    settings = None if jobs is None else ExecutionSettings(workers=max(1, jobs))
    results = map_items(_run, runs, settings, desc=f"bongo {item}", default_workers=2)
    out: dict[str, Any] = {"item": item, "plant": plant, "runs": results}
    if design is not None:
        out.update(design=design, options=DESIGNS[design], seed_set=seed_set)
    if options:
        out["options"] = options
    if joint_velocity_cutoff_hz:
        out["joint_velocity_cutoff_hz"] = joint_velocity_cutoff_hz
    out["balanced"] = sum(r["balanced"] for r in results)
    out["trials"] = len(results)
    if item == "c":
        thin(out, 5)  # 10 Hz series for the 20-trial sets (file size)
        for scope in ("models", "controller", "input models", "input controller"):
            rs = [r for r in results if r["label"].startswith(scope + " seed")]
            if rs:
                out[f"failures_{scope.replace(' ', '_')}"] = [r["seed"] for r in rs if not r["balanced"]]
    return out


def thin(result: dict[str, Any], every: int) -> None:
    """Keep every ``every``-th sample of each run's series (in place)."""
    for r in result["runs"]:
        if "series" in r:
            r["series"] = {k: v[::every] for k, v in r["series"].items()}


def plot_window(result: dict[str, Any], path: Path) -> None:
    """Item ``w``'s figure: the linear loop's growth rate against the column factor ``f``
    for each design of :data:`WINDOW_DESIGNS` (the two-level cascade black, the
    defaults with the roller damper teal)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(result["factors"])
    fig, ax = plt.subplots(figsize=(8, 6))
    for name, row in result["designs"].items():
        g = np.clip(np.asarray(row["growth_per_s"]), -2.0, 2.0)
        if name.startswith("two-level"):
            ax.plot(f, g, color="k", lw=2.2, label="two-level cascade (thesis; 0.2 s nodes)", zorder=5)
        elif name.startswith("defaults"):
            ax.plot(f, g, color="teal", lw=2.6, label=name, zorder=6)
        elif "damper" in name:
            ax.plot(f, g, color="teal", lw=1.0, ls="--", label=name, zorder=4)
        elif name.startswith("nodes") or name.startswith("exact"):
            ax.plot(f, g, lw=1.3, label=name)
        else:
            ax.plot(f, g, color="0.7", lw=0.8)
    ax.axhline(0.0, color="r", lw=0.8)
    ax.set_xlabel("model's roller column / plant's (f)")
    ax.set_ylabel("growth of the dominant mode [1/s] (clipped ±2)")
    ax.set_title(f"Item w: the task policy's tolerance to the roller-column error ({result['plant']} plant)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    fig.tight_layout()
    save_figure(fig, path)


def plot_item(result: dict[str, Any], path: Path) -> None:
    """Figure of one item's runs (board angle and roller position)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r in result["runs"]:
        if "series" not in r:
            continue
        s = r["series"]
        lw = 0.6 if result["item"] == "c" else 1.2
        lab = None if result["item"] == "c" else r["label"] + ("" if r["balanced"] else " (fell)")
        axes[0].plot(s["time"], s["board.angle"], lw=lw, label=lab)
        axes[1].plot(s["time"], s["roller.x"], lw=lw, label=lab)
    axes[0].set_ylabel("board angle [rad]")
    axes[1].set_ylabel("roller x [m]")
    axes[1].set_xlabel("time [s]")
    title = {
        "a": "Fig. 6.4: 50 N roller push at 2 s + 1 cm CoM-estimate offset",
        "b": "Fig. 6.5: base-policy gains doubled / halved (models rebuilt)",
        "c": "Fig. 6.6: link masses ±25 % (all trials)",
        "d": "Table 3.1: the three reduced models",
        "f": "task-model variants: linear, relinearize, library",
    }[result["item"]]
    axes[0].set_title(f"{title} ({result['plant']} plant; {result['balanced']}/{result['trials']} balanced)")
    if result["item"] != "c":
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _write_json(path: Path, result: dict[str, Any]) -> None:
    """A screen item's result as JSON (its folder created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1, default=float))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipcontrol.experiments.bongo", description=__doc__.split("\n")[0])
    parser.add_argument("item", choices=ITEMS)
    parser.add_argument("--plant", default="ideal", choices=("ideal", "contact"))
    parser.add_argument("--jobs", type=int, default=None, help="parallel workers (default: 2)")
    parser.add_argument(
        "--design",
        choices=tuple(DESIGNS),
        help="item c: the defaults or the thesis's two-level cascade on --seeds (both scopes, or --scope)",
    )
    parser.add_argument("--scope", choices=("models", "controller"), help="item c --design: one scope only")
    parser.add_argument("--seeds", default="trials", choices=tuple(C_SEED_SETS), help="item c --design: seed set")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="items a, b, c, d, f: a controller option"
    )
    parser.add_argument(
        "--joint-velocity-cutoff",
        type=float,
        default=0.0,
        metavar="HZ",
        help="items a, b, c, d, f: the estimator's joint-velocity low-pass cutoff [Hz] (0: off; needs --name)",
    )
    parser.add_argument("--name", help="with --set: file-name suffix, bongo_<item>_<plant>_<NAME>")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--figures", type=Path, default=Path("docs/figures"))
    args = parser.parse_args(argv)
    if args.set and args.item not in SET_ITEMS:
        parser.error(f"--set applies to items {', '.join(SET_ITEMS)}, not to item {args.item}")
    if args.joint_velocity_cutoff and args.item not in TRIAL_SET_ITEMS:
        parser.error(f"--joint-velocity-cutoff applies to items {', '.join(TRIAL_SET_ITEMS)}, not to item {args.item}")
    try:
        check_joint_velocity_cutoff(args.joint_velocity_cutoff)
    except InvalidValue as exc:
        parser.error(str(exc))
    if bool(args.set or args.joint_velocity_cutoff) != bool(args.name):
        parser.error("--set and --name go together (the name keeps the default results' files)")
    if args.name and not args.name.replace("_", "").replace("-", "").isalnum():
        parser.error(f"--name: letters, digits, '_' and '-' only, got {args.name!r}")
    try:
        options = set_options(args.set)
    except ValueError as exc:
        parser.error(str(exc))
    if args.design and args.item != "c":
        parser.error(f"--design applies to item c, not to item {args.item}")
    if (args.seeds != "trials" or args.scope) and not (args.item == "c" and args.design):
        parser.error(f"--seeds and --scope apply to item c with --design, not to item {args.item}")
    t0 = time.perf_counter()
    if args.item == "g":
        res = rollout_check(args.plant)
        _write_json(args.out / f"bongo_g_{args.plant}.json", res)
        for label, rows in res["cases"].items():
            worst = max(rows["features"].items(), key=lambda kv: max(r["peak_speed"] for r in kv[1]))
            peak = max(r["peak_speed"] for r in worst[1])
            falls = sum(r["fallbacks"] for rs in rows["features"].values() for r in rs)
            print(
                f"{label}: spectral radius {rows['spectral_radius']:.3g}; "
                f"peak speed {peak:.3g} ({worst[0]}); fallbacks {falls}"
            )
        return 0
    if args.item == "s":
        res = rest_screen(args.plant, options or None)
        _write_json(args.out / f"bongo_s_{args.plant}{'_' + args.name if args.name else ''}.json", res)
        for name in ("defaults", "design"):
            row = res[name]
            print(
                f"{name}: {len(row['blew_up'])} of {len(row['peak_joint_speed'])} draws blew up {row['blew_up']}; median peak {row['median_peak']:.3g} rad/s"
            )
        return 0
    if args.item == "w":
        res = column_window(args.plant)
        _write_json(args.out / f"bongo_w_{args.plant}.json", res)
        plot_window(res, args.figures / f"bongo_w_{args.plant}.png")
        for name, row in res["designs"].items():
            print(f"{name}: decaying for f in {row['window']}, faster than -0.1/s for f in {row['window_margin']}")
        return 0
    if args.item == "r":
        res = robustness_screen(args.plant)
        _write_json(args.out / f"bongo_r_{args.plant}.json", res)
        for name, groups in res["designs"].items():
            print(name, {g: (v["unstable"], round(v["max_growth_per_s"], 3)) for g, v in groups.items()})
        return 0
    scopes = (args.scope,) if args.scope else ("models", "controller")
    result = run_item(
        args.item, args.plant, args.jobs, args.design, args.seeds, scopes, options or None, args.joint_velocity_cutoff
    )
    subs = result.items() if args.item == "e" else [(args.item, result)]
    for sub, res in subs:
        plant = res["plant"]
        args.out.mkdir(parents=True, exist_ok=True)
        if args.design and sub == "c":
            stem = f"bongo_{sub}_{plant}_{args.design}_{args.seeds}"
        else:
            stem = f"bongo_{sub}_{plant}"
        stem += f"_{args.scope}" if args.design and args.scope else ""
        stem += f"_{args.name}" if args.name else ""
        (args.out / f"{stem}.json").write_text(json.dumps(res, indent=1, default=float))
        plot_item(res, args.figures / f"{stem}.png")
        extra = ""
        if sub == "c":
            extra = "; failures " + ", ".join(f"{k[9:]} {v}" for k, v in res.items() if k.startswith("failures_"))
        print(f"bongo {sub} ({plant}): {res['balanced']}/{res['trials']} balanced{extra}")
    print(f"done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
