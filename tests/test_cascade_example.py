"""The stand CoM-shift example at the end of docs/cascade.md runs as written, through the
public API: a trial that makes and holds the 3 cm shift, and a base gain change that
rebuilds the model above the base level."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from ipcontrol.options import override
from ipcontrol.policies.base_pose import BasePolicyOptions
from ipcontrol.world.world import World

DOC = Path(__file__).resolve().parents[1] / "docs" / "cascade.md"
HEADING = "## Worked example: a CoM shift on stand"
SHIFT_M = 0.03
TOLERANCE_M = 1e-4  # the doc's "within 0.1 mm" (measured: 0.08 mm over 1.5-3 s)


def _blocks() -> list[str]:
    text = DOC.read_text()
    start = text.index(HEADING)
    nxt = text.find("\n## ", start + len(HEADING))
    section = text[start : nxt if nxt >= 0 else len(text)]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


@pytest.fixture(scope="module")
def example() -> dict[str, Any]:
    """The definitions block, executed."""
    blocks = _blocks()
    assert len(blocks) == 2, "the section has the definitions and the trial"
    ns: dict[str, Any] = {"__name__": "docs_cascade_example"}
    exec(compile(blocks[0], f"{DOC.name} (definitions)", "exec"), ns)
    return ns


def test_the_example_is_short_and_uses_the_public_api_only() -> None:
    code = "".join(_blocks())
    lines = [ln for ln in code.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) <= 60
    imports = re.findall(r"^(?:from|import) (\S+)", code, flags=re.M)
    assert all(not part.startswith("_") for mod in imports for part in mod.split("."))
    assert "_FACTORIES" not in code and "registry" not in code


def test_the_example_trial_makes_and_holds_the_shift(example: dict[str, Any]) -> None:
    ns = dict(example)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_blocks()[1], f"{DOC.name} (trial)", "exec"), ns)
    result = ns["result"]
    assert result.summary["failure"] is None
    t = result.trace["time"]
    shift = result.trace["com.x"] - result.trace["com.x"][0]
    assert t[-1] == pytest.approx(3.0)
    held = shift[t >= 1.5]
    assert np.max(np.abs(held - SHIFT_M)) < TOLERANCE_M
    assert "ctrl.com_x" in result.trace and "ctrl.command" in result.trace
    assert re.match(r"CoM shift after 3 s: 30\.\d\d mm", out.getvalue().strip())


def _stiffer(options: BasePolicyOptions) -> BasePolicyOptions:
    """``options`` with the base stiffness Kp doubled."""
    return override(options, "gains.Kp", 2 * options.gains.Kp)


def test_a_base_gain_change_rebuilds_the_model_above(example: dict[str, Any]) -> None:
    """Level 0 has no model; the model above it (level 1's) is rebuilt when the base
    gains change and is a cache hit when they do not."""
    world = World.load("stand", "ideal")
    controller = example["CoMShift"](SimpleNamespace(world=world, model_world=world.instance()))
    cascade = controller.cascade
    assert cascade.models[0] is None
    first = cascade.models[1]
    assert [(b.level, b.event) for b in cascade.builds] == [(1, "build")]
    assert first.features == ("com.x", "com.x_rate")
    steady = cascade.top.steady
    assert steady.x[0] == pytest.approx(first.x_hat_ref[0] + SHIFT_M, abs=1e-12)
    assert steady.u[0] == pytest.approx(SHIFT_M, rel=0.02)  # the loop beneath follows its command

    same = cascade.replace(0, example["base_level"]())
    assert [(e.level, e.event, e.key) for e in same] == [(1, "hit", first.fingerprint)]
    assert cascade.models[1] is first

    stiffer = _stiffer(BasePolicyOptions())
    events = cascade.replace(0, example["base_level"](stiffer))
    rebuilt = cascade.models[1]
    assert [(e.level, e.event) for e in events] == [(1, "build")]
    assert events[0].key == rebuilt.fingerprint != first.fingerprint
    assert rebuilt.system_fingerprint != first.system_fingerprint  # a new closed loop beneath
    assert not np.array_equal(rebuilt.A, first.A)
    assert cascade.top.model is rebuilt and cascade.base.options == stiffer
