"""The command line's building blocks: exit statuses, the one-line usage error and
the parsers of the option values (``--push``, ``--hold``, ``--delay``, ...)."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from ipcontrol.sim.config import Fault, Hold, Push

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

GAIN_SCALE_RANGE: tuple[float, float] = (0.01, 100.0)
"""The factors ``--gain-scale`` accepts (Fig. 6.5 spans a few times either way)."""


class UsageError(Exception):
    """Bad command line input: reported as one line on stderr, exit status 2."""


_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)
"""What argparse takes for a negative number (a value), not an option: ``-1e3``, ``-inf``."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports an error as one line (raised, not printed + exit) and
    reads ``-1e3`` and ``-inf`` as numbers, not as options."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message} (see '{self.prog} --help')")


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------- option types
def _number(what: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None

    parse.__name__ = what
    return parse


def _seed(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _push(text: str) -> Push:
    from ipcontrol.sim.config import PUSH_AXES, Push

    parts = text.split(":")
    if not 4 <= len(parts) <= 6 or not parts[0].strip():
        raise argparse.ArgumentTypeError(
            f"expected TARGET:FORCE_N:START_S:DURATION_S[:AXIS[:OFFSET_M]] (e.g. roller:50:2:0.2), got {text!r}"
        )
    values = []
    for label, part in zip(("FORCE_N", "START_S", "DURATION_S"), parts[1:4], strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label} in {text!r} is not a number: {part!r}") from None
    axis = parts[4].strip() if len(parts) > 4 else "x"
    if axis not in PUSH_AXES:
        raise argparse.ArgumentTypeError(f"AXIS in {text!r} must be one of {', '.join(PUSH_AXES)}, got {axis!r}")
    offset = 0.0
    if len(parts) > 5:
        try:
            offset = float(parts[5])
        except ValueError:
            raise argparse.ArgumentTypeError(f"OFFSET_M in {text!r} is not a number: {parts[5]!r}") from None
    return Push(parts[0].strip(), values[0], values[1], values[2], axis, offset)


def _fault(text: str) -> Fault:
    """``SIGNAL:KIND:START_S:DURATION_S[:CHANNEL[:MAGNITUDE]]`` for ``--fault``."""
    from ipcontrol.errors import IPControlError
    from ipcontrol.sim.config import ACTUATOR_FAULT_KINDS, FAULT_KINDS, FAULT_SIGNALS, Fault, _check_fault

    parts = text.split(":")
    if not 4 <= len(parts) <= 6:
        raise argparse.ArgumentTypeError(
            "expected SIGNAL:KIND:START_S:DURATION_S[:CHANNEL[:MAGNITUDE]] "
            f"(e.g. plate_force:dropout:2:0.05 or actuator:half_limit:2:8:left_ankle_roll), got {text!r}"
        )
    signal, kind = parts[0].strip(), parts[1].strip()
    if signal not in FAULT_SIGNALS:
        raise argparse.ArgumentTypeError(
            f"SIGNAL in {text!r} must be one of {', '.join(FAULT_SIGNALS)}, got {signal!r}"
        )
    kinds = ACTUATOR_FAULT_KINDS if signal == "actuator" else FAULT_KINDS
    if kind not in kinds:
        raise argparse.ArgumentTypeError(f"KIND in {text!r} must be one of {', '.join(kinds)}, got {kind!r}")
    values = []
    for label, part in zip(("START_S", "DURATION_S"), parts[2:4], strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label} in {text!r} is not a number: {part!r}") from None
    channel = parts[4].strip() if len(parts) > 4 else ""
    magnitude = 0.0
    if len(parts) > 5:
        try:
            magnitude = float(parts[5])
        except ValueError:
            raise argparse.ArgumentTypeError(f"MAGNITUDE in {text!r} is not a number: {parts[5]!r}") from None
    fault = Fault(signal, kind, values[0], values[1], channel, magnitude)
    try:
        _check_fault(fault)
    except IPControlError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None
    return fault


def _hold(text: str) -> Hold:
    from ipcontrol.sim.config import Hold

    parts = text.split(":")
    if len(parts) != 5 or not parts[0].strip():
        raise argparse.ArgumentTypeError(
            f"expected TARGET:ANGLE_RAD:START_S:MOVE_S:HOLD_S (e.g. board:-0.09:5:0.5:1.5), got {text!r}"
        )
    values = []
    for label, part in zip(("ANGLE_RAD", "START_S", "MOVE_S", "HOLD_S"), parts[1:], strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label} in {text!r} is not a number: {part!r}") from None
    return Hold(parts[0].strip(), values[0], values[1], values[2], values[3])


def _delay(text: str) -> tuple[str, float]:
    from ipcontrol.errors import InvalidChoice
    from ipcontrol.sim.config import SIGNALS

    name, sep, ms = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected SIGNAL=MS (e.g. {SIGNALS[0]}=5), got {text!r}")
    if name not in SIGNALS:
        raise argparse.ArgumentTypeError(str(InvalidChoice("signal", name, SIGNALS)))
    try:
        return name, float(ms)
    except ValueError:
        raise argparse.ArgumentTypeError(f"delay in {text!r} is not a number of milliseconds: {ms!r}") from None


def _gain_scale(text: str) -> dict[str, float]:
    """``kp=X,kd=Y`` (either or both) for ``--gain-scale``."""
    out: dict[str, float] = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("kp", "kd"):
            raise argparse.ArgumentTypeError(f"expected kp=X,kd=Y (keys kp, kd), got {text!r}")
        try:
            v = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"gain scale {key} is not a number: {value!r}") from None
        lo, hi = GAIN_SCALE_RANGE
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(
                f"gain scale {key} must be a positive number in [{lo:g}, {hi:g}], got {value!r}"
            )
        if key in out:
            raise argparse.ArgumentTypeError(f"gain scale {key} given twice in {text!r}")
        out[key] = v
    return out


def _joint_offset(text: str) -> tuple[str, float]:
    """``JOINT=RAD`` for ``--zero-offset`` (the joint is checked against the trial's
    robot when the configuration is validated)."""
    joint, sep, value = text.partition("=")
    if not sep or not joint.strip():
        raise argparse.ArgumentTypeError(f"expected JOINT=RAD, got {text!r}")
    return joint.strip(), _number("an angle in radians")(value)


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot NAME|FILE`` on a command that builds a world."""
    parser.add_argument(
        "--robot",
        metavar="NAME|FILE",
        default=None,
        help="the robot: a known name ('ipcontrol robots' lists them) or a robot description file "
        "(default: the generated humanoid)",
    )


ROCK_MAX = 50
"""The most end switches ``run --rock N`` accepts."""


def _rock(text: str) -> int:
    """``--rock N``: how many times the seesaw's plank changes ends, 1..:data:`ROCK_MAX`."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer from 1 to {ROCK_MAX}, got {text!r}") from None
    if not 1 <= value <= ROCK_MAX:
        raise argparse.ArgumentTypeError(f"expected an integer from 1 to {ROCK_MAX}, got {text!r}")
    return value
