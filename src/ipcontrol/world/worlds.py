"""Task worlds: the humanoid combined with a prop, at one of two plant fidelities.

Tasks (thesis §1.1): ``stand`` (flat floor), ``seesaw`` (plank on a pivot, 20° range,
each end strikes the floor), ``bongo`` (6 inch roller under a plywood plank, on a force
plate).  Plants:

``ideal``
    The thesis's own simulation (§3.2): the soles are welded to the plank (or floor),
    12 foot constraints; on the bongo-board the roller rolls without slipping on the
    floor and under the plank (2 rolling constraints, fixed tendons with tendon
    equality constraints over a planar roller/board parameterisation).  MuJoCo's
    equality constraints are stiff but soft in the numerical sense (``solref``); the
    violations are measured in the tests.
``contact``
    Feet, plank, roller and floor touch only through frictional contacts (elliptic
    cones, no-slip iterations): feet can lift and slip, the plank can hit the floor,
    the roller can leave the plank's end.

:func:`world_xml` returns the MJCF of a world; :class:`ipcontrol.world.World` compiles
it and names its parts.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ipcontrol.errors import InvalidChoice, IPControlError
from ipcontrol.options import InvalidOption, OptionGroup, option
from ipcontrol.world import props as P
from ipcontrol.world.props import PropSizes
from ipcontrol.world.robot import DEFAULT_ROBOT, Robot, load_robot
from ipcontrol.world.robot_mjcf import robot_scale, robot_xml
from ipcontrol.world.stance import Stance, StanceSpec, solve_stance

TASKS: tuple[str, ...] = ("stand", "seesaw", "bongo")
"""The task worlds."""
PLANTS: tuple[str, ...] = ("ideal", "contact")
"""The plant fidelities."""

CONTACT_PRELOAD_M = 1e-5
"""Contact plant, bongo: the roller and plank start this far into their supports, so
the first step finds the roller's two end contacts instead of a single tangent one
with an ill-defined normal [m]."""

ROBOT_YAW_QUAT = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
"""The robot faces world +y, so its right-hand side is world +x (the lateral axis)."""


INTEGRATORS: tuple[str, ...] = ("Euler", "RK4", "implicit", "implicitfast")
"""MuJoCo's integrators, by their MJCF names."""


@dataclass(frozen=True)
class PhysicsOptions(OptionGroup):
    """Numerical settings of the simulated plant.

    Attributes:
        timestep: physics step [s]; the 1 kHz control loop sub-steps it.
        joint_damping: viscous damping at every actuated joint [N·m·s/rad].
        armature: reflected actuator inertia at every actuated joint [kg·m²].
        contact_solref: MuJoCo ``solref`` (time constant [s], damping ratio) for
            contacts; the time constant must be at least twice the timestep.
        equality_solref: ``solref`` for the ideal plant's equality constraints.
        solimp: MuJoCo ``solimp`` for contacts and equalities.
        friction: sliding friction coefficient of the soles, plank and roller.
        noslip_iterations: MuJoCo no-slip post-processing iterations (contact plant).
        integrator: MuJoCo integrator name.
        joint_limits: keep the humanoid's joint limits active.
        board_locked: fix the plank (and roller) to the world: the props keep their
            geometry and sensors but lose their degrees of freedom ("board locked"
            experiments of §4.6 and §6.4).
    """

    timestep: float = option(0.0005, "physics step", unit="s", lo=1e-5, hi=0.01)
    joint_damping: float = option(0.5, "viscous damping at every actuated joint", unit="N·m·s/rad", lo=0, hi=1e4)
    armature: float = option(0.02, "reflected actuator inertia at every actuated joint", unit="kg·m²", lo=0, hi=1e3)
    contact_solref: tuple[float, float] = option((0.002, 1.0), "MuJoCo solref of the contacts")
    equality_solref: tuple[float, float] = option((0.002, 1.0), "MuJoCo solref of the equality constraints")
    solimp: tuple[float, float, float] = option((0.99, 0.999, 0.0005), "MuJoCo solimp", lo=0, hi=1)
    friction: float = option(1.0, "sliding friction coefficient", lo=0, hi=100)
    noslip_iterations: int = option(4, "MuJoCo no-slip iterations (contact plant)", lo=0, hi=1000)
    integrator: str = option("implicitfast", "MuJoCo integrator", choices=INTEGRATORS)
    joint_limits: bool = option(True, "keep the humanoid's joint limits active")
    board_locked: bool = option(False, "fix the plank and roller to the world")

    def check(self) -> None:
        """MuJoCo's own rules for ``solref`` and ``solimp``, which it would otherwise
        apply silently (clamping): a ``solref`` is (time constant, damping ratio), both
        positive, the time constant at least twice the timestep, or (-stiffness,
        -damping), both negative; ``solimp``'s dmin and dmax are in (0, 1) and its
        width is positive."""
        for key in ("contact_solref", "equality_solref"):
            tc, ratio = getattr(self, key)
            if tc > 0 and ratio > 0:
                if tc < 2 * self.timestep:
                    raise InvalidOption(
                        key,
                        f"time constant {tc:g} s is below twice the timestep ({2 * self.timestep:g} s); "
                        "MuJoCo would use twice the timestep instead",
                        (tc, ratio),
                    )
            elif not (tc < 0 and ratio <= 0):
                raise InvalidOption(
                    key, f"{[tc, ratio]} must be [time constant, damping ratio] > 0 or [-stiffness, -damping] < 0"
                )
        dmin, dmax, width = self.solimp
        if not (0 < dmin < 1 and 0 < dmax < 1 and width > 0):
            raise InvalidOption("solimp", f"{list(self.solimp)}: dmin and dmax must be in (0, 1), width > 0")


@dataclass(frozen=True)
class WorldDescription:
    """Everything needed to compile a world again (the controller's model and the
    plant are two instances of the same description).

    Attributes:
        task: task name.
        plant: plant fidelity.
        xml: complete MJCF text.
        stance: the solved stance of the humanoid.
        stance_qpos: named initial coordinates (joint name → value; ``root`` → 7-vector).
        physics: the physics options used.
        robot: the robot (a name of :func:`ipcontrol.world.robot.robot_names` or the
            path of a description file).
        props: the props' sizes for the robot.
    """

    task: str
    plant: str
    xml: str
    stance: Stance
    stance_qpos: dict[str, tuple[float, ...]] = field(repr=False)
    physics: PhysicsOptions = PhysicsOptions()
    robot: str = DEFAULT_ROBOT
    props: PropSizes = field(default_factory=PropSizes)


def _check_choice(kind: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise InvalidChoice(kind, value, choices)


def _humanoid_parts(robot: Robot) -> tuple[str, str, str]:
    """The robot's body tree, actuators and sensors as MJCF fragments."""
    xml = robot_xml(robot)

    def between(tag: str) -> str:
        m = re.search(rf"<!-- {tag}_BEGIN -->\n(.*?)\s*<!-- {tag}_END -->", xml, re.S)
        assert m is not None, tag
        return m.group(1)

    return between("HUMANOID"), between("ACTUATORS"), between("SENSORS")


def _fmt(v: object) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)  # type: ignore[attr-defined]


def _surface_height(task: str, plant: str, props: PropSizes) -> float:
    if task == "stand":
        return 0.0
    if task == "seesaw":
        return props.seesaw_pivot_height + props.seesaw_thickness / 2
    preload = 3 * CONTACT_PRELOAD_M if plant == "contact" else 0.0
    return P.FORCE_PLATE_PROUD_M + 2 * props.roller_radius + P.BOARD_THICKNESS_M - preload


def _seesaw_xml(plant: str, physics: PhysicsOptions, props: PropSizes) -> tuple[str, str]:
    L, W, T = props.seesaw_length, props.seesaw_width, props.seesaw_thickness
    h = props.seesaw_pivot_height
    rng = P.SEESAW_HALF_RANGE_RAD if plant == "ideal" else P.SEESAW_HALF_RANGE_RAD + math.radians(1.0)
    ixx, iyy, izz = props.seesaw_inertia()
    body = f"""
    <body name="seesaw_pivot_block" pos="0 0 0">
      <geom name="pivot_block" type="box" pos="0 0 {h / 2 - 0.01:.6g}" size="0.04 {W / 2:.6g} {h / 2 - 0.01:.6g}"
            rgba="0.4 0.3 0.2 1" contype="0" conaffinity="0"/>
    </body>
    <body name="board" pos="0 0 {h:.9g}">
      <joint name="board_tilt" type="hinge" axis="0 1 0" range="{-rng:.9g} {rng:.9g}" damping="0.05" limited="true"
             solreflimit="{_fmt(physics.equality_solref)}" solimplimit="{_fmt(physics.solimp)}"/>
      <inertial pos="0 0 0" mass="{props.seesaw_mass}" diaginertia="{ixx:.6g} {iyy:.6g} {izz:.6g}"/>
      <geom name="board" class="prop" type="box" size="{L / 2:.6g} {W / 2:.6g} {T / 2:.6g}" rgba="0.75 0.6 0.4 1"/>
      <site name="board_imu" pos="0 0.1 {-T / 2:.6g}" size="0.01"/>
      <site name="board_top" pos="0 0 {T / 2:.6g}" size="0.005"/>
    </body>"""
    sensors = """
    <framequat name="board_quat" objtype="site" objname="board_imu"/>
    <gyro name="board_gyro" site="board_imu"/>
    <jointpos name="board_angle" joint="board_tilt"/>"""
    return body, sensors


def _bongo_xml(plant: str, physics: PhysicsOptions, props: PropSizes) -> tuple[str, str]:
    R = props.roller_radius
    rm = props.roller_mass()
    r_i = props.roller_inertia()
    bm, bcom, bI = props.board_inertial()
    px, py, pz = P.FORCE_PLATE_SIZE_M
    h = P.FORCE_PLATE_PROUD_M
    board_geoms = "\n".join(
        f'        <geom name="{n}" class="prop" type="box" pos="{_fmt(c)}" size="{_fmt(hs)}" rgba="0.8 0.65 0.45 1"/>'
        for n, c, hs, _ in props.board_geoms()
    )
    plate = f"""
    <body name="force_plate" pos="0 0 {h:.9g}">
      <geom name="force_plate" class="prop" type="box" pos="0 0 {-pz / 2:.6g}" size="{px / 2:.6g} {py / 2:.6g} {pz / 2:.6g}"
            rgba="0.3 0.35 0.45 1"/>
      <site name="force_plate" pos="0 0 0" size="0.01"/>
    </body>"""
    roller_inertial = f'<inertial pos="0 0 0" mass="{rm:.6g}" diaginertia="{_fmt(r_i)}"/>'
    roller_geom = (
        f'<geom name="roller" class="prop" type="cylinder" size="{R:.6g} {props.roller_length / 2:.6g}" '
        f'zaxis="0 1 0" rgba="0.9 0.9 0.92 1"/>'
        f'\n        <geom name="roller_stripe" type="box" size="{R + 0.0005:.6g} 0.02 0.004" rgba="0.1 0.1 0.1 1" '
        f'contype="0" conaffinity="0"/>'
    )
    board_inertial = f'<inertial pos="{_fmt(bcom)}" mass="{bm:.6g}" fullinertia="{_fmt(bI)}"/>'
    board_sites = (
        f'<site name="board_imu" pos="0 0.12 {P.BOARD_THICKNESS_M:.6g}" size="0.01"/>\n'
        f'        <site name="board_top" pos="0 0 {P.BOARD_THICKNESS_M:.6g}" size="0.005"/>'
    )
    if plant == "ideal":
        # Planar parameterisation: carriage (roller x) -> roller spin; carriage -> board
        # tilt about the roller axis -> slide along the board.  The board's underside
        # stays tangent to the roller by construction; the two rolling constraints are
        # fixed-tendon equalities (x = R*phi and s = R*(phi - theta)).
        body = f"""{plate}
    <body name="bongo_carriage" pos="0 0 {h + R:.9g}">
      <joint name="roller_x" type="slide" axis="1 0 0" damping="0" limited="false"/>
      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>
      <site name="roller_contact" pos="0 0 {-R:.9g}" size="0.005"/>
      <body name="roller" pos="0 0 0">
        <joint name="roller_spin" type="hinge" axis="0 1 0" damping="0" limited="false"/>
        {roller_inertial}
        {roller_geom}
      </body>
      <body name="board_pivot" pos="0 0 0">
        <joint name="board_tilt" type="hinge" axis="0 1 0" damping="0" limited="false"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-9 1e-9 1e-9"/>
        <body name="board" pos="0 0 {R:.9g}">
          <joint name="board_slide" type="slide" axis="1 0 0" damping="0" limited="false"/>
          {board_inertial}
{board_geoms}
          {board_sites}
        </body>
      </body>
    </body>"""
        sensors = """
    <framequat name="board_quat" objtype="site" objname="board_imu"/>
    <gyro name="board_gyro" site="board_imu"/>
    <force name="plate_force" site="roller_contact"/>
    <torque name="plate_torque" site="roller_contact"/>"""
    else:
        body = f"""{plate}
    <body name="roller" pos="0 0 {h + R - CONTACT_PRELOAD_M:.9g}">
      <freejoint name="roller_free"/>
      {roller_inertial}
      {roller_geom}
    </body>
    <body name="board" pos="0 0 {h + 2 * R - 2 * CONTACT_PRELOAD_M:.9g}">
      <freejoint name="board_free"/>
      {board_inertial}
{board_geoms}
      {board_sites}
    </body>"""
        sensors = """
    <framequat name="board_quat" objtype="site" objname="board_imu"/>
    <gyro name="board_gyro" site="board_imu"/>
    <force name="plate_force" site="force_plate"/>
    <torque name="plate_torque" site="force_plate"/>"""
    return body, sensors


def _rolling_constraints(physics: PhysicsOptions, props: PropSizes) -> tuple[str, str]:
    R = props.roller_radius
    tendons = f"""
  <tendon>
    <fixed name="floor_rolling">
      <joint joint="roller_x" coef="1"/>
      <joint joint="roller_spin" coef="{-R:.9g}"/>
    </fixed>
    <fixed name="board_rolling">
      <joint joint="board_slide" coef="1"/>
      <joint joint="roller_spin" coef="{-R:.9g}"/>
      <joint joint="board_tilt" coef="{R:.9g}"/>
    </fixed>
  </tendon>"""
    sr = _fmt(physics.equality_solref)
    si = _fmt(physics.solimp)
    eqs = f"""
    <tendon name="floor_rolling" tendon1="floor_rolling" solref="{sr}" solimp="{si}"/>
    <tendon name="board_rolling" tendon1="board_rolling" solref="{sr}" solimp="{si}"/>"""
    return tendons, eqs


def _assemble(
    task: str,
    plant: str,
    physics: PhysicsOptions,
    stance: Stance,
    anchors: dict[str, tuple[np.ndarray, np.ndarray]] | None,
    robot: Robot,
    props: PropSizes,
) -> str:
    humanoid, actuators, sensors = _humanoid_parts(robot)
    z = _surface_height(task, plant, props)
    pelvis_pos = (0.0, -stance.sole_centre_left[0], z + stance.pelvis_height)
    root = re.escape(robot.root_body)
    humanoid = re.sub(
        rf'<body name="{root}"[^>]*>',
        f'<body name="{robot.root_body}" pos="{_fmt(pelvis_pos)}" quat="{_fmt(ROBOT_YAW_QUAT)}">',
        humanoid,
        count=1,
    )
    prop_body, prop_sensors = "", ""
    if task == "seesaw":
        prop_body, prop_sensors = _seesaw_xml(plant, physics, props)
    elif task == "bongo":
        prop_body, prop_sensors = _bongo_xml(plant, physics, props)
    if physics.board_locked:
        prop_body = re.sub(r"\n\s*<(free)?joint [^>]*/>", "", prop_body)
        prop_sensors = re.sub(r"\n\s*<jointpos [^>]*/>", "", prop_sensors)
    tendons, equalities = "", ""
    if task == "bongo" and plant == "ideal" and not physics.board_locked:
        tendons, equalities = _rolling_constraints(physics, props)
    anchor_sites: dict[str, list[str]] = {}
    if anchors is not None:
        sr, si = _fmt(physics.equality_solref), _fmt(physics.solimp)
        for side, (pos, quat) in anchors.items():
            host = "world" if task == "stand" else "board"
            anchor_sites.setdefault(host, []).append(
                f'<site name="{side}_sole_anchor" pos="{_fmt(pos)}" quat="{_fmt(quat)}" size="0.008" rgba="1 0 0 0.5"/>'
            )
            equalities += f'\n    <weld name="{side}_foot" site1="{side}_sole" site2="{side}_sole_anchor" solref="{sr}" solimp="{si}"/>'
    world_sites = "\n    ".join(anchor_sites.get("world", []))
    if "board" in anchor_sites:
        marker = '<site name="board_top"'
        prop_body = prop_body.replace(marker, "\n        ".join(anchor_sites["board"]) + "\n        " + marker, 1)
    humanoid_contacts = 'contype="1" conaffinity="1"' if plant == "contact" else 'contype="0" conaffinity="0"'
    prop_contacts = 'contype="1" conaffinity="1"' if plant == "contact" else 'contype="0" conaffinity="0"'
    limited = "true" if physics.joint_limits else "false"
    excludes = ""
    equality_block = f"\n  <equality>{equalities}\n  </equality>" if equalities else ""
    floor_contacts = 'contype="1" conaffinity="1"' if plant == "contact" else 'contype="0" conaffinity="0"'
    sr, si = _fmt(physics.contact_solref), _fmt(physics.solimp)
    mu = physics.friction
    return f"""<mujoco model="{task}_{plant}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{physics.timestep:.9g}" integrator="{physics.integrator}" cone="elliptic"
          noslip_iterations="{physics.noslip_iterations if plant == "contact" else 0}" impratio="1"/>
  <size memory="20M"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>
  <default>
    <joint damping="{physics.joint_damping:.9g}" armature="{physics.armature:.9g}" limited="{limited}"/>
    <motor ctrllimited="true"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.72 0.78 1" density="0" solref="{sr}" solimp="{si}"
          friction="{mu:.6g} 0.005 0.0001"/>
    <default class="sole">
      <geom {humanoid_contacts} rgba="0.2 0.2 0.25 1"/>
    </default>
    <default class="prop">
      <geom {prop_contacts}/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.82 0.82 0.82" rgb2="0.72 0.72 0.72"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="6 6 0.1" material="grid" {floor_contacts}/>
    <light pos="0 2 4" dir="0 -0.4 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="front" pos="0 3.6 1.0" xyaxes="-1 0 0 0 -0.12 1"/>
    {world_sites}
{humanoid}
{prop_body}
  </worldbody>{tendons}{excludes}{equality_block}
  <actuator>
{actuators}
  </actuator>
  <sensor>
{sensors}{prop_sensors}
  </sensor>
</mujoco>
"""


def _stance_qpos(model: mujoco.MjModel, stance: Stance, pelvis_pos: np.ndarray) -> np.ndarray:
    qpos = model.qpos0.copy()
    adr = model.jnt_qposadr[model.joint("root").id]
    qpos[adr : adr + 3] = pelvis_pos
    qpos[adr + 3 : adr + 7] = ROBOT_YAW_QUAT
    for name, value in stance.joints.items():
        qpos[model.jnt_qposadr[model.joint(name).id]] = value
    return qpos


def world_xml(
    task: str,
    plant: str = "ideal",
    physics: PhysicsOptions | None = None,
    stance_spec: StanceSpec | None = None,
    robot: str | Robot | None = None,
) -> WorldDescription:
    """Compose the MJCF of a task world.

    Args:
        task: one of :data:`TASKS`.
        plant: one of :data:`PLANTS`.
        physics: numerical settings; defaults to :class:`PhysicsOptions()`.
        stance_spec: the stance; defaults to the task's foot spacing for the robot.
        robot: the robot (:func:`ipcontrol.world.robot.load_robot`); default the
            generated humanoid.  The props are sized for it (:class:`PropSizes`).

    Raises:
        InvalidChoice: unknown task, plant or robot (the message lists the valid ones).
        InvalidRobot: a robot description that cannot be used.
    """
    _check_choice("task", task, TASKS)
    _check_choice("plant", plant, PLANTS)
    physics = physics or PhysicsOptions()
    bot = load_robot(robot)
    props = PropSizes(robot_scale(bot))
    spec = stance_spec or StanceSpec(foot_spacing=props.foot_spacing(task))
    stance = solve_stance(spec, bot)
    # First pass without foot welds: find where the soles are at the stance.
    draft = _assemble(task, plant, physics, stance, None, bot, props)
    model = mujoco.MjModel.from_xml_string(draft)
    data = mujoco.MjData(model)
    pelvis_pos = model.body(bot.root_body).pos.copy()
    data.qpos[:] = _stance_qpos(model, stance, pelvis_pos)
    mujoco.mj_kinematics(model, data)
    anchors: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
    if plant == "ideal":
        anchors = {}
        host = 0 if task == "stand" else model.body("board").id
        host_pos, host_mat = data.xpos[host], data.xmat[host].reshape(3, 3)
        for side in ("left", "right"):
            site = data.site(f"{side}_sole")
            rel_pos = host_mat.T @ (site.xpos - host_pos)
            rel_mat = host_mat.T @ site.xmat.reshape(3, 3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rel_mat.ravel())
            anchors[side] = (rel_pos, quat)
    xml = _assemble(task, plant, physics, stance, anchors, bot, props)
    final = mujoco.MjModel.from_xml_string(xml)
    qpos = _stance_qpos(final, stance, pelvis_pos)
    named: dict[str, tuple[float, ...]] = {}
    for j in range(final.njnt):
        adr = final.jnt_qposadr[j]
        width = {0: 7, 1: 4}.get(int(final.jnt_type[j]), 1)
        named[final.joint(j).name] = tuple(float(x) for x in qpos[adr : adr + width])
    key = bot.name if load_robot_name(bot) else str(bot.path)
    return WorldDescription(
        task=task, plant=plant, xml=xml, stance=stance, stance_qpos=named, physics=physics, robot=key, props=props
    )


def load_robot_name(robot: Robot) -> bool:
    """Whether ``robot`` is the shipped robot of its name (so the name finds it again)."""
    try:
        return load_robot(robot.name) is robot
    except IPControlError:
        return False
