"""Linear robustness screen of the receding-horizon policy with its offset-free observer.

Away from its bounds the RHC on a single linear model is a linear feedback: the first
action of the unconstrained condensed QP, ``u0 = −k_x x̂ − k_u (u_prev + d̂_u) − d̂_u``
(``H U = −(L_x x₀ + L_u u_prev)`` about the target, in the disturbance-shifted action of
``solve(..., action_offset=d̂_u)``).  Closed with the steady-state
:class:`~ipcontrol.policies.rhc.observer.BiasObserver` (built on the *controller's*
model) around a *true* per-tick plant ``x' = F x + G u``, the loop is one linear map per
tick on ``(x, z, u_prev)``; its spectral radius says whether the design survives that
model error (small disturbances, bounds inactive).

Used to diagnose the §6.3 mass-error failures: with the true plant the nominal task
model and the controller built on a mass-perturbed one, the sign of the growth rate
predicted which trials fail (docs/rhc.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc.controller import RecedingHorizonController
from ipcontrol.policies.rhc.observer import BiasObserver

FloatArray = np.ndarray


@dataclass(frozen=True)
class LoopSpectrum:
    """The dominant mode of the linearised closed loop.

    Attributes:
        growth_per_s: ``ln|λ|/dt`` of the largest eigenvalue (> 0: unstable).
        frequency_hz: its oscillation frequency (0 for a real mode).
        matrix: the per-tick closed-loop map on ``(x, z, u_prev)``.
    """

    growth_per_s: float
    frequency_hz: float
    matrix: FloatArray


def unconstrained_gains(rhc: RecedingHorizonController) -> tuple[FloatArray, FloatArray]:
    """``(k_x (m, n), k_u (m, m))`` of the first action of the unconstrained QP."""
    qp = rhc._qp
    if qp is None:
        raise InvalidValue("the robustness screen needs an RHC on a fixed (linear) model")
    m = rhc.m
    Hi = np.linalg.inv(qp.H)
    return (Hi @ qp.L_x)[:m], (Hi @ qp.L_u)[:m]


def closed_loop_spectrum(
    rhc: RecedingHorizonController,
    observer: BiasObserver | None,
    F: FloatArray,
    G: FloatArray,
    dt: float | None = None,
) -> LoopSpectrum:
    """The per-tick closed loop of ``rhc`` (+ ``observer``; None: the state is measured
    exactly and fed back directly) around the true plant ``x' = F x + G u`` over one
    tick (``dt``: the observer's by default; needed without an observer); the
    observer's own model may differ from the plant."""
    kx, ku = unconstrained_gains(rhc)
    n, m = rhc.n, rhc.m
    F, G = np.asarray(F, dtype=float), np.asarray(G, dtype=float)
    if F.shape != (n, n) or G.shape != (n, m):
        raise InvalidValue(f"the true plant needs F ({n}, {n}) and G ({n}, {m}); got {F.shape}, {G.shape}")
    if observer is None:
        T = np.zeros((n + m, n + m))
        T[:n, :n] = F - G @ kx
        T[:n, n:] = -G @ ku
        T[n:, :n] = -kx
        T[n:, n:] = -ku
        if dt is None:
            raise InvalidValue("closed_loop_spectrum without an observer needs the tick dt [s]")
    else:
        nz = observer._M.shape[0]
        b = observer.n_bias
        # z_k = M z_{k-1} + N u_{k-1} + K x_k;  u_k = −k_x x̂ − k_u (u_{k-1} + d̂_u) − d̂_u
        Pd = np.zeros((m, nz))
        if observer.n_input:
            Pd[:, n + b :] = np.eye(m)
        Px = np.zeros((n, nz))
        Px[:, :n] = np.eye(n)
        Cz = -kx @ Px - ku @ Pd - Pd  # u_k as a function of z_k
        Cu = -ku  # ... and of u_{k-1}
        K, M, N = observer.K, observer._M, observer._N
        dim = n + nz + m
        T = np.zeros((dim, dim))
        # rows: x_{k+1}, z_k, u_k as functions of (x_k, z_{k-1}, u_{k-1})
        Zx, Zz, Zu = K, M, N
        Ux, Uz, Uu = Cz @ Zx, Cz @ Zz, Cz @ Zu + Cu
        T[:n, :n] = F + G @ Ux
        T[:n, n : n + nz] = G @ Uz
        T[:n, n + nz :] = G @ Uu
        T[n : n + nz, :n] = Zx
        T[n : n + nz, n : n + nz] = Zz
        T[n : n + nz, n + nz :] = Zu
        T[n + nz :, :n] = Ux
        T[n + nz :, n : n + nz] = Uz
        T[n + nz :, n + nz :] = Uu
        dt = observer.dt if dt is None else dt
    ev = np.linalg.eigvals(T)
    i = int(np.argmax(np.abs(ev)))
    return LoopSpectrum(float(np.log(np.abs(ev[i])) / dt), float(abs(np.angle(ev[i])) / dt / (2 * np.pi)), T)
