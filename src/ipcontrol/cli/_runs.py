"""Shared pieces of the commands that work on recorded trial folders (``plot``,
``render``, ``compare``, ``view RUN_DIR``): the output-path checks and the swap of a
derived folder into place."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ipcontrol.cli.args import UsageError


def out_path(command: str, text: str | None) -> Path | None:
    """``--out``'s path (None when not given); an empty one is refused."""
    if text is None:
        return None
    if not text.strip():
        raise UsageError(f"ipcontrol {command}: error: --out is empty; give a path or leave --out out")
    return Path(text)


@contextlib.contextmanager
def replaced_folder(dest: Path) -> Iterator[Path]:
    """Yield an empty staging folder next to ``dest``; on success it replaces ``dest``
    whole (the old folder is removed), on an exception ``dest`` is left as it was."""
    from ipcontrol.errors import InvalidValue

    if dest.exists() and not dest.is_dir():
        raise InvalidValue(f"{str(dest)!r} exists and is not a folder")
    parent = dest.parent if str(dest.parent) else Path(".")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InvalidValue(f"{str(parent)!r} is not writable")
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.staging-", dir=parent))
    try:
        yield stage
        if dest.exists():
            trash = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=parent))
            os.rename(dest, trash / dest.name)
            os.rename(stage, dest)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(stage, dest)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def write_errors(where: Path) -> Iterator[None]:
    """Report a failed write (full disk, permissions) as one line naming ``where``."""
    from ipcontrol.errors import InvalidValue

    try:
        yield
    except OSError as err:
        name = f" {err.filename!r}" if getattr(err, "filename", None) else ""
        raise InvalidValue(f"cannot write {str(where)!r}:{name} {err.strerror or err}") from None
