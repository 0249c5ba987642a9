"""The estimator's optional low-pass on the measured joint velocities
(``TrialConfig.joint_velocity_cutoff_hz``, ``run --joint-velocity-cutoff``): its output
against a hand computation of the first-order filter on a step sequence, off (0, the
default) leaves every estimate and the trial's trace bit for bit unchanged, and bad
values are rejected (CLI: exit 2, one line)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NoReturn

import mujoco
import numpy as np
import pytest

from ipcontrol import cli
from ipcontrol.cli.run import resolve_config
from ipcontrol.errors import InvalidValue
from ipcontrol.estimation import EstimatedState, KinematicEstimator
from ipcontrol.experiments.push_envelope import Bracket, EnvelopeSetup, envelope_runs
from ipcontrol.experiments.trial import run_trial
from ipcontrol.sim.config import SignalNoise, TrialConfig, realistic_signals
from ipcontrol.sim.sensors import SensorSuite
from ipcontrol.world import World

FC = 50.0  # Hz


def _stance(world: World, signals: dict[str, SignalNoise]) -> tuple[SensorSuite, mujoco.MjData]:
    sensors = SensorSuite(world, TrialConfig(task=world.task, signals=signals), np.random.default_rng(3))
    data = world.new_data()
    mujoco.mj_forward(world.model, data)
    return sensors, data


def _state(world: World) -> EstimatedState:
    return EstimatedState(0.0, np.zeros(world.nq), np.zeros(world.nv), None)


def test_filter_matches_a_hand_computed_first_order_lowpass() -> None:
    world = World.load("stand", "ideal")
    sensors, data = _stance(world, {})
    base = sensors.read(data)
    n = len(base.joint_vel)
    est = KinematicEstimator(world.instance(), joint_velocity_cutoff_hz=FC)
    out = _state(world)
    ones = np.ones(n)
    # (time [s], measured rate of every joint [rad/s])
    sequence = [(0.0, 0.0), (0.001, 1.0), (0.002, 1.0), (0.004, -1.0), (0.004, 5.0), (0.005, -1.0)]
    a1 = 1.0 - math.exp(-2 * math.pi * FC * 0.001)
    a2 = 1.0 - math.exp(-2 * math.pi * FC * 0.002)
    y0 = 0.0  # the first measurement starts the filter
    y1 = y0 + a1 * (1.0 - y0)
    y2 = y1 + a1 * (1.0 - y1)
    y3 = y2 + a2 * (-1.0 - y2)
    y4 = y3  # a measurement at the same time leaves the filter as it is
    y5 = y4 + a1 * (-1.0 - y4)
    expected = [y0, y1, y2, y3, y4, y5]
    dofs = world.actuated_dofs
    for (t, v), y in zip(sequence, expected, strict=True):
        est.estimate(dataclasses.replace(base, time=t, joint_vel=v * ones), out)
        np.testing.assert_allclose(out.qvel[dofs], y, rtol=0, atol=1e-15)
    assert 0.2 < y1 < 0.3  # 50 Hz at 1 kHz: α ≈ 0.27
    est.reset()  # the next measurement starts the filter again
    est.estimate(dataclasses.replace(base, time=0.006, joint_vel=3.0 * ones), out)
    np.testing.assert_allclose(out.qvel[dofs], 3.0, rtol=0, atol=0)


@pytest.mark.parametrize("task", ["stand", "bongo"])
def test_off_leaves_the_estimates_bit_for_bit(task: str) -> None:
    world = World.load(task, "ideal")
    sensors, data = _stance(world, realistic_signals())
    plain, off = (
        KinematicEstimator(world.instance()),
        KinematicEstimator(world.instance(), joint_velocity_cutoff_hz=0.0),
    )
    on = KinematicEstimator(world.instance(), joint_velocity_cutoff_hz=FC)
    a, b, c = _state(world), _state(world), _state(world)
    differs = False
    for _ in range(20):
        mujoco.mj_step(world.model, data)
        meas = sensors.read(data)
        plain.estimate(meas, a)
        off.estimate(meas, b)
        on.estimate(meas, c)
        np.testing.assert_array_equal(a.qpos, b.qpos)
        np.testing.assert_array_equal(a.qvel, b.qvel)
        np.testing.assert_array_equal(a.qvel[world.actuated_dofs], meas.joint_vel)
        differs = differs or not np.array_equal(c.qvel, a.qvel)
    assert differs  # the filter on acts on the noisy rates


def test_off_leaves_the_trial_trace_unchanged_and_on_changes_it() -> None:
    config = TrialConfig(task="stand", controller="pd", duration_s=0.05, seed=1)
    default = run_trial(config).trace
    off = run_trial(config.replace(joint_velocity_cutoff_hz=0.0)).trace
    on = run_trial(config.replace(joint_velocity_cutoff_hz=FC)).trace
    assert default.names == off.names
    for name in default.names:
        np.testing.assert_array_equal(default[name], off[name], err_msg=name)
    assert any(not np.array_equal(default[n], on[n]) for n in default.names if n.startswith("tau"))


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 1e5, "50", True])
def test_bad_cutoffs_are_rejected(bad: object) -> None:
    with pytest.raises(InvalidValue, match="joint_velocity_cutoff_hz"):
        TrialConfig(joint_velocity_cutoff_hz=bad).validate()  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match="joint_velocity_cutoff_hz"):
        KinematicEstimator(World.load("stand", "ideal").instance(), joint_velocity_cutoff_hz=bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match="joint_velocity_cutoff_hz"):
        EnvelopeSetup(joint_velocity_cutoff_hz=bad)  # type: ignore[arg-type]


def test_push_envelope_passes_the_cutoff_to_its_trials() -> None:
    setup = EnvelopeSetup(joint_velocity_cutoff_hz=FC)
    (run,) = envelope_runs(setup, [Bracket("torso", -1, 2)], 0)
    assert run.config.joint_velocity_cutoff_hz == FC
    assert envelope_runs(EnvelopeSetup(), [Bracket("torso", -1, 2)], 0)[0].config.joint_velocity_cutoff_hz == 0.0


def _never_run(*args: object, **kwargs: object) -> NoReturn:  # pragma: no cover - must not be reached
    raise AssertionError("a rejected command ran a trial")


@pytest.mark.parametrize(
    ("value", "fragment"),
    [("-1", "joint_velocity_cutoff_hz"), ("nan", "joint_velocity_cutoff_hz"), ("abc", "joint-velocity-cutoff")],
)
def test_cli_rejects_bad_values(
    value: str, fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["run", "bongo", "--duration", "0.01", f"--joint-velocity-cutoff={value}"], run_trial=_never_run)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert fragment in err, err
    assert not list(tmp_path.iterdir())


def test_cli_sets_the_cutoff() -> None:
    args = cli.build_parser().parse_args(["run", "bongo", "--joint-velocity-cutoff", "80"])
    assert resolve_config(args).joint_velocity_cutoff_hz == 80.0
    args = cli.build_parser().parse_args(["run", "bongo"])
    assert resolve_config(args).joint_velocity_cutoff_hz == 0.0


def test_bongo_items_pass_the_cutoff_to_every_trial(monkeypatch: pytest.MonkeyPatch) -> None:
    from ipcontrol.experiments import bongo

    seen: list[TrialConfig] = []

    def fake_map(fn: object, runs: list[tuple[str, TrialConfig]], *args: object, **kwargs: object) -> list:
        seen.extend(cfg for _, cfg in runs)
        return [{"label": label, "seed": cfg.seed, "balanced": True} for label, cfg in runs]

    monkeypatch.setattr(bongo, "map_items", fake_map)
    out = bongo.run_item("d", joint_velocity_cutoff_hz=FC)
    assert seen and all(cfg.joint_velocity_cutoff_hz == FC for cfg in seen)
    assert out["joint_velocity_cutoff_hz"] == FC
    seen.clear()
    assert "joint_velocity_cutoff_hz" not in bongo.run_item("d")
    assert seen and all(cfg.joint_velocity_cutoff_hz == 0.0 for cfg in seen)


@pytest.mark.parametrize(
    "argv",
    [
        ["d", "--joint-velocity-cutoff", "-5", "--name", "x"],
        ["d", "--joint-velocity-cutoff", "30"],  # without --name
        ["g", "--joint-velocity-cutoff", "30", "--name", "x"],  # not an item that takes it
    ],
)
def test_bongo_rejects_bad_cutoff_use(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    from ipcontrol.experiments import bongo

    with pytest.raises(SystemExit) as exc:
        bongo.main(argv)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.slow
def test_the_40_hz_lowpass_keeps_the_recipes_failing_torso_cell() -> None:
    """docs/body_pushes.md: the body-push recipe rolls a foot in the torso −x 10 N·s push
    on seed 2 (``foot_rolled`` at 2.19 s); with the 40 Hz joint-velocity low-pass the
    same trial balances its 8 s with the CoP at least 3 mm (5.7 mm measured) inside the
    soles."""
    from ipcontrol.experiments import bongo
    from ipcontrol.experiments.push_envelope import BODY_PUSH_RECIPE
    from ipcontrol.sim.config import Push

    push = (Push("torso", -10.0 / 0.15, 1.0, 0.15),)
    cfg = bongo.config("ideal", 2, 8.0, pushes=push, controller_options=bongo.set_options(BODY_PUSH_RECIPE))
    plain = run_trial(cfg.replace(duration_s=3.0)).summary
    assert plain["failure"] == "foot_rolled", plain
    filtered = run_trial(cfg.replace(joint_velocity_cutoff_hz=40.0)).summary
    assert filtered["balanced"] and filtered["min_cop_margin_m"] > 0.003, filtered
