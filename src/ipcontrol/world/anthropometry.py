"""Anthropometric segment table used to size the humanoid.

Source: P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters", *Journal of Biomechanics* 29(9):1223-1230, 1996, Table 4 (male
subjects; reference stature 1741 mm, reference mass 73.0 kg).  The values below are
transcribed from that table: segment length [mm], mass [% of body mass], position of
the segment centre of mass [% of segment length, measured from the proximal end
named in the table] and the radii of gyration about the sagittal, transverse and
longitudinal axes [% of segment length].

The humanoid is the Sarcos Primus of thesis §1.1 (1.6 m, about 92 kg), so lengths are
scaled by ``stature / 1.741`` and masses by ``mass / 73`` (i.e. the percentages are
applied to the target mass).  ``docs/humanoid.md`` reproduces the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REFERENCE_STATURE_M = 1.741
"""Stature of de Leva's male reference subject [m]."""


@dataclass(frozen=True)
class Segment:
    """One row of the anthropometric table (de Leva 1996, Table 4, males).

    Attributes:
        name: segment name as used in the table.
        length_mm: segment length of the reference subject [mm].
        mass_pct: segment mass [% of total body mass].
        com_pct: centre-of-mass position from the proximal end [% of length].
        r_sagittal_pct: radius of gyration about the sagittal axis [% of length].
        r_transverse_pct: radius of gyration about the transverse axis [% of length].
        r_longitudinal_pct: radius of gyration about the long axis [% of length].
    """

    name: str
    length_mm: float
    mass_pct: float
    com_pct: float
    r_sagittal_pct: float
    r_transverse_pct: float
    r_longitudinal_pct: float


DE_LEVA_MALE: dict[str, Segment] = {
    s.name: s
    for s in (
        Segment("head", 242.9, 6.94, 50.02, 30.3, 31.5, 26.1),  # vertex to C7
        Segment("upper_trunk", 170.7, 15.96, 29.99, 71.6, 45.4, 65.9),
        Segment("middle_trunk", 215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
        Segment("lower_trunk", 145.7, 11.17, 61.15, 61.5, 55.1, 58.7),
        Segment("upper_arm", 281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
        Segment("forearm", 268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
        Segment("hand", 86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
        Segment("thigh", 422.2, 14.16, 40.95, 32.9, 32.9, 14.9),
        Segment("shank", 434.0, 4.33, 44.59, 25.5, 24.9, 10.3),
        Segment("foot", 258.1, 1.37, 44.15, 25.7, 24.5, 12.4),
    )
}
"""The table, keyed by segment name.  Masses sum to 100 % with two arms and legs."""


@dataclass(frozen=True)
class ScaledSegment:
    """A segment scaled to the target body.

    Attributes:
        length: segment length [m].
        mass: segment mass [kg].
        com_from_proximal: distance of the CoM from the proximal end [m].
        inertia_diag: principal moments about the CoM, ordered (sagittal axis,
            transverse axis, longitudinal axis) [kg·m²].
    """

    length: float
    mass: float
    com_from_proximal: float
    inertia_diag: tuple[float, float, float]


def scale_segment(seg: Segment, stature_m: float, mass_kg: float) -> ScaledSegment:
    """Scale one table row to a body of ``stature_m`` [m] and ``mass_kg`` [kg]."""
    length = seg.length_mm * 1e-3 * stature_m / REFERENCE_STATURE_M
    mass = seg.mass_pct * 1e-2 * mass_kg
    radii = np.array([seg.r_sagittal_pct, seg.r_transverse_pct, seg.r_longitudinal_pct]) * 1e-2 * length
    inertia = mass * radii**2
    return ScaledSegment(
        length=length,
        mass=mass,
        com_from_proximal=seg.com_pct * 1e-2 * length,
        inertia_diag=(float(inertia[0]), float(inertia[1]), float(inertia[2])),
    )


def total_mass_fraction() -> float:
    """Sum of mass percentages for a whole body (two arms, two legs) [%]."""
    t = DE_LEVA_MALE
    single = ("head", "upper_trunk", "middle_trunk", "lower_trunk")
    paired = ("upper_arm", "forearm", "hand", "thigh", "shank", "foot")
    return sum(t[s].mass_pct for s in single) + 2 * sum(t[s].mass_pct for s in paired)
