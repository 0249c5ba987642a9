"""The seesaw experiments of thesis §6.1 with the Policy Mixing controller.

Scenarios (data-producing functions; plots are separate):

``S1``  the desired CoM moves slowly to its mirror image about the pivot; the plank
        should tip to the other stop (§6.1.2), with hysteresis in the desired CoM.
``S2``  a hand pushes the plank up off its stop and holds it there, ``S3`` the same
        push let go at once (§6.1.2).
``S4``  ablations: each adaptation of §5.4 removed in turn, unperturbed and perturbed.
``S5``  policy dominance (Fig. 6.1): each sub-policy's desired minus achieved action.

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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.adaptation import ADAPTATIONS, check_adaptation_names
from ipcontrol.errors import InvalidChoice
from ipcontrol.experiments.io import save_figure
from ipcontrol.sim.config import Hold, Push, TrialConfig, default_config

SCENARIOS: tuple[str, ...] = ("S1", "S2", "S3", "S4", "S5")
PLANK_OPTIONS: dict[str, Any] = {
    # the plank off its stops (docs/policy_mixing.md, "The plank"): the plank row asks
    # for the acceleration the balance policy's CoP gives it; the lateral CoP carries
    # the plank to the stop the desired CoM is over with a PD (ω = 8 rad/s, ζ = 1)
    # aimed 8 mrad past the stop
    "board_mode": "cop",
    "transit_kp": 64.0,
    "transit_kd": 16.0,
    "transit_overshoot_rad": 0.008,
    "weights": {"balance": 30.0, "posture": 5.0, "contact": 3.0, "board": 30.0},
    # the +3 kg·m²/rad inertia offset makes the solver's model of a free, light plank
    # wrong by an order of magnitude (at release: 4.5 rad/s² planned, 70 rad/s² got)
    "inertia_offset": 0.0,
}
"""Controller options of the scenarios in which the plank leaves its stop (S1-S3)."""
S1_OPTIONS: dict[str, Any] = {
    **PLANK_OPTIONS,
    "com_target": "shift",
    # the desired CoM comes to rest 3 mm short of the pivot after 4 s, then creeps over
    # it at 1 cm/s: its momentum at the pivot would go into the light plank
    "com_shift_duration_s": 4.0,
    "com_cross_speed_m_s": 0.01,
}
"""S1: the desired CoM moved to its mirror image about the pivot (§6.1.2)."""
S23_COM_M = -0.02
"""S2/S3: the desired CoM is first moved to 2 cm left of the pivot (over 3 s) [m]."""
S23_OPTIONS: dict[str, Any] = {
    **PLANK_OPTIONS,
    "com_target": "shift",
    "com_shift_to_m": S23_COM_M,
    "com_shift_duration_s": 3.0,
    "hysteresis_m": 0.0,
    # a plank pressed onto a stop by a hand stays a stop while it is seen not to move
    "stop_release": "measured",
    # the hand (docs/policy_mixing.md, "A hand on the plank"): a plank moved by a
    # moment that neither the feet nor its weight explain (> 4 N·m) is held -- a
    # constraint in the model, no pivot rules, the desired CoM brought to 5 mm from
    # the pivot at 3 cm/s (so that a release starts slowly); it is let go once that
    # moment is below 2 N·m and the plank moves (> 0.05 rad/s)
    "hand_detect_nm": 4.0,
    "hand_release_rate_rad_s": 0.05,
    "held_com_speed_m_s": 0.03,
    "held_com_margin_m": 0.005,
    # back on its stop the CoP keeps the CoM's capture point 2 cm short of the pivot
    # rule's edge (else the CoM's return overshoots the pivot and lifts the plank)
    "capture_gain": 3.0,
    "capture_margin_m": 0.02,
    # the Kalman filter's CoP observation is corrected by the CoM acceleration's share
    # of CoM - CoP (measured foot forces minus their 2 s mean): after the plank comes
    # back the CoM moves fast and the plain CoP pulled the model-error estimate 3 cm
    # away from the umbilical's offset
    "kalman_dynamic_cop_s": 2.0,
    # come down on a stop at 0.03 rad/s (the ideal plant's hinge limit and welded
    # feet turn even a 0.1 rad/s landing into an impulse that puts a sole's CoP
    # outside it for a tick); a plank faster than 0.05 rad/s is not resting on a stop
    "land_rate_rad_s": 0.03,
    "stop_engage_rate_rad_s": 0.05,
}
"""S2/S3: the desired CoM held 2 cm left of the pivot, the plank carried back to its
stop by S1's transit plan, plus the held-plank logic."""
S5_DURATION_S = 4.0
"""S5 analyses the S1 trial up to here (the CoM has moved 11 cm; the plank tips at ≈ 4.45 s)."""
UMBILICAL_N = 40.0
ANKLE_ZERO_OFFSET_RAD = 0.02
MASS_ERROR = 0.1
START_ANGLE_RAD = -0.1745
PLANK_HOLD_ANGLE_RAD = -0.09
"""S2/S3: the hand pushes the plank's raised end down from the left stop (−0.1745 rad)
to here, about half its travel [rad]."""
PLANK_HOLD_START_S = 5.0
PLANK_HOLD_MOVE_S = 0.5
"""S2/S3: the hand moves the plank there in 0.5 s [s]."""
PLANK_HOLD_S = {"S2": 1.5, "S3": 0.0}
"""S2 holds it there for 1.5 s; S3 lets go as soon as it is there (§6.1.2)."""
PLANK_PUSH_N = 55.0
"""The constant-force press of an earlier S2/S3 (``--push board:-55:5:1.5:z:0.4``;
no longer the scenarios' disturbance): downward push on the plank's raised (+x) end [N]: with the CoP 2 cm left of
the pivot the robot holds the plank on its stop with W·0.02 = 18 N·m; 55 N at 0.4 m
is 22 N·m, 1.2 times that, so the plank tips to the other stop (slowly: the 4 N·m
excess gives the 0.65 kg·m² plank ≈ 6 rad/s²)."""
PLANK_PUSH_OFFSET_M = 0.4
"""S2/S3: where it presses, from the plank's centre along its long axis [m]."""
PLANK_PUSH_START_S = 5.0
PLANK_PUSH_HOLD_S = {"S2": 1.5, "S3": 0.9}
"""S2 presses for 1.5 s (the plank reaches the other stop after ≈ 1.2 s and is held
there); S3 lets go after 0.9 s, with the plank moving, ≈ 0.06 rad off its stop
(measured on S2, ideal plant: the plank creeps off the stop for ≈ 0.7 s first)."""
ABLATED: tuple[str, ...] = ("rhs_offset", "com_offset", "inertia_offset", "contact_integrator", "com_kalman")
"""The adaptations S4 removes in turn (those the thesis names, §6.1.2)."""


def hardware_troubles(config: TrialConfig) -> TrialConfig:
    """``config`` with the umbilical, the ankle zero-offset error and the mass error,
    the plank on its left stop and the mixing controller (§6.1.3)."""
    changes: dict[str, Any] = {"controller": "mixing"}
    if not config.joint_zero_offsets_rad:
        changes["joint_zero_offsets_rad"] = {
            "left_ankle_roll": ANKLE_ZERO_OFFSET_RAD,
            "right_ankle_roll": ANKLE_ZERO_OFFSET_RAD,
        }
    if config.umbilical_n == 0.0:
        changes["umbilical_n"] = UMBILICAL_N
    if config.mass_error == 0.0:
        changes["mass_error"] = MASS_ERROR
    if config.task == "seesaw" and config.initial_board_angle_rad == 0.0:
        changes["initial_board_angle_rad"] = START_ANGLE_RAD
    return config.replace(**changes)


def s1_defaults(config: TrialConfig) -> TrialConfig:
    """The defaults of ``ipcontrol run seesaw --controller mixing``: the hardware
    troubles and, unless the options say otherwise, S1's options -- or S2/S3's
    (desired CoM held 2 cm left of the pivot) when a push acts on the plank
    (``--push board:…``)."""
    config = hardware_troubles(config)
    opts = dict(config.controller_options)
    pushed = any(p.target in ("board", "plank") for p in config.pushes) or bool(config.holds)
    for key, value in (S23_OPTIONS if pushed else S1_OPTIONS).items():
        opts.setdefault(key, value)
    return config.replace(controller_options=opts)


def plank_hold(scenario: str) -> Hold:
    """The S2/S3 hand: the plank's raised end pushed down to :data:`PLANK_HOLD_ANGLE_RAD`
    and held there for :data:`PLANK_HOLD_S` (a servo of 3000 N·m/rad, 150 N·m·s/rad,
    at most 300 N at 0.4 m from the pivot: :class:`~ipcontrol.sim.config.Hold`)."""
    return Hold("board", PLANK_HOLD_ANGLE_RAD, PLANK_HOLD_START_S, PLANK_HOLD_MOVE_S, PLANK_HOLD_S[scenario])


def plank_push(scenario: str) -> Push:
    """The earlier constant-force S2/S3 press: :data:`PLANK_PUSH_N` down on the
    plank's raised end."""
    return Push(
        "board",
        -PLANK_PUSH_N,
        PLANK_PUSH_START_S,
        PLANK_PUSH_HOLD_S[scenario],
        axis="z",
        offset_m=PLANK_PUSH_OFFSET_M,
    )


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
    """The trial configuration of one scenario.

    Raises:
        InvalidChoice: unknown scenario or adaptation name.
    """
    if scenario not in SCENARIOS:
        raise InvalidChoice("seesaw scenario", scenario, SCENARIOS)
    check_adaptation_names(disable)
    opts: dict[str, Any] = {"disable_adaptation": list(disable), "solve_mode": solve_mode}
    pushes: tuple[Push, ...] = ()
    holds: tuple[Hold, ...] = ()
    if scenario == "S1":
        opts.update(S1_OPTIONS)
        duration = 10.0
    elif scenario in ("S2", "S3"):
        # §6.1.2: the experimenter pushed the plank so that it moved; S2 held it in
        # place for a while, S3 let it return to the left at once.  Here the robot
        # first shifts its weight to 2 cm left of the pivot, then a hand pushes the
        # plank's raised end down, half way (plank_hold), and holds it there for
        # 1.5 s (S2) or lets go at once (S3); the robot's weight brings it back.
        opts.update(S23_OPTIONS)
        holds = (plank_hold(scenario),)
        duration = 9.0
    else:  # S4 / S5: hold the CoM on the stop; S4 perturbed adds a pelvis push
        duration = 6.0
        if perturbed:
            pushes = (Push("pelvis", 80.0, 3.0, 0.3),)
    base = default_config(
        "seesaw",
        plant=plant,
        seed=seed,
        duration_s=duration_s or duration,
        pushes=pushes,
        holds=holds,
        controller_options=opts,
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
    rows = []
    for removed in ((), *((a,) for a in ABLATED)):
        for perturbed in (False, True):
            cfg = scenario_config("S4", plant, seed=seed, duration_s=duration_s, disable=removed, perturbed=perturbed)
            rows.append(run_scenario(cfg, "S4", removed, perturbed)[0])
    return rows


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


_W: dict[str, float] = S1_OPTIONS["weights"]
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
