"""On-line zero-offset recalibration (thesis §5.1.2).

A jig holds each foot at one of several known poses on the floor while the pelvis is
free in six dimensions.  At each jig pose the leg potentiometers (with drifted zero
offsets) and the pelvis accelerometer (gravity) are recorded.  The offsets are found by
minimising, over the offsets and one pelvis pose per jig pose, the weighted sum of the
squared differences between the feet's predicted and known poses and between the
predicted and observed gravity at the pelvis (``scipy.optimize.least_squares``).

The seesaw trials inject 0.02 rad on both ankle-roll encoders (§6.1.3); the result
reports the CoM error those offsets make in the feet's frame before and after.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import least_squares

from ipcontrol.calibration.result import CalibrationResult, ParameterGroup
from ipcontrol.calibration.rig import GRAVITY_M_S2, leg_chains
from ipcontrol.errors import InvalidValue
from ipcontrol.options import OptionGroup, option
from ipcontrol.world.world import World

POSITION_SIGMA_M = 5e-4
"""Weight of a foot-position residual: the jig's registration error [m]."""
ORIENTATION_SIGMA_RAD = 5e-4
"""Weight of a foot-orientation residual [rad]."""
OFFSET_TOLERANCE_RAD = 0.004
"""Bound on the recovered offset error held by the tests [rad]."""
COM_TOLERANCE_M = 0.003
"""Bound on the CoM error left after recalibration held by the tests [m]."""
WELL_DETERMINED_STD_RAD = 0.005
"""Offsets whose posterior standard deviation (from the fit's Jacobian, residuals in
units of their sigma) exceeds this are reported as weakly determined (not observable
to the tolerance) and left out of the group's error: with both feet held, the pitch
joints of a leg (hip pitch, knee, ankle pitch) trade against the free pelvis's fore-aft
position and height, and only the spread of the jig poses' pelvis heights separates
them [rad]."""


@dataclass(frozen=True)
class RecalibrationOptions(OptionGroup):
    """The drifted offsets, the jig and the sensors (§5.1.2)."""

    ankle_roll_offset_rad: float = option(0.02, "zero offset on both ankle-roll encoders (§6.1.3)", unit="rad")
    drift_rad: float = option(0.01, "std of the other leg encoders' zero-offset drift", unit="rad", lo=0, hi=0.2)
    jig_poses: int = option(12, "jig poses recorded", lo=2, hi=30)
    encoder_noise_rad: float = option(2e-4, "white noise on each potentiometer reading", unit="rad", lo=0)
    accel_noise_m_s2: float = option(
        0.002, "noise on each pelvis accelerometer axis, averaged over a pose's recording", unit="m/s²", lo=0
    )
    jig_error_m: float = option(5e-4, "registration error of a foot's position in the jig", unit="m", lo=0)
    jig_error_rad: float = option(2e-4, "registration error of a foot's yaw in the jig", unit="rad", lo=0)


def _rot_err(have: np.ndarray, want: np.ndarray) -> np.ndarray:
    qh, qw, out = np.zeros(4), np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(qh, have.ravel())
    mujoco.mju_mat2Quat(qw, want.ravel())
    mujoco.mju_subQuat(out, qw, qh)
    return out


class _Kinematics:
    """Pose-to-feet kinematics of ``world``'s robot (the floating base and the legs)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.model = world.model
        self.data = mujoco.MjData(self.model)
        self.chains = leg_chains(world)
        self.joints = tuple(j for c in self.chains.values() for j in c.joints)
        self.qadr = np.concatenate([c.qpos for c in self.chains.values()])
        self.dofs = np.concatenate([c.dofs for c in self.chains.values()])
        self.stance = world.stance_qpos()
        self.pelvis = int(world.root_body)
        root_joint = int(self.model.body_jntadr[self.pelvis])  # the floating base
        self.root_q = int(self.model.jnt_qposadr[root_joint])
        self.root_dof = int(self.model.jnt_dofadr[root_joint])

    def qpos(self, pelvis: np.ndarray, legs: np.ndarray) -> np.ndarray:
        """Stance coordinates with the pelvis at ``pelvis`` (position, rotation vector
        relative to the stance orientation) and the leg joints at ``legs``."""
        q = self.stance.copy()
        r = self.root_q
        q[r : r + 3] = self.stance[r : r + 3] + pelvis[:3]
        dq = np.zeros(self.model.nv)
        root_dof = self.root_dof
        dq[root_dof + 3 : root_dof + 6] = pelvis[3:]
        base = q.copy()
        mujoco.mj_integratePos(self.model, base, dq, 1.0)
        q[r + 3 : r + 7] = base[r + 3 : r + 7]
        q[self.qadr] = legs
        return q

    def feet(self, qpos: np.ndarray) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
        """Each sole site's (position, rotation) and the pelvis rotation, world frame."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)  # the Jacobians need cdof
        out = [(d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()) for s in self.world.sole_sites.values()]
        return out, d.xmat[self.pelvis].reshape(3, 3).copy()

    def solve_legs(self, pelvis: np.ndarray, targets: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Leg joint angles that put the soles at ``targets`` with the pelvis held at
        ``pelvis`` (damped Gauss-Newton from the stance)."""
        m, d = self.model, self.data
        legs = self.stance[self.qadr].copy()
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(50):
            feet, _ = self.feet(self.qpos(pelvis, legs))
            rows, res = [], []
            for (p, r), (tp, tr), sid in zip(feet, targets, self.world.sole_sites.values(), strict=True):
                mujoco.mj_jacSite(m, d, jp, jr, sid)
                rows += [jp[:, self.dofs].copy(), jr[:, self.dofs].copy()]
                res += [tp - p, r @ _rot_err(r, tr)]
            J, e = np.vstack(rows), np.concatenate(res)
            if np.max(np.abs(e)) < 1e-11:
                return legs
            legs = legs + J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(len(e)), e)
        raise InvalidValue("the feet cannot reach the jig pose")

    def com_in_feet(self, legs: np.ndarray) -> np.ndarray:
        """The CoM in the frame midway between the soles (the left sole's rotation) at
        the stance with these leg angles [m] (what a kinematic estimate of the CoM over
        the feet gives)."""
        d = self.data
        d.qpos[:] = self.qpos(np.zeros(6), legs)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        sites = list(self.world.sole_sites.values())
        mid = np.mean([d.site_xpos[s] for s in sites], axis=0)
        rot = d.site_xmat[sites[0]].reshape(3, 3)
        return rot.T @ (d.subtree_com[self.pelvis] - mid)


def jig_targets(kin: _Kinematics, k: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """The k-th jig pose: each sole flat on the floor, moved from its stance place by up
    to 6 cm and turned by up to 0.15 rad (the first pose is the stance)."""
    feet, _ = kin.feet(kin.stance)
    if k == 0:
        return feet
    out = []
    for p, r in feet:
        shift = np.array([*rng.uniform(-0.06, 0.06, 2), 0.0])
        yaw = rng.uniform(-0.15, 0.15)
        c, s = np.cos(yaw), np.sin(yaw)
        out.append((p + shift, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ r))
    return out


def recalibrate(world: World, opts: RecalibrationOptions | None = None, *, seed: int = 0) -> CalibrationResult:
    """Run §5.1.2 on ``world``'s robot (the ``stand`` world's floor): drifted leg
    offsets, ``jig_poses`` recordings, the fit.

    Raises:
        InvalidValue: a jig pose the legs cannot reach.
    """
    opts = opts or RecalibrationOptions()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 512]))
    kin = _Kinematics(world)
    nj = len(kin.joints)
    truth = opts.drift_rad * rng.standard_normal(nj)
    rolls = {legs["ankle_roll"] for legs in world.robot.legs.values()}
    ankle = np.array([j in rolls for j in kin.joints])
    truth[ankle] = opts.ankle_roll_offset_rad
    targets, readings, gravity, true_pelvis = [], [], [], []
    for k in range(opts.jig_poses):
        tgt = jig_targets(kin, k, rng)
        pelvis = np.concatenate([rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.1, 0.1, 3)])
        pelvis[2] = -rng.uniform(0.0, 0.12)  # the knees bent by different amounts
        legs = kin.solve_legs(pelvis, tgt)
        _, rp = kin.feet(kin.qpos(pelvis, legs))
        readings.append(legs + truth + opts.encoder_noise_rad * rng.standard_normal(nj))
        gravity.append(rp.T @ np.array([0.0, 0.0, GRAVITY_M_S2]) + opts.accel_noise_m_s2 * rng.standard_normal(3))
        known = []
        for p, r in tgt:
            yaw = opts.jig_error_rad * rng.standard_normal()
            c, s = np.cos(yaw), np.sin(yaw)
            rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            known.append((p + opts.jig_error_m * rng.standard_normal(3) * np.array([1, 1, 0]), rz @ r))
        targets.append(known)
        true_pelvis.append(pelvis)
    g_sigma = max(opts.accel_noise_m_s2, 1e-3)

    def residual(x: np.ndarray) -> np.ndarray:
        off = x[:nj]
        out = []
        for k in range(opts.jig_poses):
            feet, rp = kin.feet(kin.qpos(x[nj + 6 * k : nj + 6 * k + 6], readings[k] - off))
            for (p, r), (tp, tr) in zip(feet, targets[k], strict=True):
                out.append((p - tp) / POSITION_SIGMA_M)
                out.append(_rot_err(tr, r) / ORIENTATION_SIGMA_RAD)
            out.append((rp.T @ np.array([0.0, 0.0, GRAVITY_M_S2]) - gravity[k]) / g_sigma)
        out.append(1e-2 * off / 0.05)  # a weak pull to zero offsets
        return np.concatenate(out)

    x0 = np.zeros(nj + 6 * opts.jig_poses)
    sol = least_squares(residual, x0, method="trf", x_scale=0.01)
    fit = sol.x[:nj]
    jac = sol.jac[:-nj]
    # posterior standard deviations of the offsets (residuals are in units of their sigma)
    cov = np.linalg.pinv(jac.T @ jac)
    offset_std = np.sqrt(np.clip(np.diag(cov)[:nj], 0.0, None))
    observable = offset_std < WELL_DETERMINED_STD_RAD
    stance_legs = kin.stance[kin.qadr]
    com_true = kin.com_in_feet(stance_legs)
    com_before = kin.com_in_feet(stance_legs + truth)
    com_after = kin.com_in_feet(stance_legs + truth - fit)
    group = ParameterGroup("zero_offset", "rad", kin.joints, truth, fit, np.zeros(nj), observable, OFFSET_TOLERANCE_RAD)
    com_group = ParameterGroup(
        "com_in_feet",
        "m",
        ("x", "y", "z"),
        com_true,
        com_after,
        com_before,
        np.ones(3, dtype=bool),
        COM_TOLERANCE_M,
    )
    r0 = residual(x0)[:-nj]
    metrics = {
        "com_error_before_m": float(np.linalg.norm(com_before - com_true)),
        "com_error_after_m": float(np.linalg.norm(com_after - com_true)),
        "ankle_roll_offsets_rad": {j: float(truth[i]) for i, j in enumerate(kin.joints) if ankle[i]},
        "ankle_roll_recovered_rad": {j: float(fit[i]) for i, j in enumerate(kin.joints) if ankle[i]},
        "offset_posterior_std_rad": {j: float(offset_std[i]) for i, j in enumerate(kin.joints)},
        "weighted_rms_prior": float(np.sqrt(np.mean(r0**2))),
        "weighted_rms_fit": float(np.sqrt(np.mean(sol.fun[:-nj] ** 2))),
        "pelvis_pose_error_max": float(np.max(np.abs(sol.x[nj:].reshape(-1, 6) - np.array(true_pelvis)))),
    }
    table = {"joint_index": np.arange(nj, dtype=float), "true_rad": truth, "recovered_rad": fit}
    poses = {f"reading_{j}": np.array([r[i] for r in readings]) for i, j in enumerate(kin.joints)}
    poses.update({f"gravity_{a}": np.array([g[i] for g in gravity]) for i, a in enumerate("xyz")})
    return CalibrationResult(
        "recalibrate", "§5.1.2", (group, com_group), metrics, {"offsets": table, "jig_poses": poses}
    )
