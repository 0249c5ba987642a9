"""``ipcontrol options CONTROLLER`` and ``ipcontrol run --set`` (with the shorthands
``--gain-scale`` and ``--model``): every option listed, overrides resolved against the
controller's options class before the trial, written into config.toml, and bad keys
or values refused with one line and nothing written."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.cli.controller_options import format_options, gain_scale_overrides, options_json
from ipcontrol.controllers import controller_names
from ipcontrol.experiments import read_config, read_trace
from ipcontrol.options import OptionGroup, apply_overrides, describe, from_dict, option, to_dict
from ipcontrol.policies.mixing import MixingOptions

"""rhc and base get nested option groups on another branch."""


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert "Traceback" not in err
    return err.strip()


# ---------------------------------------------------------------------- ipcontrol options
def test_options_mixing_lists_every_option_as_an_aligned_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["options", "mixing"]) == 0
    out = capsys.readouterr().out.rstrip("\n").split("\n")
    infos = describe(MixingOptions)
    assert len(out) == 1 + len(infos)
    assert out[0].split() == ["KEY", "TYPE", "DEFAULT", "UNIT", "VALID", "DOC"]
    col = out[0].index("TYPE")
    for line, info in zip(out[1:], infos, strict=True):
        assert line.startswith(info.key + " ") and line[col - 2 : col] == "  " and line[col] != " "
        assert line.endswith(info.doc)
    row = next(line for line in out if line.startswith("seesaw.hand.detect_nm "))
    assert row.split()[1:5] == ["float", "0.0", "N·m", ">="]
    keys = [line.split()[0] for line in out[1:]]
    for key in ("solve.mode", "weights.board", "balance.kp", "adaptation.disable", "com.target", "start.settle_s"):
        assert key in keys
    assert "fast" not in keys
    plank_words = ("transit", "hand", "stop", "crossing", "plank", "free_")
    assert all(k.startswith("seesaw.") for k in keys if any(w in k for w in plank_words))


def test_options_json_is_a_list_of_objects(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["options", "mixing", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [d["key"] for d in data] == [i.key for i in describe(MixingOptions)]
    assert all(set(d) == {"key", "type", "default", "unit", "valid", "doc"} for d in data)
    by_key = {d["key"]: d for d in data}
    assert by_key["balance.kp"] == {
        "key": "balance.kp",
        "type": "float",
        "default": 12.0,
        "unit": "1/s²",
        "valid": ">= 0",
        "doc": "CoM feedback stiffness",
    }
    assert by_key["seesaw.plank.stop_engage_rate_rad_s"]["default"] == "inf"
    assert by_key["com.shift_to_m"]["default"] is None
    assert by_key["adaptation.disable"]["valid"].startswith("one of rhs_offset, inertia_offset")


def test_unknown_controller_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["options", "nope"]) == 2
    names = ", ".join(controller_names())
    assert one_line(capsys) == f"ipcontrol options: error: unknown controller 'nope'; valid choices: {names}"
    assert {"pd", "base", "mixing", "rhc"} <= set(controller_names())


@pytest.mark.parametrize(
    ("controller", "keys"),
    [
        ("rhc", ("task_model.kind", "base.gains.Kp", "base.gains.Ks", "rhc.horizon")),
        ("base", ("gains.Kp", "gains.Ks")),
        ("pd", ("kp_per_limit",)),
        ("mixing", ("balance.kp", "seesaw.transit.kp")),
    ],
)
@pytest.mark.parametrize("as_json", [False, True])
def test_options_of_every_controller(
    controller: str, keys: tuple[str, ...], as_json: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["options", controller, *(["--json"] if as_json else [])]) == 0
    out = capsys.readouterr().out
    listed = [d["key"] for d in json.loads(out)] if as_json else [line.split()[0] for line in out.splitlines()[1:]]
    for key in keys:
        assert key in listed


@dataclass(frozen=True)
class _Inner(OptionGroup):
    names: tuple[str, ...] = option(("a", "b"), "names")
    table: dict[str, float] = option(factory=lambda: {"x": 1.5}, doc="a table")


@dataclass(frozen=True)
class _Outer(OptionGroup):
    inner: _Inner = option(factory=_Inner, doc="inner")
    on: bool = option(True, "a flag")
    never_s: float = option(math.inf, "never", unit="s", finite=False, gt=0)


def test_table_and_json_formatting_of_defaults() -> None:
    text = format_options(describe(_Outer))
    assert text.splitlines() == [
        "KEY          TYPE            DEFAULT     UNIT  VALID  DOC",
        'inner.names  list of str     ["a", "b"]               names',
        "inner.table  table of float  {x = 1.5}                a table",
        "on           bool            true                     a flag",
        "never_s      float           inf         s     > 0    never",
    ]
    assert json.loads(options_json(describe(_Outer)))[-1]["default"] == "inf"


# ---------------------------------------------------------------------- run --set
def _run(tmp_path: Path, name: str, *args: str, task: str = "stand", controller: str = "mixing") -> Path:
    out = tmp_path / name
    argv = ["run", task, "--controller", controller, "--duration", "0.3", "--out", str(out), "--quiet", "--no-plots"]
    assert cli.main([*argv, *args]) == 0
    return out


def _trace_differs(a: Path, b: Path, prefix: str = "tau.") -> bool:
    ta, tb = read_trace(a / "trace.parquet"), read_trace(b / "trace.parquet")
    cols = [c for c in ta.columns if c.startswith(prefix)]
    assert cols
    return any(not np.array_equal(np.asarray(ta[c]), np.asarray(tb[c])) for c in cols)


@pytest.fixture(scope="module")
def default_mixing(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(tmp_path_factory.mktemp("mixing"), "default")


def test_set_reaches_the_mixing_controller_and_config_toml(tmp_path: Path, default_mixing: Path) -> None:
    out = _run(tmp_path, "set", "--set", "balance.kp=20", "--set", "weights.posture=2")
    config = read_config(out / "config.toml")
    opts = from_dict(MixingOptions, config.controller_options)
    assert opts.balance.kp == 20.0 and opts.weights.posture == 2.0
    # every key is written (resolved), as nested tables
    assert config.controller_options == to_dict(opts)
    assert "[controller_options.balance]" in (out / "config.toml").read_text()
    assert _trace_differs(default_mixing, out)
    # --config re-runs it exactly
    again = tmp_path / "again"
    assert cli.main(["run", "--config", str(out / "config.toml"), "--out", str(again), "--quiet", "--no-plots"]) == 0
    assert not _trace_differs(out, again, prefix="")
    assert read_config(again / "config.toml").controller_options == config.controller_options


def test_default_mixing_trial_is_unchanged_by_a_set_to_the_default(tmp_path: Path, default_mixing: Path) -> None:
    out = _run(tmp_path, "same", "--set", "balance.kp=12")
    assert not _trace_differs(default_mixing, out, prefix="")


@pytest.mark.parametrize(
    ("controller", "assignment"),
    [
        ("base", "gains.Kp=20"),
        ("pd", "kp_per_limit=4"),
        ("mixing", "start.settle_s=0.1"),
    ],
)
def test_set_changes_the_trace_of_every_controller(tmp_path: Path, controller: str, assignment: str) -> None:
    plain = _run(tmp_path, "plain", controller=controller)
    changed = _run(tmp_path, "changed", "--set", assignment, controller=controller)
    assert _trace_differs(plain, changed)


def test_set_reaches_the_rhc_controller(tmp_path: Path) -> None:
    out = _run(tmp_path, "rhc", "--set", "rhc.horizon=8", "--model", "linear", task="bongo", controller="rhc")
    opts = read_config(out / "config.toml").controller_options
    assert opts["rhc"]["horizon"] == 8 and opts["task_model"]["kind"] == "linear"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--set", "balance.nope=1"],
            "ipcontrol run: error: option balance.nope: unknown option; valid keys: mode, kp, kd, support_margin_m, "
            "orientation_weight",
        ),
        (["--set", "balance.kp=-1"], "ipcontrol run: error: option balance.kp: -1.0 is out of range; valid: >= 0"),
        (["--set", "balance.kp=fast"], "ipcontrol run: error: option balance.kp: must be a number, got 'fast'"),
        (["--set", "solve.mode=svd"], "ipcontrol run: error: option solve.mode: 'svd' is not valid; valid: qr, qp"),
        (["--set", "balance"], "ipcontrol run: error: option balance: expected KEY=VALUE (e.g. rhc.horizon=12)"),
        (["--set", "nope=1"], "ipcontrol run: error: option nope: unknown option; valid keys: solve.mode"),
        (
            ["--gain-scale", "kp=2"],
            "ipcontrol run: error: --gain-scale sets gains.Kp or base.gains.Kp, which controller 'mixing' does not "
            "have; it applies to controllers: ",
        ),
        (
            ["--model", "library"],
            "ipcontrol run: error: --model sets task_model.kind, which controller 'mixing' does not have; it applies "
            "to controllers: ",
        ),
        (["--controller-option", "Ks=0.5"], "unrecognized arguments: --controller-option"),
        (["--horizon", "8"], "unrecognized arguments: --horizon"),
        (["--disable-adaptation", "com_kalman"], "unrecognized arguments: --disable-adaptation"),
    ],
)
def test_bad_set_is_one_line_exit_2_and_nothing_written(
    tmp_path: Path, args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["run", "stand", "--controller", "mixing", "--out", str(out), *args]
    assert cli.main(argv, run_trial=lambda *a, **k: pytest.fail("the trial must not start")) == 2
    line = one_line(capsys)
    assert line.startswith(message) or message in line, line
    assert not out.exists()


@pytest.mark.parametrize("flag", [["--gain-scale", "kp=2"], ["--model", "library"]])
def test_shorthands_name_the_controllers_they_apply_to(
    flag: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["run", "stand", "--controller", "pd", *flag], run_trial=lambda *a, **k: None) == 2
    valid = "base, rhc, switch" if flag[0] == "--gain-scale" else "rhc"
    assert one_line(capsys).endswith(f"it applies to controllers: {valid}")


# ---------------------------------------------------------------------- --gain-scale arithmetic
@dataclass(frozen=True)
class _Gains(OptionGroup):
    Kp: float = option(10.0, "stiffness", gt=0)
    Ks: float = option(0.7, "damping scale", gt=0)


@dataclass(frozen=True)
class _Base(OptionGroup):
    gains: _Gains = option(factory=_Gains, doc="gains")


@dataclass(frozen=True)
class _Cascade(OptionGroup):
    base: _Base = option(factory=_Base, doc="base policy")


def test_gain_scale_is_the_modal_arithmetic_bit_for_bit() -> None:
    """Kp·X and Ks·Y/√X, evaluated as the base policy's options always have been."""
    for kp, kd in ((2.0, 1.0), (0.5, 1.5), (3.0, 0.7)):
        assert gain_scale_overrides(_Base(), kp, kd) == {"gains.Kp": 10.0 * kp, "gains.Ks": 0.7 * kd / math.sqrt(kp)}
        changes = gain_scale_overrides(_Cascade(), kp, kd)
        assert changes == {"base.gains.Kp": 10.0 * kp, "base.gains.Ks": 0.7 * kd / math.sqrt(kp)}
        scaled = apply_overrides(_Cascade(), changes)
        assert scaled.base.gains.Kp == 10.0 * kp
    # it scales the value in effect (after --set)
    assert gain_scale_overrides(apply_overrides(_Base(), ["gains.Kp=20"]), 2.0)["gains.Kp"] == 40.0
    assert gain_scale_overrides(_Base()) == {"gains.Kp": 10.0, "gains.Ks": 0.7}


def test_config_of_another_controller_starts_from_the_new_ones_defaults(tmp_path: Path, default_mixing: Path) -> None:
    seen = []

    def runner(config: object, **_: object) -> None:
        seen.append(config)
        raise KeyboardInterrupt  # stop after the resolution: nothing is written

    argv = ["run", "--config", str(default_mixing / "config.toml"), "--controller", "pd", "--out", str(tmp_path / "o")]
    assert cli.main(argv, run_trial=runner) == 130
    (config,) = seen
    assert config.controller == "pd"  # type: ignore[attr-defined]
    assert "solve" not in config.controller_options  # type: ignore[attr-defined]


# ---------------------------------------------------------------------- rhc: the thesis's shorthands
def _resolved(argv: list[str]) -> dict:
    seen = []

    def runner(config: object, **_: object) -> None:
        seen.append(config)
        raise KeyboardInterrupt  # stop once resolved: nothing is written

    assert cli.main(argv, run_trial=runner) == 130
    return seen[0].controller_options  # type: ignore[attr-defined, no-any-return]


def test_rhc_shorthands_and_set_fill_the_resolved_options(tmp_path: Path) -> None:
    from ipcontrol.controllers import controller_options

    base = controller_options("rhc")().base.gains  # type: ignore[attr-defined]
    argv = ["run", "bongo", "--controller", "rhc", "--out", str(tmp_path / "o")]
    argv += ["--gain-scale", "kp=2,kd=0.5", "--model", "relinearize"]
    argv += ["--set", "rhc.horizon=15", "--set", "rhc.node_dt=0.25", "--set", "task_model.reduced_model=free-body"]
    opts = _resolved(argv)
    assert opts["base"]["gains"]["Kp"] == base.Kp * 2.0
    assert opts["base"]["gains"]["Ks"] == base.Ks * 0.5 / math.sqrt(2.0)
    assert opts["task_model"]["kind"] == "relinearize" and opts["task_model"]["reduced_model"] == "free-body"
    assert opts["rhc"]["horizon"] == 15 and opts["rhc"]["node_dt"] == 0.25
    # --gain-scale scales the value --set gave
    scaled = _resolved([*argv[:6], "--set", "base.gains.Kp=20", "--gain-scale", "kp=2"])
    assert scaled["base"]["gains"]["Kp"] == 40.0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--set", "rhc.horizon=0"], "option rhc.horizon: 0 is out of range; valid: >= 1 and <= 100"),
        (["--set", "task_model.kind=lwr"], "option task_model.kind: 'lwr' is not valid; valid: linear, relinearize"),
        (["--model", "lwr"], "invalid choice: 'lwr'"),
        (["--gain-scale", "kp=-1"], "gain scale kp must be a positive number"),
        (["--gain-scale", "ki=2"], "expected kp=X,kd=Y"),
    ],
)
def test_rhc_bad_input_is_one_line_exit_2(
    args: list[str], fragment: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "bongo", "--controller", "rhc", "--out", str(tmp_path / "o"), *args]
    assert cli.main(argv, run_trial=lambda *a, **k: pytest.fail("the trial must not start")) == 2
    assert fragment in one_line(capsys)
    assert not (tmp_path / "o").exists()
