"""Content hashes of the things a model is built from (world parameters, policy
gains, reference states), so that a cache can tell whether anything changed."""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

_MODEL_FIELDS: tuple[str, ...] = (
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_iquat",
    "body_pos",
    "body_quat",
    "dof_damping",
    "dof_armature",
    "dof_frictionloss",
    "jnt_range",
    "jnt_limited",
    "jnt_stiffness",
    "qpos_spring",
    "geom_size",
    "geom_pos",
    "geom_friction",
    "eq_data",
    "eq_active0",
    "eq_solref",
    "eq_solimp",
    "actuator_gear",
    "actuator_ctrlrange",
    "tendon_solref_lim",
)


def model_fingerprint(model: mujoco.MjModel) -> str:
    """SHA-256 of a MuJoCo model's physical parameters (masses, inertias, geometry,
    joint properties, constraint and actuator settings, timestep and gravity)."""
    h = hashlib.sha256()
    for name in _MODEL_FIELDS:
        value = getattr(model, name, None)
        if value is not None:
            h.update(name.encode())
            h.update(np.ascontiguousarray(value, dtype=float).tobytes())
    h.update(np.array([model.opt.timestep, *model.opt.gravity, model.opt.integrator], dtype=float).tobytes())
    return h.hexdigest()


def _feed(h: hashlib._Hash, obj: object, depth: int = 0) -> None:
    if depth > 6:
        return
    if obj is None or isinstance(obj, (bool, int, float, str, complex)):
        h.update(repr((type(obj).__name__, obj)).encode())
    elif isinstance(obj, np.ndarray):
        h.update(str(obj.shape).encode())
        h.update(np.ascontiguousarray(obj, dtype=float).tobytes() if obj.dtype != object else repr(obj).encode())
    elif isinstance(obj, np.generic):
        h.update(repr(obj.item()).encode())
    elif isinstance(obj, mujoco.MjModel):
        h.update(model_fingerprint(obj).encode())
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(type(obj).__qualname__.encode())
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            _feed(h, getattr(obj, f.name), depth + 1)
    elif isinstance(obj, Mapping):
        for k in sorted(obj, key=repr):
            h.update(repr(k).encode())
            _feed(h, obj[k], depth + 1)
    elif isinstance(obj, Sequence) and not isinstance(obj, (bytes, bytearray)):
        h.update(b"[")
        for item in obj:
            _feed(h, item, depth + 1)
        h.update(b"]")
    elif isinstance(obj, (bytes, bytearray)):
        h.update(bytes(obj))
    # other objects (MjData, dynamics models, callables) carry no configuration here


def object_fingerprint(obj: object) -> str:
    """SHA-256 of an object's configuration.

    Uses ``obj.fingerprint()`` when the object defines it; otherwise hashes its
    class name and its *public* attributes (names without a leading underscore)
    that are numbers, strings, arrays, dataclasses, mappings or sequences of those,
    plus the physical parameters of any :class:`~ipcontrol.world.World` it holds.
    Private attributes (scratch values such as the last tick's error norm) and the
    current command are deliberately left out."""
    custom = getattr(obj, "fingerprint", None)
    if callable(custom):
        return str(custom())
    h = hashlib.sha256()
    h.update(type(obj).__qualname__.encode())
    attrs = vars(obj) if hasattr(obj, "__dict__") else {}
    for key in sorted(attrs):
        if key.startswith("_"):
            continue
        value = attrs[key]
        model = getattr(value, "model", None)
        if isinstance(model, mujoco.MjModel):  # a World (or anything holding a model)
            h.update(key.encode())
            h.update(model_fingerprint(model).encode())
            continue
        h.update(key.encode())
        _feed(h, value)
    return h.hexdigest()


def combine(*parts: str | bytes) -> str:
    """SHA-256 over several digests or byte strings."""
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode() if isinstance(p, str) else p)
        h.update(b"\x00")
    return h.hexdigest()
