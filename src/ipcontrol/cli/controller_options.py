"""A controller's options on the command line: ``--set``, the shorthands of the
thesis's experiments (``--gain-scale``, ``--model``) and ``ipcontrol options``.

Every controller's options are an :class:`~ipcontrol.options.OptionGroup`
(``ipcontrol.controllers.controller_options(name)``); ``--set group.key=value`` is
resolved against it with :func:`ipcontrol.options.apply_overrides` before the trial
starts, and the resolved options (every key, :func:`ipcontrol.options.to_dict`)
become ``TrialConfig.controller_options`` -- what ``config.toml`` records.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from ipcontrol.options import OptionGroup, OptionInfo, apply_overrides, describe, from_dict, override, to_dict

if TYPE_CHECKING:
    from ipcontrol.sim.config import TrialConfig

__all__ = [
    "GAIN_KEYS",
    "MODEL_KEY",
    "controllers_with",
    "format_options",
    "gain_scale_overrides",
    "option_keys",
    "options_class",
    "options_json",
    "resolve_controller_options",
]

GAIN_KEYS: tuple[tuple[str, str], ...] = (("gains.Kp", "gains.Ks"), ("base.gains.Kp", "base.gains.Ks"))
"""Where ``--gain-scale`` finds the base policy's stiffness and damping (``base``,
``rhc``)."""
MODEL_KEY = "task_model.kind"
"""The key ``--model`` sets (``rhc``)."""


class ShorthandError(ValueError):
    """A shorthand given for a controller whose options lack its key."""


def options_class(name: str) -> type[OptionGroup]:
    """The options class of the controller ``name``.

    Raises:
        InvalidChoice: an unknown controller (the message lists the valid ones).
        InvalidValue: a controller whose options are not an option group.
    """
    from ipcontrol.controllers import controller_names, controller_options
    from ipcontrol.errors import InvalidChoice, InvalidValue

    if name not in controller_names():
        raise InvalidChoice("controller", name, controller_names())
    cls = controller_options(name)
    if not (isinstance(cls, type) and issubclass(cls, OptionGroup)):
        raise InvalidValue(f"the options of controller {name!r} ({cls.__name__}) are not an option group")
    return cls


def option_keys(cls: type[OptionGroup]) -> set[str]:
    """Every dotted key of an options class."""
    return {info.key for info in describe(cls)}


def controllers_with(*keys: str) -> list[str]:
    """The registered controllers whose options have one of ``keys``."""
    from ipcontrol.controllers import controller_names, controller_options

    out = []
    for name in controller_names():
        cls = controller_options(name)
        if isinstance(cls, type) and issubclass(cls, OptionGroup) and option_keys(cls) & set(keys):
            out.append(name)
    return out


def gain_scale_overrides(options: OptionGroup, kp: float = 1.0, kd: float = 1.0) -> dict[str, float]:
    """``--gain-scale kp=X,kd=Y``: ``{gains.Kp: Kp·X, gains.Ks: Ks·Y/√X}`` (or the
    ``base.gains.…`` keys) from the values in ``options``.  The modal damping is
    ``Ks·2√(k m)``, so scaling the stiffness by X and the damping by Y scales ``Ks`` by
    ``Y/√X`` (thesis Fig. 6.5).

    Raises:
        ShorthandError: ``options`` has neither key.
    """
    keys = option_keys(type(options))
    for kp_key, ks_key in GAIN_KEYS:
        if kp_key in keys and ks_key in keys:
            Kp, Ks = _get(options, kp_key), _get(options, ks_key)
            return {kp_key: Kp * kp, ks_key: Ks * kd / math.sqrt(kp)}
    raise ShorthandError("--gain-scale")


def _get(group: Any, key: str) -> Any:
    for part in key.split("."):
        group = getattr(group, part)
    return group


def _shorthand_error(flag: str, keys: Sequence[str], controller: str) -> ValueError:
    from ipcontrol.errors import InvalidValue

    valid = controllers_with(*keys)
    return InvalidValue(
        f"{flag} sets {' or '.join(keys)}, which controller {controller!r} does not have; it applies to "
        f"controllers: {', '.join(valid) if valid else 'none'}"
    )


def resolve_controller_options(
    config: TrialConfig,
    assignments: Sequence[str] = (),
    *,
    gain_scale: Mapping[str, float] | None = None,
    model: str | None = None,
) -> TrialConfig:
    """``config`` with its controller's options resolved: ``config.controller_options``
    read into the controller's options class, every ``KEY=VALUE`` of ``assignments``
    applied in order, then ``--gain-scale`` (``gain_scale``: ``kp``/``kd``) and
    ``--model`` (``model``), and the result written back as nested plain data (every key).

    Raises:
        InvalidOption: a bad key or value (named, with the valid keys or values).
        InvalidValue: a shorthand for a controller that lacks its key (the message
            names the controllers it applies to), or a controller whose options are
            not an option group while something is to be set.
    """
    from ipcontrol.controllers import controller_options

    cls = controller_options(config.controller)
    if not (isinstance(cls, type) and issubclass(cls, OptionGroup)):
        if assignments or gain_scale or model:
            options_class(config.controller)  # raises: not an option group
        return config
    options = apply_overrides(from_dict(cls, config.controller_options), list(assignments))
    if gain_scale:
        try:
            changes = gain_scale_overrides(options, gain_scale.get("kp", 1.0), gain_scale.get("kd", 1.0))
        except ShorthandError:
            raise _shorthand_error("--gain-scale", [kp for kp, _ in GAIN_KEYS], config.controller) from None
        options = apply_overrides(options, changes)
    if model is not None:
        if MODEL_KEY not in option_keys(cls):
            raise _shorthand_error("--model", [MODEL_KEY], config.controller)
        options = override(options, MODEL_KEY, model)
    return config.replace(controller_options=to_dict(options))


def _text(value: Any) -> str:
    """A default as the command line writes it (a TOML value; ``none`` for None)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "inf" if value == math.inf else "-inf" if value == -math.inf else repr(value)
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_text(v)}" for k, v in value.items()) + "}"
    return str(value)


TABLE_CELL_MAX = 40
"""A longer default or valid range is cut to this many characters in the table
(ending in ``…``; ``--json`` has it whole)."""


def _cell(text: str) -> str:
    return text if len(text) <= TABLE_CELL_MAX else text[: TABLE_CELL_MAX - 1] + "…"


def format_options(infos: Sequence[OptionInfo]) -> str:
    """An aligned table: key, type, default, unit, valid range, doc (a default or
    range longer than :data:`TABLE_CELL_MAX` characters cut, ending in ``…``)."""
    head = ("KEY", "TYPE", "DEFAULT", "UNIT", "VALID", "DOC")
    rows = [head] + [(i.key, i.type, _cell(_text(i.default)), i.unit, _cell(i.valid), i.doc) for i in infos]
    widths = [max(len(r[c]) for r in rows) for c in range(5)]
    lines = []
    for r in rows:
        cells = [r[c].ljust(widths[c]) for c in range(5)]
        lines.append("  ".join([*cells, r[5]]).rstrip())
    return "\n".join(lines)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return "inf" if value > 0 else "-inf" if value < 0 else "nan"
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def options_json(infos: Sequence[OptionInfo]) -> str:
    """A JSON list of objects (``key``, ``type``, ``default``, ``unit``, ``valid``,
    ``doc``); a non-finite default is the string ``"inf"``, a None default ``null``."""
    return json.dumps([_json_safe(i.as_dict()) for i in infos], indent=2, ensure_ascii=False, allow_nan=False)
