"""Mutation testing of the core modules with mutmut 3.8.1 (``make mutation``; not part
of ``make test``).

mutmut copies the project into ``mutants/`` and mutates it there, so this script runs
it in a scratch copy of ``src/``, ``tests/`` and ``pyproject.toml`` (the working tree is
never touched) with a ``setup.cfg`` that lists the module to mutate and the test files
that exercise it.  In the copy of the mutated module its compiled kernels
(``_compiled.njit(fn)``) are left as the Python functions they are written as -- so
their mutants are tested too (mutmut's trampolines cannot be compiled) -- while every
other module keeps its numba kernels (numba switched off everywhere makes the tests
too slow to run per mutant).

For each module it writes ``benchmarks/results/mutation/<module>.json``: every mutant
with its status (``killed``, ``survived``, ``timeout``, ``no tests``, ...), the score
``killed / (killed + survived + timeout)`` and the diffs of the survivors (for the
triage in ``benchmarks/results/mutation/REPORT.md``)::

    python benchmarks/mutation/run_mutmut.py                     # every module (hours)
    python benchmarks/mutation/run_mutmut.py rhc_observer        # one module
    python benchmarks/mutation/run_mutmut.py --max-children 2 mixing_solve
    python benchmarks/mutation/run_mutmut.py --sample 40 --seed 0 reduce   # a random sample
    python benchmarks/mutation/run_mutmut.py --recheck /tmp/ipcontrol-mutmut-reduce-XXXX reduce
    python benchmarks/mutation/run_mutmut.py --sample 30 --seed 1 --suffix _seed1 reduce   # another draw

With ``--sample N`` the mutants are generated and the tests' coverage collected first
(``mutmut print-time-estimates``), then N mutants drawn uniformly (``--seed``) from those
some selected test covers are run: the score is an estimate, reported with its 95 %
Wilson interval; the mutants no selected test covers are counted over the whole module.

mutmut runs, for each mutant, only the tests its stats pass saw call the mutated
function, and it credits a call to the test during whose setup, call or teardown it
happened.  A module-scoped fixture is built in the setup of the first test of its file
that uses it, so every test that reads the fixture's model later was never run on the
mutants of the code that built it (a mutant zeroing B survived though the file's B test
fails on it).  So after the stats pass this script widens each function's tests to
every selected test of each test file that calls it (:func:`widen_stats`), in both the
run and ``--recheck``; the score measures the selected test files, not the first test
of each.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "benchmarks" / "results" / "mutation"

MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "linearize": (
        "src/ipcontrol/models/linearize.py",
        ("tests/test_linearize.py", "tests/test_mutation_gaps.py"),
    ),
    "reduce": ("src/ipcontrol/models/reduce.py", ("tests/test_reduce.py",)),
    "rhc_condensed": (
        "src/ipcontrol/policies/rhc/condensed.py",
        ("tests/test_rhc.py", "tests/test_rhc_fast_paths.py", "tests/test_mutation_gaps.py"),
    ),
    "rhc_observer": (
        "src/ipcontrol/policies/rhc/observer.py",
        (
            "tests/test_rhc_observer.py",
            "tests/test_faults.py::test_a_non_finite_measurement_skips_the_observer_correction",
            "tests/test_faults.py::test_a_skipped_update_is_exactly_the_models_prediction",
            "tests/test_faults.py::test_a_held_input_makes_the_observer_predict_only",
        ),
    ),
    "base_gravity": (
        "src/ipcontrol/policies/base_pose/gravity.py",
        ("tests/test_gravity_min_variance.py", "tests/test_base_fast.py", "tests/test_mutation_base_pose.py"),
    ),
    "base_output_qp": (
        "src/ipcontrol/policies/base_pose/output_qp.py",
        ("tests/test_base_policy.py", "tests/test_base_fast.py", "tests/test_mutation_base_pose.py"),
    ),
    "mixing_solve": ("src/ipcontrol/policies/mixing/solve.py", ("tests/test_mixing_solve.py",)),
}
"""name: (the module, the test files that exercise it)."""

SCORED = ("killed", "survived", "timeout")


def _setup_cfg(module: str, tests: tuple[str, ...]) -> str:
    sel = "\n".join(f"    {t}" for t in tests)
    return (
        "[mutmut]\n"
        "source_paths = src\n"
        f"only_mutate = {module}\n"
        f"pytest_add_cli_args_test_selection =\n{sel}\n"
        "pytest_add_cli_args =\n    -p\n    no:cacheprovider\n    -q\n"
        "mutate_only_covered_lines = false\n"
        "use_git_change_detection = false\n"
    )


def _statuses(work: Path) -> dict[str, str]:
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, capture_output=True, text=True
    )
    found: dict[str, str] = {}
    for line in out.stdout.splitlines():
        m = re.match(r"\s*(\S+): (.+)$", line)
        if m:
            found[m.group(1)] = m.group(2).strip()
    return found


def widen_stats(work: Path) -> int:
    """Give every function the selected tests of each test file that calls it.

    Rewrites ``mutants/mutmut-stats.json`` in ``work`` (after a stats pass): the tests of
    a function become every test the stats pass ran (the selection) whose file holds one
    of the function's tests, so a model a module-scoped fixture builds in its file's first
    test is checked by all of that file's tests.  Returns how many (function, test)
    pairs were added."""
    path = work / "mutants" / "mutmut-stats.json"
    data = json.loads(path.read_text())
    selected = sorted(data["duration_by_test"])
    by_file: dict[str, list[str]] = {}
    for test in selected:
        by_file.setdefault(test.split("::", 1)[0], []).append(test)
    added = 0
    tests_of = data["tests_by_mangled_function_name"]
    for function, tests in tests_of.items():
        wide = set(tests)
        for test in tests:
            wide.update(by_file.get(test.split("::", 1)[0], ()))
        added += len(wide) - len(set(tests))
        tests_of[function] = sorted(wide)
    path.write_text(json.dumps(data, indent=4))
    return added


def _collect_stats(work: Path, env: dict[str, str]) -> str:
    """The stats pass (``mutmut print-time-estimates``, which collects the coverage of
    tests it has not seen), then :func:`widen_stats`; returns mutmut's output."""
    est = subprocess.run(
        [sys.executable, "-m", "mutmut", "print-time-estimates"], cwd=work, env=env, capture_output=True, text=True
    )
    widen_stats(work)
    return est.stdout + est.stderr


_GENERATE = (
    "from mutmut.__main__ import copy_src_dir, copy_also_copy_files, setup_source_paths, create_mutants\n"
    "from mutmut.mutation.trampoline import set_mutant_under_test\n"
    "from pathlib import Path\n"
    "set_mutant_under_test('mutant_generation')\n"
    "Path('mutants').mkdir(exist_ok=True)\n"
    "copy_src_dir(); copy_also_copy_files(); setup_source_paths(); create_mutants(1)\n"
)


def _prepare(work: Path, env: dict[str, str]) -> tuple[list[str], int]:
    """Generate the mutants and collect (and widen) the tests' coverage.

    Returns (the mutants some selected test covers, how many none covers)."""
    subprocess.run([sys.executable, "-c", _GENERATE], cwd=work, env=env, check=True, capture_output=True)
    est = _collect_stats(work, env)
    covered, uncovered = [], 0
    for line in est.splitlines():
        parts = line.split()
        if len(parts) == 2 and "__mutmut_" in parts[1]:
            if parts[0] == "<no":
                uncovered += 1
            else:
                covered.append(parts[1])
        elif len(parts) == 3 and parts[0] == "<no" and "__mutmut_" in parts[2]:
            uncovered += 1
    if not covered:
        raise SystemExit(f"no covered mutants; mutmut said:\n{est[-4000:]}")
    return covered, uncovered


_RESTATS = _GENERATE + (
    "from mutmut.__main__ import collect_or_load_stats\n"
    "from mutmut.workers.isolation import get_mutant_runner\n"
    "collect_or_load_stats(get_mutant_runner())\n"
)
"""Generate the mutants and, in the same process, collect the stats (all of them, when
there are none)."""


def _sample(covered: list[str], n: int, seed: int) -> list[str]:
    """``n`` of the covered mutants drawn uniformly with ``seed``."""
    return sorted(random.Random(seed).sample(sorted(covered), min(n, len(covered))))


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _show(work: Path, name: str) -> str:
    out = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, capture_output=True, text=True)
    return out.stdout


def run_module(name: str, max_children: int, keep: bool, sample: int = 0, seed: int = 0) -> dict[str, object]:
    module, tests = MODULES[name]
    work = Path(tempfile.mkdtemp(prefix=f"ipcontrol-mutmut-{name}-"))
    for part in ("src", "tests"):
        shutil.copytree(ROOT / part, work / part, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", work / "pyproject.toml")
    (work / "setup.cfg").write_text(_setup_cfg(module, tests))
    target = work / module
    code = target.read_text()
    target.write_text(
        code.replace("_compiled.njit_or_none(", "(lambda f: f)(").replace("_compiled.njit(", "(lambda f: f)(")
    )
    env = {**os.environ, "PYTHONPATH": str(work / "mutants" / "src")}
    t0 = time.perf_counter()
    names: list[str] = []
    population: dict[str, int] = {}
    covered, n_uncovered = _prepare(work, env)
    if sample:
        names = _sample(covered, sample, seed)
        population = {"covered": len(covered), "no tests": n_uncovered, "drawn": len(names), "seed": seed}
    run = subprocess.run(
        [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *names],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    statuses = _statuses(work)
    if names:
        statuses = {k: v for k, v in statuses.items() if k in set(names)}
    counts: dict[str, int] = {}
    for status in statuses.values():
        counts[status] = counts.get(status, 0) + 1
    scored = sum(counts.get(s, 0) for s in SCORED)
    result: dict[str, object] = {
        "module": module,
        "tests": list(tests),
        "mutmut_exit_status": run.returncode,
        "wall_s": round(wall, 1),
        "counts": counts,
        "score": counts.get("killed", 0) / scored if scored else None,
        "score_95ci": wilson(counts.get("killed", 0), scored) if sample else None,
        "sample": population or None,
        "survivors": {k: _show(work, k) for k, v in sorted(statuses.items()) if v == "survived"},
        "statuses": dict(sorted(statuses.items())),
        "log_tail": (run.stdout + run.stderr)[-3000:],
    }
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    else:
        result["workdir"] = str(work)
    return result


def recheck(name: str, workdir: Path, suffix: str = "") -> dict[str, object]:
    """Run the survivors of ``<name>.json`` again in ``workdir`` (a ``--keep`` scratch
    copy, its coverage already collected) with the working tree's tests copied in
    (the tests added for them) and the module's test files as ``MODULES`` lists them
    now (a new file is selected too); the statuses go under ``"recheck"`` in the JSON."""
    path = OUT / f"{name}{suffix}.json"
    result = json.loads(path.read_text())
    survivors = sorted(result["survivors"])
    if not survivors:  # nothing to rerun (``mutmut run`` without names runs every mutant)
        result["recheck"] = {"mutmut_exit_status": None, "statuses": {}}
        path.write_text(json.dumps(result, indent=2) + "\n")
        return result
    (workdir / "setup.cfg").write_text(_setup_cfg(*MODULES[name]))  # the test files added since the run
    shutil.rmtree(workdir / "tests")
    shutil.copytree(ROOT / "tests", workdir / "tests", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    env = {**os.environ, "PYTHONPATH": str(workdir / "mutants" / "src")}
    # the tests' coverage collected afresh (tests edited in place call other functions
    # too), widened to their files, in the process that generates the mutants (a stats
    # pass that has not generated them takes every recorded function for a stale one)
    (workdir / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
    subprocess.run([sys.executable, "-c", _RESTATS], cwd=workdir, env=env, check=True, capture_output=True)
    widen_stats(workdir)
    run = subprocess.run(
        [sys.executable, "-m", "mutmut", "run", "--max-children", "1", *survivors],
        cwd=workdir,
        env=env,
        capture_output=True,
        text=True,
    )
    statuses = {k: v for k, v in _statuses(workdir).items() if k in set(survivors)}
    result["recheck"] = {"mutmut_exit_status": run.returncode, "statuses": statuses}
    path.write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"a subset of: {', '.join(MODULES)}")
    parser.add_argument("--max-children", type=int, default=max(1, (os.cpu_count() or 2) - 1))
    parser.add_argument("--sample", type=int, default=0, help="run N mutants drawn at random (0: all)")
    parser.add_argument("--seed", type=int, default=0, help="the draw's seed (with --sample)")
    parser.add_argument(
        "--recheck", metavar="WORKDIR", type=Path, help="rerun one module's survivors in its kept scratch copy"
    )
    parser.add_argument("--keep", action="store_true", help="keep the scratch copy (mutmut show, browse)")
    parser.add_argument(
        "--suffix", default="", help="write <module><SUFFIX>.json (e.g. _seed1 for a second draw; --recheck reads it)"
    )
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown module(s) {', '.join(unknown)}; valid: {', '.join(MODULES)}")
    if not re.fullmatch(r"[\w.-]*", args.suffix):
        parser.error(f"--suffix {args.suffix!r}: letters, digits, '_', '-' and '.' only")
    OUT.mkdir(parents=True, exist_ok=True)
    if args.recheck is not None:
        if len(args.modules) != 1:
            parser.error("--recheck takes one module")
        done = recheck(args.modules[0], args.recheck, args.suffix)
        print(args.modules[0], done["recheck"])
        return 0
    for name in args.modules or list(MODULES):
        result = run_module(name, args.max_children, args.keep, args.sample, args.seed)
        (OUT / f"{name}{args.suffix}.json").write_text(json.dumps(result, indent=2) + "\n")
        score = result["score"]
        print(
            f"{name:<16} {result['counts']}  score {score if score is None else f'{score:.1%}'}  {result['wall_s']} s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
