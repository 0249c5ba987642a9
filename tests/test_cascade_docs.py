"""The worked examples of docs/cascade.md run as written."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "cascade.md"


def _examples() -> list[str]:
    text = DOC.read_text()
    section = text[text.index("## A worked two-level cascade") : text.index("## The bongo-board controller")]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


@pytest.mark.slow
def test_the_two_and_three_level_examples_run_and_print_what_they_say() -> None:
    blocks = _examples()
    assert len(blocks) == 2
    ns: dict[str, object] = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], "docs/cascade.md (two-level)", "exec"), ns)
    events = ns["events"]
    assert [(e.level, e.event) for e in events] == [(1, "build")]  # type: ignore[attr-defined]
    assert ns["tau"].shape == (34,)  # type: ignore[attr-defined]
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[1], "docs/cascade.md (three-level)", "exec"), ns)
    three = ns["three"]
    assert [lv.name for lv in three.levels] == ["base", "damper", "task"]  # type: ignore[attr-defined]
    assert three.models[1] is None and three.models[2] is not None  # type: ignore[attr-defined]
    printed = out.getvalue().strip().splitlines()[-1]
    claimed = re.search(r"# the rocking pair: ([0-9.]+) -> ([0-9.]+)", blocks[1])
    assert claimed is not None
    assert claimed.group(2) in printed  # the damped modulus the comment names is what it prints
