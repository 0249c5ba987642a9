"""The per-tick shared kinematics: MuJoCo's kinematic quantities of one state,
computed once per control tick and read by everyone who needs them.

The estimator already runs MuJoCo's kinematics at the state it reconstructs (it needs
the sole positions and Jacobians); :class:`StateKinematics` keeps that computation
and hands it on through :attr:`EstimatedState.kinematics
<ipcontrol.estimation.kinematic.EstimatedState.kinematics>`, so the task policy's
features (:meth:`ipcontrol.models.features.FeatureMap.at`) do not run a second
kinematics pass on the same state.

What is computed on :attr:`StateKinematics.data` (stage ``"velocity"``):
``mj_kinematics`` (body, geom and site poses), ``mj_comPos`` (subtree centres of mass,
``cdof``, ``cinert``), ``mj_comVel`` (``cvel``) and ``mj_subtreeVel``
(``subtree_linvel``, ``subtree_angmom``) -- not the mass matrix, collisions or
constraints (MuJoCo's ``mj_fwdPosition``).

Freshness: the object records the exact bytes of the ``(qpos, qvel)`` it was computed
at.  :meth:`StateKinematics.matches` is true only for the same model object and a
bit-identical state, so a consumer never reads kinematics of another state (e.g. an
estimate modified after it was produced); on a mismatch the consumer computes its
own.  Consumers only read ``data``: writing to it would corrupt the others' view.
The one exception: the base policy's :class:`~ipcontrol.dynamics.lean.LeanDynamics`
adds the mass matrix, its factor, ``crb``, ``qfrc_passive`` and ``qfrc_bias`` at the
same state (MuJoCo stages that change none of the kinematic quantities above).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.world.world import World

STAGE_VELOCITY = "velocity"
"""Kinematics, CoM and body velocities (see the module docstring)."""


class StateKinematics:
    """MuJoCo kinematics of one state of ``world``'s model on a private ``MjData``.

    Args:
        world: the model instance the states belong to (the controller's model).

    Attributes:
        world, model: the model.
        data: the ``MjData`` holding the kinematics (read-only for consumers).
        stage: what is computed (``"velocity"``: see the module docstring).
        qpos, qvel: persistent views of ``data.qpos`` and ``data.qvel`` (MjData's
            attributes make a new array wrapper on every access).
    """

    stage = STAGE_VELOCITY

    def __init__(self, world: World) -> None:
        self.world = world
        self.model = world.model
        self.data = mujoco.MjData(world.model)
        self.qpos, self.qvel = self.data.qpos, self.data.qvel
        self._qpos_key: bytes | None = None
        self._qvel_key: bytes | None = None

    # ------------------------------------------------------------------ producers
    def compute(self, qpos: NDArray[np.float64], qvel: NDArray[np.float64]) -> StateKinematics:
        """Compute everything at ``(qpos, qvel)`` from scratch; returns ``self``."""
        m, d = self.model, self.data
        self.invalidate()
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return self.finish(qvel)

    def finish(self, qvel: NDArray[np.float64]) -> StateKinematics:
        """Complete a computation whose positions are already on :attr:`data`.

        For a producer that ran ``mj_kinematics`` and ``mj_comPos`` itself at
        ``data.qpos`` (the estimator's last pass): sets ``qvel`` (nothing to copy
        when ``qvel`` is :attr:`qvel` itself, as the estimator passes it), computes
        the velocities and stamps the state; returns ``self``."""
        m, d = self.model, self.data
        if qvel is not self.qvel:
            self.qvel[:] = qvel
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)
        self._qpos_key = self.qpos.tobytes()
        self._qvel_key = self.qvel.tobytes()
        return self

    def invalidate(self) -> None:
        """Mark the data as not describing any state (while a producer rewrites it)."""
        self._qpos_key = self._qvel_key = None

    # ------------------------------------------------------------------ consumers
    @property
    def stamp(self) -> bytes | None:
        """An identity token of the current computation (``None`` while invalid): a
        new object after every :meth:`finish`, so ``stamp is earlier_stamp`` tells a
        consumer that kept derived data that the kinematics have not been rewritten."""
        return self._qpos_key

    @property
    def valid(self) -> bool:
        """Whether the data holds a completed computation."""
        return self._qpos_key is not None

    def matches(self, model: mujoco.MjModel, qpos: NDArray[np.float64], qvel: NDArray[np.float64]) -> bool:
        """True when the data holds the kinematics of exactly ``(qpos, qvel)`` of ``model``."""
        return (
            self._qpos_key is not None
            and model is self.model
            and np.asarray(qpos, dtype=np.float64).tobytes() == self._qpos_key
            and np.asarray(qvel, dtype=np.float64).tobytes() == self._qvel_key
        )
