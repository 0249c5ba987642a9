"""The calibration loop's record (§5.3 + §6.3 (c)): seed-subset runs merged into one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ipcontrol.experiments.calibration_loop import merge


def _row(seed: int, perturbed_ok: bool, roller: float, scope: str = "controller") -> dict[str, object]:
    return {
        "seed": seed,
        "scope": scope,
        "mass_error_prior_mean_abs_rel": 0.1 + seed % 3 * 0.01,
        "mass_error_identified_mean_abs_rel": 0.1,
        "total_mass_error_prior_kg": float(seed % 7),
        "total_mass_error_identified_kg": 0.02,
        "com_error_prior_m": 0.02,
        "com_error_identified_m": 0.003,
        "umbilical_recovered_n": [39.0 + seed % 3, 0.1],
        "perturbed_balanced": perturbed_ok,
        "perturbed_max_roller_mm": roller,
        "identified_balanced": True,
        "identified_max_roller_mm": 8.0,
        "wall_s": 200.0,
        "cpu_s": 30.0,
    }


def test_merge_keeps_one_row_per_seed_and_counts_the_failures(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "rows.jsonl").write_text(
        "\n".join(json.dumps(r) for r in (_row(101, False, 190.0), _row(100, True, 20.0), _row(100, True, 20.0))) + "\n"
    )
    (b / "rows.jsonl").write_text(json.dumps(_row(102, True, 30.0)) + "\n" + json.dumps(_row(103, True, 5.0, "models")))
    doc = merge([a, b])
    assert [r["seed"] for r in doc["rows"]] == [100, 101, 102]  # sorted, the repeat and the other scope dropped
    s = doc["summary"]
    assert (s["trials"], s["balanced_perturbed"], s["balanced_identified"]) == (3, 2, 3)
    assert s["failed_perturbed_seeds"] == [101] and s["failed_identified_seeds"] == []
    assert s["perturbed_max_roller_mm_mean"] == pytest.approx(80.0)
    assert s["umbilical_x_n_range"] == [39.0, 41.0]
    assert doc["machine"]["cpu_count"] >= 1 and len(doc["machine"]["load_average_at_merge"]) == 3
