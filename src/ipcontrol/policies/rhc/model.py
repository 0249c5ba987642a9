"""One linear model of the task dynamics over one node interval (thesis §4.10, eq. 4.3).

``x' = x_next + A (x − x_ref) + B u``: the affine form of :class:`ipcontrol.models.ReducedModel`
(``x̂' = x̂_next + A (x̂ − x̂_ref) + B û``), in feature coordinates (absolute values, the
units of the features).  A relinearization or a blended library model at ``(x_k, u_k)``
is written in the same form (``x_ref = x_k``, ``x_next = F(x_k, u_k) − B u_k``), so the
receding-horizon controller treats all of them alike.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ipcontrol.errors import InvalidValue

if TYPE_CHECKING:
    from ipcontrol.models import ModelLibrary, ReducedModel

FloatArray = np.ndarray


def _frozen(a: object, name: str, shape: tuple[int, ...]) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise InvalidValue(f"NodeModel.{name} has shape {arr.shape}; expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidValue(f"NodeModel.{name} has non-finite entries: {arr!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class NodeModel:
    """Affine discrete-time model of one node interval; immutable.

    Attributes:
        A: (n, n) state transition about ``x_ref``.
        B: (n, m) input matrix.
        x_ref: (n,) linearization state (feature coordinates, absolute).
        x_next: (n,) state reached from ``x_ref`` with ``u = 0`` after one interval.
    """

    A: FloatArray
    B: FloatArray
    x_ref: FloatArray
    x_next: FloatArray

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise InvalidValue(f"NodeModel.A must be square (n, n); got shape {A.shape}")
        n = A.shape[0]
        B = np.asarray(self.B, dtype=float)
        if B.ndim == 1:
            B = B.reshape(n, 1) if B.shape[0] == n else B
        if B.ndim != 2 or B.shape[0] != n or B.shape[1] < 1:
            raise InvalidValue(f"NodeModel.B must have shape ({n}, m) with m >= 1; got {np.shape(self.B)}")
        object.__setattr__(self, "A", _frozen(A, "A", (n, n)))
        object.__setattr__(self, "B", _frozen(B, "B", B.shape))
        object.__setattr__(self, "x_ref", _frozen(self.x_ref, "x_ref", (n,)))
        object.__setattr__(self, "x_next", _frozen(self.x_next, "x_next", (n,)))

    @property
    def n(self) -> int:
        """State dimension."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Action dimension."""
        return int(self.B.shape[1])

    @property
    def offset(self) -> FloatArray:
        """``c`` in ``x' = A x + B u + c`` (``x_next − A x_ref``)."""
        return self.x_next - self.A @ self.x_ref

    def predict(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """``x_next + A (x − x_ref) + B u``."""
        return self.x_next + self.A @ (np.asarray(x, dtype=float) - self.x_ref) + self.B @ np.asarray(u, dtype=float)

    @classmethod
    def from_reduced(cls, model: ReducedModel) -> NodeModel:
        """The node model of a reduced model (``A``, ``B``, ``x̂_ref``, ``x̂_next``)."""
        return cls(A=model.A, B=model.B, x_ref=model.x_hat_ref, x_next=model.x_hat_next)


def library_model(library: ModelLibrary) -> Callable[[np.ndarray, np.ndarray], NodeModel]:
    """The LWR library (§3.6.2) as a node-model callable for SQP.

    At ``(x, u)`` the blend's ``A``, ``B`` and its prediction ``x̂'`` give
    ``NodeModel(A, B, x_ref=x, x_next=x̂' − B u)``, which predicts the blend exactly at
    the point asked about.
    """

    def model(x: np.ndarray, u: np.ndarray) -> NodeModel:
        b = library.blend(x, u)
        return NodeModel(b.A, b.B, np.asarray(x, dtype=float), b.prediction - b.B @ np.asarray(u, dtype=float))

    return model
