"""``ipcontrol observation-model``: record the trials of §6.4.1's learned observation
model of the force plate's roller reading and write the model folder."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ipcontrol.cli.args import EXIT_OK, UsageError, _number


def add_parser(sub: Any) -> None:
    """Add the ``observation-model`` command to the subcommands ``sub``."""
    p = sub.add_parser(
        "observation-model",
        help="record rhc bongo trials with a simulated motion capture and fit the plate's roller observation model",
        description=(
            "Run rhc bongo-board trials with the force plate's roller-sensing error C (§6.4) and the ordinary "
            "estimator, record the roller with a simulated motion capture (10 ms latency, 0.3 mm noise), and "
            "fit the plate's roller reading as a linear function of the roller's position, the foot load cells' "
            "forces and moments and the plank's tilt and rate (§6.4.1). Writes DIR/model.json and "
            "DIR/residuals.json; 'ipcontrol run bongo --controller rhc --estimator learned "
            "--observation-model DIR' uses it. docs/failure_analysis.md."
        ),
        allow_abbrev=False,
    )
    p.add_argument(
        "--roller-sensing-error",
        metavar="C",
        type=_number("a number in s²"),
        default=0.0025,
        help="the plate's roller-sensing error of the recording trials [s²], in [-1, 1] (default 0.0025)",
    )
    p.add_argument("--seeds", type=int, nargs="+", metavar="N", default=[100, 101, 102], help="recording seeds")
    p.add_argument(
        "--duration",
        metavar="S",
        type=_number("a duration in seconds"),
        default=3.0,
        help="length of each recording trial [s] (default 3)",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="the model folder to write")
    p.set_defaults(handler=_cmd_observation_model)


def _cmd_observation_model(args: argparse.Namespace) -> int:
    from ipcontrol.experiments.observation_model import record_observation_model
    from ipcontrol.sim.config import TrialConfig

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"ipcontrol observation-model: error: --out {args.out!r} is not a folder")
    if not 0.5 <= args.duration <= 600:
        raise UsageError(
            f"ipcontrol observation-model: error: --duration must be in [0.5, 600] s, got {args.duration:g}"
        )
    if any(s < 0 for s in args.seeds):
        raise UsageError(f"ipcontrol observation-model: error: --seeds must be non-negative, got {args.seeds}")
    TrialConfig(task="bongo", controller="rhc", roller_sensing_error_s2=args.roller_sensing_error).validate()
    model = record_observation_model(args.roller_sensing_error, out, tuple(args.seeds), args.duration)
    fit = model.fit
    print(
        json.dumps(
            {k: fit[k] for k in ("samples", "rms_error_m", "rms_residual_m", "rms_residual_held_out_m", "coef_truth")},
            default=float,
        )
    )
    print(out)
    return EXIT_OK
