"""Export reduced and full linear models to python-control and scipy.

Both exports are discrete-time state-space systems in *deviation coordinates*
(``δx̂ = x̂ − x̂_ref``, output = δx̂, ``D = 0``) with ``dt`` = the model's interval.
The affine term ``x̂_next − x̂_ref`` (zero at an equilibrium) is not part of a
state-space object; it is kept on the model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ipcontrol.errors import IPControlError

if TYPE_CHECKING:
    from ipcontrol.models.reduce import ReducedModel


class MissingDependency(IPControlError, ImportError):
    """An optional package needed for an export is not installed."""


def _label(name: str) -> str:
    """python-control forbids '.' in signal names: ``roller.x`` becomes ``roller_x``."""
    return name.replace(".", "_")


def to_scipy(model: ReducedModel) -> Any:
    """``scipy.signal.StateSpace`` (discrete, ``dt = model.interval``)."""
    from scipy import signal

    n = model.n_states
    return signal.StateSpace(
        np.array(model.A), np.array(model.B), np.eye(n), np.zeros((n, model.n_actions)), dt=model.interval
    )


def to_control(model: ReducedModel) -> Any:
    """``control.StateSpace`` (python-control) with named states, inputs and outputs
    (dots in feature names become underscores).

    Raises:
        MissingDependency: python-control is not installed (``pip install control``).
    """
    try:
        import control
    except ImportError as err:  # pragma: no cover - control is a dependency
        raise MissingDependency("python-control is needed for to_control(): pip install control") from err
    n = model.n_states
    return control.ss(
        np.array(model.A),
        np.array(model.B),
        np.eye(n),
        np.zeros((n, model.n_actions)),
        dt=model.interval,
        states=[_label(f) for f in model.features],
        inputs=[_label(a) for a in model.actions.names],
        outputs=[_label(f) for f in model.features],
    )
