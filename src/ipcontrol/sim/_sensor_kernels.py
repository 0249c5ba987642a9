"""The sensor suite's compiled kernels (numba; :class:`ipcontrol.sim.sensors.SensorSuite`
calls them): one tick's sensor read with its noise, bias, scale and delays applied, the
force plate's load and centre of pressure, and the orientation errors' rotations.  Each
is bit for bit the NumPy path of the suite (``tests/test_sensors_kernel.py``); without
numba :data:`COMPILED` is False and the suite takes that path."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ipcontrol import _compiled

_numba: Any = _compiled._numba


def _read_loops(
    sd: Any,
    sensor_idx: Any,
    imu_idx: Any,
    soles: Any,
    site_xmat: Any,
    weight: Any,
    scale: Any,
    bias: Any,
    noisy: Any,
    draw: Any,
    std: Any,
    z: Any,
    zero_offsets: Any,
    starts: Any,
    fz: float,
    cop0: float,
    cop1: float,
    out: Any,
    ff: Any,
    fm: Any,
) -> None:
    """One tick of :meth:`SensorSuite.read`'s arithmetic, element by element in the
    order of its NumPy path (so the same numbers bit for bit): the soles' ground
    wrenches into ``ff``/``fm`` (2, 3), every linear group's raw value into ``out``,
    then ``value·scale + bias``, the white noise and the joint zero offsets.

    ``soles`` is (2, 3): force address, torque address, site id per sole; ``starts``
    the starts of joint_pos (the three joint groups side by side), foot_force,
    foot_moment, the IMU rates, plate_force and plate_cop in ``out``.  The sole
    weight's rotation ``R_siteᵀ·w`` is summed in the order r = 0, 1, 2 (``w`` has
    zeros in x and y, so any summation order gives the same value)."""
    j0, f0, m0, i0, p0, c0 = starts[0], starts[1], starts[2], starts[3], starts[4], starts[5]
    for k in range(sensor_idx.shape[0]):
        out[j0 + k] = sd[sensor_idx[k]]
    for i in range(2):
        fa = soles[i, 0]
        ta = soles[i, 1]
        xm = site_xmat[soles[i, 2]]
        for c in range(3):
            rw = xm[c] * weight[0] + xm[3 + c] * weight[1] + xm[6 + c] * weight[2]
            f = -sd[fa + c] - rw
            m = -sd[ta + c]
            ff[i, c] = f
            fm[i, c] = m
            out[f0 + 3 * i + c] = f
            out[m0 + 3 * i + c] = m
    for k in range(imu_idx.shape[0]):
        out[i0 + k] = sd[imu_idx[k]]
    out[p0] = fz
    out[c0] = cop0
    out[c0 + 1] = cop1
    for k in range(out.shape[0]):
        out[k] = out[k] * scale[k] + bias[k]
    for k in range(noisy.shape[0]):
        out[noisy[k]] = out[noisy[k]] + std[k] * z[draw[k]]
    for k in range(zero_offsets.shape[0]):
        out[j0 + k] = out[j0 + k] + zero_offsets[k]


_read_kernel: Any = _compiled.njit(_read_loops) if _numba is not None else None


def _plate_loops(sd: Any, fa: int, ta: int, rot: Any, p: Any, o: Any, out: Any) -> None:
    """:meth:`SensorSuite.true_plate` in one call: ``out = (load, CoP x, CoP y)`` --
    its operations in its order (the two rotations ``np.dot``, the same BLAS routine
    as its ``@``), so the same values bit for bit."""
    f = np.dot(rot, sd[fa : fa + 3])
    t = np.dot(rot, sd[ta : ta + 3])
    r0, r1, r2 = p[0] - o[0], p[1] - o[1], p[2] - o[2]
    f0, f1, f2 = f[0], f[1], f[2]
    t0x = t[0] + (r1 * f2 - r2 * f1)
    t0y = t[1] + (r2 * f0 - r0 * f2)
    if abs(f2) < 1e-6:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        return
    out[0] = abs(f2)
    out[1] = -t0y / f2
    out[2] = t0x / f2


_plate_kernel: Any = _compiled.njit(_plate_loops) if _numba is not None else None


def _noise_rotation_loops(std: Any, z: Any, z0: Any, out: Any) -> bool:
    """The white-noise rotations of the orientation groups in one call: row ``g`` of
    ``out`` (groups, 4) is the quaternion of the rotation vector ``std[g]·z[z0[g]:z0[g]
    + 3]`` (rows where ``std[g]`` is zero are not written).  The arithmetic of
    :meth:`SensorSuite._quat`'s NumPy code and ``mju_axisAngle2Quat`` (its C source
    written out: ``cos``/``sin`` of half the angle, the axis times the sine) in their
    order, the angle's ``rotvec·rotvec`` a ``np.dot`` (the BLAS routine of NumPy's
    ``dot``): the same values bit for bit (tested against that code).
    False when an angle is exactly zero (the caller then takes the NumPy path)."""
    for g in range(std.shape[0]):
        if std[g] == 0.0:
            continue
        rotvec = std[g] * z[z0[g] : z0[g] + 3]
        angle = math.sqrt(np.dot(rotvec, rotvec))
        if angle == 0.0:
            return False
        s = math.sin(angle * 0.5)
        out[g, 0] = math.cos(angle * 0.5)
        out[g, 1] = (rotvec[0] / angle) * s
        out[g, 2] = (rotvec[1] / angle) * s
        out[g, 3] = (rotvec[2] / angle) * s
    return True


_noise_rotation_kernel: Any = _compiled.njit(_noise_rotation_loops) if _numba is not None else None


def _tick_loops(
    sd: Any,
    plate: Any,
    plate_xmat: Any,
    plate_xpos: Any,
    plate_origin: Any,
    hold: Any,
    time: float,
    period: float,
    truth: Any,
    sensor_idx: Any,
    imu_idx: Any,
    soles: Any,
    site_xmat: Any,
    weight: Any,
    scale: Any,
    bias: Any,
    noisy: Any,
    draw: Any,
    std: Any,
    z: Any,
    zero_offsets: Any,
    starts: Any,
    out: Any,
    ff: Any,
    fm: Any,
    quat_std: Any,
    quat_z0: Any,
    quat_rot: Any,
) -> bool:
    """:meth:`SensorSuite.read`'s compiled arithmetic in one call, in its order: the
    true plate load and CoP into ``truth`` (:func:`_plate_loops`; zeros where
    ``plate`` = (force address, torque address) is (-1, -1): no plate), the plate's
    zero-order hold ``hold`` = (next sample time, load, CoP x, CoP y) -- the NumPy
    path's ``_plate_next`` and ``_plate_hold``, the same comparison and sum --, then
    :func:`_read_loops` and :func:`_noise_rotation_loops` (returns its flag)."""
    if plate[0] >= 0:
        _plate_kernel(sd, plate[0], plate[1], plate_xmat, plate_xpos, plate_origin, truth)
    else:
        truth[0] = 0.0
        truth[1] = 0.0
        truth[2] = 0.0
    if time + 1e-12 >= hold[0]:
        hold[1] = truth[0]
        hold[2] = truth[1]
        hold[3] = truth[2]
        hold[0] += period
    _read_kernel(
        sd,
        sensor_idx,
        imu_idx,
        soles,
        site_xmat,
        weight,
        scale,
        bias,
        noisy,
        draw,
        std,
        z,
        zero_offsets,
        starts,
        hold[1],
        hold[2],
        hold[3],
        out,
        ff,
        fm,
    )
    return _noise_rotation_kernel(quat_std, z, quat_z0, quat_rot)  # type: ignore[no-any-return]


_tick_kernel: Any = _compiled.njit(_tick_loops) if _numba is not None else None

COMPILED: bool = _read_kernel is not None
"""Whether :meth:`SensorSuite.read` uses its compiled kernels (numba installed)."""
