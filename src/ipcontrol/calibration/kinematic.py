"""Initial kinematic calibration (thesis §5.1.1, Fig. 5.1).

The pelvis is fixed to a stand (:func:`~ipcontrol.calibration.rig.stand_rig`); each
leg's joints follow coprime sinusoids of at most 0.1 Hz; an accelerometer on the pelvis
and one on each foot record the specific force.  The potentiometers read
``raw = (θ − offset) / scale``; per joint the scale and the zero offset are fitted
(``scipy.optimize.least_squares``) so that the foot accelerometer's reading predicted
from the pelvis accelerometer's, ``R(θ)ᵀ a_pelvis`` with ``R`` the foot's rotation in
the pelvis frame from the joint angles ``θ = scale · raw + offset``, matches the one
observed.  The fit models gravity only: the joints' own accelerations (kept small by the
0.1 Hz limit) are part of the data's error.

Unobservable offsets: the accelerometers see gravity, so a rotation about the gravity
vector changes nothing they read.  The first joint of a leg whose axis stays along
gravity (the hip yaw on an upright stand) is unobservable: its column of the fit's
Jacobian vanishes.  The procedure finds such parameters from the singular values of the
Jacobian at the solution (:data:`OBSERVABILITY_RTOL`); a weak pull to the prior
(:data:`PRIOR_WEIGHT`) holds them there (scale 1, offset 0), and they are reported as
unobservable.  With the foot's accelerometer alone (``accelerometers="ends"``) the
offsets of parallel joints (hip pitch, knee, ankle pitch) are unobservable one by one
too: only their sum turns the foot.  Tilting the stand
(``stand_tilt_rad``) turns that axis away from gravity and makes them observable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from scipy.optimize import least_squares

from ipcontrol.calibration.result import CalibrationResult, ParameterGroup
from ipcontrol.calibration.rig import Rig, Trajectory, coprime_sinusoids, stand_rig
from ipcontrol.options import OptionGroup, option
from ipcontrol.sensors.calibration import LinearCalibration
from ipcontrol.world.world import World

OBSERVABILITY_RTOL = 1e-3
"""A parameter is unobservable when its share of the Jacobian's near-null directions
(singular values below this fraction of the largest) exceeds one half."""
PRIOR_WEIGHT = 1e-2
"""Weight of the pull of each parameter to its prior (keeps the unobservable ones
there; negligible against the data's residuals)."""
SCALE_TOLERANCE = 0.01
"""Bound on the recovered scale error (dimensionless) held by the tests."""
OFFSET_TOLERANCE_RAD = 0.006
"""Bound on the recovered zero-offset error [rad] held by the tests."""


@dataclass(frozen=True)
class KinematicOptions(OptionGroup):
    """The injected errors and the rig's recording (§5.1.1)."""

    scale_error: float = option(0.03, "std of the potentiometer scales about 1", lo=0, hi=0.3)
    offset_error_rad: float = option(0.05, "std of the potentiometer zero offsets", unit="rad", lo=0, hi=0.5)
    encoder_noise_rad: float = option(2e-4, "white noise on each potentiometer reading", unit="rad", lo=0)
    accel_noise_m_s2: float = option(0.02, "white noise on each accelerometer axis", unit="m/s²", lo=0)
    duration_s: float = option(300.0, "length of the recording", unit="s", gt=0)
    sample_hz: float = option(1.0, "accelerometer sampling rate", unit="Hz", gt=0)
    max_frequency_hz: float = option(0.1, "fastest sinusoid (§5.1.1: at most 0.1 Hz)", unit="Hz", gt=0, hi=0.1)
    stand_tilt_rad: float = option(0.0, "stand's tilt about the pelvis x axis", unit="rad", lo=-1, hi=1)
    accelerometers: str = option(
        "links", "links: one on every moving leg link; ends: the foot's only", choices=("links", "ends")
    )


@dataclass(frozen=True)
class LegRecording:
    """One leg's recording on the stand.

    Attributes:
        trajectory: the true joint trajectories.
        raw: potentiometer readings, (n, joints).
        pelvis_accel: pelvis accelerometer readings, pelvis frame, (n, 3) [m/s²].
        link_accel: each moving link's accelerometer readings, link frame,
            (links, n, 3) [m/s²]; the last is the foot's.
    """

    trajectory: Trajectory
    raw: np.ndarray
    pelvis_accel: np.ndarray
    link_accel: np.ndarray

    @property
    def foot_accel(self) -> np.ndarray:
        return self.link_accel[-1]


def record_leg(
    rig: Rig, side: str, truth: LinearCalibration, opts: KinematicOptions, rng: np.random.Generator
) -> LegRecording:
    """Drive one leg along coprime sinusoids on the stand and record its sensors
    (the accelerometers' readings are MuJoCo's, joint accelerations included)."""
    m = rig.model
    chain = rig.chains[side]
    ranges = np.array([m.jnt_range[m.joint(j).id] for j in chain.joints])
    traj = coprime_sinusoids(
        ranges,
        duration_s=opts.duration_s,
        sample_hz=opts.sample_hz,
        max_frequency_hz=opts.max_frequency_hz,
        phase_seed=int(rng.integers(2**31)),
    )
    data = mujoco.MjData(m)
    n = len(traj.time)
    ids = rig.link_accel[side]
    pel, links = np.zeros((n, 3)), np.zeros((len(ids), n, 3))
    pa = slice(int(m.sensor_adr[rig.pelvis_accel]), int(m.sensor_adr[rig.pelvis_accel]) + 3)
    las = [slice(int(m.sensor_adr[i]), int(m.sensor_adr[i]) + 3) for i in ids]
    for k in range(n):
        data.qpos[:] = 0.0
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0
        data.qpos[chain.qpos] = traj.q[k]
        data.qvel[chain.dofs] = traj.qd[k]
        data.qacc[chain.dofs] = traj.qdd[k]
        mujoco.mj_inverse(m, data)
        pel[k] = data.sensordata[pa]
        for i, sl in enumerate(las):
            links[i, k] = data.sensordata[sl]
    raw = truth.raw(traj.q) + opts.encoder_noise_rad * rng.standard_normal(traj.q.shape)
    pel += opts.accel_noise_m_s2 * rng.standard_normal(pel.shape)
    links += opts.accel_noise_m_s2 * rng.standard_normal(links.shape)
    return LegRecording(traj, raw, pel, links)


def predicted_link_accel(rig: Rig, side: str, angles: np.ndarray, pelvis_accel: np.ndarray) -> np.ndarray:
    """Each link accelerometer's reading predicted from the pelvis one's (gravity
    only): ``R_link(θ)ᵀ a_pelvis``, (links, n, 3) [m/s²]; the last is the foot's."""
    rots = rig.chains[side].link_rotations(angles)
    return np.stack([np.einsum("nji,nj->ni", rot, pelvis_accel) for rot in rots])


def fit_leg(
    rig: Rig, side: str, rec: LegRecording, accelerometers: str = "links"
) -> tuple[LinearCalibration, np.ndarray, dict[str, float]]:
    """Fit one leg's scales and offsets to a recording, from every link's
    accelerometer (``"links"``) or the foot's alone (``"ends"``).

    Returns:
        the fitted calibration, an observability mask over (scales, offsets), and the
        fit's RMS residual at the prior and at the fit [m/s²].
    """
    nj = rec.raw.shape[1]
    prior = np.concatenate([np.ones(nj), np.zeros(nj)])
    used = slice(None) if accelerometers == "links" else slice(-1, None)
    observed = rec.link_accel[used]
    stand = np.broadcast_to(rec.pelvis_accel.mean(axis=0), rec.pelvis_accel.shape)  # the stand does not move

    def residual(p: np.ndarray) -> np.ndarray:
        ang = p[:nj] * rec.raw + p[nj:]
        r = predicted_link_accel(rig, side, ang, stand)[used] - observed
        return np.concatenate([r.ravel(), PRIOR_WEIGHT * (p - prior)])

    sol = least_squares(residual, prior, method="lm", x_scale=np.concatenate([np.full(nj, 0.03), np.full(nj, 0.05)]))
    n_data = observed.size
    jac = sol.jac[:n_data] * np.concatenate([np.full(nj, 0.03), np.full(nj, 0.05)])  # per typical size
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    weak = vt[sv < OBSERVABILITY_RTOL * sv[0]]
    share = np.sum(weak**2, axis=0) if len(weak) else np.zeros(2 * nj)
    observable = share < 0.5
    p = sol.x  # the prior's pull holds the unobservable combinations at their prior
    r0 = residual(prior)[:n_data]
    r1 = residual(p)[:n_data]
    stats = {
        "rms_residual_prior_m_s2": float(np.sqrt(np.mean(r0**2))),
        "rms_residual_fit_m_s2": float(np.sqrt(np.mean(r1**2))),
    }
    return LinearCalibration(p[:nj], p[nj:]), observable, stats


def calibrate_kinematics(
    world: World, opts: KinematicOptions | None = None, *, seed: int = 0, rig: Rig | None = None
) -> CalibrationResult:
    """Run §5.1.1 on ``world``'s robot: record both legs on the stand with drawn
    potentiometer errors and fit each leg."""
    opts = opts or KinematicOptions()
    rig = rig or stand_rig(world, opts.stand_tilt_rad)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 511]))
    labels: list[str] = []
    true_s, true_o, fit_s, fit_o, obs = [], [], [], [], []
    metrics: dict[str, Any] = {}
    tables: dict[str, dict[str, np.ndarray]] = {}
    for side, chain in rig.chains.items():
        nj = len(chain.joints)
        truth = LinearCalibration.drawn(nj, opts.scale_error, opts.offset_error_rad, rng)
        rec = record_leg(rig, side, truth, opts, rng)
        fit, observable, stats = fit_leg(rig, side, rec, opts.accelerometers)
        labels += chain.joints
        true_s.append(truth.scale)
        true_o.append(truth.offset)
        fit_s.append(fit.scale)
        fit_o.append(fit.offset)
        obs.append(observable)
        metrics.update({f"{side}_{k}": v for k, v in stats.items()})
        pred = predicted_link_accel(rig, side, fit.value(rec.raw), rec.pelvis_accel)[-1]
        table = {"time_s": rec.trajectory.time}
        for i, j in enumerate(chain.joints):
            table[f"raw_{j}"] = rec.raw[:, i]
        for a, axis in enumerate("xyz"):
            table[f"pelvis_accel_{axis}"] = rec.pelvis_accel[:, a]
            table[f"foot_accel_{axis}"] = rec.foot_accel[:, a]
            table[f"foot_accel_predicted_{axis}"] = pred[:, a]
        tables[side] = table
    obs_scale = np.concatenate([o[: len(o) // 2] for o in obs])
    obs_offset = np.concatenate([o[len(o) // 2 :] for o in obs])
    n = len(labels)
    groups = (
        ParameterGroup(
            "scale",
            "1",
            tuple(labels),
            np.concatenate(true_s),
            np.concatenate(fit_s),
            np.ones(n),
            obs_scale,
            SCALE_TOLERANCE,
        ),
        ParameterGroup(
            "zero_offset",
            "rad",
            tuple(labels),
            np.concatenate(true_o),
            np.concatenate(fit_o),
            np.zeros(n),
            obs_offset,
            OFFSET_TOLERANCE_RAD,
        ),
    )
    metrics["stand_tilt_rad"] = opts.stand_tilt_rad
    metrics["accelerometers"] = opts.accelerometers
    return CalibrationResult("kinematic", "§5.1.1", groups, metrics, tables)
