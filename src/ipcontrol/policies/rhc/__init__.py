"""Receding-horizon task policy (thesis §4.10, eqs. 4.2–4.5; §6.2.1).  See docs/rhc.md."""

from ipcontrol.policies.rhc.condensed import CondensedQP as CondensedQP
from ipcontrol.policies.rhc.condensed import CostSpec as CostSpec
from ipcontrol.policies.rhc.condensed import StackedCost as StackedCost
from ipcontrol.policies.rhc.condensed import condense as condense
from ipcontrol.policies.rhc.condensed import horizon_cost as horizon_cost
from ipcontrol.policies.rhc.condensed import predict_matrices as predict_matrices
from ipcontrol.policies.rhc.condensed import stack_cost as stack_cost
from ipcontrol.policies.rhc.controller import STATUSES as STATUSES
from ipcontrol.policies.rhc.controller import RecedingHorizonController as RecedingHorizonController
from ipcontrol.policies.rhc.controller import RHCOptions as RHCOptions
from ipcontrol.policies.rhc.controller import RHCSolution as RHCSolution
from ipcontrol.policies.rhc.model import NodeModel as NodeModel
from ipcontrol.policies.rhc.model import library_model as library_model
from ipcontrol.policies.rhc.tracking import SteadyState as SteadyState
from ipcontrol.policies.rhc.tracking import UnreachableTarget as UnreachableTarget
from ipcontrol.policies.rhc.tracking import steady_state as steady_state
from ipcontrol.policies.rhc.tracking_policy import TrackingPolicy as TrackingPolicy

__all__ = [
    "STATUSES",
    "CondensedQP",
    "CostSpec",
    "NodeModel",
    "RHCOptions",
    "RHCSolution",
    "RecedingHorizonController",
    "StackedCost",
    "SteadyState",
    "TrackingPolicy",
    "UnreachableTarget",
    "condense",
    "horizon_cost",
    "library_model",
    "predict_matrices",
    "stack_cost",
    "steady_state",
]
