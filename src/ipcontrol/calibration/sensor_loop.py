"""The load-cell calibrations in a trial's loop (thesis §5.2.1, §5.2.2 closed).

A trial with ``calibration_from`` (:class:`ipcontrol.sim.config.TrialConfig`) gives its
robot the load cells the calibration rigs calibrate -- the same draws for the same seed:

* every leg joint's cell carries the true scale and offset of
  :func:`~ipcontrol.calibration.joint_load.joint_cells_truth`;
* each foot's cell carries the eight bridges of
  :func:`~ipcontrol.calibration.foot_load.foot_cells_truth`;

and the controller reads them (:class:`~ipcontrol.sensors.load_cells.LoadCellStage`)
through

* ``"nominal"``: the uncalibrated readings -- scale 1 and offset 0 for the joint cells,
  the cell design's pseudo-inverse for the feet;
* a folder: the fits in it -- ``joint-load.json`` (``ipcontrol calibrate joint-load
  --out DIR``: each cell's recovered scale and offset) and ``foot-load.json``
  (``calibrate foot-load --out DIR``: each foot's ridge-fitted 6×8 matrix); a file the
  folder lacks leaves that group nominal.

The cells' error sizes are the procedures' options recorded in the fit (their
defaults when read nominally); the draw is the trial's seed's: the seed names the
robot.  A fit made with another seed calibrates another robot's cells, and
:func:`load_calibration` refuses it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ipcontrol.calibration.foot_load import FootLoadOptions, foot_cells_truth
from ipcontrol.calibration.joint_load import JointLoadOptions, joint_cells_truth
from ipcontrol.calibration.rig import leg_chains
from ipcontrol.errors import InvalidValue
from ipcontrol.options import from_dict
from ipcontrol.sensors.calibration import LinearCalibration, bridge_design
from ipcontrol.sensors.load_cells import LoadCellStage, nominal_foot_matrix
from ipcontrol.world.world import World

NOMINAL = "nominal"
"""``calibration_from`` value: the cells modelled, read uncalibrated."""
JOINT_LOAD_FILE = "joint-load.json"
FOOT_LOAD_FILE = "foot-load.json"
NOISE_STREAM = 523
"""The bridges' noise in a trial: ``[seed, 523]`` (no stream of the trial's own)."""
SIDES = ("left", "right")


def _read(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict):
            raise ValueError("not a JSON object")
        return doc
    except OSError as err:
        raise InvalidValue(f"cannot read the calibration {str(path)!r}: {err.strerror or err}") from None
    except ValueError as err:
        raise InvalidValue(f"{str(path)!r} is not a calibration ({err})") from None


def load_calibration(calibration_from: str, seed: int | None = None) -> dict[str, Any]:
    """What a ``calibration_from`` value names: ``{"joint": doc | None, "foot": doc |
    None}`` (the fits' JSON documents), both None for :data:`NOMINAL`.

    Raises:
        InvalidValue: not ``nominal`` and not a folder holding at least one of
            :data:`JOINT_LOAD_FILE`, :data:`FOOT_LOAD_FILE`; a file in it that is not
            such a fit; or (``seed`` given) a fit of another seed's robot.
    """
    if calibration_from == NOMINAL:
        return {"joint": None, "foot": None}
    p = Path(calibration_from)
    if not p.is_dir():
        raise InvalidValue(
            f"calibration_from must be {NOMINAL!r} or a folder holding {JOINT_LOAD_FILE} and/or "
            f"{FOOT_LOAD_FILE} ('ipcontrol calibrate joint-load|foot-load --out DIR'), got {calibration_from!r}"
        )
    joint = _read(p / JOINT_LOAD_FILE) if (p / JOINT_LOAD_FILE).is_file() else None
    foot = _read(p / FOOT_LOAD_FILE) if (p / FOOT_LOAD_FILE).is_file() else None
    if joint is None and foot is None:
        raise InvalidValue(f"the calibration folder {str(p)!r} holds neither {JOINT_LOAD_FILE} nor {FOOT_LOAD_FILE}")
    try:
        if joint is not None:
            for name in ("torque_scale", "torque_offset"):
                params = joint["groups"][name]["parameters"]
                if not all(np.isfinite(float(v["recovered"])) for v in params.values()):
                    raise ValueError(f"a non-finite {name}")
            from_dict(JointLoadOptions, joint.get("options", {}))
        if foot is not None:
            for side in SIDES:
                c = np.asarray(foot["metrics"][f"{side}_calibration_matrix"], dtype=float)
                if c.shape != (6, 8) or not np.all(np.isfinite(c)):
                    raise ValueError(f"the {side} matrix is not a finite 6 x 8 matrix")
            from_dict(FootLoadOptions, foot.get("options", {}))
    except (KeyError, TypeError, ValueError) as err:
        raise InvalidValue(
            f"{str(p)!r} holds a calibration that cannot be read ({type(err).__name__}: {err})"
        ) from None
    if seed is not None:
        for name, doc in ((JOINT_LOAD_FILE, joint), (FOOT_LOAD_FILE, foot)):
            if doc is not None and doc.get("seed") != seed:
                raise InvalidValue(
                    f"{str(p / name)!r} calibrates the cells of the robot of seed {doc.get('seed')!r}, "
                    f"the trial's seed is {seed}: calibrate with --seed {seed}, or run with --seed {doc.get('seed')}"
                )
    return {"joint": joint, "foot": foot}


def load_cell_stage(world: World, seed: int, calibration_from: str) -> LoadCellStage | None:
    """The trial's load cells (module description) on ``world``'s robot for the trial's
    ``seed``; None when ``calibration_from`` is empty (the suite's readings as they are)."""
    if not calibration_from:
        return None
    fits = load_calibration(calibration_from, seed)
    labels: dict[str, str] = {}
    joints = tuple(j for c in leg_chains(world).values() for j in c.joints)
    jdoc = fits["joint"]
    jopts = from_dict(JointLoadOptions, jdoc.get("options", {})) if jdoc else JointLoadOptions()
    truth = joint_cells_truth(len(joints), jopts, seed)
    read = LinearCalibration.identity(len(joints))
    labels["joint_torque"] = NOMINAL
    if jdoc is not None:
        scales = jdoc["groups"]["torque_scale"]["parameters"]
        offsets = jdoc["groups"]["torque_offset"]["parameters"]
        read = LinearCalibration(
            np.array([float(scales[j]["recovered"]) if j in scales else 1.0 for j in joints]),
            np.array([float(offsets[j]["recovered"]) if j in offsets else 0.0 for j in joints]),
        )
        labels["joint_torque"] = str(Path(calibration_from) / JOINT_LOAD_FILE)
    fdoc = fits["foot"]
    fopts = from_dict(FootLoadOptions, fdoc.get("options", {})) if fdoc else FootLoadOptions()
    cells = foot_cells_truth(tuple(world.sole_sites), fopts, seed)
    nominal = nominal_foot_matrix(bridge_design())
    foot_read = tuple(
        np.asarray(fdoc["metrics"][f"{side}_calibration_matrix"], dtype=float) if fdoc else nominal for side in SIDES
    )
    labels["foot_wrench"] = str(Path(calibration_from) / FOOT_LOAD_FILE) if fdoc else NOMINAL
    labels["seed"] = str(seed)
    actuated = list(world.actuated_joints)
    return LoadCellStage(
        joint_index=np.array([actuated.index(j) for j in joints], dtype=np.intp),
        joints=joints,
        torque_truth=truth,
        torque_read=read,
        bridges=tuple(cells[s] for s in SIDES),
        foot_read=foot_read,
        rng=np.random.default_rng(np.random.SeedSequence([seed, NOISE_STREAM])),
        labels=labels,
    )
