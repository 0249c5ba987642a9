"""Two other sources of the roller's position for the kinematic estimator (§6.4.1).

The :class:`~ipcontrol.estimation.kinematic.KinematicEstimator` reads the roller's
lateral position from the force plate's centre of pressure (§6.2); §6.4 traces the
hardware's failures to an error in that reading that follows the roller's
acceleration.  §6.4.1 proposes two remedies, both estimators here:

:class:`LearnedObservationEstimator` (estimator ``learned``)
    inverts a learned observation model of the plate's reading
    (:class:`~ipcontrol.estimation.observation.ObservationModel`: the reading as a
    linear function of the roller's true position, the foot loads and the plank's
    tilt and rate):
    ``x = (reading − h · φ − b) / a``.
:class:`ForceRollerEstimator` (estimator ``no-roller-sensor``)
    reads no plate at all: "foot contact forces and body inertia provide enough
    information to infer the roller position".  The feet's wrenches on the plank
    (the foot load cells: they carry the robot's inertia), the plank's weight and its
    rotational inertia ``I θ̈`` balance about the point where the roller touches the
    plank, so that point's place along the plank is

        σ = (I θ̈ − K) / F_z,

    ``K`` the moment of the foot wrenches and of the plank's weight about the plank
    frame's point ``(0, 0, z_c)`` (on the roller's contact line) and ``F_z`` their
    force along the plank's normal (the plank frame: soles at their stance places,
    gravity rotated by the plank IMU's orientation, the plank's translational
    inertia neglected).  Rolling without slip ties σ to the roller's position and the
    tilt, ``σ = α x + β θ + γ`` (``α``, ``β``, ``γ`` from the world's kinematics at
    start-up: −1, R and 0 on the bongo-board); ``x = (σ − β θ − γ) / α``, low-passed.

Both feed the roller position to the kinematic estimator's filtered finite
difference for its rate, as the plate reading does.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import KinematicEstimator
from ipcontrol.estimation.observation import ObservationModel, SampleHold, regressor_names
from ipcontrol.sensors.measurement import Measurement
from ipcontrol.world.world import World

FORCE_POSITION_CUTOFF_HZ = 20.0
"""Low-pass cutoff of the force-based roller position [Hz] (the foot load cells'
noise, 0.2 N·m per sole, is ≈ 0.3 mm of σ per tick under the robot's weight)."""
TILT_ACCEL_CUTOFF_HZ = 10.0
"""Low-pass cutoff of the differentiated plank rate θ̈ [Hz]."""


class LearnedObservationEstimator(KinematicEstimator):
    """The kinematic estimator with the roller read through a learned observation
    model (module docstring).

    Args:
        world: the controller's model instance.
        model: the observation model of the plate's CoP x
            (:func:`~ipcontrol.estimation.observation.load_observation_model`).
        roller_velocity_cutoff_hz: as for :class:`KinematicEstimator`.
        joint_velocity_cutoff_hz: as for :class:`KinematicEstimator`.

    Raises:
        InvalidValue: the model's regressors are not this robot's
            (:func:`~ipcontrol.estimation.observation.regressor_names`).
    """

    def __init__(
        self,
        world: World,
        model: ObservationModel,
        roller_velocity_cutoff_hz: float = 10.0,
        *,
        joint_velocity_cutoff_hz: float = 0.0,
    ) -> None:
        super().__init__(world, roller_velocity_cutoff_hz, joint_velocity_cutoff_hz=joint_velocity_cutoff_hz)
        expected = regressor_names()
        if tuple(model.regressors) != expected or not world.has_roller:
            raise InvalidValue(
                f"the observation model's {len(model.regressors)} regressors are not the {len(expected)} of "
                "the bongo-board's foot loads and plank tilt; record it with 'ipcontrol observation-model'"
            )
        self.model = model
        self._coef = np.asarray(model.coef, dtype=float)
        self._phi = np.zeros(len(expected))
        self._hold = SampleHold(model.hold_period_s)

    def reset(self) -> None:
        super().reset()
        self._phi[:] = 0.0
        self._hold.reset()

    def _roller_position(self, meas: Measurement, angle: float, rate: float) -> float:
        if self._hold.due(meas.time):
            phi = self._phi
            phi[:6] = meas.foot_force.ravel()
            phi[6:12] = meas.foot_moment.ravel()
            phi[12] = angle
            phi[13] = rate
        m = self.model
        return float((float(meas.plate_cop[0]) - float(self._coef @ self._phi) - m.offset) / m.coef_truth)


class ForceRollerEstimator(KinematicEstimator):
    """The kinematic estimator without the force plate: the roller's position from the
    foot load cells and the plank's inertia (module docstring).

    Args:
        world: the controller's model instance (the bongo-board).
        roller_velocity_cutoff_hz: as for :class:`KinematicEstimator`.
        joint_velocity_cutoff_hz: as for :class:`KinematicEstimator`.
        position_cutoff_hz: low-pass cutoff of the position estimate [Hz].
    """

    def __init__(
        self,
        world: World,
        roller_velocity_cutoff_hz: float = 10.0,
        position_cutoff_hz: float = FORCE_POSITION_CUTOFF_HZ,
        *,
        joint_velocity_cutoff_hz: float = 0.0,
    ) -> None:
        super().__init__(world, roller_velocity_cutoff_hz, joint_velocity_cutoff_hz=joint_velocity_cutoff_hz)
        if not world.has_roller:
            raise InvalidValue(f"estimator 'no-roller-sensor' needs the bongo task (a roller), not {world.task!r}")
        m = world.model
        b = int(world.support_body)
        self._mass = float(m.body_mass[b])
        self._com = np.array(m.body_ipos[b], dtype=float)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.body_iquat[b])
        r = rot.reshape(3, 3)
        self._inertia_yy = float((r @ np.diag(m.body_inertia[b]) @ r.T)[1, 1])
        self._gravity = np.array(m.opt.gravity, dtype=float)
        sides = ("left", "right")  # the order of the measurement's foot rows
        self._sole_pos = np.array([world.sole_in_support[s][0] for s in sides], dtype=float)
        self._sole_rot = np.array([world.sole_in_support[s][1] for s in sides], dtype=float)
        self._alpha, self._beta, self._gamma, self._zc = self._contact_geometry(world)
        self._pos_cutoff = float(position_cutoff_hz)
        self._x: float | None = None
        self._last_time: float | None = None
        self._rate_prev: float | None = None
        self._tilt_accel = 0.0
        self.last_contact = 0.0
        """The last σ: the contact point's place along the plank [m]."""

    @staticmethod
    def _contact_geometry(world: World) -> tuple[float, float, float, float]:
        """``α, β, γ`` of ``σ = α x + β θ + γ`` (σ the roller centre's x in the plank
        frame) by finite differences of the world's kinematics at the stance, and the
        contact line's height ``z_c`` in the plank frame (the roller centre's z plus
        the roller's radius)."""
        m = world.model
        d = mujoco.MjData(m)
        roller = int(m.body("roller").id)
        b = int(world.support_body)

        def centre(x: float, th: float) -> np.ndarray:
            d.qpos[:] = world.stance_qpos()
            qv = np.zeros(m.nv)
            world.set_prop_coordinates(d.qpos, qv, x, 0.0, th, 0.0)
            mujoco.mj_kinematics(m, d)
            return np.asarray(d.xmat[b].reshape(3, 3).T @ (d.xpos[roller] - d.xpos[b]))

        h = 1e-3
        c0 = centre(0.0, 0.0)
        alpha = float((centre(h, 0.0)[0] - centre(-h, 0.0)[0]) / (2 * h))
        beta = float((centre(0.0, h)[0] - centre(0.0, -h)[0]) / (2 * h))
        return alpha, beta, float(c0[0]), float(c0[2] + world.props.roller_radius)

    def reset(self) -> None:
        super().reset()
        self._x = None
        self._last_time = None
        self._rate_prev = None
        self._tilt_accel = 0.0

    def contact_point(self, meas: Measurement, tilt_accel: float) -> float:
        """σ of this tick's foot wrenches, the plank's weight (orientation from the
        plank IMU: ``self._flat`` holds its rotation matrix) and ``I θ̈`` [m]."""
        rot = self._flat.reshape(3, 3)
        g = self._mass * (rot.T @ self._gravity)  # the plank's weight, plank frame
        k = 0.0
        fz = g[2]
        p0z = self._zc
        # the plank's weight at its CoM
        k += (self._com[2] - p0z) * g[0] - self._com[0] * g[2]
        for i in range(2):
            r = self._sole_rot[i]
            f = -(r @ meas.foot_force[i])  # the foot's force on the plank
            mom = -(r @ meas.foot_moment[i])
            p = self._sole_pos[i]
            k += (p[2] - p0z) * f[0] - p[0] * f[2] + mom[1]
            fz += f[2]
        if abs(fz) < 1e-6:
            return self.last_contact
        return float((self._inertia_yy * tilt_accel - k) / fz)

    def _roller_position(self, meas: Measurement, angle: float, rate: float) -> float:
        t = float(meas.time)
        dt = t - self._last_time if self._last_time is not None else 0.0
        if self._rate_prev is not None and dt > 0:
            a = 1.0 - np.exp(-2 * np.pi * TILT_ACCEL_CUTOFF_HZ * dt)
            self._tilt_accel += a * ((rate - self._rate_prev) / dt - self._tilt_accel)
        self._rate_prev = rate
        sigma = self.contact_point(meas, self._tilt_accel)
        self.last_contact = sigma
        raw = (sigma - self._beta * angle - self._gamma) / self._alpha
        if self._x is None or dt <= 0:
            self._x = raw
        else:
            a = 1.0 - np.exp(-2 * np.pi * self._pos_cutoff * dt)
            self._x += a * (raw - self._x)
        self._last_time = t
        return float(self._x)
