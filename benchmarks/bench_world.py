"""Physics speed of every task world and plant, and the per-tick dynamics layer.

Each world is stepped with the humanoid held in its stance by a stiff joint PD with
gravity compensation (``tau = Kp (q0 - q) - Kd v + qfrc_bias[actuated]``, updated
every 1 ms control tick, i.e. every two 0.5 ms physics steps), and put back to the
stance every simulated second (the held humanoid slowly tips off the bongo-board).
After a warm-up,
every ``mj_step`` is timed on its own; the PD update is not timed.  Reported: the
median and 99th percentile of the per-step time, steps per second (from the mean)
and the real-time factor.

The dynamics layer (:class:`ipcontrol.dynamics.DynamicsState`, one per tick) is
timed too when it can be imported; otherwise that part is skipped with a message.

Run: ``.venv/bin/python benchmarks/bench_world.py`` (writes
``benchmarks/results/world.json``; about half a minute).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ipcontrol.experiments.machine import machine_info
from ipcontrol.world import PLANTS, TASKS, World

RESULTS = Path(__file__).resolve().parent / "results" / "world.json"
TICK_S = 0.001
EPISODE_S = 1.0
"""The world is put back to its stance every this many seconds of simulation [s]."""
HOLD_KP, HOLD_KD = 3000.0, 60.0
HOLD_LIGHT_BANDWIDTH = 150.0  # [rad/s] gain cap for the light arm and neck joints
STIFF_PREFIXES = ("torso_", "hip_", "knee", "ankle_")


class StanceHold:
    """Stiff joint PD about the stance plus ``qfrc_bias`` (the same hold as
    ``tests/test_contact_fidelity.py``)."""

    def __init__(self, world: World, data: mujoco.MjData) -> None:
        self.world = world
        self.q0 = data.qpos[world.actuated_qpos].copy()
        M = np.zeros((world.nv, world.nv))
        mujoco.mj_fullM(world.model, data, M)
        mii = np.diag(M)[world.actuated_dofs]
        self.kp = np.full(world.nu, HOLD_KP)
        self.kd = np.full(world.nu, HOLD_KD)
        for i, name in enumerate(world.actuated_joints):
            if not name.removeprefix("left_").removeprefix("right_").startswith(STIFF_PREFIXES):
                self.kp[i] = min(HOLD_KP, mii[i] * HOLD_LIGHT_BANDWIDTH**2)
                self.kd[i] = 1.4 * np.sqrt(self.kp[i] * mii[i])

    def __call__(self, data: mujoco.MjData) -> None:
        w = self.world
        data.ctrl[:] = (
            self.kp * (self.q0 - data.qpos[w.actuated_qpos])
            - self.kd * data.qvel[w.actuated_dofs]
            + data.qfrc_bias[w.actuated_dofs]
        )


def _stats(samples_ns: list[int]) -> dict[str, float]:
    t = np.asarray(samples_ns, dtype=float) * 1e-3  # [µs]
    return {
        "n": len(samples_ns),
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "mean_us": float(np.mean(t)),
    }


def bench_physics(task: str, plant: str, steps: int, warmup: int) -> dict[str, Any]:
    """Time ``steps`` physics steps of one world after ``warmup`` steps."""
    t0 = time.perf_counter()
    world = World.load(task, plant)
    load_s = time.perf_counter() - t0
    m = world.model
    d = world.new_data()
    hold = StanceHold(world, d)
    nsub = round(TICK_S / m.opt.timestep)
    episode = round(EPISODE_S / m.opt.timestep)
    stance = world.stance_qpos()
    samples: list[int] = []
    step = 0
    drop = 0.0
    while len(samples) < steps:
        if step % episode == 0:  # back to the stance (the bongo-board is unstable)
            mujoco.mj_resetData(m, d)
            d.qpos[:] = stance
            mujoco.mj_forward(m, d)
        if step % nsub == 0:
            hold(d)
        t = time.perf_counter_ns()
        mujoco.mj_step(m, d)
        dt = time.perf_counter_ns() - t
        if step >= warmup:
            samples.append(dt)
        drop = max(drop, float(stance[2] - d.qpos[2]))
        step += 1
    if not np.all(np.isfinite(d.qpos)):
        raise RuntimeError(f"{task}/{plant}: the simulation diverged")
    out = _stats(samples)
    out.update(
        task=task,
        plant=plant,
        nq=int(m.nq),
        nv=int(m.nv),
        ncon=int(d.ncon),
        nefc=int(d.nefc),
        timestep_s=float(m.opt.timestep),
        steps_per_s=1e6 / out["mean_us"],
        realtime_factor=float(m.opt.timestep) / (out["mean_us"] * 1e-6),
        load_s=load_s,
        max_pelvis_drop_m=drop,
    )
    return out


def bench_dynamics_state(task: str, plant: str, ticks: int, warmup: int) -> dict[str, Any]:
    """Time building one :class:`ipcontrol.dynamics.DynamicsState` per control tick.

    Skips (returns ``{"skipped": reason}``) when the dynamics layer is unavailable."""
    try:
        from ipcontrol.dynamics import DynamicsModel, DynamicsState
    except ImportError as exc:
        return {"task": task, "plant": plant, "skipped": f"ipcontrol.dynamics.DynamicsState unavailable: {exc}"}
    world = World.load(task, plant)
    m = world.model
    d = world.new_data()
    hold = StanceHold(world, d)
    dyn = DynamicsModel(world)
    nsub = round(TICK_S / m.opt.timestep)
    samples: list[int] = []
    stance = world.stance_qpos()
    for tick in range(ticks + warmup):
        if tick % round(EPISODE_S / TICK_S) == 0:
            mujoco.mj_resetData(m, d)
            d.qpos[:] = stance
            mujoco.mj_forward(m, d)
        hold(d)
        t = time.perf_counter_ns()
        state = dyn.state_from(d)
        dt = time.perf_counter_ns() - t
        if tick >= warmup:
            samples.append(dt)
        mujoco.mj_step(m, d, nstep=nsub)
    if not isinstance(state, DynamicsState):
        raise TypeError(f"DynamicsModel.state_from returned {type(state).__name__}")
    out = _stats(samples)
    out.update(task=task, plant=plant, per_tick_budget_fraction=out["mean_us"] * 1e-6 / TICK_S)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=10000, help="timed physics steps per world (>= 1000)")
    parser.add_argument("--ticks", type=int, default=2000, help="timed DynamicsState ticks per world (>= 1000)")
    parser.add_argument("--warmup", type=int, default=200, help="untimed warm-up steps/ticks")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON file to write")
    args = parser.parse_args(argv)
    if args.steps < 1000 or args.ticks < 1000:
        parser.error("--steps and --ticks must be at least 1000")
    physics, dynamics = [], []
    for task in TASKS:
        for plant in PLANTS:
            r = bench_physics(task, plant, args.steps, args.warmup)
            physics.append(r)
            print(
                f"physics  {task:6s} {plant:7s} median {r['median_us']:7.1f} µs  p99 {r['p99_us']:7.1f} µs  "
                f"{r['steps_per_s']:8.0f} steps/s  x{r['realtime_factor']:5.1f} real time",
                flush=True,
            )
    for task in TASKS:
        for plant in PLANTS:
            r = bench_dynamics_state(task, plant, args.ticks, args.warmup)
            dynamics.append(r)
            if "skipped" in r:
                print(f"dynamics {task:6s} {plant:7s} skipped: {r['skipped']}", flush=True)
            else:
                print(
                    f"dynamics {task:6s} {plant:7s} median {r['median_us']:7.1f} µs  p99 {r['p99_us']:7.1f} µs  "
                    f"({100 * r['per_tick_budget_fraction']:.1f} % of a 1 ms tick)",
                    flush=True,
                )
    result = {
        "benchmark": "world",
        "machine": machine_info(),
        "settings": {"steps": args.steps, "ticks": args.ticks, "warmup": args.warmup, "tick_s": TICK_S},
        "physics": physics,
        "dynamics_state": dynamics,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
