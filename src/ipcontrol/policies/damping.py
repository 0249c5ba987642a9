"""A feature-rate damper: a middle level of an Informed Priority Control cascade.

``u = v − K ẏ``: the command ``v`` of the level above is passed through to the level
beneath (its command coordinates, e.g. the base pose policy's ``board_tilt`` action)
less a linear feedback ``K`` on feature rates ``ẏ`` (e.g. ``roller.x_rate``).  It is a
policy like any other (thesis §4.5): the level above is handed the automatically built
model of the closed loop *with* the damper, so it plans with the damped dynamics.

Why (docs/rhc.md, the roller damper): on the bongo-board the loop beneath the task policy
has a lightly damped rocking mode (the roller and the rigidly held body, ≈ 0.58 Hz,
|λ| = 0.985 per 0.2 s node) that no base-policy gain reaches (the mode moves no
joint).  The receding-horizon plan damps it by phased counter-action, which is
sensitive to the model's frequency (thesis §6.3: "When the system was underdamped the
trajectory planner attempted to damp out the oscillations by driving desired pose in
counter-oscillations.  This strategy failed due to its extreme sensitivity to model
error.").  Rate feedback through the command damps it without a model.

The damper evaluates its features on the state it is given: the true state inside the
model-building closed loop, the estimate in the control loop.  With ``time_constant``
> 0 it feeds back the rates through a first-order low-pass (the estimated roller rate
is a differentiated position: about 0.03 m/s of noise); the filter's output is the
policy's internal state, so it is part of the closed loop's state (thesis Fig. 4.5)
and the model-building rollouts carry it.  A rate that is one generalized velocity (the
roller's, on either plant) is read from ``state.qvel`` directly (checked on the feature's
Jacobian at construction): 0.7 µs per tick instead of 5.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.systems.base import SystemState
from ipcontrol.systems.fingerprint import combine, model_fingerprint
from ipcontrol.world.world import World

FloatArray = np.ndarray


class RateDamper:
    """``u = v − K ẏ`` (module docstring).

    Args:
        world: the world the features are evaluated on (the controller's model, or
            the model-building world inside a closed loop).
        features: rate features (names ending in ``_rate``, e.g. ``("roller.x_rate",)``).
        gain: ``K`` (m × k) with m the command size of the loop beneath and k the
            number of features; a 1-D array of k values for m = 1.
        time_constant: of the first-order low-pass on the rates [s] (0: none).
        control_dt: the period :meth:`compute` is called at [s] (the filter's step).

    Raises:
        InvalidValue: a feature that is not a rate, a non-finite gain, a gain whose
            shape does not match the features, or a negative time constant.
        InvalidChoice: an unknown feature name (the message lists the valid ones).
    """

    name = "rate_damper"
    command_kind = "command"

    def __init__(
        self,
        world: World,
        features: Sequence[str],
        gain: FloatArray | Sequence[float],
        time_constant: float = 0.0,
        control_dt: float = 0.001,
    ) -> None:
        names = tuple(features)
        bad = [f for f in names if not f.endswith("_rate")]
        if bad:
            raise InvalidValue(f"the rate damper feeds back rates only; {', '.join(bad)} is not a rate feature")
        self.features = names
        self._world = world
        self.fmap = FeatureMap(world, resolve_features(world, list(names)))
        K = np.atleast_2d(np.asarray(gain, dtype=float))
        if K.shape[1] != len(names):
            raise InvalidValue(f"the damper gain needs {len(names)} column(s), one per feature {names}; got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise InvalidValue(f"the damper gain must be finite, got {K.tolist()}")
        if not (math.isfinite(time_constant) and time_constant >= 0):
            raise InvalidValue(f"the damper's filter time constant must be >= 0 s, got {time_constant!r}")
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise InvalidValue(f"the damper's control_dt must be > 0 s, got {control_dt!r}")
        self.gain = K
        self._index = _velocity_indices(world, self.fmap)
        self._scalar = self._index is not None and K.shape == (1, 1) and not time_constant
        self._g = float(K[0, 0])
        self.time_constant = float(time_constant)
        self.control_dt = float(control_dt)
        self._alpha = 1.0 if time_constant == 0 else 1.0 - math.exp(-control_dt / time_constant)
        self._filtered = np.zeros(len(names))
        self.command = np.zeros(K.shape[0])
        self.last_feedback = np.zeros(K.shape[0])

    def fingerprint(self) -> str:
        """Content hash of the configuration (features, gain, filter, world), not of the
        command or the last feedback (:func:`~ipcontrol.systems.fingerprint.object_fingerprint`)."""
        cfg = np.concatenate([self.gain.ravel(), [self.time_constant, self.control_dt]])
        return combine("RateDamper", repr(self.features), cfg.tobytes(), model_fingerprint(self._world.model))

    def internal_state(self) -> FloatArray:
        """The filtered rates (empty without a filter)."""
        return self._filtered.copy() if self.time_constant else np.zeros(0)

    def set_internal_state(self, x: FloatArray) -> None:
        if self.time_constant:
            self._filtered[:] = x

    def set_command(self, v: FloatArray) -> None:
        v = np.asarray(v, dtype=float)
        if v.shape != self.command.shape:
            raise InvalidValue(f"the rate damper takes a command of shape {self.command.shape}, got {v.shape}")
        self.command[:] = v

    def compute(self, state: EstimatedState) -> FloatArray:
        """The command of the level beneath: ``v − K ẏ(state)``."""
        if self._scalar:  # one generalized velocity, one command (the bongo-board damper)
            fb = self._g * float(state.qvel[self._index[0]])  # type: ignore[index]
            self.last_feedback[0] = fb
            return np.array((float(self.command[0]) - fb,))
        rates = self.fmap.at(state) if self._index is None else state.qvel[self._index]
        if self.time_constant:
            f = self._filtered
            f += self._alpha * (rates - f)
            rates = f
        feedback = self.gain @ rates
        self.last_feedback[:] = feedback
        return self.command - feedback


def _velocity_indices(world: World, fmap: FeatureMap, tol: float = 1e-12) -> np.ndarray | None:
    """Indices ``i`` with ``ẏ_j = v_i`` for every feature (its rate *is* one generalized
    velocity, e.g. ``roller.x_rate`` and the roller's slide or free joint), found and
    checked on the rate's Jacobian at two poses; None if any feature is not one.  The
    damper then reads ``state.qvel`` directly instead of evaluating the features."""
    rng = np.random.default_rng(0)
    nv = world.nv
    found: np.ndarray | None = None
    for scale in (0.0, 0.02):
        q = np.array(world.stance_qpos(), dtype=float)
        # all but the first free joint (a kinematic check: off the constraints is fine)
        q[7:] += scale * rng.standard_normal(q.size - 7)
        J = np.column_stack([fmap(SystemState(q, e)) for e in np.eye(nv)])
        idx = np.argmax(np.abs(J), axis=1)
        unit = np.zeros_like(J)
        unit[np.arange(J.shape[0]), idx] = 1.0
        if not np.allclose(J, unit, rtol=0.0, atol=tol):
            return None
        if found is not None and not np.array_equal(found, idx):
            return None
        found = idx
    return found
