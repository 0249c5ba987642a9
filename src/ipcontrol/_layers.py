"""The package's layers, bottom up: a module may import modules of its own layer or
of a layer below, never above (``tests/test_layers.py`` checks the import graph,
imports inside functions and under ``TYPE_CHECKING`` included).

:data:`LAYERS` maps each layer to the top-level names of ``ipcontrol`` it holds (a
subpackage, a module, or ``""`` for the package's own ``__init__``).
"""

from __future__ import annotations

LAYERS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    (
        "base",
        ("errors", "options", "_compiled", "_files", "_version", "_layers", "faults"),
        "errors, option groups, compiled-kernel settings, atomic file writes; importable from anywhere",
    ),
    ("world", ("world",), "the humanoid, its task worlds (MuJoCo descriptions) and the trial's model errors"),
    ("dynamics", ("dynamics",), "constrained rigid-body dynamics, per-tick kinematics, gravity compensation"),
    (
        "estimation",
        ("sensors", "estimation", "adaptation"),
        "sensor readings, the state estimator, online model adaptation",
    ),
    ("calibration", ("calibration",), "ch. 5's calibration rigs and identification procedures, simulated"),
    ("systems", ("systems",), "the System abstraction: plant, closed loop, fingerprints, parallel stepping"),
    ("models", ("models",), "linearization, model reduction, features, action bases, model libraries"),
    ("policies", ("policies",), "task-independent controllers and the controller interface"),
    ("cascade", ("cascade",), "the generic cascade core: levels and the models of the loop beneath each"),
    ("tasks", ("tasks", "controllers"), "each task's assembly (bongo, seesaw) and the controller registry"),
    ("sim", ("sim",), "the trial loop, handed a controller: plant, sensors, disturbances, failures, trace"),
    ("reports", ("reports",), "figures, plots and videos of a trial"),
    ("experiments", ("experiments",), "run_trial by name, trial files, the thesis's experiments"),
    ("cli", ("cli", ""), "the command line and the package's public namespace"),
)
"""(layer, the top-level names it holds, what it holds), bottom up."""


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of a module ``ipcontrol[.top[...]]``.

    Raises:
        KeyError: a module of no layer.
    """
    parts = module.split(".")
    if parts[0] != "ipcontrol":
        raise KeyError(module)
    top = parts[1] if len(parts) > 1 else ""
    for i, (_, names, _) in enumerate(LAYERS):
        if top in names:
            return i
    raise KeyError(module)
