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
    corner; ``roller < 0``: no roller (zeros)."""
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
        self.compiled = bool(compiled) and _prop_kernel is not None and world.has_board
        if not self.compiled:
            return
        self._board = int(m.body("board").id)
        self._roller = int(m.body("roller").id) if world.has_roller else -1
        self._root = int(m.body_rootid[self._roller]) if self._roller >= 0 else 0
        geoms = [
            g for g in range(m.ngeom) if m.geom_bodyid[g] == self._board and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        ]
        self._geoms = np.array(geoms, dtype=np.int64)
        self._half = np.array([m.geom_size[g] for g in geoms], dtype=float).reshape(-1, 3)
        self._out = np.empty(6)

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
