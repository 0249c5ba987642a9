"""The seesaw experiments of thesis §6.1 with the Policy Mixing controller: each
scenario of :mod:`ipcontrol.tasks.seesaw` as a trial configuration, run, summarised
and plotted (data-producing functions; plots are separate).

Every scenario runs on a plant with the hardware's troubles (§6.1.3): a 40 N lateral
umbilical force at the pelvis, a 0.02 rad zero-offset error on both ankle roll
encoders (the joints that tilt the feet in the plank's plane;
``TrialConfig.joint_zero_offsets_rad``) and a seeded ±10 % mass-model error in the
controller's model.  The plank starts on its left stop (``initial_board_angle_rad = -0.1745``).

Run ``python -m ipcontrol.experiments.seesaw S4 [--plant ideal] [--out DIR]``;
results go to ``benchmarks/results/seesaw_<scenario>_<plant>.json`` and figures to
``docs/figures/mixing_<scenario>_<plant>.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.adaptation import ADAPTATIONS, check_adaptation_names
from ipcontrol.errors import InvalidChoice
from ipcontrol.experiments.io import save_figure
from ipcontrol.options import apply_overrides, describe, from_dict, to_dict
from ipcontrol.policies.mixing.options import MixingOptions
from ipcontrol.sim.config import Hold, Push, TrialConfig, default_config
from ipcontrol.tasks.seesaw import options as seesaw_settings
from ipcontrol.tasks.seesaw.scenarios import (
    ABLATED,
    PERTURBATION,
    PLANK_HOLD,
    PLANK_PUSH,
    S5_ANALYSE_S,
    TROUBLES,
    default_scenario,
)
from ipcontrol.tasks.seesaw.scenarios import SCENARIOS as _SCENARIOS

SCENARIOS: tuple[str, ...] = tuple(_SCENARIOS)
S5_DURATION_S = S5_ANALYSE_S
"""S5 analyses the S1 trial up to here (the CoM has moved 11 cm; the plank tips at ≈ 4.45 s)."""
__all__ = [
    "ABLATED",
    "SCENARIOS",
    "ScenarioOutcome",
    "ablation_table",
    "dominance",
    "hardware_troubles",
    "mixing_defaults",
    "plank_hold",
    "plank_push",
    "run_scenario",
    "scenario_config",
]


def hardware_troubles(config: TrialConfig) -> TrialConfig:
    """``config`` with the umbilical, the ankle zero-offset error and the mass error,
    the plank on its left stop and the mixing controller (§6.1.3,
    :data:`ipcontrol.tasks.seesaw.TROUBLES`), where ``config`` leaves them at 0."""
    changes: dict[str, Any] = {"controller": "mixing"}
    if not config.joint_zero_offsets_rad:
        from ipcontrol.world.robot import load_robot

        legs = load_robot(config.robot).legs
        changes["joint_zero_offsets_rad"] = {
            legs[side]["ankle_roll"]: TROUBLES.ankle_zero_offset_rad for side in ("left", "right")
        }
    if config.umbilical_n == 0.0:
        changes["umbilical_n"] = TROUBLES.umbilical_n
    if config.mass_error == 0.0:
        changes["mass_error"] = TROUBLES.mass_error
    if config.task == "seesaw" and config.initial_board_angle_rad == 0.0:
        changes["initial_board_angle_rad"] = TROUBLES.start_angle_rad
    return config.replace(**changes)


def _dotted_keys(data: Mapping[str, Any], leaves: set[str], prefix: str = "") -> Iterable[str]:
    """The dotted option keys ``data`` (nested tables) sets; ``leaves``: every option's key."""
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and dotted not in leaves:
            yield from _dotted_keys(value, leaves, dotted + ".")
        else:
            yield dotted


def mixing_defaults(config: TrialConfig, rock: int | None = None) -> TrialConfig:
    """The defaults of ``ipcontrol run seesaw --controller mixing``: the hardware
    troubles and the controller options of S1 -- or of S2/S3 (the desired CoM held
    2 cm left of the pivot) when a hand (``--hold``) or a push acts on the plank --
    except the options ``config.controller_options`` sets; the options are written
    resolved (every key).  With ``rock`` (``run --rock N``): the rocking settings
    for N end switches (:func:`ipcontrol.tasks.seesaw.options.rock_options`) instead.

    Raises:
        InvalidOption: a bad key or value in ``config.controller_options``.
    """
    config = hardware_troubles(config)
    pushed = any(p.target in ("board", "plank") for p in config.pushes) or bool(config.holds)
    given = from_dict(MixingOptions, config.controller_options)
    keep = set(_dotted_keys(config.controller_options, {info.key for info in describe(MixingOptions)}))
    if rock is not None:
        opts = seesaw_settings.rock_options(rock, given, keep)
    else:
        opts = seesaw_settings.mixing_options(default_scenario(pushed), given, keep)
    return config.replace(controller_options=to_dict(opts))


def plank_hold(scenario: str) -> Hold:
    """The S2/S3 hand: the plank's raised end pushed down half way and held there
    (a servo of 3000 N·m/rad, 150 N·m·s/rad, at most 300 N at 0.4 m from the pivot:
    :class:`~ipcontrol.sim.config.Hold`; :data:`ipcontrol.tasks.seesaw.scenarios.PLANK_HOLD`)."""
    h = PLANK_HOLD[scenario]
    return Hold("board", h.angle_rad, h.start_s, h.move_s, h.hold_s)


def plank_push(scenario: str) -> Push:
    """The constant-force S2/S3 press on the plank's raised end
    (:data:`ipcontrol.tasks.seesaw.scenarios.PLANK_PUSH`)."""
    p = PLANK_PUSH[scenario]
    return Push("board", p.force_n, p.start_s, p.duration_s, axis="z", offset_m=p.offset_m)


def scenario_config(
    scenario: str,
    plant: str = "ideal",
    *,
    seed: int = 0,
    duration_s: float | None = None,
    disable: Sequence[str] = (),
    perturbed: bool = False,
    solve_mode: str = "qr",
) -> TrialConfig:
    """The trial configuration of one scenario (its controller options resolved).

    Raises:
        InvalidChoice: unknown scenario or adaptation name.
    """
    if scenario not in SCENARIOS:
        raise InvalidChoice("seesaw scenario", scenario, SCENARIOS)
    check_adaptation_names(disable)
    spec = _SCENARIOS[scenario]
    options = apply_overrides(
        seesaw_settings.mixing_options(scenario),
        {"adaptation.disable": list(disable), "solve.mode": solve_mode},
    )
    pushes: tuple[Push, ...] = ()
    holds: tuple[Hold, ...] = (plank_hold(scenario),) if spec.hold is not None else ()
    # §6.1.2: the experimenter pushed the plank so that it moved; S2 held it in place
    # for a while, S3 let it return to the left at once.  Here the robot first shifts
    # its weight to 2 cm left of the pivot, then a hand pushes the plank's raised end
    # down, half way, and holds it there for 1.5 s (S2) or lets go at once (S3).
    # S4 / S5 hold the CoM on the stop; S4 perturbed adds a pelvis push.
    if scenario in ("S4", "S5") and perturbed:
        pushes = (Push("pelvis", PERTURBATION.force_n, PERTURBATION.start_s, PERTURBATION.duration_s),)
    base = default_config(
        "seesaw",
        plant=plant,
        seed=seed,
        duration_s=duration_s or spec.duration_s,
        pushes=pushes,
        holds=holds,
        controller_options=to_dict(options),
    )
    return hardware_troubles(base)


@dataclass(frozen=True)
class ScenarioOutcome:
    """Summary of one trial of a scenario (plain data, JSON-friendly)."""

    scenario: str
    plant: str
    disabled: tuple[str, ...]
    perturbed: bool
    balanced: bool
    failure: str | None
    failure_time_s: float | None
    max_abs_board_angle_rad: float
    final_board_angle_rad: float
    tipped: bool
    fallbacks: int
    kf_error_x_final_m: float
    control_tick_us_median: float
    seed: int = 0
    max_abs_board_rate_rad_s: float = 0.0
    board_excursion_rad: float = 0.0
    first_cross_time_s: float | None = None


def run_scenario(
    config: TrialConfig, scenario: str, disabled: Sequence[str] = (), perturbed: bool = False
) -> tuple[ScenarioOutcome, Any]:
    """Run one trial; returns its outcome and the trace."""
    from ipcontrol.experiments.trial import run_trial

    r = run_trial(config)
    t = r.trace
    angle = np.asarray(t["board.angle"])
    time = np.asarray(t["time"])
    crossed = np.nonzero(angle * config.initial_board_angle_rad < 0)[0]
    out = ScenarioOutcome(
        scenario=scenario,
        plant=config.plant,
        disabled=tuple(disabled),
        perturbed=perturbed,
        balanced=bool(r.summary["balanced"]),
        failure=r.summary["failure"],
        failure_time_s=r.summary["failure_time_s"],
        max_abs_board_angle_rad=float(np.max(np.abs(angle))),
        final_board_angle_rad=float(angle[-1]),
        tipped=bool(angle[-1] * config.initial_board_angle_rad < 0),
        fallbacks=int(np.asarray(t["ctrl.fallbacks"])[-1]),
        kf_error_x_final_m=float(np.asarray(t["ctrl.kf.error.x"])[-1]),
        control_tick_us_median=float(r.summary["control_tick_us_median"]),
        seed=config.seed,
        max_abs_board_rate_rad_s=float(np.max(np.abs(np.asarray(t["board.rate"])))),
        board_excursion_rad=float(np.max(np.abs(angle - config.initial_board_angle_rad))),
        first_cross_time_s=float(time[crossed[0]]) if crossed.size else None,
    )
    return out, t


def ablation_table(plant: str = "ideal", seed: int = 0, duration_s: float | None = None) -> list[ScenarioOutcome]:
    """S4: every adaptation of :data:`ABLATED` removed in turn (plus none removed),
    each unperturbed and perturbed."""
    from ipcontrol.experiments.sweep_backends import map_items

    jobs = []
    for removed in ((), *((a,) for a in ABLATED)):
        for perturbed in (False, True):
            cfg = scenario_config("S4", plant, seed=seed, duration_s=duration_s, disable=removed, perturbed=perturbed)
            jobs.append((cfg, removed, perturbed))
    return map_items(_ablation_outcome, jobs, desc="S4 ablation")


def _ablation_outcome(job: tuple[TrialConfig, tuple[str, ...], bool]) -> ScenarioOutcome:
    cfg, removed, perturbed = job
    return run_scenario(cfg, "S4", removed, perturbed)[0]


def dominance(trace: Any) -> dict[str, dict[str, float]]:
    """S5: max |desired - achieved| of each sub-policy over the mixing phase, in the
    thesis's units (Fig. 6.1): the lumped-mass moment about the desired CoP about
    the forward axis [N·m], the left ankle roll (the plank-plane ankle) as a torque
    [N·m] (acceleration error times its inertia) and the left foot's moment about
    its sole x axis [N·m]."""
    phase = np.asarray(trace["ctrl.phase"]) > 0
    out = {}
    for key, label in (
        ("ctrl.err.balance.y", "balance: moment about desired CoP [N·m]"),
        ("ctrl.err.posture_torque.left_ankle_roll", "posture: left ankle roll torque [N·m]"),
        ("ctrl.err.contact.left", "contact: left foot moment about sole x [N·m]"),
    ):
        v = np.abs(np.asarray(trace[key])[phase])
        out[label] = {
            "max": float(v.max()) if v.size else float("nan"),
            "rms": float(np.sqrt(np.mean(v**2))) if v.size else float("nan"),
        }
    return out


_W: dict[str, float] = to_dict(seesaw_settings.mixing_options("S1").weights)
"""The weights of the S1 trial S5 analyses."""


def plot_dominance(trace: Any, path: Path) -> Path:
    """Fig. 6.1 analogue: the three action errors over the trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = np.asarray(trace["time"])
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for ax, (key, label) in zip(
        axes,
        (
            ("ctrl.err.balance.y", f"lumped mass: moment about\ndesired CoP [N·m] (w={_W['balance']:g})"),
            ("ctrl.err.contact.left", f"contact load: left foot\nmoment about sole x [N·m] (w={_W['contact']:g})"),
            (
                "ctrl.err.posture_torque.left_ankle_roll",
                f"posture: left ankle roll\n(as torque) [N·m] (w={_W['posture']:g})",
            ),
        ),
        strict=True,
    ):
        ax.plot(time, np.asarray(trace[key]), lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Policy dominance (cf. thesis Fig. 6.1): desired minus achieved action")
    fig.tight_layout()
    save_figure(fig, path)
    return path


def plot_trial(trace: Any, path: Path, title: str) -> Path:
    """Board angle, CoM (true, estimated, desired), and the Kalman error estimate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = np.asarray(trace["time"])
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    axes[0].plot(time, np.asarray(trace["board.angle"]))
    axes[0].set_ylabel("plank angle [rad]")
    for key, label in (
        ("com.x", "CoM true"),
        ("ctrl.com_est.x", "CoM estimated"),
        ("ctrl.com_des.x", "CoM desired"),
        ("ctrl.cop_des.x", "CoP desired"),
    ):
        axes[1].plot(time, np.asarray(trace[key]), label=label)
    axes[1].set_ylabel("lateral x [m]\n(pivot at 0)")
    axes[1].legend(fontsize=8)
    axes[2].plot(time, np.asarray(trace["ctrl.kf.error.x"]), label="Kalman model error x")
    axes[2].plot(time, np.asarray(trace["ctrl.lam_int.norm"]) / 100.0, label="|C_λ Σλ_err| / 100")
    axes[2].legend(fontsize=8)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipcontrol.experiments.seesaw", description=__doc__.split("\n")[0])
    parser.add_argument("scenario", choices=SCENARIOS)
    parser.add_argument("--plant", default="ideal")
    parser.add_argument("--seed", type=int, default=None, help="one seed (default: --seeds)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds to run (default 0 1 2)")
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--results", default="benchmarks/results")
    parser.add_argument("--figures", default="docs/figures")
    args = parser.parse_args(argv)
    seeds = [args.seed] if args.seed is not None else list(args.seeds)
    results, figures = Path(args.results), Path(args.figures)
    results.mkdir(parents=True, exist_ok=True)
    name = f"{args.scenario}_{args.plant}"
    payload: dict[str, Any] = {"scenario": args.scenario, "plant": args.plant, "seeds": seeds}
    if args.scenario == "S4":
        rows = [r for seed in seeds for r in ablation_table(args.plant, seed, args.duration)]
        payload.update(adaptations=list(ADAPTATIONS), rows=[r.__dict__ for r in rows])
    elif args.scenario == "S5":  # Fig. 6.1: the S1 trial without disturbance, until before the plank tips
        cfg = scenario_config("S1", args.plant, seed=seeds[0], duration_s=args.duration or S5_DURATION_S)
        outcome, trace = run_scenario(cfg, args.scenario)
        payload.update(seeds=seeds[:1], outcome=outcome.__dict__, dominance=dominance(trace))
        plot_dominance(trace, figures / f"mixing_S5_{args.plant}.png")
    else:
        outcomes = []
        for i, seed in enumerate(seeds):
            cfg = scenario_config(args.scenario, args.plant, seed=seed, duration_s=args.duration)
            outcome, trace = run_scenario(cfg, args.scenario)
            outcomes.append(outcome.__dict__)
            if i == 0:
                plot_trial(
                    trace, figures / f"mixing_{name}.png", f"{args.scenario} on the {args.plant} plant (seed {seed})"
                )
        payload.update(outcomes=outcomes, balanced=sum(bool(o["balanced"]) for o in outcomes))
    (results / f"seesaw_{name}.json").write_text(json.dumps(payload, indent=2, default=str) + "\n")
    print(json.dumps(payload, indent=2, default=str))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
