"""Joint load-cell calibration (thesis §5.2.1, Fig. 5.2).

On the fixed-pelvis stand the robot holds a pose with an integral controller while a
hand-held force gauge pulls on a filament tied to a known point of the leg (for the
ankles a board clamped to the foot gives the lever arm).  Four pulls of different
magnitude per joint; the load cell's raw readings are regressed (least squares) on the
torques the model predicts, ``τ = G(q) − Jᵀ f`` with ``f`` the gauge's force along the
filament's nominal direction, giving each cell's scale and zero offset.

The filament is why the pull's direction is known well (Fig. 5.2): a gauge held
``e`` off its nominal place turns a filament of length ``L`` by about ``e / L``, so the
torque arm's error shrinks with ``L`` (``filament_length_m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ipcontrol.calibration.result import CalibrationResult, ParameterGroup
from ipcontrol.calibration.rig import Rig, stand_rig
from ipcontrol.options import OptionGroup, option
from ipcontrol.sensors.calibration import LinearCalibration
from ipcontrol.world.world import World

SCALE_TOLERANCE = 0.01
"""Bound on the recovered scale error held by the tests (dimensionless)."""
OFFSET_TOLERANCE_NM = 0.5
"""Bound on the recovered offset error held by the tests [N·m]."""
BOARD_LENGTH_M = 0.3
"""The board clamped to the foot: the filament is tied to whichever of its points (this
far in front of, or to either side of, the foot's origin) gives the joint the longest
lever arm [m]."""
BOARD_POINTS = np.array([[BOARD_LENGTH_M, 0.0, -0.05], [0.0, BOARD_LENGTH_M, -0.05], [0.0, -BOARD_LENGTH_M, -0.05]])
"""The board's attachment points, foot frame [m]."""


@dataclass(frozen=True)
class JointLoadOptions(OptionGroup):
    """The injected load-cell errors and the pulls (§5.2.1)."""

    scale_error: float = option(0.05, "std of the load cells' scales about 1", lo=0, hi=0.5)
    offset_error_nm: float = option(3.0, "std of the load cells' zero offsets", unit="N·m", lo=0)
    noise_nm: float = option(0.5, "white noise on each load-cell sample (1 kHz, averaged)", unit="N·m", lo=0)
    forces_n: tuple[float, ...] = option((20.0, 40.0, 60.0, 80.0), "the four pulls", unit="N")
    filament_length_m: float = option(1.0, "length of the filament", unit="m", gt=0)
    gauge_position_error_m: float = option(0.02, "std of the gauge's placement error", unit="m", lo=0)
    hold_s: float = option(1.0, "time each pull is held before the readings are averaged", unit="s", gt=0.1)


class _HoldController:
    """Gravity compensation at the held pose + PD + integral action on joint angles."""

    def __init__(self, model: mujoco.MjModel, q_hold: np.ndarray) -> None:
        self.q = q_hold.copy()
        d = mujoco.MjData(model)
        d.qpos[:] = q_hold
        mujoco.mj_forward(model, d)
        self.gravity = d.qfrc_bias.copy()
        self.kp, self.kd, self.ki = 3000.0, 60.0, 15000.0
        self.integral = np.zeros(model.nv)

    def __call__(self, data: mujoco.MjData, dt: float) -> np.ndarray:
        err = self.q - data.qpos
        self.integral += err * dt
        return self.gravity + self.kp * err - self.kd * data.qvel + self.ki * self.integral


def _stream(seed: int) -> np.random.Generator:
    """The joint-load rig's draws for the robot of ``seed``: the cells' truth first
    (:func:`joint_cells_truth`), then the pulls."""
    return np.random.default_rng(np.random.SeedSequence([seed, 521]))


def joint_cells_truth(n: int, opts: JointLoadOptions, seed: int) -> LinearCalibration:
    """The true calibration of the ``n`` leg load cells of the robot of ``seed`` (in the
    legs' chain order, :func:`~ipcontrol.calibration.rig.leg_chains`): what
    :func:`calibrate_joint_load` recovers, and what a trial's cells carry
    (:mod:`ipcontrol.calibration.sensor_loop`)."""
    return LinearCalibration.drawn(n, opts.scale_error, opts.offset_error_nm, _stream(seed))


def hold_pose(rig: Rig) -> np.ndarray:
    """The pose held on the stand: hips and knees a little bent (half-way to the middle
    of their range), the rest at the middle of their ranges' overlap with zero."""
    m = rig.model
    q = np.zeros(m.nq)
    for chain in rig.chains.values():
        for name, adr in zip(chain.joints, chain.qpos, strict=True):
            lo, hi = m.jnt_range[m.joint(name).id]
            q[adr] = np.clip(0.25 * (lo + hi), lo, hi)
    return q


def calibrate_joint_load(
    world: World, opts: JointLoadOptions | None = None, *, seed: int = 0, rig: Rig | None = None
) -> CalibrationResult:
    """Run §5.2.1 for every leg joint of ``world``'s robot on the stand."""
    opts = opts or JointLoadOptions()
    rig = rig or stand_rig(world)
    m = rig.model
    rng = _stream(seed)
    joints = [j for c in rig.chains.values() for j in c.joints]
    dofs = np.concatenate([c.dofs for c in rig.chains.values()])
    feet = [c.foot_body for c in rig.chains.values() for _ in c.joints]
    truth = LinearCalibration.drawn(len(joints), opts.scale_error, opts.offset_error_nm, rng)  # = joint_cells_truth
    q_hold = hold_pose(rig)
    dt = float(m.opt.timestep)
    steps = round(opts.hold_s / dt)
    avg = max(1, steps // 3)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    raw_all, pred_all, arm_err = [], [], []
    fit_s, fit_o = np.zeros(len(joints)), np.zeros(len(joints))
    for i, (joint, dof, foot) in enumerate(zip(joints, dofs, feet, strict=True)):
        d = mujoco.MjData(m)
        d.qpos[:] = q_hold
        mujoco.mj_forward(m, d)
        ctrl = _HoldController(m, q_hold)
        jid = m.joint(joint).id
        axis = d.xaxis[jid].copy()
        points = d.xpos[foot] + BOARD_POINTS @ d.xmat[foot].reshape(3, 3).T
        arms = points - d.xanchor[jid]
        best = int(np.argmax(np.linalg.norm(np.cross(axis, arms), axis=1)))
        point, arm = points[best], arms[best]
        nominal = np.cross(axis, arm)
        nominal /= np.linalg.norm(nominal)
        mujoco.mj_jac(m, d, jp, jr, point, foot)
        raws, preds = [], []
        for force in (0.0, *opts.forces_n):
            # the gauge placed off its nominal place turns the filament
            miss = opts.gauge_position_error_m * rng.standard_normal(3)
            miss -= nominal * (miss @ nominal)
            actual = nominal * opts.filament_length_m + miss
            actual /= np.linalg.norm(actual)
            d.xfrc_applied[:] = 0.0
            d.xfrc_applied[foot, :3] = force * actual
            d.xfrc_applied[foot, 3:] = np.cross(point - d.xipos[foot], force * actual)
            acc = np.zeros(m.nv)
            for k in range(steps):
                d.ctrl[:] = 0.0
                d.qfrc_applied[:] = ctrl(d, dt)
                mujoco.mj_step(m, d)
                if k >= steps - avg:
                    acc += d.qfrc_applied
            tau_act = acc / avg
            noise = opts.noise_nm / np.sqrt(avg * dt * 1000.0) * rng.standard_normal()  # 1 kHz samples averaged
            raw = (tau_act[dof] - truth.offset[i]) / truth.scale[i] + noise
            predicted = ctrl.gravity[dof] - (jp.T @ (force * nominal))[dof]
            if force > 0:  # the four pulls (the unloaded hold is kept for the record)
                raws.append(raw)
                preds.append(predicted)
            arm_err.append(float(np.linalg.norm(actual - nominal)))
        A = np.column_stack([raws, np.ones(len(raws))])
        (fit_s[i], fit_o[i]), *_ = np.linalg.lstsq(A, np.array(preds), rcond=None)
        raw_all.append(raws)
        pred_all.append(preds)
    n = len(joints)
    groups = (
        ParameterGroup(
            "torque_scale", "1", tuple(joints), truth.scale, fit_s, np.ones(n), np.ones(n, bool), SCALE_TOLERANCE
        ),
        ParameterGroup(
            "torque_offset",
            "N·m",
            tuple(joints),
            truth.offset,
            fit_o,
            np.zeros(n),
            np.ones(n, bool),
            OFFSET_TOLERANCE_NM,
        ),
    )
    metrics = {
        "filament_length_m": opts.filament_length_m,
        "direction_error_rad_mean": float(np.mean(arm_err)),
        "forces_n": list(opts.forces_n),
    }
    data = {
        "pulls": {
            "joint_index": np.repeat(np.arange(n, dtype=float), len(opts.forces_n)),
            "force_n": np.tile(np.array(opts.forces_n, dtype=float), n),
            "raw": np.concatenate(raw_all),
            "model_torque_nm": np.concatenate(pred_all),
        }
    }
    return CalibrationResult("joint-load", "§5.2.1", groups, metrics, data)


def fitted_calibration(result: CalibrationResult) -> LinearCalibration:
    """The load cells' calibration a :func:`calibrate_joint_load` result identified."""
    return LinearCalibration(result.group("torque_scale").recovered, result.group("torque_offset").recovered)
