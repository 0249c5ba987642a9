"""The mutation-testing driver (benchmarks/mutation/run_mutmut.py): its test selection."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

DRIVER = Path(__file__).resolve().parents[1] / "benchmarks" / "mutation" / "run_mutmut.py"


@pytest.fixture(scope="module")
def driver() -> ModuleType:
    spec = importlib.util.spec_from_file_location("run_mutmut", DRIVER)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_widen_stats_gives_a_function_every_selected_test_of_the_files_that_call_it(
    driver: ModuleType, tmp_path: Path
) -> None:
    """A module-scoped fixture's calls are credited to its file's first test; widened,
    the function gets all of that file's selected tests and no test of another file."""
    stats = {
        "tests_by_mangled_function_name": {
            "pkg.mod.x_build": ["tests/test_a.py::test_first"],
            "pkg.mod.x_other": ["tests/test_b.py::test_one", "tests/test_a.py::test_second"],
            "pkg.mod.x_unused": [],
        },
        "duration_by_test": {
            "tests/test_a.py::test_first": 0.1,
            "tests/test_a.py::test_second": 0.1,
            "tests/test_a.py::test_third[1]": 0.1,
            "tests/test_b.py::test_one": 0.1,
            "tests/test_c.py::test_selected_but_unrelated": 0.1,
        },
        "stats_time": 1.0,
    }
    (tmp_path / "mutants").mkdir()
    path = tmp_path / "mutants" / "mutmut-stats.json"
    path.write_text(json.dumps(stats))
    added = driver.widen_stats(tmp_path)
    wide = json.loads(path.read_text())
    a = ["tests/test_a.py::test_first", "tests/test_a.py::test_second", "tests/test_a.py::test_third[1]"]
    assert wide["tests_by_mangled_function_name"] == {
        "pkg.mod.x_build": a,
        "pkg.mod.x_other": sorted([*a, "tests/test_b.py::test_one"]),
        "pkg.mod.x_unused": [],
    }
    assert added == 2 + 2
    assert wide["duration_by_test"] == stats["duration_by_test"] and wide["stats_time"] == 1.0
    assert driver.widen_stats(tmp_path) == 0  # idempotent


def test_wilson_interval(driver: ModuleType) -> None:
    lo, hi = driver.wilson(21, 30)
    assert (round(lo, 3), round(hi, 3)) == (0.521, 0.833)  # the textbook 95 % Wilson interval of 21/30
    assert driver.wilson(0, 0) == (0.0, 1.0)
    lo, hi = driver.wilson(30, 30)
    assert hi == 1.0 and 0.88 < lo < 0.89


def test_bad_arguments_exit_2_naming_the_value(driver: ModuleType, capsys: pytest.CaptureFixture[str]) -> None:
    for argv, expected in (
        (["no_such_module"], "unknown module(s) no_such_module; valid: linearize, reduce,"),
        (["--suffix", "../x", "reduce"], "--suffix '../x'"),
        (["--recheck", "/tmp/x", "reduce", "linearize"], "--recheck takes one module"),
    ):
        with pytest.raises(SystemExit) as exc:
            driver.main(argv)
        assert exc.value.code == 2
        assert expected in capsys.readouterr().err
