"""A spy on ``daqp.solve`` that records the starting ``sense`` of every call."""

from __future__ import annotations

import numpy as np
import pytest


def spy_daqp_senses(monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """Patch ``daqp.solve`` to record a copy of its ``sense`` argument (the sixth) on
    each call, then solve as usual; returns the list the calls append to."""
    import daqp

    senses: list[np.ndarray] = []
    solve = daqp.solve

    def spy(*args: object, **kw: object) -> object:
        senses.append(np.array(args[5]))
        return solve(*args, **kw)

    monkeypatch.setattr(daqp, "solve", spy)
    return senses
