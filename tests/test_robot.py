"""Robot descriptions: the shipped ones, the props sized from them, and bad ones."""

from __future__ import annotations

from pathlib import Path

import pytest

from ipcontrol.cli import main
from ipcontrol.world import props as P
from ipcontrol.world.humanoid import ACTUATED_JOINTS, shipped_humanoid_xml
from ipcontrol.world.props import PropSizes
from ipcontrol.world.robot import DEFAULT_ROBOT, InvalidRobot, load_robot, parse_robot, robot_names
from ipcontrol.world.robot_mjcf import robot_scale, robot_summary, robot_xml
from ipcontrol.world.world import World

HUMANOID_TOML = Path(__file__).parents[1] / "src/ipcontrol/world/robots/humanoid.toml"


def test_shipped_robots_and_the_default() -> None:
    assert robot_names()[0] == DEFAULT_ROBOT == "humanoid"
    assert {"humanoid", "talos"} <= set(robot_names())
    humanoid = load_robot()
    assert humanoid is load_robot("humanoid")
    assert humanoid.generated
    assert humanoid.actuated_joints == ACTUATED_JOINTS
    assert robot_xml(humanoid) == shipped_humanoid_xml()


def test_the_generated_humanoid_keeps_its_numbers() -> None:
    humanoid = load_robot()
    assert robot_scale(humanoid) == 1.0
    sizes = PropSizes(robot_scale(humanoid))
    assert sizes.seesaw_pivot_height == P.SEESAW_PIVOT_HEIGHT_M
    assert sizes.roller_mass() == P.roller_mass()
    assert sizes.board_inertial() == P.board_inertial()
    assert sizes.seesaw_inertia() == P.seesaw_inertia()
    assert sizes.foot_spacing("bongo") == P.BONGO_FOOT_SPACING_M
    joints, mass, height = robot_summary(humanoid)
    assert (joints, mass) == (34, pytest.approx(92.0))
    assert 1.5 < height < 1.65
    w = World.load("stand")
    assert w.robot is humanoid and w.actuated_joints == ACTUATED_JOINTS
    assert w.sole_half_size == (0.12, 0.05)
    assert w.body_id("pelvis") == w.root_body == w.model.body("pelvis").id


def test_props_scale_with_the_robot() -> None:
    s = PropSizes(1.1)
    assert s.board_length == pytest.approx(1.1 * P.BOARD_LENGTH_M)
    assert s.roller_radius == pytest.approx(1.1 * P.ROLLER_RADIUS_M)
    assert s.seesaw_mass == pytest.approx(1.21 * P.SEESAW_MASS_KG)
    assert s.seesaw_thickness == P.SEESAW_THICKNESS_M
    # the pivot height still puts each end on the floor at the limit
    h = (s.seesaw_length / 2) * P.math.sin(P.SEESAW_HALF_RANGE_RAD) + (P.SEESAW_THICKNESS_M / 2) * P.math.cos(
        P.SEESAW_HALF_RANGE_RAD
    )
    assert s.seesaw_pivot_height == pytest.approx(h)


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    text = HUMANOID_TOML.read_text()
    assert old in text
    out = tmp_path / "bad.toml"
    out.write_text(text.replace(old, new).replace('model = "generated"', 'model = "robot.xml"'))
    (tmp_path / "robot.xml").write_text(shipped_humanoid_xml())
    return out


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('"left_knee"', '"left_kneee"', "unknown joint 'left_kneee'"),
        ('sensor_body = "left_sole"', 'sensor_body = "left_shoe"', "feet.left.sensor_body 'left_shoe' is not a body"),
        ('sensor_body = "right_sole"\n', "\n", "feet.right has no sensor_body"),
        ("knee_bend = 0.35", "knee_bend = 0.35\n[torque_limits]\nleft_knee = -5", "must be a positive number"),
        ('model = "generated"', 'model = "generated"', ""),
    ],
)
def test_bad_descriptions_say_what_is_wrong(tmp_path: Path, old: str, new: str, message: str) -> None:
    path = _edit(tmp_path, old, new)
    if not message:  # the unchanged description (of an MJCF file) is fine
        assert load_robot(path).actuated_joints == ACTUATED_JOINTS
        return
    with pytest.raises(InvalidRobot, match=message) as err:
        World.load("stand", robot=str(path))
    assert "\n" not in str(err.value)


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidRobot, match="no such file"):
        parse_robot(tmp_path / "none.toml")
    path = tmp_path / "r.toml"
    path.write_text(HUMANOID_TOML.read_text().replace('model = "generated"', 'model = "nowhere.urdf"'))
    with pytest.raises(InvalidRobot, match=r"nowhere\.urdf does not exist"):
        load_robot(path)


def test_cli_robots_and_bad_robot_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robots", "humanoid"]) == 0
    out = capsys.readouterr().out
    assert "humanoid" in out and "34" in out and "92.0" in out
    assert main(["robots", "no_such_robot"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown robot 'no_such_robot'" in err
    bad = _edit(tmp_path, '"left_knee"', '"left_kneee"')
    assert main(["model", "stand", "--robot", str(bad), "--list"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown joint" in err
    assert main(["run", "stand", "--robot", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()
