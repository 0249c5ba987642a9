"""Exceptions.  Every error the library raises derives from :class:`IPControlError`;
subclasses also inherit the builtin that fits, and their messages name the bad value
and the valid choices."""

from __future__ import annotations

from collections.abc import Iterable


class IPControlError(Exception):
    """Root of all ipcontrol errors."""


class InvalidChoice(IPControlError, ValueError):
    """A name that is not one of the valid choices (task, plant, body, signal, ...)."""

    def __init__(self, kind: str, value: object, choices: Iterable[str]) -> None:
        self.kind = kind
        self.value = value
        self.choices = tuple(choices)
        super().__init__(f"unknown {kind} {value!r}; valid choices: {', '.join(self.choices)}")


class InvalidValue(IPControlError, ValueError):
    """A number or option that is malformed or out of range."""


class SimulationError(IPControlError, RuntimeError):
    """The simulation could not continue (non-finite state, solver failure)."""
