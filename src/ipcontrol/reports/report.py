"""One report of the committed results: ``report.html`` and ``report.md``.

The source is ``docs/reproduction.md``, the table of every thesis claim beside our
number, its verdict and the command that regenerates it (:func:`parse_reproduction`
reads its sections and tables; it is the one place the claims are written).  Each
row's figures (``docs/figures/*.png`` it names, or whose name matches a results file
it names) are copied next to the report and shown under their section; the
``benchmarks/results/*.json`` files a row names and, where an ``ipcontrol reproduce
NAME`` folder exists (``runs/reproduce/NAME``), the run folder are linked.  Figures no
row names are shown at the end.  The HTML checks itself when opened: each ``<img>``
gets ``data-state="loaded"`` or ``"broken"`` and ``<body data-figures="ok/total">``
(the tests read these through headless Chromium).
"""

from __future__ import annotations

import html
import itertools
import os
import re
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ipcontrol.errors import InvalidValue

REPRODUCTION = Path("docs") / "reproduction.md"
"""The source of the claims, relative to the repository root."""
FIGURES = Path("docs") / "figures"
"""Committed figures, relative to the repository root."""
RESULTS = Path("benchmarks") / "results"
"""Committed results, relative to the repository root."""
VERDICTS: tuple[tuple[str, str], ...] = (
    ("reproduced", "good"),
    ("met", "good"),
    ("partly", "partial"),
    ("not", "bad"),
)
"""Leading word of a verdict → its CSS class (anything else: ``other``)."""


@dataclass(frozen=True)
class Claim:
    """One row of a table of ``docs/reproduction.md``."""

    section: str
    thesis: str  # the thesis's section or figure ("" for the library's own goals)
    claim: str
    ours: str
    verdict: str
    command: str
    figures: tuple[str, ...] = ()  # file names under docs/figures
    results: tuple[str, ...] = ()  # file names under benchmarks/results
    experiments: tuple[str, ...] = ()  # `ipcontrol reproduce NAME` names

    @property
    def verdict_class(self) -> str:
        word = self.verdict.strip("* ").lower()
        return next((cls for key, cls in VERDICTS if word.startswith(key)), "other")


@dataclass
class Section:
    """A ``##`` section: its title, its prose (markdown) and its rows."""

    title: str
    prose: list[str] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)


# ---------------------------------------------------------------------- parsing
def _cells(line: str) -> list[str]:
    """The cells of a markdown table row (``\\|`` inside a cell is a literal bar)."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    parts = re.split(r"(?<!\\)\|", body)
    return [p.strip() for p in parts]


def _is_separator(line: str) -> bool:
    return bool(re.fullmatch(r"\|?(\s*:?-{3,}:?\s*\|)+\s*:?-*:?\s*\|?", line.strip()))


def expand_braces(pattern: str) -> list[str]:
    """Shell-style brace expansion: ``a{,_b}.{png,json}`` → ``a.png, a.json, a_b.png, a_b.json``."""
    parts = re.split(r"(\{[^{}]*\})", pattern)
    choices = [p[1:-1].split(",") if p.startswith("{") and p.endswith("}") else [p] for p in parts]
    return ["".join(c) for c in itertools.product(*choices)]


def _referenced(text: str, folder: Path, suffix: str) -> list[str]:
    """Names of existing files in ``folder`` with ``suffix`` that ``text`` names
    (plain, with a path in front, with braces or a ``*``)."""
    names: list[str] = []
    for token in re.findall(r"[\w\-{},*<>.]*\.(?:\{[^{}]*\}|\w+)", text):
        for name in expand_braces(token.split("/")[-1]):
            if not name.endswith(suffix) or "<" in name:
                continue
            matches = sorted(p.name for p in folder.glob(name)) if "*" in name else [name]
            names += [m for m in matches if (folder / m).is_file() and m not in names]
    return names


EXPERIMENT_COMMANDS: tuple[tuple[str, str], ...] = (
    (r"ipcontrol reproduce ([a-zA-Z0-9][\w-]*)", r"\1"),
    (r"python -m ipcontrol\.experiments\.(bongo|seesaw) ([a-zA-Z0-9]\w*)", r"\1-\2"),
    (r"python -m ipcontrol\.experiments\.step_response\b", "base-step-response"),
)
"""(pattern, experiment name) pairs: the commands of a row that name an ``ipcontrol
reproduce`` experiment (``python -m ipcontrol.experiments.bongo a`` is ``bongo-a``)."""


def experiments_named(text: str, known: Sequence[str] | None = None) -> tuple[str, ...]:
    """The ``reproduce`` experiments the commands in ``text`` run (only ``known`` ones
    where given), in order of appearance."""
    found: list[tuple[int, str]] = []
    for pattern, name in EXPERIMENT_COMMANDS:
        found += [(m.start(), m.expand(name)) for m in re.finditer(pattern, text)]
    names = [n for _, n in sorted(found) if known is None or n in known]
    return tuple(dict.fromkeys(names))


def parse_reproduction(text: str, root: Path | None = None, known: Sequence[str] | None = None) -> list[Section]:
    """The sections and table rows of ``docs/reproduction.md``'s text.

    A table's columns are found by their header (``thesis`` or ``goal``, ``claim``,
    ``ours``, ``verdict``, ``command``); with ``root`` (the repository) each row's
    figures, results files and ``reproduce`` names (:func:`experiments_named`, only
    ``known`` ones where given) are collected from its cells.

    Raises:
        InvalidValue: a table without the ``ours``, ``verdict`` or ``command`` column, or a
            row with a different number of cells than its header.
    """
    current = Section("")  # the prose above the first section
    sections: list[Section] = [current]
    header: list[str] | None = None
    lines = text.splitlines()
    for n, line in enumerate(lines, 1):
        if line.startswith("## "):
            current = Section(line[3:].strip())
            sections.append(current)
            header = None
            continue
        if not line.strip().startswith("|"):
            header = None
            if not line.startswith("# "):
                current.prose.append(line)
            continue
        if header is None:
            header = [c.lower() for c in _cells(line)]
            missing = [c for c in ("ours", "verdict", "command") if c not in header]
            if missing:
                raise InvalidValue(f"{REPRODUCTION}:{n}: a table without the column(s) {', '.join(missing)}")
            continue
        if _is_separator(line):
            continue
        cells = _cells(line)
        if len(cells) != len(header):
            raise InvalidValue(f"{REPRODUCTION}:{n}: {len(cells)} cells in a table of {len(header)} columns")
        row = dict(zip(header, cells, strict=True))
        joined = " ".join(cells)
        figures: list[str] = []
        results: list[str] = []
        if root is not None:
            figures = _referenced(joined, root / FIGURES, ".png")
            results = _referenced(joined, root / RESULTS, ".json")
            figures += [
                f"{Path(r).stem}.png"
                for r in results
                if (root / FIGURES / f"{Path(r).stem}.png").is_file() and f"{Path(r).stem}.png" not in figures
            ]
        experiments = experiments_named(joined, known)
        current.claims.append(
            Claim(
                section=current.title,
                thesis=row.get("thesis", ""),
                claim=row.get("claim", row.get("goal", "")),
                ours=row["ours"],
                verdict=row["verdict"],
                command=row["command"],
                figures=tuple(figures),
                results=tuple(results),
                experiments=experiments,
            )
        )
    return [s for s in sections if s.claims or any(p.strip() for p in s.prose)]


def find_root(start: Path | None = None) -> Path:
    """The repository root: the first of ``start`` (default: the current folder) and
    its parents holding ``docs/reproduction.md``, else the source checkout this
    package lives in.

    Raises:
        InvalidValue: none found.
    """
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents, *Path(__file__).resolve().parents):
        if (folder / REPRODUCTION).is_file():
            return folder
    raise InvalidValue(f"cannot find {REPRODUCTION}: run from the repository or give --root")


# ---------------------------------------------------------------------- markdown → HTML
_INLINE = re.compile(r"`([^`]+)`|\*\*([^*]+)\*\*|\[([^\]]+)\]\(([^)\s]+)\)")


def inline_html(text: str, link: Callable[[str], str]) -> str:
    """One cell or paragraph of markdown (code, bold, links; the rest escaped) as HTML;
    ``link`` maps a link target of ``docs/`` onto the report's href."""
    out = []
    pos = 0
    for m in _INLINE.finditer(text):
        out.append(html.escape(text[pos : m.start()].replace("\\|", "|")))
        code, bold, label, target = m.groups()
        if code is not None:
            out.append(f"<code>{html.escape(code.replace(chr(92) + '|', '|'))}</code>")
        elif bold is not None:
            out.append(f"<strong>{html.escape(bold)}</strong>")
        else:
            out.append(f'<a href="{html.escape(link(target))}">{html.escape(label)}</a>')
        pos = m.end()
    out.append(html.escape(text[pos:].replace("\\|", "|")))
    return "".join(out)


def _rel(target: Path, out_dir: Path) -> str:
    return Path(os.path.relpath(target.resolve(), out_dir.resolve())).as_posix()


@dataclass(frozen=True)
class Report:
    """A built report: its sections and the figures it shows (file names under ``figures/``)."""

    sections: tuple[Section, ...]
    figures: tuple[str, ...]
    unreferenced: tuple[str, ...]

    @property
    def claims(self) -> list[Claim]:
        return [c for s in self.sections for c in s.claims]


def load_report(root: Path, known: Sequence[str] | None = None) -> Report:
    """Parse the repository's ``docs/reproduction.md`` and collect its figures
    (``known``: the ``reproduce`` experiment names rows may cite).

    Raises:
        InvalidValue: the file cannot be read or parsed.
    """
    path = root / REPRODUCTION
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InvalidValue(f"cannot read {str(path)!r}: {err.strerror or err}") from None
    sections = tuple(parse_reproduction(text, root, known))
    shown: list[str] = []
    for s in sections:
        for c in s.claims:
            shown += [f for f in c.figures if f not in shown]
    every = sorted(p.name for p in (root / FIGURES).glob("*.png")) if (root / FIGURES).is_dir() else []
    return Report(sections, tuple(shown), tuple(f for f in every if f not in shown))


CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em; color: #222; }
table { border-collapse: collapse; width: 100%; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.35em 0.5em; vertical-align: top; text-align: left; }
th { background: #f2f2f2; }
td.verdict { font-weight: 600; white-space: nowrap; }
td.verdict.good { background: #e3f4e3; } td.verdict.partial { background: #fff4d6; }
td.verdict.bad { background: #fbe3e3; } td.verdict.other { background: #eee; }
code { font-size: 0.92em; background: #f6f6f6; padding: 0 0.2em; }
figure { display: inline-block; margin: 0.5em; max-width: 46%; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
img.broken { outline: 3px solid red; min-width: 200px; min-height: 50px; }
.links { font-size: 0.85em; }
#figure-check { font-weight: 600; }
"""

CHECK_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images), ok = 0;
  imgs.forEach(function (img) {
    var good = img.complete && img.naturalWidth > 0;
    img.setAttribute("data-state", good ? "loaded" : "broken");
    if (good) { ok += 1; } else { img.classList.add("broken"); }
  });
  document.body.setAttribute("data-figures", ok + "/" + imgs.length);
  var note = document.getElementById("figure-check");
  if (note) {
    note.textContent = ok === imgs.length ? "all " + imgs.length + " figures loaded"
      : (imgs.length - ok) + " of " + imgs.length + " figures did not load";
  }
});
"""


def _run_state(folder: Path) -> str:
    """How complete a ``reproduce`` folder is: ``(no results.json)``, ``(quick)`` or ``""``."""
    import json

    results = folder / "results.json"
    if not results.is_file():
        return "(no results.json)"
    try:
        quick = bool(json.loads(results.read_text(encoding="utf-8")).get("quick"))
    except (OSError, ValueError, AttributeError):
        return "(unreadable results.json)"
    return "(quick)" if quick else ""


def write_report(
    report: Report,
    root: Path,
    out_dir: Path,
    *,
    runs_dir: Path | None = None,
    final_dir: Path | None = None,
    experiments: Sequence[tuple[str, str, str]] = (),
    figures_from_runs: bool = False,
) -> list[Path]:
    """Write ``report.html``, ``report.md`` and ``figures/*.png`` into ``out_dir``.

    Links are relative to ``final_dir`` (where ``out_dir``'s files end up; default
    ``out_dir`` itself).  ``runs_dir`` holds ``ipcontrol reproduce`` folders
    (``runs_dir/NAME``), linked from the rows that cite them and from the closing
    list of ``experiments`` (``(name, thesis, description)``) where they exist.  With
    ``figures_from_runs`` a figure of the same name in a run folder
    (``runs_dir/NAME/<figure>.png``, the newest where several) is shown instead of the
    committed one, and its caption says which folder it came from.
    """
    final = final_dir or out_dir
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    captions: dict[str, str] = {}
    for name in (*report.figures, *report.unreferenced):
        source = root / FIGURES / name
        captions[name] = name
        if figures_from_runs and runs_dir is not None and runs_dir.is_dir():
            found = sorted(runs_dir.glob(f"*/{name}"), key=lambda q: q.stat().st_mtime)
            if found:
                source = found[-1]
                captions[name] = f"{name} (from {source.parent.name}/, regenerated)"
        shutil.copy2(source, fig_dir / name)

    def figure_html(name: str) -> str:
        n = html.escape(name)
        return (
            f'<figure><img src="figures/{n}" alt="{n}"><figcaption>{html.escape(captions[name])}</figcaption></figure>'
        )

    def doc_link(target: str) -> str:
        if re.match(r"^[a-z]+://", target) or target.startswith("#"):
            return target
        path, _, anchor = target.partition("#")
        href = _rel(root / "docs" / path, final)
        return href + (f"#{anchor}" if anchor else "")

    def row_links(c: Claim) -> list[tuple[str, str]]:
        links = [(f"results/{r}", _rel(root / RESULTS / r, final)) for r in c.results]
        for name in c.experiments:
            folder = (runs_dir / name) if runs_dir is not None else None
            if folder is not None and folder.is_dir():
                links.append((f"run folder {name}", _rel(folder, final) + "/"))
        return links

    n_claims = len(report.claims)
    counts: dict[str, int] = {}
    for c in report.claims:
        counts[c.verdict_class] = counts.get(c.verdict_class, 0) + 1
    h: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>ipcontrol: reproduction report</title>',
        f"<style>{CSS}</style><script>{CHECK_SCRIPT}</script></head><body>",
        "<h1>ipcontrol: the thesis's results beside ours</h1>",
        f"<p>{n_claims} claims: {counts.get('good', 0)} reproduced or met, {counts.get('partial', 0)} partly, "
        f"{counts.get('bad', 0)} not, {counts.get('other', 0)} other; {len(report.figures) + len(report.unreferenced)} "
        f'figures (<span id="figure-check">figures not checked yet</span>). Source: '
        f'<a href="{html.escape(_rel(root / REPRODUCTION, final))}">docs/reproduction.md</a>.</p>',
    ]
    md: list[str] = [
        "# ipcontrol: the thesis's results beside ours",
        "",
        f"{n_claims} claims: {counts.get('good', 0)} reproduced or met, {counts.get('partial', 0)} partly, "
        f"{counts.get('bad', 0)} not, {counts.get('other', 0)} other. Source: "
        f"[docs/reproduction.md]({_rel(root / REPRODUCTION, final)}).",
    ]

    def md_cell(text: str) -> str:
        return re.sub(r"\]\(([^)\s]+)\)", lambda m: f"]({doc_link(m.group(1))})", text)

    for s_index, section in enumerate(report.sections):
        if section.title:
            h.append(f'<h2 id="s{s_index}">{inline_html(section.title, doc_link)}</h2>')
            md += ["", f"## {md_cell(section.title)}"]
        prose = "\n".join(section.prose).strip()
        for para in [p for p in prose.split("\n\n") if p.strip()]:
            h.append(f"<p>{inline_html(' '.join(para.split()), doc_link)}</p>")
            md += ["", md_cell(" ".join(para.split()))]
        if not section.claims:
            continue
        has_thesis = any(c.thesis for c in section.claims)
        cols = (["thesis"] if has_thesis else []) + ["claim", "ours", "verdict", "command", "figures and results"]
        h.append("<table><thead><tr>" + "".join(f"<th>{c}</th>" for c in cols) + "</tr></thead><tbody>")
        md += ["", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for c in section.claims:
            links = row_links(c)
            figs = [(f"figure {f}", f"figures/{f}") for f in c.figures]
            cells_h = ([inline_html(c.thesis, doc_link)] if has_thesis else []) + [
                inline_html(c.claim, doc_link),
                inline_html(c.ours, doc_link),
            ]
            h.append(
                '<tr class="claim">'
                + "".join(f"<td>{x}</td>" for x in cells_h)
                + f'<td class="verdict {c.verdict_class}">{inline_html(c.verdict, doc_link)}</td>'
                + f"<td>{inline_html(c.command, doc_link)}</td>"
                + '<td class="links">'
                + "<br>".join(f'<a href="{html.escape(href)}">{html.escape(text)}</a>' for text, href in figs + links)
                + "</td></tr>"
            )
            cells_m = ([c.thesis] if has_thesis else []) + [c.claim, c.ours, c.verdict, c.command]
            extra = "<br>".join(f"[{text}]({href})" for text, href in figs + links)
            md.append("| " + " | ".join(md_cell(x) for x in cells_m) + f" | {extra} |")
        h.append("</tbody></table>")
        shown = list(dict.fromkeys(f for c in section.claims for f in c.figures))
        for f in shown:
            h.append(figure_html(f))
            md += ["", f"![{captions[f]}](figures/{f})"]
    if report.unreferenced:
        h.append('<h2 id="other-figures">Other committed figures</h2>')
        md += ["", "## Other committed figures"]
        for f in report.unreferenced:
            h.append(figure_html(f))
            md += ["", f"![{captions[f]}](figures/{f})"]
    if experiments:
        h.append('<h2 id="regenerate">Regenerating the results</h2>')
        h.append(
            "<p><code>ipcontrol reproduce --all</code> runs every experiment below into "
            "<code>runs/reproduce/NAME</code>; each row's command regenerates its number.</p>"
        )
        h.append(
            "<table><thead><tr><th>experiment</th><th>thesis</th><th>what</th><th>command</th>"
            "<th>run folder</th></tr></thead><tbody>"
        )
        md += [
            "",
            "## Regenerating the results",
            "",
            "`ipcontrol reproduce --all` runs every experiment below into `runs/reproduce/NAME`; "
            "each row's command regenerates its number.",
            "",
            "| experiment | thesis | what | command | run folder |",
            "|---|---|---|---|---|",
        ]
        for name, thesis, description in experiments:
            folder = runs_dir / name if runs_dir is not None else None
            run_h = run_m = "—"
            if folder is not None and folder.is_dir():
                href = _rel(folder, final) + "/"
                state = _run_state(folder)
                run_h = f'<a href="{html.escape(href)}">{html.escape(name)}/</a> {html.escape(state)}'
                run_m = f"[{name}/]({href}) {state}"
            h.append(
                f'<tr class="experiment"><td>{html.escape(name)}</td><td>{html.escape(thesis)}</td>'
                f"<td>{html.escape(description)}</td><td><code>ipcontrol reproduce {html.escape(name)}</code></td>"
                f"<td>{run_h}</td></tr>"
            )
            md.append(f"| {name} | {thesis} | {description} | `ipcontrol reproduce {name}` | {run_m} |")
        h.append("</tbody></table>")
    h.append("</body></html>")
    html_path, md_path = out_dir / "report.html", out_dir / "report.md"
    html_path.write_text("\n".join(h) + "\n", encoding="utf-8")
    md_path.write_text("\n".join(md) + "\n", encoding="utf-8")
    return [html_path, md_path, *sorted(fig_dir.iterdir())]
