"""The mixing controller's per-tick dynamics on the lean path (every tick after the
stance-PD phase).

:class:`~ipcontrol.dynamics.DynamicsState` computes everything any policy may want
(≈ 110-130 µs a tick); the mixer reads only ``M``, ``c``, ``f_passive``, ``Jc``,
``J̇c·v``, the sole frames, the humanoid's CoM and its velocity, and the support
corners and plane.  :class:`MixingDynamics` computes exactly those from one
:class:`~ipcontrol.dynamics.lean.LeanState` (MuJoCo's kinematics, CRB, RNE and the
foot Jacobians, ≈ 20 µs) plus the CoM Jacobian (``mj_jacSubtreeCom`` on the same
``MjData``), with the same formulas as :meth:`DynamicsModel.state` -- M, c,
f_passive, Jc, the CoM, its velocity and the sole frames are bit-identical, J̇c·v
agrees to ≈ 1e-16 (``tests/test_mixing_lean.py``).  :class:`MixingTickState` has the
attribute names of :class:`DynamicsState` that the mixer uses, so the sub-policies and
the problem assembly run unchanged on either.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.dynamics.constraints import SIDES
from ipcontrol.dynamics.lean import LeanDynamics, LeanState
from ipcontrol.errors import InvalidValue

FloatArray = NDArray[np.float64]


class MixingTickState:
    """The quantities of one tick the mixing controller reads, with the names (and
    values) of :class:`~ipcontrol.dynamics.DynamicsState`; built by
    :meth:`MixingDynamics.state`.  Immutable by convention (fresh arrays per tick).

    Attributes:
        lean: the :class:`LeanState` it was built from.
        time, qpos, qvel, mass_matrix, bias, passive, jc, jdot_v: as in ``DynamicsState``.
        actuation: S (nv x nu), shared and read-only.
        com, com_vel: the humanoid's (pelvis subtree) CoM [m] and its velocity [m/s].
        sole_pos, sole_mat: side → sole site position (3,) and frame (3 x 3).
        support_corners: the two sole rectangles' corners (8 x 3), as ``DynamicsState``.
        gravity: [m/s²] (read-only, shared); humanoid_mass: [kg].
    """

    __slots__ = (
        "_plane",
        "actuation",
        "bias",
        "com",
        "com_vel",
        "gravity",
        "humanoid_mass",
        "jc",
        "jdot_v",
        "lean",
        "mass_matrix",
        "passive",
        "qpos",
        "qvel",
        "sole_mat",
        "sole_pos",
        "support_corners",
        "time",
    )

    def __init__(
        self,
        lean: LeanState,
        actuation: FloatArray,
        com: FloatArray,
        com_vel: FloatArray,
        corners: FloatArray,
        gravity: FloatArray,
        humanoid_mass: float,
    ) -> None:
        self.lean = lean
        self.time = lean.time
        self.qpos = lean.qpos
        self.qvel = lean.qvel
        self.mass_matrix = lean.mass_matrix
        self.bias = lean.bias
        self.passive = lean.passive
        self.jc = lean.jc
        self.jdot_v = lean.jdot_v
        self.actuation = actuation
        self.com = com
        self.com_vel = com_vel
        sp, sm = lean.sole_pos, lean.sole_mat
        self.sole_pos = {"left": sp[0], "right": sp[1]}
        self.sole_mat = {"left": sm[0], "right": sm[1]}
        self.support_corners = corners
        self.gravity = gravity
        self.humanoid_mass = humanoid_mass
        self._plane: tuple[FloatArray, FloatArray] | None = None

    @property
    def nv(self) -> int:
        return int(self.qvel.shape[0])

    @property
    def nc(self) -> int:
        return int(self.jc.shape[0])

    @property
    def support_plane(self) -> tuple[FloatArray, FloatArray]:
        """A point [m] and unit normal of the soles' plane (their mean), as
        :attr:`DynamicsState.support_plane` (computed once, then kept)."""
        if self._plane is None:
            point = 0.5 * (self.sole_pos["left"] + self.sole_pos["right"])
            normal = self.sole_mat["left"][:, 2] + self.sole_mat["right"][:, 2]
            n0, n1, n2 = normal.tolist()
            self._plane = (point, normal / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2))
        return self._plane

    def center_of_pressure(self, lam: FloatArray) -> FloatArray:
        """:meth:`DynamicsState.center_of_pressure` (the same arithmetic, without the
        per-foot wrench objects)."""
        lam = np.asarray(lam, dtype=float)
        if lam.shape != (self.nc,):
            raise InvalidValue(f"expected lam ({self.nc},), got {lam.shape}")
        o, n = self.support_plane
        rows = self.lean.foot_rows
        total_f = np.zeros(3)
        total_m = np.zeros(3)
        for side in SIDES:
            w = lam[rows[side]]
            f = w[:3]
            total_f += f
            total_m += w[3:6] + np.cross(self.sole_pos[side] - o, f)
        fn = float(total_f @ n)
        if fn <= 0:
            return np.full(3, np.nan)
        return o + np.cross(n, total_m) / fn  # type: ignore[no-any-return]

    def forward(self, tau: FloatArray) -> None:
        raise InvalidValue("MixingTickState has no forward dynamics; use DynamicsModel.state (the settle phase does)")


TickDynamics = DynamicsState | MixingTickState
"""What the mixer's per-tick code reads: the full state (reference, settle phase) or the lean one."""


class MixingDynamics:
    """Builds :class:`MixingTickState` per tick for one :class:`DynamicsModel` (its own
    :class:`LeanDynamics` and scratch ``MjData``; ``dynamics.data`` is not touched)."""

    def __init__(self, dynamics: DynamicsModel) -> None:
        self.dynamics = dynamics
        self.lean = LeanDynamics(dynamics)
        m = self.model = dynamics.model
        self.pelvis = dynamics.pelvis
        self.humanoid_mass = float(m.body_subtreemass[self.pelvis])
        self.gravity = np.array(m.opt.gravity, dtype=float)
        self.gravity.setflags(write=False)
        self.actuation = dynamics.actuation
        hx, hy = dynamics.sole_half_size
        # corner offsets in the sole frame, in DynamicsModel.state's order
        self._offsets = np.array([[cx, cy, 0.0] for cx, cy in ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))])
        self._jcom = np.zeros((3, m.nv))
        self._subtree_com = self.lean.data.subtree_com

    def state(self, qpos: FloatArray, qvel: FloatArray, time: float = 0.0) -> MixingTickState:
        """The tick's quantities at ``(qpos, qvel)`` (a new lean tick).

        Raises:
            InvalidValue: wrong shapes or non-finite values."""
        ls = self.lean.state(qpos, qvel, time)
        jcom = self._jcom
        mujoco.mj_jacSubtreeCom(self.model, self.lean.data, jcom, self.pelvis)
        com = self._subtree_com[self.pelvis].copy()
        com_vel = jcom @ ls.qvel
        # p + R @ [cx, cy, 0] per corner, as DynamicsModel.state (to rounding)
        corners = np.matmul(self._offsets, ls.sole_mat.transpose(0, 2, 1))
        corners += ls.sole_pos[:, None, :]
        corners = corners.reshape(8, 3)
        return MixingTickState(ls, self.actuation, com, com_vel, corners, self.gravity, self.humanoid_mass)
