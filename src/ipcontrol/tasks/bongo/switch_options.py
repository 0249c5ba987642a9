"""Options of the bongo-board mode-switching controller ``switch`` (thesis §4.11, §6.3.1).

Four groups (``--set GROUP.KEY=VALUE``; ``ipcontrol options switch`` lists them):

- ``switch``: the two poses and the transition (amplitude, ramp, lockout, estimate filter);
- ``hybrid``: how the hybrid linear model is built (flow interval, transition samples);
- ``dp``: the grid, the minimax DP and the SVM plane;
- ``base``: the base pose policy (:class:`~ipcontrol.policies.base_pose.BasePolicyOptions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ipcontrol.options import InvalidOption, OptionGroup, option
from ipcontrol.policies.base_pose.policy import BasePolicyOptions

PLANES: tuple[str, ...] = ("dp", "given")
"""``switch.plane``: the decision plane the level switches on: the SVM plane fitted to the
DP's labels, or the one given by ``switch.plane_coef`` and ``switch.plane_rho``."""
LEVEL_ONLY: tuple[str, ...] = ("plane", "plane_coef", "plane_rho", "start_fraction")
"""The ``switch`` options that shape the running level only, not the switching model
(left out of its content hash: changing them does not rebuild the model)."""

UNCERTAINTIES: tuple[str, ...] = ("vertices", "centre")
"""``dp.labels``: the DP whose switch / wait labels the plane is fitted to: the thesis's
pessimistic one (a cell is judged by its 16 vertices), or the cell centre alone."""


@dataclass(frozen=True)
class PoseSwitchOptions(OptionGroup):
    """The two output poses and the transition between them: group ``switch``."""

    amplitude: float = option(
        0.05, "a: P± = balanced reference ± a·board_tilt [command units = rad of board tilt]", gt=0, hi=0.4
    )
    ramp_s: float = option(0.1, "the command's smooth shift from P± to P∓", unit="s", gt=0)
    transition_s: float = option(0.3, "the transition: the ramp, then settling; no switch during it", unit="s", gt=0)
    feature_filter_s: float = option(0.0, "low-pass on the measured features (0: none)", unit="s", lo=0)
    plane: str = option("dp", "the decision plane: the DP's SVM plane, or plane_coef / plane_rho", choices=PLANES)
    plane_coef: tuple[float, ...] = option(
        (0.6, 1.0, 0.0, 0.17),
        "given plane: switch where sum(coef_i x_i / s_i) <= plane_rho; x: the mirrored fixed-body features "
        "(roller.x, com_rel_roller.x, roller.x_rate, com_rel_roller.x_rate), s: the DP grid's half-widths "
        "(default: Table 6.1's hand-tuned X, Y, Z read as roller.x, com_rel_roller.x, com_rel_roller.x_rate)",
    )
    plane_rho: float = option(0.30, "given plane: its offset rho (Table 6.1's hand-tuned 0.30)")
    start_fraction: float = option(
        1.0, "kappa: the start ramps onto kappa·a on P+ (then full switches between ±a)", gt=0, hi=1
    )

    def check(self) -> None:
        if self.transition_s < self.ramp_s:
            raise InvalidOption("transition_s", f"must be >= ramp_s ({self.ramp_s})", self.transition_s)


@dataclass(frozen=True)
class HybridOptions(OptionGroup):
    """The hybrid linear model of the loop beneath (§4.11): group ``hybrid``."""

    flow_dt: float = option(0.01, "interval of the flow model = the DP's decision period", unit="s", gt=0)
    samples: int = option(20, "simulated start states of the transition fit", lo=6, hi=2000)
    spread: tuple[float, ...] = option(
        (0.01, 0.01, 0.1, 0.1),
        "half-widths of the sampled start states per feature, per 0.05 of amplitude [m, m, m/s, m/s]",
        gt=0,
    )
    seed: int = option(0, "seed of the sampled start states", lo=0)
    check_samples: int = option(
        0, "held-out and chained transitions the fit is checked on in the build (0: no check)", lo=0, hi=200
    )
    check_wait_s: float = option(0.1, "chained check: the longest wait between the two transitions", unit="s", lo=0)


@dataclass(frozen=True)
class DPOptions(OptionGroup):
    """The grid, the minimax DP and the decision plane: group ``dp``."""

    cells: int = option(21, "cells per state of the 4-D grid", lo=3, hi=101)
    orbit_wait_s: float = option(0.05, "wait of the periodic orbit the grid is centred on", unit="s", lo=0)
    margin: float = option(4.0, "grid half-width per state: margin × the orbit's extent about its centre", gt=0)
    max_wait_s: float = option(0.6, "longest wait the DP considers", unit="s", gt=0)
    beta: float = option(0.9, "discount per transition", gt=0, lt=1)
    transition_cost: float = option(1.0, "factor on R̂ (2a)², the cost of one transition", lo=0)
    tol: float = option(1e-6, "value iteration: relative change at which it stops", gt=0)
    labels: str = option("centre", "the DP the plane is fitted to", choices=UNCERTAINTIES)
    svm_c: float = option(1.0, "the linear SVM's C", gt=0)
    test_fraction: float = option(0.25, "cells held out to test the plane", gt=0, lt=1)


@dataclass(frozen=True)
class SwitchOptions(OptionGroup):
    """Options of the ``switch`` controller (module docstring)."""

    switch: PoseSwitchOptions = option(factory=PoseSwitchOptions, doc="the two poses and the transition")
    hybrid: HybridOptions = option(factory=HybridOptions, doc="the hybrid linear model")
    dp: DPOptions = option(factory=DPOptions, doc="the grid, the minimax DP and the plane")
    base: BasePolicyOptions = option(factory=BasePolicyOptions, doc="the base pose policy")

    def check(self) -> None:
        basis = self.base.command.action_basis
        if basis not in ("none", "board_tilt"):
            raise InvalidOption(
                "base.command.action_basis",
                f"the switch controller's base policy uses the board_tilt basis; got {basis!r} (leave it none)",
                basis,
            )
        if len(self.switch.plane_coef) != 4:
            raise InvalidOption(
                "switch.plane_coef", "needs 4 numbers (the fixed-body features)", self.switch.plane_coef
            )
        if len(self.hybrid.spread) != 4:
            raise InvalidOption("hybrid.spread", "needs 4 numbers (the fixed-body features)", self.hybrid.spread)

    def base_options(self, reference_qpos: np.ndarray | None) -> BasePolicyOptions:
        """The base policy's options: ``base`` with the board-tilt basis and the reference pose."""
        base = self.base.replace(command=self.base.command.replace(action_basis="board_tilt"))
        return base.with_reference(reference_qpos)

    def with_gain_scale(self, kp: float, kd: float) -> SwitchOptions:
        """The options with the base policy's stiffness ×``kp`` and damping ×``kd`` (Fig. 6.5)."""
        return self.replace(base=self.base.replace(gains=self.base.gains.scaled(kp, kd)))
