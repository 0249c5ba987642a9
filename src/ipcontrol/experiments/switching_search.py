"""A direct search for the ``switch`` controller's decision plane on the plant (thesis §6.3.1).

Table 6.1 of the thesis lists, beside the model-based plane, a *hand-tuned* one.  This
experiment asks whether any plane (and start procedure) balances our ``switch``
controller: it searches the given plane of ``switch.plane=given`` -- switch where
``X x₁ + x₂ + W x₃ + Z x₄ ≤ ρ`` in the mirrored fixed-body features scaled by the DP
grid's half-widths (x₁ roller.x, x₂ com_rel_roller.x, x₃ roller.x_rate, x₄
com_rel_roller.x_rate; Y = 1 as Table 6.1) -- together with the start ramp's fraction
κ (``switch.start_fraction``), by Nelder-Mead on the parameters (X, W, Z, ρ, κ).

The objective is the mean survival time of closed-loop trials (ideal plant, realistic
sensors, nominal, seeds :data:`SEARCH_SEEDS`, up to 10 s), one trial at a time.  The
search starts from the best of :func:`starts` (the thesis's hand-tuned plane read in our
coordinates, the DP's SVM plane, and a threshold on the flow's unstable mode at the
orbit's switch point; each from a full start and from κ = 0.3).  The best
point found is then tested on held-out trials (:data:`HELD_OUT`: seed 2 nominal, and
the 50 N, 0.2 s roller push at 2 s on seeds 0-2).

Run ``python -m ipcontrol.experiments.switching_search [--evals N] [--budget-s S]
[--method nelder-mead|es]`` (100 points by default; the committed evolution strategy's
run: ``--method es --evals 80``) (``ipcontrol reproduce switch-plane-search``); the result,
every evaluation included, goes to ``benchmarks/results/switch_plane_search.json``
(``switch_plane_search_es.json`` for the evolution strategy), written after each
evaluation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments import bongo
from ipcontrol.sim.config import TrialConfig

PARAMS: tuple[str, ...] = ("X", "W", "Z", "rho", "kappa")
"""The searched parameters: ``switch.plane_coef = (X, 1, W, Z)``, ``switch.plane_rho = rho``,
``switch.start_fraction = kappa``."""
SEARCH_SEEDS: tuple[int, ...] = (0, 1)
DURATION_S = 10.0
KAPPA_RANGE: tuple[float, float] = (0.05, 1.0)
"""κ is clipped into this range (the recorded point is the clipped one)."""
THESIS_HAND_TUNED: tuple[float, ...] = (0.6, 0.0, 0.17, 0.30)
"""Table 6.1's hand-tuned X, Y = 1, Z, ρ, read as roller.x, com_rel_roller.x,
com_rel_roller.x_rate (W = roller.x_rate: 0, the table has no column for it)."""
STEP: tuple[float, ...] = (0.3, 0.3, 1.0, 0.3, -0.2)
"""The initial simplex's step per parameter (κ steps down from the start)."""


def starts(dp_plane: Sequence[float], unstable_plane: Sequence[float]) -> dict[str, tuple[float, ...]]:
    """The search's candidate starts: the thesis's hand-tuned plane, the DP's SVM plane
    (``dp_plane``: its X, W, Z, ρ) and the unstable-mode plane (``unstable_plane``,
    :func:`unstable_plane_params`), each with κ = 1 and κ = 0.3."""
    out: dict[str, tuple[float, ...]] = {}
    named = (
        ("thesis hand-tuned", THESIS_HAND_TUNED),
        ("DP plane", tuple(dp_plane)),
        ("unstable mode", tuple(unstable_plane)),
    )
    for name, plane in named:
        for kappa in (1.0, 0.3):
            out[f"{name}, kappa {kappa:g}"] = (*plane, kappa)
    return out


def dp_plane_params(plane: Any) -> tuple[float, ...]:
    """The DP's SVM plane (switch where ``w · x/s ≥ rho``) as X, W, Z, ρ of "switch where
    ``X x₁ + x₂ + W x₃ + Z x₄ ≤ ρ``" (its ``w`` divided by ``−w₂``; ``w₂ < 0`` on our model)."""
    w, rho = np.asarray(plane.w, dtype=float), float(plane.rho)
    s = -float(w[1])
    if s <= 0:
        raise ValueError(f"the DP plane's com_rel_roller.x coefficient is {w[1]} (not negative): Y = 1 is not its sign")
    c = -w / s
    return float(c[0]), float(c[2]), float(c[3]), -rho / s


def unstable_plane_params(model: Any) -> tuple[float, ...]:
    """The plane "switch where ``u = lᵀx ≤ u_s``" (l: the flow's left unstable
    eigenvector, oriented so that the point of no return ``u*`` is positive; ``u_s``: u
    at the switch of the grid's periodic orbit) as X, W, Z, ρ in scaled coordinates."""
    ah = model.hybrid.affine()
    ev, vecs = np.linalg.eig(ah.F.T)
    i = int(np.argmax(ev.real))
    left = np.real(vecs[:, i])
    if -(left @ ah.f) < 0:  # u* = -lᵀf / (dt λ) > 0
        left = -left
    ls = left * model.half_widths
    if ls[1] <= 0:
        raise ValueError(f"the unstable mode's com_rel_roller.x coefficient is {ls[1]} (not positive)")
    u_s = float(left @ np.asarray(model.orbit["switch"], dtype=float))
    return float(ls[0] / ls[1]), float(ls[2] / ls[1]), float(ls[3] / ls[1]), u_s / float(ls[1])


def clip(p: Sequence[float]) -> tuple[float, ...]:
    """The point with κ clipped into :data:`KAPPA_RANGE`, rounded to 4 decimals."""
    q = [round(float(v), 4) for v in p]
    q[4] = round(min(max(q[4], KAPPA_RANGE[0]), KAPPA_RANGE[1]), 4)
    return tuple(q)


SIDES: tuple[str, ...] = ("le", "ge")
"""``--side``: switch where ``X x₁ + x₂ + W x₃ + Z x₄ ≤ ρ`` (the SVM plane's side) or ``≥ ρ``."""


def _sign(side: str) -> float:
    if side not in SIDES:
        raise ValueError(f"unknown switch side {side!r} (valid: {', '.join(SIDES)})")
    return 1.0 if side == "le" else -1.0


def switch_options(p: Sequence[float], side: str = "le") -> dict[str, Any]:
    """The controller options of point ``p`` (X, W, Z, ρ, κ) on switch side ``side``
    (``ge``: the plane's coefficients and ρ negated)."""
    X, W, Z, rho, kappa = clip(p)
    g = _sign(side)
    coef = [g * X, g * 1.0, g * W, g * Z]
    return {"switch": {"plane": "given", "plane_coef": coef, "plane_rho": g * rho, "start_fraction": kappa}}


def set_recipe(p: Sequence[float], side: str = "le") -> str:
    """``--set`` arguments of point ``p`` for ``ipcontrol run bongo --controller switch``."""
    sw = switch_options(p, side)["switch"]
    c = ", ".join(f"{v:g}" for v in sw["plane_coef"])
    return (
        f"--set switch.plane=given --set 'switch.plane_coef=[{c}]' "
        f"--set switch.plane_rho={sw['plane_rho']:g} --set switch.start_fraction={sw['start_fraction']:g}"
    )


def trial_config(
    p: Sequence[float], seed: int, push: bool = False, plant: str = "ideal", side: str = "le"
) -> TrialConfig:
    cfg = bongo.config(plant, seed, DURATION_S, pushes=(bongo.PUSH,) if push else ())
    return cfg.replace(controller="switch", controller_options=switch_options(p, side))


def run_one(p: Sequence[float], seed: int, push: bool = False, side: str = "le") -> dict[str, Any]:
    """One trial of point ``p``: survival time, failure, switch times (no series)."""
    label = f"{'push 50 N' if push else 'nominal'}, seed {seed}"
    r = bongo._run((label, trial_config(p, seed, push, side=side)))
    if "error" in r:
        raise RuntimeError(f"trial {label} of {clip(p)} failed to run: {r['error']}")
    s = r["summary"]
    t = s["failure_time_s"]
    return {
        "label": label,
        "seed": seed,
        "push": push,
        "balanced": bool(r["balanced"]),
        "survival_s": float(DURATION_S if t is None else t),
        "failure": s.get("failure"),
        "switch_times_s": r.get("switch_times_s", []),
        "wall_s": r["wall_s"],
    }


class Budget(Exception):
    """The search's evaluation or wall-time budget is spent."""


class Search:
    """The objective with its record: every evaluated point, in order, and the result
    file rewritten after each (:meth:`save`)."""

    def __init__(
        self, path: Path | None, max_evals: int, budget_s: float, header: dict[str, Any], side: str = "le"
    ) -> None:
        self.path, self.max_evals, self.budget_s = path, int(max_evals), float(budget_s)
        self.side = side
        self.t0 = time.perf_counter()
        self.header = header
        self.evals: list[dict[str, Any]] = []
        self.held_out: list[dict[str, Any]] = []
        self._seen: dict[tuple[float, ...], float] = {}

    def evaluate(self, p: Sequence[float], phase: str, name: str = "") -> float:
        q = clip(p)
        if q in self._seen:
            return self._seen[q]
        if len(self.evals) >= self.max_evals or time.perf_counter() - self.t0 > self.budget_s:
            raise Budget
        runs = [run_one(q, s, side=self.side) for s in SEARCH_SEEDS]
        mean = float(np.mean([r["survival_s"] for r in runs]))
        self._seen[q] = mean
        self.evals.append(
            {
                "phase": phase,
                "name": name,
                "point": dict(zip(PARAMS, q, strict=True)),
                "mean_survival_s": mean,
                "runs": runs,
            }
        )
        surv = ", ".join(f"{r['survival_s']:.2f}" for r in runs)
        print(f"[{len(self.evals):3d}] {phase} {name} {q}: survival {surv} s (mean {mean:.2f})", flush=True)
        self.save()
        return mean

    def best(self) -> dict[str, Any]:
        return max(self.evals, key=lambda e: e["mean_survival_s"])

    def result(self) -> dict[str, Any]:
        out = dict(self.header)
        out["evaluations"] = len(self.evals)
        out["trials"] = len(self.evals) * len(SEARCH_SEEDS) + len(self.held_out)
        out["wall_s"] = time.perf_counter() - self.t0
        out["load_average"] = list(os.getloadavg())
        if self.evals:
            b = self.best()
            point = tuple(b["point"][k] for k in PARAMS)
            out["best"] = {**b, "set": set_recipe(point, self.side)}
        out["held_out"] = self.held_out
        out["held_out_balanced"] = sum(r["balanced"] for r in self.held_out)
        out["evals"] = self.evals
        return out

    def save(self) -> None:
        if self.path is not None:
            self.path.write_text(json.dumps(self.result(), indent=1, default=float))


METHODS: tuple[str, ...] = ("nelder-mead", "es")
"""``--method``: Nelder-Mead (scipy), or a seeded (μ, λ) evolution strategy (:func:`evolve`)."""
ES_LAMBDA, ES_MU, ES_SHRINK = 8, 3, 0.8
"""The evolution strategy: points per generation, parents kept, step shrink per generation."""


def evolve(search: Search, x0: np.ndarray, seed: int = 0) -> None:
    """A (μ, λ) evolution strategy from ``x0``: each generation draws :data:`ES_LAMBDA`
    points about the mean with per-parameter steps :data:`STEP` (shrunk by
    :data:`ES_SHRINK` per generation), the mean moves to the average of the
    :data:`ES_MU` best of the generation; it runs until the search's budget is spent."""
    rng = np.random.default_rng(seed)
    mean, step = np.array(x0, dtype=float), np.abs(np.array(STEP, dtype=float))
    gen = 0
    while True:
        pts = [clip(mean + step * rng.standard_normal(len(PARAMS))) for _ in range(ES_LAMBDA)]
        vals = [search.evaluate(p, f"es generation {gen}") for p in pts]
        order = np.argsort(vals)[::-1][:ES_MU]
        mean = np.mean([pts[i] for i in order], axis=0)
        step, gen = step * ES_SHRINK, gen + 1


def run_search(
    path: Path | None,
    max_evals: int = 100,
    budget_s: float = 7200.0,
    held_out: bool = True,
    method: str = "nelder-mead",
    side: str = "le",
) -> dict[str, Any]:
    """The search (module docstring); the JSON-ready result."""
    from scipy.optimize import minimize

    from ipcontrol.experiments.machine import machine_info
    from ipcontrol.tasks.bongo.switch import build_switching_model
    from ipcontrol.world import World

    model = build_switching_model(World.load("bongo", "ideal"))
    if model.plane is None:
        raise RuntimeError("the default switching model has no DP plane")
    dp = dp_plane_params(model.plane)
    unstable = unstable_plane_params(model)
    cands = starts(dp, unstable)
    header = {
        "machine": machine_info(),
        "plant": "ideal",
        "estimator": "sensors",
        "duration_s": DURATION_S,
        "search_seeds": list(SEARCH_SEEDS),
        "params": list(PARAMS),
        "plane": f"switch where X x1 + x2 + W x3 + Z x4 {'<=' if side == 'le' else '>='} rho; "
        "x = mirrored fixed-body features / grid half-widths",
        "switch_side": side,
        "features": list(model.hybrid.features),
        "scale": model.half_widths.tolist(),
        "dp_plane": dict(zip(PARAMS[:4], dp, strict=True)),
        "unstable_plane": dict(zip(PARAMS[:4], unstable, strict=True)),
        "starts": {k: list(v) for k, v in cands.items()},
        "method": (
            f"Nelder-Mead from the best start, initial steps {list(STEP)}, at most {max_evals} points"
            if method == "nelder-mead"
            else f"(mu={ES_MU}, lambda={ES_LAMBDA}) evolution strategy from the best start, steps {list(STEP)} "
            f"shrunk by {ES_SHRINK} per generation, seed 0, at most {max_evals} points"
        ),
    }
    search = Search(path, max_evals, budget_s, header, side)
    try:
        for name, p in cands.items():
            search.evaluate(p, "start", name)
        x0 = np.array([search.best()["point"][k] for k in PARAMS])
        if method == "es":
            evolve(search, x0)
        simplex = np.array([x0] + [x0 + np.eye(len(PARAMS))[i] * STEP[i] for i in range(len(PARAMS))])
        minimize(
            lambda p: -search.evaluate(p, "nelder-mead"),
            x0,
            method="Nelder-Mead",
            options={"initial_simplex": simplex, "maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-3},
        )
    except Budget:
        print("search budget spent", flush=True)
    if held_out and search.evals:
        b = search.best()
        point = tuple(b["point"][k] for k in PARAMS)
        for seed, push in ((2, False), (0, True), (1, True), (2, True)):
            r = run_one(point, seed, push, side)
            search.held_out.append(r)
            print(f"held out {r['label']}: survival {r['survival_s']:.2f} s, balanced {r['balanced']}", flush=True)
            search.save()
    return search.result()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ipcontrol.experiments.switching_search", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--evals", type=int, default=100, help="points evaluated at most (2 trials each)")
    parser.add_argument(
        "--budget-s", type=float, default=7200.0, help="wall-time budget of the search [s] (a safety stop)"
    )
    parser.add_argument("--no-held-out", action="store_true", help="skip the held-out trials of the best point")
    parser.add_argument("--method", default="nelder-mead", choices=METHODS, help="the search method")
    parser.add_argument("--side", default="le", choices=SIDES, help="switch where the sum is <= rho or >= rho")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    if args.evals < 1:
        parser.error(f"--evals must be >= 1, got {args.evals}")
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "switch_plane_search" + ("" if args.method == "nelder-mead" else f"_{args.method}")
    stem += "" if args.side == "le" else f"_{args.side}"
    res = run_search(args.out / f"{stem}.json", args.evals, args.budget_s, not args.no_held_out, args.method, args.side)
    b = res.get("best")
    if b:
        print(f"best {b['point']}: mean survival {b['mean_survival_s']:.2f} s; {b['set']}", flush=True)
    print(f"done in {res['wall_s']:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
