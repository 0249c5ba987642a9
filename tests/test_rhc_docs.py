"""The code examples in docs/rhc.md run."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "rhc.md"


def test_rhc_doc_examples_run() -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert blocks, "docs/rhc.md has no python examples"
    for block in blocks:
        exec(compile(block, str(DOC), "exec"), {})
