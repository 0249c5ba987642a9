"""Seeded Policy Mixing problems shared by the solver tests (test_mixing_solve.py,
test_mixing_qp_fast.py, ...): the stance (or the stance on a tilted plank) with seeded joint
offsets and rates, the desired CoM shifted along x; and the options helper."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.options import apply_overrides
from ipcontrol.policies.mixing import MixingController, MixingOptions, MixingProblem
from ipcontrol.world import World


def mixing_options(changes: Mapping[str, Any] | None = None) -> MixingOptions:
    """The default options with ``changes`` (dotted keys, as ``--set`` takes them)."""
    return apply_overrides(MixingOptions(), dict(changes or {}))


def seeded_problems(
    task: str, board: float, options: MixingOptions, com_shift: float, seeds: tuple[int, ...]
) -> list[MixingProblem]:
    """One problem per seed on the ``ideal`` plant (the controller switched to its
    balancing phase on the first seed's state)."""
    world = World.load(task, "ideal")
    ctrl = MixingController(world, options)
    base = world.stance_qpos_at(board) if board else world.stance_qpos()
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        q = base.copy()
        q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
        v = np.zeros(world.nv)
        v[world.actuated_dofs] = 0.1 * rng.standard_normal(world.nu)
        est = EstimatedState(1.0, q, v, None)
        if seed == seeds[0]:
            ctrl._switch(est, ctrl.dynamics.state(q, v), board)
        dyn = ctrl.dynamics.state(q, v, 1.0)
        com = dyn.com[:2] + np.array([com_shift, 0.0])
        out.append(ctrl.build_problem(dyn, est, com, dyn.com_vel[:2], board))
    return out
