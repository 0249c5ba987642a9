"""The long-run driver of §6.4 (:mod:`ipcontrol.experiments.failure_runs`) with fake
trials of known limits: the delay search per group, the skip on a rerun, the merge."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol.experiments import failure_analysis as F
from ipcontrol.experiments import failure_runs as R

LIMITS = {"joint velocity": 21.0, "IMU rate": 300.0}
"""Per group the largest delay that balances; seed 1 fails above 70 % of it."""


def _fake(calls: list[tuple[str, float, int]]) -> Any:
    def job(job: tuple[str, float, int, float]) -> dict[str, Any]:
        signal, delay, seed, _ = job
        calls.append((signal, delay, seed))
        limit = LIMITS[signal] * (0.7 if seed == 1 else 1.0)
        ok = delay <= limit
        return {
            "signal": signal,
            "delay_ms": delay,
            "seed": seed,
            "balanced": ok,
            "failure_time_s": None if ok else 1.0,
            "mode": "balanced" if ok else "bang_bang",
        }

    return job


def test_delays_search_skip_and_merge(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[str, float, int]] = []
    monkeypatch.setattr(F, "_delay_job", _fake(calls))
    rows = tmp_path / "delays.jsonl"
    argv = ["delays", "--group", *LIMITS, "--seeds", "0", "1", "--rows", str(rows)]
    assert R.main(argv) == 0
    driver_calls = list(calls)
    # seed 1's limits (14.7 and 210 ms) decide: the same answer as reproduce's search
    found, _ = F.bisect_delays(tuple(LIMITS), (0, 1), 64.0, 512.0, 4.0, 0.25, 1.0)
    merged = R.merge_rows([rows])
    for group, lim in merged["delay_limits"].items():
        assert (lim["balances_ms"], lim["fails_ms"]) == (found[group]["balances_ms"], found[group]["fails_ms"])
        assert lim["balances_ms"] <= 0.7 * LIMITS[group] < lim["fails_ms"]
        assert lim["failure_modes"] == ["bang_bang"]
    # a delay stops at its first failing seed: 64 ms of joint velocity ran on seed 0 only
    assert [c for c in driver_calls if c[:2] == ("joint velocity", 64.0)] == [("joint velocity", 64.0, 0)]
    n = len(calls)
    assert R.main(argv) == 0  # a rerun finds every trial in the file
    assert len(calls) == n
    assert sum(1 for line in rows.read_text().splitlines() if json.loads(line).get("limit")) == 4


def test_c_limit_per_seed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def job(job: tuple[float, str, int, float]) -> dict[str, Any]:
        c, damper, seed, _ = job
        return {"c_s2": c, "damper": damper, "seed": seed, "balanced": c <= 0.004 + 0.001 * seed}

    monkeypatch.setattr(F, "_sensing_job", job)
    rows = tmp_path / "c.jsonl"
    assert R.main(["c-limit", "--damper", "damper on", "--seeds", "0", "1", "--rows", str(rows)]) == 0
    lim = R.merge_rows([rows])["c_limits"]["damper on"]
    for seed, (lo, fail) in lim["per_seed"].items():
        assert lo <= 0.004 + 0.001 * int(seed) < fail
        assert fail - lo <= max(0.0005, 0.1 * lo) + 1e-12
    assert lim["balances_s2"] == lim["per_seed"]["0"][0]


def test_cop_slice_skip_and_merge(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, float]] = []

    def job(job: tuple[int, float]) -> dict[str, Any]:
        seed, duration = job
        calls.append(job)
        t = np.linspace(0.0, duration, 50)
        row = {"seed": seed, "balanced": True, "rms_before_m": 1e-3 * (seed + 1), "rms_after_m": 5e-4}
        row |= {"coef_velocity_s": 0.01, "coef_acceleration_s2": 0.002}
        if seed == 0:
            row["_series"] = [t, 1e-3 * np.sin(t), 1e-3 * np.sin(t)]
        return row

    monkeypatch.setattr(F, "_cop_job", job)
    rows = tmp_path / "cop.jsonl"
    argv = ["cop", "--seeds", "0", "1", "--duration", "2", "--rows", str(rows)]
    assert R.main(argv) == 0
    assert calls == [(0, 2.0), (1, 2.0)]
    assert R.main(argv) == 0  # a rerun finds both trials in the file
    assert len(calls) == 2
    out = tmp_path / "merged"
    assert R.main(["merge", "--rows", str(rows), "--out", str(out)]) == 0
    merged = json.loads((out / "results.json").read_text())
    cop = merged["cop_regression"]
    assert [r["seed"] for r in cop["rows"]] == [0, 1] and cop["durations_s"] == [2.0]
    assert cop["rows"][1]["rms_before_m"] == pytest.approx(2e-3)
    assert merged["trials"] == [] and all("_series" not in r for r in cop["rows"])
    assert (out / "cop_regression.png").exists()
