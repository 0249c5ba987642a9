"""The push-envelope bisection (experiments/push_envelope.py), without running trials."""

from __future__ import annotations

from pathlib import Path

import pytest

from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.push_envelope import (
    Bracket,
    EnvelopeSetup,
    _results,
    bisect_round,
    envelope_runs,
    plot_envelope,
)
from ipcontrol.experiments.reproduce import experiments


def _bisect(setup: EnvelopeSetup, limit: dict[str, float]) -> list[Bracket]:
    brackets = [Bracket(b, s, seed) for b in setup.bodies for s in setup.signs for seed in setup.seeds]
    for k in range(setup.rounds + 1):
        brackets = bisect_round(brackets, setup, k, lambda b, impulse: impulse <= limit[b.key])
    return brackets


def test_bisection_brackets_each_cells_true_limit() -> None:
    setup = EnvelopeSetup(seeds=(0, 1), hi_ns=16.0, rounds=4)
    limit = {
        f"{body}-{d}-s{seed}": 3.3 + 2.1 * i
        for i, (body, d, seed) in enumerate((b, d, s) for b in setup.bodies for d in ("pos", "neg") for s in (0, 1))
    }
    limit["torso-neg-s1"] = 20.0  # survives the top of the bracket
    for b in _bisect(setup, limit):
        true = limit[b.key]
        if true >= setup.hi_ns:
            assert b.lo == setup.hi_ns and b.hi is None and len(b.trials) == 1
        else:
            assert b.lo <= true < b.hi
            assert b.hi - b.lo == pytest.approx(setup.hi_ns / 2**setup.rounds)
            assert len(b.trials) == setup.rounds + 1


def test_results_take_the_worst_seed_and_check_the_target() -> None:
    setup = EnvelopeSetup(bodies=("torso",), signs=(1,), seeds=(0, 1, 2), hi_ns=16.0, rounds=3)
    limit = {"torso-pos-s0": 11.0, "torso-pos-s1": 13.0, "torso-pos-s2": 9.0}
    res = _results(setup, _bisect(setup, limit))
    (row,) = res["envelope"]
    assert row["min_survived_ns"] == 8.0 and row["max_survived_ns"] == 12.0 and row["min_fell_ns"] == 10.0
    assert row["meets_target"] is False


def test_runs_push_the_cell_with_impulse_over_duration(tmp_path: Path) -> None:
    setup = EnvelopeSetup(
        hi_ns=9.0, push_duration_s=0.15, controller_options={"task_model": {"second_action": "com_shift"}}
    )
    brackets = [Bracket("pelvis", -1, 2, lo=3.0, hi=6.0), Bracket("torso", 1, 0, lo=9.0, hi=None)]
    runs = envelope_runs(setup, brackets, 1)
    assert len(runs) == 1  # the cell that survived hi_ns is closed
    (push,) = runs[0].config.pushes
    assert push.target == "pelvis" and push.force_n == pytest.approx(-4.5 / 0.15) and push.duration_s == 0.15
    assert runs[0].config.seed == 2 and runs[0].config.controller == "rhc"
    assert runs[0].config.controller_options == {"task_model": {"second_action": "com_shift"}}
    first = envelope_runs(setup, [Bracket("torso", 1, 0)], 0)
    assert first[0].config.pushes[0].force_n == pytest.approx(9.0 / 0.15)
    res = _results(
        setup, [Bracket(b, s, 0, lo=4.0, hi=8.0, trials=((8.0, False),)) for b in ("pelvis", "torso") for s in (1, -1)]
    )
    assert plot_envelope(res, tmp_path / "env.png").stat().st_size > 0


@pytest.mark.parametrize(
    "kwargs",
    [{"signs": (2,)}, {"seeds": ()}, {"hi_ns": 0.0}, {"rounds": -1}, {"duration_s": 1.0, "push_start_s": 1.0}],
)
def test_setup_rejects_bad_values(kwargs: dict[str, object]) -> None:
    with pytest.raises(InvalidValue):
        EnvelopeSetup(**kwargs)  # type: ignore[arg-type]


def test_push_envelope_is_a_reproduce_item() -> None:
    assert "push-envelope" in experiments()


def test_set_values_are_toml_or_strings() -> None:
    from ipcontrol.experiments.push_envelope import _set_value

    assert _set_value("rhc.action_bound=0.2") == (["rhc", "action_bound"], 0.2)
    assert _set_value("task_model.second_action=com_shift") == (["task_model", "second_action"], "com_shift")
    with pytest.raises(InvalidValue):
        _set_value("rhc.action_bound")


def test_run_envelope_keeps_each_trials_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``run_envelope`` over a fake sweep (no trials run): every probe of every round
    is in ``results["trials"]`` with its cell, impulse and summary columns."""
    import pyarrow as pa

    from ipcontrol.experiments import push_envelope

    limit = {0: 6.0, 1: 3.0}  # by seed: the largest impulse that balances
    swept: dict[Path, list[object]] = {}

    def fake_sweep(runs, folder, **kwargs):  # type: ignore[no-untyped-def]
        swept[Path(folder)] = list(runs)

    def fake_table(folder):  # type: ignore[no-untyped-def]
        runs = swept[Path(folder)]
        ok = [r.params["impulse_ns"] <= limit[r.config.seed] for r in runs]  # type: ignore[attr-defined]
        return pa.table(
            {
                "run": [r.run_id for r in runs],  # type: ignore[attr-defined]
                "status": ["ok"] * len(runs),
                "balanced": ok,
                "failure": [None if b else "board_touched_floor" for b in ok],
                "max_abs_roller_x_m": [0.01 * r.params["impulse_ns"] for r in runs],  # type: ignore[attr-defined]
            }
        )

    monkeypatch.setattr(push_envelope, "run_sweep", fake_sweep)
    monkeypatch.setattr(push_envelope, "read_table", fake_table)
    setup = EnvelopeSetup(bodies=("torso",), signs=(1,), seeds=(0, 1), hi_ns=8.0, rounds=2)
    res = push_envelope.run_envelope(tmp_path, setup)
    assert [t["impulse_ns"] for t in res["trials"] if "-s0-" in t["run"]] == [8.0, 4.0, 6.0]
    assert [t["impulse_ns"] for t in res["trials"] if "-s1-" in t["run"]] == [8.0, 4.0, 2.0]
    assert [t["round"] for t in res["trials"] if "-s1-" in t["run"]] == [0, 1, 2]
    for t in res["trials"]:
        assert t["body"] == "torso" and t["sign"] == 1
        assert t["balanced"] == (t["failure"] is None) and t["max_abs_roller_x_m"] == pytest.approx(
            0.01 * t["impulse_ns"]
        )
        assert "min_cop_margin_m" not in t  # only the columns the table has
    cells = {c["seed"]: (c["survived_ns"], c["fell_ns"]) for c in res["cells"]}
    assert cells == {0: (6.0, 8.0), 1: (2.0, 4.0)}


def test_the_body_push_item_runs_the_recipe_with_the_low_pass(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``ipcontrol reproduce push-envelope-body-push`` is the recipe's envelope at the
    documented cutoff: 12 cells, one 10 N·s trial each (no bisection), 8 s, every trial
    with the recipe's options and the estimator's 40 Hz joint-rate low-pass (the sweep
    is faked: no trial runs)."""
    from ipcontrol.experiments import push_envelope

    seen: list[object] = []

    def fake_run_envelope(out_dir, setup, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(setup)
        return {"envelope": [], "trials": []}

    monkeypatch.setattr(push_envelope, "run_envelope", fake_run_envelope)
    monkeypatch.setattr(push_envelope, "plot_envelope", lambda *a, **k: None)
    assert "push-envelope-body-push" in experiments()
    experiments()["push-envelope-body-push"].run(tmp_path, False)
    (setup,) = seen
    assert isinstance(setup, EnvelopeSetup)
    assert setup.rounds == 0 and setup.hi_ns == 10.0 and setup.duration_s == 8.0 and len(setup.seeds) == 3
    assert setup.joint_velocity_cutoff_hz == push_envelope.BODY_PUSH_CUTOFF_HZ == 40.0
    assert setup.controller_options == {
        "rhc": {"action_bound": 0.2, "second_action_bound": 0.04},
        "base": {"gains": {"Kp": 20}},
        "task_model": {"second_action": "com_shift"},
    }
