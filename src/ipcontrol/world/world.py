"""A compiled task world: one MuJoCo model instance plus the names of its parts.

The plant and the controller's model are two :class:`World` instances built from the
same :class:`WorldDescription` (:meth:`World.instance`), so a model error can be
applied to one and not the other (DESIGN.md, thesis §6.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.world import props as P
from ipcontrol.world.robot import Robot, load_robot
from ipcontrol.world.worlds import CONTACT_PRELOAD_M, PhysicsOptions, WorldDescription, world_xml

BODY_ALIASES: dict[str, str] = {
    "pelvis": "pelvis",
    "torso": "torso",
    "chest": "torso",
    "head": "head",
    "board": "board",
    "plank": "board",
    "roller": "roller",
}
"""Short names accepted wherever a body is named (e.g. ``--push roller:50:2:0.2``), as
the generated humanoid names its bodies; a world of another robot maps ``pelvis``,
``torso``/``chest`` and ``head`` to its description's root, IMU and head bodies
(:meth:`World.body_aliases`)."""


@dataclass(frozen=True)
class PropState:
    """State of the task prop, in the world frame.

    Attributes:
        board_angle: rotation of the plank about the world y axis [rad]
            (positive lowers its +x end); 0 on ``stand``.
        board_rate: its rate [rad/s].
        roller_x: lateral position of the roller axis [m] (``bongo`` only, else 0).
        roller_xdot: its velocity [m/s].
        roller_on_board: position of the roller axis along the plank, in the plank
            frame [m] (``bongo`` only).
        board_lowest_z: height of the plank's lowest corner above the floor [m].
    """

    board_angle: float
    board_rate: float
    roller_x: float
    roller_xdot: float
    roller_on_board: float
    board_lowest_z: float


def refresh_subtree_masses(model: mujoco.MjModel) -> None:
    """Recompute ``model.body_subtreemass`` from ``model.body_mass`` (in place).

    MuJoCo fills the subtree masses when it compiles a model; ``mj_comPos`` divides by
    them to give ``subtree_com`` and ``mj_jacSubtreeCom`` weights by them.  Any code that
    writes ``body_mass`` after compilation calls this, or those quantities are those of
    the old masses."""
    sub = np.array(model.body_mass, dtype=float)
    for b in range(model.nbody - 1, 0, -1):  # children have larger ids than parents
        sub[model.body_parentid[b]] += sub[b]
    model.body_subtreemass[:] = sub


class World:
    """A compiled task world.

    Attributes:
        description: the MJCF and stance this instance was compiled from.
        model: the MuJoCo model (owned by this instance; safe to modify).
        task, plant: names of the task and plant fidelity.
        robot: the robot's description; ``root_body`` the id of its floating base.
        props: the props' sizes for the robot.
    """

    def __init__(self, description: WorldDescription) -> None:
        self.description = description
        self.task = description.task
        self.plant = description.plant
        self.model = mujoco.MjModel.from_xml_string(description.xml)
        m = self.model
        self.robot: Robot = load_robot(description.robot)
        self.props = description.props
        self.root_body = int(m.body(self.robot.root_body).id)
        joints = self.robot.actuated_joints
        self.actuated_joints: tuple[str, ...] = joints
        self.actuated_dofs = np.array([m.jnt_dofadr[m.joint(n).id] for n in joints], dtype=int)
        self.actuated_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in joints], dtype=int)
        self.torque_limits = np.array([m.actuator(n).ctrlrange[1] for n in joints])
        self.has_board = self.task in ("seesaw", "bongo")
        self.has_roller = self.task == "bongo"
        self._board_body = m.body("board").id if self.has_board else -1
        self._roller_body = m.body("roller").id if self.has_roller else -1
        self._board_geom_ids = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == self._board_body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        ]
        self.sole_sites = {side: m.site(f"{side}_sole").id for side in ("left", "right")}
        self.sole_bodies = {side: m.body(f"{side}_sole").id for side in ("left", "right")}
        left = self.robot.feet["left"]
        self.sole_half_size = (left.sole_length / 2, left.sole_width / 2)
        self.support_body = self._board_body if self.has_board else 0
        self.sole_in_support = self._stance_soles()
        self._prop_joints = {
            j: (int(m.jnt_qposadr[m.joint(j).id]), int(m.jnt_dofadr[m.joint(j).id]))
            for j in ("roller_x", "roller_spin", "board_tilt", "board_slide", "roller_free", "board_free")
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0
        }
        # the ideal bongo-board's four (qpos, dof) addresses, in set_prop_coordinates' order
        planar = ("roller_x", "roller_spin", "board_tilt", "board_slide")
        self._planar_prop = tuple(self._prop_joints[j] for j in planar) if set(planar) <= set(self._prop_joints) else ()

    def _stance_soles(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each sole site's pose in its support body's frame at the stance."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.stance_qpos()
        mujoco.mj_kinematics(self.model, data)
        hp, hm = data.xpos[self.support_body], data.xmat[self.support_body].reshape(3, 3)
        out = {}
        for side, sid in self.sole_sites.items():
            out[side] = (hm.T @ (data.site_xpos[sid] - hp), hm.T @ data.site_xmat[sid].reshape(3, 3))
        return out

    # ------------------------------------------------------------------ building
    @classmethod
    def load(
        cls, task: str, plant: str = "ideal", physics: PhysicsOptions | None = None, robot: str | Robot | None = None
    ) -> World:
        """Build a task world (see :data:`ipcontrol.world.TASKS` and ``PLANTS``) of
        ``robot`` (default: the generated humanoid)."""
        return cls(world_xml(task, plant, physics, robot=robot))

    def instance(self) -> World:
        """A second, independent model instance from the same description."""
        return World(self.description)

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def nu(self) -> int:
        return int(self.model.nu)

    def stance_qpos(self) -> np.ndarray:
        """The stance configuration (all coordinates) [m, rad, quaternion]."""
        m = self.model
        qpos = m.qpos0.copy()
        for j in range(m.njnt):
            value = self.description.stance_qpos[m.joint(j).name]
            adr = m.jnt_qposadr[j]
            qpos[adr : adr + len(value)] = value
        return qpos

    def stance_qpos_at(
        self, board_angle: float = 0.0, roller_x: float = 0.0, tol: float = 1e-10, max_iter: int = 30
    ) -> np.ndarray:
        """The stance with the prop moved: the plank tilted by ``board_angle`` [rad]
        (and on the bongo-board the roller at ``roller_x`` [m], rolling without slip),
        the humanoid re-posed so that each sole keeps its stance pose on the plank.

        Gauss-Newton on the humanoid's coordinates only (the prop stays where it was
        put), minimum-norm steps weighted to keep the pelvis upright.

        Raises:
            InvalidValue: the feet cannot reach their places on the plank.
        """
        m = self.model
        data = mujoco.MjData(m)
        qpos = self.stance_qpos()
        qvel = np.zeros(m.nv)
        self.set_prop_coordinates(qpos, qvel, roller_x=roller_x, board_angle=board_angle)
        humanoid = np.array(
            [dof for dof in range(m.nv) if m.body_rootid[m.dof_bodyid[dof]] == self.root_body], dtype=int
        )
        root_dof = int(m.jnt_dofadr[m.joint("root").id])
        weight = np.ones(len(humanoid))
        weight[np.isin(humanoid, np.arange(root_dof + 3, root_dof + 6))] = 10.0  # keep the pelvis upright
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        err = np.inf
        for _ in range(max_iter):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(m, data)
            mujoco.mj_comPos(m, data)
            hp, hm = data.xpos[self.support_body], data.xmat[self.support_body].reshape(3, 3)
            rows, res = [], []
            for side, sid in self.sole_sites.items():
                p0, r0 = self.sole_in_support[side]
                target_p, target_r = hp + hm @ p0, hm @ r0
                mujoco.mj_jacSite(m, data, jacp, jacr, sid)
                rot_err = np.zeros(3)
                q_have, q_want = np.zeros(4), np.zeros(4)
                mujoco.mju_mat2Quat(q_have, data.site_xmat[sid])
                mujoco.mju_mat2Quat(q_want, target_r.ravel())
                mujoco.mju_subQuat(rot_err, q_want, q_have)  # body-frame rotation error
                rows += [jacp[:, humanoid].copy(), jacr[:, humanoid].copy()]
                res += [target_p - data.site_xpos[sid], data.site_xmat[sid].reshape(3, 3) @ rot_err]
            J, r = np.vstack(rows), np.concatenate(res)
            err = float(np.max(np.abs(r)))
            if err < tol:
                return qpos
            Jw = J / weight
            step = (Jw.T @ np.linalg.solve(Jw @ Jw.T + 1e-12 * np.eye(len(r)), r)) / weight
            dq = np.zeros(m.nv)
            dq[humanoid] = step
            mujoco.mj_integratePos(m, qpos, dq, 1.0)
        raise InvalidValue(f"the feet cannot reach the plank at board angle {board_angle} rad (residual {err:.3g})")

    def stance_joint_angles(self) -> np.ndarray:
        """Actuated joint angles of the stance, in :attr:`actuated_joints` order [rad]."""
        return self.stance_qpos()[self.actuated_qpos]

    def new_data(self) -> mujoco.MjData:
        """A fresh MjData at the stance, with kinematics computed."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.stance_qpos()
        mujoco.mj_forward(self.model, data)
        return data

    # ------------------------------------------------------------------ names
    def body_aliases(self) -> dict[str, str]:
        """Short body names of this world (:data:`BODY_ALIASES`, the robot's bodies
        from its description)."""
        r = self.robot
        out = dict(BODY_ALIASES)
        out.update({"pelvis": r.root_body, "torso": r.imu_body, "chest": r.imu_body})
        if r.head_body:
            out["head"] = r.head_body
        return out

    def body_id(self, name: str) -> int:
        """Resolve a body name or alias (:meth:`body_aliases`) to a body id."""
        target = self.body_aliases().get(name, name)
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, target)
        if bid <= 0:
            raise InvalidChoice("body", name, self.body_names())
        return int(bid)

    def body_names(self) -> list[str]:
        """Valid body names and aliases in this world."""
        names = [self.model.body(b).name for b in range(1, self.model.nbody)]
        aliases = [a for a, t in self.body_aliases().items() if t in names and a not in names]
        return sorted(set(names) | set(aliases))

    # ------------------------------------------------------------------ model errors
    def scale_masses(self, factors: np.ndarray) -> None:
        """Scale each body's mass and inertia by ``factors[body_id]`` (in place).

        Used on the controller's model instance only, to apply the model errors of
        §6.3 (every link mass perturbed by a uniform factor)."""
        factors = np.asarray(factors, dtype=float)
        if factors.shape != (self.model.nbody,) or not np.all(np.isfinite(factors)) or np.any(factors <= 0):
            raise InvalidValue(f"mass factors must be {self.model.nbody} positive finite numbers")
        self.model.body_mass[:] *= factors
        self.model.body_inertia[:] *= factors[:, None]
        refresh_subtree_masses(self.model)

    def humanoid_body_ids(self) -> np.ndarray:
        """Ids of the humanoid's bodies (the root body's subtree)."""
        root = self.root_body
        return np.array([b for b in range(self.model.nbody) if self.model.body_rootid[b] == root], dtype=int)

    # ------------------------------------------------------------------ props
    def prop_state(self, data: mujoco.MjData) -> PropState:
        """Board and roller state read from ``data`` (kinematics must be current)."""
        if not self.has_board:
            return PropState(0.0, 0.0, 0.0, 0.0, 0.0, np.inf)
        bmat = data.xmat[self._board_body].reshape(3, 3)
        angle = float(np.arctan2(-bmat[2, 0], bmat[0, 0]))
        omega = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_BODY, self._board_body, omega, 0)
        rate = float(omega[1])
        lowest = np.inf
        for g in self._board_geom_ids:
            half = self.model.geom_size[g]
            gmat = data.geom_xmat[g].reshape(3, 3)
            # lowest corner of an oriented box: centre z minus sum of |R[2,k]| * half_k
            lowest = min(lowest, float(data.geom_xpos[g][2] - np.abs(gmat[2]) @ half))
        roller_x = roller_xdot = on_board = 0.0
        if self.has_roller:
            rpos = data.xpos[self._roller_body]
            roller_x = float(rpos[0])
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_BODY, self._roller_body, vel, 0)
            roller_xdot = float(vel[3])
            on_board = float((bmat.T @ (rpos - data.xpos[self._board_body]))[0])
        return PropState(angle, rate, roller_x, roller_xdot, on_board, lowest)

    def set_prop_coordinates(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray,
        roller_x: float = 0.0,
        roller_xdot: float = 0.0,
        board_angle: float = 0.0,
        board_rate: float = 0.0,
    ) -> None:
        """Write the prop's generalized coordinates for a rolling-without-slip state.

        The bongo-board is described by the roller's lateral position x and the
        plank's tilt θ; rolling without slip fixes the rest (roller spin φ = x/R,
        plank slide s = x − Rθ).  Works for both plants (planar joints in ``ideal``,
        free bodies in ``contact``).  On the seesaw only ``board_angle``/``rate``
        matter."""
        pj = self._prop_joints
        if not pj:  # the board is locked (or there is no prop)
            return
        if self.task == "seesaw":
            qa, da = pj["board_tilt"]
            qpos[qa], qvel[da] = board_angle, board_rate
            return
        if not self.has_roller:
            return
        R = self.props.roller_radius
        x, xd, th, thd = roller_x, roller_xdot, board_angle, board_rate
        s, sd = x - R * th, xd - R * thd
        if self.plant == "ideal":
            (qx, dx), (qs, ds), (qt, dt), (ql, dl) = self._planar_prop
            qpos[qx], qvel[dx] = x, xd
            qpos[qs], qvel[ds] = x / R, xd / R
            qpos[qt], qvel[dt] = th, thd
            qpos[ql], qvel[dl] = s, sd
            return
        t = np.array([np.cos(th), 0.0, -np.sin(th)])
        n = np.array([np.sin(th), 0.0, np.cos(th)])
        centre = np.array([x, 0.0, P.FORCE_PLATE_PROUD_M + R - CONTACT_PRELOAD_M])
        qa, da = pj["roller_free"]
        qpos[qa : qa + 3] = centre
        qpos[qa + 3 : qa + 7] = (np.cos(x / R / 2), 0.0, np.sin(x / R / 2), 0.0)
        qvel[da : da + 6] = (xd, 0.0, 0.0, 0.0, xd / R, 0.0)
        qa, da = pj["board_free"]
        qpos[qa : qa + 3] = centre + s * t + (R - CONTACT_PRELOAD_M) * n
        qpos[qa + 3 : qa + 7] = (np.cos(th / 2), 0.0, np.sin(th / 2), 0.0)
        lin = np.array([xd, 0.0, 0.0]) + sd * t - s * thd * n + R * thd * t
        qvel[da : da + 6] = (*lin, 0.0, thd, 0.0)

    @property
    def board_half_length(self) -> float:
        """Half the plank's length [m]."""
        return self.props.board_length / 2 if self.has_roller else self.props.seesaw_length / 2
