"""The code examples in docs/models.md run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "models.md"


def _snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)


def test_doc_has_examples() -> None:
    assert _snippets(), f"no ```python blocks in {DOC}"


@pytest.mark.parametrize("index", range(len(_snippets())))
def test_doc_example_runs(index: int) -> None:
    code = _snippets()[index]
    exec(compile(code, f"{DOC.name}[{index}]", "exec"), {"__name__": "__doc_example__"})
