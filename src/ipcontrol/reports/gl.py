"""Choosing MuJoCo's OpenGL backend for offscreen rendering.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so this module
imports nothing heavy: the command line calls :func:`configure_gl_backend` before
anything imports MuJoCo.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from collections.abc import MutableMapping

BACKENDS: tuple[tuple[str, str], ...] = (("egl", "EGL"), ("osmesa", "OSMesa"))
"""Offscreen backends tried in order: (``MUJOCO_GL`` value, library looked for)."""


def configure_gl_backend(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Set ``MUJOCO_GL`` for offscreen rendering if it is unset; returns its value.

    Where ``MUJOCO_GL`` is already set it is left alone.  Once ``mujoco`` has been
    imported the choice is made and nothing changes.  On Linux the first backend of
    :data:`BACKENDS` whose library can be found is chosen (``egl``, then ``osmesa``);
    elsewhere MuJoCo's default is kept.
    """
    env = os.environ if environ is None else environ
    if env.get("MUJOCO_GL"):
        return env["MUJOCO_GL"]
    if "mujoco" in sys.modules or not sys.platform.startswith("linux"):
        return None
    for backend, lib in BACKENDS:
        if ctypes.util.find_library(lib):
            env["MUJOCO_GL"] = backend
            return backend
    return None
