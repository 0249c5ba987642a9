"""``ipcontrol render RUN_DIR``: the video of a recorded trial, from its folder, without
simulating again."""

from __future__ import annotations

import argparse
import sys

from ipcontrol.cli.args import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "render",
        help="render the video of a recorded trial folder offscreen (no simulation)",
        description="Render video.mp4 of a trial folder written by 'ipcontrol run' by replaying its trace's "
        "qpos.* columns in the trial's world (640x360, 30 fps, camera 'front'; needs EGL or OSMesa), with the "
        "time, the pushes and holds acting and the failure overlaid. By default it replaces RUN_DIR/video.mp4; "
        "an existing --out FILE needs --overwrite.",
        allow_abbrev=False,
    )
    p.add_argument(
        "run_dir", metavar="RUN_DIR", help="a trial folder (holding config.toml, trace.parquet, summary.json)"
    )
    p.add_argument("--out", metavar="FILE.mp4", help="write the video to FILE.mp4 instead of RUN_DIR/video.mp4")
    p.add_argument("--overwrite", action="store_true", help="allow replacing an existing --out FILE")
    p.add_argument("--no-overlay", action="store_true", help="no time and event overlay")
    p.add_argument("--quiet", action="store_true", help="no progress bar; print only the file written")
    p.set_defaults(handler=cmd_render)


def cmd_render(args: argparse.Namespace) -> int:
    import os

    from ipcontrol.cli._runs import out_path, write_errors
    from ipcontrol.errors import InvalidValue
    from ipcontrol.experiments.output import VIDEO_FILE
    from ipcontrol.experiments.run_folder import read_run
    from ipcontrol.reports.figures import events_of
    from ipcontrol.reports.video import check_rendering, failure_of, qpos_matrix, render_video
    from ipcontrol.world.world import World

    out = out_path("render", args.out)
    if out is not None:
        if out.suffix.lower() != ".mp4":
            raise InvalidValue(f"--out {str(out)!r}: the video is an MP4 file; give a name ending in .mp4")
        if out.is_dir():
            raise InvalidValue(f"--out {str(out)!r} is a folder; give a file name ending in .mp4")
        if out.exists() and not args.overwrite:
            raise InvalidValue(f"--out {str(out)!r} exists; pass --overwrite to replace it")
        parent = out.parent if str(out.parent) else None
        if parent is not None and (not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK)):
            raise InvalidValue(f"--out {str(out)!r}: {str(parent)!r} is not a writable folder")
    run = read_run(args.run_dir)
    cfg = run.config
    world = World.load(cfg.task, cfg.plant, cfg.physics, robot=cfg.robot)
    qpos_matrix(run.trace, world.nq)  # the trace can be replayed in this world
    check_rendering(world)
    dest = out if out is not None else run.path / VIDEO_FILE
    with write_errors(dest):
        render_video(
            run.trace,
            world,
            dest,
            progress=not args.quiet and sys.stderr.isatty(),
            events=events_of(cfg),
            failure=failure_of(run.summary),
            overlay=not args.no_overlay,
        )
    print(dest if args.quiet else f"wrote {dest}")
    return EXIT_OK
