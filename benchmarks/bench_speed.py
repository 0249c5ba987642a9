"""The in-trial speed figures in one JSON (``make bench``): the control tick of the
``rhc``, ``base`` and ``mixing`` controllers inside whole trials, the plant-alone
ceiling and the real-time factor as a fraction of it, and TSID's step when its
environment exists.

Cases (the issue-20 set): ``bongo/ideal/rhc`` 10 s, ``stand/ideal/base`` 8 s,
``stand/ideal/mixing`` 6 s, ``seesaw/ideal/mixing`` 6 s (``--duration`` sets one
length for all), each as ``ipcontrol run`` runs it (the seesaw's mixing controller
with its scenario defaults).  Each case runs a 1 s warm-up trial (imports, numba caches,
allocations), then the measured trial; per case:

* the control tick (estimation + controller, the runner's own timer): median and p99 of
  its wall time (``summary.json``'s ``control_tick_us_*``) and of this thread's CPU time
  (``time.thread_time_ns`` read at the same two points, which other processes' load
  does not inflate);
* the loop's CPU time per tick and the real-time factors it and the wall clock give;
* the **plant-alone ceiling**: the trial's recorded torques replayed through a fresh
  :class:`~ipcontrol.sim.plant.Plant` of the same configuration -- per 1 ms tick its
  refresh and its physics sub-steps, nothing else -- after checking that the replay
  visits the trial's states bit for bit (``qpos`` of every tick); its CPU time per tick,
  the real-time factor it allows (``ceiling_realtime_factor_cpu``) and the trial's CPU
  real-time factor as a fraction of it.

TSID (``.venv-tsid``, built by ``make bench-tsid``): ``benchmarks/bench_tsid.py`` runs
in that environment in the same session and its ``tsid.step`` median and p99 sit beside
ours, with each controller's tick median as a ratio of it and the issue's goals (``rhc``
≤ 0.55, ``base`` ≤ 0.4, ``mixing`` ≤ 1).  Without the environment that side is skipped
with a line saying so.

Also recorded: the machine (CPU model from ``/proc/cpuinfo``), the 1-minute load
average before and after each case.  BLAS is pinned to one thread.

Run: ``.venv/bin/python benchmarks/bench_speed.py [--duration S] [--cases ...]``;
writes ``benchmarks/results/speed.json``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from ipcontrol.experiments import run_trial  # noqa: E402
from ipcontrol.experiments.machine import machine_info  # noqa: E402
from ipcontrol.experiments.seesaw import mixing_defaults  # noqa: E402
from ipcontrol.sim import TrialConfig  # noqa: E402
from ipcontrol.sim.context import plant_world_for  # noqa: E402
from ipcontrol.sim.plant import Plant  # noqa: E402
from ipcontrol.sim.result import TrialResult  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "speed.json"
TSID_PYTHON = ROOT / ".venv-tsid" / "bin" / "python"

CASES: dict[str, float] = {
    "bongo/ideal/rhc": 10.0,
    "stand/ideal/base": 8.0,
    "stand/ideal/mixing": 6.0,
    "seesaw/ideal/mixing": 6.0,
}
"""Case (``TASK/PLANT/CONTROLLER``) → simulated seconds."""

GOALS = {"rhc": 0.55, "base": 0.4, "mixing": 1.0}
"""The issue's goals: each controller's in-trial tick median at most this × TSID's step."""


def _stats(us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}


class _TickClock:
    """A stand-in for the runner's ``time`` module: ``perf_counter`` and
    ``perf_counter_ns`` are the real ones; each ``perf_counter_ns`` call also records
    this thread's CPU time, so that the runner's two reads around the control tick give
    the tick's CPU time too (the odd reads are the starts, the even ones the ends)."""

    def __init__(self) -> None:
        self.cpu_ns: list[int] = []
        self.perf_counter = time.perf_counter
        self._wall_ns = time.perf_counter_ns
        self._cpu_ns = time.thread_time_ns

    def perf_counter_ns(self) -> int:
        self.cpu_ns.append(self._cpu_ns())
        return self._wall_ns()

    def tick_cpu_us(self) -> np.ndarray:
        t = np.asarray(self.cpu_ns, dtype=float)
        return (t[1::2] - t[0 : 2 * (len(t) // 2) : 2]) * 1e-3


def measured_trial(cfg: TrialConfig) -> tuple[TrialResult, float, np.ndarray]:
    """``run_trial(cfg)``, the CPU time [s] of its loop alone (this thread's, from the
    progress bar's creation just before the loop to the trace's assembly just after
    it) and the CPU time of each control tick [µs]."""
    runner = importlib.import_module("ipcontrol.sim.runner")
    trace_mod = importlib.import_module("ipcontrol.sim.trace")
    marks: dict[str, float] = {}
    bar, assemble, clock_module = runner.tqdm, trace_mod.TraceRecorder.trace, runner._time
    clock = _TickClock()

    def bar_marked(*a: Any, **k: Any) -> Any:
        clock.cpu_ns.clear()
        marks["start"] = time.thread_time()
        return bar(*a, **k)

    def trace_marked(self: Any) -> Any:
        marks["end"] = time.thread_time()
        return assemble(self)

    runner.tqdm, trace_mod.TraceRecorder.trace, runner._time = bar_marked, trace_marked, clock
    try:
        result = run_trial(cfg)
    finally:
        runner.tqdm, trace_mod.TraceRecorder.trace, runner._time = bar, assemble, clock_module
    return result, marks["end"] - marks["start"], clock.tick_cpu_us()


def plant_ceiling(cfg: TrialConfig, result: TrialResult) -> dict[str, Any]:
    """The plant alone along the trial's states: its recorded (clipped) torques
    replayed through a fresh :class:`Plant`, timing each tick's refresh and physics
    sub-steps.  Raises when the replay leaves the trial's states (then it would time
    another trajectory)."""
    world = plant_world_for(cfg)
    plant = Plant(world, cfg)
    trace = result.trace
    tau = trace.group("tau")[1]
    qpos = trace.group("qpos")[1]
    n = len(trace) - 1  # the last recorded tick is not stepped
    cpu = np.empty(n)
    wall = np.empty(n)
    d = plant.data
    for k in range(n):
        if not np.array_equal(d.qpos, qpos[k]):  # untimed
            raise RuntimeError(f"{cfg.task}/{cfg.controller}: the plant replay leaves the trial's states at tick {k}")
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        plant.refresh()
        plant.step(tau[k])
        c1, w1 = time.thread_time_ns(), time.perf_counter_ns()
        cpu[k], wall[k] = (c1 - c0) * 1e-3, (w1 - w0) * 1e-3
    if not np.array_equal(d.qpos, qpos[n]):
        raise RuntimeError(f"{cfg.task}/{cfg.controller}: the plant replay leaves the trial's states at tick {n}")
    tick_s = cfg.control_dt
    return {
        "ticks": n,
        "replay_matches_trial": True,
        "cpu_per_tick": _stats(cpu) | {"mean_us": float(cpu.mean())},
        "wall_per_tick": _stats(wall) | {"mean_us": float(wall.mean())},
        "ceiling_realtime_factor_cpu": tick_s / (cpu.mean() * 1e-6),
        "ceiling_realtime_factor_wall": tick_s / (wall.mean() * 1e-6),
    }


def case_config(case: str) -> TrialConfig:
    """The trial of ``case`` as ``ipcontrol run TASK --plant PLANT --controller
    CONTROLLER`` runs it (the seesaw's mixing controller: its scenario defaults,
    :func:`~ipcontrol.experiments.seesaw.mixing_defaults`)."""
    task, plant, controller = case.split("/")
    cfg = TrialConfig(task=task, plant=plant, controller=controller)
    if task == "seesaw" and controller == "mixing":
        cfg = mixing_defaults(cfg)
    return cfg


def bench_case(case: str, duration: float) -> dict[str, Any]:
    cfg = case_config(case)
    run_trial(cfg.replace(duration_s=1.0))  # warm-up: every kernel the trial calls compiled or loaded
    load_before = os.getloadavg()[0]
    cfg = cfg.replace(duration_s=duration)
    result, loop_cpu, tick_cpu = measured_trial(cfg)
    s = result.summary
    ticks = len(result.trace)
    ceiling = plant_ceiling(cfg, result)
    rtf_cpu = s["simulated_s"] / loop_cpu
    return {
        "case": case,
        "simulated_s": s["simulated_s"],
        "balanced": s["balanced"],
        "tick_wall": {"median_us": s["control_tick_us_median"], "p99_us": s["control_tick_us_p99"]},
        "tick_cpu": _stats(tick_cpu),
        "loop_cpu_per_tick_us": loop_cpu / ticks * 1e6,
        "realtime_factor_wall": s["realtime_factor"],
        "realtime_factor_cpu": rtf_cpu,
        "plant_alone": ceiling,
        "fraction_of_ceiling_cpu": rtf_cpu / ceiling["ceiling_realtime_factor_cpu"],
        "load_average_1min_before": load_before,
        "load_average_1min_after": os.getloadavg()[0],
    }


def tsid_side(python: Path, ticks: int) -> dict[str, Any]:
    """TSID's step from ``benchmarks/bench_tsid.py`` under ``python`` (its own
    environment), or why it was skipped."""
    if not python.exists():
        return {"skipped": f"no TSID environment at {python} (make bench-tsid builds it, ~10 min): TSID side skipped"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "tsid.json"
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        subprocess.run(
            [str(python), str(ROOT / "benchmarks" / "bench_tsid.py"), "--ticks", str(ticks), "--out", str(out)],
            check=True,
            cwd=ROOT,
            env=env,
        )
        res = json.loads(out.read_text())
    step = res["talos"]["tsid.step"]
    return {
        "tsid.step": {"median_us": step["median_us"], "p99_us": step["p99_us"]},
        "load_average_1min_after": os.getloadavg()[0],
        "machine": res.get("machine"),
    }


def ratios(rows: list[dict[str, Any]], tsid: dict[str, Any]) -> dict[str, Any]:
    """Each case's tick median (wall, as TSID's) over TSID's step median, with the goal."""
    if "tsid.step" not in tsid:
        return {}
    ref = tsid["tsid.step"]["median_us"]
    out = {}
    for row in rows:
        controller = row["case"].split("/")[2]
        ratio = row["tick_wall"]["median_us"] / ref
        goal = GOALS.get(controller)
        out[row["case"]] = {"ratio": ratio, "goal": goal, "met": None if goal is None else ratio <= goal}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="simulated seconds of every case (default: per case)")
    parser.add_argument("--cases", nargs="*", choices=list(CASES), help="a subset of the cases")
    parser.add_argument("--tsid-python", type=Path, default=TSID_PYTHON)
    parser.add_argument("--tsid-ticks", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be positive, got {args.duration}")
    load_start = list(os.getloadavg())
    rows = []
    for case in args.cases or list(CASES):
        row = bench_case(case, args.duration or CASES[case])
        rows.append(row)
        print(
            f"{case:22s} tick median {row['tick_wall']['median_us']:7.1f} µs (p99 {row['tick_wall']['p99_us']:7.1f}), "
            f"CPU {row['tick_cpu']['median_us']:7.1f} µs (p99 {row['tick_cpu']['p99_us']:7.1f}); "
            f"loop CPU/tick {row['loop_cpu_per_tick_us']:6.1f} µs, plant alone {row['plant_alone']['cpu_per_tick']['mean_us']:5.1f} µs; "
            f"real-time factor {row['realtime_factor_wall']:.2f} (CPU {row['realtime_factor_cpu']:.2f}, "
            f"{100 * row['fraction_of_ceiling_cpu']:.0f} % of the plant's {row['plant_alone']['ceiling_realtime_factor_cpu']:.1f}); "
            f"load {row['load_average_1min_before']:.1f}",
            flush=True,
        )
    tsid = tsid_side(args.tsid_python, args.tsid_ticks)
    if "skipped" in tsid:
        print(tsid["skipped"])
    else:
        print(f"TSID step median {tsid['tsid.step']['median_us']:.1f} µs (p99 {tsid['tsid.step']['p99_us']:.1f})")
    doc = {
        "benchmark": "speed",
        "machine": machine_info(),
        "load_average_start": load_start,
        "load_average_end": list(os.getloadavg()),
        "cases": rows,
        "tsid": tsid,
        "ratios_to_tsid_step": ratios(rows, tsid),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
