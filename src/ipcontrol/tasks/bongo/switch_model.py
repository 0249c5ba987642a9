"""The switching controller's model of the loop beneath it (thesis §4.11, §6.3.1).

:func:`switching_model` is the :data:`~ipcontrol.cascade.core.ModelBuilder` of the
``switch`` level: it is handed the loop beneath (plant + base pose policy, on the
model-building world) and builds, from it alone,

1. the two poses ``P± = reference ± a·board_tilt`` (the base policy's action: the
   board tilts, the CoM and the roller do not move, §3.7.1);
2. the **flow** model: the fixed-body features (roller, CoM relative to the roller,
   their rates) with the command held at ``+a``, reduced at P+ at rest over
   ``hybrid.flow_dt`` by :func:`~ipcontrol.models.reduce.reduce` (an affine 4×4 model);
   the same at P− gives the mirror check;
3. the **transition** model ``x⁺ = T x + c``: the command ramps from ``+a`` to ``−a`` over
   ``switch.ramp_s`` and holds to ``switch.transition_s``, simulated tick by tick from
   ``hybrid.samples`` start states inflated from seeded feature offsets about P+,
   fitted by least squares (:func:`~ipcontrol.policies.switching.hybrid.fit_affine`);
4. the grid: the box about the hybrid model's periodic orbit with the wait
   ``dp.orbit_wait_s`` (its extent × ``dp.margin``), ``dp.cells`` cells per state;
5. the minimax DP whose switch / wait labels the plane is fitted to (``dp.labels``:
   the cells' centres, or the thesis's pessimistic 16 vertices), on its viable cells;
   the viable cells under the vertex uncertainty (:attr:`SwitchingModel.viability`)
   are computed when first asked for (the report, not the level, needs them);
6. the decision plane (linear SVM, :func:`~ipcontrol.policies.switching.plane.fit_plane`).

The costs are the flow model's ``Q̂ = J_infᵀ J_inf`` and ``R̂ = Uᵀ U`` (the reduction's
full-model costs, identity on the tangent space and on the command), the transition
costing ``dp.transition_cost · R̂ (2a)²``.

Built models are kept in memory by their content hash (the loop's fingerprint and the
options), so a second controller on the same loop reuses the build.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ipcontrol.cascade.core import LoopBeneath
from ipcontrol.errors import InvalidValue
from ipcontrol.models.features import FeatureMap
from ipcontrol.models.reduce import Inflation, ReducedModel, reduce
from ipcontrol.options import to_dict
from ipcontrol.policies.base_pose.inflation import board_tilt_basis
from ipcontrol.policies.switching.grid import (
    DPResult,
    Grid,
    ViabilityResult,
    cycles_survived,
    minimax_dp,
    viable_cells,
)
from ipcontrol.policies.switching.hybrid import AffineFit, HybridModel, fit_affine, wait_feedback
from ipcontrol.policies.switching.level import transition_command
from ipcontrol.policies.switching.plane import DecisionPlane, SetExtent, fit_plane, set_extent
from ipcontrol.systems import ClosedLoop
from ipcontrol.systems.base import FloatArray, SystemState
from ipcontrol.systems.fingerprint import combine
from ipcontrol.tasks.bongo.switch_options import LEVEL_ONLY, SwitchOptions

LOG = logging.getLogger("ipcontrol.tasks.bongo")

UNCERTAINTY_SCAN: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.06, 0.045, 0.03)
"""Vertex uncertainties (fractions of a cell) of :meth:`SwitchingModel.viability_scan` in the summary."""
PLANE_CHECK_NOISE: tuple[float, ...] = (0.0, 1e-4, 3e-4, 1e-3)
"""Measurement noise [m] (×10 on the rates [m/s]) of :meth:`SwitchingModel.plane_on_model` in the summary."""

_CACHE: dict[str, SwitchingModel] = {}
_CACHE_MAX = 16


@dataclass(frozen=True, eq=False)
class SwitchingModel:
    """What the ``switch`` level is built from (module docstring).

    Attributes:
        hybrid: the flow, transition and mirror.
        flow: the flow's reduced model (at P+).
        transition: the least-squares fit of the transition, with its residuals.
        mirror_error: ``max|F₋ − F₊|`` and ``max|f₋ + f₊| / max|f₊|`` of the flow at P−
            against the mirror of the flow at P+.
        amplitude: a.
        grid: the DP's cells.
        orbit: the periodic orbit the grid is centred on (``post``: the state after a
            transition, ``switch``: the state at the switch, ``wait_s``).
        viability: the viable cells under the vertex uncertainty (computed when first
            read: the level does not need them).
        dp: the time-coupled DP whose labels the plane is fitted to.
        plane: the decision plane (None when the DP has no cells of either label).
        Q, r: the DP's costs.
        fingerprint: content hash (the loop's and the options').
        loop_fingerprint: the loop's.
        seconds: build time per stage [s].
        transition_check: :func:`transition_check`'s errors (empty when
            ``hybrid.check_samples`` is 0).
    """

    hybrid: HybridModel
    flow: ReducedModel
    transition: AffineFit
    mirror_error: tuple[float, float]
    amplitude: float
    grid: Grid
    orbit: dict[str, Any]
    dp: DPResult
    plane: DecisionPlane | None
    Q: FloatArray
    r: float
    fingerprint: str
    loop_fingerprint: str
    seconds: dict[str, float] = field(default_factory=dict)
    transition_check: dict[str, Any] = field(default_factory=dict)
    labels: str = "centre"
    waits: int = 60
    _viability: list[ViabilityResult] = field(default_factory=list, repr=False)
    _summary: list[dict[str, Any]] = field(default_factory=list, repr=False)

    @property
    def viability(self) -> ViabilityResult:
        """The viable cells under the thesis's vertex uncertainty (computed once)."""
        if not self._viability:
            t = time.perf_counter()
            self._viability.append(viable_cells(self.hybrid.affine(), self.grid, self.waits))
            self.seconds["viability"] = time.perf_counter() - t
        return self._viability[0]

    def viability_scan(self, fractions: tuple[float, ...] = UNCERTAINTY_SCAN) -> dict[str, int]:
        """Viable cells per vertex uncertainty (a fraction of a cell about its centre; 1:
        the thesis's): how much of the thesis's pessimism this model can take."""
        ah = self.hybrid.affine()
        return {f"{u:g}": viable_cells(ah, self.grid, self.waits, uncertainty=u).count for u in fractions}

    @property
    def half_widths(self) -> FloatArray:
        """The grid's half-widths per state (the plane's and the extents' scale)."""
        return 0.5 * (np.array(self.grid.hi) - np.array(self.grid.lo))

    def extent(self, cells: np.ndarray) -> SetExtent:
        """The PCA spread of the cells ``cells`` (a mask) and their extent along the
        flow's unstable eigenvector (scaled coordinates)."""
        return set_extent(self.grid.centers()[cells], self.half_widths, self.hybrid.unstable_direction())

    def plane_on_model(self, noise: float, seeds: int = 3, cycles: int = 40) -> list[int]:
        """Transitions the plane survives on the hybrid model itself, from the orbit's
        post-transition state, with seeded measurement noise of ``noise`` [m] on the
        positions and ``10·noise`` [m/s] on the rates (one count per seed; ``cycles``:
        never failed).  A wait past the DP's longest or a state past 10× the grid's
        half-widths from its centre counts as a failure."""
        if self.plane is None:
            return []
        ah = self.hybrid.affine()
        sd = noise * np.array([1.0, 1.0, 10.0, 10.0])
        bound = np.abs(0.5 * (np.array(self.grid.hi) + np.array(self.grid.lo))) + 10 * self.half_widths
        wait = max(1, int(self.dp.wait.max()))
        x0 = np.asarray(self.orbit["post"], dtype=float)
        return [cycles_survived(ah, self.plane.switch, x0, cycles, wait, sd, s, bound) for s in range(seeds)]

    def wait_feedback_summary(self) -> dict[str, Any]:
        """:func:`~ipcontrol.policies.switching.hybrid.wait_feedback` about the grid's orbit."""
        fb = wait_feedback(self.hybrid.affine(), float(self.orbit["wait_s"]))
        return {
            "wait_s": fb.wait_s,
            "gain": fb.gain.tolist(),
            "open_radius": fb.open_radius,
            "radius": fb.radius,
            "basin": {f"{k:g}": v for k, v in fb.basin.items()},
        }

    def unstable_coordinate(self) -> dict[str, float]:
        """The flow's unstable mode as one coordinate ``u = lᵀx`` (l: its left
        eigenvector): the rate, the point ``u*`` from which P+ holds it (below it the
        flow carries u down, above it up), and u after a transition from rest (x = 0),
        mirrored -- above ``u*``, the new pose cannot bring it back."""
        ah = self.hybrid.affine()
        ev, W = np.linalg.eig(ah.F.T)
        i = int(np.argmax(ev.real))
        left = np.real(W[:, i])
        lam = float(np.log(ev[i].real) / ah.dt)
        u_star = float(-(left @ ah.f) / ah.dt / lam)
        if u_star < 0:
            left, u_star = -left, -u_star
        return {"rate_per_s": lam, "u_star": u_star, "u_after_transition_from_rest": float(left @ ah.g)}

    def summary(self) -> dict[str, Any]:
        """JSON-ready numbers (CLI ``ipcontrol switching bongo --json``, docs); computed
        once (the viability, the wait feedback and the plane checks are simulations)."""
        if not self._summary:
            self._summary.append(self._make_summary())
        return dict(self._summary[0])

    def _make_summary(self) -> dict[str, Any]:
        h = self.hybrid
        rate, _ = h.flow_rate()
        u = h.unstable_direction()
        lab = self.dp.wait[np.isfinite(self.dp.V)]
        out: dict[str, Any] = {
            "features": list(h.features),
            "amplitude": self.amplitude,
            "flow": {
                "dt_s": h.dt,
                "F": h.F.tolist(),
                "f": h.f.tolist(),
                "rates_per_s": [[z.real, z.imag] for z in rate],
            },
            "unstable_direction": u.tolist(),
            "transition": {
                "duration_s": h.transition_s,
                "T": h.T.tolist(),
                "c": h.c.tolist(),
                "samples": self.transition.samples,
                "residual_rms": self.transition.residual_rms.tolist(),
                "residual_max": self.transition.residual_max.tolist(),
                "relative_residual": self.transition.relative_residual.tolist(),
                "check": dict(self.transition_check),
            },
            "mirror_error": {"F_max_abs": self.mirror_error[0], "f_relative": self.mirror_error[1]},
            "grid": {"lo": list(self.grid.lo), "hi": list(self.grid.hi), "cells": list(self.grid.cells)},
            "orbit": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.orbit.items()},
            "viability": {
                "uncertainty": "vertices",
                "viable_cells": self.viability.count,
                "viable_fraction": self.viability.fraction,
                "sweeps": self.viability.iterations,
                "seconds": self.viability.seconds,
            },
            "viable_by_uncertainty": self.viability_scan(),
            "viable_extent": _extent_dict(self.extent(self.viability.viable)),
            "wait_feedback": self.wait_feedback_summary(),
            "unstable_coordinate": self.unstable_coordinate(),
            "dp_extent": _extent_dict(self.extent(np.isfinite(self.dp.V))),
            "dp": {
                "labels": self.labels,
                "cells_with_value": int(np.isfinite(self.dp.V).sum()),
                "switch_cells": int(np.sum(lab == 0)),
                "wait_cells": int(np.sum(lab > 0)),
                "iterations": self.dp.iterations,
                "residual": self.dp.residual,
                "seconds": self.dp.seconds,
            },
            "Q": self.Q.tolist(),
            "r": self.r,
            "fingerprint": self.fingerprint,
            "loop_fingerprint": self.loop_fingerprint,
            "seconds": dict(self.seconds),
        }
        if self.plane is not None:
            p = self.plane
            out["plane_on_model"] = {f"{nz:g}": self.plane_on_model(nz) for nz in PLANE_CHECK_NOISE}
            out["plane"] = {
                "w": p.w.tolist(),
                "rho": p.rho,
                "scale": p.scale.tolist(),
                "train_accuracy": p.train_accuracy,
                "test_accuracy": p.test_accuracy,
                "n_train": p.n_train,
                "n_test": p.n_test,
            }
        return out


def _extent_dict(e: SetExtent) -> dict[str, Any]:
    return {
        "cells": e.count,
        "pca_std": e.pca_std.tolist(),
        "along_unstable": e.along,
        "along_unstable_fraction": e.along_fraction,
    }


def pose_state(loop: LoopBeneath, side: float, amplitude: float) -> SystemState:
    """P± at rest: the loop's reference displaced by ``side·a`` along the board-tilt
    action, projected onto the constraints."""
    system = loop.system
    x0 = loop.reference()
    U = board_tilt_basis(loop.world)[:, 0]
    d = np.zeros(system.tangent_size)
    d[: loop.world.nv] = side * amplitude * U
    return system.project(system.displace(x0, d))


def _flow(loop: LoopBeneath, fmap: FeatureMap, side: float, opt: SwitchOptions) -> ReducedModel:
    a = opt.switch.amplitude
    x = pose_state(loop, side, a)
    return reduce(
        loop.system, fmap.features, loop.actions, x, np.array([side * a]), interval=opt.hybrid.flow_dt, workers=1
    )


def transition_samples(
    loop: LoopBeneath, fmap: FeatureMap, opt: SwitchOptions, samples: int | None = None, seed: int | None = None
) -> tuple[FloatArray, FloatArray]:
    """Start and end features of the simulated transitions P+ → P− (module docstring);
    ``samples`` and ``seed`` default to ``hybrid.samples`` and ``hybrid.seed``."""
    system, sw, hy = loop.system, opt.switch, opt.hybrid
    a = sw.amplitude
    x_plus = pose_state(loop, 1.0, a)
    inflate = Inflation(system, fmap, x_plus)
    dt = float(system.plant.control_dt if isinstance(system, ClosedLoop) else system.control_dt)
    ticks = round(sw.transition_s / dt)
    profile = [np.array([transition_command(a, 1.0, -1.0, (k + 1) * dt, sw.ramp_s)]) for k in range(ticks)]
    rng = np.random.default_rng(hy.seed if seed is None else seed)
    spread = np.asarray(hy.spread, dtype=float) * (a / 0.05)
    X, Y = [], []
    for _ in range(hy.samples if samples is None else samples):
        x_hat = inflate.x_hat_ref + rng.uniform(-1.0, 1.0, len(spread)) * spread
        s, _res = inflate(x_hat)
        X.append(fmap(s))
        for u in profile:
            s = system.step(s, u, dt)
        if not s.is_finite():
            raise InvalidValue("a transition rollout of the switch model diverged")
        Y.append(fmap(s))
    return np.array(X), np.array(Y)


def _transition(loop: LoopBeneath, s: SystemState, start: float, opt: SwitchOptions) -> SystemState:
    """The simulated transition from ``start·a`` to ``−start·a`` (ramp, then hold)."""
    system, sw = loop.system, opt.switch
    dt = float(system.plant.control_dt if isinstance(system, ClosedLoop) else system.control_dt)
    for k in range(round(sw.transition_s / dt)):
        s = system.step(s, np.array([transition_command(sw.amplitude, start, -start, (k + 1) * dt, sw.ramp_s)]), dt)
    return s


def chained_transition_samples(
    loop: LoopBeneath, fmap: FeatureMap, opt: SwitchOptions, samples: int, max_wait_s: float, seed: int
) -> tuple[FloatArray, FloatArray]:
    """Transitions as the level makes them after the first: from a start at rest about
    P+ (offsets of 0.3 × ``hybrid.spread``, scaled by a as :func:`transition_samples`),
    the transition to P−, a seeded wait in ``[0, max_wait_s]`` with the pose
    held, and the transition back; returns the mirrored features at the start and the
    end of the second transition (the P+ side's frame, as the fit's samples), where the
    base policy is still moving from the first transition -- a state the four
    fixed-body features do not carry (thesis §4.11's model assumes they do)."""
    system, a = loop.system, opt.switch.amplitude
    dt = float(system.plant.control_dt if isinstance(system, ClosedLoop) else system.control_dt)
    inflate = Inflation(system, fmap, pose_state(loop, 1.0, a))
    rng = np.random.default_rng(seed)
    spread = 0.3 * np.asarray(opt.hybrid.spread, dtype=float) * (a / 0.05)
    M = -np.eye(len(fmap))
    X, Y = [], []
    for _ in range(samples):
        s, _res = inflate(inflate.x_hat_ref + rng.uniform(-1.0, 1.0, len(spread)) * spread)
        s = _transition(loop, s, 1.0, opt)
        for _k in range(round(rng.uniform(0.0, max_wait_s) / dt)):
            s = system.step(s, np.array([-a]), dt)
        X.append(M @ fmap(s))
        s = _transition(loop, s, -1.0, opt)
        if not s.is_finite():
            raise InvalidValue("a chained transition rollout of the switch model diverged")
        Y.append(M @ fmap(s))
    return np.array(X), np.array(Y)


def transition_check(loop: LoopBeneath, fmap: FeatureMap, opt: SwitchOptions, fit: AffineFit) -> dict[str, Any]:
    """How well the transition model predicts transitions it was not fitted to:
    ``hybrid.check_samples`` held-out starts at rest (another seed) and as many chained
    ones (:func:`chained_transition_samples`); per feature the RMS of the prediction's
    error, and the least-squares fit's own residual on the chained samples."""
    hy = opt.hybrid
    n = hy.check_samples
    Xh, Yh = transition_samples(loop, fmap, opt, n, hy.seed + 1000)
    Xc, Yc = chained_transition_samples(loop, fmap, opt, n, hy.check_wait_s, hy.seed + 2000)

    def rms(X: FloatArray, Y: FloatArray) -> list[float]:
        return [float(v) for v in np.sqrt(np.mean((Y - X @ fit.T.T - fit.c) ** 2, axis=0))]

    out: dict[str, Any] = {"samples": n, "held_out_rms": rms(Xh, Yh), "chained_rms": rms(Xc, Yc)}
    out["orbit_scale_rms"] = [float(v) for v in np.sqrt(np.mean(Yc**2, axis=0))]
    if n >= len(fmap) + 1:
        own = fit_affine(Xc, Yc)
        out["chained_refit_rms"] = own.residual_rms.tolist()
    return out


def periodic_orbit(hybrid: HybridModel, wait: int) -> dict[str, Any]:
    """The period-one orbit of the hybrid model with ``wait`` flow steps: the state
    after a transition (mirrored) that the flow and the next transition return to."""
    ah = hybrid.affine()
    n = ah.n
    P, d = np.eye(n), np.zeros(n)
    for _ in range(wait):
        P, d = ah.F @ P, ah.F @ d + ah.f
    A = ah.G @ P
    post = np.linalg.solve(np.eye(n) - A, ah.G @ d + ah.g)
    path = ah.flow(np.asarray(post, dtype=np.float64), wait)
    return {
        "wait_s": wait * ah.dt,
        "post": post,
        "switch": path[-1],
        "path_lo": path.min(axis=0),
        "path_hi": path.max(axis=0),
        "return_map_radius": float(np.max(np.abs(np.linalg.eigvals(A)))),
    }


def orbit_grid(hybrid: HybridModel, orbit: dict[str, Any], opt: SwitchOptions) -> Grid:
    """The DP's box about the orbit: its centre, ``margin`` × its half-extent per state
    (at least a tenth of the transition samples' spread)."""
    lo, hi = np.asarray(orbit["path_lo"]), np.asarray(orbit["path_hi"])
    centre = 0.5 * (lo + hi)
    floor = 0.1 * np.asarray(opt.hybrid.spread) * (opt.switch.amplitude / 0.05)
    half = opt.dp.margin * np.maximum(0.5 * (hi - lo), floor)
    return Grid(tuple(centre - half), tuple(centre + half), (opt.dp.cells,) * hybrid.n)


def switching_key(loop: LoopBeneath, opt: SwitchOptions) -> str:
    """The content hash of a switching model: the loop's and the options that shape it."""
    data = {k: to_dict(getattr(opt, k)) for k in ("switch", "hybrid", "dp")}
    data["switch"] = {k: v for k, v in data["switch"].items() if k not in LEVEL_ONLY}
    return combine("switching/1", loop.fingerprint(), repr(sorted(_flat(data))))


def _flat(d: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _flat(v, f"{prefix}{k}.")
        else:
            out.append((prefix + k, repr(v)))
    return out


def switching_model(loop: LoopBeneath, opt: SwitchOptions) -> SwitchingModel:
    """The ``switch`` level's model of ``loop`` (module docstring), from the cache when
    the same loop and options built one before."""
    key = switching_key(loop, opt)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    model = _build(loop, opt, key)
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = model
    return model


def _build(loop: LoopBeneath, opt: SwitchOptions, key: str) -> SwitchingModel:
    secs: dict[str, float] = {}
    t = time.perf_counter()
    fmap = loop.feature_map()
    if len(fmap) != 4:
        raise InvalidValue(f"the switching model needs the 4 fixed-body features, got {fmap.names}")
    a = opt.switch.amplitude
    plus = _flow(loop, fmap, 1.0, opt)
    minus = _flow(loop, fmap, -1.0, opt)
    F = np.array(plus.A)
    f = np.array(plus.x_hat_next - plus.A @ plus.x_hat_ref)
    Fm = np.array(minus.A)
    fm = np.array(minus.x_hat_next - minus.A @ minus.x_hat_ref)
    mirror_err = (float(np.max(np.abs(Fm - F))), float(np.max(np.abs(fm + f)) / max(float(np.max(np.abs(f))), 1e-300)))
    secs["flow"] = time.perf_counter() - t
    t = time.perf_counter()
    X, Y = transition_samples(loop, fmap, opt)
    fit = fit_affine(X, Y)
    secs["transition"] = time.perf_counter() - t
    check: dict[str, Any] = {}
    if opt.hybrid.check_samples > 0:
        t = time.perf_counter()
        check = transition_check(loop, fmap, opt, fit)
        secs["transition_check"] = time.perf_counter() - t
    hybrid = HybridModel(fmap.names, F, f, opt.hybrid.flow_dt, fit.T, fit.c, opt.switch.transition_s, -np.eye(4))
    orbit = periodic_orbit(hybrid, round(opt.dp.orbit_wait_s / opt.hybrid.flow_dt))
    grid = orbit_grid(hybrid, orbit, opt)
    ah = hybrid.affine()
    waits = max(1, round(opt.dp.max_wait_s / opt.hybrid.flow_dt))
    Q = np.array(plus.Q_hat)
    r = float(opt.dp.transition_cost * plus.R_hat[0, 0] * (2 * a) ** 2)
    t = time.perf_counter()
    vertices = opt.dp.labels == "vertices"
    viab = viable_cells(ah, grid, waits, vertices=vertices)
    dp = minimax_dp(ah, grid, waits, Q, r, opt.dp.beta, viable=viab.viable, tol=opt.dp.tol, vertices=vertices)
    secs["dp"] = time.perf_counter() - t
    t = time.perf_counter()
    fin = np.isfinite(dp.V)
    labels = dp.wait[fin] == 0
    plane = None
    if labels.sum() >= 2 and (~labels).sum() >= 2:
        half = 0.5 * (np.array(grid.hi) - np.array(grid.lo))
        plane = fit_plane(grid.centers()[fin], labels, half, opt.dp.test_fraction, opt.hybrid.seed, opt.dp.svm_c)
    secs["plane"] = time.perf_counter() - t
    LOG.info(
        "switch model: transition residual %s, DP (%s) on %d of %d cells, %d sweeps in %.1f s",
        np.array2string(fit.relative_residual, precision=3),
        opt.dp.labels,
        viab.count,
        grid.size,
        dp.iterations,
        dp.seconds,
    )
    return SwitchingModel(
        hybrid=hybrid,
        flow=plus,
        transition=fit,
        mirror_error=mirror_err,
        amplitude=a,
        grid=grid,
        orbit=orbit,
        dp=dp,
        plane=plane,
        Q=Q,
        r=r,
        fingerprint=key,
        loop_fingerprint=loop.fingerprint(),
        seconds=secs,
        transition_check=check,
        labels=opt.dp.labels,
        waits=waits,
        _viability=[viab] if vertices else [],
    )
