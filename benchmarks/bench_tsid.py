"""TSID's whole-body QP step on the Talos humanoid (the issue-6 speed comparison).

Runs under the separate benchmark environment ``.venv-tsid`` (``benchmarks/tsid/setup_env.sh``;
TSID and pinocchio never enter the main ``.venv``).  The task set is TSID's standing
biped (its Talos demo, ``InverseDynamicsFormulationAccForce``), comparable to the
mixing controller's standing problem:

* two ``Contact6d`` (each sole: 4 corner points, friction cone μ = 0.3, 5 N <= f_z <= 1000 N,
  as rigid contacts, i.e. equality constraints on the sole acceleration),
* ``TaskComEquality`` (weight 1), ``TaskJointPosture`` (weight 1e-3) as costs,
* ``TaskActuationBounds`` (the URDF's effort limits) as inequalities,

solved by ``SolverHQuadProgFast`` (eiquadprog, TSID's default dense active-set solver).
x = [v̇ (38), f (24 corner forces)]: 62 unknowns on ``talos_reduced`` (32 joints).

Timed per step at seeded states near ``half_sitting`` (joints ±0.01 rad, rates ±0.05 rad/s),
``--ticks`` timed calls after a warm-up, median and p99 in µs:

``tsid.step``      ``computeProblemData`` (pinocchio's ``computeAllTerms``: M, h, Jacobians,
                   CoM, frames; then every task's and contact's rows) + ``solve`` +
                   ``getActuatorForces`` -- TSID's whole step;
``tsid.dynamics``  ``RobotWrapper.computeAllTerms`` alone (the part of the step that our
                   benchmark times separately as ``state``);
``tsid.solve``     ``solve`` alone on the assembled problem.

Each run also checks 16 solutions (status 0, torques finite and within their bounds, the
contacts carrying the weight: Σ f_z = m g within 10 %) and records the worst case.
Writes ``benchmarks/results/tsid.json``; run under ``.venv-tsid``
(``.venv-tsid/bin/python benchmarks/bench_tsid.py``) or by ``make bench-tsid``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "tsid.json"

# Talos sole (TSID's demo configuration): corners relative to the ankle frame
LXP, LXN, LYP, LYN, LZ = 0.10, 0.05, 0.065, 0.065, 0.107
MU, F_MIN, F_MAX = 0.3, 5.0, 1000.0
RF, LF = "leg_right_6_joint", "leg_left_6_joint"
W_COM, W_POSTURE, W_FORCE_REF = 1.0, 1e-3, 1e-5
KP_CONTACT, KP_COM, KP_POSTURE = 10.0, 10.0, 10.0


def talos_paths() -> tuple[Path, Path, Path]:
    """(urdf, srdf, package dir) of example-robot-data's ``talos_reduced``."""
    import site

    for sp in site.getsitepackages():
        root = Path(sp) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        urdf = root / "talos_data" / "robots" / "talos_reduced.urdf"
        if urdf.exists():
            return urdf, root / "talos_data" / "srdf" / "talos.srdf", root.parent.parent
    raise FileNotFoundError("example-robot-data's talos_reduced.urdf not found; run benchmarks/tsid/setup_env.sh")


def _time(fn: Callable[[int], Any], n: int, warmup: int) -> dict[str, float]:
    for i in range(warmup):
        fn(i)
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        ts[i] = (time.perf_counter_ns() - t0) * 1e-3
    return {
        "median_us": float(np.median(ts)),
        "p90_us": float(np.percentile(ts, 90)),
        "p99_us": float(np.percentile(ts, 99)),
        "mean_us": float(ts.mean()),
    }


def build() -> dict[str, Any]:
    """The Talos standing problem; returns the TSID objects."""
    import pinocchio as pin

    urdf, srdf, _pkg = talos_paths()
    # parse the URDF with pinocchio before tsid is imported (a MemoryError in the URDF
    # parser was seen here with the opposite order)
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    pin.loadReferenceConfigurations(model, str(srdf), False)
    q0 = np.array(model.referenceConfigurations["half_sitting"])
    import tsid

    robot = tsid.RobotWrapper(model, False)
    nv = robot.nv
    v0 = np.zeros(nv)
    inv = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
    inv.computeProblemData(0.0, q0, v0)
    data = inv.data()
    corners = np.ones((3, 4)) * -LZ
    corners[0, :] = [-LXN, -LXN, LXP, LXP]
    corners[1, :] = [-LYN, LYP, -LYN, LYP]
    normal = np.array([0.0, 0.0, 1.0])
    contacts = []
    for name, frame in (("contact_rfoot", RF), ("contact_lfoot", LF)):
        c = tsid.Contact6d(name, robot, frame, corners, normal, MU, F_MIN, F_MAX)
        c.setKp(KP_CONTACT * np.ones(6))
        c.setKd(2.0 * np.sqrt(KP_CONTACT) * np.ones(6))
        c.setReference(robot.framePosition(data, model.getFrameId(frame)))
        inv.addRigidContact(c, W_FORCE_REF)
        contacts.append(c)
    com = tsid.TaskComEquality("task-com", robot)
    com.setKp(KP_COM * np.ones(3))
    com.setKd(2.0 * np.sqrt(KP_COM) * np.ones(3))
    inv.addMotionTask(com, W_COM, 1, 0.0)
    posture = tsid.TaskJointPosture("task-posture", robot)
    posture.setKp(KP_POSTURE * np.ones(nv - 6))
    posture.setKd(2.0 * np.sqrt(KP_POSTURE) * np.ones(nv - 6))
    inv.addMotionTask(posture, W_POSTURE, 1, 0.0)
    tau_max = np.array(model.effortLimit[-robot.na :])
    bounds = tsid.TaskActuationBounds("task-actuation-bounds", robot)
    bounds.setBounds(-tau_max, tau_max)
    inv.addActuationTask(bounds, 1.0, 0, 0.0)
    com_ref = np.array(robot.com(data))
    traj_com = tsid.TrajectoryEuclidianConstant("traj_com", com_ref)
    traj_posture = tsid.TrajectoryEuclidianConstant("traj_joint", q0[7:])
    samples = [traj_com.computeNext(), traj_posture.computeNext()]
    com.setReference(samples[0])
    posture.setReference(samples[1])
    solver = tsid.SolverHQuadProgFast("qp solver")
    solver.resize(inv.nVar, inv.nEq, inv.nIn)
    return {
        "pin": pin,
        "tsid": tsid,
        "model": model,
        "robot": robot,
        "inv": inv,
        "solver": solver,
        "q0": q0,
        "nv": nv,
        "na": robot.na,
        # the formulation keeps references to these: they must outlive it
        "keep": [contacts, com, posture, bounds, traj_com, traj_posture, samples],
    }


def states(q0: np.ndarray, nv: int, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = q0.copy()
        q[7:] += 0.01 * rng.standard_normal(len(q) - 7)
        v = np.zeros(nv)
        v[6:] = 0.05 * rng.standard_normal(nv - 6)
        out.append((q, v))
    return out


def check(p: dict[str, Any], sts: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, float]:
    """Solve at each state and check the answer: solver status 0, finite torques within
    the bounds, and the contacts carrying the weight (Σ f_z = m g within 10 %, near
    rest).  Returns the worst weight-balance error and the largest |τ|."""
    inv, solver, model, pin = p["inv"], p["solver"], p["model"], p["pin"]
    mg = float(pin.computeTotalMass(model)) * 9.81
    tau_max = np.array(model.effortLimit[-p["na"] :])
    worst_weight, worst_tau = 0.0, 0.0
    for q, v in sts:
        hqp = inv.computeProblemData(0.0, q, v)
        sol = solver.solve(hqp)
        if sol.status != 0:
            raise RuntimeError(f"TSID QP status {sol.status}")
        tau = np.asarray(inv.getActuatorForces(sol))
        if not np.all(np.isfinite(tau)) or np.any(np.abs(tau) > tau_max + 1e-6):
            raise RuntimeError("TSID torques non-finite or outside their bounds")
        fz = sum(
            float(np.sum(np.asarray(inv.getContactForce(name, sol))[2::3]))
            for name in ("contact_rfoot", "contact_lfoot")
        )
        worst_weight = max(worst_weight, abs(fz - mg) / mg)
        worst_tau = max(worst_tau, float(np.max(np.abs(tau))))
    if worst_weight > 0.1:
        raise RuntimeError(f"TSID contact forces carry {1 - worst_weight:.2f} of the weight")
    return {"max_weight_error": worst_weight, "max_abs_tau": worst_tau, "mg": mg}


def bench(ticks: int, warmup: int) -> dict[str, Any]:
    p = build()
    inv, solver, robot = p["inv"], p["solver"], p["robot"]
    sts = states(p["q0"], p["nv"], 64)
    data = inv.data()

    def step(i: int) -> np.ndarray:
        q, v = sts[i % len(sts)]
        hqp = inv.computeProblemData(0.0, q, v)
        sol = solver.solve(hqp)
        return inv.getActuatorForces(sol)  # type: ignore[no-any-return]

    out: dict[str, Any] = {
        "robot": "talos_reduced (example-robot-data)",
        "nq": int(p["model"].nq),
        "nv": int(p["nv"]),
        "na": int(p["na"]),
        "unknowns": int(inv.nVar),
        "equalities": int(inv.nEq),
        "inequalities": int(inv.nIn),
        "solver": "SolverHQuadProgFast (eiquadprog)",
    }
    out["tsid.step"] = _time(step, ticks, warmup)
    out["tsid.dynamics"] = _time(lambda i: robot.computeAllTerms(data, *sts[i % len(sts)]), ticks, warmup)
    hqps = []
    for q, v in sts[:1]:
        hqps.append(inv.computeProblemData(0.0, q, v))
    out["tsid.solve"] = _time(lambda i: solver.solve(hqps[0]), ticks, warmup)
    out["check"] = check(p, sts[:16])
    return out


def machine() -> dict[str, Any]:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import pinocchio as pin

    try:
        from importlib.metadata import version

        tsid_version = version("tsid")
    except Exception:
        tsid_version = "unknown"
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "pinocchio": pin.__version__,
        "tsid": tsid_version,
        "numpy": np.__version__,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    res = bench(args.ticks, args.warmup)
    results = {"machine": machine(), "ticks": args.ticks, "talos": res}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(
        {
            k: (round(v["median_us"]), round(v["p99_us"]))
            for k, v in res.items()
            if isinstance(v, dict) and "median_us" in v
        }
    )
    print("check", res["check"], "unknowns", res["unknowns"], "eq", res["equalities"], "in", res["inequalities"])


if __name__ == "__main__":
    main()
