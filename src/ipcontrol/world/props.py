"""The task props: seesaw (thesis §1.1, §6.1.1) and bongo-board (§1.1, §6.2).

Dimensions and masses are chosen to be realistic for the hardware the thesis
describes; every number is a named constant here and is listed in
``docs/worlds.md``.  World frame: x is the robot's lateral axis (towards its right),
y points forward, z up; the long axis of each plank is x.
"""

from __future__ import annotations

import math

# --- seesaw (§1.1: "a board mounted on bearings with a total range of motion of 20
# degrees"; the feet at opposite ends of the plank) --------------------------------
SEESAW_LENGTH_M = 0.90
SEESAW_WIDTH_M = 0.32
SEESAW_THICKNESS_M = 0.03
SEESAW_MASS_KG = 5.2
SEESAW_HALF_RANGE_RAD = math.radians(10.0)
SEESAW_FOOT_SPACING_M = 0.66
SEESAW_PIVOT_HEIGHT_M = (SEESAW_LENGTH_M / 2) * math.sin(SEESAW_HALF_RANGE_RAD) + (SEESAW_THICKNESS_M / 2) * math.cos(
    SEESAW_HALF_RANGE_RAD
)
"""Height of the pivot axis (the plank's centre) so that each end touches the floor
exactly at the 10° limit [m]."""

# --- bongo-board (§6.2: 6 inch PVC roller; 3/8 inch birch plywood plank with
# 1x2 pine strips along its edges) ------------------------------------------------
ROLLER_RADIUS_M = 0.1524 / 2
ROLLER_WALL_M = 0.007
ROLLER_LENGTH_M = 0.45
PVC_DENSITY = 1400.0
BOARD_LENGTH_M = 0.80
BOARD_WIDTH_M = 0.35
BOARD_THICKNESS_M = 0.0095
PLYWOOD_DENSITY = 680.0
STRIP_WIDTH_M = 0.019
STRIP_HEIGHT_M = 0.038
PINE_DENSITY = 500.0
BONGO_FOOT_SPACING_M = 0.50
FORCE_PLATE_SIZE_M = (0.50, 0.50, 0.04)
"""AMTI AccuSway force plate (top area 0.5 x 0.5 m) [m]."""
FORCE_PLATE_PROUD_M = 0.001
"""Height of the plate's top above the surrounding floor [m]: the plate is mounted
almost flush, so a roller that rolls off it drops 1 mm onto the floor."""
FORCE_PLATE_RATE_HZ = 200.0
"""Rate at which the force plate is processed by the control system (§6.2) [Hz]."""


def roller_mass() -> float:
    """Mass of the hollow PVC roller [kg]."""
    ro, ri = ROLLER_RADIUS_M, ROLLER_RADIUS_M - ROLLER_WALL_M
    return PVC_DENSITY * math.pi * (ro**2 - ri**2) * ROLLER_LENGTH_M


def roller_inertia() -> tuple[float, float, float]:
    """Principal inertia of the roller with its axis along y [kg·m²]."""
    m = roller_mass()
    ro, ri = ROLLER_RADIUS_M, ROLLER_RADIUS_M - ROLLER_WALL_M
    axial = 0.5 * m * (ro**2 + ri**2)
    trans = m * (3 * (ro**2 + ri**2) + ROLLER_LENGTH_M**2) / 12
    return trans, axial, trans


def _box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    return m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12


def board_geoms() -> list[tuple[str, tuple[float, float, float], tuple[float, float, float], float]]:
    """The plank's parts as ``(name, centre, half_sizes, mass)`` in the plank frame,
    whose origin is the centre of the plywood's bottom face."""
    t = BOARD_THICKNESS_M
    ply_mass = PLYWOOD_DENSITY * BOARD_LENGTH_M * BOARD_WIDTH_M * t
    parts = [("board_ply", (0.0, 0.0, t / 2), (BOARD_LENGTH_M / 2, BOARD_WIDTH_M / 2, t / 2), ply_mass)]
    long_mass = PINE_DENSITY * BOARD_LENGTH_M * STRIP_WIDTH_M * STRIP_HEIGHT_M
    short_len = BOARD_WIDTH_M - 2 * STRIP_WIDTH_M
    short_mass = PINE_DENSITY * short_len * STRIP_WIDTH_M * STRIP_HEIGHT_M
    zc = t + STRIP_HEIGHT_M / 2
    for i, s in enumerate((1.0, -1.0)):
        y = s * (BOARD_WIDTH_M / 2 - STRIP_WIDTH_M / 2)
        half = (BOARD_LENGTH_M / 2, STRIP_WIDTH_M / 2, STRIP_HEIGHT_M / 2)
        parts.append((f"board_strip_long{i}", (0.0, y, zc), half, long_mass))
        x = s * (BOARD_LENGTH_M / 2 - STRIP_WIDTH_M / 2)
        half = (STRIP_WIDTH_M / 2, short_len / 2, STRIP_HEIGHT_M / 2)
        parts.append((f"board_strip_end{i}", (x, 0.0, zc), half, short_mass))
    return parts


def board_mass() -> float:
    """Total plank mass [kg]."""
    return sum(p[3] for p in board_geoms())


def board_inertial() -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
    """Mass [kg], CoM [m] and full inertia (xx yy zz xy xz yz) [kg·m²] of the plank."""
    parts = board_geoms()
    m = sum(p[3] for p in parts)
    com = [sum(p[3] * p[1][k] for p in parts) / m for k in range(3)]
    ixx = iyy = izz = 0.0
    ixy = ixz = iyz = 0.0
    for _, c, h, mi in parts:
        bx, by, bz = _box_inertia(mi, 2 * h[0], 2 * h[1], 2 * h[2])
        dx, dy, dz = (c[k] - com[k] for k in range(3))
        ixx += bx + mi * (dy**2 + dz**2)
        iyy += by + mi * (dx**2 + dz**2)
        izz += bz + mi * (dx**2 + dy**2)
        ixy -= mi * dx * dy
        ixz -= mi * dx * dz
        iyz -= mi * dy * dz
    return m, (com[0], com[1], com[2]), (ixx, iyy, izz, ixy, ixz, iyz)


def seesaw_inertia() -> tuple[float, float, float]:
    """Principal inertia of the seesaw plank about its centre [kg·m²]."""
    return _box_inertia(SEESAW_MASS_KG, SEESAW_LENGTH_M, SEESAW_WIDTH_M, SEESAW_THICKNESS_M)
