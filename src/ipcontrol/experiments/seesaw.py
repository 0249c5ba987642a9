"""The seesaw experiments of thesis §6.1 with the Policy Mixing controller.

Scenarios (data-producing functions; plots are separate):

``S1``  the desired CoM moves slowly to its mirror image about the pivot; the plank
        should tip to the other stop (§6.1.2), with hysteresis in the desired CoM.
``S2``  a push that holds the plank, ``S3`` a push released at once (§6.1.2).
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
from ipcontrol.sim.config import Push, TrialConfig, default_config

SCENARIOS: tuple[str, ...] = ("S1", "S2", "S3", "S4", "S5")
S1_OPTIONS: dict[str, Any] = {
    "com_target": "shift",
    # while the plank is off its stops (and 0.5 s after it lands): keep each foot's
    # CoP centred (contact load) and let the plank move (no lumped-mass row), torque
    # rate limited; found by hand on seed 0 (docs/reproduction.md)
    "free_board_weights": {"balance": 0.0, "contact": 100.0, "board": 30.0, "posture": 1.0},
    "free_board_hold_s": 0.5,
    "torque_slew_nm_per_s": 3000.0,
}
S5_DURATION_S = 4.0
"""S5 analyses the S1 trial up to here (the CoM has moved 11 cm; the plank tips at ≈ 4.45 s)."""
UMBILICAL_N = 40.0
ANKLE_ZERO_OFFSET_RAD = 0.02
MASS_ERROR = 0.1
START_ANGLE_RAD = -0.1745
PLANK_PUSH_N = 120.0
"""S2/S3: downward push on the plank's raised end [N]."""
PLANK_PUSH_OFFSET_M = 0.4
"""S2/S3: where it presses, from the plank's centre along its long axis [m]."""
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
    """S1 as the default of ``ipcontrol run seesaw --controller mixing``: the
    hardware troubles and, unless the options say otherwise, ``com_target=shift``."""
    config = hardware_troubles(config)
    opts = dict(config.controller_options)
    for key, value in S1_OPTIONS.items():
        opts.setdefault(key, value)
    return config.replace(controller_options=opts)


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
    if scenario == "S1":
        opts.update(S1_OPTIONS)
        duration = 10.0
    elif scenario in ("S2", "S3"):
        # §6.1.2: the experimenter pressed the plank's raised (+x) end down, so the
        # plank tipped to its other stop; S2 holds it there for a while, S3 lets go
        # at once and the plank returns to its left stop.
        hold = 1.5 if scenario == "S2" else 0.3
        pushes = (Push("board", -PLANK_PUSH_N, 2.0, hold, axis="z", offset_m=PLANK_PUSH_OFFSET_M),)
        duration = 6.0
    else:  # S4 / S5: hold the CoM on the stop; S4 perturbed adds a pelvis push
        duration = 6.0
        if perturbed:
            pushes = (Push("pelvis", 80.0, 3.0, 0.3),)
    base = default_config(
        "seesaw", plant=plant, seed=seed, duration_s=duration_s or duration, pushes=pushes, controller_options=opts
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


def run_scenario(
    config: TrialConfig, scenario: str, disabled: Sequence[str] = (), perturbed: bool = False
) -> tuple[ScenarioOutcome, Any]:
    """Run one trial; returns its outcome and the trace."""
    from ipcontrol.sim import run_trial

    r = run_trial(config)
    t = r.trace
    angle = np.asarray(t["board.angle"])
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
            ("ctrl.err.balance.y", "lumped mass: moment about\ndesired CoP [N·m] (w=30)"),
            ("ctrl.err.contact.left", "contact load: left foot\nmoment about sole x [N·m] (w=3)"),
            ("ctrl.err.posture_torque.left_ankle_roll", "posture: left ankle roll\n(as torque) [N·m] (w=1)"),
        ),
        strict=True,
    ):
        ax.plot(time, np.asarray(trace[key]), lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Policy dominance (cf. thesis Fig. 6.1): desired minus achieved action")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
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
    for key, label in (("com.x", "true"), ("ctrl.com_est.x", "estimated"), ("ctrl.com_des.x", "desired")):
        axes[1].plot(time, np.asarray(trace[key]), label=label)
    axes[1].set_ylabel("CoM x [m]")
    axes[1].legend(fontsize=8)
    axes[2].plot(time, np.asarray(trace["ctrl.kf.error.x"]), label="Kalman model error x")
    axes[2].plot(time, np.asarray(trace["ctrl.lam_int.norm"]) / 100.0, label="|C_λ Σλ_err| / 100")
    axes[2].legend(fontsize=8)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipcontrol.experiments.seesaw", description=__doc__.split("\n")[0])
    parser.add_argument("scenario", choices=SCENARIOS)
    parser.add_argument("--plant", default="ideal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--results", default="benchmarks/results")
    parser.add_argument("--figures", default="docs/figures")
    args = parser.parse_args(argv)
    results, figures = Path(args.results), Path(args.figures)
    results.mkdir(parents=True, exist_ok=True)
    name = f"{args.scenario}_{args.plant}"
    payload: dict[str, Any]
    if args.scenario == "S4":
        rows = ablation_table(args.plant, args.seed, args.duration)
        payload = {"scenario": "S4", "adaptations": list(ADAPTATIONS), "rows": [r.__dict__ for r in rows]}
    else:
        if args.scenario == "S5":  # Fig. 6.1: the S1 trial without disturbance, until before the plank tips
            cfg = scenario_config("S1", args.plant, seed=args.seed, duration_s=args.duration or S5_DURATION_S)
        else:
            cfg = scenario_config(args.scenario, args.plant, seed=args.seed, duration_s=args.duration)
        outcome, trace = run_scenario(cfg, args.scenario)
        payload = {"scenario": args.scenario, "outcome": outcome.__dict__}
        if args.scenario == "S5":
            payload["dominance"] = dominance(trace)
            plot_dominance(trace, figures / f"mixing_S5_{args.plant}.png")
        else:
            plot_trial(trace, figures / f"mixing_{name}.png", f"{args.scenario} on the {args.plant} plant")
    (results / f"seesaw_{name}.json").write_text(json.dumps(payload, indent=2, default=str) + "\n")
    print(json.dumps(payload, indent=2, default=str))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
