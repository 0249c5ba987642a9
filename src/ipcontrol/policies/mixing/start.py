"""The start of a mixing trial at rest under a known constant external force.

The thesis's trials begin with the robot at rest (§5.4.1): the stance controller
holds it still while the at-rest offsets are measured, with the umbilical already
pulling (§6.1.3), so that the switch to the mixer is benign.  A simulated trial
switches its umbilical on at t = 0; ``start.hold_umbilical`` gives the stance-PD
phase the torques that hold the trial's umbilical force as well as gravity, so that
the robot stays at rest under it (the same rule for every robot: the constrained
gravity compensation of :mod:`ipcontrol.dynamics.gravity` with the force's
generalized force added to the bias).  The mixer does not use the force: it measures
its effect through the at-rest offsets (§5.4.1) as before.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsState
from ipcontrol.dynamics.gravity import gravity_compensation

__all__ = ["external_force_hold_torques"]


def external_force_hold_torques(
    dyn: DynamicsState, unactuated_dofs: NDArray[np.int_], body: int, force: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The joint torques that hold the state ``dyn`` at rest against ``force`` (world
    frame [N]) applied at the centre of mass of ``body``, the contact constraints
    carrying the unactuated rows (the minimum-norm solution of
    :func:`~ipcontrol.dynamics.gravity.gravity_compensation` for the bias ``−Jᵀ F``)
    [N·m].  Linear in ``force``; add it to the gravity compensation."""
    jacp = np.zeros((3, dyn.nv))
    mujoco.mj_jacBodyCom(dyn.model.model, dyn.data, jacp, None, int(body))
    return gravity_compensation(dyn, unactuated_dofs, bias=-(jacp.T @ np.asarray(force, dtype=float)))
