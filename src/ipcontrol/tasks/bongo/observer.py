"""The offset-free observer of the bongo-board task state (``observer.kind``).

A Kalman filter on the task model augmented with a constant bias on the CoM feature
(the CoM-estimate offset of thesis §6.3) and, with ``com_bias_input`` on the linear task
model, a constant input disturbance per action
(:class:`~ipcontrol.policies.rhc.observer.BiasObserver`); docs/rhc.md.
"""

from __future__ import annotations

from typing import Any

from ipcontrol.errors import InvalidValue
from ipcontrol.models.reduce import ReducedModel
from ipcontrol.policies.rhc.observer import BiasObserver, ObserverNoise
from ipcontrol.tasks.bongo.options import BongoOptions

BIAS_FEATURES: tuple[str, ...] = ("com_rel_roller.x", "com.x", "pendulum.angle")
"""The feature that carries the CoM-estimate bias (the first of these in the model)."""
OBSERVER_MEASUREMENT: dict[str, float] = {
    "m": 1e-3,
    "rad": 1e-3,
    "cmd": 1e-3,
    "m/s": 0.03,
    "rad/s": 0.03,
    "cmd/s": 0.03,
}
"""Measurement noise std per feature unit (the estimator's rate noise is ≈ 0.03 m/s)."""
OBSERVER_PROCESS: dict[str, float] = {"m": 1e-3, "rad": 1e-3, "cmd": 1e-3, "m/s": 0.05, "rad/s": 0.05, "cmd/s": 0.05}
"""Process noise std per feature unit [unit/√s] (model error of the reduced model)."""
OBSERVER_INITIAL: dict[str, float] = {"m": 0.05, "rad": 0.05, "cmd": 0.05, "m/s": 0.1, "rad/s": 0.1, "cmd/s": 0.1}
"""Prior spread of the state at the first tick about the model's reference."""
OBSERVER_INITIAL_BIAS = 0.02
"""Prior spread of the CoM bias [m]."""
OBSERVER_INITIAL_INPUT = 0.05
"""Prior spread of the input disturbance [command units]."""


def make_observer(model: ReducedModel, node_model: Any, options: BongoOptions, control_dt: float) -> BiasObserver:
    """The observer of ``options.observer`` on the task model (its linear ``node_model``).

    Raises:
        InvalidValue: the model has none of :data:`BIAS_FEATURES`, or no continuous
            equivalent (from :class:`BiasObserver`).
    """
    obs = options.observer
    idx = [i for i, f in enumerate(model.features) if f in BIAS_FEATURES]
    if not idx:
        raise InvalidValue(
            f"option observer.kind {obs.kind!r} needs one of the features {', '.join(BIAS_FEATURES)}; "
            f"the model has {', '.join(model.features)} (use observer.kind=none)"
        )
    first = min(idx, key=lambda i: BIAS_FEATURES.index(model.features[i]))
    units = model.feature_units
    # the RHC takes the input disturbance on a single linear model only (the SQP path of
    # relinearize/library plans without it): there the CoM-bias observer alone runs
    with_input = obs.kind == "com_bias_input" and options.task_model.kind == "linear"
    # per action: the second action's disturbance in its own units (× the bound ratio)
    r = options.rhc
    ratios = (1.0,) if model.n_actions == 1 else (1.0, r.second_action_bound / r.action_bound)
    input_noise: float | tuple[float, ...] = obs.input_noise
    if model.n_actions > 1:
        input_noise = tuple(obs.input_noise * q for q in ratios)
    noise = ObserverNoise(
        measurement=tuple(OBSERVER_MEASUREMENT.get(u, 1e-3) for u in units),
        process=tuple(obs.process_scale * OBSERVER_PROCESS.get(u, 1e-3) for u in units),
        bias=obs.bias_noise,
        input=input_noise if with_input else None,
    )
    initial: tuple[float, ...] = (*(OBSERVER_INITIAL.get(u, 0.05) for u in units), OBSERVER_INITIAL_BIAS)
    if with_input:
        initial = (*initial, *(OBSERVER_INITIAL_INPUT * q for q in ratios))
    return BiasObserver(
        node_model, model.interval, control_dt, [first], noise, initial_std=initial, input_disturbance=with_input
    )
