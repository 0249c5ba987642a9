"""The task props: seesaw (thesis §1.1, §6.1.1) and bongo-board (§1.1, §6.2).

Dimensions and masses are chosen to be realistic for the hardware the thesis
describes; every number is a named constant here and is listed in
``docs/worlds.md``.  World frame: x is the robot's lateral axis (towards its right),
y points forward, z up; the long axis of each plank is x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    return _board_geoms(BOARD_LENGTH_M, BOARD_WIDTH_M)


def _board_geoms(
    length: float, width: float
) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float], float]]:
    t = BOARD_THICKNESS_M
    ply_mass = PLYWOOD_DENSITY * length * width * t
    parts = [("board_ply", (0.0, 0.0, t / 2), (length / 2, width / 2, t / 2), ply_mass)]
    long_mass = PINE_DENSITY * length * STRIP_WIDTH_M * STRIP_HEIGHT_M
    short_len = width - 2 * STRIP_WIDTH_M
    short_mass = PINE_DENSITY * short_len * STRIP_WIDTH_M * STRIP_HEIGHT_M
    zc = t + STRIP_HEIGHT_M / 2
    for i, s in enumerate((1.0, -1.0)):
        y = s * (width / 2 - STRIP_WIDTH_M / 2)
        half = (length / 2, STRIP_WIDTH_M / 2, STRIP_HEIGHT_M / 2)
        parts.append((f"board_strip_long{i}", (0.0, y, zc), half, long_mass))
        x = s * (length / 2 - STRIP_WIDTH_M / 2)
        half = (STRIP_WIDTH_M / 2, short_len / 2, STRIP_HEIGHT_M / 2)
        parts.append((f"board_strip_end{i}", (x, 0.0, zc), half, short_mass))
    return parts


def board_mass() -> float:
    """Total plank mass [kg]."""
    return sum(p[3] for p in board_geoms())


def board_inertial() -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
    """Mass [kg], CoM [m] and full inertia (xx yy zz xy xz yz) [kg·m²] of the plank."""
    return _board_inertial(board_geoms())


def _board_inertial(
    parts: list[tuple[str, tuple[float, float, float], tuple[float, float, float], float]],
) -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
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


# --- props sized for a robot -----------------------------------------------------
STAND_FOOT_SPACING_M = 0.20
"""Distance between the sole centres on the flat floor [m]."""


@dataclass(frozen=True)
class PropSizes:
    """The props sized for one robot: the numbers above scaled by ``scale``, the
    robot's leg length over the generated humanoid's (hip-pitch axis to sole, legs
    straight; :func:`ipcontrol.world.robot_mjcf.leg_length`).

    What scales with the robot: every length the robot's size sets -- the foot
    spacings (stand, seesaw, bongo), the seesaw's length and width (so its pivot
    height, which puts each end on the floor at the 10° limit), the bongo-board's
    length and width, the roller's radius and length.  What does not: the materials'
    thicknesses (plank, plywood, strips, roller wall), the densities, the seesaw's
    range and the force plate.  The seesaw's mass scales with its area (``scale²``);
    the bongo-board's and roller's masses follow from their sizes and densities.  At
    ``scale = 1`` (the generated humanoid) every number is the constant above.
    """

    scale: float = 1.0

    def _s(self, value: float) -> float:
        return value * self.scale

    @property
    def stand_foot_spacing(self) -> float:
        return self._s(STAND_FOOT_SPACING_M)

    @property
    def seesaw_length(self) -> float:
        return self._s(SEESAW_LENGTH_M)

    @property
    def seesaw_width(self) -> float:
        return self._s(SEESAW_WIDTH_M)

    @property
    def seesaw_thickness(self) -> float:
        return SEESAW_THICKNESS_M

    @property
    def seesaw_mass(self) -> float:
        return SEESAW_MASS_KG * self.scale * self.scale

    @property
    def seesaw_half_range(self) -> float:
        return SEESAW_HALF_RANGE_RAD

    @property
    def seesaw_foot_spacing(self) -> float:
        return self._s(SEESAW_FOOT_SPACING_M)

    @property
    def seesaw_pivot_height(self) -> float:
        """Height of the pivot axis so that each end touches the floor at the limit [m]."""
        if self.scale == 1.0:
            return SEESAW_PIVOT_HEIGHT_M
        return (self.seesaw_length / 2) * math.sin(SEESAW_HALF_RANGE_RAD) + (SEESAW_THICKNESS_M / 2) * math.cos(
            SEESAW_HALF_RANGE_RAD
        )

    @property
    def roller_radius(self) -> float:
        return self._s(ROLLER_RADIUS_M)

    @property
    def roller_length(self) -> float:
        return self._s(ROLLER_LENGTH_M)

    @property
    def board_length(self) -> float:
        return self._s(BOARD_LENGTH_M)

    @property
    def board_width(self) -> float:
        return self._s(BOARD_WIDTH_M)

    @property
    def bongo_foot_spacing(self) -> float:
        return self._s(BONGO_FOOT_SPACING_M)

    def foot_spacing(self, task: str) -> float:
        """The stance's distance between the sole centres on ``task`` [m]."""
        return {
            "stand": self.stand_foot_spacing,
            "seesaw": self.seesaw_foot_spacing,
            "bongo": self.bongo_foot_spacing,
        }[task]

    def roller_mass(self) -> float:
        """Mass of the hollow PVC roller [kg]."""
        ro, ri = self.roller_radius, self.roller_radius - ROLLER_WALL_M
        return PVC_DENSITY * math.pi * (ro**2 - ri**2) * self.roller_length

    def roller_inertia(self) -> tuple[float, float, float]:
        """Principal inertia of the roller with its axis along y [kg·m²]."""
        m = self.roller_mass()
        ro, ri = self.roller_radius, self.roller_radius - ROLLER_WALL_M
        axial = 0.5 * m * (ro**2 + ri**2)
        trans = m * (3 * (ro**2 + ri**2) + self.roller_length**2) / 12
        return trans, axial, trans

    def board_geoms(self) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float], float]]:
        """The plank's parts (see :func:`board_geoms`)."""
        return _board_geoms(self.board_length, self.board_width)

    def board_inertial(self) -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
        """Mass, CoM and full inertia of the plank (see :func:`board_inertial`)."""
        return _board_inertial(self.board_geoms())

    def seesaw_inertia(self) -> tuple[float, float, float]:
        """Principal inertia of the seesaw plank about its centre [kg·m²]."""
        return _box_inertia(self.seesaw_mass, self.seesaw_length, self.seesaw_width, SEESAW_THICKNESS_M)
