"""Options as data: nested, frozen, typed option groups, validated in one way.

An option group is a frozen dataclass deriving from :class:`OptionGroup` whose fields
are declared with :func:`option` (a default, one line of doc, a unit, a valid range or
a set of choices).  Groups nest: a field whose type is another group is a sub-group,
addressed by a dotted key (``rhc.horizon``).  The same code does, for every group of
every controller:

- validation at construction (:meth:`OptionGroup.__post_init__`): the type of each
  value (an ``int`` is accepted for a ``float``, a list for a tuple), its range or
  choices; the error (:class:`InvalidOption`) names the dotted key, the bad value and
  what is valid;
- :func:`from_dict` / :func:`to_dict`: nested plain data (TOML tables) and back, unknown
  keys rejected with the list of valid ones; ``to_dict`` omits ``None`` (TOML has no
  null), so every field that may be ``None`` defaults to ``None``;
- :func:`override` / :func:`apply_overrides`: ``group.key=value`` (the command line's
  ``--set``), the value read as a TOML value, or as a bare string when it is not one;
- :func:`describe`: every option with its key, type, default, unit and doc (the
  command line's ``ipcontrol options``).

Example::

    @dataclass(frozen=True)
    class Horizon(OptionGroup):
        nodes: int = option(12, "receding-horizon nodes", lo=1, hi=100)
        node_dt: float = option(0.2, "node spacing", unit="s", gt=0)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from ipcontrol.errors import InvalidValue

__all__ = [
    "InvalidOption",
    "OptionGroup",
    "OptionInfo",
    "apply_overrides",
    "describe",
    "from_dict",
    "option",
    "override",
    "parse_assignment",
    "to_dict",
]

G = TypeVar("G", bound="OptionGroup")
_META = "ipcontrol.option"


class InvalidOption(InvalidValue):
    """An option key that does not exist, or a value of the wrong type or out of range.

    Attributes:
        key: the dotted key (``rhc.horizon``).
        value: the bad value (None for an unknown key).
    """

    def __init__(self, key: str, message: str, value: object = None) -> None:
        self.key = key
        self.value = value
        self.detail = message
        super().__init__(f"option {key}: {message}")

    def under(self, prefix: str) -> InvalidOption:
        """The same error with its key under ``prefix`` (``prefix.key``)."""
        return InvalidOption(f"{prefix}.{self.key}" if prefix else self.key, self.detail, self.value)


@dataclass(frozen=True)
class _Spec:
    doc: str
    unit: str
    lo: float | None
    hi: float | None
    gt: float | None
    lt: float | None
    choices: tuple[Any, ...] | None
    finite: bool


def option(
    default: Any = dataclasses.MISSING,
    doc: str = "",
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: Iterable[Any] | None = None,
    finite: bool = True,
    factory: Any = dataclasses.MISSING,
) -> Any:
    """A field of an :class:`OptionGroup`.

    Args:
        default: the default value (immutable: a number, string, tuple, None).
        doc: one line of documentation.
        unit: the SI unit (``"s"``, ``"m"``, ``"N"``; empty: none).
        lo, hi: inclusive bounds of a number (or of each number of a tuple).
        gt, lt: exclusive bounds.
        choices: the valid values (strings).
        finite: numbers must be finite (False: ``inf`` is allowed, e.g. "never").
        factory: a default factory instead of ``default`` (a nested group or a dict).
    """
    spec = _Spec(doc, unit, lo, hi, gt, lt, None if choices is None else tuple(choices), finite)
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata={_META: spec})
    return dataclasses.field(default=default, metadata={_META: spec})


def _spec(f: dataclasses.Field[Any]) -> _Spec:
    spec = f.metadata.get(_META)
    return spec if isinstance(spec, _Spec) else _Spec("", "", None, None, None, None, None, True)


@dataclass(frozen=True)
class OptionGroup:
    """Base of every option group (module docstring).  Subclasses are frozen
    dataclasses; values are checked (and lists made tuples, ints floats where a float
    is declared) when the group is built."""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):
            value = _coerce(f.name, getattr(self, f.name), hints[f.name], _spec(f))
            object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Checks across fields (override; raise :class:`InvalidOption`)."""

    def replace(self: G, **changes: Any) -> G:
        """A copy with ``changes`` (validated)."""
        return dataclasses.replace(self, **changes)


@typing.no_type_check
def _hints(cls: type) -> dict[str, Any]:
    cache = cls.__dict__.get("_ipc_hints")
    if cache is None:
        import sys

        module = sys.modules.get(cls.__module__)
        cache = typing.get_type_hints(cls, vars(module) if module else None)
        cls._ipc_hints = cache  # a class attribute, not a field
    return cache


def _is_group(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, OptionGroup)


def _optional(tp: Any) -> tuple[Any, bool]:
    """(the type without ``None``, whether ``None`` is allowed)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        none = len(args) < len(typing.get_args(tp))
        return (args[0] if len(args) == 1 else typing.Union[tuple(args)]), none  # noqa: UP007
    return tp, False


def _type_name(tp: Any) -> str:
    tp, none = _optional(tp)
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        inner = _type_name(args[0]) if args else "any"
        name = f"list of {inner}" if len(args) == 2 and args[1] is Ellipsis else f"list of {len(args)}"
    elif origin is dict:
        name = f"table of {_type_name(typing.get_args(tp)[1])}"
    elif origin in (typing.Union, types.UnionType):
        name = " or ".join(_type_name(a) for a in typing.get_args(tp))
    elif _is_group(tp):
        name = "group"
    else:
        name = getattr(tp, "__name__", str(tp))
    return f"{name} or none" if none else name


def _range_text(spec: _Spec) -> str:
    parts = []
    if spec.choices is not None:
        return "one of " + ", ".join(str(c) for c in spec.choices)
    if spec.gt is not None:
        parts.append(f"> {spec.gt:g}")
    if spec.lo is not None:
        parts.append(f">= {spec.lo:g}")
    if spec.lt is not None:
        parts.append(f"< {spec.lt:g}")
    if spec.hi is not None:
        parts.append(f"<= {spec.hi:g}")
    return " and ".join(parts)


def _check_number(key: str, value: float, spec: _Spec) -> None:
    bad = (
        math.isnan(value)
        or (spec.finite and not math.isfinite(value))
        or (spec.lo is not None and value < spec.lo)
        or (spec.hi is not None and value > spec.hi)
        or (spec.gt is not None and value <= spec.gt)
        or (spec.lt is not None and value >= spec.lt)
    )
    if bad:
        valid = _range_text(spec) or "a finite number"
        raise InvalidOption(key, f"{value!r} is out of range; valid: {valid}", value)


def _coerce(key: str, value: Any, tp: Any, spec: _Spec) -> Any:
    """``value`` as type ``tp`` (checked against ``spec``), or :class:`InvalidOption`."""
    inner, none = _optional(tp)
    if value is None:
        if none:
            return None
        raise InvalidOption(key, f"must be a {_type_name(tp)}, got none", value)
    if _is_group(inner):
        if isinstance(value, inner):
            return value
        if isinstance(value, Mapping):
            return from_dict(inner, value, key)
        raise InvalidOption(key, f"must be a table of options, got {value!r}", value)
    origin = typing.get_origin(inner)
    if origin in (typing.Union, types.UnionType):  # e.g. bool | str: the first that fits
        for alt in typing.get_args(inner):
            try:
                return _coerce(key, value, alt, spec)
            except InvalidOption:
                continue
        raise InvalidOption(key, f"must be a {_type_name(tp)}, got {value!r}", value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise InvalidOption(key, f"must be a {_type_name(tp)}, got {value!r}", value)
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(key, v, args[0], spec) for v in value)
        if len(args) != len(value):
            raise InvalidOption(key, f"must be a list of {len(args)} values, got {value!r}", value)
        return tuple(_coerce(key, v, a, spec) for v, a in zip(value, args, strict=True))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise InvalidOption(key, f"must be a {_type_name(tp)}, got {value!r}", value)
        vt = typing.get_args(inner)[1]
        out = {}
        for k, v in value.items():
            if spec.choices is not None and k not in spec.choices:
                raise InvalidOption(
                    f"{key}.{k}", f"is not a key of this table; valid: {', '.join(map(str, spec.choices))}", v
                )
            out[str(k)] = _coerce(f"{key}.{k}", v, vt, dataclasses.replace(spec, choices=None))
        return out
    if inner is bool:
        if not isinstance(value, bool):
            raise InvalidOption(key, f"must be true or false, got {value!r}", value)
        return value
    if inner is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise InvalidOption(key, f"must be an integer, got {value!r}", value)
        _check_number(key, value, spec)
        return value
    if inner is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidOption(key, f"must be a number, got {value!r}", value)
        value = float(value)
        _check_number(key, value, spec)
        return value
    if inner is str:
        if not isinstance(value, str):
            raise InvalidOption(key, f"must be a string, got {value!r}", value)
        if spec.choices is not None and value not in spec.choices:
            raise InvalidOption(key, f"{value!r} is not valid; valid: {', '.join(map(str, spec.choices))}", value)
        return value
    return value  # any other annotation: taken as given


def fields_of(cls: type[OptionGroup]) -> tuple[str, ...]:
    """The option names of a group (its fields)."""
    return tuple(f.name for f in dataclasses.fields(cls))


def from_dict(cls: type[G], data: Mapping[str, Any], prefix: str = "") -> G:
    """A group from nested plain data; unknown keys raise :class:`InvalidOption`
    naming the key and listing the valid ones."""
    valid = fields_of(cls)
    for key in data:
        if key not in valid:
            where = f"{prefix}.{key}" if prefix else str(key)
            raise InvalidOption(where, f"unknown option; valid keys here: {', '.join(valid)}")
    try:
        return cls(**dict(data))
    except InvalidOption as err:
        raise err.under(prefix) from None


def to_dict(group: OptionGroup) -> dict[str, Any]:
    """Nested plain data (TOML-writable; ``None`` omitted)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(group):
        value = getattr(group, f.name)
        if value is None:
            continue
        out[f.name] = to_dict(value) if isinstance(value, OptionGroup) else _plain(value)
    return out


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def parse_value(text: str) -> Any:
    """A value from the command line: a TOML value (``12``, ``0.5``, ``true``,
    ``[1, 2]``, ``"x"``, ``inf``), else the text itself as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str) -> tuple[str, Any]:
    """``group.key=value`` → (``"group.key"``, value) (:func:`parse_value`)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise InvalidOption(text, "expected KEY=VALUE (e.g. rhc.horizon=12)")
    return key, parse_value(value.strip())


def override(group: G, key: str, value: Any) -> G:
    """A copy of ``group`` with the dotted ``key`` set to ``value`` (validated)."""
    head, _, rest = key.partition(".")
    valid = fields_of(type(group))
    if head not in valid:
        raise InvalidOption(key, f"unknown option; valid keys: {', '.join(_leaf_keys(type(group)))}")
    current = getattr(group, head)
    if rest and isinstance(current, OptionGroup):
        try:
            new: Any = override(current, rest, value)
        except InvalidOption as err:  # its key is relative to the sub-group
            raise err.under(head) from None
    elif rest and isinstance(current, dict):
        new = {**current, rest: value}
    elif rest:
        raise InvalidOption(key, f"{head} is an option, not a group of options")
    else:
        new = value
    return dataclasses.replace(group, **{head: new})


def apply_overrides(group: G, assignments: Sequence[str] | Mapping[str, Any]) -> G:
    """``group`` with every ``key=value`` (strings) or ``{key: value}`` applied in order."""
    items = assignments.items() if isinstance(assignments, Mapping) else map(parse_assignment, assignments)
    for key, value in items:
        group = override(group, key, value)
    return group


@dataclass(frozen=True)
class OptionInfo:
    """One option as :func:`describe` lists it."""

    key: str
    type: str
    default: Any
    unit: str
    valid: str
    doc: str

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def describe(cls: type[OptionGroup] | OptionGroup, prefix: str = "") -> list[OptionInfo]:
    """Every leaf option of a group (nested groups flattened to dotted keys); the
    defaults of an instance are its values."""
    inst = cls if isinstance(cls, OptionGroup) else cls()
    hints = _hints(type(inst))
    out: list[OptionInfo] = []
    for f in dataclasses.fields(inst):
        key = f"{prefix}{f.name}"
        value = getattr(inst, f.name)
        tp = hints[f.name]
        if isinstance(value, OptionGroup):
            out += describe(value, key + ".")
            continue
        spec = _spec(f)
        out.append(OptionInfo(key, _type_name(tp), _plain(value), spec.unit, _range_text(spec), spec.doc))
    return out


def _leaf_keys(cls: type[OptionGroup]) -> list[str]:
    return [info.key for info in describe(cls)]
