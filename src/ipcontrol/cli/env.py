"""The command line's environment: the options before the command, MuJoCo's OpenGL
backend (``MUJOCO_GL``, settled before MuJoCo is imported) and the viewer's display."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from ipcontrol.cli.args import UsageError, _one_line


def command_of(argv: Sequence[str]) -> str | None:
    """The command word of ``argv`` (its first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


RENDERING_COMMANDS: frozenset[str] = frozenset({"view", "render"})
"""Commands that need OpenGL (``run`` needs it only with ``--video``)."""

_TOP_LEVEL_OPTIONS: tuple[str, ...] = ("-h", "--help", "--version")


def _check_leading_options(argv: Sequence[str]) -> None:
    """Options before the command must be ``ipcontrol``'s own (``--versio`` is a typo,
    not a missing command)."""
    import difflib

    for token in argv:
        if not token.startswith("-"):
            return
        if token not in _TOP_LEVEL_OPTIONS:
            close = difflib.get_close_matches(token, _TOP_LEVEL_OPTIONS, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise UsageError(
                f"ipcontrol: error: unrecognized option {token!r}{hint}; before COMMAND only "
                f"{', '.join(_TOP_LEVEL_OPTIONS)} (see 'ipcontrol --help')"
            )


def renders(argv: Sequence[str]) -> bool:
    """Whether the command line asks for OpenGL rendering (:data:`RENDERING_COMMANDS`,
    ``run --video``)."""
    command = command_of(argv)
    return command in RENDERING_COMMANDS or (command == "run" and "--video" in argv)


def _choose_gl_backend(argv: Sequence[str]) -> None:
    """Settle ``MUJOCO_GL`` before MuJoCo is imported.

    A command that renders needs a usable backend: a ``MUJOCO_GL`` MuJoCo cannot load
    is a :class:`UsageError`.  Any other command never renders, so such a value is
    replaced by ``disabled`` in this process and the command runs.  Unset, it is chosen
    for offscreen rendering (:func:`~ipcontrol.reports.gl.configure_gl_backend`), except
    for ``view``, whose window uses GLFW.
    """
    from ipcontrol.reports.gl import configure_gl_backend, gl_backend_problem

    command = command_of(argv)
    problem = None if "mujoco" in sys.modules else gl_backend_problem()
    if problem is not None:
        if renders(argv):
            raise UsageError(
                f"ipcontrol {command}: error: cannot render: {problem}; unset MUJOCO_GL or set it to a "
                "backend this machine has (egl, osmesa, glfw)"
            )
        os.environ["MUJOCO_GL"] = "disabled"
    elif command != "view":
        configure_gl_backend()


def check_display() -> None:
    """Open (and close) a GLFW connection to the display the viewer would use.

    MuJoCo's viewer reports a display it cannot open by writing ``MUJOCO_LOG.TXT`` into
    the working folder and exiting; this check fails first, as a :class:`UsageError`.
    """
    import warnings

    try:
        import glfw
    except Exception as err:  # no GLFW library: the viewer cannot start either
        raise UsageError(f"ipcontrol view: error: cannot open a window: {_one_line(err)}") from None
    with warnings.catch_warnings():  # GLFW reports its failures as warnings
        warnings.simplefilter("ignore")
        ok = glfw.init()
    if not ok:
        where = os.environ.get("WAYLAND_DISPLAY") or os.environ.get("DISPLAY") or ""
        raise UsageError(
            f"ipcontrol view: error: cannot open the display {where!r} (GLFW could not connect to it); run it "
            "in a graphical session, or use 'ipcontrol run --video' for an offscreen rendering"
        )
    glfw.terminate()
