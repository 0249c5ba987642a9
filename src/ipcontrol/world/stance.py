"""Stance poses: joint angles that put both soles flat at a chosen spacing.

The stance is parameterised by the knee bend and the foot spacing; the hip and ankle
roll angles that produce the spacing are found by bisection on the forward
kinematics of the robot (its leg joints by role, :meth:`ipcontrol.world.robot.Robot.leg_angles`),
and the pelvis is then placed so that the soles rest on the support surface with the
centre of mass above the middle of the soles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ipcontrol.world.robot import Robot, load_robot
from ipcontrol.world.robot_mjcf import robot_xml


@dataclass(frozen=True)
class StanceSpec:
    """What a stance should look like.

    Attributes:
        foot_spacing: distance between the two sole centres [m].
        knee_bend: knee flexion [rad]; hips and ankles pitch to keep the torso and
            soles level (None: the robot's nominal stance).
        com_forward: desired CoM position forward of the sole centres [m]; the
            split of the knee bend between hip and ankle is solved to meet it.
        joints: the other joints' angles by name (arms, ...) [rad] (None: the
            robot's nominal stance).
    """

    foot_spacing: float = 0.20
    knee_bend: float | None = None
    com_forward: float = 0.0
    joints: dict[str, float] | None = field(default=None)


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


def _joint_angles(
    robot: Robot, knee_bend: float, others: dict[str, float], roll: float, hip: float
) -> dict[str, float]:
    out = robot.leg_angles(knee_bend, roll, hip)
    out.update(others)
    return out


def _fk(
    model: mujoco.MjModel, data: mujoco.MjData, joints: dict[str, float], root: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data.qpos[:] = model.qpos0
    adr = int(model.jnt_qposadr[model.joint("root").id])
    data.qpos[adr : adr + 3] = 0.0
    data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
    for name, value in joints.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    left = data.site("left_sole").xpos.copy()
    right = data.site("right_sole").xpos.copy()
    return left, right, data.subtree_com[root].copy()


def solve_stance(spec: StanceSpec, robot: Robot | str | None = None) -> Stance:
    """Solve the stance of ``spec`` for ``robot`` (default: the generated humanoid):
    alternating bisections on hip roll (foot spacing) and hip pitch (CoM above the
    soles)."""
    robot = load_robot(robot)
    model = mujoco.MjModel.from_xml_string(robot_xml(robot))
    data = mujoco.MjData(model)
    root = int(model.body(robot.root_body).id)
    knee = robot.knee_bend if spec.knee_bend is None else spec.knee_bend
    others = dict(robot.stance_joints if spec.joints is None else spec.joints)

    def angles(roll: float, hip: float) -> dict[str, float]:
        return _joint_angles(robot, knee, others, roll, hip)

    roll, hip = 0.0, -0.5 * knee
    for _ in range(4):
        lo, hi = -0.3, 0.5
        for _ in range(50):
            roll = 0.5 * (lo + hi)
            left, right, _ = _fk(model, data, angles(roll, hip), root)
            lo, hi = (lo, roll) if left[1] - right[1] > spec.foot_spacing else (roll, hi)
        lo, hi = -knee - 0.6, 0.6
        for _ in range(50):
            hip = 0.5 * (lo + hi)
            left, right, com = _fk(model, data, angles(roll, hip), root)
            # more hip flexion (more negative) moves the feet forward of the CoM
            ahead = com[0] - 0.5 * (left[0] + right[0])
            lo, hi = (hip, hi) if ahead < spec.com_forward else (lo, hip)
    joints = angles(roll, hip)
    left, right, com = _fk(model, data, joints, root)
    centre_x = 0.5 * (left[0] + right[0])
    return Stance(
        joints=joints,
        pelvis_height=float(-left[2]),
        pelvis_forward=float(-(com[0] - centre_x)),
        sole_centre_left=left,
        sole_centre_right=right,
        com=com,
    )
