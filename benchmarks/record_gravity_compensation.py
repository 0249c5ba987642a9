"""Record the constrained gravity compensation's torques on a fixed set of states, for
``tests/test_gravity_compensation.py`` to check a later tree against.

Worlds: ``stand``, ``bongo`` (board free) and ``bongo`` with the board locked (ideal
plant).  States per world: the stance at rest, then seeded draws of the actuated joint
angles about the stance (σ 0.05 rad) and of every velocity (σ 0.3 in qvel's units);
every third draw also with a replaced bias (the state's bias minus a seeded
generalized force, σ 5 N or N·m: the torques that hold an external force).  Stored:
each state's ``qpos``, ``qvel``, the replaced bias where used, the torques, and the
CPU, NumPy and MuJoCo versions of the recording (bit for bit is asked only there).

Run it with the tree to record first on the path, e.g. an untouched copy of a commit::

    mkdir /tmp/base && git archive HEAD | tar -x -C /tmp/base
    PYTHONPATH=/tmp/base/src .venv/bin/python benchmarks/record_gravity_compensation.py \
        --out tests/data/gravity_compensation_<commit>.npz
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.dynamics.gravity import gravity_compensation
from ipcontrol.experiments.machine import machine_info
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

WORLDS: dict[str, tuple[str, bool]] = {
    "stand": ("stand", False),
    "bongo": ("bongo", False),
    "bongo_locked": ("bongo", True),
}
"""Recorded world name: (task, board locked)."""
DRAWS = 12
SEED = 27


def world_of(name: str) -> World:
    """The recorded world ``name`` (one of :data:`WORLDS`)."""
    task, locked = WORLDS[name]
    return World(world_xml(task, "ideal", PhysicsOptions(board_locked=locked)))


def states(world: World, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """``(qpos, qvel, bias or None)`` of the recorded states (module docstring); the
    bias replacement is drawn here, subtracted from the state's bias by the caller."""
    q0 = world.stance_qpos()
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = [(q0, np.zeros(world.nv), None)]
    for k in range(DRAWS):
        q = q0.copy()
        q[world.actuated_qpos] += rng.normal(0.0, 0.05, len(world.actuated_qpos))
        v = rng.normal(0.0, 0.3, world.nv)
        f = rng.normal(0.0, 5.0, world.nv) if k % 3 == 2 else None
        out.append((q, v, f))
    return out


def record() -> dict[str, Any]:
    rng = np.random.default_rng(SEED)
    rec: dict[str, Any] = {}
    for name in WORLDS:
        world = world_of(name)
        dyn = DynamicsModel(world)
        unact = np.setdiff1d(np.arange(world.nv), world.actuated_dofs)
        qs, vs, fs, has_f, taus = [], [], [], [], []
        for q, v, f in states(world, rng):
            st = dyn.state(q, v)
            bias = None if f is None else st.bias - f
            taus.append(gravity_compensation(st, unact, bias=bias))
            qs.append(q)
            vs.append(v)
            fs.append(np.zeros(world.nv) if f is None else f)
            has_f.append(f is not None)
        rec[f"{name}_qpos"], rec[f"{name}_qvel"] = np.array(qs), np.array(vs)
        rec[f"{name}_force"], rec[f"{name}_has_force"] = np.array(fs), np.array(has_f)
        rec[f"{name}_tau"] = np.array(taus)
    info = machine_info()
    rec["cpu"], rec["numpy"], rec["mujoco"] = (
        np.array(info["cpu"]),
        np.array(np.__version__),
        np.array(mujoco.__version__),
    )
    return rec


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="the .npz to write")
    args = parser.parse_args()
    np.savez_compressed(args.out, **record())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
