"""Compiled kernels of the base policy's lean tick (optional: numba).

The same arithmetic as the NumPy lean path (:meth:`GravityCompensator.solve_lean`,
:func:`~ipcontrol.policies.base_pose.output_qp.wrench_map`,
:meth:`OutputQP.solve_wrench`), fused into three compiled functions so one tick makes
three calls instead of ≈ 100 small NumPy/LAPACK calls (each ≈ 1 µs of Python
overhead on matrices of 6-40 rows).  The two small QPs stay with daqp, between the
kernels.  Dense linear algebra is written out (pivoted Householder QR, Cholesky,
triangular solves): the matrices are at most 14 x 40.

``numba`` is optional: without it :data:`AVAILABLE` is False and the policy runs the
NumPy lean path.  Compiled code is cached next to this file (``cache=True``), so only
the first import on a machine pays the compilation (≈ 10 s).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ipcontrol import _compiled

_numba: Any = _compiled._numba

AVAILABLE: bool = _numba is not None
"""Whether numba is installed (the compiled kernels are used by default then)."""


_njit = _compiled.njit


@_njit
def _chol(A: Any) -> Any:
    """Lower Cholesky factor of the SPD matrix A; NaN diagonal on failure."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            L[j, j] = np.nan
            return L
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return L


@_njit
def _fwd(L: Any, B: Any) -> Any:
    """L⁻¹ B (B: n x m)."""
    n, m = B.shape
    X = B.copy()
    for c in range(m):
        for i in range(n):
            t = X[i, c]
            for k in range(i):
                t -= L[i, k] * X[k, c]
            X[i, c] = t / L[i, i]
    return X


@_njit
def _bwd(L: Any, B: Any) -> Any:
    """L⁻ᵀ B (B: n x m)."""
    n, m = B.shape
    X = B.copy()
    for c in range(m):
        for i in range(n - 1, -1, -1):
            t = X[i, c]
            for k in range(i + 1, n):
                t -= L[k, i] * X[k, c]
            X[i, c] = t / L[i, i]
    return X


@_njit
def _qr_q(A: Any, rank: int) -> Any:
    """Full orthogonal Q (m x m) of a Householder QR of A with column pivoting, after
    ``rank`` steps: Q[:, :rank] spans range(A), Q[:, rank:] its orthogonal complement."""
    m, n = A.shape
    R = A.copy()
    Q = np.eye(m)
    v = np.empty(m)
    for j in range(rank):
        best, p = -1.0, j
        for col in range(j, n):
            s = 0.0
            for i in range(j, m):
                s += R[i, col] * R[i, col]
            if s > best:
                best, p = s, col
        if p != j:
            for i in range(m):
                t = R[i, j]
                R[i, j] = R[i, p]
                R[i, p] = t
        nrm = np.sqrt(best)
        if nrm == 0.0:
            continue
        alpha = -nrm if R[j, j] >= 0.0 else nrm
        vv = 0.0
        for i in range(j, m):
            v[i] = R[i, j]
        v[j] -= alpha
        for i in range(j, m):
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        f = 2.0 / vv
        for col in range(j, n):
            s = 0.0
            for i in range(j, m):
                s += v[i] * R[i, col]
            s *= f
            for i in range(j, m):
                R[i, col] -= s * v[i]
        for i in range(m):
            s = 0.0
            for k in range(j, m):
                s += Q[i, k] * v[k]
            s *= f
            for k in range(j, m):
                Q[i, k] -= s * v[k]
    return Q


@_njit
def selector(sole_mat: Any, starts: Any, nc: int) -> Any:
    """The (6 x nc) map from λ to the soles' ``(m_x, m_y, f_z)`` (sole frames), as
    :func:`~ipcontrol.policies.base_pose.output_qp.sole_wrench_selector`."""
    out = np.zeros((6, nc))
    for f in range(2):
        s = starts[f]
        for k in range(3):
            out[3 * f, s + 3 + k] = sole_mat[f, k, 0]
            out[3 * f + 1, s + 3 + k] = sole_mat[f, k, 1]
            out[3 * f + 2, s + k] = sole_mat[f, k, 2]
    return out


@_njit
def gravity_prep(
    M: Any,
    c: Any,
    J: Any,
    jdot_v: Any,
    u_idx: Any,
    a0: int,
    na: int,
    rank: int,
    w: Any,
    sole_mat: Any,
    starts: Any,
    C: Any,
    d: Any,
    out_H: Any,
    out_g: Any,
    out_A: Any,
    out_b: Any,
    out_tau_p: Any,
    out_P: Any,
    out_z: Any,
    out_sel: Any,
) -> Any:
    """The null-space reduction of :meth:`GravityCompensator.solve_lean`.

    Writes into the ``out_*`` buffers: the internal-wrench QP
    ``min ½ zᵀHz − gᵀz  s.t.  A z ≤ b`` (CoP rows; ``λ = λ_p + N z``),
    ``τ = τ_p − P z``, its unconstrained minimiser ``z`` and the sole-wrench selector;
    returns ``(free_ok, ok)``: whether ``z`` satisfies the rows (then it is the QP's
    answer) and False when a factorization failed."""
    nc = J.shape[0]
    sel = selector(sole_mat, starts, nc)
    out_sel[:] = sel
    nun = u_idx.shape[0]
    Ja = np.ascontiguousarray(J[:, a0 : a0 + na])
    ok = True
    if nun > 0:
        Ju = np.empty((nc, nun))
        for i in range(nc):
            for j in range(nun):
                Ju[i, j] = J[i, u_idx[j]]
        Muu = np.empty((nun, nun))
        Mua = np.empty((nun, na))
        cu = np.empty((nun, 1))
        for i in range(nun):
            cu[i, 0] = c[u_idx[i]]
            for j in range(nun):
                Muu[i, j] = M[u_idx[i], u_idx[j]]
            for j in range(na):
                Mua[i, j] = M[u_idx[i], a0 + j]
        Q = _qr_q(Ju, rank)
        Q1 = np.ascontiguousarray(Q[:, :rank])
        N = np.ascontiguousarray(Q[:, rank:])
        L = _chol(Muu)
        if not np.isfinite(L[nun - 1, nun - 1]):
            ok = False
        X = _fwd(L, np.ascontiguousarray(Ju.T) @ Q1)
        y = _fwd(L, cu)
        S = X.T @ X
        rhs = X.T @ y - (jdot_v @ Q1).reshape(rank, 1)
        Ls = _chol(S)
        if rank > 0 and not np.isfinite(Ls[rank - 1, rank - 1]):
            ok = False
        alpha = _bwd(Ls, _fwd(Ls, rhs))
        qdd = np.ascontiguousarray(_bwd(L, X @ alpha - y)[:, 0])
        lam_p = Q1 @ np.ascontiguousarray(alpha[:, 0])
        tau_p = c[a0 : a0 + na] + qdd @ Mua - lam_p @ Ja
    else:
        N = np.eye(nc)
        lam_p = np.zeros(nc)
        tau_p = c[a0 : a0 + na].copy()
    k = N.shape[1]
    P = Ja.T @ N
    WP = np.empty((na, k))
    for i in range(na):
        for j in range(k):
            WP[i, j] = w[i] * P[i, j]
    H = P.T @ WP
    g = WP.T @ tau_p
    A = C @ (sel @ N)
    b = d - C @ (sel @ lam_p)
    z_free = np.zeros(k)
    if k > 0:
        Lh = _chol(H)
        if not np.isfinite(Lh[k - 1, k - 1]):
            ok = False
        z_free = np.ascontiguousarray(_bwd(Lh, _fwd(Lh, g.reshape(k, 1)))[:, 0])
    r = A @ z_free - b
    free_ok = True
    for i in range(r.shape[0]):
        if not r[i] <= 0.0:
            free_ok = False
    out_H[:] = H
    out_g[:] = g
    out_A[:] = A
    out_b[:] = b
    out_tau_p[:] = tau_p
    out_P[:] = P
    out_z[:] = z_free
    return free_ok, ok


@_njit
def _output_core(
    tau_p: Any,
    P: Any,
    z: Any,
    corr: Any,
    err: Any,
    vel: Any,
    nKp: Any,
    Kd: Any,
    J: Any,
    Yt: Any,
    passive: Any,
    bias: Any,
    jdot_v: Any,
    sel: Any,
    a0: int,
    na: int,
    lim: Any,
    C: Any,
    d: Any,
    Hinv: Any,
) -> Any:
    """The computation of :func:`output_prep` and :func:`output_prep_into`."""
    tau_g = tau_p - P @ z + corr
    tau_d = nKp @ err - Kd @ vel + tau_g
    D = J @ Yt.T
    L = _chol(D)
    nc = J.shape[0]
    ok = bool(np.isfinite(L[nc - 1, nc - 1]))
    Z = _bwd(L, _fwd(L, np.ascontiguousarray(sel.T)))
    Ya = np.ascontiguousarray(Yt[:, a0 : a0 + na])
    omega = -(Z.T @ Ya)
    w0 = Z.T @ (-jdot_v - Yt @ (passive - bias))
    w_d = omega @ tau_d + w0
    viol = C @ w_d - d
    excess = -np.inf
    for i in range(na):
        e = abs(tau_d[i]) - lim[i]
        if e > excess:
            excess = e
    if excess <= 0.0 and viol.max() <= 0.0:  # feasible: the six-variable QP is not needed
        return tau_g, tau_d, omega, w0, w_d, viol, excess, np.zeros((0, na)), np.zeros((0, 0)), np.zeros((0, 0)), ok
    OH = omega @ Hinv
    P6 = OH @ omega.T
    return tau_g, tau_d, omega, w0, w_d, viol, excess, OH, P6, C @ P6, ok


@_njit
def output_prep(
    tau_p: Any,
    P: Any,
    z: Any,
    corr: Any,
    err: Any,
    vel: Any,
    nKp: Any,
    Kd: Any,
    J: Any,
    Yt: Any,
    passive: Any,
    bias: Any,
    jdot_v: Any,
    sel: Any,
    a0: int,
    na: int,
    lim: Any,
    C: Any,
    d: Any,
    Hinv: Any,
) -> Any:
    """Gravity torques, ``τ_d``, the wrench map and the feasibility check of
    :meth:`OutputQP.solve_wrench`.

    Returns ``(tau_g, tau_d, omega, w0, w_d, viol, excess, OH, P6, A6, ok)`` with
    ``excess = max(|τ_d| − τ_max)``, ``viol = C w_d − d`` and, for the six-variable
    QP, ``OH = Ω H⁻¹``, ``P6 = Ω H⁻¹ Ωᵀ`` and its rows ``A6 = C P6`` (empty when
    ``τ_d`` is feasible)."""
    return _output_core(
        tau_p, P, z, corr, err, vel, nKp, Kd, J, Yt, passive, bias, jdot_v, sel, a0, na, lim, C, d, Hinv
    )


@_njit
def output_prep_into(
    tau_p: Any,
    P: Any,
    z: Any,
    corr: Any,
    err: Any,
    vel: Any,
    nKp: Any,
    Kd: Any,
    J: Any,
    Yt: Any,
    passive: Any,
    bias: Any,
    jdot_v: Any,
    sel: Any,
    a0: int,
    na: int,
    lim: Any,
    C: Any,
    d: Any,
    Hinv: Any,
    out_tau_d: Any,
    out_omega: Any,
    out_w0: Any,
    out_w_d: Any,
    work_viol: Any,
    work_OH: Any,
    work_P6: Any,
    work_A6: Any,
) -> Any:
    """:func:`output_prep` (the same computation) with its arrays written into the
    ``out_*``/``work_*`` buffers instead of returned -- a compiled function's returned
    arrays each cost a Python object; returns ``(τ_gᵀτ_g, excess, six, ok, violᵀviol,
    max(viol))``, ``six``: whether ``OH``, ``P6``, ``A6`` were computed (``τ_d`` not
    feasible); the maximum is NaN when a row is (as ``ndarray.max``)."""
    tau_g, tau_d, omega, w0, w_d, viol, excess, OH, P6, A6, ok = _output_core(
        tau_p, P, z, corr, err, vel, nKp, Kd, J, Yt, passive, bias, jdot_v, sel, a0, na, lim, C, d, Hinv
    )
    out_tau_d[:] = tau_d
    out_omega[:] = omega
    out_w0[:] = w0
    out_w_d[:] = w_d
    work_viol[:] = viol
    six = OH.shape[0] > 0
    if six:
        work_OH[:] = OH
        work_P6[:] = P6
        work_A6[:] = A6
    vmax = -np.inf
    for i in range(viol.shape[0]):
        x = viol[i]
        if x != x:
            vmax = x
            break
        if x > vmax:
            vmax = x
    return np.dot(tau_g, tau_g), excess, six, ok, np.dot(viol, viol), vmax


@_njit
def output_finish(tau_d: Any, nu: Any, OH: Any, omega: Any, w0: Any, lim: Any, C: Any, d: Any, lim_max: float) -> Any:
    """``x = τ_d + OHᵀ ν``, its wrench, whether it is within the torque bounds, the
    number of active rows and bounds (tolerance as :meth:`OutputQP._daqp`) and
    ``|x − τ_d|``."""
    x = tau_d + nu @ OH
    n = x.shape[0]
    within = True
    for i in range(n):
        if abs(x[i]) > lim[i]:
            within = False
    w = omega @ x + w0
    h = d - C @ w0
    tol = lim_max
    for i in range(h.shape[0]):
        if abs(h[i]) > tol:
            tol = abs(h[i])
    tol *= 1e-9
    cw = C @ w
    n_active = 0
    for i in range(cw.shape[0]):
        if cw[i] >= d[i] - tol:
            n_active += 1
    for i in range(n):
        if abs(x[i]) >= lim[i] - tol:
            n_active += 1
    dx = x - tau_d
    return x, w, within, n_active, np.sqrt(dx @ dx)


@_njit
def lwr1_joints(a: float, gx: Any, inv2h2: float, off: Any, qref: Any, u: Any, c0: Any) -> Any:
    """The one-action pose inflation on the joints (:meth:`PoseInflation.joints`):
    ``q_ref + u a + β₀(a) − c₀``, ``β₀`` the intercept of the Gaussian-weighted linear
    fit of the grid offsets ``off`` (n x nj) at ``a`` (the 2 x 2 normal equations,
    regularised by 1e-12 as :meth:`PoseInflation._lwr`)."""
    n = gx.shape[0]
    nj = off.shape[1]
    w = np.empty(n)
    wx = np.empty(n)
    s0 = 1e-12
    s1 = 0.0
    s2 = 1e-12
    for i in range(n):
        x = gx[i] - a
        wi = np.exp(-x * x * inv2h2)
        w[i] = wi
        wx[i] = wi * x
        s0 += wi
        s1 += wi * x
        s2 += wi * x * x
    det = s0 * s2 - s1 * s1
    ca = s2 / det
    cb = -s1 / det
    out = np.empty(nj)
    for j in range(nj):
        t0 = 0.0
        t1 = 0.0
        for i in range(n):
            t0 += w[i] * off[i, j]
            t1 += wx[i] * off[i, j]
        out[j] = qref[j] + u[j] * a + (ca * t0 + cb * t1 - c0[j])
    return out


@_njit
def base_tick_into(
    M: Any,
    c: Any,
    J: Any,
    jdot_v: Any,
    u_idx: Any,
    a0: int,
    na: int,
    rank: int,
    w: Any,
    sole_mat: Any,
    starts: Any,
    Cg: Any,
    dg: Any,
    g_H: Any,
    g_g: Any,
    g_A: Any,
    g_b: Any,
    g_tau_p: Any,
    g_P: Any,
    g_z: Any,
    g_sel: Any,
    support_qp: bool,
    qpos: Any,
    aq0: int,
    q_des: Any,
    u_disp: Any,
    q_ref_j: Any,
    qvel: Any,
    corr: Any,
    nKp: Any,
    Kd: Any,
    Yt: Any,
    passive: Any,
    bias: Any,
    lim: Any,
    C: Any,
    d: Any,
    Hinv: Any,
    out_tau_d: Any,
    out_omega: Any,
    out_w0: Any,
    out_w_d: Any,
    work_viol: Any,
    work_OH: Any,
    work_P6: Any,
    work_A6: Any,
) -> Any:
    """One compiled tick of the base policy's torques: :func:`gravity_prep` (into the
    ``g_*`` buffers), the pose error ``q[aq0:aq0+na] − q_des`` and, unless the gravity
    kernel failed or its free minimiser violates the CoP rows (``support_qp``: the
    internal-wrench QP is then solved with daqp outside, and :func:`output_prep_into`
    called after it), :func:`output_prep_into` with the velocities ``q̇[a0:a0+na]`` --
    the same kernels, so the same values as the three separate calls -- and the pose
    displacement ``u_dispᵀ (q[aq0:aq0+na] − q_ref_j)`` (0 for an empty ``u_disp``).

    Returns ``(gravity ok, done, errᵀerr, τ_gᵀτ_g, excess, six, output ok, violᵀviol,
    max(viol), pose displacement)``."""
    free_ok, g_ok = gravity_prep(
        M, c, J, jdot_v, u_idx, a0, na, rank, w, sole_mat, starts, Cg, dg, g_H, g_g, g_A, g_b, g_tau_p, g_P, g_z, g_sel
    )
    err = np.empty(na)
    for i in range(na):
        err[i] = qpos[aq0 + i] - q_des[i]
    ee = np.dot(err, err)
    pdisp = 0.0
    if u_disp.shape[0] > 0:
        pdisp = np.dot(u_disp, qpos[aq0 : aq0 + na] - q_ref_j)
    if not g_ok or (support_qp and g_z.shape[0] > 0 and not free_ok):
        return g_ok, False, ee, 0.0, 0.0, False, True, 0.0, 0.0, pdisp
    vel = qvel[a0 : a0 + na]
    gg, excess, six, o_ok, vv, vmax = output_prep_into(
        g_tau_p,
        g_P,
        g_z,
        corr,
        err,
        vel,
        nKp,
        Kd,
        J,
        Yt,
        passive,
        bias,
        jdot_v,
        g_sel,
        a0,
        na,
        lim,
        C,
        d,
        Hinv,
        out_tau_d,
        out_omega,
        out_w0,
        out_w_d,
        work_viol,
        work_OH,
        work_P6,
        work_A6,
    )
    return g_ok, True, ee, gg, excess, six, o_ok, vv, vmax, pdisp
