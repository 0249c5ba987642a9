"""docs/robots.md's worked example: a third humanoid (the generated one without arms,
legs 15 % longer) from an MJCF file and its description, standing through a push."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from ipcontrol import run_trial
from ipcontrol.cli import main
from ipcontrol.sim import Push, TrialConfig
from ipcontrol.world.robot import load_robot
from ipcontrol.world.robot_mjcf import robot_scale, robot_summary
from ipcontrol.world.world import World

DOC = Path(__file__).parents[1] / "docs" / "robots.md"


@pytest.fixture(scope="module")
def armless(tmp_path_factory: pytest.TempPathFactory) -> Path:
    block = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)[0]
    folder = tmp_path_factory.mktemp("example")
    code = block.replace('Path("my_robot")', f"Path({str(folder / 'my_robot')!r})")
    exec(compile(code, str(DOC), "exec"), {})
    return folder / "my_robot" / "armless.toml"


def test_the_description_builds_a_different_robot(armless: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = load_robot(armless)
    joints, mass, _ = robot_summary(robot)
    assert joints == 20 and not robot.groups.get("arms")
    assert 80.0 < mass < 86.0  # 92 kg less two arms
    assert robot_scale(robot) == pytest.approx(1.15, abs=0.02)  # thighs and shanks 15 % longer
    w = World.load("bongo", robot=str(armless))
    assert w.nu == 20 and w.props.roller_radius == pytest.approx(robot_scale(robot) * 0.0762)
    assert main(["robots", str(armless)]) == 0
    assert "armless" in capsys.readouterr().out


def test_the_example_stands_through_a_push(armless: Path) -> None:
    config = TrialConfig(
        task="stand",
        controller="base",
        duration_s=1.5,
        pushes=(Push("pelvis", 40.0, 0.5, 0.2),),
        robot=str(armless),
    )
    r = run_trial(config)
    assert r.summary["balanced"], r.summary
    assert r.summary["robot"] == "armless"
    assert r.summary["min_cop_margin_m"] > 0.005
