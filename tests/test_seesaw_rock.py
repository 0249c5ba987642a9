"""Rocking the seesaw (thesis §1.1, §6.1.2): the plank's end switches read off a
trace, the desired-CoM schedule, ``run --rock N`` and the thesis's lower-body
configuration (§6.1.1)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.errors import InvalidValue
from ipcontrol.options import from_dict
from ipcontrol.policies.mixing.options import MixingOptions
from ipcontrol.policies.mixing.plank_options import CrossingOptions, RockOptions
from ipcontrol.policies.mixing.rocking import RockingTarget
from ipcontrol.policies.mixing.servo import lower_body_joints
from ipcontrol.sim.config import TrialConfig
from ipcontrol.tasks.seesaw.rocking import board_end_switches, board_rests, board_rock_backs, rocking_summary
from ipcontrol.world.world import World

LIMIT = 0.1745


def _synthetic(segments: list[tuple[float, float]], dt: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A plank angle that moves linearly between (time, angle) knots."""
    knots_t = np.array([s[0] for s in segments])
    knots_a = np.array([s[1] for s in segments])
    t = np.arange(0.0, knots_t[-1] + dt / 2, dt)
    return t, np.interp(t, knots_t, knots_a)


def test_end_switches_and_the_rock_back_on_a_synthetic_trace() -> None:
    L = LIMIT
    t, a = _synthetic(
        [
            (0.0, -L),
            (2.0, -L),
            (2.3, -0.08),  # leaves the left stop half way and comes back: no switch
            (2.6, -L),
            (4.0, -L),
            (4.6, L),  # over to the right stop ...
            (5.1, L),  # ... rests 0.5 s ...
            (5.7, -L),  # ... and rocks back to the left (the thesis's rock-back)
            (7.0, -L),
            (7.6, L),  # the final switch
            (12.0, L),
        ]
    )
    rests = board_rests(t, a, limit_rad=L)
    assert [r.side for r in rests] == [-1, -1, 1, -1, 1]
    assert board_end_switches(rests) == 3
    backs = board_rock_backs(rests)
    assert len(backs) == 1 and backs[0] == pytest.approx(5.1 + 0.01 / (2 * L / 0.6), abs=0.01)
    summary = rocking_summary({"time": t, "board.angle": a}, limit_rad=L)
    assert summary == {"board_end_switches": 3, "board_rock_backs": 1, "board_rest_sides": [-1, -1, 1, -1, 1]}
    # a slow rocker that rests 3 s on each stop does not rock back
    t2, a2 = _synthetic([(0.0, -L), (1.0, -L), (1.6, L), (4.6, L), (5.2, -L), (8.0, -L)])
    r2 = board_rests(t2, a2, limit_rad=L)
    assert board_end_switches(r2) == 2 and board_rock_backs(r2) == []


def test_a_touch_of_the_other_stop_is_no_rest() -> None:
    # the plank reaches the other stop for 0.1 s (less than REST_S) and returns
    t, a = _synthetic([(0.0, -LIMIT), (1.0, -LIMIT), (1.5, LIMIT), (1.6, LIMIT), (2.1, -LIMIT), (4.0, -LIMIT)])
    rests = board_rests(t, a, limit_rad=LIMIT)
    assert board_end_switches(rests) == 0


def test_bad_traces_are_refused() -> None:
    with pytest.raises(InvalidValue, match="one length"):
        board_rests([0.0, 0.1], [0.0])
    with pytest.raises(InvalidValue, match="must be > 0"):
        board_rests([0.0], [0.0], limit_rad=0.0)


class _Plank:
    """A toy seesaw for the schedule: the plank tips 0.4 s after the desired CoM is
    1 cm past the pivot, and the CoM estimate lags the desired CoM by a first-order
    response of 0.3 s."""

    def __init__(self) -> None:
        self.angle, self.com, self.vel, self.tip_at = -LIMIT, -0.12, 0.0, None

    def step(self, t: float, x_des: float, dt: float) -> None:
        side = 1 if self.angle > 0 else -1
        if self.tip_at is None and (x_des * -side) > 0.01:
            self.tip_at = t
        if self.tip_at is not None:
            s = min((t - self.tip_at) / 0.4, 1.0)
            self.angle = side * LIMIT * (1 - 2 * s)
            if s >= 1.0:
                self.tip_at = None
        v = (x_des - self.com) / 0.3
        self.com += v * dt
        self.vel = v


def test_the_schedule_switches_n_times_and_waits_until_settled() -> None:
    rock, crossing = RockOptions(switches=3), CrossingOptions(speed_m_s=0.01)
    target = RockingTarget(rock, crossing, 0.0, LIMIT, -0.12, start_s=1.0)
    plank = _Plank()
    dt, t = 0.001, 0.0
    xs, angles, phases = [], [], []
    while t < 40.0:
        side = int(np.sign(plank.angle)) if abs(plank.angle) >= LIMIT - 1e-9 else 0
        x = target.update(t, plank.angle, side, plank.com, plank.vel)
        plank.step(t, x, dt)
        xs.append(x)
        angles.append(plank.angle)
        phases.append(target.phase)
        t += dt
    assert target.switches == 3 and target.phase == "done"
    rests = board_rests(np.arange(len(angles)) * dt, np.array(angles), limit_rad=LIMIT)
    assert board_end_switches(rests) == 3
    # it ends at the rest point on the right: the start mirrored (12 cm) + the 2 cm hysteresis
    assert xs[-1] == pytest.approx(0.14)
    # before a new switch starts the plank has rested >= dwell_s and the CoM settled
    x = np.array(xs)
    starts = [i for i in range(1, len(phases)) if phases[i] == "approach" and phases[i - 1] in ("settle", "rest")]
    assert len(starts) == 2
    for i in starts:
        landed = max(k for k in range(i) if abs(angles[k]) < LIMIT - 1e-9)
        assert (i - landed) * dt >= rock.dwell_s - 2 * dt
        assert abs(x[i]) == pytest.approx(0.14)
    # the desired CoM comes to rest 3 mm short of the pivot before it creeps over it
    creep = [i for i in range(1, len(phases)) if phases[i] == "creep" and phases[i - 1] == "approach"]
    assert [abs(x[i]) for i in creep] == pytest.approx([0.003] * 3, abs=1e-4)


def _landed_after_one_switch(rock: RockOptions) -> RockingTarget:
    """A target whose first switch (left to right) has tipped the plank."""
    target = RockingTarget(rock, CrossingOptions(speed_m_s=0.01), 0.0, LIMIT, -0.12, start_s=0.0, omega=3.5)
    target.update(0.0, -LIMIT, -1, -0.12, 0.0)
    target.update(0.1, 0.6 * LIMIT, 0, -0.01, 0.0)  # past half way: the switch is made
    assert target.switches == 1 and target.phase == "settle" and target.direction == 1
    return target


def test_a_landing_under_a_com_the_stop_cannot_hold_rocks_back() -> None:
    # landed on the right stop with the CoM at the pivot, moving left at 2 cm/s: its
    # capture point (0 - 0.02 / 3.5 = -5.7 mm) is short of the CoP's edge (+5 mm)
    rock = RockOptions(switches=2, rock_back=True)
    target = _landed_after_one_switch(rock)
    x = target.update(0.2, LIMIT, 1, 0.0, -0.02)
    assert target.rock_backs == 1 and target.direction == -1 and target.phase == "settle"
    # the desired CoM heads back to the left rest point (the start's distance + hysteresis)
    for k in range(1, 30):
        x = target.update(0.2 + 0.1 * k, LIMIT, 1, -0.05, 0.0)
    assert x == pytest.approx(-0.14) and target.rock_backs == 1
    # a CoM whose capture point is 1 mm past the edge is held: no rock-back
    target = _landed_after_one_switch(rock)
    target.update(0.2, LIMIT, 1, 0.006, 0.0)
    assert target.rock_backs == 0 and target.direction == 1
    # without the option the target keeps the new side
    target = _landed_after_one_switch(RockOptions(switches=2))
    target.update(0.2, LIMIT, 1, 0.0, -0.02)
    assert target.rock_backs == 0 and target.direction == 1


def test_leg_starts_finds_switches_with_and_without_a_rest_between() -> None:
    from ipcontrol.experiments.seesaw_rock import leg_starts

    # the desired CoM: held until 1 s, in to 3 mm short of the pivot, over it to the
    # right rest point (6 cm), straight back at 5 s (no rest: the pace rule started the
    # next switch the tick it arrived), to the left rest point by 8 s, 1 s at rest, again
    t, x = _synthetic(
        [
            (0.0, -0.12),
            (1.0, -0.12),
            (3.0, -0.003),
            (3.5, 0.006),
            (5.0, 0.06),
            (6.5, -0.003),
            (7.0, -0.01),
            (8.0, -0.06),
            (9.0, -0.06),
            (10.0, 0.01),
            (12.0, 0.01),
        ]
    )
    phase = (t >= 0.2).astype(float)
    x = np.where(phase > 0, x, np.nan)  # the desired CoM is not recorded before the mixer
    starts = leg_starts({"time": t, "ctrl.com_des.x": x, "ctrl.phase": phase})
    assert starts == pytest.approx([1.0, 5.0, 9.0], abs=2e-3)


def test_no_switches_holds_the_start() -> None:
    target = RockingTarget(RockOptions(switches=0), CrossingOptions(), 0.0, LIMIT, -0.12)
    assert target.update(5.0, -LIMIT, -1, -0.12, 0.0) == -0.12 and target.phase == "done"


# ---------------------------------------------------------------------- the command line
class _Runner:
    def __init__(self) -> None:
        self.configs: list[TrialConfig] = []

    def __call__(self, config: TrialConfig, *, progress: bool = False) -> Any:
        self.configs.append(config)
        raise KeyboardInterrupt  # stop before anything is written


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["run", "seesaw", "--controller", "mixing", "--rock", "0"], "from 1 to 50"),
        (["run", "seesaw", "--controller", "mixing", "--rock", "-2"], "from 1 to 50"),
        (["run", "seesaw", "--controller", "mixing", "--rock", "51"], "from 1 to 50"),
        (["run", "seesaw", "--controller", "mixing", "--rock", "two"], "'two'"),
        (["run", "seesaw", "--controller", "mixing", "--rock", "1.5"], "'1.5'"),
        (["run", "seesaw", "--controller", "pd", "--rock", "2"], "--rock needs"),
        (["run", "stand", "--controller", "mixing", "--rock", "2"], "--rock needs"),
    ],
)
def test_bad_rock_values_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str], fragment: str
) -> None:
    runner = _Runner()
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)], run_trial=runner) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and fragment in err, err
    assert runner.configs == [] and not out.exists()


def test_rock_sets_the_schedule_and_the_trial_length(tmp_path: Path) -> None:
    runner = _Runner()
    argv = ["run", "seesaw", "--controller", "mixing", "--rock", "6", "--out", str(tmp_path / "o")]
    assert cli.main(argv, run_trial=runner) == 130
    (config,) = runner.configs
    opts = from_dict(MixingOptions, config.controller_options)
    assert opts.com.target == "rock" and opts.seesaw.rock.switches == 6
    assert config.duration_s == 40.0 and config.umbilical_n == 40.0
    runner = _Runner()
    cli.main([*argv[:-2], "--duration", "12", "--out", str(tmp_path / "p")], run_trial=runner)
    assert runner.configs[0].duration_s == 12.0


# ---------------------------------------------------------------------- §6.1.1
def test_lower_body_joints_are_the_fourteen_leg_joints() -> None:
    world = World.load("seesaw")
    legs = lower_body_joints(world)
    expected = [n for n in world.actuated_joints if any(k in n for k in ("hip", "knee", "ankle"))]
    assert list(legs) == expected and len(legs) == 14


def test_the_servo_holds_the_upper_body_and_the_legs_are_mixed() -> None:
    from ipcontrol.experiments.seesaw import scenario_config
    from ipcontrol.experiments.seesaw_reproduce import _with_options
    from ipcontrol.experiments.trial import run_trial
    from ipcontrol.policies.mixing.controller import MixingController

    cfg = _with_options(scenario_config("S1", "ideal", duration_s=0.35), {"posture.upper_body": "servo"})
    made: list[MixingController] = []

    def factory(context: Any) -> MixingController:
        made.append(MixingController.from_context(context))
        return made[-1]

    r = run_trial(cfg, factory)
    assert r.summary["balanced"]
    (ctrl,) = made
    assert ctrl.servo is not None and ctrl.last_solution is not None
    names = list(ctrl.world.actuated_joints)
    legs = set(lower_body_joints(ctrl.world))
    assert {names[j] for j in ctrl.posture.joints} == legs
    assert {names[j] for j in ctrl.servo.joints} == set(names) - legs
    # the torques sent on the upper body are the servo's, and the solve planned with them
    sent = np.array([r.trace[f"tau.{names[j]}"][-1] for j in ctrl.servo.joints])
    assert np.allclose(sent, ctrl.servo.last_tau, atol=1e-9)
    assert np.max(np.abs(ctrl.last_solution.tau[ctrl.servo.joints] - ctrl.servo.last_tau)) < 0.05


def test_the_budget_preset_and_its_sources() -> None:
    from ipcontrol.experiments.seesaw import scenario_config
    from ipcontrol.experiments.seesaw_budget import apply_budget, budget_parts
    from ipcontrol.tasks.seesaw.budget import HARDWARE_BUDGET, budget

    assert budget("hardware") is HARDWARE_BUDGET
    with pytest.raises(Exception, match="valid choices: hardware"):
        budget("lab")
    cfg = apply_budget(scenario_config("S4", "contact"))
    assert cfg.umbilical_n == 40.0 and cfg.mass_error == 0.25 and cfg.mass_error_scope == "controller"
    assert cfg.com_offset_m == HARDWARE_BUDGET.com_error_m
    assert cfg.joint_zero_offsets_rad == {"left_ankle_roll": 0.02, "right_ankle_roll": 0.02}
    assert cfg.signal("joint_vel").delay_ms == 0.0 and cfg.signal("joint_vel").noise_std > 0
    # §6.4, Fig. 6.20: IMU orientation 4 ms, IMU rate 20 ms, on the plank's IMU (noise kept)
    for name, ms in (("board_orientation", 4.0), ("board_gyro", 20.0), ("imu_orientation", 0.0), ("imu_gyro", 0.0)):
        assert cfg.signal(name).delay_ms == ms and cfg.signal(name).noise_std > 0
    assert "Fig. 6.20" in budget_parts()["delays_ms"]["source"]
    delayed = apply_budget(scenario_config("S4"), dataclasses.replace(HARDWARE_BUDGET, delays_ms={"imu_gyro": 20.0}))
    assert delayed.signal("imu_gyro").delay_ms == 20.0 and delayed.signal("imu_gyro").noise_std > 0
    parts = budget_parts()
    assert all(p["source"] for p in parts.values())
    assert parts["umbilical_n"]["source"].startswith("§6.1.3")


def test_a_short_rocking_run_changes_ends_once() -> None:
    from ipcontrol.experiments.seesaw_rock import leg_starts, rock_config
    from ipcontrol.experiments.trial import run_trial

    r = run_trial(rock_config("ideal", 0, 1, duration_s=8.0))
    s = r.summary
    assert s["balanced"], s["failure"]
    assert s["board_end_switches"] == 1 and s["board_rock_backs"] == 0
    assert s["board_rest_sides"] == [-1, 1]
    # the desired CoM started over at 1 s, came to rest short of the pivot and crossed it
    assert leg_starts(r.trace)[0] == pytest.approx(1.0, abs=0.01)
    x_des = np.asarray(r.trace["ctrl.com_des.x"])
    assert x_des[-1] > 0.05


def test_reproduce_s4_budget_quick_writes_its_results(tmp_path: Path) -> None:
    import json

    assert cli.main(["reproduce", "seesaw-S4-budget", "--quick", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["budget"]["umbilical_n"]["value"] == 40.0
    assert {(tuple(r["disabled"]), r["perturbed"]) for r in results["rows"]} == {
        ((), False),
        ((), True),
        (("rhs_offset",), False),
        (("rhs_offset",), True),
    }
    assert all(r["balanced"] for r in results["rows"])  # 0.5 s: the stance phase and the switch
    assert (tmp_path / "s4_budget.png").stat().st_size > 0
