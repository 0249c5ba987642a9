"""The §6.4 failure classifier on synthetic traces of each class."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.reports.failure_modes import FAILURE_KINDS, FailureModeOptions, FailureSignals, classify_failure

DT = 0.005
T = np.arange(0.0, 6.0, DT)
BOUND = 0.1
RNG = np.random.default_rng(3)


def _noise(scale: float) -> np.ndarray:
    return scale * RNG.standard_normal(T.size)


def _signals(command, pose, state, failure=None, disturbance_end=0.0):
    return FailureSignals.of(T, command, BOUND, pose, state, failure, disturbance_end)


def _quiet():
    """A settled trial: small, decaying, slow motion."""
    decay = np.exp(-T)
    command = 0.03 * decay * np.sin(2 * np.pi * 0.6 * T) + _noise(1e-4)
    return command, command + _noise(1e-5), 0.01 * decay * np.sin(2 * np.pi * 0.6 * T + 0.3)


def test_balanced_trace_is_balanced():
    mode = classify_failure(_signals(*_quiet()))
    assert mode.kind == "balanced" and not mode.failed and mode.patterns == ()


def test_high_frequency_pose_oscillation():
    command, _, state = _quiet()
    growth = np.exp(0.4 * T)
    pose = command + 0.01 * growth * np.sin(2 * np.pi * 10 * T)
    mode = classify_failure(_signals(command, pose, state, failure=5.9))
    assert mode.kind == "high_frequency_pose", mode.evidence
    assert mode.evidence["pose_high_share"] > 0.9


def test_bang_bang_between_the_limits():
    square = BOUND * np.sign(np.sin(2 * np.pi * 4 * T))
    command = np.clip(square + _noise(1e-3), -BOUND, BOUND)
    pose = np.convolve(command, np.ones(20) / 20, mode="same")  # the pose lags the command
    state = 0.004 * np.sin(2 * np.pi * 4 * T)
    mode = classify_failure(_signals(command, pose, state, failure=5.5))
    assert mode.kind == "bang_bang", mode.evidence
    assert 3.0 < mode.evidence["limit_switch_hz"] < 5.0  # the 4 Hz square wave's switch rate


def test_growing_low_frequency_oscillation():
    state = 0.004 * np.exp(0.5 * T) * np.sin(2 * np.pi * 0.7 * T)
    command = 0.5 * BOUND * np.tanh(state / 0.01)
    mode = classify_failure(_signals(command, command, state, failure=5.8))
    assert mode.kind == "growing_oscillation", mode.evidence
    assert mode.evidence["state_growth"] > 1.3 and mode.evidence["state_hz"] == pytest.approx(0.7, rel=0.1)


def test_decaying_oscillation_is_not_growing():
    state = 0.02 * np.exp(-0.3 * T) * np.sin(2 * np.pi * 0.7 * T)
    command = 0.5 * BOUND * np.tanh(state / 0.05)
    mode = classify_failure(_signals(command, command, state))
    assert mode.kind == "balanced", mode.evidence


def test_immediate_fall_after_a_push():
    command, pose, _ = _quiet()
    state = np.where(T > 2.2, 0.3 * (T - 2.2) ** 2, 0.0)  # a monotone fall after the push at 2.0–2.2 s
    mode = classify_failure(_signals(command, pose, state, failure=3.0, disturbance_end=2.2))
    assert mode.kind == "immediate_fall", mode.evidence
    late = classify_failure(_signals(command, pose, state, failure=5.0, disturbance_end=2.2))
    assert late.kind == "other_failure"


def test_thresholds_are_options_and_move_the_verdict():
    square = BOUND * np.sign(np.sin(2 * np.pi * 4 * T))
    signals = _signals(square, square, 0.004 * np.sin(2 * np.pi * 4 * T), failure=5.5)
    assert classify_failure(signals).kind == "bang_bang"
    strict = FailureModeOptions(min_switches=1000)
    assert classify_failure(signals, strict).kind != "bang_bang"


def test_kinds_listed_and_bad_signals_refused():
    assert set(FAILURE_KINDS) >= {"high_frequency_pose", "bang_bang", "growing_oscillation", "immediate_fall"}
    with pytest.raises(ValueError, match="time must increase"):
        FailureSignals.of(T[::-1], T, BOUND, T, T)
    with pytest.raises(ValueError, match="one sample each"):
        FailureSignals.of(T, T[:-1], BOUND, T, T)
    with pytest.raises(ValueError, match="command_bound"):
        FailureSignals.of(T, T, 0.0, T, T)
