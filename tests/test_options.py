"""The shared option machinery (ipcontrol.options): validation, overrides, round trips."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from ipcontrol.options import (
    InvalidOption,
    OptionGroup,
    apply_overrides,
    describe,
    from_dict,
    option,
    parse_value,
    to_dict,
)


@dataclass(frozen=True)
class _Horizon(OptionGroup):
    nodes: int = option(12, "nodes", lo=1, hi=100)
    node_dt: float = option(0.2, "node spacing", unit="s", gt=0)
    kind: str = option("linear", "model kind", choices=("linear", "relinearize"))
    scales: tuple[float, ...] | None = option(None, "per-state scale", gt=0)
    start_s: float = option(float("inf"), "start (inf: never)", unit="s", lo=0, finite=False)


@dataclass(frozen=True)
class _Controller(OptionGroup):
    rhc: _Horizon = option(factory=_Horizon, doc="the plan")
    gain: float = option(0.5, "a gain", lo=0)
    weights: dict[str, float] = option(factory=lambda: {"a": 1.0}, doc="weights", choices=("a", "b"), lo=0)


def test_overrides_reach_nested_keys_and_coerce_types() -> None:
    c = apply_overrides(_Controller(), ["rhc.nodes=5", "rhc.kind=relinearize", "weights.b=2", "rhc.scales=[1, 2]"])
    assert c.rhc.nodes == 5 and c.rhc.kind == "relinearize"
    assert c.weights == {"a": 1.0, "b": 2.0}
    assert c.rhc.scales == (1.0, 2.0) and isinstance(c.rhc.scales[0], float)
    assert _Controller().rhc.nodes == 12  # the default is untouched


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("rhc.nodes=0", r"option rhc\.nodes: 0 is out of range; valid: >= 1 and <= 100"),
        ("rhc.nodes=1.5", r"option rhc\.nodes: must be an integer, got 1\.5"),
        ("rhc.nodex=1", r"option rhc\.nodex: unknown option; valid keys: nodes, node_dt, kind, scales, start_s"),
        ("rhc.kind=foo", r"option rhc\.kind: 'foo' is not valid; valid: linear, relinearize"),
        ("gain=-1", r"option gain: -1\.0 is out of range; valid: >= 0"),
        ("gain=nan", r"option gain: nan is out of range"),
        ("gain=inf", r"option gain: inf is out of range"),
        ("weights.z=1", r"option weights\.z: is not a key of this table; valid: a, b"),
        ("rhc.node_dt=abc", r"option rhc\.node_dt: must be a number, got 'abc'"),
        ("nope.x=1", r"option nope\.x: unknown option; valid keys: rhc\.nodes"),
        ("gain.x=1", r"option gain\.x: gain is an option, not a group"),
        ("gain", r"expected KEY=VALUE"),
    ],
)
def test_bad_overrides_name_the_key_value_and_valid_range(assignment: str, message: str) -> None:
    with pytest.raises(InvalidOption, match=message):
        apply_overrides(_Controller(), [assignment])


def test_round_trip_through_plain_data() -> None:
    c = apply_overrides(_Controller(), ["rhc.scales=[1, 2]", "gain=2"])
    data = to_dict(c)
    assert "scales" in data["rhc"] and data["rhc"]["start_s"] == float("inf")
    assert from_dict(_Controller, data) == c
    assert "scales" not in to_dict(_Controller())["rhc"]  # None is omitted (TOML has no null)


def test_from_dict_names_nested_bad_keys() -> None:
    with pytest.raises(InvalidOption, match=r"option rhc\.nodes: -1 is out of range"):
        from_dict(_Controller, {"rhc": {"nodes": -1}})
    with pytest.raises(InvalidOption, match=r"option rhc\.bogus: unknown option"):
        from_dict(_Controller, {"rhc": {"bogus": 1}})


def test_describe_lists_every_leaf_with_type_default_unit_and_doc() -> None:
    rows = {r.key: r for r in describe(_Controller)}
    assert list(rows) == ["rhc.nodes", "rhc.node_dt", "rhc.kind", "rhc.scales", "rhc.start_s", "gain", "weights"]
    assert rows["rhc.node_dt"].unit == "s" and rows["rhc.node_dt"].default == 0.2
    assert rows["rhc.kind"].valid == "one of linear, relinearize"
    assert rows["rhc.scales"].type == "list of float or none"


def test_values_parse_as_toml_or_bare_strings() -> None:
    assert parse_value("12") == 12 and parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value("linear") == "linear" and parse_value('"x"') == "x"
