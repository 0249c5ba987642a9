"""``ipcontrol report``: docs/reproduction.md parsed into claims, report.html and
report.md written, and the HTML opened in headless Chromium (Debian's ``chromium``
package; the test fails, it does not skip, where it is missing); ``reproduce --all``."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from ipcontrol import cli
from ipcontrol.errors import InvalidValue
from ipcontrol.experiments import reproduce
from ipcontrol.reports.report import expand_braces, load_report, parse_reproduction

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def _data_rows(text: str) -> list[list[str]]:
    """Every table body row of a markdown text (independently of the parser under test)."""
    rows, in_table = [], False
    for line in text.splitlines():
        if not line.startswith("|"):
            in_table = False
            continue
        if not in_table:
            in_table = True  # the header
            continue
        if set(line.replace("|", "").strip()) <= set("-: "):
            continue
        rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))])
    return rows


# ---------------------------------------------------------------------- parsing
SAMPLE = """# Title

intro

## First ([topic](topic.md))

Prose of the first section.

| thesis | claim | ours | verdict | command |
|---|---|---|---|---|
| §1 | a \\| b | 3 mm, figure [x](figures/base_step_grid.png) | **reproduced** | `ipcontrol reproduce umbilical` |
| §2 | c | d → `bongo_a_ideal.json` | partly | `python -m x --out docs/figures/base_ks_task_sweep{,_delay20ms}.{png,json}` |

## Goals

| goal | ours | verdict | command |
|---|---|---|---|
| fast | 3 µs | not | `python benchmarks/bench_rhc.py` → `rhc.json`, `nothing.json` |
"""


def test_parse_reproduction() -> None:
    sections = parse_reproduction(SAMPLE, ROOT)
    assert [s.title for s in sections] == ["", "First ([topic](topic.md))", "Goals"]
    assert "intro" in sections.pop(0).prose
    first, second = sections[0].claims
    assert (first.thesis, first.claim, first.verdict, first.verdict_class) == (
        "§1",
        "a \\| b",
        "**reproduced**",
        "good",
    )
    assert first.figures == ("base_step_grid.png",) and first.experiments == ("umbilical",)
    assert second.verdict_class == "partial"
    assert second.results == ("bongo_a_ideal.json",)
    # braces expanded; a figure whose name matches a results file named is attached
    assert second.figures == ("base_ks_task_sweep.png", "base_ks_task_sweep_delay20ms.png", "bongo_a_ideal.png")
    goal = sections[1].claims[0]
    assert (goal.thesis, goal.claim, goal.verdict_class) == ("", "fast", "bad")
    assert goal.results == ("rhc.json",)  # files that do not exist are not linked
    assert "Prose of the first section." in "\n".join(sections[0].prose)


def test_parse_errors() -> None:
    with pytest.raises(InvalidValue, match="4 cells in a table of 5 columns"):
        parse_reproduction("## S\n\n| thesis | claim | ours | verdict | command |\n|---|\n| a | b | c | d |\n")
    with pytest.raises(InvalidValue, match="without the column"):
        parse_reproduction("## S\n\n| a | b |\n|---|---|\n| 1 | 2 |\n")


def test_experiments_named() -> None:
    from ipcontrol.reports.report import experiments_named

    text = "`python -m ipcontrol.experiments.bongo c --plant contact`; `ipcontrol reproduce umbilical` and "
    text += "`python -m ipcontrol.experiments.seesaw S2\\|S3`, `python -m ipcontrol.experiments.step_response`"
    assert experiments_named(text) == ("bongo-c", "umbilical", "seesaw-S2", "base-step-response")
    assert experiments_named(text, known=["umbilical", "seesaw-S2"]) == ("umbilical", "seesaw-S2")


def test_expand_braces() -> None:
    assert expand_braces("a{,_b}.{png,json}") == ["a.png", "a.json", "a_b.png", "a_b.json"]
    assert expand_braces("plain.png") == ["plain.png"]


def test_every_row_of_the_doc_is_a_claim() -> None:
    text = (ROOT / "docs" / "reproduction.md").read_text(encoding="utf-8")
    rows = _data_rows(text)
    report = load_report(ROOT)
    assert len(report.claims) == len(rows) > 40
    assert [c.verdict for c in report.claims] == [r[-2] for r in rows]
    figures = {p.name for p in (ROOT / "docs" / "figures").glob("*.png")}
    assert set(report.figures) | set(report.unreferenced) == figures  # every committed figure is shown
    assert report.figures  # and rows name some


# ---------------------------------------------------------------------- the report in Chromium
def chromium() -> str:
    """The headless browser: $IPCONTROL_CHROMIUM, else the first of CHROMIUM_NAMES on PATH."""
    given = os.environ.get("IPCONTROL_CHROMIUM")
    found = given or next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)
    if not found:
        pytest.fail(
            "headless Chromium not found: install Debian's chromium package (apt-get install -y chromium) "
            "or set IPCONTROL_CHROMIUM to a Chromium/Chrome executable; the report test needs a browser",
            pytrace=False,
        )
    return found


def dump_dom(html_file: Path) -> str:
    """The DOM of ``html_file`` after its load event, as headless Chromium sees it."""
    cmd = [
        chromium(),
        "--headless",
        "--no-sandbox",  # as root (containers, CI) Chromium refuses to start with its sandbox
        "--disable-gpu",
        "--no-first-run",
        "--allow-file-access-from-files",
        f"--user-data-dir={html_file.parent / '.chromium-profile'}",
        "--virtual-time-budget=10000",
        "--dump-dom",
        html_file.resolve().as_uri(),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    shutil.rmtree(html_file.parent / ".chromium-profile", ignore_errors=True)
    return done.stdout


class DomSummary(HTMLParser):
    """Images with their load state, claim rows with their text, the body's attributes."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.body: dict[str, str | None] = {}
        self.rows: list[str] = []
        self._row: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.images.append(a)
        elif tag == "body":
            self.body = a
        elif tag == "tr" and a.get("class") == "claim":
            self._row = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "tr" and self._row is not None:
            self.rows.append(" ".join("".join(self._row).split()))
            self._row = None

    def handle_data(self, data: str) -> None:
        if self._row is not None:
            self._row.append(data)


def _plain(cell: str) -> str:
    """A markdown cell as the browser shows its text."""
    cell = re.sub(r"\[([^\]]+)\]\([^)]+\)", r"\1", cell).replace("`", "").replace("**", "").replace("\\|", "|")
    return " ".join(cell.split())


def test_report_opens_in_headless_chromium(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report"
    assert cli.main(["report", "--out", str(out), "--root", str(ROOT), "--runs", str(tmp_path / "runs")]) == 0
    assert "claims" in capsys.readouterr().out
    assert (out / "report.md").is_file()
    pngs = sorted(p.name for p in (out / "figures").iterdir())
    assert pngs == sorted(p.name for p in (ROOT / "docs" / "figures").glob("*.png"))

    dom = DomSummary()
    dom.feed(dump_dom(out / "report.html"))
    assert dom.body.get("data-figures") == f"{len(pngs)}/{len(pngs)}", dom.body
    assert sorted(str(i["src"]).removeprefix("figures/") for i in dom.images) == pngs  # each once
    assert all(i.get("data-state") == "loaded" for i in dom.images)
    rows = _data_rows((ROOT / "docs" / "reproduction.md").read_text(encoding="utf-8"))
    assert len(dom.rows) == len(rows)
    for shown, row in zip(dom.rows, rows, strict=True):
        for cell in row:
            assert _plain(cell) in shown, (cell, shown)

    # the check can fail: a missing figure is reported as broken
    (out / "figures" / pngs[0]).unlink()
    broken = DomSummary()
    broken.feed(dump_dom(out / "report.html"))
    assert broken.body.get("data-figures") == f"{len(pngs) - 1}/{len(pngs)}"
    assert [i["src"] for i in broken.images if i.get("data-state") == "broken"] == [f"figures/{pngs[0]}"]


def test_report_links_the_run_folders(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "umbilical").mkdir(parents=True)
    (runs / "bongo-a").mkdir(parents=True)  # cited as `python -m ipcontrol.experiments.bongo a`
    out = tmp_path / "r"
    assert cli.main(["report", "--out", str(out), "--root", str(ROOT), "--runs", str(runs)]) == 0
    text = (out / "report.html").read_text(encoding="utf-8")
    assert 'href="../runs/umbilical/">run folder umbilical</a>' in text
    assert 'href="../runs/bongo-a/">run folder bongo-a</a>' in text
    assert "run folder pd-balance" not in text  # not there: not linked
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "[run folder umbilical](../runs/umbilical/)" in md
    for target in re.findall(r"\]\(([^)#]+)", md):
        assert (out / target).exists(), target  # every link of report.md resolves


def test_report_figures_from_runs(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "base-step-response").mkdir(parents=True)
    regenerated = runs / "base-step-response" / "base_step_grid.png"
    regenerated.write_bytes(b"\x89PNG regenerated")
    (runs / "base-step-response" / "results.json").write_text('{"quick": true}')
    committed = (ROOT / "docs" / "figures" / "base_step_grid.png").read_bytes()
    out, plain = tmp_path / "with", tmp_path / "without"
    base = ["report", "--root", str(ROOT), "--runs", str(runs)]
    assert cli.main([*base, "--out", str(out), "--figures-from-runs"]) == 0
    assert cli.main([*base, "--out", str(plain)]) == 0
    assert (out / "figures" / "base_step_grid.png").read_bytes() == b"\x89PNG regenerated"
    assert (plain / "figures" / "base_step_grid.png").read_bytes() == committed
    text = (out / "report.html").read_text(encoding="utf-8")
    assert "base_step_grid.png (from base-step-response/, regenerated)" in text
    assert 'href="../runs/base-step-response/">base-step-response/</a> (quick)' in text


def test_report_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    for argv, expected in (
        (["report", "--out", str(tmp_path / "full")], "not empty"),
        (["report", "--root", str(tmp_path), "--out", str(tmp_path / "r")], "no docs/reproduction.md there"),
        (["report", "--out", ""], "--out is empty"),
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expected in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]
    assert (tmp_path / "full" / "x").read_text() == "keep"


# ---------------------------------------------------------------------- reproduce --all
def test_reproduce_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    ran: list[tuple[str, bool]] = []

    def fake(name: str) -> Any:
        def run(out_dir: Path, quick: bool) -> tuple[dict[str, Any], str]:
            ran.append((name, quick))
            (out_dir / "figure.png").write_bytes(b"png")
            return {"value": len(name)}, f"table of {name}"

        return run

    registry = {n: reproduce.Experiment(n, "§0", "a fake", fake(n)) for n in ("alpha", "beta")}
    monkeypatch.setattr(reproduce, "_REGISTRY", registry)
    monkeypatch.setattr(reproduce, "EXPERIMENT_MODULES", ())
    out = tmp_path / "all"
    assert cli.main(["reproduce", "--all", "--quick", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert ran == [("alpha", True), ("beta", True)]
    assert "table of alpha" in captured.out and "[2/2] beta" in captured.err
    for name in ("alpha", "beta"):
        assert sorted(p.name for p in (out / name).iterdir()) == ["figure.png", "results.json"]

    # every folder is checked before anything runs
    ran.clear()
    (out / "alpha" / "results.json").unlink()
    assert cli.main(["reproduce", "--all", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err and ran == []
    assert cli.main(["reproduce", "alpha", "--all"]) == 2
    assert "not both" in capsys.readouterr().err
