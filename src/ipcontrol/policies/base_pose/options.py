"""Options of the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePosePolicy`):
the ``base`` controller's options and the ``base`` group of the ``rhc`` controller's.

Groups: ``gains`` (:class:`~ipcontrol.policies.base_pose.modal_gains.GainOptions`, §4.7),
``gravity`` (§4.8), ``output_qp`` (§4.9), ``command`` (the action basis and a step
schedule of the command) and ``inflation`` (§4.6), and the reference pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ipcontrol.options import OptionGroup, option
from ipcontrol.policies.base_pose.gravity import GRAVITY_METHODS
from ipcontrol.policies.base_pose.modal_gains import GainOptions
from ipcontrol.policies.base_pose.output_qp import QP_SOLVERS

ACTION_BASES: tuple[str, ...] = ("none", "board_tilt", "board_tilt+com_shift")
"""Named action bases the ``base`` controller can build from its options: none, the
board tilt (:func:`~ipcontrol.policies.base_pose.inflation.board_tilt_basis`, one
column), or the board tilt and the CoM shift
(:func:`~ipcontrol.policies.base_pose.inflation.com_shift_basis`) as two columns
(the ``rhc`` controller's ``task_model.second_action=com_shift``, thesis §6.2.1)."""

QP_METRICS: tuple[str, ...] = ("acceleration", "torque")
"""Norms of the output QP's torque correction."""


@dataclass(frozen=True)
class GravityOptions(OptionGroup):
    """Gravity compensation ``G(x)`` (:class:`GravityCompensator`, thesis §4.8)."""

    method: str = option("min_variance", "redundancy resolution of the gravity torques", choices=GRAVITY_METHODS)
    support: bool = option(True, "add the CoP rows (cop_margin_m, min_normal_force_n) to the gravity QP")
    cop_margin_m: float = option(0.03, "CoP distance kept from the sole edges by the gravity torques", unit="m", lo=0)
    min_normal_force_n: float = option(100.0, "least normal force per foot of the gravity torques", unit="N", lo=0)


@dataclass(frozen=True)
class OutputQPOptions(OptionGroup):
    """The output QP: the torques closest to ``τ_d`` within the CoP and torque limits (§4.9)."""

    enabled: bool = option(True, "enforce the CoP and torque-limit constraints")
    solver: str = option("daqp", "dense QP solver", choices=QP_SOLVERS)
    metric: str = option(
        "acceleration", "norm of the torque correction (joint accelerations it causes, or torque)", choices=QP_METRICS
    )
    cop_margin_m: float = option(0.02, "CoP distance kept from the sole edges", unit="m", lo=0)
    min_normal_force_n: float = option(100.0, "least normal force per foot", unit="N", lo=0)


@dataclass(frozen=True)
class CommandOptions(OptionGroup):
    """The action space and, without a level above, a step schedule of the command."""

    action_basis: str = option(
        "none", "named action basis (a basis can also be passed to the policy)", choices=ACTION_BASES
    )
    action: tuple[float, ...] = option((), "the action before the step (k values; empty: zeros)")
    step: tuple[float, ...] | None = option(None, "the action from step_time_s on (none: action)")
    step_time_s: float = option(math.inf, "time of the step (inf: no step)", unit="s", lo=0, finite=False)


@dataclass(frozen=True)
class InflationOptions(OptionGroup):
    """Pose inflation ``inflate(a)`` (:class:`PoseInflation`, §4.6)."""

    correction: bool = option(True, "apply the LWR kinematic correction")
    extent: float = option(0.15, "half-width of the correction grid, in action units", lo=0)


@dataclass(frozen=True)
class BasePolicyOptions(OptionGroup):
    """Options of the base pose policy (the ``base`` controller's options, and the ``base``
    group of the ``rhc`` controller's)."""

    gains: GainOptions = option(factory=GainOptions, doc="modal feedback gains (thesis §4.7)")
    gravity: GravityOptions = option(factory=GravityOptions, doc="gravity compensation (§4.8)")
    output_qp: OutputQPOptions = option(factory=OutputQPOptions, doc="the output QP (§4.9)")
    command: CommandOptions = option(factory=CommandOptions, doc="action basis and command schedule")
    inflation: InflationOptions = option(factory=InflationOptions, doc="pose inflation (§4.6)")
    reference_qpos: tuple[float, ...] | None = option(None, "reference pose (nq values; none: the stance)")

    def with_reference(self, qpos: np.ndarray | tuple[float, ...] | None) -> BasePolicyOptions:
        """A copy with ``reference_qpos`` = ``qpos`` (``None``: unchanged)."""
        if qpos is None:
            return self
        return self.replace(reference_qpos=tuple(float(x) for x in qpos))
