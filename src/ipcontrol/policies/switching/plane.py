"""The planar decision surface of the switching policy (thesis §6.3.1, Table 6.1).

The DP's policy (a wait per cell) is summarised by a plane: switch where
``w · (x / scale) ≥ ρ``, wait elsewhere, fitted by a linear support vector machine
(scikit-learn's ``LinearSVC``, max-margin) to the DP's switch / wait labels of the
viable cells.  The coordinates are the states divided by ``scale`` (the grid's
half-widths), so the coefficients are comparable; Table 6.1 normalises ``Y = 1``,
:meth:`DecisionPlane.normalised` does the same for any coefficient.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.systems.base import FloatArray


@dataclass(frozen=True)
class DecisionPlane:
    """Switch where ``w · (x / scale) ≥ rho``.

    Attributes:
        w: the normal (n,), in scaled coordinates.
        rho: the offset.
        scale: the state scale (n,) [feature units].
        train_accuracy, test_accuracy: the fraction of labels the plane reproduces on the
            training cells and on held-out cells.
        n_train, n_test: the numbers of cells.
    """

    w: FloatArray
    rho: float
    scale: FloatArray
    train_accuracy: float = float("nan")
    test_accuracy: float = float("nan")
    n_train: int = 0
    n_test: int = 0

    def value(self, x: FloatArray) -> FloatArray:
        """``w · (x / scale) − rho`` (≥ 0: switch), for one state or rows of states."""
        return np.asarray(x, dtype=float) / self.scale @ self.w - self.rho

    def switch(self, x: FloatArray) -> bool:
        return bool(self.value(x) >= 0.0)

    def normalised(self, index: int) -> tuple[FloatArray, float]:
        """``(w, rho)`` divided by ``|w[index]|`` (Table 6.1's ``Y = 1``)."""
        s = abs(float(self.w[index]))
        if s == 0.0:
            raise InvalidValue(f"the plane's coefficient {index} is 0: it cannot be normalised to 1")
        return self.w / s, self.rho / s


def fit_plane(
    X: FloatArray, switch: np.ndarray, scale: FloatArray, test_fraction: float = 0.25, seed: int = 0, C: float = 1.0
) -> DecisionPlane:
    """The max-margin plane separating ``switch`` (True) from wait (False) states ``X``.

    A seeded ``test_fraction`` of the cells is held out; the plane is fitted on the
    rest and its accuracy reported on both.

    Raises:
        InvalidValue: fewer than two labels of each kind.
    """
    from sklearn.svm import LinearSVC

    X = np.asarray(X, dtype=float) / np.asarray(scale, dtype=float)
    y = np.asarray(switch, dtype=bool)
    if y.sum() < 2 or (~y).sum() < 2:
        raise InvalidValue(f"fit_plane needs both labels (switch {int(y.sum())}, wait {int((~y).sum())} cells)")
    rng = np.random.default_rng(seed)
    test = rng.random(len(y)) < test_fraction
    if y[~test].all() or (~y[~test]).all():
        test[:] = False
    svm = LinearSVC(C=C, loss="hinge", dual=True, max_iter=200_000, tol=1e-6)
    svm.fit(X[~test], y[~test])
    w = np.asarray(svm.coef_[0], dtype=float)
    rho = -float(svm.intercept_[0])
    pred = X @ w - rho >= 0
    acc_train = float(np.mean(pred[~test] == y[~test]))
    acc_test = float(np.mean(pred[test] == y[test])) if test.any() else float("nan")
    return DecisionPlane(
        w, rho, np.asarray(scale, dtype=float), acc_train, acc_test, int((~test).sum()), int(test.sum())
    )


@dataclass(frozen=True)
class SetExtent:
    """The spread of a set of cells (PCA of their centres in scaled coordinates).

    Attributes:
        count: the number of cells.
        pca_std: the standard deviations along the principal axes (largest first).
        pca_axes: the principal axes (rows), scaled coordinates.
        along: the standard deviation along ``direction`` (scaled coordinates).
        along_fraction: ``along / pca_std[0]`` (0: no extent along it).
    """

    count: int
    pca_std: FloatArray
    pca_axes: FloatArray
    along: float
    along_fraction: float


def set_extent(centres: FloatArray, scale: FloatArray, direction: FloatArray) -> SetExtent:
    """PCA of the cell centres ``centres`` (rows) divided by ``scale``, and their spread
    along ``direction`` (in state units; scaled and normalised here) -- the thesis's
    test of the viable set's extent along the flow's unstable eigenvector (§4.11)."""
    X = np.asarray(centres, dtype=float) / np.asarray(scale, dtype=float)
    d = np.asarray(direction, dtype=float) / np.asarray(scale, dtype=float)
    d = d / np.linalg.norm(d)
    if X.shape[0] < 2:
        n = X.shape[1]
        return SetExtent(int(X.shape[0]), np.zeros(n), np.eye(n), 0.0, float("nan"))
    Xc = X - X.mean(axis=0)
    _, s, vt = np.linalg.svd(Xc, full_matrices=False)
    std = s / np.sqrt(X.shape[0])
    along = float(np.std(Xc @ d))
    return SetExtent(int(X.shape[0]), std, vt, along, along / max(float(std[0]), 1e-300))
