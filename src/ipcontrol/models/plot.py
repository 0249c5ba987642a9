"""Figures of the model-reduction chapter: the board-rotation mode (thesis Fig. 3.6).

:func:`board_tilt_poses` computes the poses (no drawing); :func:`plot_board_tilt_poses`
draws them as stick figures in the frontal (x–z) plane.  Regenerate the docs figure
with ``python -m ipcontrol.models.plot docs/figures/board_tilt_mode.png``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ipcontrol.models.eigen import BoardTiltMode, board_tilt_mode
from ipcontrol.models.features import FeatureContext
from ipcontrol.systems import PlantSystem, SystemState
from ipcontrol.systems.base import FloatArray
from ipcontrol.world.world import World


@dataclass(frozen=True)
class Pose:
    """One pose along the mode, in the frontal plane (x lateral, z up) [m].

    Attributes:
        tilt: requested board tilt along the mode [rad]; board_angle: the tilt reached.
        segments: (n, 2, 2) humanoid links (parent body origin → body origin).
        board: (4, 2) corners of the plank's outline; board_normal: (2, 2) a 1 m normal
            from the plank's centre; roller: (x, z, radius).
        com, hip: humanoid CoM and pelvis origin (x, z); roller_x: roller position.
    """

    tilt: float
    board_angle: float
    segments: FloatArray
    board: FloatArray
    board_normal: FloatArray
    roller: tuple[float, float, float]
    com: FloatArray
    hip: FloatArray
    roller_x: float


def board_tilt_poses(world: World, tilts: tuple[float, ...] = (-0.12, 0.0, 0.12)) -> tuple[BoardTiltMode, list[Pose]]:
    """The stance displaced along the board-tilt mode by each tilt [rad] (projected
    onto the constraints), as stick-figure geometry."""
    mode = board_tilt_mode(world)
    plant = PlantSystem(world)
    ref = plant.reference_state()
    m = world.model
    data = mujoco.MjData(m)
    bodies = [b for b in world.humanoid_body_ids() if m.body_parentid[b] in world.humanoid_body_ids()]
    board = world.model.body("board").id
    poses = []
    for tilt in tilts:
        q = np.array(ref.qpos)
        mujoco.mj_integratePos(m, q, mode.full_direction, tilt)
        x = plant.project(SystemState(q, np.zeros(m.nv)))
        data.qpos[:] = x.qpos
        data.qvel[:] = 0.0
        ctx = FeatureContext(world, data)
        th, _, rx, _ = ctx.prop()
        seg = np.array([[data.xpos[m.body_parentid[b]][[0, 2]], data.xpos[b][[0, 2]]] for b in bodies])
        R = data.xmat[board].reshape(3, 3)
        c = data.xpos[board]
        hl, ht = world.board_half_length, 0.01
        corners = np.array(
            [c + R @ np.array([sx * hl, 0.0, sz * ht]) for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        normal = np.array([c[[0, 2]], (c + R[:, 2] * 1.0)[[0, 2]]])
        roller = data.xpos[m.body("roller").id]
        poses.append(
            Pose(
                tilt=float(tilt),
                board_angle=float(th),
                segments=seg,
                board=corners[:, [0, 2]],
                board_normal=normal,
                roller=(float(roller[0]), float(roller[2]), float(world.props.roller_radius)),
                com=np.asarray(ctx.com)[[0, 2]].copy(),
                hip=data.xpos[world.root_body][[0, 2]].copy(),
                roller_x=float(rx),
            )
        )
    return mode, poses


def plot_board_tilt_poses(mode: BoardTiltMode, poses: list[Pose], path: Path) -> None:
    """Draw the poses side by side (frontal view) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(poses), figsize=(3.2 * len(poses), 5.6), sharey=True)
    for ax, p in zip(np.atleast_1d(axes), poses, strict=True):
        for s in p.segments:
            ax.plot(s[:, 0], s[:, 1], color="0.25", lw=2)
        ax.fill(p.board[:, 0], p.board[:, 1], color="#b5824a")
        ax.add_patch(plt.Circle(p.roller[:2], p.roller[2], color="#4a7ab5"))
        ax.annotate("", xy=p.board_normal[1], xytext=p.board_normal[0], arrowprops={"arrowstyle": "->", "color": "C3"})
        ax.plot(*p.hip, "o", color="C2", ms=6, label="hip centre")
        ax.plot(*p.com, "x", color="k", ms=8, mew=2, label="CoM")
        ax.axhline(0.0, color="0.6", lw=1)
        ax.set_title(
            f"board {np.degrees(p.board_angle):+.1f}°\nroller {p.roller_x * 1e3:+.1f} mm, CoM x {p.com[0] * 1e3:+.1f} mm",
            fontsize=9,
        )
        ax.set_aspect("equal")
        ax.set_xlim(-0.55, 0.55)
        ax.set_ylim(-0.05, 1.75)
        ax.set_xlabel("x (lateral) [m]")
    np.atleast_1d(axes)[0].set_ylabel("z [m]")
    np.atleast_1d(axes)[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(
        f"board-tilt mode (mode {mode.index}, effective inertia {mode.effective_inertia:.2f} kg·m²): "
        f"CoM {mode.com_fraction:.1%}, roller {mode.roller_fraction:.1%} of the plank end's motion",
        fontsize=9,
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.94))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "docs/figures/board_tilt_mode.png")
    mode, poses = board_tilt_poses(World.load("bongo", "ideal"))
    plot_board_tilt_poses(mode, poses, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
