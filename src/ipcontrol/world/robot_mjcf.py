"""A robot's MJCF in the worlds' convention, built with ``mujoco.MjSpec``.

:func:`robot_xml` returns the model text that :func:`ipcontrol.world.worlds.world_xml`
composes a task world from: the robot's body tree between ``HUMANOID_BEGIN`` /
``HUMANOID_END`` markers, its motors and its sensors between their own markers.  The
generated humanoid's text is the shipped asset (:mod:`ipcontrol.world.humanoid`); any
other robot's is built from its MJCF or URDF file:

1. URDF ``package://`` paths are rewritten to the folder that holds the package, and
   static links are kept as bodies (``fusestatic="false"``) so that the sole and IMU
   frames a description names exist;
2. every geom, mesh, site, actuator, sensor, tendon and equality of the source is
   removed, and so is every joint the description does not actuate (those links are
   then rigid), and the actuated joints' damping, friction loss and armature (the
   world's :class:`~ipcontrol.world.worlds.PhysicsOptions` set them for every robot);
3. the root body gets the free joint ``root``; each foot's sensor body gets a child
   body ``<side>_sole`` with the sole site at the sole's bottom-face centre and a thin
   contact box (class ``sole``) above it; the IMU body gets the ``imu`` site;
4. one torque motor per actuated joint, limited to ``±`` the joint's torque limit
   (the description's, else the model's), and the sensors of the convention
   (:mod:`ipcontrol.world.robot`);
5. thin capsules from each body to its children, for the viewer only (no contact, no
   mass).
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import mujoco
import numpy as np

from ipcontrol.world.robot import SIDES, InvalidRobot, Robot, load_robot
from ipcontrol.world.robot import example_robot_data_dir as example_robot_data_dir

SOLE_PLATE_THICKNESS_M = 0.006
"""Thickness of the contact box added under each foot of a built robot [m]."""
LINK_RADIUS_M = 0.025
"""Radius of the viewer's capsules of a built robot [m]."""


def _fail(robot: Robot, message: str) -> InvalidRobot:
    return InvalidRobot(f"robot description {robot.path}: {message}")


def _package_root(urdf: Path, package: str) -> Path:
    """The folder ``package://PACKAGE/...`` refers to: the ancestor of the URDF named
    ``PACKAGE``, else the ancestor whose child holds the rest of the path."""
    for parent in urdf.parents:
        if parent.name == package:
            return parent
    return urdf.parent


def _urdf_text(path: Path) -> str:
    text = path.read_text()

    def repl(m: re.Match[str]) -> str:
        package, rest = m.group(1), m.group(2)
        root = _package_root(path, package)
        for parent in (root, *path.parents):
            if (parent / rest).exists():
                return str(parent / rest)
        return str(root / rest)

    text = re.sub(r"package://([^/]+)/([^\"']*)", repl, text)
    compiler = '<mujoco><compiler fusestatic="false" discardvisual="true" strippath="false"/></mujoco>'
    return re.sub(r"(<robot\b[^>]*>)", lambda m: m.group(1) + compiler, text, count=1)


def _load_spec(robot: Robot) -> mujoco.MjSpec:
    path = Path(robot.model)
    try:
        if path.suffix.lower() == ".urdf":
            return mujoco.MjSpec.from_string(_urdf_text(path))
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with a multi-line message
        raise _fail(robot, f"MuJoCo cannot read {path.name}: {' '.join(str(exc).split())}") from None


def _model_torque_limits(spec: mujoco.MjSpec) -> dict[str, float]:
    """Torque limits the source model gives: its actuators' ``ctrlrange`` (times the
    gear) on a joint, else the joint's ``actuatorfrcrange`` (URDF ``effort``)."""
    out: dict[str, float] = {}
    for j in spec.joints:
        lo, hi = j.actfrcrange
        if hi > lo and j.actfrclimited != mujoco.mjtLimited.mjLIMITED_FALSE:
            out[j.name] = float(max(abs(lo), abs(hi)))
    for a in spec.actuators:
        if a.trntype == mujoco.mjtTrn.mjTRN_JOINT and a.target and a.ctrllimited != mujoco.mjtLimited.mjLIMITED_FALSE:
            lo, hi = a.ctrlrange
            if hi > lo:
                out[a.target] = float(max(abs(lo), abs(hi)) * abs(a.gear[0]))
    return out


def _body(spec: mujoco.MjSpec, robot: Robot, name: str, what: str) -> mujoco.MjsBody:
    body = spec.body(name)
    if body is None:
        raise _fail(robot, f"{what} {name!r} is not a body of {Path(robot.model).name}")
    return body


def build_spec(robot: Robot) -> mujoco.MjSpec:
    """The robot's MjSpec in the worlds' convention (module docstring).

    Raises:
        InvalidRobot: a joint or body the model lacks, a foot without a sensor body,
            a joint without a positive torque limit.
    """
    spec = _load_spec(robot)
    spec.compiler.discardvisual = False  # keep the viewer's capsules (no contact)
    limits = _model_torque_limits(spec)
    names = {j.name: j for j in spec.joints}
    for joint in robot.actuated_joints:
        if joint not in names:
            raise _fail(robot, f"unknown joint {joint!r} (not in {Path(robot.model).name})")
        if names[joint].type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise _fail(robot, f"joint {joint!r} is not a hinge or slide joint")
    actuated = set(robot.actuated_joints)
    for kind in ("actuators", "sensors", "tendons", "equalities", "sites", "geoms", "meshes", "cameras", "lights"):
        for item in list(getattr(spec, kind, [])):
            spec.delete(item)
    for j in list(spec.joints):
        if j.name not in actuated:
            spec.delete(j)
    for j in spec.joints:
        j.damping = np.zeros_like(np.asarray(j.damping, dtype=float))
        j.frictionloss = 0.0
        j.armature = 0.0
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        j.actfrcrange = [0.0, 0.0]
    root = _body(spec, robot, robot.root_body, "root_body")
    if root.parent.name != spec.worldbody.name:
        raise _fail(robot, f"root_body {robot.root_body!r} is not a child of the world")
    root.add_freejoint(name="root")
    imu = _body(spec, robot, robot.imu_body, "imu.body")
    imu.add_site(name="imu", pos=list(robot.imu_pos), size=[0.015, 0.015, 0.015])
    for side in SIDES:  # a source body with a convention's name gives it up
        clash = spec.body(f"{side}_sole")
        if clash is not None:
            clash.name = f"{side}_sole_source"
    for side in SIDES:
        foot = robot.feet[side]
        host = spec.body(foot.body if foot.body != f"{side}_sole" else f"{side}_sole_source")
        if host is None:
            raise _fail(robot, f"feet.{side}.sensor_body {foot.body!r} is not a body: the foot has no sensor")
        sole = host.add_body(name=f"{side}_sole", pos=list(foot.sole_centre))
        sole.add_site(name=f"{side}_sole", size=[0.01, 0.01, 0.01])
        half = [foot.sole_length / 2, foot.sole_width / 2, SOLE_PLATE_THICKNESS_M / 2]
        sole.add_geom(
            name=f"{side}_sole",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=half,
            pos=[0.0, 0.0, SOLE_PLATE_THICKNESS_M / 2],
            contype=1,
            conaffinity=1,
            density=0.0,
        )
    for body in list(spec.bodies):
        if body.name in (spec.worldbody.name, *(f"{s}_sole" for s in SIDES)):
            continue
        for child in body.bodies:
            p = np.asarray(child.pos, dtype=float)
            if np.linalg.norm(p) > 2 * LINK_RADIUS_M and not child.name.endswith("_sole"):
                body.add_geom(
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    fromto=[0.0, 0.0, 0.0, *p.tolist()],
                    size=[LINK_RADIUS_M, 0.0, 0.0],
                    contype=0,
                    conaffinity=0,
                    density=0.0,
                )
    for joint in robot.actuated_joints:
        limit = robot.torque_limits.get(joint, limits.get(joint))
        if limit is None or not limit > 0:
            raise _fail(robot, f"joint {joint!r} has no positive torque limit (give torque_limits.{joint})")
        spec.add_actuator(
            name=joint,
            target=joint,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-limit, limit],
        )
    for joint in robot.actuated_joints:
        for prefix, kind in (
            ("q", mujoco.mjtSensor.mjSENS_JOINTPOS),
            ("v", mujoco.mjtSensor.mjSENS_JOINTVEL),
            ("tau", mujoco.mjtSensor.mjSENS_JOINTACTFRC),
        ):
            spec.add_sensor(name=f"{prefix}_{joint}", type=kind, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=joint)
    for side in SIDES:
        for suffix, kind in (("force", mujoco.mjtSensor.mjSENS_FORCE), ("torque", mujoco.mjtSensor.mjSENS_TORQUE)):
            spec.add_sensor(
                name=f"{side}_sole_{suffix}", type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{side}_sole"
            )
    for name, kind in (
        ("imu_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
        ("imu_gyro", mujoco.mjtSensor.mjSENS_GYRO),
        ("imu_accel", mujoco.mjtSensor.mjSENS_ACCELEROMETER),
    ):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    return spec


def _section(xml: str, tag: str) -> str:
    m = re.search(rf"<{tag}>\n(.*?)\n\s*</{tag}>", xml, re.S)
    return m.group(1) if m else ""


@functools.lru_cache(maxsize=16)
def _built_xml(robot: Robot) -> str:
    spec = build_spec(robot)
    try:
        model = spec.compile()
    except Exception as exc:
        raise _fail(robot, f"the built model does not compile: {' '.join(str(exc).split())}") from None
    # stand the robot with its soles on z = 0 (straight legs, the model's zero pose)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    lowest = min(float(data.site(f"{s}_sole").xpos[2]) for s in SIDES)
    root = spec.body(robot.root_body)
    root.pos = [0.0, 0.0, float(root.pos[2]) - lowest]
    xml = spec.to_xml()
    body = _section(xml, "worldbody")
    # the world's physics options set every joint's damping and armature (a source's
    # default class may make to_xml write the zeroed values out explicitly)
    body = re.sub(
        r"<joint\b[^>]*>", lambda m: re.sub(r' (damping|armature|frictionloss)="[^"]*"', "", m.group(0)), body
    )
    # the sole boxes take the world's contact class
    body = re.sub(r'(<geom name="(left|right)_sole")', r'\1 class="sole"', body)
    body = re.sub(r'(<geom name="(?:left|right)_sole" class="sole"[^>]*?) contype="1" conaffinity="1"', r"\1", body)
    actuators = _section(xml, "actuator")
    sensors = _section(xml, "sensor")
    from ipcontrol.world.humanoid import mjcf_document

    comment = f"Built by ipcontrol.world.robot_mjcf from {Path(robot.model).name} ({robot.path.name})."
    return mjcf_document(robot.name, comment, body, actuators, sensors)


def robot_xml(robot: Robot) -> str:
    """The robot's MJCF (a complete model with a floor, for viewing alone), with the
    markers :func:`ipcontrol.world.worlds.world_xml` composes worlds from."""
    if robot.generated:
        from ipcontrol.world.humanoid import shipped_humanoid_xml

        return shipped_humanoid_xml()
    return _built_xml(robot)


@functools.lru_cache(maxsize=16)
def _leg_length(robot: Robot) -> float:
    model = mujoco.MjModel.from_xml_string(robot_xml(robot))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    out = []
    for side in SIDES:
        hip = model.joint(robot.legs[side]["hip_pitch"]).id
        mujoco.mj_comPos(model, data)
        out.append(float(data.xanchor[hip][2] - data.site(f"{side}_sole").xpos[2]))
    return 0.5 * (out[0] + out[1])


def leg_length(robot: Robot) -> float:
    """The robot's leg length: the height of the hip-pitch axis above the sole's
    bottom in the model's zero pose (legs straight), mean of both legs [m]."""
    return _leg_length(robot)


def robot_scale(robot: Robot) -> float:
    """The robot's size relative to the generated humanoid's: :func:`leg_length` over
    the generated humanoid's (exactly 1 for the generated humanoid)."""
    reference = load_robot("humanoid")
    if robot is reference or robot.generated:
        return 1.0
    return leg_length(robot) / leg_length(reference)


def robot_summary(robot: Robot) -> tuple[int, float, float]:
    """``(actuated joints, mass [kg], height [m])`` of the robot standing straight
    (height: the highest point of its bodies and geoms above the soles)."""
    model = mujoco.MjModel.from_xml_string(robot_xml(robot))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    root = model.body(robot.root_body).id
    sole = min(float(data.site(f"{s}_sole").xpos[2]) for s in SIDES)
    top = float(np.max(data.xpos[1:, 2]))
    for g in range(model.ngeom):
        if model.geom_bodyid[g] > 0:
            top = max(top, float(data.geom_xpos[g][2] + model.geom_rbound[g]))
    return len(robot.actuated_joints), float(model.body_subtreemass[root]), top - sole
