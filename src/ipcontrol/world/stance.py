"""Stance poses: joint angles that put both soles flat at a chosen spacing.

The stance is parameterised by the knee bend and the foot spacing; the hip and ankle
roll angles that produce the spacing are found by bisection on the forward
kinematics of the shipped humanoid, and the pelvis is then placed so that the soles
rest on the support surface with the centre of mass above the middle of the soles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ipcontrol.world.humanoid import shipped_humanoid_xml


@dataclass(frozen=True)
class StanceSpec:
    """What a stance should look like.

    Attributes:
        foot_spacing: distance between the two sole centres [m].
        knee_bend: knee flexion [rad]; hips and ankles pitch to keep the torso and
            soles level.
        com_forward: desired CoM position forward of the sole centres [m]; the
            split of the knee bend between hip and ankle is solved to meet it.
        arm_pose: joint angles for the arms (left side; mirrored) [rad].
    """

    foot_spacing: float = 0.20
    knee_bend: float = 0.35
    com_forward: float = 0.0
    arm_pose: dict[str, float] = field(
        default_factory=lambda: {"shoulder_roll": 0.12, "elbow": -0.35, "shoulder_pitch": 0.0}
    )


@dataclass(frozen=True)
class Stance:
    """A solved stance in the humanoid's own frame (x forward, y left, z up).

    Attributes:
        joints: actuated joint angles by name [rad].
        pelvis_height: pelvis origin height above the soles' bottom [m].
        pelvis_forward: pelvis origin offset forward of the sole centres [m].
        sole_centre_left: left sole-site position relative to the pelvis origin [m].
        sole_centre_right: right sole-site position relative to the pelvis origin [m].
        com: CoM relative to the pelvis origin [m].
    """

    joints: dict[str, float]
    pelvis_height: float
    pelvis_forward: float
    sole_centre_left: np.ndarray
    sole_centre_right: np.ndarray
    com: np.ndarray


def _joint_angles(spec: StanceSpec, roll: float, hip: float) -> dict[str, float]:
    ankle = -spec.knee_bend - hip
    out: dict[str, float] = {}
    for side, s in (("left", 1.0), ("right", -1.0)):
        out[f"{side}_hip_roll"] = s * roll
        out[f"{side}_ankle_roll"] = -s * roll
        out[f"{side}_hip_pitch"] = hip
        out[f"{side}_knee"] = spec.knee_bend
        out[f"{side}_ankle_pitch"] = ankle
        for name, value in spec.arm_pose.items():
            mirrored = value if name in ("shoulder_pitch", "elbow", "wrist_pitch") else s * value
            out[f"{side}_{name}"] = mirrored
    return out


def _fk(
    model: mujoco.MjModel, data: mujoco.MjData, joints: dict[str, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data.qpos[:] = model.qpos0
    data.qpos[0:3] = 0.0
    data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    for name, value in joints.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    left = data.site("left_sole").xpos.copy()
    right = data.site("right_sole").xpos.copy()
    return left, right, data.subtree_com[model.body("pelvis").id].copy()


def solve_stance(spec: StanceSpec) -> Stance:
    """Solve the stance of ``spec``: alternating bisections on hip roll (foot spacing)
    and hip pitch (CoM above the soles)."""
    model = mujoco.MjModel.from_xml_string(shipped_humanoid_xml())
    data = mujoco.MjData(model)
    roll, hip = 0.0, -0.5 * spec.knee_bend
    for _ in range(4):
        lo, hi = -0.3, 0.5
        for _ in range(50):
            roll = 0.5 * (lo + hi)
            left, right, _ = _fk(model, data, _joint_angles(spec, roll, hip))
            lo, hi = (lo, roll) if left[1] - right[1] > spec.foot_spacing else (roll, hi)
        lo, hi = -spec.knee_bend - 0.6, 0.6
        for _ in range(50):
            hip = 0.5 * (lo + hi)
            left, right, com = _fk(model, data, _joint_angles(spec, roll, hip))
            # more hip flexion (more negative) moves the feet forward of the CoM
            ahead = com[0] - 0.5 * (left[0] + right[0])
            lo, hi = (hip, hi) if ahead < spec.com_forward else (lo, hip)
    joints = _joint_angles(spec, roll, hip)
    left, right, com = _fk(model, data, joints)
    centre_x = 0.5 * (left[0] + right[0])
    return Stance(
        joints=joints,
        pelvis_height=float(-left[2]),
        pelvis_forward=float(-(com[0] - centre_x)),
        sole_centre_left=left,
        sole_centre_right=right,
        com=com,
    )
