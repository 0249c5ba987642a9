"""The trial loop's per-tick foot monitoring in one compiled call (optional: numba).

:class:`FootMonitor` gives, per tick, what :func:`~ipcontrol.sim.failures.foot_status`
gives (the :class:`~ipcontrol.sim.failures.FootStatus` of both feet) plus each sole's
centre of pressure in world coordinates (the trace's ``cop.<side>.x/y``), from one
numba kernel instead of ≈ 40 small NumPy operations (≈ 40 µs of a tick inside a
trial).  The arithmetic is the same; the 3 x 3 products are written out, so the
values equal :func:`foot_status`'s to round-off, not bit for bit
(``tests/test_sim_monitor.py``).  They feed only the trace and the failure checks,
never the plant or the controller.  The sole tilt's ``arccos`` stays NumPy's (one call
for both feet).  Without numba the monitor calls :func:`foot_status` and the NumPy
CoP transform.

:class:`TickMonitor` is what the trial loop calls: both monitors' kernels and the
failure detector's tests in one compiled call on persistent views of the plant's
``MjData``; :mod:`ipcontrol.sim._row` writes the rest of the trace row's per-tick
columns.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ipcontrol import _compiled
from ipcontrol.sim.failures import FootStatus, foot_status
from ipcontrol.world.world import PropState, World

_numba: Any = _compiled._numba

COMPILED: bool = _numba is not None
"""Whether the compiled monitor is available (numba installed)."""


def _feet_loops(
    forces: Any,
    moments: Any,
    site_xpos: Any,
    site_xmat: Any,
    xpos: Any,
    xmat: Any,
    sites: Any,
    support: int,
    p0: Any,
    r0: Any,
    hx: float,
    hy: float,
    vals: Any,
    cop: Any,
    block: Any,
) -> None:
    """Fill ``vals`` (6, 2: normal force, CoP margin, tangential ratio, slip, lift and
    the tilt's clipped cosine), ``cop`` (2, 2, sole frame) and the trace block (2, 7:
    world CoP x, y, margin, normal force, slip, lift; the tilt column is left to the
    caller) -- :func:`foot_status`'s formulas foot by foot."""
    hp = xpos[support]
    hm = xmat[support]  # row-major 3 x 3: hm[3 * r + c]
    for i in range(2):
        n = forces[i, 2]
        safe = n if abs(n) > 1e-9 else 1e-9
        cx = -moments[i, 1] / safe
        cy = moments[i, 0] / safe
        cop[i, 0] = cx
        cop[i, 1] = cy
        a = hx - abs(cx)
        b = hy - abs(cy)
        vals[0, i] = n
        vals[1, i] = a if (a != a or a < b) else b
        vals[2, i] = np.hypot(forces[i, 0], forces[i, 1]) / max(abs(safe), 1e-9)
        s = sites[i]
        # dp = hmᵀ (p_site − p_support) − p0
        d0 = site_xpos[s, 0] - hp[0]
        d1 = site_xpos[s, 1] - hp[1]
        d2 = site_xpos[s, 2] - hp[2]
        dp0 = hm[0] * d0 + hm[3] * d1 + hm[6] * d2 - p0[i, 0]
        dp1 = hm[1] * d0 + hm[4] * d1 + hm[7] * d2 - p0[i, 1]
        dp2 = hm[2] * d0 + hm[5] * d1 + hm[8] * d2 - p0[i, 2]
        vals[3, i] = np.hypot(dp0, dp1)
        vals[4, i] = dp2
        # trace(r0ᵀ hmᵀ R_site) = Σ_rc r0[r, c] (hmᵀ R_site)[r, c]
        sm = site_xmat[s]
        tr = 0.0
        for r in range(3):
            for c in range(3):
                rc = hm[r] * sm[c] + hm[3 + r] * sm[3 + c] + hm[6 + r] * sm[6 + c]
                tr += r0[i, r, c] * rc
        vals[5, i] = min(max((tr - 1.0) / 2.0, -1.0), 1.0)
        # the CoP in the world: p_site + R_site (cx, cy, 0)
        block[i, 0] = site_xpos[s, 0] + (sm[0] * cx + sm[1] * cy)
        block[i, 1] = site_xpos[s, 1] + (sm[3] * cx + sm[4] * cy)
        block[i, 2] = vals[1, i]
        block[i, 3] = n
        block[i, 4] = vals[3, i]
        block[i, 5] = dp2


def _prop_loops(
    xpos: Any,
    xmat: Any,
    cvel: Any,
    subtree_com: Any,
    geom_xpos: Any,
    geom_xmat: Any,
    board: int,
    roller: int,
    roller_root: int,
    geoms: Any,
    half: Any,
    out: Any,
) -> None:
    """Fill ``out`` (6,) with :meth:`World.prop_state`'s values: board angle, board rate,
    roller x, roller x-rate, roller position along the plank, the plank's lowest
    corner; ``roller < 0``: no roller (zeros); ``board < 0``: no plank (World.prop_state's
    zeros and an infinite lowest corner)."""
    if board < 0:
        for i in range(5):
            out[i] = 0.0
        out[5] = np.inf
        return
    bm = xmat[board]
    out[0] = np.arctan2(-bm[6], bm[0])
    out[1] = cvel[board, 1]  # mj_objectVelocity's angular part, world frame: cvel's own
    lowest = np.inf
    for j in range(geoms.shape[0]):
        g = geoms[j]
        gm = geom_xmat[g]
        z = geom_xpos[g, 2] - (abs(gm[6]) * half[j, 0] + abs(gm[7]) * half[j, 1] + abs(gm[8]) * half[j, 2])
        lowest = min(lowest, z)
    out[5] = lowest
    if roller < 0:
        out[2] = 0.0
        out[3] = 0.0
        out[4] = 0.0
        return
    rp = xpos[roller]
    out[2] = rp[0]
    # mj_objectVelocity (world frame): v_lin = cvel_lin − (p − c_subtree) × ω
    c = subtree_com[roller_root]
    w = cvel[roller]
    d1 = rp[1] - c[1]
    d2 = rp[2] - c[2]
    out[3] = w[3] - (d1 * w[2] - d2 * w[1])
    bp = xpos[board]
    out[4] = bm[0] * (rp[0] - bp[0]) + bm[3] * (rp[1] - bp[1]) + bm[6] * (rp[2] - bp[2])


_prop_kernel: Any = _compiled.njit(_prop_loops) if _numba is not None else None


class PropMonitor:
    """Per-tick :meth:`World.prop_state <ipcontrol.world.world.World.prop_state>` of one
    plant world in one compiled call (equal to round-off: the 3 x 3 products and the
    spatial-velocity transform are written out; ``tests/test_sim_monitor.py``).

    Args:
        world: the plant's world.
        compiled: use the numba kernel when available (else ``world.prop_state``).
    """

    def __init__(self, world: World, compiled: bool = True) -> None:
        m = world.model
        self.world = world
        self.compiled = bool(compiled) and _prop_kernel is not None
        if not self.compiled:
            return
        self._out = np.empty(6)
        if not world.has_board:  # the kernel's no-plank values
            self._board, self._roller, self._root = -1, -1, 0
            self._geoms, self._half = np.zeros(0, dtype=np.int64), np.zeros((0, 3))
            return
        self._board = int(m.body("board").id)
        self._roller = int(m.body("roller").id) if world.has_roller else -1
        self._root = int(m.body_rootid[self._roller]) if self._roller >= 0 else 0
        geoms = [
            g for g in range(m.ngeom) if m.geom_bodyid[g] == self._board and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        ]
        self._geoms = np.array(geoms, dtype=np.int64)
        self._half = np.array([m.geom_size[g] for g in geoms], dtype=float).reshape(-1, 3)

    def state(self, data: mujoco.MjData, out: np.ndarray | None = None) -> PropState:
        """The prop state at the current kinematics and velocities of ``data``.

        Args:
            out: (6,) array to fill with its values in :class:`PropState`'s order (e.g.
                a view of the trace row)."""
        if not self.compiled:
            prop = self.world.prop_state(data)
            if out is not None:
                out[:] = (
                    prop.board_angle,
                    prop.board_rate,
                    prop.roller_x,
                    prop.roller_xdot,
                    prop.roller_on_board,
                    prop.board_lowest_z,
                )
            return prop
        out = self._out if out is None else out
        _prop_kernel(
            data.xpos,
            data.xmat,
            data.cvel,
            data.subtree_com,
            data.geom_xpos,
            data.geom_xmat,
            self._board,
            self._roller,
            self._root,
            self._geoms,
            self._half,
            out,
        )
        return PropState(*out.tolist())


_kernel: Any = _compiled.njit(_feet_loops) if _numba is not None else None


class FootMonitor:
    """Per-tick foot status and world CoPs of one plant world (module docstring).

    Args:
        world: the plant's world (two soles, left then right).
        compiled: use the numba kernel when available (else :func:`foot_status`).
    """

    def __init__(self, world: World, compiled: bool = True) -> None:
        sides = tuple(world.sole_sites)
        if sides != ("left", "right"):
            raise ValueError(f"FootMonitor expects the soles left, right; the world has {sides}")
        self.world = world
        self.compiled = bool(compiled) and _kernel is not None
        self._sites = np.array([world.sole_sites[s] for s in sides], dtype=np.int64)
        self._support = int(world.support_body)
        self._p0 = np.array([world.sole_in_support[s][0] for s in sides], dtype=float)
        self._r0 = np.ascontiguousarray(np.array([world.sole_in_support[s][1] for s in sides], dtype=float))
        self._hx, self._hy = (float(x) for x in world.sole_half_size)

    def status(
        self, data: mujoco.MjData, forces: np.ndarray, moments: np.ndarray, block: np.ndarray | None = None
    ) -> FootStatus:
        """The foot status at the current kinematics of ``data`` from the soles' ground
        wrenches (sole frame, (2, 3) each).

        Args:
            block: (2, 7) array to fill with the trace's per-sole columns (world CoP x,
                y, CoP margin, normal force, slip, lift, tilt), e.g. a view of the row.
        """
        out = np.empty((2, 7)) if block is None else block
        if not self.compiled:
            feet = foot_status(self.world, data, forces, moments)
            for i, sid in enumerate(self._sites):
                p = data.site_xpos[sid] + data.site_xmat[sid].reshape(3, 3) @ np.array([*feet.cop[i], 0.0])
                out[i] = (
                    p[0],
                    p[1],
                    feet.cop_margin[i],
                    feet.normal_force[i],
                    feet.slip[i],
                    feet.lift[i],
                    feet.tilt[i],
                )
            return feet
        vals = np.empty((6, 2))
        cop = np.empty((2, 2))
        _kernel(
            forces,
            moments,
            data.site_xpos,
            data.site_xmat,
            data.xpos,
            data.xmat,
            self._sites,
            self._support,
            self._p0,
            self._r0,
            self._hx,
            self._hy,
            vals,
            cop,
            out,
        )
        tilt = np.arccos(vals[5])
        vals[5] = tilt
        out[:, 6] = tilt
        return FootStatus(vals[0], cop, vals[1], vals[2], vals[3], vals[4], vals[5])


# failure reasons of the compiled tick check, by code (0: none; the contact plant's
# foot checks stay in Python: they read the sole tilt, NumPy's ``arccos``)
_TICK_REASONS: tuple[str | None, ...] = (
    None,
    "non_finite_state",
    "simulator_unstable",
    "pelvis_low",
    "board_touched_floor",
    "roller_left_board",
    "roller_unloaded",
    "foot_lifted",
    "foot_rolled",
    "foot_slipped",
)


def _tick_loops(
    forces: Any,
    moments: Any,
    plate_fz: float,
    unstable: bool,
    qpos: Any,
    qvel: Any,
    ctrl: Any,
    xpos: Any,
    xmat: Any,
    site_xpos: Any,
    site_xmat: Any,
    cvel: Any,
    subtree_com: Any,
    geom_xpos: Any,
    geom_xmat: Any,
    cfrc_int: Any,
    ip: Any,
    fp: Any,
    p0: Any,
    r0: Any,
    geoms: Any,
    half: Any,
    vals: Any,
    cop: Any,
    block: Any,
    prop: Any,
) -> int:
    """:func:`_feet_loops`, :func:`_prop_loops` and :meth:`FailureDetector.check`'s
    tests in one call; returns the failure code (:data:`_TICK_REASONS`).

    ``ip``: sole sites (2), support, board, roller, roller root, pelvis, has roller,
    ideal plant; ``fp``: sole half sizes (2), then the thresholds: pelvis height, board
    clearance, board half length, roller load, foot load, CoP margin, friction."""
    _kernel(forces, moments, site_xpos, site_xmat, xpos, xmat, ip[0:2], ip[2], p0, r0, fp[0], fp[1], vals, cop, block)
    _prop_kernel(xpos, xmat, cvel, subtree_com, geom_xpos, geom_xmat, ip[3], ip[4], ip[5], geoms, half, prop)
    for arr in (qpos, qvel, ctrl):
        for i in range(arr.shape[0]):
            if not np.isfinite(arr[i]):
                return 1
    if unstable:
        return 2
    if xpos[ip[6], 2] < fp[2]:
        return 3
    ideal = ip[8] != 0
    if ip[7] != 0:
        if prop[5] < fp[3]:
            return 4
        if abs(prop[4]) > fp[4]:
            return 5
        if ideal:
            b = ip[3]
            load = cfrc_int[b, 3] * xmat[b, 2] + cfrc_int[b, 4] * xmat[b, 5] + cfrc_int[b, 5] * xmat[b, 8]
            if plate_fz < fp[5] or load < fp[5]:
                return 6
    if ideal:
        if vals[0, 0] < fp[6] or vals[0, 1] < fp[6]:
            return 7
        if vals[1, 0] < fp[7] or vals[1, 1] < fp[7]:
            return 8
        if vals[2, 0] > fp[8] or vals[2, 1] > fp[8]:
            return 9
    return 0


_tick_kernel: Any = _compiled.njit(_tick_loops) if _numba is not None else None


class TickMonitor:
    """The trial loop's per-tick monitoring of one plant: foot status and sole CoPs
    (:class:`FootMonitor`), prop state (:class:`PropMonitor`) and the failure checks
    (:meth:`FailureDetector.check <ipcontrol.sim.failures.FailureDetector.check>`) in
    one compiled call on persistent views of the plant's ``MjData`` -- the same
    arithmetic as the two monitors' kernels (the trace columns bit for bit theirs) and
    the same tests in the same order as the detector (the plank's normal load is
    written out, so it equals the detector's to round-off; tested against both).
    Without numba it calls the monitors and the detector.

    Args:
        world: the plant's world.
        detector: the trial's failure detector (its thresholds).
        data: the plant's ``MjData`` (the views are taken once).
        compiled: use the kernel when available.
    """

    def __init__(self, world: World, detector: Any, data: mujoco.MjData, compiled: bool = True) -> None:
        self.world, self.detector, self.data = world, detector, data
        self.feet = FootMonitor(world, compiled)
        self.props = PropMonitor(world, compiled)
        self.compiled = bool(compiled) and _tick_kernel is not None and self.feet.compiled and self.props.compiled
        if not self.compiled:
            return
        th, f, p = detector.th, self.feet, self.props
        pelvis = world.body_id("pelvis")
        self._ip = np.array(
            [
                *f._sites,
                f._support,
                p._board,
                p._roller,
                p._root,
                pelvis,
                int(bool(world.has_roller)),
                int(world.plant == "ideal"),
            ],
            dtype=np.int64,
        )
        self._fp = np.array(
            [
                f._hx,
                f._hy,
                th.pelvis_min_height_m * world.props.scale,  # sized for the robot
                th.board_floor_clearance_m,
                world.board_half_length,
                th.roller_min_normal_force_n,
                th.min_normal_force_n,
                th.cop_margin_m,
                th.friction_coefficient,
            ],
            dtype=float,
        )
        d = data
        self._views = (
            d.qpos,
            d.qvel,
            d.ctrl,
            d.xpos,
            d.xmat,
            d.site_xpos,
            d.site_xmat,
            d.cvel,
            d.subtree_com,
            d.geom_xpos,
            d.geom_xmat,
            d.cfrc_int,
        )
        self._vals = np.empty((6, 2))
        self._cop = np.empty((2, 2))
        self._ideal = world.plant == "ideal"

    def check(
        self,
        forces: np.ndarray,
        moments: np.ndarray,
        plate_force_z: float,
        unstable: bool,
        block: np.ndarray,
        prop_out: np.ndarray,
    ) -> str | None:
        """Write the tick's per-sole trace columns into ``block`` (2, 7) and the prop
        state into ``prop_out`` (6,), and return the first failure reason that applies
        (``None``: none) -- what :meth:`FootMonitor.status`, :meth:`PropMonitor.state`
        and :meth:`FailureDetector.check` give together."""
        if not self.compiled:
            feet = self.feet.status(self.data, forces, moments, block)
            prop = self.props.state(self.data, prop_out)
            return self.detector.check(self.data, feet, prop, plate_force_z, unstable)  # type: ignore[no-any-return]
        vals = self._vals
        code = _tick_kernel(
            forces,
            moments,
            float(plate_force_z),
            bool(unstable),
            *self._views,
            self._ip,
            self._fp,
            self.feet._p0,
            self.feet._r0,
            self.props._geoms,
            self.props._half,
            vals,
            self._cop,
            block,
            prop_out,
        )
        tilt = np.arccos(vals[5])
        vals[5] = tilt
        block[:, 6] = tilt
        if code or self._ideal:
            return _TICK_REASONS[code]
        # the contact plant's foot checks, as FailureDetector.check
        th = self.detector.th
        if vals[4, 0] > th.foot_lift_m or vals[4, 1] > th.foot_lift_m:
            return "foot_lifted"
        lim = self.detector.tilt_limit
        if tilt[0] > lim or tilt[1] > lim:
            return "foot_rolled"
        if vals[3, 0] > th.foot_slip_m or vals[3, 1] > th.foot_slip_m:
            return "foot_slipped"
        return None
