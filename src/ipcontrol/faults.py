"""The one fault policy of the controllers and the trial loop: every fallback counted,
each kind logged once per episode.

A fault here is anything that makes a controller (or the trial loop) do something other
than its nominal computation: a QP that failed and was replaced by a fallback, a plan
the receding-horizon policy held, a torque clipped to its limit, a non-finite sensor
reading that was skipped, a control tick past its deadline.  The policy is the same
everywhere:

- a non-finite or stale input skips the correction it would feed: an observer
  predicts only, an estimator keeps the last good reading;
- a controller that cannot compute its command holds its last good one or degrades
  gracefully (a soft constraint instead of a dropped one), never sends a non-finite
  torque;
- each event is counted by kind in a :class:`FaultLog`, and logged (``ipcontrol.faults``
  logger, a warning) the first time its kind occurs in an episode.

A controller exposes its counts through an optional ``faults() -> dict[str, int]``
method (:func:`fault_counts` reads it); the trial's ``summary.json`` holds the counts of
the controller and of the trial loop under ``"faults"`` (``ipcontrol.sim.runner``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

log = logging.getLogger("ipcontrol.faults")

RUNNER_FAULTS: tuple[str, ...] = (
    "non_finite_input",
    "stale_input",
    "non_finite_torque",
    "saturated_torque",
    "deadline_overrun",
)
"""The kinds the trial loop counts itself, in every summary (0 when none happened):
ticks with a non-finite sensor reading and ticks with a stale one (a noisy channel
that repeated its reading bit for bit, ``ipcontrol.sim.faults.StaleDetector``): the
estimator got the group's last good reading, the measurement names it in ``held``;
ticks whose controller returned a non-finite torque (never sent: the trial fails);
ticks with at least one torque beyond its actuator limit (clipped by the plant);
control ticks past their deadline (``TrialConfig.deadline_s``, default the control
period, on the monotonic clock).  Every count but ``deadline_overrun`` is repeatable
bit for bit (the same config gives the same counts); ``deadline_overrun`` depends on
the machine and its load."""


class FaultLog:
    """Counts of fault events by kind; each kind logged once per episode.

    Args:
        owner: who records (in the log message), e.g. ``"rhc observer"``.
    """

    def __init__(self, owner: str) -> None:
        self.owner = owner
        self._counts: dict[str, int] = {}

    def record(self, kind: str, detail: str = "", n: int = 1) -> None:
        """Count ``n`` events of ``kind``; the first of the episode is logged with ``detail``."""
        count = self._counts.get(kind)
        if count is None:
            count = 0
            log.warning(
                "%s: %s%s (counted from here on; logged once)", self.owner, kind, f" ({detail})" if detail else ""
            )
        self._counts[kind] = count + n

    def count(self, kind: str) -> int:
        """Events of ``kind`` so far."""
        return self._counts.get(kind, 0)

    def counts(self) -> dict[str, int]:
        """Every kind seen so far with its count."""
        return dict(self._counts)

    def reset(self) -> None:
        """A new episode: counts back to zero, each kind logged again."""
        self._counts.clear()


def merge_counts(parts: Iterable[Mapping[str, int]]) -> dict[str, int]:
    """The sum of several ``faults()`` dictionaries, kind by kind."""
    out: dict[str, int] = {}
    for part in parts:
        for kind, n in part.items():
            out[kind] = out.get(kind, 0) + int(n)
    return out


def fault_counts(obj: object) -> dict[str, int]:
    """``obj.faults()`` when it has one (a controller, a policy), else ``{}``."""
    faults = getattr(obj, "faults", None)
    if not callable(faults):
        return {}
    return {str(k): int(v) for k, v in dict(faults()).items()}
