"""The base pose policy in closed loop with the simulated plant: board-tilt step
responses (Figs. 6.15–6.17), the CoP QP keeping the feet flat, and standing through
a push (issue 4's "what must be shown")."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.experiments import run_trial
from ipcontrol.experiments.step_response import step_response
from ipcontrol.sim import Push, TrialConfig
from ipcontrol.world.worlds import PhysicsOptions

SETTLING_LIMIT_S = 1.0
"""Settling-time bound of the Kp = 10, Ks = 1 step (measured 0.53 s; docs/base_policy.md)."""


@pytest.mark.slow
def test_board_locked_board_tilt_step_is_tracked_without_overshoot() -> None:
    r = step_response(Kp=10.0, Ks=1.0, amplitude=0.05, duration_s=1.5)
    m = r.metrics
    assert m.balanced
    assert m.overshoot < 0.10
    assert m.settling_time_s < SETTLING_LIMIT_S
    assert m.final_error < 0.05


@pytest.mark.slow
def test_ks_sweep_low_damping_is_faster_and_oscillates() -> None:
    """Figs. 6.16–6.17 at Kp = 10: Ks = 0.5 rises faster and overshoots; Ks = 1 is slow and
    well damped.  (The thesis's ≈ 10 Hz pose oscillation does not appear: our loop at
    Ks = 0.5 oscillates at ≈ 1.1 Hz, near its damped natural frequency.)"""
    low = step_response(Kp=10.0, Ks=0.5, amplitude=0.05, duration_s=1.5).metrics
    high = step_response(Kp=10.0, Ks=1.0, amplitude=0.05, duration_s=1.5).metrics
    assert low.balanced and high.balanced
    assert low.rise_time_s < 0.7 * high.rise_time_s
    assert low.overshoot > 0.10 > high.overshoot
    assert 0.5 < low.oscillation_hz < 3.0
    assert high.oscillation_hz == 0.0  # no crossing of its final value


def _step_trial(plant: str, output_qp: bool, amplitude: float = 0.05) -> dict[str, object]:
    config = TrialConfig(
        task="bongo",
        plant=plant,
        controller="base",
        duration_s=1.0,
        physics=PhysicsOptions(board_locked=True),
        estimator="truth",
        signals={},
        controller_options={
            "command": {"action_basis": "board_tilt", "action": [0.0], "step": [amplitude], "step_time_s": 0.2},
            "output_qp": {"enabled": output_qp},
        },
    )
    result = run_trial(config)
    summary = dict(result.summary)
    summary["qp_solved_ticks"] = int(np.count_nonzero(result.trace["ctrl.qp_status"] == 1.0))
    summary["fallbacks"] = float(result.trace["ctrl.fallbacks"][-1])
    return summary


@pytest.mark.slow
def test_without_the_output_qp_the_step_lifts_or_rolls_a_foot() -> None:
    s = _step_trial("ideal", output_qp=False)
    assert not s["balanced"]
    assert s["failure"] in ("foot_rolled", "foot_lifted")


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_with_the_output_qp_the_same_step_keeps_every_cop_inside(plant: str) -> None:
    s = _step_trial(plant, output_qp=True)
    assert s["balanced"], s
    assert s["min_cop_margin_m"] > 0.0  # measured on the plant: ideal 5.8 mm, contact 0.08 mm
    assert s["qp_solved_ticks"] > 50  # the QP was active, not idle
    assert s["fallbacks"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_stand_with_the_base_policy_survives_a_40n_push(plant: str) -> None:
    config = TrialConfig(
        task="stand", plant=plant, controller="base", duration_s=10.0, pushes=(Push("pelvis", 40.0, 2.0, 0.2),)
    )
    result = run_trial(config)
    s = result.summary
    assert s["balanced"], s
    com = result.trace["com.x"]
    assert np.ptp(com) > 1e-4
    assert abs(com[-1] - com[0]) < 0.01
    assert result.trace["ctrl.fallbacks"][-1] == 0.0


@pytest.mark.slow
def test_per_joint_gains_are_underdamped_where_modal_gains_are_not() -> None:
    """§4.7: "without off diagonal terms in the feedback matrix the system tends to be
    underdamped".  Same Kp, Ks = 1: modal overshoot 2.3 %, per-joint 12.5 %."""
    modal = step_response(Kp=10.0, Ks=1.0, duration_s=2.0).metrics
    diagonal = step_response(Kp=10.0, Ks=1.0, duration_s=2.0, extra_options={"gains": {"design": "diagonal"}}).metrics
    assert modal.balanced and diagonal.balanced
    assert diagonal.overshoot > modal.overshoot + 0.05
    assert diagonal.settling_time_s > 2 * modal.settling_time_s
