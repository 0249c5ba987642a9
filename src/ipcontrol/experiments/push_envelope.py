"""The push envelope of a bongo-board controller: the largest body push it survives.

For each pushed body (``pelvis``, ``torso``), each direction along the world's lateral
axis (+x, the robot's right, and -x) and each seed, the envelope is found by bisection
on the push's impulse (force × a fixed duration): the first round pushes at the upper
end of the bracket ``hi_ns``; each later round pushes at the middle of every bracket
not yet closed, and a trial that balances raises the bracket's lower end, one that
falls lowers its upper end.  The envelope of a cell is the largest impulse that
balanced (the lower end), with the bracket's upper end beside it.  A cell that survives
``hi_ns`` is reported as at least ``hi_ns``.

Every round's trials run through the sweep machinery (:func:`~ipcontrol.experiments.
sweep.run_sweep`, one sweep folder per round under ``rounds/``, resumable), on the
workers of :func:`~ipcontrol.experiments.sweep_backends.execution_settings`.

``ipcontrol reproduce push-envelope`` runs the default controller (``rhc``, no CoM
offset, ideal plant, realistic sensors); ``python -m ipcontrol.experiments.push_envelope
--set KEY=VALUE`` runs it for another design of the controller (its ``--set`` options).
The thesis pushed the roller (50 N, 0.2 s: 10 N·s; §6.3); body pushes are beyond it.
"""

from __future__ import annotations

import argparse
import json
import textwrap
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ipcontrol.errors import InvalidValue
from ipcontrol.estimation.kinematic import check_joint_velocity_cutoff
from ipcontrol.experiments.reproduce import experiment
from ipcontrol.experiments.sweep import SweepRun, read_table, run_sweep
from ipcontrol.experiments.sweep_backends import ExecutionSettings, execution_settings
from ipcontrol.experiments.sweep_spec import SweepOptions
from ipcontrol.sim.config import Push, TrialConfig

__all__ = [
    "Bracket",
    "EnvelopeSetup",
    "bisect_round",
    "envelope_runs",
    "main",
    "plot_envelope",
    "run_envelope",
]

BODIES: tuple[str, ...] = ("pelvis", "torso")
"""The bodies pushed."""
TARGET_NS = 10.0
"""The thesis's roller-push impulse (50 N × 0.2 s, §6.3) [N·s]: the goal for body pushes."""


@dataclass(frozen=True)
class EnvelopeSetup:
    """What an envelope measures.

    Attributes:
        bodies: bodies pushed.
        signs: push directions along world x (+1: the robot's right, -1: its left).
        seeds: trial seeds (each cell is bisected on its own).
        hi_ns: upper end of the first bracket [N·s]; the lower end is 0.
        rounds: trials per cell after the first (each halves the bracket).
        push_start_s: push start [s].
        push_duration_s: push duration [s] (the force is impulse / duration).
        duration_s: trial length [s].
        controller: the registered controller.
        controller_options: its options (nested plain data, as ``run --set``).
        plant: plant fidelity.
        joint_velocity_cutoff_hz: the estimator's joint-velocity low-pass cutoff
            [Hz] (:attr:`~ipcontrol.sim.config.TrialConfig.joint_velocity_cutoff_hz`;
            0: off).
    """

    bodies: tuple[str, ...] = BODIES
    signs: tuple[int, ...] = (1, -1)
    seeds: tuple[int, ...] = (0, 1, 2)
    hi_ns: float = TARGET_NS
    rounds: int = 2
    push_start_s: float = 1.0
    push_duration_s: float = 0.15
    duration_s: float = 4.0
    controller: str = "rhc"
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    plant: str = "ideal"
    joint_velocity_cutoff_hz: float = 0.0

    def __post_init__(self) -> None:
        if not self.bodies or not self.seeds or not self.signs:
            raise InvalidValue("push envelope: bodies, signs and seeds must be non-empty")
        if any(s not in (1, -1) for s in self.signs):
            raise InvalidValue(f"push envelope: signs must be +1 or -1, got {self.signs}")
        if not self.hi_ns > 0 or self.rounds < 0 or not self.push_duration_s > 0:
            raise InvalidValue("push envelope: hi_ns and push_duration_s must be > 0, rounds >= 0")
        if self.push_start_s + self.push_duration_s >= self.duration_s:
            raise InvalidValue("push envelope: the push must end before the trial does")
        check_joint_velocity_cutoff(self.joint_velocity_cutoff_hz)


@dataclass(frozen=True)
class Bracket:
    """One cell's bisection state: ``lo`` balanced (0: assumed), ``hi`` fell (None: not
    yet known to fall; the first probe is the setup's ``hi_ns``)."""

    body: str
    sign: int
    seed: int
    lo: float = 0.0
    hi: float | None = None
    trials: tuple[tuple[float, bool], ...] = ()

    @property
    def key(self) -> str:
        """The cell's name in run ids: ``torso-pos-s0``."""
        return f"{self.body}-{'pos' if self.sign > 0 else 'neg'}-s{self.seed}"


def _probe(b: Bracket, setup: EnvelopeSetup, round_index: int) -> float | None:
    """The impulse this cell is pushed with in ``round_index`` (None: the cell is closed)."""
    if round_index == 0:
        return setup.hi_ns
    if b.hi is None:  # survived hi_ns: nothing above it is measured
        return None
    return 0.5 * (b.lo + b.hi)


def bisect_round(
    brackets: Sequence[Bracket],
    setup: EnvelopeSetup,
    round_index: int,
    outcome: Callable[[Bracket, float], bool],
) -> list[Bracket]:
    """One bisection round: each open cell pushed at its probe, ``outcome(cell,
    impulse)`` telling whether it balanced; returns the updated brackets."""
    out = []
    for b in brackets:
        impulse = _probe(b, setup, round_index)
        if impulse is None:
            out.append(b)
            continue
        ok = outcome(b, impulse)
        trials = (*b.trials, (impulse, ok))
        out.append(replace(b, lo=impulse, trials=trials) if ok else replace(b, hi=impulse, trials=trials))
    return out


def _config(setup: EnvelopeSetup, b: Bracket, impulse: float) -> TrialConfig:
    force = b.sign * impulse / setup.push_duration_s
    return TrialConfig(
        task="bongo",
        plant=setup.plant,
        controller=setup.controller,
        duration_s=setup.duration_s,
        seed=b.seed,
        pushes=(Push(b.body, force, setup.push_start_s, setup.push_duration_s),),
        controller_options=dict(setup.controller_options),
        joint_velocity_cutoff_hz=setup.joint_velocity_cutoff_hz,
    )


def envelope_runs(setup: EnvelopeSetup, brackets: Sequence[Bracket], round_index: int) -> list[SweepRun]:
    """The sweep runs of one round: one per open cell."""
    runs = []
    for b in brackets:
        impulse = _probe(b, setup, round_index)
        if impulse is not None:
            params = {"body": b.body, "sign": b.sign, "impulse_ns": impulse}
            runs.append(SweepRun(f"{b.key}-{impulse:.4f}", _config(setup, b, impulse), params))
    return runs


def run_envelope(out_dir: Path, setup: EnvelopeSetup, settings: ExecutionSettings | None = None) -> dict[str, Any]:
    """Bisect every cell of ``setup`` (round sweeps under ``out_dir/rounds``; a round
    already complete there is read, not run again); returns the results (cells,
    per-body-and-direction minimum over seeds, the setup)."""
    s = settings if settings is not None else execution_settings(default_workers=2)
    brackets = [Bracket(body, sign, seed) for body in setup.bodies for sign in setup.signs for seed in setup.seeds]
    trials: list[dict[str, Any]] = []
    for k in range(setup.rounds + 1):
        runs = envelope_runs(setup, brackets, k)
        if not runs:
            break
        folder = out_dir / "rounds" / f"round-{k}"
        resume = (folder / "sweep.json").exists()
        run_sweep(
            runs, folder, settings=s, resume=resume, options=SweepOptions(trace=False), plot_axes=("impulse_ns", "sign")
        )
        balanced = _round_outcomes(folder, runs)
        trials += _round_trials(folder, runs, k)
        brackets = bisect_round(brackets, setup, k, _outcome_of(balanced))
    return {**_results(setup, brackets), "trials": trials}


TRIAL_COLUMNS: tuple[str, ...] = (
    "balanced",
    "failure",
    "failure_time_s",
    "max_abs_roller_x_m",
    "max_abs_board_angle_rad",
    "max_abs_com_x_m",
    "min_cop_margin_m",
)
"""The summary columns :func:`run_envelope` keeps per trial (``results["trials"]``)."""


def _round_trials(folder: Path, runs: Sequence[SweepRun], round_index: int) -> list[dict[str, Any]]:
    """Each run of a round's sweep: its cell, impulse and :data:`TRIAL_COLUMNS`."""
    table = read_table(folder)
    names = [c for c in TRIAL_COLUMNS if c in table.column_names]
    rows = {r: i for i, r in enumerate(table.column("run").to_pylist())}
    cols = {c: table.column(c).to_pylist() for c in names}
    out = []
    for r in runs:
        i = rows[r.run_id]
        out.append({"run": r.run_id, "round": round_index, **r.params, **{c: cols[c][i] for c in names}})
    return out


def _outcome_of(balanced: Mapping[str, bool]) -> Callable[[Bracket, float], bool]:
    def outcome(b: Bracket, impulse: float) -> bool:
        return balanced[b.key]

    return outcome


def _round_outcomes(folder: Path, runs: Sequence[SweepRun]) -> dict[str, bool]:
    """Whether each cell's run of a round's sweep balanced, by cell key."""
    table = read_table(folder)
    ids = table.column("run").to_pylist()
    status = table.column("status").to_pylist()
    balanced = table.column("balanced").to_pylist() if "balanced" in table.column_names else [None] * len(ids)
    rows = {i: (st, ok) for i, st, ok in zip(ids, status, balanced, strict=True)}
    out = {}
    for r in runs:
        st, ok = rows[r.run_id]
        if st != "ok":
            raise InvalidValue(f"push envelope: run {r.run_id} in {folder} did not finish ({st})")
        out[r.run_id.rsplit("-", 1)[0]] = bool(ok)
    return out


def _results(setup: EnvelopeSetup, brackets: Sequence[Bracket]) -> dict[str, Any]:
    cells = [
        {
            "body": b.body,
            "sign": b.sign,
            "seed": b.seed,
            "survived_ns": b.lo,
            "fell_ns": b.hi,
            "trials": [{"impulse_ns": i, "balanced": ok} for i, ok in b.trials],
        }
        for b in brackets
    ]
    summary = []
    for body in setup.bodies:
        for sign in setup.signs:
            mine = [b for b in brackets if b.body == body and b.sign == sign]
            summary.append(
                {
                    "body": body,
                    "sign": sign,
                    "min_survived_ns": min(b.lo for b in mine),
                    "max_survived_ns": max(b.lo for b in mine),
                    "min_fell_ns": min((b.hi for b in mine if b.hi is not None), default=None),
                    "meets_target": all(b.lo >= TARGET_NS for b in mine),
                }
            )
    setup_dict = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in setup.__dict__.items()}
    return {"setup": setup_dict, "target_ns": TARGET_NS, "cells": cells, "envelope": summary}


def plot_envelope(results: Mapping[str, Any], path: Path, title: str = "") -> Path:
    """Bar chart: per body and direction, the largest impulse survived (bar: the worst
    seed; dots: each seed; whisker up to the smallest impulse that fell)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["envelope"]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    labels = []
    for i, row in enumerate(rows):
        labels.append(f"{row['body']} {'+x' if row['sign'] > 0 else '-x'}")
        ax.bar(i, row["min_survived_ns"], color="tab:blue", alpha=0.6)
        if row["min_fell_ns"] is not None:
            ax.plot([i, i], [row["min_survived_ns"], row["min_fell_ns"]], color="tab:red", lw=1.5)
        cells = [c for c in results["cells"] if c["body"] == row["body"] and c["sign"] == row["sign"]]
        ax.plot([i] * len(cells), [c["survived_ns"] for c in cells], "k.", ms=6)
    ax.axhline(
        results["target_ns"], color="k", ls="--", lw=1, label=f"{results['target_ns']:g} N·s (thesis roller push)"
    )
    ax.set_xticks(range(len(rows)), labels)
    ax.set_ylabel("largest impulse survived [N·s]")
    text = title or "push envelope (bar: worst seed; red: bracket to the first fall)"
    ax.set_title("\n".join(textwrap.wrap(text, 80)), fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _table(results: Mapping[str, Any]) -> str:
    lines = ["body    dir  survived [N·s] (worst / best seed)  first fall [N·s]  >= 10 N·s"]
    for r in results["envelope"]:
        fell = f"{r['min_fell_ns']:.2f}" if r["min_fell_ns"] is not None else "-"
        lines.append(
            f"{r['body']:<7} {'+x' if r['sign'] > 0 else '-x'}   {r['min_survived_ns']:>6.2f} / {r['max_survived_ns']:<6.2f}"
            f"                      {fell:>8}  {r['meets_target']}"
        )
    return "\n".join(lines)


BODY_PUSH_RECIPE: tuple[str, ...] = (
    "rhc.action_bound=0.2",
    "base.gains.Kp=20",
    "task_model.second_action=com_shift",
    "rhc.second_action_bound=0.04",
)
"""The ``--set`` recipe of the ``rhc`` design that survives 10 N·s body pushes
(docs/body_pushes.md): the board-tilt bound doubled (0.1 → 0.2), the base policy
twice as stiff (the thesis's Kp 10 → 20, item b's kp ×2) and the second action, the
lateral CoM shift, within ±4 cm.  Not the default: it changes every trial of the
controller."""


BODY_PUSH_CUTOFF_HZ = 40.0
"""The estimator's joint-velocity low-pass cutoff [Hz] with which the recipe survives
10 N·s in every cell (docs/body_pushes.md: 35–45 Hz do; 30 and 50 Hz lose a torso
cell)."""


def _options(sets: Sequence[str]) -> dict[str, Any]:
    """Nested controller options from ``--set KEY=VALUE`` texts."""
    options: dict[str, Any] = {}
    for text in sets:
        path, value = _set_value(text)
        node = options
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = value
    return options


QUICK = EnvelopeSetup(bodies=("torso",), signs=(1,), seeds=(0,), hi_ns=8.0, rounds=0, duration_s=1.5, push_start_s=0.5)
"""The ``--quick`` envelope: one cell, one trial."""


@experiment("push-envelope", "§6.3 (beyond)", "rhc on the bongo-board: largest pelvis / torso push survived, 3 seeds")
def _push_envelope(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    setup = QUICK if quick else EnvelopeSetup()
    results = run_envelope(out_dir, setup)
    plot_envelope(results, out_dir / "push_envelope.png")
    return results, _table(results)


@experiment(
    "push-envelope-body-push",
    "§6.3 (beyond)",
    "rhc with the body-push recipe and the 40 Hz joint-rate low-pass: 10 N·s per cell, 3 seeds, 8 s",
)
def _push_envelope_body_push(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
    options = _options(BODY_PUSH_RECIPE)
    if quick:
        setup = replace(QUICK, controller_options=options, joint_velocity_cutoff_hz=BODY_PUSH_CUTOFF_HZ)
    else:
        setup = EnvelopeSetup(
            rounds=0, duration_s=8.0, controller_options=options, joint_velocity_cutoff_hz=BODY_PUSH_CUTOFF_HZ
        )
    results = run_envelope(out_dir, setup)
    plot_envelope(
        results,
        out_dir / "push_envelope.png",
        title=f"body-push recipe, {BODY_PUSH_CUTOFF_HZ:g} Hz joint-rate low-pass",
    )
    return results, _table(results)


def _set_value(text: str) -> tuple[list[str], Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise InvalidValue(f"--set: expected KEY=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.split("."), value


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ipcontrol.experiments.push_envelope``: the envelope of one design."""
    p = argparse.ArgumentParser(
        prog="python -m ipcontrol.experiments.push_envelope", description=__doc__.split("\n")[0]
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (round sweeps, results.json, figure)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a controller option")
    p.add_argument("--bodies", default=",".join(BODIES), help="comma-separated bodies")
    p.add_argument("--signs", default="1,-1", help="comma-separated directions (+1, -1)")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    p.add_argument("--hi", type=float, default=EnvelopeSetup.hi_ns, help="upper end of the first bracket [N·s]")
    p.add_argument("--rounds", type=int, default=EnvelopeSetup.rounds, help="bisection rounds after the first")
    p.add_argument("--duration", type=float, default=EnvelopeSetup.duration_s, help="trial length [s]")
    p.add_argument("--workers", type=int, default=2, help="local worker processes")
    p.add_argument(
        "--joint-velocity-cutoff",
        type=float,
        default=0.0,
        metavar="HZ",
        help="the estimator's joint-velocity low-pass cutoff [Hz] (ipcontrol run --joint-velocity-cutoff; 0: off)",
    )
    a = p.parse_args(argv)
    options = _options(a.set)
    setup = EnvelopeSetup(
        bodies=tuple(a.bodies.split(",")),
        signs=tuple(int(s) for s in a.signs.split(",")),
        seeds=tuple(int(s) for s in a.seeds.split(",")),
        hi_ns=a.hi,
        rounds=a.rounds,
        duration_s=a.duration,
        controller_options=options,
        joint_velocity_cutoff_hz=a.joint_velocity_cutoff,
    )
    results = run_envelope(a.out, setup, ExecutionSettings(workers=a.workers))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    plot_envelope(results, a.out / "push_envelope.png", title=" ".join(a.set) or "rhc defaults")
    print(_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
