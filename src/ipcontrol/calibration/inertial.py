"""Inertial identification (thesis §5.3, Fig. 5.3).

``τ = Y φ`` (:mod:`ipcontrol.calibration.regressor`) is solved for the link
parameters by SVD, changing only what the data determine: the update from the prior
(the CAD model) keeps the singular directions the data determine -- singular values
above :data:`SV_RTOL` of the largest and large enough that the readings' noise moves
the parameters along them by less than :data:`NOISE_FRACTION` of their typical size --
and leaves the rest at the prior.

1. **Stand** (fixed pelvis): both legs follow the §5.1 coprime sinusoids, once bare and
   once with a :data:`LOAD_KG` mass bolted at a known place on each foot.  The load
   cells read ``raw = (τ − offset) / scale``.  Fitted twice: with the scales and
   offsets as unknowns (``τ = scale · raw + offset``:
   ``Y φ − diag(raw) scale − offset = −Y_load φ_load``, linear in ``φ``, the scales and
   the offsets; the known load fixes the scale that ``φ`` alone would trade against),
   and with them fixed to the per-joint calibration of §5.2.1.
2. **Standing**: the robot free on its feet moves through static postures, the joint
   load cells and the feet's wrenches recorded, with a constant umbilical force at the
   pelvis as three more unknowns.  Static data determine masses and first moments
   only (inertias stay at the prior).

The prior is the CAD model with the link masses perturbed as in §6.3 item (c)
(:func:`ipcontrol.world.model_errors.draw_model_errors`), the truth is the world's
model; the result is recovered vs true on the identifiable subspace.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ipcontrol.calibration.kinematic import KinematicOptions
from ipcontrol.calibration.regressor import (
    PARAMS_PER_BODY,
    body_parameters,
    known_forces,
    point_mass_parameters,
    regressor,
    set_body_parameters,
)
from ipcontrol.calibration.result import CalibrationResult, ParameterGroup
from ipcontrol.calibration.rig import Rig, coprime_sinusoids, stand_rig
from ipcontrol.options import OptionGroup, option
from ipcontrol.sensors.calibration import LinearCalibration
from ipcontrol.world.model_errors import draw_model_errors
from ipcontrol.world.world import World

LOAD_KG = 5.76
"""The mass bolted to each leg's end (§5.3) [kg]."""
LOAD_POSITION_M = np.array([0.05, 0.0, -0.04])
"""Where the load sits, foot frame [m]."""
SV_RTOL = 1e-3
"""Singular values below this fraction of the largest are set to zero (their
directions keep the prior)."""
NOISE_FRACTION = 0.05
"""A singular direction is kept when the noise of the readings moves the (scaled)
parameters along it by less than this: ``noise / σ < NOISE_FRACTION``."""
SUBSPACE_TOLERANCE = 0.5
"""Bound held by the tests: the identified parameters' error on the identifiable
subspace, as a fraction of the prior's error there (the noise floor: each kept direction
is known to :data:`NOISE_FRACTION` of its parameters' size)."""
UMBILICAL_TOLERANCE_N = 2.0
"""Bound held by the tests on the recovered umbilical force's error [N]."""
LOADED_RMS_NM = 5.0
"""Joints whose RMS torque on the stand exceeds this [N·m] are the ones whose load-cell
scale the fit with scales can see (the others carry little more than noise)."""
PRIOR_SPREAD = 0.25
"""The link parameters' columns are scaled by their prior sizes (:func:`_col_scale`),
which the §6.3 (c) mass error spreads by this fraction; the load cells' scale and offset
columns of the fit with scales are scaled alike, by their prior spread over this
fraction, so that the truncation asks every parameter for the same precision relative
to its prior uncertainty."""
SCALES_TOLERANCE = 0.03
"""Bound held by the tests on the fit with scales: the recovered scale error of the
loaded joints (:data:`LOADED_RMS_NM`; the others are reported as not determined).
Their offsets are reported (``fitted_offsets_error_nm_loaded_joints``), not bounded:
they trade against the link parameters the truncation leaves at the prior."""
COM_TOLERANCE_M = 0.005
"""Bound held by the tests on the whole-body CoM's horizontal error at the stance [m]
(its height is weakly determined by static postures: they tilt the body little)."""


@dataclass(frozen=True)
class InertialOptions(OptionGroup):
    """The prior, the sensors and the recordings (§5.3)."""

    mass_error: float = option(0.25, "the prior's link masses: uniform factors within ±this (§6.3 c)", lo=0, hi=0.9)
    torque_scale_error: float = option(0.05, "std of the load cells' scales about 1", lo=0, hi=0.5)
    torque_offset_nm: float = option(3.0, "std of the load cells' zero offsets", unit="N·m", lo=0)
    torque_noise_nm: float = option(0.5, "white noise on each load-cell reading", unit="N·m", lo=0)
    wrench_noise: float = option(2.0, "white noise on each foot wrench component", unit="N, N·m", lo=0)
    duration_s: float = option(120.0, "each stand recording's length", unit="s", gt=0)
    sample_hz: float = option(2.0, "stand sampling rate", unit="Hz", gt=0)
    postures: int = option(100, "standing postures", lo=4)
    umbilical_n: float = option(40.0, "the umbilical's constant lateral force at the pelvis (§6.1.3)", unit="N")


def _truncated_update(
    Y: np.ndarray, rhs: np.ndarray, x0: np.ndarray, col_scale: np.ndarray, noise: float
) -> tuple[np.ndarray, np.ndarray]:
    """``x`` minimising ``|Y x − rhs|`` changed from ``x0`` only along the singular
    directions above :data:`SV_RTOL` (columns scaled by ``col_scale``); also returns
    the kept right singular vectors in ``x``'s coordinates (rows)."""
    A = Y * col_scale
    u, sv, vt = np.linalg.svd(A, full_matrices=False)
    keep = (sv > SV_RTOL * sv[0]) & (sv > noise / NOISE_FRACTION)
    r = rhs - Y @ x0
    dz = vt[keep].T @ ((u[:, keep].T @ r) / sv[keep])
    basis = vt[keep] / col_scale  # directions in parameter space (rows, not normalised)
    return x0 + col_scale * dz, basis


def _subspace_error(basis: np.ndarray, scale: np.ndarray, est: np.ndarray, true: np.ndarray) -> float:
    """Norm of the (scaled) error projected on the kept directions."""
    q, _ = np.linalg.qr((basis * scale).T)
    return float(np.linalg.norm(q.T @ ((est - true) / scale)))


def _col_scale(phi_prior: np.ndarray) -> np.ndarray:
    """Each parameter's typical size: the prior's mass of its body times a first moment
    arm of 0.1 m and an inertia arm of (0.1 m)², so that the minimum-norm update spreads
    a correction over the bodies in proportion to their masses."""
    mass = np.repeat(np.abs(phi_prior[::PARAMS_PER_BODY]), PARAMS_PER_BODY)
    per = np.array([1.0, 0.1, 0.1, 0.1, 0.01, 0.0025, 0.0025, 0.01, 0.0025, 0.01])
    return mass * np.tile(per, len(phi_prior) // PARAMS_PER_BODY)


def identify_inertia(
    world: World,
    opts: InertialOptions | None = None,
    *,
    seed: int = 0,
    torque_sensors: tuple[LinearCalibration, LinearCalibration] | None = None,
    rig: Rig | None = None,
) -> CalibrationResult:
    """Run §5.3 on ``world``'s robot (see the module's description).

    Args:
        torque_sensors: the leg load cells' true calibration and the one the per-joint
            procedure (§5.2.1) identified for them, in the legs' joint order (the fit
            with fixed scales uses the second); default: the truth drawn from
            ``opts`` and a per-joint calibration off it by 0.3 % and 0.05 N·m (std).
    """
    opts = opts or InertialOptions()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 53]))
    rig = rig or stand_rig(world)
    truth_model = rig.model
    prior_world = draw_model_errors(world, seed=seed, mass_error=opts.mass_error).perturbed(world)
    prior_rig = stand_rig(prior_world)
    pm = prior_rig.model
    chains = list(rig.chains.values())
    rig_root = int(truth_model.body(world.model.body(world.root_body).name).id)
    leg_bodies = sorted({b for c in chains for b in _chain_bodies(truth_model, c.foot_body, rig_root)})
    dofs = np.concatenate([c.dofs for c in chains])
    nj = len(dofs)
    sensors = LinearCalibration.drawn(nj, opts.torque_scale_error, opts.torque_offset_nm, rng)
    torque_calibration = LinearCalibration(
        sensors.scale * (1 + 0.003 * rng.standard_normal(nj)), sensors.offset + 0.05 * rng.standard_normal(nj)
    )
    if torque_sensors is not None:
        sensors, torque_calibration = torque_sensors
    phi_true = body_parameters(truth_model, leg_bodies)
    phi_prior = body_parameters(pm, leg_bodies)
    feet = [c.foot_body for c in chains]
    phi_load = point_mass_parameters(LOAD_KG, LOAD_POSITION_M)

    # ---- stand: bare and loaded recordings
    ranges = np.array([truth_model.jnt_range[truth_model.joint(j).id] for c in chains for j in c.joints])
    rows_Y, rows_load, rows_raw, rows_tau = [], [], [], []
    d = mujoco.MjData(truth_model)
    for with_load in (False, True):
        traj = coprime_sinusoids(
            ranges[: len(chains[0].joints)],
            duration_s=opts.duration_s,
            sample_hz=opts.sample_hz,
            max_frequency_hz=KinematicOptions().max_frequency_hz,
            phase_seed=int(rng.integers(2**31)),
        )
        for k in range(len(traj.time)):
            q, v, a = np.zeros(truth_model.nq), np.zeros(truth_model.nv), np.zeros(truth_model.nv)
            for c in chains:
                q[c.qpos], v[c.dofs], a[c.dofs] = traj.q[k], traj.qd[k], traj.qdd[k]
            Y = regressor(truth_model, d, leg_bodies, q, v, a)
            Yl = sum((regressor(truth_model, d, [f], q, v, a) @ phi_load for f in feet), np.zeros(truth_model.nv))
            tau = Y @ phi_true + known_forces(truth_model, v, a) + (Yl if with_load else 0.0)
            raw = sensors.raw(tau[dofs]) + opts.torque_noise_nm * rng.standard_normal(nj)
            rows_Y.append(Y[dofs])
            rows_load.append(
                (Yl if with_load else np.zeros(truth_model.nv))[dofs] + known_forces(truth_model, v, a)[dofs]
            )
            rows_raw.append(raw)
            rows_tau.append(tau[dofs])
    Ys, known, raws = np.vstack(rows_Y), np.concatenate(rows_load), np.vstack(rows_raw)
    n_samples = len(rows_raw)
    nphi = len(phi_true)
    scale = _col_scale(phi_prior)
    # fit A: load-cell scales and offsets unknown: Y φ − diag(raw) scale − offset = −known
    Ks = np.zeros((n_samples * nj, nj))
    Bs = np.zeros((n_samples * nj, nj))
    for s in range(n_samples):
        Ks[s * nj : (s + 1) * nj] = -np.diag(raws[s])
        Bs[s * nj : (s + 1) * nj] = -np.eye(nj)
    A = np.hstack([Ys, Ks, Bs])
    x0 = np.concatenate([phi_prior, np.ones(nj), np.zeros(nj)])
    cells_scale = np.concatenate([np.full(nj, opts.torque_scale_error), np.full(nj, opts.torque_offset_nm)])
    xa, _basis_a = _truncated_update(
        A, -known, x0, np.concatenate([scale, cells_scale / PRIOR_SPREAD]), opts.torque_noise_nm
    )
    phi_a, scale_a, offset_a = xa[:nphi], xa[nphi : nphi + nj], xa[nphi + nj :]
    loaded_joints = np.sqrt(np.mean(np.array(rows_tau) ** 2, axis=0)) > LOADED_RMS_NM
    # fit B: scales fixed to the per-joint calibration
    tau_meas = torque_calibration.value(raws).ravel()
    phi_b, basis_b = _truncated_update(Ys, tau_meas - known, phi_prior, scale, opts.torque_noise_nm)
    err_b = _subspace_error(basis_b, scale, phi_b, phi_true)
    err_prior_b = _subspace_error(basis_b, scale, phi_prior, phi_true)
    pred = (Ys @ phi_b + known).reshape(n_samples, nj)
    meas = tau_meas.reshape(n_samples, nj)

    # ---- standing: static postures, umbilical unknown
    identified_legs = {
        truth_model.body(b).name: phi_b[PARAMS_PER_BODY * i : PARAMS_PER_BODY * (i + 1)]
        for i, b in enumerate(leg_bodies)
    }
    # every other joint's load cell: drawn, and calibrated to the per-joint procedure's accuracy
    act_names = list(world.actuated_joints)
    leg_index = [act_names.index(j) for c in chains for j in c.joints]
    na = len(act_names)
    all_truth = LinearCalibration.drawn(na, opts.torque_scale_error, opts.torque_offset_nm, rng)
    s_t, o_t = all_truth.scale.copy(), all_truth.offset.copy()
    s_t[leg_index], o_t[leg_index] = sensors.scale, sensors.offset
    s_c, o_c = s_t * (1 + 0.003 * rng.standard_normal(na)), o_t + 0.05 * rng.standard_normal(na)
    s_c[leg_index], o_c[leg_index] = torque_calibration.scale, torque_calibration.offset
    stand = _standing(
        world,
        prior_world,
        opts,
        rng,
        LinearCalibration(s_c, o_c),
        LinearCalibration(s_t, o_t),
        identified_legs,
    )

    mass_idx = np.arange(0, nphi, PARAMS_PER_BODY)
    joint_names = tuple(j for c in chains for j in c.joints)
    groups = (
        ParameterGroup(
            "stand_subspace_error",
            "fraction of prior error",
            ("identifiable subspace",),
            np.zeros(1),
            np.array([err_b / err_prior_b]),
            np.ones(1),
            np.ones(1, dtype=bool),
            SUBSPACE_TOLERANCE,
        ),
        ParameterGroup(
            "stand_torque_scale",
            "1",
            joint_names,
            sensors.scale,
            scale_a,
            np.ones(nj),
            loaded_joints,
            SCALES_TOLERANCE,
        ),
        *stand["groups"],
    )
    metrics = {
        "load_kg": LOAD_KG,
        "leg_masses_kg": {
            truth_model.body(b).name: {
                "true": float(phi_true[i]),
                "prior": float(phi_prior[i]),
                "stand": float(phi_b[i]),
            }
            for b, i in zip(leg_bodies, mass_idx, strict=True)
        },
        "stand_samples": n_samples,
        "stand_identifiable_rank": len(basis_b),
        "stand_parameters": nphi,
        "stand_subspace_error": err_b,
        "stand_subspace_error_prior": err_prior_b,
        "stand_subspace_error_with_scales": _subspace_error(basis_b, scale, phi_a, phi_true),
        "torque_fit_rms_nm": float(np.sqrt(np.mean((pred - meas) ** 2))),
        "torque_fit_rms_prior_nm": float(
            np.sqrt(np.mean(((Ys @ phi_prior + known).reshape(n_samples, nj) - meas) ** 2))
        ),
        "fitted_offsets_error_nm": float(np.max(np.abs(offset_a - sensors.offset))),
        "fitted_offsets_error_nm_loaded_joints": float(np.max(np.abs(offset_a - sensors.offset)[loaded_joints])),
        "offsets_error_nm_prior_loaded_joints": float(np.max(np.abs(sensors.offset)[loaded_joints])),
        "fitted_scales_error": float(np.max(np.abs(scale_a - sensors.scale))),
        "fitted_scales_error_loaded_joints": float(np.max(np.abs(scale_a - sensors.scale)[loaded_joints])),
        "loaded_joints": [j for j, on in zip(joint_names, loaded_joints, strict=True) if on],
        "fitted_scales": {j: float(x) for j, x in zip(joint_names, scale_a, strict=True)},
        **stand["metrics"],
        "identified_model": {"bodies": stand["bodies"]},
    }
    left = world.robot.legs["left"]
    hp = [joint_names.index(left[role]) for role in ("hip_pitch", "knee") if left.get(role) in joint_names]
    table = {"sample": np.arange(n_samples, dtype=float)}
    for i in hp:
        table[f"measured_{joint_names[i]}"] = meas[:, i]
        table[f"predicted_{joint_names[i]}"] = pred[:, i]
    return CalibrationResult("inertial", "§5.3", groups, metrics, {"torque_fit": table, "standing": stand["table"]})


def _chain_bodies(model: mujoco.MjModel, foot: int, pelvis: int) -> list[int]:
    """The bodies from the pelvis's (id ``pelvis``) child to the end of the leg (foot and
    what is welded below it)."""
    out = []
    b = foot
    while b != pelvis and b > 0:
        out.append(b)
        b = int(model.body_parentid[b])
    below = [c for c in range(model.nbody) if model.body_parentid[c] == foot and model.body_jntnum[c] == 0]
    return out + below


def whole_body_com(world: World, bodies: list[int], phi: np.ndarray) -> np.ndarray:
    """The humanoid's CoM at the stance [m], world frame, with ``bodies`` given ``φ``
    (summed over the bodies' own masses: MuJoCo's ``subtree_com`` divides by the subtree
    masses computed when the model was compiled)."""
    w = world.instance()
    set_body_parameters(w.model, bodies, phi)
    d = w.new_data()
    mass = w.model.body_mass[bodies]
    return (mass @ d.xipos[bodies]) / mass.sum()


def _standing(
    world: World,
    prior_world: World,
    opts: InertialOptions,
    rng: np.random.Generator,
    calib: LinearCalibration,
    sensors_truth: LinearCalibration,
    identified_legs: dict[str, np.ndarray],
) -> dict[str, Any]:
    """The standing postures: static equilibrium with two feet and the umbilical."""
    from ipcontrol.calibration.recalibrate import _Kinematics

    m = world.model
    pm = prior_world.model
    kin = _Kinematics(world)
    bodies = [b for b in range(1, m.nbody) if m.body_rootid[b] == world.root_body]
    phi_true = body_parameters(m, bodies)
    phi_prior = body_parameters(pm, bodies)
    # the legs' parameters start from the stand's identification
    for i, b in enumerate(bodies):
        if m.body(b).name in identified_legs:
            phi_prior[PARAMS_PER_BODY * i : PARAMS_PER_BODY * (i + 1)] = identified_legs[m.body(b).name]
    phi_cad = body_parameters(pm, bodies)
    nphi = len(phi_true)
    d = mujoco.MjData(m)
    act = np.asarray(world.actuated_dofs)
    act_q = np.asarray(world.actuated_qpos)
    nv = m.nv
    umb = np.array([opts.umbilical_n, 0.0, 0.0])
    pelvis = world.root_body
    feet_targets, _ = kin.feet(kin.stance)
    rows, rhs = [], []
    jp, jr = np.zeros((3, nv)), np.zeros((3, nv))
    stance = world.stance_qpos()
    leg_q = set(kin.qadr.tolist())
    for _ in range(opts.postures):
        pel = np.concatenate([rng.uniform(-0.04, 0.04, 2), [-rng.uniform(0, 0.08)], rng.uniform(-0.08, 0.08, 3)])
        legs = kin.solve_legs(pel, feet_targets)
        q = kin.qpos(pel, legs)
        for adr in act_q:
            if int(adr) not in leg_q:
                lo, hi = m.jnt_range[next(j for j in range(m.njnt) if m.jnt_qposadr[j] == adr)]
                q[adr] = np.clip(stance[adr] + rng.uniform(-0.4, 0.4), lo, hi)
        zero = np.zeros(nv)
        Y = regressor(m, d, bodies, q, zero, zero)
        mujoco.mj_comPos(m, d)
        sole_jacs = []
        for sid in world.sole_sites.values():
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            sole_jacs.append(np.vstack([jp, jr]).copy())
        Jc = np.vstack(sole_jacs)  # (12, nv): world-frame wrench at each sole site
        mujoco.mj_jacBody(m, d, jp, jr, pelvis)
        Ju = jp.copy()
        G = Y @ phi_true
        base = np.setdiff1d(np.arange(nv), act)
        # contact wrenches balancing the base (minimum norm), then the joint torques
        need = G[base] - Ju[:, base].T @ umb
        w, *_ = np.linalg.lstsq(Jc[:, base].T, need, rcond=None)
        tau = G - Jc.T @ w - Ju.T @ umb
        raw = sensors_truth.raw(tau[act]) + opts.torque_noise_nm * rng.standard_normal(len(act))
        w_meas = w + opts.wrench_noise * rng.standard_normal(12)
        tau_meas = np.zeros(nv)
        tau_meas[act] = calib.value(raw)
        # Y φ − Juᵀ f_u = τ_meas + Jcᵀ w_meas (all rows; the base has no actuator)
        rows.append(np.hstack([Y, -Ju[:2].T]))  # a vertical umbilical force is the weight's twin
        rhs.append(tau_meas + Jc.T @ w_meas)
    A, rhs_all = np.vstack(rows), np.concatenate(rhs)
    scale = np.concatenate([_col_scale(phi_prior), np.full(2, 10.0)])
    x0 = np.concatenate([phi_prior, np.zeros(2)])
    x, basis = _truncated_update(A, rhs_all, x0, scale, max(opts.torque_noise_nm, opts.wrench_noise))
    phi_hat, f_hat = x[:nphi], x[nphi:]
    phi_t = np.concatenate([phi_true, umb[:2]])
    err = _subspace_error(basis, scale, x, phi_t)
    err_prior = _subspace_error(basis, scale, x0, phi_t)
    mass_idx = np.arange(0, nphi, PARAMS_PER_BODY)
    total_true, total_hat, total_prior = phi_true[mass_idx].sum(), phi_hat[mass_idx].sum(), phi_cad[mass_idx].sum()
    groups: tuple[ParameterGroup, ...] = (
        ParameterGroup(
            "umbilical_force",
            "N",
            ("x", "y"),
            umb[:2],
            f_hat,
            np.zeros(2),
            np.ones(2, dtype=bool),
            UMBILICAL_TOLERANCE_N,
        ),
        ParameterGroup(
            "total_mass",
            "kg",
            ("humanoid",),
            np.array([total_true]),
            np.array([total_hat]),
            np.array([total_prior]),
            np.ones(1, dtype=bool),
            0.5,
        ),
        ParameterGroup(
            "standing_subspace_error",
            "fraction of prior error",
            ("identifiable subspace",),
            np.zeros(1),
            np.array([err / err_prior]),
            np.ones(1),
            np.ones(1, dtype=bool),
            SUBSPACE_TOLERANCE,
        ),
    )
    set_body_parameters(pm, bodies, phi_hat)  # the prior world becomes the identified model
    bodies_out = {
        pm.body(b).name: {
            "mass": float(pm.body_mass[b]),
            "ipos": pm.body_ipos[b].tolist(),
            "inertia": pm.body_inertia[b].tolist(),
            "iquat": pm.body_iquat[b].tolist(),
            "mass_true": float(phi_true[PARAMS_PER_BODY * i]),
            "mass_prior": float(phi_cad[PARAMS_PER_BODY * i]),
        }
        for i, b in enumerate(bodies)
    }
    com = {}
    for label, phi in (("true", phi_true), ("prior", phi_cad), ("identified", phi_hat)):
        com[label] = whole_body_com(world, bodies, phi)
    groups = (
        *groups,
        ParameterGroup(
            "com_horizontal",
            "m",
            ("x", "y"),
            com["true"][:2],
            com["identified"][:2],
            com["prior"][:2],
            np.ones(2, dtype=bool),
            COM_TOLERANCE_M,
        ),
    )
    table = {
        "body": np.arange(len(bodies), dtype=float),
        "mass_true_kg": phi_true[mass_idx],
        "mass_prior_kg": phi_cad[mass_idx],
        "mass_identified_kg": phi_hat[mass_idx],
    }
    metrics = {
        "standing_rank": len(basis),
        "standing_parameters": len(x),
        "umbilical_recovered_n": f_hat.tolist(),
        "umbilical_true_n": umb.tolist(),
        "standing_subspace_error": err,
        "standing_subspace_error_prior": err_prior,
        "com_error_prior_m": float(np.linalg.norm(com["prior"] - com["true"])),
        "com_error_identified_m": float(np.linalg.norm(com["identified"] - com["true"])),
        "com_height_error_prior_m": float(abs(com["prior"][2] - com["true"][2])),
        "com_height_error_identified_m": float(abs(com["identified"][2] - com["true"][2])),
        "mass_error_prior_mean_abs_rel": float(np.mean(np.abs(phi_cad[mass_idx] / phi_true[mass_idx] - 1))),
        "mass_error_identified_mean_abs_rel": float(np.mean(np.abs(phi_hat[mass_idx] / phi_true[mass_idx] - 1))),
    }
    return {"groups": groups, "metrics": metrics, "bodies": bodies_out, "table": table}
