"""Choosing MuJoCo's OpenGL backend for offscreen rendering.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so this module
imports nothing heavy: the command line calls :func:`configure_gl_backend` before
anything imports MuJoCo.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from collections.abc import Mapping, MutableMapping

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


_DISABLED: tuple[str, ...] = ("disable", "disabled", "off", "false", "0")
_VALID: dict[str, tuple[str, ...]] = {
    "linux": ("glfw", "glx", "egl", "osmesa"),
    "win32": ("glfw", "wgl"),
    "darwin": ("glfw", "cgl"),
}


def gl_backend_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """Why ``import mujoco`` would fail with this ``MUJOCO_GL``, or None when it would not.

    MuJoCo reads ``MUJOCO_GL`` when it is imported and raises there for a value it does
    not know; its ``egl`` and ``osmesa`` backends also fail at import when PyOpenGL
    cannot load their library (``libEGL``, ``libOSMesa``).  This mirrors those checks
    without importing anything heavy.
    """
    env = os.environ if environ is None else environ
    raw = env.get("MUJOCO_GL", "")
    value = raw.lower().strip()
    if not value or value in _DISABLED or value in ("enable", "enabled", "on", "true", "1"):
        return None
    platform = "linux" if sys.platform.startswith("linux") else sys.platform
    valid = _VALID.get(platform, ("glfw",))
    if value not in valid:
        return f"MUJOCO_GL={raw!r} is not an OpenGL backend MuJoCo knows (valid here: {', '.join(valid)}, disabled)"
    libraries = dict(BACKENDS)
    if platform == "linux" and value in libraries:
        pyopengl = env.get("PYOPENGL_PLATFORM", "").lower().strip()
        if pyopengl in ("", value) and not ctypes.util.find_library(libraries[value]):
            return f"MUJOCO_GL={raw!r} needs the {libraries[value]} library, which is not installed"
    return None
