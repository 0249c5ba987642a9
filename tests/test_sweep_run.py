"""Sweeps that run: the issue's file on two local workers, a worker killed with
SIGKILL mid-sweep then ``--resume``, the Ray backend, and the generic pool."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from ipcontrol.cli import main
from ipcontrol.experiments.sweep import LOG_FILE, TABLE_FILE
from ipcontrol.experiments.sweep_backends import ExecutionSettings, LostItems, map_items

ISSUE_SWEEP = """\
task = "stand"
controller = "pd"
duration = 3.0
seeds = [0, 1, 2, 3]
[grid]
push = ["pelvis:20:1:0.2", "pelvis:-25:1.5:0.2"]
"""

PYTHON = sys.executable
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([SRC, env.get("PYTHONPATH", "")])
    return env


def _sweep_cmd(*args: str) -> list[str]:
    return [PYTHON, "-c", "import sys; from ipcontrol.cli import main; sys.exit(main())", "sweep", *args]


def _folders(out: Path) -> dict[str, float]:
    """Complete run folders and their summary's modification time."""
    return {
        p.name: (p / "summary.json").stat().st_mtime_ns for p in (out / "runs").iterdir() if not p.name.startswith(".")
    }


def test_issue_file_on_two_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "issue.toml"
    spec.write_text(ISSUE_SWEEP)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--workers", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("sweep: 8 runs (8 ran now, 0 already done): ")
    table = pq.read_table(out / TABLE_FILE).to_pydict()
    assert table["run"] == [f"{i:04d}" for i in range(8)]
    assert table["status"] == ["ok"] * 8
    assert table["seed"] == [0, 1, 2, 3] * 2
    assert table["push.impulse_ns"] == [pytest.approx(4.0)] * 4 + [pytest.approx(-5.0)] * 4
    assert all(isinstance(b, bool) for b in table["balanced"])
    assert table["duration_s"] == [pytest.approx(3.0)] * 8
    for run in table["run"]:
        assert sorted(p.name for p in (out / "runs" / run).iterdir()) == [
            "config.toml",
            "summary.json",
            "trace.parquet",
        ]
    assert (out / "plots" / "success_rate.png").stat().st_size > 0
    log = (out / LOG_FILE).read_text().splitlines()
    workers = {line.split()[-1] for line in log if " done " in line}
    assert len(workers) == 2  # both workers ran trials
    # ... at the same time: the first two runs start before either is done
    events = [line.split()[1:3] for line in log if " start " in line or " done " in line]
    assert events[:2] == [["start", "0000"], ["start", "0001"]] or events[:2] == [["start", "0001"], ["start", "0000"]]
    # nothing left to do: --resume runs nothing and leaves every folder alone
    before = _folders(out)
    assert main(["sweep", str(spec), "--workers", "2", "--out", str(out), "--resume"]) == 0
    assert "(0 ran now, 8 already done)" in capsys.readouterr().out
    assert _folders(out) == before


KILL_SWEEP = """\
task = "stand"
controller = "pd"
seeds = [0, 1, 2]
[grid]
duration = [0.2, 3.0]
"""


def _wait_for(path: Path, needle: str, proc: subprocess.Popen[str], timeout: float = 240.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            for line in path.read_text().splitlines():
                if needle in line:
                    return line
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended before {needle!r}: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError(f"no {needle!r} in {path} after {timeout} s")


def test_sigkill_a_worker_then_resume(tmp_path: Path) -> None:
    """Run 0003 (a 3 s trial) has its worker killed with SIGKILL while it runs: the sweep
    loses that run only and exits 3; --resume runs exactly it; every run is then
    present exactly once and the others were not run again."""
    spec = tmp_path / "kill.toml"
    spec.write_text(KILL_SWEEP)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _sweep_cmd(str(spec), "--workers", "2", "--out", str(out)),
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = _wait_for(out / LOG_FILE, "start 0003 worker", proc)
        pid = int(line.split()[-1])
        time.sleep(0.3)
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, (stdout, stderr)
    assert "1 runs lost (their workers died): 0003" in stderr
    assert "lost 0003 (worker " in (out / LOG_FILE).read_text() and "SIGKILL" in (out / LOG_FILE).read_text()
    done = _folders(out)
    assert sorted(done) == ["0000", "0001", "0002", "0004", "0005"]
    table = pq.read_table(out / TABLE_FILE).to_pydict()
    assert table["status"] == ["ok", "ok", "ok", "missing", "ok", "ok"]

    resumed = subprocess.run(
        _sweep_cmd(str(spec), "--workers", "2", "--out", str(out), "--resume"),
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "(1 ran now, 5 already done)" in resumed.stdout
    log = (out / LOG_FILE).read_text().splitlines()
    second = log[max(i for i, line in enumerate(log) if " sweep: " in line) :]
    assert [line.split()[2] for line in second if " start " in line] == ["0003"]
    after = _folders(out)
    assert sorted(after) == [f"{i:04d}" for i in range(6)]
    assert {k: after[k] for k in done} == done  # the five finished runs were not run again
    table = pq.read_table(out / TABLE_FILE).to_pydict()
    assert table["run"] == [f"{i:04d}" for i in range(6)]  # each run exactly once
    assert table["status"] == ["ok"] * 6
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]  # no staging left


def test_ray_backend(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    spec = tmp_path / "ray.toml"
    spec.write_text('task = "stand"\ncontroller = "pd"\nduration = 0.2\nseeds = [0, 1]\n[grid]\numbilical = [0, 10]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--backend", "ray", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    table = pq.read_table(out / TABLE_FILE).to_pydict()
    assert table["status"] == ["ok"] * 4
    assert table["param.umbilical"] == [0, 0, 10, 10]
    assert table["config.umbilical_n"] == [0.0, 0.0, 10.0, 10.0]
    log = (out / LOG_FILE).read_text()
    assert log.count(" done ") == 4 and "on 2 ray workers" in log
    for run in table["run"]:
        assert (out / "runs" / run / "trace.parquet").is_file()


def test_pool_keeps_order_and_reports_lost_items() -> None:
    settings = ExecutionSettings(workers=2, progress=False)
    assert map_items(abs, [-3, 2, -1, 0, -7], settings) == [3, 2, 1, 0, 7]
    cont = signal.SIGCONT  # raising it is harmless; SIGKILL kills the worker running it
    with pytest.raises(LostItems, match=r"1 of 4 items lost .*item 2 \(worker \d+ died: SIGKILL\)"):
        map_items(signal.raise_signal, [cont, cont, signal.SIGKILL, cont], settings)


def test_reproduce_results_do_not_depend_on_workers(tmp_path: Path) -> None:
    from ipcontrol.experiments.reproduce import run_experiment

    one, _ = run_experiment("umbilical", tmp_path / "one", quick=True)
    two, _ = run_experiment("umbilical", tmp_path / "two", quick=True, workers=2)
    assert one == two
    assert [(r["umbilical_n"], r["plant"]) for r in two["rows"]] == [(25.0, "ideal"), (25.0, "contact")]


def test_sigkill_the_whole_sweep_then_resume(tmp_path: Path) -> None:
    """The sweep process itself killed with SIGKILL after its first run: its workers
    finish the run they hold and exit, only complete run folders are left, and
    --resume runs exactly the others."""
    spec = tmp_path / "parent.toml"
    spec.write_text('task = "stand"\ncontroller = "pd"\nduration = 1.0\nseeds = 4\n')
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _sweep_cmd(str(spec), "--workers", "2", "--out", str(out)),
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        _wait_for(out / LOG_FILE, " done ", proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    workers = {int(line.split()[-1]) for line in (out / LOG_FILE).read_text().splitlines() if " start " in line}
    deadline = time.monotonic() + 240
    while any(Path(f"/proc/{pid}").exists() for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(Path(f"/proc/{pid}").exists() for pid in workers), "orphaned workers did not exit"
    visible = [p for p in (out / "runs").iterdir() if not p.name.startswith(".")]
    assert all((p / "summary.json").is_file() and (p / "trace.parquet").is_file() for p in visible)
    done = _folders(out)
    assert 1 <= len(done) <= 3
    resumed = subprocess.run(
        _sweep_cmd(str(spec), "--workers", "2", "--out", str(out), "--resume", "--quiet"),
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert resumed.returncode == 0, resumed.stderr
    log = (out / LOG_FILE).read_text().splitlines()
    second = log[max(i for i, line in enumerate(log) if " sweep: " in line) :]
    assert sorted(line.split()[2] for line in second if " start " in line) == sorted(
        {f"{i:04d}" for i in range(4)} - set(done)
    )
    table = pq.read_table(out / TABLE_FILE).to_pydict()
    assert table["run"] == [f"{i:04d}" for i in range(4)] and table["status"] == ["ok"] * 4
    assert {k: v for k, v in _folders(out).items() if k in done} == done
