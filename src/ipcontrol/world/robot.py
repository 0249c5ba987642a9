"""Robot descriptions: one small TOML file per humanoid, read into a :class:`Robot`.

A description names the robot's model (an MJCF or URDF file, or ``"generated"`` for
the humanoid of :mod:`ipcontrol.world.humanoid`), its actuated joints by group (legs,
arms, trunk, neck), the body that carries the floating base, the IMU, the two feet
(sole rectangle and the body that carries each foot's force/torque sensor), the leg
joints the stance solver moves and the nominal stance.  Torque limits come from the
model (MJCF actuator ``ctrlrange`` or joint ``actuatorfrcrange``, URDF ``effort``)
unless the description gives them.  docs/robots.md walks through writing one.

Every world of every robot follows one naming convention, which the robot's MJCF
builder (:mod:`ipcontrol.world.robot_mjcf`) produces: the free joint ``root``, the
sole sites ``left_sole`` / ``right_sole`` at the centre of each sole's bottom face, the
``imu`` site and the sensors ``q_<joint>``, ``v_<joint>``, ``tau_<joint>``,
``<side>_sole_force``, ``<side>_sole_torque``, ``imu_quat``, ``imu_gyro``, ``imu_accel``.
Everything else (body and joint names, counts, mass and size) is read from here.

Known robots are the ``robots/*.toml`` files shipped with the package
(:func:`robot_names`); ``--robot`` also takes the path of a description file.
"""

from __future__ import annotations

import functools
import sys
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ipcontrol.errors import InvalidChoice, InvalidValue

SIDES: tuple[str, str] = ("left", "right")
"""The two sides, left first (every per-foot sequence follows this order)."""
JOINT_GROUPS: tuple[str, ...] = ("trunk", "neck", "arms", "legs")
"""The joint groups of a description, in actuator order."""
LEG_ROLES: tuple[str, ...] = ("hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
"""The leg joints the stance solver moves (MuJoCo's convention: x forward, y left, z up;
knee flexion positive about +y, hip and ankle pitch about +y, roll about +x)."""
DEFAULT_ROBOT = "humanoid"
"""The robot of every world unless ``--robot`` names another."""


class InvalidRobot(InvalidValue):
    """A robot description that cannot be used (one line: the file and what is wrong)."""


@dataclass(frozen=True)
class Foot:
    """One foot.

    Attributes:
        body: the model body that carries the foot's force/torque sensor (the sole
            plate); the sole site and contact box are attached to it.
        sole_length, sole_width: the sole rectangle [m] (heel to toe, side to side).
        sole_centre: the centre of the sole's bottom face in ``body``'s frame [m].
    """

    body: str
    sole_length: float
    sole_width: float
    sole_centre: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Robot:
    """A humanoid the worlds can be built from (read by :func:`load_robot`).

    Attributes:
        name: the robot's name (``--robot NAME``).
        path: the description file.
        model: ``"generated"`` or the resolved MJCF/URDF path.
        summary: one line about the robot.
        root_body: the body of the floating base (the pelvis).
        imu_body: the body the IMU is fixed to (the chest); ``imu_pos`` its position
            there [m]; the IMU's axes are the body's.
        head_body: the head (``--push head:...``).
        groups: actuated joints by group (:data:`JOINT_GROUPS`).
        torque_limits: per-joint overrides of the model's limits [N·m].
        feet: :class:`Foot` by side.
        legs: the leg joints by side and role (:data:`LEG_ROLES`).
        knee_bend: the nominal stance's knee flexion [rad].
        stance_joints: other joints' nominal angles [rad] (arms, ...); joints not
            named stay at zero.
        mirror: for a joint by role, whether the right side's angle is the left's
            negated (roll joints) -- see :meth:`leg_angles`.
    """

    name: str
    path: Path
    model: str
    summary: str
    root_body: str
    imu_body: str
    imu_pos: tuple[float, float, float]
    head_body: str
    groups: dict[str, tuple[str, ...]]
    torque_limits: dict[str, float]
    feet: dict[str, Foot]
    legs: dict[str, dict[str, str]]
    knee_bend: float
    stance_joints: dict[str, float]

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        """All actuated joints, in actuator order (groups in :data:`JOINT_GROUPS` order)."""
        return tuple(j for g in JOINT_GROUPS for j in self.groups.get(g, ()))

    @property
    def leg_joints(self) -> tuple[str, ...]:
        """The joints of the ``legs`` group."""
        return self.groups.get("legs", ())

    @property
    def generated(self) -> bool:
        """Whether this is the humanoid ipcontrol generates itself."""
        return self.model == "generated"

    def leg_angles(self, knee_bend: float, roll: float, hip: float) -> dict[str, float]:
        """The stance solver's leg angles: hip roll ``±roll`` (the left leg abducts
        with +roll, the right with −roll), ankle roll the opposite, hip pitch ``hip``,
        knee ``knee_bend``, ankle pitch ``−knee_bend − hip`` (soles parallel to the
        pelvis)."""
        out: dict[str, float] = {}
        for side, s in (("left", 1.0), ("right", -1.0)):
            leg = self.legs[side]
            out[leg["hip_roll"]] = s * roll
            out[leg["ankle_roll"]] = -s * roll
            out[leg["hip_pitch"]] = hip
            out[leg["knee"]] = knee_bend
            out[leg["ankle_pitch"]] = -knee_bend - hip
        return out


def example_robot_data_dir() -> Path | None:
    """The ``robots`` folder of the ``example-robot-data`` package, or None when it is
    not installed (it installs under ``site-packages/cmeel.prefix``)."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    return None


def _robots_dir() -> Path:
    return Path(str(resources.files("ipcontrol.world").joinpath("robots")))


def robot_names() -> tuple[str, ...]:
    """The robots shipped with the package (``robots/*.toml``), the default first."""
    names = sorted(p.stem for p in _robots_dir().glob("*.toml"))
    return tuple(sorted(names, key=lambda n: n != DEFAULT_ROBOT))


def _fail(path: Path, message: str) -> InvalidRobot:
    return InvalidRobot(f"robot description {path}: {message}")


def _get(table: dict[str, Any], key: str, path: Path, where: str, kind: type | tuple[type, ...]) -> Any:
    if key not in table:
        return _missing(path, f"{where}{key}")
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise _fail(path, f"{where}{key} has the wrong type ({type(value).__name__})")
    return value


def _missing(path: Path, key: str) -> Any:
    raise _fail(path, f"missing {key}")


def _vec3(value: object, path: Path, key: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3 or not all(isinstance(v, int | float) for v in value):
        raise _fail(path, f"{key} must be three numbers")
    return (float(value[0]), float(value[1]), float(value[2]))


def _positive(value: object, path: Path, key: str) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0 or value != value:
        raise _fail(path, f"{key} must be a positive number, got {value!r}")
    return float(value)


def _resolve_model(spec: str, path: Path) -> str:
    """``generated``, ``example-robot-data:REL`` (a file of the ``example-robot-data``
    package's robots folder) or a path relative to the description."""
    if spec == "generated":
        return spec
    if spec.startswith("example-robot-data:"):
        base = example_robot_data_dir()
        if base is None:
            raise _fail(path, "needs the example-robot-data package (pip install 'ipcontrol[robots]')")
        target = base / spec.split(":", 1)[1]
    else:
        target = (path.parent / spec).resolve()
    if not target.is_file():
        raise _fail(path, f"model file {target} does not exist")
    if target.suffix.lower() not in (".xml", ".urdf", ".mjcf"):
        raise _fail(path, f"model file {target} is neither MJCF (.xml) nor URDF (.urdf)")
    return str(target)


def parse_robot(path: Path) -> Robot:
    """Read and check the description file ``path`` (its names are checked against
    the model by :func:`ipcontrol.world.robot_mjcf.robot_xml`).

    Raises:
        InvalidRobot: a missing file, a malformed table, a non-positive size or limit.
    """
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _fail(path, f"not valid TOML ({exc})") from None
    name = _get(data, "name", path, "", str)
    model = _resolve_model(_get(data, "model", path, "", str), path)
    joints = _get(data, "joints", path, "", dict)
    groups: dict[str, tuple[str, ...]] = {}
    for g, names in joints.items():
        if g not in JOINT_GROUPS:
            raise _fail(path, f"unknown joint group {g!r} (valid: {', '.join(JOINT_GROUPS)})")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise _fail(path, f"joints.{g} must be a list of joint names")
        groups[g] = tuple(names)
    if not groups.get("legs"):
        raise _fail(path, "joints.legs names no joint")
    every = [j for g in JOINT_GROUPS for j in groups.get(g, ())]
    dup = sorted({j for j in every if every.count(j) > 1})
    if dup:
        raise _fail(path, f"joint {dup[0]!r} is listed twice")
    limits_table = data.get("torque_limits", {})
    if not isinstance(limits_table, dict):
        raise _fail(path, "torque_limits must be a table")
    limits = {}
    for j, v in limits_table.items():
        if j not in every:
            raise _fail(path, f"torque_limits names {j!r}, which is not an actuated joint")
        limits[j] = _positive(v, path, f"torque_limits.{j}")
    imu = _get(data, "imu", path, "", dict)
    feet_table = _get(data, "feet", path, "", dict)
    feet = {}
    for side in SIDES:
        ft = feet_table.get(side)
        if not isinstance(ft, dict):
            raise _fail(path, f"missing feet.{side}")
        if "sensor_body" not in ft:
            raise _fail(path, f"feet.{side} has no sensor_body (the body carrying its force/torque sensor)")
        sole = ft.get("sole")
        if not isinstance(sole, list) or len(sole) != 2:
            raise _fail(path, f"feet.{side}.sole must be [length, width]")
        feet[side] = Foot(
            body=_get(ft, "sensor_body", path, f"feet.{side}.", str),
            sole_length=_positive(sole[0], path, f"feet.{side}.sole length"),
            sole_width=_positive(sole[1], path, f"feet.{side}.sole width"),
            sole_centre=_vec3(ft.get("sole_centre", [0.0, 0.0, 0.0]), path, f"feet.{side}.sole_centre"),
        )
    legs_table = _get(data, "legs", path, "", dict)
    legs: dict[str, dict[str, str]] = {}
    for side in SIDES:
        lt = legs_table.get(side)
        if not isinstance(lt, dict):
            raise _fail(path, f"missing legs.{side}")
        legs[side] = {}
        for role in LEG_ROLES:
            joint = _get(lt, role, path, f"legs.{side}.", str)
            if joint not in groups["legs"]:
                raise _fail(path, f"legs.{side}.{role} = {joint!r} is not in joints.legs")
            legs[side][role] = joint
    stance = data.get("stance", {})
    if not isinstance(stance, dict):
        raise _fail(path, "stance must be a table")
    knee = stance.get("knee_bend", 0.35)
    if not isinstance(knee, int | float) or not 0.0 < knee < 2.0:
        raise _fail(path, f"stance.knee_bend must be in (0, 2) rad, got {knee!r}")
    joints_pose = stance.get("joints", {})
    if not isinstance(joints_pose, dict):
        raise _fail(path, "stance.joints must be a table")
    for j, v in joints_pose.items():
        if j not in every:
            raise _fail(path, f"stance.joints names {j!r}, which is not an actuated joint")
        if not isinstance(v, int | float):
            raise _fail(path, f"stance.joints.{j} must be a number")
    return Robot(
        name=name,
        path=path,
        model=model,
        summary=str(data.get("summary", "")),
        root_body=_get(data, "root_body", path, "", str),
        imu_body=_get(imu, "body", path, "imu.", str),
        imu_pos=_vec3(imu.get("pos", [0.0, 0.0, 0.0]), path, "imu.pos"),
        head_body=str(data.get("head_body", "")),
        groups=groups,
        torque_limits=limits,
        feet=feet,
        legs=legs,
        knee_bend=float(knee),
        stance_joints={j: float(v) for j, v in joints_pose.items()},
    )


@functools.lru_cache(maxsize=32)
def _load(key: str) -> Robot:
    candidate = _robots_dir() / f"{key}.toml"
    if candidate.is_file():
        return parse_robot(candidate)
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        return parse_robot(path)
    raise InvalidChoice("robot", key, robot_names())


def load_robot(robot: str | Path | Robot | None = None) -> Robot:
    """The robot named ``robot`` (a shipped name, or the path of a description file;
    default :data:`DEFAULT_ROBOT`).

    Raises:
        InvalidChoice: an unknown name that is not a file either.
        InvalidRobot: a description that cannot be used.
    """
    if isinstance(robot, Robot):
        return robot
    key = str(robot) if robot is not None else DEFAULT_ROBOT
    if not isinstance(robot, Path) and "/" not in key and not key.endswith(".toml"):
        return _load(key)
    return _load(str(Path(key).resolve()))
