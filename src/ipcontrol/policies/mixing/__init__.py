"""Policy Mixing control (thesis §4.3–4.4): one weighted solve over x = [q̈, λ, τ]
combining sub-policies; see docs/policy_mixing.md."""

from ipcontrol.policies.mixing.controller import MixingController as MixingController
from ipcontrol.policies.mixing.jdot import jdot_v_finite_difference as jdot_v_finite_difference
from ipcontrol.policies.mixing.lean_tick import MixingDynamics as MixingDynamics
from ipcontrol.policies.mixing.lean_tick import MixingTickState as MixingTickState
from ipcontrol.policies.mixing.options import COM_TARGETS as COM_TARGETS
from ipcontrol.policies.mixing.options import SUB_POLICIES as SUB_POLICIES
from ipcontrol.policies.mixing.options import MixingOptions as MixingOptions
from ipcontrol.policies.mixing.plank_options import SeesawOptions as SeesawOptions
from ipcontrol.policies.mixing.posture import BodyPosture as BodyPosture
from ipcontrol.policies.mixing.posture import mirror_map as mirror_map
from ipcontrol.policies.mixing.problem import ActionRows as ActionRows
from ipcontrol.policies.mixing.problem import Layout as Layout
from ipcontrol.policies.mixing.problem import MixingProblem as MixingProblem
from ipcontrol.policies.mixing.solve import SOLVE_MODES as SOLVE_MODES
from ipcontrol.policies.mixing.solve import MixingSolution as MixingSolution
from ipcontrol.policies.mixing.solve import NoSolutionFound as NoSolutionFound
from ipcontrol.policies.mixing.solve import QPSolver as QPSolver
from ipcontrol.policies.mixing.solve import solve_qr as solve_qr
from ipcontrol.policies.mixing.subpolicies import LumpedMassBalance as LumpedMassBalance
from ipcontrol.policies.mixing.subpolicies import StaticContactLoad as StaticContactLoad
