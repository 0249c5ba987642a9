"""The calibration rigs of thesis ch. 5, built from a task world's robot.

* :func:`stand_rig`: the pelvis fixed to a rigid stand (§5.1.1, §5.2.1, §5.3), the feet
  in the air, an accelerometer on the pelvis (proximal) and on each foot (distal).
* :class:`LegChain`: one leg's hinge joints, pelvis to foot, read from the model (no
  joint names are written here), with the chain's rotation as a pure function of the
  joint angles (the kinematic calibration's model).
* :func:`coprime_sinusoids`: the joint trajectories of §5.1.1 -- one sinusoid per
  joint, frequencies in ratios of distinct primes, the fastest at most 0.1 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ipcontrol.errors import InvalidValue
from ipcontrol.world.world import World

GRAVITY_M_S2 = 9.81
"""Magnitude of gravity used by the rigs' accelerometer models [m/s²]."""
STAND_CLEARANCE_M = 0.25
"""The stand holds the pelvis this far above its standing height, so no foot reaches
the floor [m]."""
PRIMES: tuple[int, ...] = (5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43)
"""Relative frequencies of the coprime sinusoids (distinct primes)."""


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def rodrigues(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices about the unit ``axis`` by each of ``angles`` [rad]: (n, 3, 3)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    th = np.asarray(angles, dtype=float)[:, None, None]
    return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)


@dataclass(frozen=True)
class LegChain:
    """One leg's hinge joints from the pelvis to the foot, as the model orders them.

    Attributes:
        side: the sole's side (a key of :attr:`World.sole_sites`).
        joints: joint names, proximal first.
        qpos: their qpos addresses.
        dofs: their dof addresses.
        foot_body: id of the last body whose joint moves (the foot; the sole plate is
            welded to it).
        steps: per body on the chain, (body rotation in its parent [3x3], indices into
            :attr:`joints` of its hinges in model order, their axes).
        links: names of the bodies with hinges (thigh ... foot), proximal first.
    """

    side: str
    joints: tuple[str, ...]
    qpos: np.ndarray
    dofs: np.ndarray
    foot_body: int
    steps: tuple[tuple[np.ndarray, tuple[int, ...], tuple[np.ndarray, ...]], ...]
    links: tuple[str, ...] = ()

    def rotation(self, angles: np.ndarray) -> np.ndarray:
        """Rotation of the foot frame in the pelvis frame for each row of ``angles``
        ((n, len(joints)) joint angles [rad]): (n, 3, 3)."""
        return self.link_rotations(angles)[-1]

    def link_rotations(self, angles: np.ndarray) -> list[np.ndarray]:
        """Rotation in the pelvis frame of each moving link (:attr:`links`), (n, 3, 3)
        each, for each row of ``angles`` [rad]."""
        angles = np.atleast_2d(angles)
        rot = np.broadcast_to(np.eye(3), (len(angles), 3, 3)).copy()
        out = []
        for body_rot, idx, axes in self.steps:
            rot = rot @ body_rot
            for i, axis in zip(idx, axes, strict=True):
                rot = rot @ rodrigues(axis, angles[:, i])
            if idx:
                out.append(rot)
        return out


def leg_chains(world: World) -> dict[str, LegChain]:
    """Each leg's chain, pelvis to foot, for every sole of ``world``."""
    return chains_to_soles(world.model, world.sole_bodies, world.root_body)


def chains_to_soles(m: mujoco.MjModel, sole_bodies: dict[str, int], root: int) -> dict[str, LegChain]:
    """Each leg's chain in model ``m``, from the root body (the pelvis, id ``root``) to
    each sole body (side → id)."""
    pelvis = root
    out: dict[str, LegChain] = {}
    for side, sole in sole_bodies.items():
        bodies = []
        b = int(sole)
        while b != pelvis and b > 0:
            bodies.append(b)
            b = int(m.body_parentid[b])
        if b != pelvis:
            raise InvalidValue(f"the {side} sole is not below the pelvis")
        bodies.reverse()
        joints: list[str] = []
        steps = []
        links: list[str] = []
        foot = pelvis
        for body in bodies:
            idx, axes = [], []
            for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
                if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                    raise InvalidValue(f"joint {m.joint(j).name!r} on the {side} leg is not a hinge")
                idx.append(len(joints))
                joints.append(m.joint(j).name)
                axes.append(m.jnt_axis[j].copy())
            if idx:
                foot = body
                links.append(m.body(body).name)
            steps.append((_quat_mat(m.body_quat[body]), tuple(idx), tuple(axes)))
        ids = [m.joint(n).id for n in joints]
        out[side] = LegChain(
            side,
            tuple(joints),
            np.array([m.jnt_qposadr[j] for j in ids], dtype=int),
            np.array([m.jnt_dofadr[j] for j in ids], dtype=int),
            foot,
            tuple(steps),
            tuple(links),
        )
    return out


@dataclass(frozen=True)
class Rig:
    """The fixed-pelvis stand.

    Attributes:
        world: the robot's world the rig was built from (its model is the CAD model).
        model: the rig's MuJoCo model (pelvis welded to the stand, contacts off).
        chains: the legs (:func:`leg_chains`, on the rig's model).
        pelvis_accel: the proximal accelerometer's sensor id (pelvis).
        foot_accel: each leg's distal accelerometer sensor id (foot).
        link_accel: each leg's accelerometer sensor ids, one per moving link
            (:attr:`LegChain.links`; the last is :attr:`foot_accel`).
        stand_tilt_rad: rotation of the stand about the pelvis x axis [rad].
    """

    world: World
    model: mujoco.MjModel
    chains: dict[str, LegChain]
    pelvis_accel: int
    foot_accel: dict[str, int]
    stand_tilt_rad: float
    link_accel: dict[str, tuple[int, ...]]

    def qpos_of(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(joint).id])


def stand_rig(world: World, stand_tilt_rad: float = 0.0) -> Rig:
    """The fixed-pelvis stand for ``world``'s robot (its actuated joints, inertias and
    sole sites unchanged): the floating base removed, the pelvis held
    :data:`STAND_CLEARANCE_M` above its standing height (tilted ``stand_tilt_rad``
    about its x axis), contacts disabled, accelerometer sites at the pelvis and at
    each moving link of each leg (thigh, shank, foot: 5 cm in front of the link's
    origin, 3 cm below it).  Bodies other than the robot's
    (plank, roller) are not in the rig; the robot's masses and inertias are
    ``world``'s (a perturbed instance gives a perturbed rig).

    Raises:
        InvalidValue: a non-finite tilt, or the robot has no free pelvis.
    """
    if not np.isfinite(stand_tilt_rad) or abs(stand_tilt_rad) > 1.0:
        raise InvalidValue(f"stand tilt must be a finite angle within ±1 rad, got {stand_tilt_rad!r}")
    from ipcontrol.world.worlds import world_xml

    base = World(world_xml("stand", "contact", world.description.physics, robot=world.description.robot))
    spec = mujoco.MjSpec.from_string(base.description.xml)
    root_name = base.model.body(base.root_body).name
    pelvis = spec.body(root_name)
    root = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if not root:
        raise InvalidValue("the robot has no floating base to fix to a stand")
    for j in root:
        spec.delete(j)
    for eq in list(spec.equalities):
        spec.delete(eq)
    stance = base.stance_qpos()
    pelvis.pos = stance[0:3] + np.array([0.0, 0.0, STAND_CLEARANCE_M])
    q = np.array(stance[3:7], dtype=float)
    tilt = np.zeros(4)
    mujoco.mju_axisAngle2Quat(tilt, np.array([1.0, 0.0, 0.0]), float(stand_tilt_rad))
    out_q = np.zeros(4)
    mujoco.mju_mulQuat(out_q, q, tilt)
    pelvis.quat = out_q
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    pelvis.add_site(name="calib_pelvis_accel", pos=[0.0, 0.0, 0.05])
    sole_names = {side: base.model.body(b).name for side, b in base.sole_bodies.items()}
    links = {side: c.links for side, c in leg_chains(base).items()}
    names = ["calib_pelvis_accel"]
    for side in sole_names:
        for link in links[side]:
            spec.body(link).add_site(name=f"calib_{link}_accel", pos=[0.05, 0.0, -0.03])
            names.append(f"calib_{link}_accel")
    for name in names:
        spec.add_sensor(
            name=name, type=mujoco.mjtSensor.mjSENS_ACCELEROMETER, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=name
        )
    model = spec.compile()
    model.opt.gravity[:] = (0.0, 0.0, -GRAVITY_M_S2)
    src = world.model
    for b in range(1, model.nbody):  # the world's own inertias (e.g. a perturbed model's)
        sb = mujoco.mj_name2id(src, mujoco.mjtObj.mjOBJ_BODY, model.body(b).name)
        if sb > 0:
            model.body_mass[b] = src.body_mass[sb]
            model.body_ipos[b] = src.body_ipos[sb]
            model.body_inertia[b] = src.body_inertia[sb]
            model.body_iquat[b] = src.body_iquat[sb]

    chains = chains_to_soles(
        model, {side: model.body(n).id for side, n in sole_names.items()}, int(model.body(root_name).id)
    )
    return Rig(
        world=world,
        model=model,
        chains=chains,
        pelvis_accel=int(model.sensor("calib_pelvis_accel").id),
        foot_accel={side: int(model.sensor(f"calib_{links[side][-1]}_accel").id) for side in sole_names},
        stand_tilt_rad=float(stand_tilt_rad),
        link_accel={side: tuple(int(model.sensor(f"calib_{b}_accel").id) for b in links[side]) for side in sole_names},
    )


@dataclass(frozen=True)
class Trajectory:
    """Joint trajectories sampled in time.

    Attributes:
        time: sample times [s], (n,).
        q, qd, qdd: angles [rad], rates [rad/s], accelerations [rad/s²], (n, joints).
        frequencies_hz: each joint's frequency [Hz].
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    frequencies_hz: np.ndarray


def coprime_sinusoids(
    ranges: np.ndarray,
    *,
    duration_s: float,
    sample_hz: float,
    max_frequency_hz: float = 0.1,
    amplitude_fraction: float = 0.35,
    phase_seed: int = 0,
) -> Trajectory:
    """One sinusoid per joint about the middle of its range ((joints, 2) [rad]), with
    ``amplitude_fraction`` of its half-range; frequencies ``max_frequency_hz`` × p / P
    for distinct primes p (the largest, P, gives the fastest joint), so no two joints
    repeat a configuration together within the run (§5.1.1).

    Raises:
        InvalidValue: more joints than :data:`PRIMES`, or a frequency above 0.1 Hz.
    """
    ranges = np.asarray(ranges, dtype=float)
    n = len(ranges)
    if n > len(PRIMES):
        raise InvalidValue(f"at most {len(PRIMES)} joints per trajectory, got {n}")
    if not 0 < max_frequency_hz <= 0.1:
        raise InvalidValue(f"max frequency must be in (0, 0.1] Hz (§5.1.1), got {max_frequency_hz!r}")
    primes = np.array(PRIMES[:n], dtype=float)
    freq = max_frequency_hz * primes / primes.max()
    t = np.arange(0.0, duration_s, 1.0 / sample_hz)
    centre = ranges.mean(axis=1)
    amp = amplitude_fraction * (ranges[:, 1] - ranges[:, 0]) / 2
    phase = np.random.default_rng(phase_seed).uniform(0, 2 * np.pi, n)
    w = 2 * np.pi * freq
    arg = t[:, None] * w + phase
    q = centre + amp * np.sin(arg)
    qd = amp * w * np.cos(arg)
    qdd = -amp * w**2 * np.sin(arg)
    return Trajectory(t, q, qd, qdd, freq)
