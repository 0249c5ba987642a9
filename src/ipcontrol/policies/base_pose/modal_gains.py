"""Linear feedback gains of the base policy (thesis §4.7, §6.4, §7).

The constrained forward dynamics at a reference pose, ``F = s D⁻¹ sᵀ = U Σ Uᵀ``
(:func:`ipcontrol.models.modes.modal_decomposition`), gives independent modes: a
torque along ``U_k`` accelerates the joints along ``U_k`` with ``σ_k``, so
``m_k = 1/σ_k`` is the mode's effective inertia.  Per mode we choose a stiffness
``k_k`` and a damping ``d_k`` and assemble

    Kp = U diag(k) Uᵀ,      Kd = U diag(d) Uᵀ,      τ_fb = −Kp (q − q_des) − Kd q̇.

(``F`` is symmetric, so the thesis's ``V`` equals ``U``; using ``U`` on both sides
keeps the gain matrices symmetric positive semi-definite even where the SVD flips a
sign in the null space.)

``modal`` (the thesis design, the default)
    ``k_k = Kp · k₀ · m_k`` — the thesis's ``Kp = V k_p S⁺ Uᵀ``: every mode gets the
    same natural frequency ``ω = √(Kp·k₀)`` — and ``d_k = Ks · 2 √(k_k m_k)``:
    ``Ks`` is the damping relative to critical, the §6.4 knob.  (The thesis's
    ``Kd = V k_d (S⁺)^½ Uᵀ`` is critical damping only where ``k_k`` is uniform —
    its text says "a uniform stiffness value", its formula scales stiffness by
    inertia; with the formula's stiffness, per-mode critical damping is
    ``∝ m_k``, which is what ``Ks`` refers to in §6.4.)  Per-mode scale factors:
    the thesis halved the gains of the first five modes (here: the five lightest,
    highest-σ, modes — the ones that go unstable first at high gains; their damping
    follows, so they keep the damping ratio ``Ks``) and raised the damping of the
    largest three modes (the three heaviest free modes) by 25 %.
    The constrained modes (σ = 0, the null space of ``Jc``) get the uniform
    effective inertia ``null_inertia`` (default: the median free-mode inertia)
    instead of an infinite one (§4.7, last paragraph).
``diagonal``
    per-joint gains (the thesis's second, rejected design): ``k_i = Kp·k₀·m_i`` and
    ``d_i = Ks·2√(k_i m_i)`` with ``m_i = 1/F_ii`` the inertia seen at joint i.
``lqr``
    LQR in mode space (§7's proposed future work): per mode the double integrator
    ``ẍ_k = σ_k u_k`` with cost ``∫ m_k (q_pos x² + q_vel ẋ²) + r u²/m_k``; the
    continuous Riccati equation per mode gives ``(k_k, d_k)``; ``Kp`` scales q_pos.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ipcontrol.models.modes import ModalDecomposition
from ipcontrol.options import OptionGroup, option

FloatArray = NDArray[np.float64]

GAIN_DESIGNS: tuple[str, ...] = ("modal", "diagonal", "lqr")
"""The feedback designs of :func:`design_gains`."""


@dataclass(frozen=True)
class GainOptions(OptionGroup):
    """Tuning of the feedback gains (the ``gains`` group of the base policy's options)."""

    design: str = option("modal", "feedback design (module docstring)", choices=GAIN_DESIGNS)
    Kp: float = option(10.0, "overall stiffness scale (thesis §6.4's Kp)", gt=0)
    Ks: float = option(1.0, "damping relative to critical (thesis §6.4's Ks)", lo=0)
    stiffness_per_kp: float = option(10.0, "k0: squared natural frequency per unit Kp", unit="1/s²", gt=0)
    soft_modes: int = option(5, "how many of the lightest modes get soft_scale (thesis: 5)", lo=0)
    soft_scale: float = option(0.5, "gain factor of the soft modes (thesis: 0.5)", lo=0)
    heavy_modes: int = option(3, "how many of the heaviest free modes get heavy_damping_scale (thesis: 3)", lo=0)
    heavy_damping_scale: float = option(1.25, "damping factor of the heavy modes (thesis: 1.25)", lo=0)
    null_inertia: float | None = option(
        None, "effective inertia of the constrained modes (none: the median free-mode inertia)", unit="kg·m²", gt=0
    )
    lqr_q_vel: float = option(0.0, "LQR velocity cost per unit inertia (design lqr only)", unit="s²", lo=0)

    def scaled(self, kp: float, kd: float) -> GainOptions:
        """The gains with the stiffness ×``kp`` and the damping ×``kd`` (thesis Fig. 6.5):
        ``Kp·kp`` and, since the modal damping is ``Ks·2√(k m)``, ``Ks·kd/√kp``."""
        return self.replace(Kp=self.Kp * kp, Ks=self.Ks * kd / math.sqrt(kp))


@dataclass(frozen=True)
class FeedbackGains:
    """Joint-space PD gains and how they were built.

    Attributes:
        kp: stiffness matrix (nu x nu) [N·m/rad].
        kd: damping matrix (nu x nu) [N·m·s/rad].
        mode_inertia: effective inertia per mode used in the design (nu,) [kg·m²]
            (``diagonal``: per joint).
        mode_stiffness: per-mode (per-joint) stiffness (nu,) [N·m/rad].
        mode_damping: per-mode (per-joint) damping (nu,) [N·m·s/rad].
        basis: the mode directions (nu x nu, columns; identity for ``diagonal``).
        n_constrained: number of constrained modes (given ``null_inertia``).
        options: the options used.
    """

    kp: FloatArray
    kd: FloatArray
    mode_inertia: FloatArray
    mode_stiffness: FloatArray
    mode_damping: FloatArray
    basis: FloatArray
    n_constrained: int
    options: GainOptions = field(repr=False)

    @property
    def natural_frequency(self) -> FloatArray:
        """Per-mode undamped natural frequency √(k/m) [rad/s]."""
        return np.sqrt(self.mode_stiffness / self.mode_inertia)  # type: ignore[no-any-return]

    @property
    def damping_ratio(self) -> FloatArray:
        """Per-mode damping ratio d / (2√(k m))."""
        return self.mode_damping / (2.0 * np.sqrt(self.mode_stiffness * self.mode_inertia))  # type: ignore[no-any-return]


def _inertias(modes: ModalDecomposition, options: GainOptions) -> FloatArray:
    m = modes.effective_inertia.copy()
    free = m[: modes.rank]
    null = options.null_inertia if options.null_inertia is not None else float(np.median(free))
    m[modes.rank :] = null
    return m


def _assemble(basis: FloatArray, k: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
    kp = (basis * k) @ basis.T
    kd = (basis * d) @ basis.T
    return 0.5 * (kp + kp.T), 0.5 * (kd + kd.T)


def modal_gains(modes: ModalDecomposition, options: GainOptions | None = None) -> FeedbackGains:
    """The thesis's modal PD design (see the module docstring)."""
    opt = options or GainOptions()
    m = _inertias(modes, opt)
    omega2 = opt.Kp * opt.stiffness_per_kp
    k = omega2 * m
    n_soft = min(opt.soft_modes, modes.rank)
    k[:n_soft] *= opt.soft_scale
    d = opt.Ks * 2.0 * np.sqrt(k * m)
    n_heavy = min(opt.heavy_modes, modes.rank)
    d[modes.rank - n_heavy : modes.rank] *= opt.heavy_damping_scale
    kp, kd = _assemble(modes.U, k, d)
    return FeedbackGains(kp, kd, m, k, d, modes.U.copy(), modes.n_constrained, opt)


def diagonal_gains(modes: ModalDecomposition, options: GainOptions | None = None) -> FeedbackGains:
    """Per-joint PD gains from the inertia ``1/F_ii`` seen at each joint."""
    opt = options or GainOptions()
    Fd = np.diag(modes.forward)
    m = 1.0 / np.maximum(Fd, 1e-12 * float(np.max(Fd)))
    k = opt.Kp * opt.stiffness_per_kp * m
    d = opt.Ks * 2.0 * np.sqrt(k * m)
    eye = np.eye(m.shape[0])
    return FeedbackGains(np.diag(k), np.diag(d), m, k, d, eye, 0, opt)


def modal_lqr_gains(modes: ModalDecomposition, options: GainOptions | None = None) -> FeedbackGains:
    """LQR per mode (§7): Riccati solution of each mode's double integrator."""
    opt = options or GainOptions()
    m = _inertias(modes, opt)
    q_pos = (opt.Kp * opt.stiffness_per_kp) ** 2
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    k = np.empty_like(m)
    d = np.empty_like(m)
    for i, mi in enumerate(m):
        B = np.array([[0.0], [1.0 / mi]])
        Q = mi * np.diag([q_pos, opt.lqr_q_vel])
        R = np.array([[1.0 / mi]])
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        gain = np.linalg.solve(R, B.T @ P)[0]
        k[i], d[i] = gain
    kp, kd = _assemble(modes.U, k, d)
    return FeedbackGains(kp, kd, m, k, d, modes.U.copy(), modes.n_constrained, opt)


def design_gains(modes: ModalDecomposition, options: GainOptions | None = None) -> FeedbackGains:
    """Gains for ``options.design`` (one of :data:`GAIN_DESIGNS`)."""
    opt = options or GainOptions()
    return {"modal": modal_gains, "diagonal": diagonal_gains, "lqr": modal_lqr_gains}[opt.design](modes, opt)
