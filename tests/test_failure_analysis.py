"""The §6.4 failure-analysis helpers (:mod:`ipcontrol.experiments.failure_analysis`) on
synthetic traces with known answers: the excitation fit, the CoM-velocity gain, the CoP
regression and the delay bisection; and the items' registration."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ipcontrol.experiments import failure_analysis as F
from ipcontrol.experiments.reproduce import experiments


def _time(n: int = 4000, dt: float = 1e-3) -> np.ndarray:
    return np.arange(n) * dt


def test_excitation_fit_recovers_the_slope() -> None:
    t = _time()
    pose = 0.02 * np.sin(2 * np.pi * 1.3 * t) + 0.01 * np.sin(2 * np.pi * 0.4 * t)
    accel = 8.5 * pose + 0.003
    # roller velocity whose derivative is accel (the trace holds velocity, not acceleration)
    xdot = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]) * np.diff(t))])
    fit = F.excitation_fit({"time": t, "roller.xdot": xdot, "ctrl.x.pose.board_tilt": pose})
    assert fit["k"] == pytest.approx(8.5, rel=1e-2)
    assert fit["r2"] > 0.999


def test_excitation_fit_on_the_command() -> None:
    t = _time()
    pose = 0.02 * np.sin(2 * np.pi * 1.3 * t)
    u = 0.05 * np.cos(2 * np.pi * 0.9 * t)  # uncorrelated with the pose over the window
    accel = 2.0 * u - 0.1
    xdot = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]) * np.diff(t))])
    fit = F.excitation_fit({"time": t, "roller.xdot": xdot, "ctrl.x.pose.board_tilt": pose, "ctrl.u0": u})
    assert fit["k_command"] == pytest.approx(2.0, rel=1e-2)
    assert fit["b_command"] == pytest.approx(-0.1, abs=1e-3)
    assert fit["r2_command"] > 0.999 and fit["r2"] < 0.05
    rows = [{"c_s2": 0.0, "damper": "damper on", "excitation_fit": fit}]
    rel = F.relation_summary(rows)
    assert rel["excitation_fit_by_c"]["0"]["k_command"] == pytest.approx(fit["k_command"])
    assert rel["com_velocity_gain_median"] is None


def test_com_velocity_gain_in_roller_com_coordinates() -> None:
    rng = np.random.default_rng(0)
    t = _time()
    r, c, rd, cd = (0.01 * rng.standard_normal(t.size) for _ in range(4))
    # u = 2 r + 3 (com - r) + 5 ṙ + 40 ċom, ċom = ṙ + ċ: in the trace's coordinates
    # u = 2 r + 3 c ... with com = r + c: u = 2 r + 3 c + 5 ṙ + 40 (ṙ + ċ)
    u = 2 * r + 3 * c + 5 * rd + 40 * (rd + cd)
    trace = {
        "time": t,
        "ctrl.u0": u,
        "ctrl.x.roller.x": r,
        "ctrl.x.com_rel_roller.x": c,
        "ctrl.x.roller.x_rate": rd,
        "ctrl.x.com_rel_roller.x_rate": cd,
    }
    fit = F.com_velocity_gain(trace, bound=10.0)
    assert fit["com_velocity_gain"] == pytest.approx(40.0, rel=1e-9)
    assert fit["roller_velocity_gain"] == pytest.approx(5.0, rel=1e-9)
    assert fit["velocity_for_full_output_m_s"] == pytest.approx(10.0 / 40.0)


def test_cop_regression_removes_the_modelled_error() -> None:
    rng = np.random.default_rng(1)
    t = _time()
    xdot = 0.05 * np.sin(2 * np.pi * 0.7 * t)
    accel = np.gradient(xdot, t)
    x = np.cumsum(xdot) * 1e-3
    noise = 1e-4 * rng.standard_normal(t.size)
    cop = x + 0.02 * xdot + 0.004 * accel + noise
    trace = {"time": t, "roller.x": x, "roller.xdot": xdot, "plate.cop_x": cop, "plate.force_z": np.full(t.size, 500.0)}
    fit = F.cop_regression(trace)
    assert fit["coef_velocity_s"] == pytest.approx(0.02, rel=2e-2)
    assert fit["coef_acceleration_s2"] == pytest.approx(0.004, rel=2e-2)
    assert fit["rms_before_m"] > 5 * fit["rms_after_m"]
    assert fit["rms_after_m"] == pytest.approx(1e-4, rel=0.1)


def test_bisection_finds_each_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    limits = {"joint velocity": 13.0, "IMU rate": 100.0, "force plate": 1000.0}

    def fake(job: tuple[str, float, int, float]) -> dict[str, Any]:
        signal, delay, seed, _ = job
        return {"signal": signal, "delay_ms": delay, "seed": seed, "balanced": delay <= limits[signal], "mode": "x"}

    monkeypatch.setattr(F, "_delay_job", fake)
    found, rows = F.bisect_delays(tuple(limits), (0, 1), 64.0, 512.0, 2.0, 0.0, duration_s=1.0)
    for signal in ("joint velocity", "IMU rate"):  # below the start, and above it
        lim = found[signal]
        assert lim["balances_ms"] <= limits[signal] < lim["fails_ms"]
        assert lim["fails_ms"] - lim["balances_ms"] <= 2.0
    assert found["force plate"] == {"balances_ms": 512.0, "fails_ms": None, "thesis_ms": 10.0}
    tried = sorted({r["delay_ms"] for r in rows if r["signal"] == "force plate"})
    assert tried == [64.0, 128.0, 256.0, 512.0]  # doubled from the start to the cap
    assert len(rows) % 2 == 0  # every delay ran on both seeds


def test_relative_tolerance_and_one_predicate() -> None:
    seen: list[float] = []

    def balances(x: float) -> bool:
        seen.append(x)
        return x <= 150.0

    lo, fail = F.bisect_limit(balances, 64.0, 512.0, lambda lo: max(4.0, 0.25 * lo), snap=round)
    # 64, 128 balance, 256 fails; then 192 fails, 160 fails: the bracket 32 <= 0.25 * 128
    assert seen == [64.0, 128.0, 256.0, 192.0, 160.0]
    assert (lo, fail) == (128.0, 160.0)
    assert F.bisect_limit(lambda x: False, 64.0, 512.0, lambda lo: 4.0, snap=round) == (0.0, 4.0)


def test_delayed_config_delays_the_whole_group() -> None:
    cfg = F.delayed_config("force plate", 7.0, seed=3, duration_s=1.0)
    assert cfg.signal("plate_force").delay_ms == 7.0 and cfg.signal("plate_cop").delay_ms == 7.0
    assert cfg.signal("plate_cop").noise_std == F.trial_config(3, 1.0).signal("plate_cop").noise_std
    assert cfg.signal("joint_vel").delay_ms == 0.0


def test_items_are_registered() -> None:
    names = experiments()
    for name in ("roller-sensing", "sensor-delays", "cop-regression"):
        assert name in names
