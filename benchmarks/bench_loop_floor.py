"""The trial loop's parts outside the trial: what MuJoCo's own calls cost per tick (the
floor of the plant) and what the loop's sensing parts cost when the controller does
not run between them.

One trial (``TASK/PLANT/CONTROLLER``, default ``bongo/ideal/rhc``, 3 s) is run; its
recorded torques are then replayed through a fresh plant of the same configuration
(the replay visits the trial's ``qpos`` bit for bit, checked at every tick), twice:

1. the plant's own sequence of MuJoCo calls written out (``mj_forward`` of the refresh,
   then per 1 ms tick the first sub-step's ``mj_forwardSkip`` from ``mjSTAGE_VEL`` and
   integration, the other sub-steps' checks, ``mj_forwardSkip`` and integration), each
   call timed on its own: the plant's floor, no Python around it;
2. ``Plant.refresh``, ``SensorSuite.read``, the estimator, the tick monitor and
   ``Plant.step`` as the loop calls them, each timed: the same parts as in
   ``bench_trial.py --breakdown``, without the controller's working set between them.

Thread CPU time (``time.thread_time_ns``), median per tick [µs]; the machine and the
1-minute load average are recorded.  Writes ``benchmarks/results/loop_floor.json``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ipcontrol.estimation.factory import make_estimator  # noqa: E402
from ipcontrol.estimation.kinematic import EstimatedState  # noqa: E402
from ipcontrol.experiments import run_trial  # noqa: E402
from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.sim import TrialConfig  # noqa: E402
from ipcontrol.sim._monitor import TickMonitor  # noqa: E402
from ipcontrol.sim.context import controller_context, plant_world_for  # noqa: E402
from ipcontrol.sim.failures import FailureDetector  # noqa: E402
from ipcontrol.sim.plant import Plant  # noqa: E402
from ipcontrol.sim.sensors import SensorSuite  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "loop_floor.json"


def _median_us(ns: list[int]) -> float:
    return float(np.median(ns)) * 1e-3


def floor(task: str, plant_name: str, controller: str, duration: float) -> dict[str, Any]:
    cfg = TrialConfig(task=task, plant=plant_name, controller=controller, duration_s=duration)
    run_trial(cfg.replace(duration_s=0.2))  # warm-up: every kernel compiled or loaded
    trace = run_trial(cfg).trace
    world = plant_world_for(cfg)
    joints = world.actuated_joints
    taus = np.column_stack([trace[f"tau.{j}"] for j in joints])
    qposes = np.column_stack([trace[f"qpos.{i}"] for i in range(world.nq)])
    n = len(trace) - 1

    # 1) the plant's MuJoCo calls, each timed on its own
    plant = Plant(world, cfg)
    m, d = plant.model, plant.data
    assert plant._integrate is not None, "the floor replay needs a known integrator"
    integrate = plant._integrate
    calls: dict[str, list[int]] = {
        "mj_forward (refresh)": [],
        "mj_forwardSkip from mjSTAGE_VEL, no sensors (first sub-step)": [],
        "mj_forwardSkip, no sensors (later sub-steps)": [],
        "integration (all sub-steps)": [],
        "mj_checkPos + mj_checkVel + mj_checkAcc (all sub-steps)": [],
    }
    clock = time.thread_time_ns

    def timed(label: str, fn: Any, *args: Any) -> None:
        t0 = clock()
        fn(*args)
        calls[label].append(clock() - t0)

    checks = [0] * n
    integ = [0] * n
    for k in range(n):
        if qposes[k].tobytes() != d.qpos.tobytes():
            raise RuntimeError(f"the replay left the trial's trajectory at tick {k}")
        plant.disturbances.apply(d, float(d.time))
        timed("mj_forward (refresh)", mujoco.mj_forward, m, d)
        np.minimum(np.maximum(taus[k], plant._lo, out=d.ctrl), plant._hi, out=d.ctrl)
        for sub in range(plant.substeps):
            plant.disturbances.apply(d, float(d.time))
            t0 = clock()
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            checks[k] += clock() - t0
            if sub == 0:
                timed("mj_forwardSkip from mjSTAGE_VEL, no sensors (first sub-step)", mujoco.mj_forwardSkip, m, d, 2, 1)
            else:
                timed("mj_forwardSkip, no sensors (later sub-steps)", mujoco.mj_forwardSkip, m, d, 0, 1)
            t0 = clock()
            mujoco.mj_checkAcc(m, d)
            t1 = clock()
            integrate(m, d)
            integ[k] += clock() - t1
            checks[k] += t1 - t0
    calls["integration (all sub-steps)"] = integ
    calls["mj_checkPos + mj_checkVel + mj_checkAcc (all sub-steps)"] = checks
    per_tick = {label: _median_us(ns) * (len(ns) / n) for label, ns in calls.items()}

    # 2) the loop's sensing parts as the loop calls them, without the controller
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(3)[1])
    plant = Plant(world, cfg)
    sensors = SensorSuite(world, cfg, rng)
    context = controller_context(cfg, world, builds_models=True)
    estimator = make_estimator(cfg.estimator, context.world, cfg.observation_model, cfg.joint_velocity_cutoff_hz)
    monitor = TickMonitor(world, FailureDetector(world, cfg.failure), plant.data)
    state = EstimatedState(0.0, np.zeros(context.world.nq), np.zeros(context.world.nv), None)
    block, prop = np.zeros((2, 7)), np.zeros(6)
    parts: dict[str, list[int]] = {
        k: [] for k in ("plant.refresh", "sensors.read", "estimator", "monitor", "plant.step")
    }
    for k in range(n):
        if qposes[k].tobytes() != plant.data.qpos.tobytes():
            raise RuntimeError(f"the replay left the trial's trajectory at tick {k}")
        t0 = clock()
        plant.refresh()
        t1 = clock()
        meas = sensors.read(plant.data)
        t2 = clock()
        if estimator is not None:
            estimator.estimate(meas, state)
        t3 = clock()
        truth = sensors.last_truth
        assert truth is not None
        monitor.check(truth.foot_force, truth.foot_moment, truth.plate_force_z, plant.unstable(), block, prop)
        t4 = clock()
        plant.step(taus[k])
        t5 = clock()
        for label, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            parts[label].append(dt)
    return {
        "task": task,
        "plant": plant_name,
        "controller": controller,
        "ticks": n,
        "substeps": plant.substeps,
        "mujoco_calls_median_us_per_tick": per_tick,
        "mujoco_floor_us_per_tick": float(sum(per_tick.values())),
        "loop_parts_outside_trial_median_us": {label: _median_us(ns) for label, ns in parts.items()},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="bongo/ideal/rhc", help="TASK/PLANT/CONTROLLER")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds of the trial")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    parts = args.case.split("/")
    if len(parts) != 3:
        parser.error(f"--case must be TASK/PLANT/CONTROLLER, got {args.case!r}")
    load_before = os.getloadavg()[0]
    res = {
        "benchmark": "loop_floor",
        "machine": machine_info(),
        "load_average_1min_before": load_before,
        **floor(parts[0], parts[1], parts[2], args.duration),
        "load_average_1min_after": os.getloadavg()[0],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    for label, us in res["mujoco_calls_median_us_per_tick"].items():
        print(f"{label:62s} {us:7.1f} µs/tick")
    print(f"{'MuJoCo floor of the plant':62s} {res['mujoco_floor_us_per_tick']:7.1f} µs/tick")
    for label, us in res["loop_parts_outside_trial_median_us"].items():
        print(f"{label + ' (outside the trial)':62s} {us:7.1f} µs")
    print(f"load {load_before:.2f} -> {res['load_average_1min_after']:.2f}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
