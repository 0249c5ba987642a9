"""``ipcontrol switching bongo [--json]``: the switching controller's model (thesis §4.11, §6.3.1).

Builds the model the ``switch`` controller's level is given (the hybrid linear model of
the loop beneath, the viable cells, the minimax DP, the SVM plane) through the
controller's cascade, and prints the plane (with Table 6.1 beside it), the grid, the
viable fraction and the DP's time and iterations; ``--json`` prints
:meth:`~ipcontrol.tasks.bongo.switch_model.SwitchingModel.summary` as one JSON object.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ipcontrol.cli.args import UsageError

THESIS_TABLE_6_1: dict[str, dict[str, float]] = {
    "hand tuned": {"X": 0.6, "Y": 1.0, "Z": 0.17, "rho": 0.30},
    "model based": {"X": 0.4, "Y": 1.0, "Z": 0.11, "rho": 0.32},
}
"""Thesis Table 6.1: the decision-surface parameters."""
PLANE_AXES: dict[str, str] = {
    "X": "roller.x",
    "Y": "com_rel_roller.x",
    "Z": "com_rel_roller.x_rate",
    "W": "roller.x_rate",
}
"""How we read Table 6.1's X, Y, Z (the thesis does not define them): the fixed-body
features, the CoM relative to the roller normalised to Y = 1; our fourth coefficient,
of the roller's rate, has no column in the table (W)."""


def table_6_1(summary: dict[str, Any]) -> dict[str, Any] | None:
    """Our plane in Table 6.1's form: the coefficients of :data:`PLANE_AXES` and ρ
    divided by Y's (scaled coordinates, ``x / grid half-width``), and on which side of
    ``X x + Y y + Z z + W w = ρ`` the level switches (``">="``, or ``"<="`` where Y's
    coefficient was negative)."""
    plane = summary.get("plane")
    if plane is None:
        return None
    feats = summary["features"]
    w = plane["w"]
    y = w[feats.index(PLANE_AXES["Y"])]
    out: dict[str, Any] = {k: w[feats.index(f)] / y for k, f in PLANE_AXES.items()}
    out["rho"] = plane["rho"] / y
    out["switch_side"] = ">=" if y > 0 else "<="
    return out


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "switching",
        help="build the mode-switching controller's model (hybrid model, viability, DP, plane) and print it",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        allow_abbrev=False,
    )
    p.add_argument("task", metavar="TASK", help="task world: bongo")
    p.add_argument("--plant", default="ideal", metavar="PLANT", help="plant fidelity: ideal, contact (default: ideal)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a switch controller option")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--figure", metavar="PATH", help="also draw the DP cells, the viable cells and the plane (.png)")
    p.set_defaults(handler=_cmd_switching)


def _cmd_switching(args: argparse.Namespace) -> int:
    from ipcontrol.options import apply_overrides
    from ipcontrol.tasks.bongo.switch import build_switching_model
    from ipcontrol.tasks.bongo.switch_options import SwitchOptions
    from ipcontrol.world import World
    from ipcontrol.world.worlds import PLANTS

    if args.task != "bongo":
        raise UsageError(
            f"ipcontrol switching: the switching controller is built for the bongo task, not {args.task!r}"
        )
    if args.plant not in PLANTS:
        raise UsageError(f"ipcontrol switching: unknown plant {args.plant!r} (valid: {', '.join(PLANTS)})")
    for item in args.set:
        if "=" not in item:
            raise UsageError(f"ipcontrol switching: --set needs KEY=VALUE, got {item!r}")
    options = apply_overrides(SwitchOptions(), list(args.set))
    if args.figure is not None:
        from ipcontrol.experiments.output import check_out_file

        check_out_file(args.figure, (".png", ".pdf", ".svg"), overwrite=True, option="--figure")
    model = build_switching_model(World.load("bongo", args.plant), options)
    if args.figure is not None:
        from pathlib import Path

        from ipcontrol.experiments.switching import plot_switching

        plot_switching(model, Path(args.figure))
    summary = model.summary()
    summary["table_6_1"] = {"ours": table_6_1(summary), **THESIS_TABLE_6_1, "axes": PLANE_AXES}
    if args.json:
        print(json.dumps(summary, default=float))
        return 0
    print(format_summary(summary))
    return 0


def format_summary(s: dict[str, Any]) -> str:
    """The human-readable report of a switching model's summary."""
    g, v, dp = s["grid"], s["viability"], s["dp"]
    tr = s["transition"]
    lines = [
        f"switching model of the bongo-board (a = {s['amplitude']:g}; features {', '.join(s['features'])})",
        "flow rates [1/s]: " + ", ".join(f"{re:+.3f}{im:+.3f}i" for re, im in s["flow"]["rates_per_s"]),
        f"transition fit: {tr['samples']} samples, relative residual "
        + ", ".join(f"{x:.4f}" for x in tr["relative_residual"]),
        *(
            [
                f"transition check ({tr['check']['samples']} each): prediction RMS on held-out starts at rest "
                + ", ".join(f"{x:.2e}" for x in tr["check"]["held_out_rms"])
                + "; on chained starts (after a transition) "
                + ", ".join(f"{x:.2e}" for x in tr["check"]["chained_rms"])
            ]
            if tr.get("check")
            else []
        ),
        f"mirror check: |F- - F+| {s['mirror_error']['F_max_abs']:.2e}, |f- + f+|/|f+| {s['mirror_error']['f_relative']:.2e}",
        f"grid: {' x '.join(str(c) for c in g['cells'])} cells over "
        + ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in zip(g["lo"], g["hi"], strict=True)),
        f"viable (vertex uncertainty): {v['viable_cells']} cells ({100 * v['viable_fraction']:.3f} %), "
        f"{v['sweeps']} sweeps, {v['seconds']:.2f} s; per uncertainty (fraction of a cell): "
        + ", ".join(f"{k}: {c}" for k, c in s.get("viable_by_uncertainty", {}).items()),
        f"DP ({dp['labels']}): {dp['cells_with_value']} cells with a value ({dp['switch_cells']} switch, "
        f"{dp['wait_cells']} wait), {dp['iterations']} iterations, {dp['seconds']:.2f} s",
    ]
    if "plane" in s:
        p = s["plane"]
        lines.append(
            "plane: switch where "
            + " + ".join(f"{w:+.3f}·{f}/{sc:.3g}" for w, f, sc in zip(p["w"], s["features"], p["scale"], strict=True))
            + f" >= {p['rho']:+.3f}; accuracy {p['train_accuracy']:.3f} (train, {p['n_train']}), "
            f"{p['test_accuracy']:.3f} (held out, {p['n_test']})"
        )
        t = s["table_6_1"]
        ours = t["ours"]
        lines.append("Table 6.1 (Y = 1):      X       Y       Z     rho   (W: roller rate)")
        for name in ("hand tuned", "model based"):
            r = t[name]
            lines.append(f"  thesis {name:<12} {r['X']:6.2f}  {r['Y']:6.2f}  {r['Z']:6.2f}  {r['rho']:6.2f}")
        lines.append(
            f"  ours                {ours['X']:6.2f}  {ours['Y']:6.2f}  {ours['Z']:6.2f}  {ours['rho']:6.2f}"
            f"   W {ours['W']:.2f}; switch where the sum is {ours['switch_side']} rho"
        )
    else:
        lines.append("plane: none (the DP labelled no cells of one kind)")
    return "\n".join(lines)
