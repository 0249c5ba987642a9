"""``ipcontrol robots``: the known robots with their joint count, mass and height."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_parser(sub: Any) -> None:
    """Add the ``robots`` command to the subcommands ``sub``."""
    parser = sub.add_parser(
        "robots",
        help="list the known robots (--robot NAME) with their joint count, mass and height",
        description=(
            "List the robots 'ipcontrol run/model/view --robot NAME' knows: the descriptions shipped "
            "with ipcontrol, or the file given, with the actuated joint count, total mass [kg] and "
            "height standing straight [m]. docs/robots.md describes the description files."
        ),
        allow_abbrev=False,
    )
    parser.add_argument("robot", nargs="*", metavar="NAME|FILE", help="robots to list (default: every known one)")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects instead of a table")
    parser.set_defaults(handler=run)


def rows(names: list[str]) -> list[dict[str, Any]]:
    """One row per robot: name, joints, mass_kg, height_m, model, summary."""
    from ipcontrol.world.robot import load_robot
    from ipcontrol.world.robot_mjcf import robot_summary

    out = []
    for name in names:
        robot = load_robot(name)
        joints, mass, height = robot_summary(robot)
        out.append(
            {
                "name": robot.name,
                "joints": joints,
                "mass_kg": round(mass, 2),
                "height_m": round(height, 3),
                "model": "generated" if robot.generated else robot.model,
                "summary": robot.summary,
            }
        )
    return out


def run(args: argparse.Namespace) -> int:
    """Print the robots; an unknown name or a bad description raises (exit 2)."""
    from ipcontrol.world.robot import robot_names

    table = rows(list(args.robot) or list(robot_names()))
    if args.json:
        print(json.dumps(table, indent=2))
        return 0
    print(f"{'robot':<12} {'joints':>6} {'mass [kg]':>10} {'height [m]':>11}  summary")
    for r in table:
        print(f"{r['name']:<12} {r['joints']:>6} {r['mass_kg']:>10.1f} {r['height_m']:>11.2f}  {r['summary']}")
    return 0
