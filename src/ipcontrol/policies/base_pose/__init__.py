"""The base pose policy of informed priority control (thesis §4.6–4.9): modal PD
gains, minimum-variance gravity compensation, pose inflation and the CoP-constrained
output QP.  See ``docs/base_policy.md``."""

from ipcontrol.policies.base_pose.chain_example import ChainExample as ChainExample
from ipcontrol.policies.base_pose.gravity import GRAVITY_METHODS as GRAVITY_METHODS
from ipcontrol.policies.base_pose.gravity import GravityCompensator as GravityCompensator
from ipcontrol.policies.base_pose.gravity import GravityQPSolution as GravityQPSolution
from ipcontrol.policies.base_pose.gravity import TorqueErrorModel as TorqueErrorModel
from ipcontrol.policies.base_pose.gravity import acceleration_variance as acceleration_variance
from ipcontrol.policies.base_pose.gravity import solve_gravity_qp as solve_gravity_qp
from ipcontrol.policies.base_pose.gravity import variance_weights as variance_weights
from ipcontrol.policies.base_pose.inflation import PoseInflation as PoseInflation
from ipcontrol.policies.base_pose.inflation import board_tilt_basis as board_tilt_basis
from ipcontrol.policies.base_pose.inflation import com_shift_basis as com_shift_basis
from ipcontrol.policies.base_pose.inflation import complete_displacement as complete_displacement
from ipcontrol.policies.base_pose.modal_gains import GAIN_DESIGNS as GAIN_DESIGNS
from ipcontrol.policies.base_pose.modal_gains import FeedbackGains as FeedbackGains
from ipcontrol.policies.base_pose.modal_gains import GainOptions as GainOptions
from ipcontrol.policies.base_pose.modal_gains import design_gains as design_gains
from ipcontrol.policies.base_pose.modal_gains import diagonal_gains as diagonal_gains
from ipcontrol.policies.base_pose.modal_gains import modal_gains as modal_gains
from ipcontrol.policies.base_pose.modal_gains import modal_lqr_gains as modal_lqr_gains
from ipcontrol.policies.base_pose.options import ACTION_BASES as ACTION_BASES
from ipcontrol.policies.base_pose.options import BasePolicyOptions as BasePolicyOptions
from ipcontrol.policies.base_pose.options import CommandOptions as CommandOptions
from ipcontrol.policies.base_pose.options import GravityOptions as GravityOptions
from ipcontrol.policies.base_pose.options import InflationOptions as InflationOptions
from ipcontrol.policies.base_pose.options import OutputQPOptions as OutputQPOptions
from ipcontrol.policies.base_pose.output_qp import QP_SOLVERS as QP_SOLVERS
from ipcontrol.policies.base_pose.output_qp import CopConstraints as CopConstraints
from ipcontrol.policies.base_pose.output_qp import OutputQP as OutputQP
from ipcontrol.policies.base_pose.output_qp import OutputQPResult as OutputQPResult
from ipcontrol.policies.base_pose.output_qp import WrenchRows as WrenchRows
from ipcontrol.policies.base_pose.output_qp import acceleration_metric as acceleration_metric
from ipcontrol.policies.base_pose.output_qp import constraint_force_map as constraint_force_map
from ipcontrol.policies.base_pose.output_qp import cop_constraints as cop_constraints
from ipcontrol.policies.base_pose.output_qp import cop_wrench_rows as cop_wrench_rows
from ipcontrol.policies.base_pose.output_qp import sole_wrench_selector as sole_wrench_selector
from ipcontrol.policies.base_pose.output_qp import wrench_map as wrench_map
from ipcontrol.policies.base_pose.policy import BasePosePolicy as BasePosePolicy
