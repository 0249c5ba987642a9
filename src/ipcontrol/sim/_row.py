"""The trace row's per-tick state columns and the measurement's columns, each in one
compiled call (numba; copies and comparisons only, so bit for bit the NumPy code,
which the tests compare them with); without numba :func:`write_state_row` takes
NumPy and :data:`_measurement_kernel` is None (the runner then concatenates).

Each write also runs the tick's checks on what it wrote in the same call
(:func:`write_state_row_checked`: the torques' finiteness and limits;
:data:`_measurement_checked_kernel`: the readings' finiteness and the stale rule), the
loops of :func:`~ipcontrol.sim.faults.beyond_limits`,
:func:`~ipcontrol._compiled.all_finite` and :meth:`StaleDetector.check
<ipcontrol.sim.faults.StaleDetector.check>` -- one compiled call per group instead of
three."""

from __future__ import annotations

from typing import Any

import numpy as np

from ipcontrol import _compiled
from ipcontrol.sim.faults import _stale_kernel, beyond_limits

_numba: Any = _compiled._numba


def _state_row_loops(
    row: Any,
    now: float,
    qpos: Any,
    qvel: Any,
    aq: Any,
    av: Any,
    tau: Any,
    lo: Any,
    hi: Any,
    com: Any,
    push: float,
    plate_fz: float,
    plate_cop_x: float,
    at: Any,
) -> bool:
    """The trace row's state columns (:func:`write_state_row`); returns whether every
    torque is finite."""
    q0, v0, t0, p0, c0, u0 = at[0], at[1], at[2], at[3], at[4], at[5]
    n = row.shape[0]
    if (
        q0 + aq.shape[0] > n
        or v0 + av.shape[0] > n
        or t0 + tau.shape[0] > n
        or p0 + qpos.shape[0] > n
        or c0 + 3 > n
        or u0 + 3 > n
        or lo.shape[0] < tau.shape[0]
        or hi.shape[0] < tau.shape[0]
        or com.shape[0] < 3
    ):
        raise ValueError("write_state_row: the row is too short for its column offsets, or lo/hi for tau")
    row[0] = now
    for i in range(aq.shape[0]):
        row[q0 + i] = qpos[aq[i]]
    for i in range(av.shape[0]):
        row[v0 + i] = qvel[av[i]]
    finite = True
    for i in range(tau.shape[0]):
        x = tau[i]
        if not np.isfinite(x):
            finite = False
        # np.clip's arithmetic: max(x, lo) then min(·, hi), a NaN kept
        y = x if (x != x or x > lo[i]) else lo[i]
        row[t0 + i] = y if (y != y or y < hi[i]) else hi[i]
    for i in range(qpos.shape[0]):
        row[p0 + i] = qpos[i]
    for i in range(3):
        row[c0 + i] = com[i]
    row[u0] = push
    row[u0 + 1] = plate_fz
    row[u0 + 2] = plate_cop_x
    return finite


_row_kernel: Any = _compiled.njit(_state_row_loops) if _numba is not None else None


def write_state_row(
    row: np.ndarray,
    now: float,
    qpos: np.ndarray,
    qvel: np.ndarray,
    aq: np.ndarray,
    av: np.ndarray,
    tau: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    com: np.ndarray,
    push: float,
    plate_fz: float,
    plate_cop_x: float,
    at: np.ndarray,
    compiled: bool = True,
) -> bool:
    """Write a tick's state columns into the trace row: ``row[0] = now``, the actuated
    joints' positions ``qpos[aq]`` and velocities ``qvel[av]``, the torques clipped to
    ``[lo, hi]`` (``np.clip``'s values, NaN kept), ``qpos``, the CoM and ``(push,
    plate_fz, plate_cop_x)``, at the column offsets ``at`` (q, v, tau, qpos, com,
    push); returns ``np.isfinite(tau).all()``.  One compiled call when numba is
    installed (the same values bit for bit: copies and comparisons only), else NumPy."""
    if compiled and _row_kernel is not None:
        return bool(_row_kernel(row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop_x, at))
    q0, v0, t0, p0, c0, u0 = (int(x) for x in at)
    row[0] = now
    np.take(qpos, aq, out=row[q0 : q0 + len(aq)])
    np.take(qvel, av, out=row[v0 : v0 + len(av)])
    np.clip(tau, lo, hi, out=row[t0 : t0 + len(tau)])
    row[p0 : p0 + len(qpos)] = qpos
    row[c0 : c0 + 3] = com
    row[u0 : u0 + 3] = (push, plate_fz, plate_cop_x)
    return bool(np.isfinite(tau).all())


ROW_FINITE = 1
"""Flag of :func:`write_state_row_checked` and :data:`_measurement_checked_kernel`:
every value checked is finite."""
ROW_FLAGGED = 2
"""Flag of :func:`write_state_row_checked`: a torque beyond its limit; of
:data:`_measurement_checked_kernel`: a stale channel."""


def _state_row_checked_loops(
    row: Any,
    now: float,
    qpos: Any,
    qvel: Any,
    aq: Any,
    av: Any,
    tau: Any,
    lo: Any,
    hi: Any,
    com: Any,
    push: float,
    plate_fz: float,
    plate_cop_x: float,
    at: Any,
) -> int:
    """:func:`_state_row_loops` and then :func:`~ipcontrol.sim.faults.beyond_limits`'s
    loop (``|tau| > hi``); returns :data:`ROW_FINITE` | :data:`ROW_FLAGGED` bits."""
    finite = _row_kernel(row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop_x, at)
    code = ROW_FINITE if finite else 0
    if beyond_limits(tau, hi):
        code |= ROW_FLAGGED
    return code


def write_state_row_checked(
    row: np.ndarray,
    now: float,
    qpos: np.ndarray,
    qvel: np.ndarray,
    aq: np.ndarray,
    av: np.ndarray,
    tau: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    com: np.ndarray,
    push: float,
    plate_fz: float,
    plate_cop_x: float,
    at: np.ndarray,
    compiled: bool = True,
) -> tuple[bool, bool]:
    """:func:`write_state_row` and :func:`~ipcontrol.sim.faults.beyond_limits` ``(tau,
    hi)`` in one compiled call (numba; without it, the two functions): returns
    ``(every torque finite, a torque beyond its limit)``."""
    if compiled and _state_row_checked_kernel is not None:
        code = int(
            _state_row_checked_kernel(row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop_x, at)
        )
        return bool(code & ROW_FINITE), bool(code & ROW_FLAGGED)
    finite = write_state_row(
        row, now, qpos, qvel, aq, av, tau, lo, hi, com, push, plate_fz, plate_cop_x, at, compiled=compiled
    )
    return finite, bool(beyond_limits(tau, hi))


def _copy_into(row: Any, n: int, a: Any) -> int:
    """``row[n : n + a.size] = a.ravel()`` (C order); returns the next column."""
    for i in range(a.shape[0]):
        row[n + i] = a[i]
    return n + a.shape[0]


def _copy2_into(row: Any, n: int, a: Any) -> int:
    """:func:`_copy_into` for a 2-D ``a``."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            row[n] = a[i, j]
            n += 1
    return n


def _measurement_loops(
    row: Any,
    n: int,
    stop: int,
    joint_pos: Any,
    joint_vel: Any,
    joint_torque: Any,
    foot_force: Any,
    foot_moment: Any,
    imu_quat: Any,
    imu_gyro: Any,
    imu_accel: Any,
    board_quat: Any,
    board_gyro: Any,
    plate_fz: float,
    plate_cop: Any,
) -> int:
    """The measurement's trace columns ``n:stop`` (the order of
    ``_RowLayout.write_measurement``); returns ``stop``, or -1 (nothing written) when
    the readings' sizes do not fill exactly those columns."""
    size = joint_pos.size + joint_vel.size + joint_torque.size + foot_force.size + foot_moment.size
    size += imu_quat.size + imu_gyro.size + imu_accel.size + board_quat.size + board_gyro.size + 3
    if n + size != stop or stop > row.shape[0] or plate_cop.size < 2:
        return -1
    n = _copy_into(row, n, joint_pos)
    n = _copy_into(row, n, joint_vel)
    n = _copy_into(row, n, joint_torque)
    n = _copy2_into(row, n, foot_force)
    n = _copy2_into(row, n, foot_moment)
    n = _copy_into(row, n, imu_quat)
    n = _copy_into(row, n, imu_gyro)
    n = _copy_into(row, n, imu_accel)
    n = _copy_into(row, n, board_quat)
    n = _copy_into(row, n, board_gyro)
    row[n] = plate_fz
    row[n + 1] = plate_cop[0]
    row[n + 2] = plate_cop[1]
    return n + 3


if _numba is not None:
    _copy_into = _compiled.njit(_copy_into)
    _copy2_into = _compiled.njit(_copy2_into)
_measurement_kernel: Any = _compiled.njit(_measurement_loops) if _numba is not None else None


def _measurement_checked_loops(
    row: Any,
    n: int,
    stop: int,
    joint_pos: Any,
    joint_vel: Any,
    joint_torque: Any,
    foot_force: Any,
    foot_moment: Any,
    imu_quat: Any,
    imu_gyro: Any,
    imu_accel: Any,
    board_quat: Any,
    board_gyro: Any,
    plate_fz: float,
    plate_cop: Any,
    check_stale: bool,
    prev: Any,
    checked: Any,
    armed: Any,
    hit: Any,
) -> int:
    """:func:`_measurement_loops`, then over the columns written ``row[n:stop]`` the
    finiteness check (:func:`~ipcontrol._compiled.all_finite`) and, with
    ``check_stale``, the stale rule (``ipcontrol.sim.faults._stale_loops`` on
    the detector's ``prev, checked, armed, hit``); returns -1 (nothing written or
    checked) when the readings do not fill those columns, else :data:`ROW_FINITE` |
    :data:`ROW_FLAGGED` (stale) bits."""
    end = _measurement_kernel(
        row,
        n,
        stop,
        joint_pos,
        joint_vel,
        joint_torque,
        foot_force,
        foot_moment,
        imu_quat,
        imu_gyro,
        imu_accel,
        board_quat,
        board_gyro,
        plate_fz,
        plate_cop,
    )
    if end != stop:
        return -1
    columns = row[n:stop]
    code = ROW_FINITE
    for i in range(columns.shape[0]):
        if not np.isfinite(columns[i]):
            code = 0
            break
    if check_stale and _stale_kernel(columns, prev, checked, armed, hit):
        code |= ROW_FLAGGED
    return code


_state_row_checked_kernel: Any = _compiled.njit(_state_row_checked_loops) if _numba is not None else None
_measurement_checked_kernel: Any = _compiled.njit(_measurement_checked_loops) if _numba is not None else None
