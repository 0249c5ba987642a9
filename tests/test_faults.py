"""The fault policy (ipcontrol.faults), fault injection (ipcontrol.sim.faults, --fault)
and the faults counts of every trial's summary."""

from __future__ import annotations

import argparse
import logging
from typing import Any

import numpy as np
import pytest

from ipcontrol.cli import build_parser, main
from ipcontrol.cli.args import _fault
from ipcontrol.cli.run import format_summary
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.faults import RUNNER_FAULTS, FaultLog, fault_counts, merge_counts
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.policies.rhc.observer import BiasObserver, ObserverNoise
from ipcontrol.sim import simulate
from ipcontrol.sim.config import Fault, SignalNoise, config_from_dict, default_config
from ipcontrol.sim.faults import StaleDetector

# ---------------------------------------------------------------------- the log


def test_fault_log_counts_every_event_and_logs_each_kind_once(caplog: pytest.LogCaptureFixture) -> None:
    log = FaultLog("unit")
    with caplog.at_level(logging.WARNING, logger="ipcontrol.faults"):
        for _ in range(5):
            log.record("qp_fallback", "daqp flag -1")
        log.record("held", n=3)
    assert log.counts() == {"qp_fallback": 5, "held": 3}
    assert caplog.text.count("qp_fallback") == 1 and caplog.text.count("held") == 1
    log.reset()
    assert log.count("qp_fallback") == 0
    assert merge_counts([{"a": 1}, {"a": 2, "b": 1}]) == {"a": 3, "b": 1}
    assert fault_counts(object()) == {}


# ---------------------------------------------------------------------- the observer


def _observer() -> BiasObserver:
    A = np.diag([0.9, 0.8])
    B = np.array([[0.1], [0.05]])
    model = NodeModel(A, B, np.zeros(2), np.array([1e-3, -2e-3]))  # an affine term g != 0
    return BiasObserver(model, 0.2, 0.001, [0], ObserverNoise((1e-3, 1e-3), (1e-2, 1e-2), 1e-3))


def test_a_non_finite_measurement_skips_the_observer_correction() -> None:
    """One NaN measurement is predicted over (not folded into the estimate):
    every later estimate is finite and, 2000 ticks on, within 1e-6 of an observer
    that never saw the NaN (measured 8e-10); a NaN command counts as zero."""
    good, faulty = _observer(), _observer()
    y = np.array([0.01, 0.0])  # a 1 cm bias on feature 0, at rest
    u = np.zeros(1)
    for k in range(2500):
        a = good.update(y, u)
        b = faulty.update(np.array([np.nan, 0.0]) if k == 500 else y, np.full(1, np.nan) if k == 501 else u)
        assert np.all(np.isfinite(b.x)) and np.all(np.isfinite(b.d)), k
    assert faulty.skipped == 1 and good.skipped == 0
    assert faulty.faults() == {
        "observer.non_finite_skipped": 1,
        "observer.non_finite_command": 1,
        "observer.held_input_skipped": 0,
    }
    np.testing.assert_allclose(b.d, a.d, atol=1e-6)
    np.testing.assert_allclose(b.x, a.x, atol=1e-6)


def test_a_skipped_update_is_exactly_the_models_prediction() -> None:
    """The predict-only step is ``z' = F_a z + G_a u + g_a`` (a non-finite command: u = 0);
    before the first finite measurement it returns the prior and does not start."""
    ob = _observer()
    y, u = np.array([0.01, 0.0]), np.array([0.02])
    for _ in range(50):
        ob.update(y, u)
    z0 = ob.internal_state()
    s = ob.update(np.array([np.nan, 0.0]), u)
    want = ob._Fa @ z0 + ob._Ga @ u + ob._ga
    np.testing.assert_allclose(ob.internal_state(), want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s.x, ob.x_ref + want[:2], rtol=1e-12, atol=1e-15)
    z1 = ob.internal_state()
    ob.update(np.array([0.0, np.inf]), np.array([np.nan]))
    np.testing.assert_allclose(ob.internal_state(), ob._Fa @ z1 + ob._ga, rtol=1e-12, atol=1e-15)
    assert ob.skipped == 2 and ob.bad_commands == 0
    fresh = _observer()
    first = fresh.update(np.array([np.nan, np.nan]), u)
    np.testing.assert_array_equal(first.x, fresh.x_ref)
    assert not fresh.started and fresh.skipped == 1


# ---------------------------------------------------------------------- the spec


def test_fault_specs_are_validated_like_pushes() -> None:
    f = _fault("joint_pos:nan:2:0.01:left_knee")
    assert f == Fault("joint_pos", "nan", 2.0, 0.01, "left_knee", 0.0)
    assert _fault("imu_gyro:spike:1:0:2:0.5") == Fault("imu_gyro", "spike", 1.0, 0.0, "2", 0.5)
    assert _fault("actuator:half_limit:2:8:left_ankle_roll").signal == "actuator"
    bad = [
        "joint_pos:nan:2",  # too few fields
        "elbow:nan:2:1",  # unknown signal
        "joint_pos:melt:2:1",  # unknown kind
        "actuator:nan:2:1:left_knee",  # a sensor kind on the actuators
        "actuator:half_limit:2:1",  # no joint
        "joint_pos:nan:x:1",  # not a number
        "joint_pos:nan:2:-1",  # negative duration
        "joint_pos:nan:2:1:left_toe",  # unknown joint
        "imu_gyro:nan:2:1:x",  # not an index
        "joint_pos:nan:nan:1",  # not finite
    ]
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            _fault(text)
    with pytest.raises(InvalidChoice):
        default_config("stand", faults=(Fault("joint_pos", "melt", 0.0, 1.0),)).validate()
    with pytest.raises(InvalidValue):
        default_config("stand", torque_scale_error=0.6).validate()
    cfg = default_config("stand", faults=(f,), torque_scale_error=0.1)
    assert config_from_dict(cfg.to_dict()) == cfg


def test_cli_bad_fault_is_one_line_exit_2(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    out = tmp_path / "trial"
    assert main(["run", "stand", "--fault", "joint_pos:melt:1:1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "KIND" in err and "melt" in err
    assert not out.exists()
    args = build_parser().parse_args(["run", "stand", "--fault", "plate_force:dropout:2:0.05"])
    assert args.fault == [Fault("plate_force", "dropout", 2.0, 0.05)]


# ---------------------------------------------------------------------- the trial loop


class _Hold:
    """A controller that sends the stance torques of its first tick (a PD-less hold),
    or NaN from ``nan_at`` on."""

    name = "hold"

    def __init__(self, nu: int, nan_at: float = np.inf) -> None:
        self.tau = np.zeros(nu)
        self.nan_at = nan_at
        self.seen: list[np.ndarray] = []
        self.held: list[tuple[tuple[str, ...], bool]] = []

    def compute(self, state) -> np.ndarray:  # type: ignore[no-untyped-def]
        self.seen.append(state.measurement.joint_pos.copy())
        self.held.append((state.measurement.held, state.held))
        return np.full_like(self.tau, np.nan) if state.time >= self.nan_at else self.tau

    def internals(self) -> dict[str, float]:
        return {}


def test_every_fault_kind_is_injected_counted_and_never_reaches_the_estimator_as_nan() -> None:
    """One short stand trial with a fault of each kind: the trace shows each as sent
    (NaN, frozen, spiked, zero), the estimator never gets a NaN, and the summary counts
    the NaN ticks and the ticks each fault was active."""
    faults = (
        Fault("joint_pos", "nan", 0.05, 0.01, "left_knee"),
        Fault("imu_orientation", "freeze", 0.1, 0.02),
        Fault("joint_vel", "spike", 0.15, 0.0, "right_knee", 3.0),
        Fault("foot_force", "dropout", 0.2, 0.005),
        Fault("actuator", "half_limit", 0.0, 1.0, "left_ankle_roll"),
    )
    cfg = default_config("stand", controller="base", duration_s=0.3, faults=faults, torque_scale_error=0.1)
    from ipcontrol.experiments.trial import run_trial

    res = run_trial(cfg)
    s, t = res.summary, res.trace
    assert set(RUNNER_FAULTS) <= set(s["faults"])
    assert s["faults"]["non_finite_input"] == 10
    # stale: the 20 frozen IMU ticks, and the load cells' zeros from their second tick (4)
    assert s["faults"]["stale_input"] == 24
    assert s["faults"]["non_finite_torque"] == 0
    assert s["faults"]["base.torques_held"] == 0  # no NaN reached the base policy's state
    ticks = {f["signal"]: f["ticks"] for f in s["injected_faults"]}
    assert ticks == {"joint_pos": 10, "imu_orientation": 20, "joint_vel": 1, "foot_force": 5, "actuator": 300}
    assert 0.9 <= s["torque_scale_min"] < s["torque_scale_max"] <= 1.1
    time = t["time"]
    nan_rows = np.isnan(t["sensor.joint_pos.left_knee"])
    assert nan_rows.sum() == 10 and np.all((time[nan_rows] >= 0.05 - 1e-9) & (time[nan_rows] < 0.06))
    frozen = (time >= 0.1 - 1e-9) & (time < 0.12 - 1e-9)
    quat = np.column_stack([t[f"sensor.imu_quat.{a}"] for a in "wxyz"])
    assert np.all(quat[frozen] == quat[np.flatnonzero(frozen)[0] - 1])  # the value before the fault
    assert not np.all(quat[frozen][0] == quat[np.flatnonzero(frozen)[-1] + 1])  # noisy again after it
    k = int(np.flatnonzero(np.isclose(time, 0.15))[0])
    v = t["sensor.joint_vel.right_knee"]
    # 3 rad/s above its neighbours, within 0.2 (noise 5 mrad/s; the joint's true rate
    # moves on the next tick as the base policy answers the spike: measured 3.096)
    assert v[k] - 0.5 * (v[k - 1] + v[k + 1]) == pytest.approx(3.0, abs=0.2)
    drop = (time >= 0.2 - 1e-9) & (time < 0.205 - 1e-9)
    assert np.all(t["sensor.foot_force.left.z"][drop] == 0.0)
    assert s["balanced"], s["failure"]
    line = format_summary(s).splitlines()[0]
    assert "faults:" in line and "non_finite_input 10" in line


def test_a_non_finite_torque_never_reaches_the_plant() -> None:
    cfg = default_config("stand", controller="hold", duration_s=0.2)
    ctrl = _Hold(34, nan_at=0.05)
    res = simulate(cfg, ctrl)
    s = res.summary
    assert s["failure"] == "non_finite_torque" and s["failure_time_s"] == pytest.approx(0.05)
    assert s["faults"]["non_finite_torque"] == 1
    # the trial stopped on that tick: the plant's state is finite throughout
    assert np.all(np.isfinite(res.trace["qpos.0"]))


def test_a_nominal_trial_has_zero_fault_counts_and_a_plain_summary_line() -> None:
    # a deadline no tick misses: the counts do not depend on the machine's load
    cfg = default_config("stand", controller="hold", duration_s=0.05, control_deadline_s=3600.0)
    s = simulate(cfg, _Hold(34)).summary
    assert {k: s["faults"][k] for k in RUNNER_FAULTS} == dict.fromkeys(RUNNER_FAULTS, 0)
    assert isinstance(s["control_tick_overruns"], int)
    assert "injected_faults" not in s
    summary = {**s, "faults": {k: 0 for k in s["faults"]}}
    assert "faults:" not in format_summary(summary)


def test_the_mixing_controller_holds_its_torques_on_a_non_finite_state() -> None:
    """A NaN joint angle: it holds the last torques and counts the tick."""
    from ipcontrol.estimation.kinematic import EstimatedState
    from ipcontrol.policies.mixing.controller import MixingController
    from ipcontrol.world import World

    world = World.load("stand", "ideal")
    ctrl = MixingController(world)
    q = world.stance_qpos()
    tau0 = ctrl.compute(EstimatedState(0.0, q, np.zeros(world.nv), None))
    bad = q.copy()
    bad[world.actuated_qpos[3]] = np.nan
    tau = ctrl.compute(EstimatedState(0.001, bad, np.zeros(world.nv), None))
    np.testing.assert_array_equal(tau, tau0)
    assert ctrl.faults()["mixing.torques_held"] == 1


def test_quick_fault_survival_runs_both_controllers(tmp_path) -> None:
    from ipcontrol.experiments.reproduce import run_experiment

    results, table = run_experiment("fault-survival", tmp_path, quick=True)
    rows = results["rows"]
    assert {r["controller"] for r in rows} == {"rhc", "mixing"}
    for r in rows:
        assert r["balanced"], r
        assert r["faults"].get("non_finite_torque", 0) == 0
        if "NaN" in r["fault"]:
            assert r["faults"]["non_finite_input"] == 30
            assert not any(k.endswith("_held") and k.startswith("rhc") for k in r["faults"]), r
    assert "fault-survival" not in table and "NaN bursts" in table


# ---------------------------------------------------------------------- stale readings


def test_the_stale_rule_flags_an_exact_repeat_of_a_noisy_channel_once_it_has_changed() -> None:
    """Column by column against the rule written out: checked (noise > 0) and armed
    (changed once between two non-NaN values) columns that repeat are hits."""
    cfg = default_config("stand", signals={"joint_pos": SignalNoise(noise_std=1e-4)})
    det = StaleDetector(cfg, 2)  # two joints: joint_pos is columns 0, 1; the rest noiseless
    width = det.groups[-1][2].stop
    assert width == 2 * 3 + 6 + 6 + 4 + 3 + 3 + 4 + 3 + 1 + 2
    rows = np.zeros((6, width))
    rows[:, 0] = [0.1, 0.1, 0.2, 0.2, np.nan, np.nan]  # repeat before any change: no hit
    rows[:, 1] = [0.5, 0.6, 0.7, 0.8, 0.8, 0.9]  # a repeat at tick 4
    rows[:, 2:] = 7.0  # noiseless columns repeat forever: never checked
    hits = [det.check(r) for r in rows]
    assert hits == [False, False, False, True, True, False]
    # tick 3: column 0 repeats 0.2 after its change 0.1 -> 0.2; tick 4: column 1
    assert det.stale_fields() == ()  # tick 5 hit nothing (NaN is never equal)
    det2 = StaleDetector(cfg, 2)
    for r in rows[:4]:
        det2.check(r)
    assert det2.stale_fields() == ("joint_pos",)
    assert not StaleDetector(default_config("stand", signals={}), 2).active


def _stand(faults: tuple[Fault, ...], **kw: Any) -> tuple[dict[str, Any], _Hold]:
    cfg = default_config("stand", controller="hold", duration_s=0.2, faults=faults, **kw)
    ctrl = _Hold(34)
    return simulate(cfg, ctrl).summary, ctrl


def test_a_frozen_reading_is_detected_held_and_skips_the_correction() -> None:
    """A 20 ms encoder freeze on one joint: exactly its 20 ticks are stale (no false
    alarm on the 181 others), the joint group is named held and the estimate is marked
    held (the estimator reads joint angles); a dropout of a group the estimator does
    not read (foot load cells) is held but leaves the estimate unmarked."""
    s, ctrl = _stand(
        (Fault("joint_pos", "freeze", 0.05, 0.02, "left_knee"), Fault("foot_force", "dropout", 0.12, 0.01))
    )
    assert s["faults"]["stale_input"] == 20 + 9 and s["faults"]["non_finite_input"] == 0
    held = [k for k, (names, _) in enumerate(ctrl.held) if names]
    assert held == list(range(50, 70)) + list(range(121, 130))
    assert all(ctrl.held[k] == (("joint_pos",), True) for k in range(50, 70))
    assert all(ctrl.held[k] == (("foot_force",), False) for k in range(121, 130))
    # the held group is the last good reading: the frozen value, the tick before the fault
    assert all(np.array_equal(ctrl.seen[k], ctrl.seen[49]) for k in range(50, 70))


def test_a_freeze_is_not_stale_without_noise_and_a_delay_line_raises_no_false_alarm() -> None:
    quiet = {k: SignalNoise() for k in ("joint_pos",)}
    s, _ = _stand((Fault("joint_pos", "freeze", 0.05, 0.02),), signals=quiet)
    assert s["faults"]["stale_input"] == 0  # a noiseless reading may repeat: never checked
    delayed = {"joint_pos": SignalNoise(noise_std=1e-4, delay_ms=8.0), "imu_gyro": SignalNoise(noise_std=2e-3)}
    s, ctrl = _stand((), signals=delayed)
    assert s["faults"]["stale_input"] == 0  # the delay line's first 8 equal readings
    assert np.array_equal(ctrl.seen[0], ctrl.seen[8])


def test_a_held_input_makes_the_observer_predict_only() -> None:
    """``predict`` is the model's prediction ``F_a z + G_a u + g_a``, counted apart."""
    ob = _observer()
    y, u = np.array([0.01, 0.0]), np.array([0.02])
    for _ in range(30):
        ob.update(y, u)
    z0 = ob.internal_state()
    s = ob.predict(u)
    np.testing.assert_allclose(ob.internal_state(), ob._Fa @ z0 + ob._Ga @ u + ob._ga, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s.x, ob.x_ref + ob.internal_state()[:2], rtol=1e-12, atol=1e-15)
    ob.predict(u)
    assert ob.faults() == {
        "observer.non_finite_skipped": 0,
        "observer.non_finite_command": 0,
        "observer.held_input_skipped": 2,
    }


# ---------------------------------------------------------------------- deadlines


def test_control_ticks_past_the_deadline_are_counted() -> None:
    """A deadline of 0 s: every tick overruns (201 of 201); an hour: none does."""
    s, _ = _stand((), control_deadline_s=0.0)
    assert s["faults"]["deadline_overrun"] == 201 == s["control_tick_overruns"]
    s, _ = _stand((), control_deadline_s=3600.0)
    assert s["faults"]["deadline_overrun"] == 0
    assert default_config("stand").deadline_s == pytest.approx(1e-3)
    with pytest.raises(InvalidValue, match="control_deadline_s"):
        default_config("stand", control_deadline_s=-1.0).validate()
