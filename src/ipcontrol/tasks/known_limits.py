"""Controller and task pairs that cannot balance by design, with the reason.

A trial of such a pair is still a valid experiment (the thesis runs them to show the
failure), so nothing refuses it; the command line says so when the pair is chosen.
"""

from __future__ import annotations

KNOWN_LIMITS: dict[tuple[str, str], str] = {
    ("pd", "bongo"): (
        "the stiff joint PD servo cannot balance the bongo-board by design: it holds the joints, not the "
        "board's degrees of freedom, and falls within about 4 s (thesis §1.1; 'ipcontrol reproduce pd-balance')"
    ),
}
"""(controller, task) → why that controller cannot balance that task."""


def known_limit(controller: str, task: str) -> str | None:
    """Why ``controller`` cannot balance ``task`` by design, or None."""
    return KNOWN_LIMITS.get((controller, task))
