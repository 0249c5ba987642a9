"""The mixing controller's start at rest under a known umbilical (``start.hold_umbilical``)
and the static contact load policy's load sharing (``contact.share="load"``), checked
against MuJoCo's forward dynamics and the feet's own wrenches (docs/robots.md)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from _mixing_cases import mixing_options
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.mixing import MixingController
from ipcontrol.policies.mixing.solve import solve_qr
from ipcontrol.policies.mixing.start import external_force_hold_torques
from ipcontrol.policies.pd import gravity_compensation
from ipcontrol.world import World


@pytest.fixture(scope="module")
def stand() -> World:
    return World.load("stand", "ideal")


def test_hold_torques_keep_the_stance_at_rest_under_the_force(stand: World) -> None:
    """Gravity compensation plus the hold torques of a 40 N lateral force at the pelvis
    balance the equations of motion at rest: MuJoCo's bias and actuator forces and the
    force's generalized force (its own Jacobian at the body's centre of mass) leave no
    residual outside the contact constraints' span; without the hold torques they do."""
    dm = DynamicsModel(stand)
    q = stand.stance_qpos()
    dyn = dm.state(q, np.zeros(stand.nv))
    unact = np.setdiff1d(np.arange(stand.nv), stand.actuated_dofs)
    pelvis = stand.body_id("pelvis")
    force = np.array([40.0, 0.0, 0.0])
    tau_g = gravity_compensation(dyn, unact)
    tau_f = external_force_hold_torques(dyn, unact, pelvis, force)
    assert np.allclose(external_force_hold_torques(dyn, unact, pelvis, 2 * force), 2 * tau_f)  # linear

    def residual(tau: np.ndarray) -> float:
        data = stand.new_data()
        data.qpos[:] = q
        data.qvel[:] = 0.0
        data.ctrl[:] = tau
        mujoco.mj_forward(stand.model, data)
        jacp = np.zeros((3, stand.nv))
        mujoco.mj_jac(stand.model, data, jacp, None, data.xipos[pelvis], pelvis)
        # at rest: bias = actuator forces + Jcᵀλ + Jᵀ F for some λ
        rhs = data.qfrc_bias - data.qfrc_actuator - jacp.T @ force
        lam = np.linalg.lstsq(dyn.jc.T, rhs, rcond=None)[0]
        return float(np.max(np.abs(rhs - dyn.jc.T @ lam)))

    assert residual(tau_g + tau_f) < 1e-4  # [N·m] (the unactuated rows weighted 1e6, not exact)
    assert residual(tau_g) > 1.0  # [N·m]: the force is not held by gravity compensation alone


def _solve_shared(world: World, share: str, iterations: int) -> tuple[MixingController, object, object]:
    """The balancing tick at the stance, the CoM estimate 2 cm lateral and 5 mm forward of
    the CoM (so that one foot is lightly loaded and the pitch moment is not zero), the
    feet's loads fed back from the previous solve ``iterations`` times."""
    opts = mixing_options({"contact.share": share, "adaptation.disable": ("inertia_offset",)})
    ctrl = MixingController(world, opts)
    q = world.stance_qpos()
    v = np.zeros(world.nv)
    est = EstimatedState(1.0, q, v, None)
    ctrl._switch(est, ctrl.dynamics.state(q, v), 0.0)
    dyn = ctrl.dynamics.state(q, v, 1.0)
    com = dyn.com[:2] + np.array([0.02, 0.005])
    sol = None
    for _ in range(iterations):
        problem = ctrl.build_problem(dyn, est, com, np.zeros(2), 0.0)
        sol = solve_qr(problem)
        ctrl._loads = tuple(float(dyn.foot_wrench(sol.lam, s).force_sole[2]) for s in ("left", "right"))  # type: ignore[assignment]
    return ctrl, dyn, sol


def test_load_sharing_puts_each_foot_cop_at_the_desired_cop_and_equal_shear_ratios(stand: World) -> None:
    ctrl, dyn, sol = _solve_shared(stand, "load", iterations=4)
    feet = dyn.foot_wrenches(sol.lam)  # independent: the feet's wrenches of the solve's λ
    p = ctrl.balance.last_cop_des
    loads = [feet[s].force_sole[2] for s in ("left", "right")]
    assert min(loads) < 0.5 * max(loads)  # one foot more lightly loaded: the case that matters
    for s in ("left", "right"):
        # forward (sole x = world y here): each foot's CoP at the desired CoP's
        assert feet[s].cop_world[1] == pytest.approx(p[1], abs=5e-4)
    ratios = [feet[s].force_sole[:2] / feet[s].force_sole[2] for s in ("left", "right")]
    assert np.allclose(ratios[0], ratios[1], atol=1e-3)
    # the default leaves the split to the posture rows: the forward CoPs differ
    _, dyn0, sol0 = _solve_shared(stand, "none", iterations=1)
    feet0 = dyn0.foot_wrenches(sol0.lam)
    assert abs(feet0["left"].cop_world[1] - feet0["right"].cop_world[1]) > 5e-3
