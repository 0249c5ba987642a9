"""Sweep files, their runs, the table and the command's bad inputs (no worker processes)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from ipcontrol.cli import build_parser, main
from ipcontrol.cli.sweep import point_argv, sweep_runs
from ipcontrol.errors import InvalidValue
from ipcontrol.experiments.sweep import (
    ERROR_FILE,
    MANIFEST_FILE,
    SweepRun,
    build_table,
    execute_run,
    run_sweep,
)
from ipcontrol.experiments.sweep_spec import SweepOptions, expand, load_spec, parse_spec
from ipcontrol.options import InvalidOption
from ipcontrol.sim import Push, TrialConfig

ISSUE_SWEEP = """\
task = "stand"
controller = "pd"
duration = 3.0
seeds = [0, 1, 2, 3]
[grid]
push = ["pelvis:20:1:0.2", "pelvis:-25:1.5:0.2"]
"""


def _run_parser():
    parser = build_parser()
    return next(a for a in parser._actions if hasattr(a, "choices") and a.choices and "run" in a.choices).choices["run"]


def test_issue_file_expands_to_eight_runs() -> None:
    spec = parse_spec(tomllib.loads(ISSUE_SWEEP))
    points = expand(spec)
    assert spec.n_runs == len(points) == 8
    assert [p.run_id for p in points] == [f"{i:04d}" for i in range(8)]
    assert [p.seed for p in points] == [0, 1, 2, 3] * 2
    assert [p.swept["push"] for p in points] == ["pelvis:20:1:0.2"] * 4 + ["pelvis:-25:1.5:0.2"] * 4
    assert points[5].options == {"task": "stand", "controller": "pd", "duration": 3.0, "push": "pelvis:-25:1.5:0.2"}


def test_runs_resolve_as_ipcontrol_run_does() -> None:
    runs = sweep_runs(parse_spec(tomllib.loads(ISSUE_SWEEP)), _run_parser())
    assert len(runs) == 8
    assert runs[4].config.pushes == (Push("pelvis", -25.0, 1.5, 0.2),)
    assert {(r.config.task, r.config.controller, r.config.duration_s) for r in runs} == {("stand", "pd", 3.0)}
    assert [r.config.seed for r in runs] == [0, 1, 2, 3] * 2
    assert runs[0].params == {"push": "pelvis:20:1:0.2"}
    # the same configuration `ipcontrol run` builds from the same flags
    from ipcontrol.cli.run import resolve_config

    args = _run_parser().parse_args(["stand", "--controller", "pd", "--duration", "3", "--push", "pelvis:20:1:0.2"])
    assert resolve_config(args) == runs[0].config


def test_grid_random_and_set_keys() -> None:
    text = """
task = "bongo"
controller = "base"
seeds = 2
set.gains.Ks = 0.6
[grid]
mass_error = [0.0, 0.1, 0.2]
set.gains.Kp = [8, 12]
[random]
draws = 5
seed = 7
com_offset = {uniform = [-0.01, 0.01]}
umbilical = {choice = [0, 10]}
[plot]
x = "mass_error"
y = "set.gains.Kp"
"""
    spec = parse_spec(tomllib.loads(text))
    points = expand(spec)
    assert len(points) == spec.n_runs == 3 * 2 * 5 * 2
    assert spec.swept_keys == ("mass_error", "set.gains.Kp", "com_offset", "umbilical")
    offsets = [p.swept["com_offset"] for p in points]
    assert all(-0.01 <= v <= 0.01 for v in offsets)
    assert len(set(offsets)) == 5  # five draws, shared by every grid point and seed
    assert expand(parse_spec(tomllib.loads(text))) == points  # the same file, the same draws
    assert {p.swept["umbilical"] for p in points} <= {0, 10}
    runs = sweep_runs(spec, _run_parser(), points[:4])
    assert runs[0].config.controller_options["gains"]["Ks"] == 0.6
    assert [r.config.controller_options["gains"]["Kp"] for r in runs] == [8, 8, 8, 8]
    assert runs[0].config.mass_error == 0.0


def test_point_argv() -> None:
    actions = {a.dest: a for a in _run_parser()._actions}
    argv = point_argv(
        {
            "task": "seesaw",
            "duration": 2.5,
            "umbilical": -1e3,
            "push": ["board:-55:5:1.5:z:0.4", "roller:50:2:0.2"],
            "delay": {"plate_force": 5},
            "config": "base.toml",
            "set.balance.kp": 10,
            "set.rhc.weights": [1, 2],
        },
        3,
        actions,
        "/sweeps",
    )
    assert argv == [
        "seesaw",
        "--duration=2.5",
        "--umbilical=-1000.0",
        "--push=board:-55:5:1.5:z:0.4",
        "--push=roller:50:2:0.2",
        "--delay=plate_force=5",
        "--config=/sweeps/base.toml",
        "--set=balance.kp=10",
        "--set=rhc.weights=[1, 2]",
        "--seed=3",
    ]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("seeds = []", "seeds: expected a non-empty list"),
        ("seeds = [1, -2]", "seeds: each seed must be a non-negative integer"),
        ("seeds = [1, 1]", "seeds: a seed is given twice"),
        ("seeds = [1]\nseed = 2", "seed: give either seed or seeds"),
        ("[grid]\npush = 'pelvis:20:1:0.2'", "grid.push: expected a non-empty list"),
        ("[grid]\nmass_error = []", "grid.mass_error: expected a non-empty list"),
        ("[grid]\nmass_error = [0.1, 0.1]", "grid.mass_error: a value is given twice"),
        ("[grid]\nseeds = [1, 2]", "grid.seeds: the seeds are the top-level list"),
        ("grid = 3", "grid: expected a table"),
        ("mass_error = 0.1\n[grid]\nmass_error = [0.2]", "grid.mass_error: is given in two places"),
        ("[random]\ndraws = 3\nmass_error = {gauss = [0, 1]}", "random.mass_error: unknown distribution 'gauss'"),
        ("[random]\ndraws = 3\nmass_error = {uniform = [0.3, 0.1]}", "uniform: expected finite lo <= hi"),
        ("[random]\ndraws = 3\nmass_error = {uniform = [0, nan]}", "uniform: expected finite lo <= hi"),
        ("[random]\ndraws = 3\nmass_error = {loguniform = [0, 1]}", "loguniform: lo must be positive"),
        ("[random]\ndraws = 3\nduration = {integers = [1.5, 3]}", "integers: lo and hi must be integers"),
        ("[random]\ndraws = 3\nmass_error = [0, 1]", "random.mass_error: expected one of"),
        ("[random]\nmass_error = {uniform = [0, 1]}", "random.draws: give the number of draws"),
        ("[random]\ndraws = 2", "random: random.draws is given but no key"),
        ("[random]\ndraws = -1\nmass_error = {uniform = [0, 1]}", "random.draws: expected an integer"),
        ("[set]\n", "set: an empty table"),
        ("set = 3", "set: expected a table of controller options"),
        ("[plot]\nx = 'duration'", "plot: 'duration' is not a swept key"),
        ("[plot]\nz = 'duration'", "plot: expected a table with the keys x and y"),
        ("[grid]\nmass_error = " + str(list(range(400))) + "\nduration = " + str(list(range(1, 400))), "at most"),
    ],
)
def test_malformed_files_name_the_key(text: str, needle: str) -> None:
    with pytest.raises(InvalidValue, match=r"^sweep\.toml: ") as err:
        parse_spec(tomllib.loads(text), source="sweep.toml")
    assert needle in str(err.value)


def test_sweep_options_use_the_options_machinery() -> None:
    with pytest.raises(InvalidOption, match=r"sweep\.trace"):
        parse_spec({"sweep": {"trace": "yes"}})
    with pytest.raises(InvalidOption, match=r"sweep\.nope"):
        parse_spec({"sweep": {"nope": 1}})
    assert parse_spec({"sweep": {"run_plots": True}}).options == SweepOptions(run_plots=True)


def test_load_spec_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidValue, match="cannot read the sweep file"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("task = \n")
    with pytest.raises(InvalidValue, match=r"bad\.toml: not a valid TOML file"):
        load_spec(bad)


def _cli(tmp_path: Path, text: str, *extra: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    code = main(["sweep", str(spec), "--out", str(tmp_path / "out"), *extra])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("text", "extra", "needle"),
    [
        ('task = "stand"\nwobble = 3', (), "unknown key 'wobble'; valid keys: seeds, set.KEY"),
        ('task = "stand"\nout = "x"', (), "out is not a sweep key"),
        ('task = "stand"\nvideo = true', (), "video is not a sweep key"),
        ('task = "stand"\nduration = "long"', (), "run 0000 (seed 0): argument --duration: expected a number"),
        ('task = "stand"\nduration = [1, 2]', (), "duration: expected one value"),
        ('task = "stand"\n[grid]\nduration = [1, -2]', (), "run 0001 (seed 0, duration=-2): --duration"),
        ('task = "nope"', (), "unknown task 'nope'"),
        ('task = "stand"\ncontroller = "pd"\nset.kp = 3', (), "option kp"),
        ('task = "stand"\n[grid]\npush = ["nobody:20:1:0.2"]', (), "push target in stand"),
        ('task = "stand"', ("--address", "auto"), "--address applies to --backend ray"),
        ('task = "stand"', ("--workers", "0"), "--workers: expected an integer in [1, 1024]"),
        ('task = "stand"', ("--backend", "spark"), "--backend: invalid choice"),
        ('task = "stand"', ("--resume",), "holds no sweep (sweep.json is missing)"),
        ("task = ", (), "not a valid TOML file"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, extra: tuple[str, ...], needle: str
) -> None:
    code, out, err = _cli(tmp_path, text, *extra, capsys=capsys)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert needle in err
    assert not (tmp_path / "out").exists()


def test_non_empty_out_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("mine")
    code, _, err = _cli(tmp_path, 'task = "stand"', capsys=capsys)
    assert code == 2 and "is not empty" in err
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["keep.txt"]


def test_dry_run_lists_the_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _cli(tmp_path, ISSUE_SWEEP, "--dry-run", capsys=capsys)
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == "run 0000 (seed 0, push='pelvis:20:1:0.2')"
    assert lines[-1] == "8 runs; nothing was run"
    assert not (tmp_path / "out").exists()


def test_run_folders_and_the_table(tmp_path: Path) -> None:
    """Three runs executed in this process: one balanced, one whose trial raises, one
    never run; the table has one row each with its status."""
    ok = TrialConfig(task="stand", duration_s=0.05, pushes=(Push("pelvis", 20.0, 0.01, 0.02),))
    bad = TrialConfig(task="stand", duration_s=0.05, controller_options={"no_such_option": 1})
    runs = [SweepRun("a", ok, {"push": "pelvis:20:0.01:0.02"}), SweepRun("b", bad, {"push": "x"})]
    out = tmp_path / "sweep"
    # the manifest of a sweep of three runs, without running it
    from ipcontrol.experiments.sweep import _manifest

    out.mkdir()
    third = SweepRun("c", ok.replace(seed=5), {"push": "later"})
    (out / MANIFEST_FILE).write_text(json.dumps(_manifest([*runs, third], SweepOptions(), {})))
    for run in runs:
        execute_run(run, out / "runs", SweepOptions(trace=False))
    assert sorted(p.name for p in (out / "runs" / "a").iterdir()) == ["config.toml", "summary.json"]
    error = json.loads((out / "runs" / "b" / ERROR_FILE).read_text())
    assert error["type"] == "InvalidOption" and "no_such_option" in error["message"]
    table = build_table(out).to_pydict()
    assert table["run"] == ["a", "b", "c"]
    assert table["status"] == ["ok", "error", "missing"]
    assert table["balanced"] == [True, None, None]
    assert table["push.impulse_ns"] == [pytest.approx(0.4), None, None]  # b has no push
    assert table["param.push"] == ["pelvis:20:0.01:0.02", "x", "later"]
    assert table["seed"] == [0, 0, 5]
    assert "no_such_option" in table["error"][1]


def test_resume_refuses_another_sweep(tmp_path: Path) -> None:
    a = SweepRun("0000", TrialConfig(task="stand", duration_s=0.05))
    from ipcontrol.experiments.sweep import _manifest

    (tmp_path / MANIFEST_FILE).write_text(json.dumps(_manifest([a], SweepOptions(), {})))
    other = SweepRun("0000", TrialConfig(task="stand", duration_s=0.1))
    with pytest.raises(InvalidValue, match=r"is not this one \(1 runs there, 1 asked for, 1 differ"):
        run_sweep([other], tmp_path, resume=True)
    with pytest.raises(InvalidValue, match="given twice"):
        run_sweep([a, a], tmp_path / "new")
    with pytest.raises(InvalidValue, match="run id"):
        SweepRun("../x", a.config)


def test_progress_bar_shows_the_count_and_eta(capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.experiments.sweep_backends import ExecutionSettings, map_items

    assert map_items(abs, [-1, -2, -3], ExecutionSettings(progress=True), desc="trials") == [1, 2, 3]
    err = capsys.readouterr().err
    assert "trials: 100%" in err and "3/3 [" in err and "<" in err  # elapsed<remaining
    assert map_items(abs, [-1], ExecutionSettings(progress=False)) == [1]
    assert capsys.readouterr().err == ""


def test_plots_from_a_table(tmp_path: Path) -> None:
    """The envelope over push impulse × mass error (cells), and one marker per run when
    a key takes more values than the grid holds; runs without a result are left out."""
    import pyarrow as pa

    from ipcontrol.experiments.sweep_plots import MAX_CELLS, plot_sweep, sweep_axis

    pushes = ["pelvis:50:1:0.2", "pelvis:100:1:0.2"]
    rows = [
        {"push": p, "impulse": f * 0.2, "mass": m, "seed": s, "balanced": f < 100 or m == 0.0}
        for p, f in zip(pushes, (50.0, 100.0), strict=True)
        for m in (0.0, 0.25)
        for s in (0, 1)
    ]
    table = pa.table(
        {
            "status": ["ok"] * len(rows) + ["missing"],
            "param.push": [r["push"] for r in rows] + [pushes[0]],
            "push.impulse_ns": [r["impulse"] for r in rows] + [None],
            "param.mass_error": [r["mass"] for r in rows] + [0.0],
            "balanced": [r["balanced"] for r in rows] + [None],
        }
    )
    columns = {k: v[:-1] for k, v in table.to_pydict().items()}  # the runs with a result
    axis = sweep_axis(columns, "push")
    assert axis.numeric and axis.label == "push impulse [N·s]" and axis.levels()[:2] == [10.0, 20.0]
    written = plot_sweep(table, tmp_path / "cells", ("push", "mass_error"))
    assert [p.name for p in written] == ["success_rate.png", "envelope.png"]
    assert all(p.stat().st_size > 1000 for p in written)
    n = MAX_CELLS + 5
    scattered = pa.table(
        {
            "status": ["ok"] * n,
            "param.com_offset": [0.001 * i for i in range(n)],
            "param.plant": ["ideal", "contact"] * (n // 2) + ["ideal"] * (n % 2),
            "balanced": [i % 3 > 0 for i in range(n)],
        }
    )
    assert [p.name for p in plot_sweep(scattered, tmp_path / "markers")] == ["success_rate.png", "envelope.png"]
    assert plot_sweep(pa.table({"status": ["missing"], "param.x": [1]}), tmp_path / "none") == []


DOCS = Path(__file__).resolve().parents[1] / "docs"


def _toml_blocks(page: Path) -> list[str]:
    text = page.read_text(encoding="utf-8")
    return [block.split("```", 1)[0] for block in text.split("```toml\n")[1:]]


@pytest.mark.parametrize(
    "source",
    [
        *(f"sweeps.md#{i}" for i in range(len(_toml_blocks(DOCS / "sweeps.md")))),
        *(f"cli.md#{i}" for i in range(len(_toml_blocks(DOCS / "cli.md")))),
        *(p.name for p in sorted((DOCS / "examples").glob("*.toml"))),
    ],
)
def test_documented_sweep_files_resolve(source: str) -> None:
    """Every sweep file in the docs (and docs/examples/) is valid: each run resolves."""
    if "#" in source:
        page, index = source.split("#")
        text = _toml_blocks(DOCS / page)[int(index)]
        if "seeds" not in text and "[grid]" not in text:
            pytest.skip("not a sweep file")
    else:
        text = (DOCS / "examples" / source).read_text(encoding="utf-8")
    spec = parse_spec(tomllib.loads(text), source=source)
    runs = sweep_runs(spec, _run_parser(), expand(spec)[:3])
    assert runs and all(r.config.task for r in runs)


def test_unreachable_ray_cluster_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    code, out, err = _cli(
        tmp_path, 'task = "stand"\nduration = 0.1', "--backend", "ray", "--address", "127.0.0.1:1", capsys=capsys
    )
    assert code == 2 and out == "" and err.count("\n") == 1
    assert err.startswith("ipcontrol sweep: error: cannot reach the Ray cluster at '127.0.0.1:1' within 10 s")
    assert not (tmp_path / "out").exists()
