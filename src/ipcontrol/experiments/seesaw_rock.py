"""Rocking the seesaw (thesis §1.1, §6.1.2) with the Policy Mixing controller: the
plank taken from stop to stop N times, and pushes on the pelvis and on the plank at
ten phases of one switch (data-producing functions; plots are separate).

Every trial runs with the hardware's troubles of the seesaw scenarios (40 N
umbilical, 0.02 rad ankle-roll zero offsets, ±10 % mass error:
:func:`ipcontrol.experiments.seesaw.hardware_troubles`) and the rocking settings
(:data:`ipcontrol.tasks.seesaw.options.ROCK`).  ``ipcontrol reproduce seesaw-rock``
runs it (:mod:`ipcontrol.experiments.seesaw_reproduce`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.seesaw import hardware_troubles
from ipcontrol.options import apply_overrides, from_dict, to_dict
from ipcontrol.policies.mixing.options import MixingOptions
from ipcontrol.sim.config import Push, TrialConfig, default_config
from ipcontrol.tasks.seesaw import options as seesaw_settings
from ipcontrol.tasks.seesaw.rocking import board_rests

__all__ = [
    "PELVIS_PUSH_N",
    "PHASES",
    "PLANK_PUSH_N",
    "PushOutcome",
    "RockOutcome",
    "leg_starts",
    "phase_push",
    "plot_phase_survival",
    "plot_rocking",
    "rock_config",
    "rock_duration_s",
    "rocking_config",
    "run_rock",
]

ROCK_START_S = 1.0
"""The first switch starts here (``com.shift_start_s``) [s]."""
ROCK_SWITCH_S = 6.0
"""The time one switch takes, for ``run --rock N``'s default trial length [s]."""
PHASES = 10
"""Pushes at this many phases of one switch."""
PELVIS_PUSH_N = (40.0, 0.2)
"""The pelvis push while rocking: force [N], duration [s] (lateral, towards the raised end)."""
PLANK_PUSH_N = (20.0, 0.3)
"""The push on the plank while rocking: force [N], duration [s] (down, on the raised end)."""
PLANK_PUSH_OFFSET_M = 0.4
"""Where the plank push presses: this far from the pivot along the plank [m]."""
AFTER_PUSH_S = 3.0
"""A push trial runs this long after its push [s]."""


def rock_duration_s(switches: int) -> float:
    """The default length of a rocking trial of ``switches`` switches [s] (1 s start,
    :data:`ROCK_SWITCH_S` per switch, 3 s to settle after the last)."""
    return ROCK_START_S + ROCK_SWITCH_S * switches + 3.0


def rocking_config(config: TrialConfig, switches: int, duration_s: float | None = None) -> TrialConfig:
    """``config`` (the mixing controller on the seesaw) rocking ``switches`` times:
    ``com.target = rock`` and ``seesaw.rock.switches`` set on its controller options,
    and its length ``duration_s`` (None: :func:`rock_duration_s`).

    Raises:
        InvalidOption: ``switches`` outside 0..100, or a bad option in ``config``.
    """
    opts = from_dict(MixingOptions, config.controller_options)
    opts = apply_overrides(opts, {"com.target": "rock", "seesaw.rock.switches": switches})
    return config.replace(
        controller_options=to_dict(opts),
        duration_s=duration_s if duration_s is not None else rock_duration_s(switches),
    )


def rock_config(
    plant: str,
    seed: int,
    switches: int,
    *,
    duration_s: float | None = None,
    pushes: Sequence[Push] = (),
    overrides: dict[str, Any] | None = None,
) -> TrialConfig:
    """A rocking trial: the seesaw troubles, the :data:`ROCK` settings for
    ``switches`` switches, plus the controller option ``overrides`` (dotted keys)."""
    opts = seesaw_settings.rock_options(switches)
    if overrides:
        opts = apply_overrides(opts, overrides)
    base = default_config(
        "seesaw",
        plant=plant,
        seed=seed,
        duration_s=duration_s if duration_s is not None else rock_duration_s(switches),
        pushes=tuple(pushes),
        controller_options=to_dict(opts),
    )
    return hardware_troubles(base)


@dataclass(frozen=True)
class RockOutcome:
    """One rocking trial (plain data, JSON-friendly)."""

    plant: str
    seed: int
    switches_asked: int
    balanced: bool
    failure: str | None
    failure_time_s: float | None
    board_end_switches: int
    board_rock_backs: int
    rest_sides: tuple[int, ...]
    rest_starts_s: tuple[float, ...]
    fallbacks: int
    duration_s: float


def outcome_of(config: TrialConfig, summary: dict[str, Any], trace: Any) -> RockOutcome:
    """The :class:`RockOutcome` of a finished trial."""
    rests = board_rests(np.asarray(trace["time"]), np.asarray(trace["board.angle"]))
    opts = from_dict(MixingOptions, config.controller_options)
    return RockOutcome(
        plant=config.plant,
        seed=config.seed,
        switches_asked=opts.seesaw.rock.switches,
        balanced=bool(summary["balanced"]),
        failure=summary["failure"],
        failure_time_s=summary["failure_time_s"],
        board_end_switches=int(summary["board_end_switches"]),
        board_rock_backs=int(summary["board_rock_backs"]),
        rest_sides=tuple(r.side for r in rests),
        rest_starts_s=tuple(round(r.start_s, 3) for r in rests),
        fallbacks=int(np.asarray(trace["ctrl.fallbacks"])[-1]),
        duration_s=float(summary["simulated_s"]),
    )


def run_rock(config: TrialConfig) -> tuple[RockOutcome, Any]:
    """Run one rocking trial; its outcome and trace."""
    from ipcontrol.experiments.trial import run_trial

    r = run_trial(config)
    return outcome_of(r.config, r.summary, r.trace), r.trace


def leg_starts(trace: Any, tol_m: float = 1e-4, pivot_x: float = 0.0) -> list[float]:
    """When each switch started [s], read off ``ctrl.com_des.x``: the desired CoM's
    first move after the mixer took over, and every later time it turns from moving
    away from the pivot (``pivot_x``, world x [m]) to moving towards it, or moves
    again after 0.2 s at rest.  The pace rule may start a switch the tick the desired
    CoM reaches its rest point, so a start need not follow a rest; a rock-back's
    return over the pivot counts as a start."""
    t = np.asarray(trace["time"])
    x = np.asarray(trace["ctrl.com_des.x"])
    phase = np.asarray(trace["ctrl.phase"]) > 0
    r = np.abs(x - pivot_x)
    dr = np.zeros_like(r)
    dr[1:] = np.diff(r)
    dr[1:][~phase[:-1]] = 0.0  # the mixer's first tick: the desired CoM appears in the record
    eps = tol_m * 1e-3
    starts: list[float] = []
    still = 0
    outward = False  # the last move was away from the pivot
    for i in range(1, len(t)):
        if not phase[i]:
            continue
        if abs(dr[i]) > eps:
            inward = dr[i] < 0
            if not starts or still >= 200 or (inward and outward):
                starts.append(float(t[i]))
            outward = not inward
            still = 0
        else:
            still += 1
    return starts


@dataclass(frozen=True)
class PushOutcome:
    """One push while rocking (plain data)."""

    plant: str
    seed: int
    kind: str
    phase: float
    time_s: float
    force_n: float
    board_angle_rad: float
    balanced: bool
    failure: str | None
    failure_time_s: float | None
    board_end_switches: int


def phase_push(kind: str, time_s: float, board_angle: float) -> Push:
    """The push of ``kind`` (``pelvis`` or ``plank``) at ``time_s``, towards the raised
    end of a plank at ``board_angle``: a 40 N, 0.2 s lateral pelvis push, or a 20 N,
    0.3 s press down on the raised end 0.4 m from the pivot."""
    raised = 1.0 if board_angle < 0 else -1.0
    if kind == "pelvis":
        f, dur = PELVIS_PUSH_N
        return Push("pelvis", raised * f, time_s, dur)
    f, dur = PLANK_PUSH_N
    return Push("board", -f, time_s, dur, axis="z", offset_m=raised * PLANK_PUSH_OFFSET_M)


def push_trials(plant: str, seed: int, reference: Any, switches: int, phases: int = PHASES) -> list[TrialConfig]:
    """The push trials of one plant: each push kind at ``phases`` phases of the first
    switch of the unperturbed ``reference`` trace (from its start to the start of the
    next switch), each trial running :data:`AFTER_PUSH_S` past its push."""
    starts = leg_starts(reference)
    t = np.asarray(reference["time"])
    angle = np.asarray(reference["board.angle"])
    t0, t1 = starts[0], starts[1] if len(starts) > 1 else float(t[-1])
    out = []
    for kind in ("pelvis", "plank"):
        for k in range(phases):
            tp = t0 + (t1 - t0) * k / phases
            a = float(angle[min(int(np.searchsorted(t, tp)), len(t) - 1)])
            cfg = rock_config(plant, seed, switches, duration_s=tp + AFTER_PUSH_S, pushes=(phase_push(kind, tp, a),))
            out.append(cfg)
    return out


def push_outcome(config: TrialConfig, summary: dict[str, Any], t0: float, t1: float, angle: float) -> PushOutcome:
    """The :class:`PushOutcome` of a finished push trial (its phase from the reference
    switch's start ``t0`` and end ``t1``)."""
    p = config.pushes[0]
    return PushOutcome(
        plant=config.plant,
        seed=config.seed,
        kind="pelvis" if p.target == "pelvis" else "plank",
        phase=round((p.start_s - t0) / (t1 - t0), 3),
        time_s=p.start_s,
        force_n=p.force_n,
        board_angle_rad=angle,
        balanced=bool(summary["balanced"]),
        failure=summary["failure"],
        failure_time_s=summary["failure_time_s"],
        board_end_switches=int(summary["board_end_switches"]),
    )


def plot_rocking(traces: dict[str, Any], path: Path, title: str) -> Path:
    """Plank angle and lateral CoM (true, estimated, desired) of rocking trials, one
    column per entry of ``traces`` (e.g. the plants)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(traces), figsize=(6 * len(traces), 5), sharex=True, squeeze=False)
    for j, (name, trace) in enumerate(traces.items()):
        time = np.asarray(trace["time"])
        axes[0, j].plot(time, np.asarray(trace["board.angle"]), lw=0.8)
        axes[0, j].set_title(name, fontsize=9)
        axes[0, j].set_ylabel("plank angle [rad]")
        for key, label in (("com.x", "CoM true"), ("ctrl.com_est.x", "CoM estimated"), ("ctrl.com_des.x", "desired")):
            axes[1, j].plot(time, np.asarray(trace[key]), lw=0.8, label=label)
        axes[1, j].set_ylabel("lateral x [m] (pivot at 0)")
        axes[1, j].set_xlabel("time [s]")
        axes[1, j].legend(fontsize=7)
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def plot_phase_survival(rows: Sequence[PushOutcome], path: Path) -> Path:
    """Survival (balanced to the trial's end) of each push kind at each phase, one
    panel per plant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plants = sorted({r.plant for r in rows})
    fig, axes = plt.subplots(1, len(plants), figsize=(5 * len(plants), 3.2), squeeze=False, sharey=True)
    for ax, plant in zip(axes[0], plants, strict=True):
        for offset, kind, label in ((-0.02, "pelvis", "pelvis 40 N, 0.2 s"), (0.02, "plank", "plank 20 N, 0.3 s")):
            sel = [r for r in rows if r.plant == plant and r.kind == kind]
            phases = sorted({r.phase for r in sel})
            rate = [np.mean([r.balanced for r in sel if r.phase == p]) for p in phases]
            bars = ax.bar(np.asarray(phases) + offset, rate, width=0.04, label=label)
            failed = [p for p, v in zip(phases, rate, strict=True) if v == 0]
            ax.scatter(
                np.asarray(failed) + offset,
                np.full(len(failed), 0.04),
                marker="x",
                color=bars.patches[0].get_facecolor() if bars.patches else "k",
            )
        ax.set_xlim(-0.08, 0.98)
        ax.set_xticks(np.arange(PHASES) / PHASES)
        ax.set_title(f"{plant} plant (×: failed)", fontsize=9)
        ax.set_xlabel("phase of the switch (0: the shift starts)")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("survived")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Pushes while rocking: survival per phase")
    fig.tight_layout()
    save_figure(fig, path)
    return path


def as_dicts(rows: Sequence[Any]) -> list[dict[str, Any]]:
    """Dataclass rows as JSON-friendly dicts."""
    return [asdict(r) for r in rows]
