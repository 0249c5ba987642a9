"""S4 (thesis §6.1.2) under the hardware's error budget
(:data:`ipcontrol.tasks.seesaw.budget.HARDWARE_BUDGET`): each adaptation of §5.4
removed in turn, unperturbed and perturbed, on both plants and several seeds --
whether "removing the initial RHS offsets or the inertia diagonal offset fails at
once" holds once the simulated errors are the hardware's.

``ipcontrol reproduce seesaw-S4-budget`` runs it
(:mod:`ipcontrol.experiments.seesaw_reproduce`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.seesaw import ABLATED, ScenarioOutcome, run_scenario, scenario_config
from ipcontrol.sim.config import SignalNoise, TrialConfig
from ipcontrol.tasks.seesaw.budget import HARDWARE_BUDGET, ErrorBudget

__all__ = ["apply_budget", "budget_ablation", "budget_parts", "com_model_error_m", "plot_budget_ablation"]


def budget_parts(b: ErrorBudget = HARDWARE_BUDGET) -> dict[str, Any]:
    """The parts :func:`apply_budget` applies, their values and sources (JSON-friendly)."""
    out: dict[str, Any] = {}
    for key in ("umbilical_n", "ankle_zero_offset_rad", "mass_error", "com_error_m", "torque_scale_error", "delays_ms"):
        out[key] = {"value": getattr(b, key), "source": b.sources.get(key, "")}
    out["signals"] = {"value": "realistic_signals", "source": b.sources.get("signals", "")}
    return out


def apply_budget(config: TrialConfig, b: ErrorBudget = HARDWARE_BUDGET) -> TrialConfig:
    """``config`` with every error of ``b``: the umbilical, the ankle-roll zero
    offsets (added to any others), the mass error on the controller's whole model,
    the CoM model error, the torque output scale and the sensor delays
    (their noise kept)."""
    offsets = dict(config.joint_zero_offsets_rad)
    for joint in ("left_ankle_roll", "right_ankle_roll"):
        offsets[joint] = b.ankle_zero_offset_rad
    signals = dict(config.signals)
    for name, ms in b.delays_ms.items():
        signals[name] = dataclasses.replace(signals.get(name, SignalNoise()), delay_ms=ms)
    changes: dict[str, Any] = {
        "umbilical_n": b.umbilical_n,
        "joint_zero_offsets_rad": offsets,
        "mass_error": b.mass_error,
        "mass_error_scope": "controller",
        "com_offset_m": b.com_error_m,
        "signals": signals,
        "torque_scale_error": b.torque_scale_error,
    }
    return config.replace(**changes)


def com_model_error_m(config: TrialConfig) -> float:
    """The lateral CoM error of the controller's model at the trial's start pose
    (model CoM minus the plant's, world x) [m]: what the mass error alone does."""
    import mujoco

    from ipcontrol.sim.context import model_errors_for, plant_world_for

    plant = plant_world_for(config)
    errors = model_errors_for(config, plant)
    model = errors.perturbed(plant)
    out = []
    for world in (plant, model):
        d = world.new_data()
        d.qpos[:] = (
            world.stance_qpos_at(config.initial_board_angle_rad)
            if config.initial_board_angle_rad
            else world.stance_qpos()
        )
        mujoco.mj_kinematics(world.model, d)
        mujoco.mj_comPos(world.model, d)
        root = world.model.body("pelvis").id
        out.append(float(d.subtree_com[root][0]))
    return out[1] - out[0]


def budget_ablation(
    plant: str, seeds: Sequence[int], b: ErrorBudget = HARDWARE_BUDGET, duration_s: float | None = None
) -> list[ScenarioOutcome]:
    """S4 under ``b``: every adaptation of :data:`ABLATED` removed in turn (and none),
    unperturbed and perturbed, for each seed."""
    rows = []
    for seed in seeds:
        for removed in ((), *((a,) for a in ABLATED)):
            for perturbed in (False, True):
                cfg = scenario_config(
                    "S4", plant, seed=seed, duration_s=duration_s, disable=removed, perturbed=perturbed
                )
                rows.append(run_scenario(apply_budget(cfg, b), "S4", removed, perturbed)[0])
    return rows


def plot_budget_ablation(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """One panel per plant: for each removed adaptation, the time each trial lasted
    (balanced: the full length), unperturbed and perturbed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plants = sorted({r["plant"] for r in rows})
    removed = ["none", *ABLATED]
    fig, axes = plt.subplots(1, len(plants), figsize=(6 * len(plants), 3.5), squeeze=False, sharey=True)
    for ax, plant in zip(axes[0], plants, strict=True):
        for offset, perturbed, colour in ((-0.15, False, "C0"), (0.15, True, "C3")):
            for i, name in enumerate(removed):
                sel = [
                    r
                    for r in rows
                    if r["plant"] == plant
                    and r["perturbed"] == perturbed
                    and (list(r["disabled"]) or ["none"])[0] == name
                ]
                lasted = [r["failure_time_s"] if r["failure_time_s"] is not None else 6.0 for r in sel]
                ax.scatter(np.full(len(lasted), i + offset), lasted, c=colour, s=18)
        ax.scatter([], [], c="C0", label="unperturbed")
        ax.scatter([], [], c="C3", label="80 N push at 3 s")
        ax.set_xticks(range(len(removed)), removed, rotation=30, fontsize=7)
        ax.set_title(f"{plant} plant", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("balanced until [s] (6: the whole trial)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("S4 under the hardware error budget: each adaptation removed")
    fig.tight_layout()
    save_figure(fig, path)
    return path
