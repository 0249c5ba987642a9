"""Property-based tests (hypothesis) of the parsers of user input: option groups and
their command-line values, ``--push``, ``--delay``, ``--fault`` and the trial
configuration's TOML round trip.  Each parser either returns the value its input
describes or raises its documented error -- never another exception."""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ipcontrol.cli.args import _delay, _fault, _push
from ipcontrol.errors import IPControlError
from ipcontrol.experiments.io import config_to_toml
from ipcontrol.options import InvalidOption, OptionGroup, from_dict, option, override, parse_assignment, to_dict
from ipcontrol.sim.config import (
    FAULT_KINDS,
    PUSH_AXES,
    SIGNALS,
    Fault,
    Push,
    SignalNoise,
    config_from_dict,
    default_config,
)
from ipcontrol.tasks.bongo import BongoOptions

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
text = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40)


@dataclass(frozen=True)
class _Inner(OptionGroup):
    rate: float = option(1.0, "a rate", unit="1/s", gt=0.0, lt=10.0)


@dataclass(frozen=True)
class _Group(OptionGroup):
    gain: float = option(2.0, "a gain", lo=0.0, hi=100.0)
    mode: str = option("a", "a mode", choices=("a", "b"))
    steps: int = option(3, "a count", lo=1)
    inner: _Inner = option(factory=_Inner, doc="nested")


# ---------------------------------------------------------------------- options
@SETTINGS
@given(x=anything)
def test_a_bounded_option_takes_exactly_its_range(x: float) -> None:
    valid = math.isfinite(x) and 0.0 <= x <= 100.0
    if valid:
        g = from_dict(_Group, {"gain": x})
        assert g.gain == x and from_dict(_Group, to_dict(g)) == g
    else:
        with pytest.raises(InvalidOption) as err:
            from_dict(_Group, {"gain": x})
        assert err.value.key == "gain"


@SETTINGS
@given(x=anything)
def test_an_exclusive_bound_in_a_nested_group_names_the_dotted_key(x: float) -> None:
    if math.isfinite(x) and 0.0 < x < 10.0:
        assert override(_Group(), "inner.rate", x).inner.rate == x
    else:
        with pytest.raises(InvalidOption) as err:
            override(_Group(), "inner.rate", x)
        assert err.value.key == "inner.rate"


@settings(SETTINGS, max_examples=40)
@given(key=text, value=text)
def test_any_assignment_text_is_applied_or_rejected_as_an_invalid_option(key: str, value: str) -> None:
    try:
        k, v = parse_assignment(f"{key}={value}")
        g = override(_Group(), k, v)
    except InvalidOption:
        return
    assert isinstance(g, _Group)


@SETTINGS
@given(x=finite)
def test_a_number_on_the_command_line_is_that_number(x: float) -> None:
    k, v = parse_assignment(f"gain={x!r}")
    assert k == "gain" and v == x


def test_real_groups_round_trip_through_to_dict() -> None:
    opts = BongoOptions()
    assert from_dict(BongoOptions, to_dict(opts)) == opts


# ---------------------------------------------------------------------- --push / --delay / --fault
@SETTINGS
@given(s=text)
def test_push_text_parses_or_is_a_usage_error(s: str) -> None:
    try:
        p = _push(s)
    except argparse.ArgumentTypeError:
        return
    assert isinstance(p, Push) and p.axis in PUSH_AXES


@SETTINGS
@given(
    target=st.sampled_from(["roller", "board", "pelvis", "torso"]),
    force=anything,
    start=anything,
    duration=anything,
    axis=st.sampled_from(PUSH_AXES),
    offset=anything,
)
def test_a_push_round_trips_and_validates_exactly_its_ranges(
    target: str, force: float, start: float, duration: float, axis: str, offset: float
) -> None:
    p = _push(f"{target}:{force!r}:{start!r}:{duration!r}:{axis}:{offset!r}")
    same = Push(target, force, start, duration, axis, offset)
    assert all(
        a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
        for a, b in zip(vars(p).values(), vars(same).values(), strict=True)
    )
    ok = all(math.isfinite(v) for v in (force, start, duration, offset))
    ok = ok and abs(force) <= 5000 and 0 <= start <= 3600 and 0 <= duration <= 3600 and abs(offset) <= 2
    cfg = default_config("bongo", pushes=(p,))
    if ok:
        cfg.validate()
    else:
        with pytest.raises(IPControlError):
            cfg.validate()


@SETTINGS
@given(s=text)
def test_delay_text_parses_or_is_a_usage_error(s: str) -> None:
    try:
        name, ms = _delay(s)
    except argparse.ArgumentTypeError:
        return
    assert name in SIGNALS and isinstance(ms, float)


@SETTINGS
@given(name=st.sampled_from(SIGNALS), ms=anything)
def test_a_delay_validates_exactly_its_range(name: str, ms: float) -> None:
    got, value = _delay(f"{name}={ms!r}")
    assert got == name and (value == ms or (math.isnan(ms) and math.isnan(value)))
    cfg = default_config("bongo", signals={name: SignalNoise(delay_ms=value)})
    if math.isfinite(ms) and 0 <= ms <= 1000:
        cfg.validate()
    else:
        with pytest.raises(IPControlError):
            cfg.validate()


@SETTINGS
@given(s=text)
def test_fault_text_parses_to_a_valid_fault_or_is_a_usage_error(s: str) -> None:
    try:
        f = _fault(s)
    except argparse.ArgumentTypeError:
        return
    default_config("stand", faults=(f,)).validate()


# ---------------------------------------------------------------------- the config file
configs = st.builds(
    lambda seed, duration, mass, offset, pushes, faults, scale, delay: default_config(
        "bongo",
        seed=seed,
        duration_s=duration,
        mass_error=mass,
        com_offset_m=offset,
        pushes=tuple(pushes),
        faults=tuple(faults),
        torque_scale_error=scale,
        signals={"joint_vel": SignalNoise(noise_std=5e-3, delay_ms=delay)},
    ),
    seed=st.integers(0, 2**31),
    duration=st.floats(0.001, 3600.0),
    mass=st.floats(0.0, 0.9),
    offset=st.floats(-0.2, 0.2),
    pushes=st.lists(
        st.builds(
            Push,
            st.sampled_from(["roller", "pelvis"]),
            st.floats(-5000, 5000),
            st.floats(0, 3600),
            st.floats(0, 3600),
            st.sampled_from(PUSH_AXES),
            st.floats(-2, 2),
        ),
        max_size=3,
    ),
    faults=st.lists(
        st.builds(
            Fault, st.sampled_from(SIGNALS), st.sampled_from(FAULT_KINDS), st.floats(0, 3600), st.floats(0, 3600)
        ),
        max_size=3,
    ),
    scale=st.floats(0.0, 0.5),
    delay=st.floats(0.0, 1000.0),
)


@SETTINGS
@given(cfg=configs)
def test_a_valid_config_round_trips_through_its_toml_file(cfg) -> None:  # type: ignore[no-untyped-def]
    cfg.validate()
    again = config_from_dict(tomllib.loads(config_to_toml(cfg)))
    assert again == cfg


@SETTINGS
@given(key=st.text(min_size=1, max_size=20), value=st.integers() | st.text(max_size=5) | finite)
def test_an_unknown_config_key_is_an_invalid_choice(key: str, value: object) -> None:
    data = default_config("bongo").to_dict()
    if key in data:
        return
    data[key] = value
    with pytest.raises(IPControlError):
        config_from_dict(data)
