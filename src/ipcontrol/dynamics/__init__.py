"""Constrained rigid-body dynamics of the task worlds (thesis §3.2, eq. 3.1).

Data flow: a :class:`~ipcontrol.world.World` → :class:`ConstraintSet` (which rows
``Jc`` has) and :class:`DynamicsModel` (built once) → one :class:`DynamicsState` per
tick, each quantity computed on first access and kept for the tick (mass matrix, bias
forces, ``S``, ``Jc``, ``J̇c·v``, KKT solves, CoM, momentum, foot wrenches, support
polygon) → policies.  :class:`KKTIntegrator` integrates the
same equations accurately as a reference.  Conventions: ``docs/dynamics.md``.
"""

from ipcontrol.dynamics.constraints import FOOT_COMPONENTS as FOOT_COMPONENTS
from ipcontrol.dynamics.constraints import ROLLING_COMPONENTS as ROLLING_COMPONENTS
from ipcontrol.dynamics.constraints import SIDES as SIDES
from ipcontrol.dynamics.constraints import ConstraintSet as ConstraintSet
from ipcontrol.dynamics.constraints import ConstraintValues as ConstraintValues
from ipcontrol.dynamics.constraints import FootConstraint as FootConstraint
from ipcontrol.dynamics.gravity import gravity_compensation as gravity_compensation
from ipcontrol.dynamics.integrate import KKTIntegrator as KKTIntegrator
from ipcontrol.dynamics.integrate import TorqueFunction as TorqueFunction
from ipcontrol.dynamics.integrate import Trajectory as Trajectory
from ipcontrol.dynamics.integrate import project_position as project_position
from ipcontrol.dynamics.integrate import project_velocity as project_velocity
from ipcontrol.dynamics.kinematics import StateKinematics as StateKinematics
from ipcontrol.dynamics.model import DynamicsModel as DynamicsModel
from ipcontrol.dynamics.records import Baumgarte as Baumgarte
from ipcontrol.dynamics.records import FootWrench as FootWrench
from ipcontrol.dynamics.records import InverseSolution as InverseSolution
from ipcontrol.dynamics.records import KKTSolution as KKTSolution
from ipcontrol.dynamics.records import StaleStateError as StaleStateError
from ipcontrol.dynamics.records import convex_hull_2d as convex_hull_2d
from ipcontrol.dynamics.state import DynamicsState as DynamicsState
