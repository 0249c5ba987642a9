"""Failure detection: when a trial counts as lost, with a named reason and a time.

Reasons are listed in :data:`ipcontrol.sim.result.FAILURE_REASONS`.  In the ``ideal``
plant a weld cannot let go, so a foot counts as lifted, rolled or slipped as soon as
the wrench its constraint carries would be impossible for a real foot (normal force
below a threshold, CoP outside the sole, tangential force beyond friction); the
rolling constraints likewise need a compressive normal load, and the plank touching
the floor is detected from the geometry.  In the ``contact`` plant the same events
are read from the geometry of the soles relative to their supports.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ipcontrol.sim.config import FailureThresholds
from ipcontrol.world.world import PropState, World


@dataclass(frozen=True)
class FootStatus:
    """Per-foot contact state at one tick (left, right).

    Attributes:
        normal_force: ground normal force on each sole [N].
        cop: centre of pressure in each sole's frame (x forward, y left) [m].
        cop_margin: distance of the CoP inside the nearest sole edge [m]
            (negative: outside).
        tangential_ratio: |tangential force| / normal force.
        slip: sole displacement in its support's plane since the start [m].
        lift: sole height above its stance pose on the support [m].
        tilt: sole tilt relative to its stance orientation on the support [rad].
    """

    normal_force: np.ndarray
    cop: np.ndarray
    cop_margin: np.ndarray
    tangential_ratio: np.ndarray
    slip: np.ndarray
    lift: np.ndarray
    tilt: np.ndarray


def _minimum(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN if either is NaN)."""
    return a if (a != a or a < b) else b


def foot_status(world: World, data: mujoco.MjData, forces: np.ndarray, moments: np.ndarray) -> FootStatus:
    """Evaluate both feet from their ground wrenches (sole frame) and the geometry.

    Computed foot by foot in scalars (the same IEEE operations as the vectorized
    form, without the per-call overhead of two-element arrays;
    ``tests/test_sim_fast_paths.py`` checks it against that form bit for bit)."""
    hx, hy = world.sole_half_size
    vals = np.empty((6, 2))  # normal force, CoP margin, tangential ratio, slip, lift, tilt
    cop = np.empty((2, 2))
    vals[0] = forces[:, 2]
    vals[2] = np.hypot(forces[:, 0], forces[:, 1])
    hp, hmT = data.xpos[world.support_body], data.xmat[world.support_body].reshape(3, 3).T
    for i, (side, sid) in enumerate(world.sole_sites.items()):
        n = float(forces[i, 2])
        safe = n if abs(n) > 1e-9 else 1e-9
        cx, cy = -float(moments[i, 1]) / safe, float(moments[i, 0]) / safe
        cop[i, 0], cop[i, 1] = cx, cy
        vals[1, i] = _minimum(hx - abs(cx), hy - abs(cy))
        vals[2, i] = vals[2, i] / max(abs(safe), 1e-9)
        p0, r0 = world.sole_in_support[side]
        dp = hmT @ (data.site_xpos[sid] - hp) - p0
        r = hmT @ data.site_xmat[sid].reshape(3, 3)
        vals[3, i] = np.hypot(dp[0], dp[1])
        vals[4, i] = dp[2]
        vals[5, i] = np.arccos(min(max((np.trace(r0.T @ r) - 1.0) / 2.0, -1.0), 1.0))
    return FootStatus(vals[0], cop, vals[1], vals[2], vals[3], vals[4], vals[5])


def _below(values: np.ndarray, limit: float) -> bool:
    """``(values < limit).any()``."""
    return any(v < limit for v in values.tolist())


def _above(values: np.ndarray, limit: float) -> bool:
    """``(values > limit).any()``."""
    return any(v > limit for v in values.tolist())


class FailureDetector:
    """Checks the failure conditions every control tick.

    Args:
        world: the plant's world.
        thresholds: failure thresholds.
        tilt_limit_rad: contact plant: sole tilt beyond which the foot has rolled.
    """

    def __init__(self, world: World, thresholds: FailureThresholds, tilt_limit_rad: float = 0.05) -> None:
        self.world = world
        self.th = thresholds
        self.tilt_limit = tilt_limit_rad
        self._pelvis = world.body_id("pelvis")
        self._board = world.body_id("board") if world.has_board else -1
        if world.has_roller and world.plant == "ideal":
            self._pivot = world.model.body("board_pivot").id
        else:
            self._pivot = -1

    def check(
        self, data: mujoco.MjData, feet: FootStatus, prop: PropState, plate_force_z: float, unstable: bool
    ) -> str | None:
        """The first failure reason that applies now, or ``None``."""
        th, w = self.th, self.world
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all() and np.isfinite(data.ctrl).all()):
            return "non_finite_state"
        if unstable:
            return "simulator_unstable"
        if data.xpos[self._pelvis][2] < th.pelvis_min_height_m * w.props.scale:  # sized for the robot
            return "pelvis_low"
        if w.has_roller:
            if prop.board_lowest_z < th.board_floor_clearance_m:
                return "board_touched_floor"
            if abs(prop.roller_on_board) > w.board_half_length:
                return "roller_left_board"
            if w.plant == "ideal" and (
                plate_force_z < th.roller_min_normal_force_n
                or self._board_normal_load(data) < th.roller_min_normal_force_n
            ):
                return "roller_unloaded"
        # per-foot comparisons on Python floats: ``(a < t).any()`` for two feet, NaN
        # comparing False as in NumPy, without two array operations per check
        if w.plant == "ideal":
            if _below(feet.normal_force, th.min_normal_force_n):
                return "foot_lifted"
            if _below(feet.cop_margin, th.cop_margin_m):
                return "foot_rolled"
            if _above(feet.tangential_ratio, th.friction_coefficient):
                return "foot_slipped"
        else:
            if _above(feet.lift, th.foot_lift_m):
                return "foot_lifted"
            if _above(feet.tilt, self.tilt_limit):
                return "foot_rolled"
            if _above(feet.slip, th.foot_slip_m):
                return "foot_slipped"
        return None

    def _board_normal_load(self, data: mujoco.MjData) -> float:
        """Compressive load of the roller on the plank along the plank's normal [N]
        (ideal bongo), from the interaction force between the plank and its pivot."""
        force = data.cfrc_int[self._board][3:6]
        normal = data.xmat[self._board].reshape(3, 3)[:, 2]
        return float(force @ normal)
