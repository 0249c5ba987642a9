"""Reports of a finished trial: PNG plots (:func:`plot_trial`) and an offscreen video
(:func:`render_video`).  What is plotted is computed in :mod:`ipcontrol.reports.figures`,
apart from the drawing in :mod:`ipcontrol.reports.plots`.

The names below are imported lazily, so that ``import ipcontrol.reports.gl`` (which
must run before MuJoCo is imported) pulls in nothing heavy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ipcontrol.reports.figures import FigureSpec as FigureSpec
    from ipcontrol.reports.figures import trial_figures as trial_figures
    from ipcontrol.reports.gl import configure_gl_backend as configure_gl_backend
    from ipcontrol.reports.plots import plot_trial as plot_trial
    from ipcontrol.reports.video import RenderingError as RenderingError
    from ipcontrol.reports.video import check_rendering as check_rendering
    from ipcontrol.reports.video import render_trial_video as render_trial_video
    from ipcontrol.reports.video import render_video as render_video

_LAZY = {
    "FigureSpec": "figures",
    "trial_figures": "figures",
    "configure_gl_backend": "gl",
    "plot_trial": "plots",
    "RenderingError": "video",
    "check_rendering": "video",
    "render_trial_video": "video",
    "render_video": "video",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"ipcontrol.reports.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'ipcontrol.reports' has no attribute {name!r}")
