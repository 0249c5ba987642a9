"""The action transient of §6.4 (:mod:`ipcontrol.experiments.action_transient`): its
metrics on synthetic runs with known answers, and the two starts of a short run."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.experiments import action_transient as A
from ipcontrol.experiments.reproduce import experiments


def _run(start: str, pose: np.ndarray, roller: np.ndarray, t: np.ndarray) -> A.TransientRun:
    state = np.column_stack([roller, -0.5 * roller, np.gradient(roller, t), np.gradient(-0.5 * roller, t)])
    return A.TransientRun(start, 0.04, t, state, np.zeros_like(t), pose, np.full(t.size, 0.1))


def test_metrics_on_known_runs() -> None:
    t = np.arange(101) * 0.01
    # the neutral pose rises as 0.04 (1 - e^{-t/0.2}): 90 % at t = 0.2 ln 10 = 0.4605 s
    neutral_pose = 0.04 * (1 - np.exp(-t / 0.2))
    desired = _run("desired", np.full(t.size, 0.04), 0.1 * t**2, t)
    neutral = _run("neutral", neutral_pose, 0.1 * t**2 - 0.02 * t, t)
    m = A.transient_metrics(desired, neutral)
    lag = 0.47  # the first sample at or after 0.4605 s
    assert m["pose_lag_s"] == pytest.approx(lag)
    assert m["initial_difference"]["roller.x"] == 0.0
    assert m["difference_at_pose_lag"]["roller.x"] == pytest.approx(-0.02 * lag)
    assert m["difference_at_pose_lag"]["com_rel_roller.x"] == pytest.approx(0.01 * lag)
    assert m["difference_at_end"]["roller.x"] == pytest.approx(-0.02)
    assert m["desired_motion_at_pose_lag"]["roller.x"] == pytest.approx(0.1 * lag**2)
    assert m["max_abs_difference"]["roller.x"] == pytest.approx(0.02)
    assert m["pose_error_desired_max"] == 0.0
    assert m["window_s"] == pytest.approx(1.0)


def test_metrics_without_a_settled_pose() -> None:
    t = np.arange(11) * 0.01
    run = _run("neutral", np.zeros(t.size), np.zeros(t.size), t)
    assert A.transient_metrics(run, run)["pose_lag_s"] is None
    with pytest.raises(ValueError, match="time samples"):
        A.transient_metrics(run, run.truncated(5))


@pytest.mark.slow
def test_both_starts_share_the_reduced_state() -> None:
    runs = A.run_transient(command=0.05, duration_s=0.02)
    d, n = runs["desired"], runs["neutral"]
    # the board_tilt action moves neither roller nor CoM: the same reduced state at t = 0
    # (to the inflation's second-order correction), the pose at the command or at 0
    assert np.max(np.abs(d.state[0] - n.state[0])) < 2e-4
    assert d.pose[0] == pytest.approx(0.05, rel=0.02)
    assert n.pose[0] == pytest.approx(0.0, abs=1e-9)
    assert d.board_angle[0] == pytest.approx(0.05, rel=0.05)
    # the neutral pose starts towards the command, the desired one stays there
    assert 0.0 < n.pose[-1] < 0.5 * 0.05
    assert abs(d.pose[-1] - d.pose[0]) < 1e-3


def test_registered() -> None:
    assert "action-transient" in experiments()
