"""The linear robustness screen (``ipcontrol.policies.rhc.robustness``): the dominant
closed-loop mode it computes from the RHC's unconstrained gain, the observer and a true
plant that differs from the controller's model is the growth rate of the actual loop
(``RecedingHorizonController.solve`` + ``BiasObserver.update`` stepped on that plant,
bounds out of reach), for a stable and an unstable model error, with and without the
input-disturbance state."""

from __future__ import annotations

import numpy as np
import pytest

from ipcontrol.cascade.bongo import BongoOptions, _solver
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.policies.rhc.observer import BiasObserver, ObserverNoise
from ipcontrol.policies.rhc.robustness import closed_loop_spectrum
from test_rhc_observer import COM, MEAS, PROC, TASK_A, TASK_B, WEIGHTS

# the roller-position column of the CoM-relative rows, as a ±25 % mass error changes it
# (seed 101 of the §6.3 (c) trials: ΔA[3, 0] = 0.555, ΔA[2, 0] = −0.173, ΔA[2, 1] = −0.186)
ERR = np.zeros((6, 6))
ERR[3, 0], ERR[2, 0], ERR[2, 1], ERR[1, 0] = 0.555, -0.173, -0.186, 0.055


def _observer(model: NodeModel, with_input: bool) -> BiasObserver:
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01 if with_input else None)
    return BiasObserver(model, 0.2, 0.001, [COM], noise, input_disturbance=with_input)


def _simulated_growth(model: NodeModel, ob: BiasObserver, true: BiasObserver, seconds: float) -> float:
    """The loop stepped tick by tick without noise from a small state: ln|x| growth per s."""
    rhc = _solver(model, BongoOptions(action_bound=1e3), np.zeros(6), WEIGHTS)
    x, u = np.zeros(6), np.zeros(1)
    x[0] = 1e-4
    norms = []
    for _ in range(int(seconds * 1000)):
        s = ob.update(x, u)
        u = rhc.solve(s.x, elapsed=0.001, action_offset=s.d_u if ob.n_input else None).u0
        x = true.F @ x + true.G @ u
        norms.append(np.linalg.norm(x))
    t = np.arange(len(norms)) * 1e-3
    late = t > seconds / 2
    return float(np.polyfit(t[late], np.log(norms)[late], 1)[0])


@pytest.mark.parametrize("with_input", [False, True])
@pytest.mark.parametrize("scale", [0.0, 1.0])
def test_spectrum_predicts_the_simulated_loop(scale: float, with_input: bool) -> None:
    model = NodeModel(TASK_A + scale * ERR, TASK_B, np.zeros(6), np.zeros(6))
    true = _observer(NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6)), False)  # its F, G: the plant
    ob = _observer(model, with_input)
    rhc = _solver(model, BongoOptions(action_bound=1e3), np.zeros(6), WEIGHTS)
    spec = closed_loop_spectrum(rhc, ob, true.F, true.G)
    sim = _simulated_growth(model, ob, _observer(NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6)), False), 10.0)
    print(scale, with_input, spec.growth_per_s, spec.frequency_hz, sim)
    if scale == 0.0:  # stable: the loop decays, no slower than its dominant mode allows
        assert spec.growth_per_s < 0 and sim < 0
        assert sim <= spec.growth_per_s + 0.06
    else:  # unstable: the simulated loop grows at the predicted rate
        assert spec.growth_per_s > 0.1
        assert sim == pytest.approx(spec.growth_per_s, abs=0.06 + 0.15 * abs(spec.growth_per_s))
