"""Reduced-model build times and the cost of reducing directly vs. by projection.

1. Build time of the default bongo-board reduced model (fixed body, ``board_tilt``,
   joint PD closed loop, 0.2 s interval): cold (a fresh cache, the system already
   constructed), cold including constructing the system and the action basis (what
   ``ipcontrol model bongo`` does after loading the world), and from the cache.
   Goal (issue 20): at most 0.5 s cold with the system constructed.
2. §3.6.1, last part: the same closed-loop system reduced directly (rollouts
   proportional to the reduced size) against a full linearization (rollouts
   proportional to the full state size, 2·88 + 2·34 + 1) projected through the
   feature Jacobian.  Build time of each, their ratio, and the one-interval
   prediction error of each against the nonlinear simulation, from seeded states
   (a) inflated from feature offsets of 1 and 3 cm (cm/s) and (b) with random
   extrinsic offsets.
3. Prediction accuracy of the direct model after one and five intervals.

The 1-minute load average at the start and end is recorded: timings on a shared
2-core machine move with it (0.75–0.79 s cold at load ≈ 3–3.7, 1.33 s in one run
with other test suites running).

Run: ``.venv/bin/python benchmarks/bench_models.py`` (writes
``benchmarks/results/models.json``; about a minute).  ``--quick`` skips part 2.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.machine import machine_info
from ipcontrol.models.actions import resolve_actions
from ipcontrol.models.cache import ModelCache
from ipcontrol.models.features import FeatureMap, resolve_features
from ipcontrol.models.linearize import linearize
from ipcontrol.models.reduce import Inflation, project_linear_model, reduce
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.world import World

RESULTS = Path(__file__).resolve().parent / "results" / "models.json"
INTERVAL_S = 0.2
SEED = 2026


def _stats(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples)
    return {
        "n": len(a),
        "median_s": float(np.median(a)),
        "p99_s": float(np.percentile(a, 99)),
        "min_s": float(a.min()),
        "max_s": float(a.max()),
    }


def build_times(repeats: int) -> dict[str, Any]:
    world = World.load("bongo", "ideal")
    feats = resolve_features(world, ["fixed_body"])
    loop = pd_closed_loop(world)
    acts = resolve_actions(world, ["board_tilt"], "pose")
    ModelCache().get(loop, feats, acts, interval=INTERVAL_S)  # warm-up
    cold, cold_system, hit = [], [], []
    for _ in range(repeats):
        cache = ModelCache()
        t0 = time.perf_counter()
        cache.get(loop, feats, acts, interval=INTERVAL_S)
        cold.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        cache.get(loop, feats, acts, interval=INTERVAL_S)
        hit.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        loop2 = pd_closed_loop(world)
        acts2 = resolve_actions(world, ["board_tilt"], "pose")
        ModelCache().get(loop2, feats, acts2, interval=INTERVAL_S)
        cold_system.append(time.perf_counter() - t0)
    return {
        "model": "bongo fixed_body, board_tilt, pd closed loop, ideal plant",
        "interval_s": INTERVAL_S,
        "rollouts": 2 * (4 + 1) + 1,
        "cold": _stats(cold),
        "cold_with_system": _stats(cold_system),
        "cache_hit": _stats(hit),
        "goal_cold_s": 0.5,
        "goal_met": bool(np.median(cold_system) <= 0.5),
    }


def _prediction_errors(
    loop: Any,
    fmap: FeatureMap,
    models: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    x_ref: Any,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """One-interval prediction error (2-norm of the feature error) of each model."""
    inf = Inflation(loop, fmap, x_ref)
    xh_ref = inf.x_hat_ref
    N = loop.constraint_tangent_basis(x_ref)
    half = N.shape[1] // 2
    starts: dict[str, list[Any]] = {"inflated_1cm": [], "inflated_3cm": [], "extrinsic": []}
    for _ in range(4):
        starts["inflated_1cm"].append(inf(xh_ref + rng.uniform(-0.01, 0.01, 4))[0])
        starts["inflated_3cm"].append(inf(xh_ref + rng.uniform(-0.03, 0.03, 4))[0])
        z = rng.normal(size=N.shape[1])
        z[:half] *= 0.005
        z[half:] *= 0.025
        starts["extrinsic"].append(loop.project(loop.displace(x_ref, N @ z)))
    out: dict[str, Any] = {}
    u0 = np.zeros(loop.input_size)
    for group, states in starts.items():
        errs: dict[str, list[float]] = {k: [] for k in models}
        change = []
        for x0 in states:
            xh0 = fmap(x0)
            xh1 = fmap(loop.step(x0, u0, INTERVAL_S))
            change.append(float(np.linalg.norm(xh1 - xh0)))
            for name, (A, _, xn) in models.items():
                errs[name].append(float(np.linalg.norm(xn + A @ (xh0 - xh_ref) - xh1)))
        out[group] = {
            "mean_feature_change": float(np.mean(change)),
            **{f"{k}_mean_error": float(np.mean(v)) for k, v in errs.items()},
            **{f"{k}_max_error": float(np.max(v)) for k, v in errs.items()},
        }
    return out


def direct_vs_projection() -> dict[str, Any]:
    world = World.load("bongo", "ideal")
    loop = pd_closed_loop(world)
    feats = resolve_features(world, ["fixed_body"])
    fmap = FeatureMap(world, feats)
    acts = resolve_actions(world, ["board_tilt"], "pose")
    x_ref = loop.reference_state()
    t0 = time.perf_counter()
    direct = reduce(loop, feats, acts, interval=INTERVAL_S)
    t_direct = time.perf_counter() - t0
    t0 = time.perf_counter()
    full = linearize(loop, x_ref, interval=INTERVAL_S, eps=1e-5, constraints=False)
    A_p, B_p, xn_p = project_linear_model(loop, full, feats, acts)
    t_proj = time.perf_counter() - t0
    models = {
        "direct": (np.array(direct.A), np.array(direct.B), np.array(direct.x_hat_next)),
        "projected": (A_p, B_p, xn_p),
    }
    acc = _prediction_errors(loop, fmap, models, x_ref, np.random.default_rng(SEED))
    ev = lambda A: sorted(np.linalg.eigvals(A), key=lambda z: -abs(z))  # noqa: E731
    return {
        "direct": {
            "build_s": t_direct,
            "rollouts": direct.rollouts,
            "eigenvalues": [[z.real, z.imag] for z in ev(direct.A)],
        },
        "projected": {"build_s": t_proj, "rollouts": full.rollouts, "eigenvalues": [[z.real, z.imag] for z in ev(A_p)]},
        "build_time_ratio_projected_over_direct": t_proj / t_direct,
        "B_direct": np.asarray(direct.B).ravel().tolist(),
        "B_projected": B_p.ravel().tolist(),
        "one_interval_prediction": acc,
    }


def accuracy_over_intervals() -> dict[str, Any]:
    world = World.load("bongo", "ideal")
    loop = pd_closed_loop(world)
    feats = resolve_features(world, ["fixed_body"])
    fmap = FeatureMap(world, feats)
    model = reduce(loop, feats, resolve_actions(world, ["board_tilt"], "pose"), interval=INTERVAL_S)
    inf = Inflation(loop, fmap, model.x_ref)
    rng = np.random.default_rng(SEED + 1)
    rows = []
    for scale in (0.005, 0.01, 0.02):
        e1, e5, c1, c5 = [], [], [], []
        for _ in range(3):
            x, _ = inf(model.x_hat_ref + rng.uniform(-scale, scale, 4))
            xh0 = fmap(x)
            traj = [xh0]
            for _ in range(5):
                x = loop.step(x, np.zeros(loop.input_size), INTERVAL_S)
                traj.append(fmap(x))
            pred = model.predict(xh0, steps=5)
            e1.append(float(np.linalg.norm(pred[1] - traj[1])))
            e5.append(float(np.linalg.norm(pred[5] - traj[5])))
            c1.append(float(np.linalg.norm(traj[1] - traj[0])))
            c5.append(float(np.linalg.norm(traj[5] - traj[0])))
        rows.append(
            {
                "feature_offset": scale,
                "one_interval_rel_error": float(np.mean(e1) / np.mean(c1)),
                "five_interval_rel_error": float(np.mean(e5) / np.mean(c5)),
                "one_interval_abs_error": float(np.mean(e1)),
                "five_interval_abs_error": float(np.mean(e5)),
            }
        )
    return {"starts": "inflated from uniform feature offsets (m, m/s), 3 per row", "rows": rows}


def library_vs_single() -> dict[str, Any]:
    """§3.6.2: an LWR library grown on two fixed training trials against the single
    model at x_ref, on a held-out trial (one-interval prediction errors)."""
    from ipcontrol.models.library import ModelLibrary, Relinearizer

    world = World.load("bongo", "ideal")
    loop = pd_closed_loop(world)
    feats = resolve_features(world, ["fixed_body"])
    fmap = FeatureMap(world, feats)
    rel = Relinearizer(loop, feats, resolve_actions(world, ["board_tilt"], "pose"), interval=INTERVAL_S)
    x_ref = loop.reference_state()
    inf = Inflation(loop, fmap, x_ref)

    def run(delta: list[float]) -> list[Any]:
        x, _ = inf(inf.x_hat_ref + np.asarray(delta))
        out = [x]
        for _ in range(5):
            x = loop.step(x, np.zeros(loop.input_size), INTERVAL_S)
            out.append(x)
        return out

    m0 = rel.model_at(x_ref)
    candidates = [s for t in (run([0.004, 0.003, 0, 0]), run([-0.004, -0.002, 0, 0])) for s in t[1:5]]
    lib = ModelLibrary((0.01, 0.01, 0.05, 0.05), 0.05, [m0])
    t0 = time.perf_counter()
    added = [lib.grow(candidates, rel.model_at) for _ in range(3)]
    grow_s = time.perf_counter() - t0
    test = run([0.003, 0.004, 0, 0])
    rows = []
    for s0, s1 in itertools.pairwise(test[1:6]):
        xh0, xh1 = fmap(s0), fmap(s1)
        rows.append(
            {
                "x_hat": xh0.tolist(),
                "single_error": float(np.linalg.norm(m0.predict(xh0)[1] - xh1)),
                "library_error": float(np.linalg.norm(lib.predict(xh0)[1] - xh1)),
            }
        )
    return {"added_per_pass": added, "models": len(lib), "grow_s": grow_s, "held_out": rows}


def table_3_2() -> dict[str, Any]:
    """Eigenvalues and eigenvectors of the default model (thesis Table 3.2)."""
    world = World.load("bongo", "ideal")
    loop = pd_closed_loop(world)
    model = reduce(loop, resolve_features(world, ["fixed_body"]), resolve_actions(world, ["board_tilt"], "pose"))
    return {
        "features": list(model.features),
        "interval_s": model.interval,
        "modes": [
            {
                "eigenvalue": [m.eigenvalue.real, m.eigenvalue.imag],
                "kind": ("stable " if m.stable else "unstable ") + m.kind,
                "vector": [[c.real, c.imag] for c in m.vector],
            }
            for m in model.modes()
        ],
        "thesis": {"unstable real": 1.38, "oscillating": [0.90, 0.22], "stable real": 0.72},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="skip the full linearization (part 2)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    result: dict[str, Any] = {"benchmark": "models", "machine": machine_info(), "load_average_start": os.getloadavg()}
    result["build"] = build_times(args.repeats)
    b = result["build"]
    print(
        f"default model: cold {b['cold']['median_s']:.3f} s (p99 {b['cold']['p99_s']:.3f}), "
        f"cold with system {b['cold_with_system']['median_s']:.3f} s, cache hit {b['cache_hit']['median_s'] * 1e3:.2f} ms"
    )
    result["accuracy"] = accuracy_over_intervals()
    for r in result["accuracy"]["rows"]:
        print(
            f"offset {r['feature_offset']}: 1-interval rel error {r['one_interval_rel_error']:.4f}, "
            f"5-interval {r['five_interval_rel_error']:.3f}"
        )
    result["table_3_2"] = table_3_2()
    result["library"] = lib = library_vs_single()
    print(
        f"library: added {lib['added_per_pass']} per pass; held-out errors single/library: "
        + ", ".join(f"{r['single_error']:.4f}/{r['library_error']:.4f}" for r in lib["held_out"])
    )
    if not args.quick:
        result["direct_vs_projection"] = dvp = direct_vs_projection()
        print(
            f"direct {dvp['direct']['build_s']:.2f} s ({dvp['direct']['rollouts']} rollouts), projected "
            f"{dvp['projected']['build_s']:.2f} s ({dvp['projected']['rollouts']} rollouts), ratio "
            f"{dvp['build_time_ratio_projected_over_direct']:.1f}"
        )
        for g, v in dvp["one_interval_prediction"].items():
            print(
                f"  {g}: change {v['mean_feature_change']:.4f}, direct error {v['direct_mean_error']:.5f}, "
                f"projected error {v['projected_mean_error']:.5f}"
            )
    result["load_average_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
