"""Eigen-analysis (thesis §3.7, §3.7.1, §4.7).

- :func:`board_tilt_mode`: among the modes of the constrained forward dynamics
  ``q̈ = s D⁻¹ sᵀ τ`` (:func:`~ipcontrol.models.modes.modal_decomposition`), the
  low-inertia mode that rotates the bongo-board without moving the CoM or the roller
  much (Fig. 3.6); it is offered as the action basis ``board_tilt``.
- :func:`eigen_analysis`: eigenvalues and eigenvectors of a (reduced) linear model,
  each mode classified as unstable/stable, real/oscillating (Table 3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.dynamics import DynamicsModel
from ipcontrol.errors import InvalidValue
from ipcontrol.models.modes import modal_decomposition
from ipcontrol.systems.base import FloatArray, SystemState
from ipcontrol.world.world import World

BOARD_TILT_MAX_FRACTION = 0.05
"""A board-tilt mode may move the lateral CoM and the roller by at most this fraction
of the motion of the plank's end (half-length × tilt)."""


@dataclass(frozen=True)
class BoardTiltMode:
    """The board-rotation mode of Fig. 3.6.

    Attributes:
        index: its index in the modal decomposition (by decreasing σ).
        sigma: its singular value [1/(kg·m²)]; ``effective_inertia`` = 1/σ [kg·m²].
        joint_direction: actuated-joint displacement per radian of board tilt (nu,) [rad/rad].
        torque_direction: the mode's unit torque direction (nu,).
        full_direction: the generalized-coordinate displacement per radian of board
            tilt (nv,), consistent with the constraints to first order.
        com_fraction: |lateral CoM motion| / (half-length × |tilt|).
        roller_fraction: |roller motion| / (half-length × |tilt|).
        candidates: (index, σ, board accel per unit torque, fraction) of every free mode.
    """

    index: int
    sigma: float
    joint_direction: FloatArray
    torque_direction: FloatArray
    full_direction: FloatArray
    com_fraction: float
    roller_fraction: float
    candidates: tuple[tuple[int, float, float, float], ...]

    @property
    def effective_inertia(self) -> float:
        return 1.0 / self.sigma


def _qacc_per_torque(st: object) -> FloatArray:
    M = np.asarray(st.mass_matrix)  # type: ignore[attr-defined]
    Jc = np.asarray(st.jc)  # type: ignore[attr-defined]
    S = np.asarray(st.actuation)  # type: ignore[attr-defined]
    Minv_S = np.linalg.solve(M, S)
    Minv_JcT = np.linalg.solve(M, Jc.T)
    return Minv_S - Minv_JcT @ np.linalg.pinv(Jc @ Minv_JcT, rcond=1e-9, hermitian=True) @ (Jc @ Minv_S)  # type: ignore[no-any-return]


def board_tilt_mode(
    world: World, state: SystemState | None = None, max_fraction: float = BOARD_TILT_MAX_FRACTION
) -> BoardTiltMode:
    """Identify the board-tilt mode at ``state`` (default: the stance at rest).

    Each free mode k of ``F = s D⁻¹ sᵀ`` has torque direction V_k; its full
    generalized acceleration ``q̈_k`` (base and props included) follows from the KKT
    system.  The mode chosen is the one with the largest board angular acceleration
    per unit torque among those whose lateral CoM and roller accelerations are both
    below ``max_fraction`` of the plank end's (half-length × θ̈).

    Raises:
        InvalidValue: the world has no free bongo-board (other task, or the board is
            locked), or no mode qualifies.
    """
    if not world.has_roller:
        raise InvalidValue(f"the board_tilt mode needs the bongo task, not {world.task!r}")
    m = world.model
    if "board_tilt" not in world._prop_joints and "board_free" not in world._prop_joints:
        raise InvalidValue("the board_tilt mode needs a free bongo-board (the board is locked)")
    dyn = DynamicsModel(world)
    q = world.stance_qpos() if state is None else state.qpos
    st = dyn.state(q, np.zeros(m.nv))
    md = modal_decomposition(st)
    X = _qacc_per_torque(st)
    data = world.new_data()
    half = world.board_half_length
    cands: list[tuple[int, float, float, float]] = []
    best: tuple[int, float, float, float, FloatArray] | None = None
    for k in range(md.rank):
        qdd = X @ md.V[:, k]
        th, roller, comx = _board_roller_com(world, data, q, qdd)
        frac = max(abs(roller), abs(comx)) / (half * abs(th)) if abs(th) > 1e-12 else np.inf
        cands.append((k, float(md.sigma[k]), float(abs(th)), float(frac)))
        if frac < max_fraction and (best is None or abs(th) > best[3]):
            best = (k, abs(roller) / (half * abs(th)), abs(comx) / (half * abs(th)), abs(th), qdd / th)
    if best is None:
        raise InvalidValue(
            f"no free mode rotates the board with CoM and roller motion below {max_fraction:.0%} of the plank end's"
        )
    k, roller_frac, com_frac, _, full = best
    joint = full[world.actuated_dofs]
    return BoardTiltMode(
        index=k,
        sigma=float(md.sigma[k]),
        joint_direction=joint,
        torque_direction=md.V[:, k].copy(),
        full_direction=full,
        com_fraction=float(com_frac),
        roller_fraction=float(roller_frac),
        candidates=tuple(cands),
    )


def _board_roller_com(world: World, data: object, q: FloatArray, dq: FloatArray) -> tuple[float, float, float]:
    """First-order change of (board angle, roller x, lateral CoM) along ``dq`` (central
    difference of the kinematics with a 1e-6 step)."""
    import mujoco

    from ipcontrol.models.features import FeatureContext

    m = world.model
    out = []
    for sign in (1.0, -1.0):
        qq = np.array(q, dtype=float)
        mujoco.mj_integratePos(m, qq, dq, sign * 1e-6)
        data.qpos[:] = qq  # type: ignore[attr-defined]
        data.qvel[:] = 0.0  # type: ignore[attr-defined]
        ctx = FeatureContext(world, data)  # type: ignore[arg-type]
        th, _, rx, _ = ctx.prop()
        out.append((th, rx, float(ctx.com[0])))
    a, b = np.array(out[0]), np.array(out[1])
    d = (a - b) / 2e-6
    return float(d[0]), float(d[1]), float(d[2])


NDArrayComplex = np.ndarray


@dataclass(frozen=True)
class Mode:
    """One eigenmode of a linear model.

    Attributes:
        eigenvalue: complex eigenvalue (per interval for a discrete model).
        vector: unit eigenvector (complex), phase-normalized so that its largest
            entry is real and positive.
        kind: ``"real"`` or ``"oscillating"`` (one of a complex-conjugate pair).
        stable: |λ| < 1 (discrete) or Re λ < 0 (continuous).
    """

    eigenvalue: complex
    vector: NDArrayComplex
    kind: str
    stable: bool


def eigen_analysis(A: FloatArray, discrete: bool = True, imag_tol: float = 1e-9) -> tuple[Mode, ...]:
    """Eigenvalues and eigenvectors of ``A``, sorted by decreasing growth (|λ| for
    a discrete model, Re λ for a continuous one); both members of a conjugate pair
    are listed, the one with positive imaginary part first."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or not np.all(np.isfinite(A)):
        raise InvalidValue(f"A must be a finite square matrix, got shape {A.shape}")
    w, V = np.linalg.eig(A)
    growth = np.abs(w) if discrete else w.real
    order = np.lexsort((-w.imag, -growth))
    modes = []
    for i in order:
        lam = complex(w[i])
        v = V[:, i].astype(complex)
        j = int(np.argmax(np.abs(v)))
        v = v * np.exp(-1j * np.angle(v[j]))
        v = v / np.linalg.norm(v)
        real = abs(lam.imag) <= imag_tol * max(1.0, abs(lam))
        if real:
            v = v.real.astype(complex)
        stable = abs(lam) < 1.0 if discrete else lam.real < 0.0
        modes.append(Mode(lam, v, "real" if real else "oscillating", bool(stable)))
    return tuple(modes)
