"""The seesaw plank in the Policy Mixing controller (thesis §4.4, §6.1): the pieces
that let the plank leave its stop and land on the other one -- the CoM-shift pose,
the posture reference that follows the plank, the balance policy's pivot rules --
each against an independent reference, and a short piece of S1 around the release."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from _mixing_cases import mixing_options
from ipcontrol.cli import build_parser, resolve_config
from ipcontrol.dynamics import DynamicsModel
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.experiments.seesaw import plank_push, run_scenario, scenario_config
from ipcontrol.policies.mixing import MixingController
from ipcontrol.policies.mixing.geometry import com_shift_pose
from ipcontrol.policies.mixing.subpolicies import MixingTick
from ipcontrol.tasks.seesaw.options import S1, S23, S23_COM_M
from ipcontrol.tasks.seesaw.scenarios import PLANK_PUSH
from ipcontrol.world import World

START = -0.1745


@pytest.fixture(scope="module")
def seesaw() -> World:
    return World.load("seesaw", "ideal")


def _site_poses(world: World, qpos: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    d = mujoco.MjData(world.model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(world.model, d)
    return {s: (d.site_xpos[i].copy(), d.site_xmat[i].reshape(3, 3).copy()) for s, i in world.sole_sites.items()}


def test_com_shift_pose_moves_the_com_and_keeps_the_feet(seesaw: World) -> None:
    q = seesaw.stance_qpos_at(START)
    dyn = DynamicsModel(seesaw)
    upper = [i for i, n in enumerate(seesaw.actuated_joints) if not any(k in n for k in ("hip", "knee", "ankle"))]
    for dx in (0.05, 0.153):
        full = com_shift_pose(seesaw, q, dx)
        # only the pelvis and the legs move; the soles stay where they were
        assert np.allclose(full[seesaw.actuated_qpos][upper], q[seesaw.actuated_qpos][upper])
        before, after = _site_poses(seesaw, q), _site_poses(seesaw, full)
        for side in before:
            assert np.allclose(before[side][0], after[side][0], atol=1e-6)
            assert np.allclose(before[side][1], after[side][1], atol=1e-6)
        # the CoM measured by the dynamics model (its own subtree CoM computation)
        c0 = dyn.state(q, np.zeros(seesaw.nv)).com
        c1 = dyn.state(full, np.zeros(seesaw.nv)).com
        assert c1[0] - c0[0] == pytest.approx(dx, abs=1e-5)
        assert c1[1] == pytest.approx(c0[1], abs=1e-5)
        assert abs(c1[0] - c0[0]) > 0.04  # it did move (the test cannot pass on the input)


def _controller(world: World, options: dict | None = None) -> tuple[MixingController, np.ndarray]:
    ctrl = MixingController(world, mixing_options(options))
    q = world.stance_qpos_at(START)
    v = np.zeros(world.nv)
    est = EstimatedState(0.3, q, v, None)
    ctrl._switch(est, ctrl.dynamics.state(q, v), START)
    return ctrl, q


def test_posture_slope_is_the_derivative_of_the_reference(seesaw: World) -> None:
    ctrl, _ = _controller(seesaw, {"com.target": "shift"})
    p = ctrl.posture
    assert p.shift_pose is not None
    for shift in (0.0, 0.6, 1.0, 1.7):
        for theta in (-0.12, 0.0, 0.1):
            h = 1e-6
            numeric = (p.reference_pose(theta + h, shift) - p.reference_pose(theta - h, shift)) / (2 * h)
            assert np.allclose(p.reference_slope(shift), numeric, atol=1e-6)
    # the ends: the initial pose, the CoM-over-pivot pose, and the mirror image
    idx, sign = ctrl.mirror
    assert np.allclose(p.reference_pose(START, 0.0), p.q_init)
    assert np.allclose(p.reference_pose(START, 1.0), p.shift_pose)
    assert np.allclose(p.reference_pose(-START, 2.0), sign * p.q_init[idx])


def _tick(ctrl: MixingController, q: np.ndarray, com_x: float, side: int, angle: float, rate: float) -> MixingTick:
    dyn = ctrl.dynamics.state(q, np.zeros(ctrl.world.nv), 1.0)
    return MixingTick(
        state=dyn,
        layout=ctrl.layout,
        foot_cols=ctrl.foot_cols,
        com_xy=np.array([com_x, 0.0]),
        com_vel_xy=np.zeros(2),
        com_height=0.86,
        board_angle=angle,
        time=1.0,
        joint_pos=q[ctrl.world.actuated_qpos],
        joint_vel=np.zeros(ctrl.world.nu),
        board_rate=rate,
        board_side=side,
    )


def test_balance_keeps_the_stop_loaded_and_carries_the_plank_over(seesaw: World) -> None:
    ctrl, q = _controller(
        seesaw,
        {
            "seesaw.transit.kp": 64.0,
            "seesaw.transit.kd": 16.0,
            "seesaw.transit.overshoot_rad": 0.008,
            "seesaw.transit.land_rate_rad_s": 0.03,
        },
    )
    bal = ctrl.balance
    # the plank's effective inertia: its own (0.37 kg·m²) plus the feet; I/W in m·s²/rad
    assert 0.37 < ctrl.plank_inertia < 0.8
    assert bal.plank_gain == pytest.approx(ctrl.plank_inertia / (9.81 * 92.0), rel=0.02)
    # on the left stop with the desired CoM left of the pivot: the LIPM CoP for a CoM
    # estimate just right of the pivot is held at the margin on the stop's side
    bal.target = lambda tick: np.array([-0.05, 0.0])
    bal.rows(_tick(ctrl, q, 0.003, -1, START, 0.0))
    assert bal.last_cop_des[0] == pytest.approx(bal.pivot_x - bal.pivot_margin, abs=1e-9)
    # the desired CoM on the other side: no pivot rule on the stop (the LIPM CoP)
    bal.target = lambda tick: np.array([0.05, 0.0])
    bal.rows(_tick(ctrl, q, 0.003, -1, START, 0.0))
    assert bal.last_pivot_rule == 0
    # free plank, at rest at the start: the CoP is the PD's, W p / I = kp (goal - θ)
    bal.rows(_tick(ctrl, q, 0.0, 0, START, 0.0))
    acc = 64.0 * (0.1745 + 0.008 - START)
    assert bal.last_cop_des[0] - bal.pivot_x == pytest.approx(min(bal.plank_gain * acc, 0.01), rel=1e-6)
    # moving fast half way: it brakes (CoP behind the pivot)
    bal.rows(_tick(ctrl, q, 0.0, 0, 0.0, 1.5))
    assert bal.last_cop_des[0] < bal.pivot_x
    # in the last 0.03 rad: a plank at the landing rate gets no acceleration
    bal.rows(_tick(ctrl, q, 0.0, 0, 0.16, 0.03))
    assert bal.last_cop_des[0] == pytest.approx(bal.pivot_x, abs=1e-9)


def test_s23_push_tips_the_plank_from_the_statics(seesaw: World) -> None:
    """The S2/S3 press on the raised end must beat the robot's own moment about the
    pivot (its weight times the CoP's 2 cm offset), but only just."""
    weight = 9.81 * DynamicsModel(seesaw).state(seesaw.stance_qpos(), np.zeros(seesaw.nv)).humanoid_mass
    holding = weight * abs(S23_COM_M)
    pressing = abs(PLANK_PUSH["S2"].force_n) * PLANK_PUSH["S2"].offset_m
    assert 1.05 * holding < pressing < 1.5 * holding
    push = plank_push("S2")
    assert push.target == "board" and push.axis == "z" and push.force_n < 0 and push.offset_m > 0
    assert plank_push("S3").duration_s < push.duration_s


def test_cli_board_push_selects_the_s2_s3_options() -> None:
    base = ["run", "seesaw", "--controller", "mixing"]
    s1 = resolve_config(build_parser().parse_args(base))
    assert s1.controller_options["seesaw"]["crossing"]["speed_m_s"] == S1["seesaw.crossing.speed_m_s"]
    assert "shift_to_m" not in s1.controller_options["com"]
    pushed = resolve_config(build_parser().parse_args([*base, "--push", "board:-55:5:1.5:z:0.4"]))
    assert pushed.controller_options["com"]["shift_to_m"] == S23["com.shift_to_m"]
    assert pushed.controller_options["seesaw"]["plank"]["stop_release"] == "measured"
    assert pushed.pushes[0].force_n == -55.0


def test_s1_release_piece_lands_on_the_other_stop() -> None:
    """A fast S1 (the desired CoM at the pivot after 1.5 s instead of 4 s): the plank
    leaves its stop, is carried over and comes down on the other stop slowly, and the
    robot stays up (ideal plant, umbilical, ankle offsets, seed 0).  The controller's
    model is exact here: the test is of the plank's release and landing, and under the
    scenarios' ±10 % mass error the fast shift survives seeds 1 and 2 but rolls a foot
    at 3.0 s on seed 0 (the 4 s shift of S1 balances all three)."""
    cfg = scenario_config("S1", "ideal", duration_s=3.6).replace(mass_error=0.0)
    opts = cfg.controller_options | {
        "com": cfg.controller_options["com"] | {"shift_start_s": 0.4, "shift_duration_s": 1.5}
    }
    outcome, trace = run_scenario(cfg.replace(controller_options=opts), "S1")
    assert outcome.balanced, outcome
    assert outcome.tipped, outcome
    angle, rate = np.asarray(trace["board.angle"]), np.asarray(trace["board.rate"])
    landed = np.nonzero(angle > 0.1745 - 0.002)[0]
    assert landed.size
    assert abs(rate[landed[0] - 5]) < 0.1  # came down slowly
    assert outcome.max_abs_board_rate_rad_s < 1.5


def test_key_body_orientation_rows_ask_to_turn_the_pelvis_back(seesaw: World) -> None:
    """§4.4.1's key-body orientation as optional rows of the lumped-mass policy: with
    the pelvis turned by 0.05 rad about y from its orientation at the switch, the rows
    ask for kp·0.05 rad/s² back about that axis (and nothing without them)."""
    ctrl, q = _controller(seesaw, {"balance.orientation_weight": 15.0})
    bal = ctrl.balance
    assert bal.orientation_scale == pytest.approx(15.0 / 30.0)
    qa = bal.root_qadr
    turned = q.copy()
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 1.0, 0.0]), 0.05)
    res = np.zeros(4)
    mujoco.mju_mulQuat(res, q[qa + 3 : qa + 7], quat)  # turned in the pelvis frame
    turned[qa + 3 : qa + 7] = res
    rows = bal.rows(_tick(ctrl, turned, -0.05, -1, START, 0.0))
    assert rows.jacobian.shape[0] == 5
    want = bal.orientation_scale * bal.orientation_kp * np.array([0.0, -0.05, 0.0])
    assert np.allclose(rows.desired[2:], want, atol=1e-6)
    plain, _ = _controller(seesaw)
    assert plain.balance.rows(_tick(plain, turned, -0.05, -1, START, 0.0)).jacobian.shape[0] == 2


def test_s23_scenarios_are_a_hand_that_holds_or_lets_go() -> None:
    """S2/S3 (§6.1.2): a hand pushes the plank up off its stop, half way, and holds it
    (S2) or lets go as soon as it is there (S3); the plank is not simply pushed."""
    s2, s3 = scenario_config("S2"), scenario_config("S3")
    assert not s2.pushes and not s3.pushes
    (h2,), (h3,) = s2.holds, s3.holds
    assert h2.target == h3.target == "board"
    assert START < h2.angle_rad < 0.0 and h2.angle_rad == h3.angle_rad
    assert h2.hold_s > 1.0 and h3.hold_s == 0.0
    assert s2.controller_options["seesaw"]["hand"]["detect_nm"] > 0
    parsed = resolve_config(
        build_parser().parse_args(["run", "seesaw", "--controller", "mixing", "--hold", "board:-0.09:5:0.5:1.5"])
    )
    assert parsed.holds == (h2,)
    assert parsed.controller_options["seesaw"]["hand"]["detect_nm"] == S23["seesaw.hand.detect_nm"]


def test_held_plank_is_seen_and_let_go() -> None:
    """S3 up to 7 s (ideal plant, seed 0; the hand at 5 s moves the plank half way up
    in 0.5 s and lets go at once): the controller's held-plank detector says held while
    the hand moves the plank and not once the plank is back on its stop; the robot
    stays up and the plank comes back to its stop.  (A faster variant -- the CoM
    shifted in 1 s, the hand at 1.5 s -- fails: a foot rolls.)"""
    out, trace = run_scenario(scenario_config("S3", seed=0, duration_s=7.0), "S3")
    time = np.asarray(trace["time"])
    held = np.asarray(trace["ctrl.held"])
    moving = (time > 5.15) & (time < 5.45)
    # held for most of the push (it may drop out while the hand's load passes through
    # zero with the plank moving)
    assert held[moving].mean() > 0.75
    assert held[time > 6.6].max() == 0.0
    assert out.balanced, out
    assert out.board_excursion_rad > 0.06
    assert out.final_board_angle_rad == pytest.approx(START, abs=0.005)


def _tick_at(
    ctrl: MixingController, q: np.ndarray, time: float, com_x: float, side: int, angle: float, rate: float
) -> MixingTick:
    return dataclasses.replace(_tick(ctrl, q, com_x, side, angle, rate), time=time)


@pytest.mark.parametrize("min_free", [0.0, 0.05])
def test_a_blip_off_the_stop_is_no_landing_with_land_blend_min_free(seesaw: World, min_free: float) -> None:
    ctrl, q = _controller(
        seesaw,
        {"seesaw.transit.kp": 64.0, "seesaw.transit.kd": 16.0, "seesaw.transit.land_blend_min_free_s": min_free},
    )
    bal = ctrl.balance
    assert bal.land_blend == pytest.approx(0.3)
    bal.target = lambda tick: np.array([-0.05, 0.0])
    # on the left stop, a CoM estimate 5 cm past the desired CoM: the LIPM CoP far out
    bal.rows(_tick_at(ctrl, q, 1.000, -0.10, -1, START, 0.0))
    held = float(bal.last_cop_des[0])
    assert held < -0.1
    # one tick off the stop (the contact plant's chatter), then back on it
    bal.rows(_tick_at(ctrl, q, 1.001, -0.10, 0, START, 0.025))
    free = float(bal.last_cop_des[0])
    assert abs(free - bal.pivot_x) < abs(held - bal.pivot_x) - 0.05
    bal.rows(_tick_at(ctrl, q, 1.002, -0.10, -1, START, 0.0))
    back = float(bal.last_cop_des[0])
    if min_free > 0:
        assert back == pytest.approx(held, abs=1e-9)  # a blip: no hand-back from the transit CoP
    else:
        # the hand-back starts from the transit CoP (kept on the stop's side of the pivot)
        assert back == pytest.approx(min(free, bal.pivot_x - bal.pivot_margin), abs=1e-9)
    # a real flight (0.2 s off the stops) is handed back over land_blend_s either way
    for k in range(200):
        bal.rows(_tick_at(ctrl, q, 1.1 + 0.001 * k, -0.10, 0, START, 0.025))
    bal.rows(_tick_at(ctrl, q, 1.3, -0.10, -1, START, 0.0))
    assert abs(float(bal.last_cop_des[0]) - held) > 0.05


def _stop_after(ctrl: MixingController, world: World, q: np.ndarray, angle: float, rate: float) -> float:
    """The controller's stop state after it builds one problem at this plank angle and rate."""
    v = np.zeros(world.nv)
    v[ctrl.board_dof] = rate
    qq = q.copy()
    qq[ctrl.board_qadr] = angle
    ctrl.build_problem(ctrl.dynamics.state(qq, v), EstimatedState(1.0, qq, v, None), np.zeros(2), np.zeros(2), angle)
    return ctrl._stop


@pytest.mark.parametrize("hold", [False, True])
def test_stop_engage_hold_keeps_a_resting_plank_on_its_stop(seesaw: World, hold: bool) -> None:
    ctrl, q = _controller(seesaw, {"seesaw.plank.stop_engage_rate_rad_s": 0.03, "seesaw.plank.stop_engage_hold": hold})

    def stop_after(rate: float, angle: float = START) -> float:
        return _stop_after(ctrl, seesaw, q, angle, rate)

    # coming onto the stop faster than the engage rate: not on it, with or without hold
    ctrl._stop = 0.0
    assert stop_after(-0.05) == 0.0
    assert stop_after(-0.01) == 1.0  # slow enough: on it
    # resting, the stop's chatter pushes the plank into it faster than the engage rate
    assert stop_after(-0.05) == (1.0 if hold else 0.0)
    # moving off the stop releases it either way, and so does leaving the 4 mrad window
    ctrl._stop = 1.0
    assert stop_after(0.03) == 0.0
    ctrl._stop = 1.0
    assert stop_after(0.0, START + 0.01) == 0.0


def test_stop_engage_window_puts_the_plank_on_its_stop_only_close_to_it(seesaw: World) -> None:
    ctrl, q = _controller(
        seesaw,
        {
            "seesaw.plank.stop_engage_rate_rad_s": 0.03,
            "seesaw.plank.stop_engage_hold": True,
            "seesaw.plank.stop_engage_window_rad": 0.001,
        },
    )
    limit = -ctrl.board_limit

    def stop_after(angle: float, rate: float = -0.01) -> float:
        return _stop_after(ctrl, seesaw, q, angle, rate)

    # coming down slowly 2.5 mrad short of the stop: not on it (the 4 mrad default would be)
    ctrl._stop = 0.0
    assert stop_after(limit + 0.0025) == 0.0
    assert stop_after(limit + 0.0005) == 1.0  # within the 1 mrad window: on it
    # resting there, it stays on it while within 4 mrad, and leaves it beyond
    assert stop_after(limit + 0.0025, 0.0) == 1.0
    assert stop_after(limit + 0.005, 0.0) == 0.0


def test_stop_engage_dwell_waits_for_the_rule_to_hold_unbroken(seesaw: World) -> None:
    ctrl, q = _controller(
        seesaw,
        {
            "seesaw.plank.stop_engage_rate_rad_s": 0.03,
            "seesaw.plank.stop_engage_hold": True,
            "seesaw.plank.stop_engage_dwell_s": 0.01,
        },
    )

    def stop_at(time: float, rate: float = -0.01) -> float:
        v = np.zeros(seesaw.nv)
        v[ctrl.board_dof] = rate
        ctrl.build_problem(ctrl.dynamics.state(q, v), EstimatedState(time, q, v, None), np.zeros(2), np.zeros(2), START)
        return ctrl._stop

    ctrl._stop = 0.0
    assert stop_at(1.000) == 0.0  # the rule holds from now: not on the stop yet
    assert stop_at(1.005) == 0.0
    assert stop_at(1.006, -0.05) == 0.0  # too fast for a tick: the wait starts again
    assert stop_at(1.007) == 0.0
    assert stop_at(1.016) == 0.0
    assert stop_at(1.017) == 1.0  # 10 ms unbroken: on it
    assert stop_at(1.018, -0.05) == 1.0  # and held there


@pytest.mark.parametrize("share", ["none", "load"])
def test_the_load_share_adds_its_rows_on_and_off_the_stop(seesaw: World, share: str) -> None:
    ctrl, q = _controller(seesaw, {"contact.share": share})
    on_stop = ctrl.contact.rows(_tick(ctrl, q, 0.0, -1, START, 0.0))
    free = ctrl.contact.rows(_tick(ctrl, q, 0.0, 0, START + 0.1, 0.5))
    # plain: one moment row per foot; shared: + each foot's moment about the desired CoP
    # along the other sole axis, + the two shear-ratio rows
    shared_rows = 6
    assert on_stop.jacobian.shape[0] == (2 if share == "none" else shared_rows)
    assert free.jacobian.shape[0] == (shared_rows if share == "load" else 2)
