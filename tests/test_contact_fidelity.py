"""Contact fidelity of the plants, measured rather than assumed.

The issue asks, for the ``contact`` plant: "tune the contact parameters so that in
nominal rolling the slip stays below 1 mm per 100 mm rolled and penetration below
1 mm; measure it, don't assume it".  This module sets up nominal rolling on the real
bongo contact world (default :class:`~ipcontrol.world.PhysicsOptions`) and measures:

* roller slip on the force plate: the roller's translation against its rotation ×
  radius, and as a check the integrated velocity of the roller's material point at
  the plate;
* plank slip on the roller: the roller's travel along the plank against the arc
  rolled off (roller spin minus plank tilt, × radius), and independently the
  integrated tangential velocity of the plank's material point relative to the
  roller's at the top contact;
* penetration: the largest ``-dist`` of roller–plate, roller–plank and sole–plank
  contacts at any physics step;
* foot slip: the largest drift of each sole site in the plank frame;
* sag under the standing load, for both plants, and on the ``ideal`` plant the weld
  sag (sole site against its anchor) and the rolling-constraint violation.

Nominal rolling without a balance controller: the humanoid is held in its stance by
a stiff joint PD with gravity compensation at the 1 kHz tick; a *spotter* stands in
for the balance controller -- a horizontal force at the pelvis keeps the plank's
tilt on a reference (PD), a horizontal force on the plank drives it along a
minimum-jerk path -- so the roller rolls 100-150 mm on the plate while the plank
rolls on the roller.  Every load between the bodies (the humanoid's 92 kg included)
goes through the world's own contacts.  ``docs/worlds.md`` lists the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import pytest

from ipcontrol.world import PhysicsOptions, World, props

R = props.ROLLER_RADIUS_M
TICK_S = 0.001
"""Control tick [s]: the PD and the spotter are updated at 1 kHz."""

SLIP_LIMIT_M_PER_100MM = 1e-3
"""The issue's bound: slip per 100 mm rolled [m]."""
PENETRATION_LIMIT_M = 1e-3
"""The issue's bound on contact penetration [m]."""
FOOT_SLIP_LIMIT_M = 1e-3
"""Bound on the drift of a sole on the plank during nominal rolling [m]."""
MARGIN = 5.0
"""The measured values must stay this many times below the bounds (tuning margin)."""
METRIC_AGREEMENT_M = 5e-6
"""The two independent slip measurements must agree to this [m]."""
FRICTION_USE_LIMIT = {"roller_plate": 0.25, "roller_plank": 0.25, "sole_plank": 0.75}
"""Nominal rolling stays inside the friction cone: largest |tangential| / (μ normal)
of a pair's total force.  Measured: roller pairs ≤ 0.10; the soles ≤ 0.47 (the
splayed bongo stance alone pushes each foot outwards with about 0.2 × its load)."""

# Joint PD that holds the stance (legs and trunk stiff; light distal joints capped).
HOLD_KP = 3000.0  # [N·m/rad]
HOLD_KD = 60.0  # [N·m·s/rad]
HOLD_LIGHT_BANDWIDTH = 150.0  # [rad/s] cap for arms and neck, on the joint's own inertia
HOLD_LIGHT_DAMPING_RATIO = 0.7
STIFF_PREFIXES = ("torso_", "hip_", "knee", "ankle_")

# Spotter: tilt PD through a horizontal force at the pelvis; plank drive.
SPOTTER_TILT_KP = 10000.0  # [N/rad]
SPOTTER_TILT_KD = 1800.0  # [N·s/rad]
SPOTTER_DRIVE_MASS = 100.0  # [kg] mass the drive is tuned for (plank + humanoid)
SPOTTER_DRIVE_HZ = 2.0
SPOTTER_DRIVE_DAMPING_RATIO = 0.8


def hold_gains(world: World, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Stiff joint PD gains (Kp [N·m/rad], Kd [N·m·s/rad]) in actuated-joint order.

    Legs and trunk get ``HOLD_KP``/``HOLD_KD``; the arm and neck joints, whose own
    inertia is small, are capped at a ``HOLD_LIGHT_BANDWIDTH`` loop about their
    diagonal joint-space inertia so that the explicit 1 ms loop stays stable."""
    M = np.zeros((world.nv, world.nv))
    mujoco.mj_fullM(world.model, data, M)
    mii = np.diag(M)[world.actuated_dofs]
    kp = np.full(world.nu, HOLD_KP)
    kd = np.full(world.nu, HOLD_KD)
    for i, name in enumerate(world.actuated_joints):
        base = name.removeprefix("left_").removeprefix("right_")
        if not base.startswith(STIFF_PREFIXES):
            kp[i] = min(HOLD_KP, mii[i] * HOLD_LIGHT_BANDWIDTH**2)
            kd[i] = 2 * HOLD_LIGHT_DAMPING_RATIO * np.sqrt(kp[i] * mii[i])
    return kp, kd


class StanceHold:
    """``tau = Kp (q0 - q) - Kd v + qfrc_bias[actuated]``, written to ``data.ctrl``."""

    def __init__(self, world: World, data: mujoco.MjData) -> None:
        self.world = world
        self.q0 = data.qpos[world.actuated_qpos].copy()
        self.kp, self.kd = hold_gains(world, data)

    def __call__(self, data: mujoco.MjData) -> None:
        w = self.world
        data.ctrl[:] = (
            self.kp * (self.q0 - data.qpos[w.actuated_qpos])
            - self.kd * data.qvel[w.actuated_dofs]
            + data.qfrc_bias[w.actuated_dofs]
        )


def min_jerk(s: float) -> float:
    """Minimum-jerk blend 0 → 1 over s ∈ [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def body_velocity(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> np.ndarray:
    """(angular, linear at the body's CoM) velocity, world frame."""
    v = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, v, 0)
    return v


def point_velocity(model: mujoco.MjModel, data: mujoco.MjData, body: int, point: np.ndarray) -> np.ndarray:
    """World velocity of the material point of ``body`` at ``point`` [m/s]."""
    v = body_velocity(model, data, body)
    return v[3:] + np.cross(v[:3], point - data.xipos[body])


@dataclass(frozen=True)
class Scenario:
    """One nominal rolling motion.

    Attributes:
        roller_travel: nominal roller travel [m] (the plank is driven twice as far).
        tilt: plank tilt reached at the end [rad].
        duration: duration of the motion [s].
    """

    roller_travel: float
    tilt: float
    duration: float
    settle: float = 0.3
    hold: float = 0.3


SCENARIOS = {
    "level_slow": Scenario(roller_travel=0.12, tilt=0.0, duration=1.0),
    "tilting": Scenario(roller_travel=0.12, tilt=0.10, duration=1.0),
    "tilting_fast": Scenario(roller_travel=0.15, tilt=0.15, duration=0.4),
}


@dataclass
class RollingResult:
    """Measurements of one nominal rolling run (SI units)."""

    rolled_on_plate: float = 0.0
    rolled_under_plank: float = 0.0
    plate_slip_kinematic: float = 0.0
    plate_slip_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    plank_slip_kinematic: float = 0.0
    plank_slip_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    penetration: dict[str, float] = field(
        default_factory=lambda: {"roller_plate": 0.0, "roller_plank": 0.0, "sole_plank": 0.0}
    )
    friction_use: dict[str, float] = field(
        default_factory=lambda: {"roller_plate": 0.0, "roller_plank": 0.0, "sole_plank": 0.0}
    )
    foot_slip: float = 0.0
    final_tilt: float = 0.0
    pairs: set[tuple[str, str]] = field(default_factory=set)
    final_sole_contacts: int = 0
    final_pelvis_height: float = 0.0

    def per_100mm(self, slip: float, rolled: float) -> float:
        return abs(slip) / abs(rolled) * 0.1

    @property
    def plate_slip_per_100mm(self) -> float:
        return self.per_100mm(self.plate_slip_kinematic, self.rolled_on_plate)

    @property
    def plank_slip_per_100mm(self) -> float:
        return self.per_100mm(self.plank_slip_kinematic, self.rolled_under_plank)


def run_nominal_rolling(scenario: Scenario, physics: PhysicsOptions | None = None) -> RollingResult:
    """Run ``scenario`` on the bongo contact world and measure slip and penetration."""
    world = World.load("bongo", "contact", physics)
    m = world.model
    d = world.new_data()
    hold = StanceHold(world, d)
    nsub = round(TICK_S / m.opt.timestep)
    dt = m.opt.timestep
    roller, plank, pelvis = world.body_id("roller"), world.body_id("board"), world.body_id("pelvis")
    geom = {n: m.geom(n).id for n in ("roller", "force_plate", "board_ply", "left_sole", "right_sole")}
    soles = {geom["left_sole"], geom["right_sole"]}
    drive_w = 2 * np.pi * SPOTTER_DRIVE_HZ
    drive_kp = SPOTTER_DRIVE_MASS * drive_w**2
    drive_kd = 2 * SPOTTER_DRIVE_DAMPING_RATIO * drive_w * SPOTTER_DRIVE_MASS
    res = RollingResult()
    force = np.zeros(6)

    def pair_kind(g1: int, g2: int) -> str | None:
        g = {g1, g2}
        if g == {geom["roller"], geom["force_plate"]}:
            return "roller_plate"
        if g == {geom["roller"], geom["board_ply"]}:
            return "roller_plank"
        if geom["board_ply"] in g and g & soles:
            return "sole_plank"
        return None

    started = False
    x0 = s0 = spin = tilt = 0.0
    sole0: dict[str, np.ndarray] = {}
    sc = scenario
    total = sc.settle + sc.duration + sc.hold
    for _ in range(round(total / TICK_S)):
        hold(d)
        blend = min_jerk((d.time - sc.settle) / sc.duration)
        prop = world.prop_state(d)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[pelvis, 0] = (
            SPOTTER_TILT_KP * (sc.tilt * blend - prop.board_angle) - SPOTTER_TILT_KD * prop.board_rate
        )
        plank_v = body_velocity(m, d, plank)[3]
        d.xfrc_applied[plank, 0] = drive_kp * (2 * sc.roller_travel * blend - d.xpos[plank][0]) - drive_kd * plank_v
        for _ in range(nsub):
            mujoco.mj_step(m, d)
            pair_force: dict[tuple[int, int], np.ndarray] = {}
            pair_normal: dict[tuple[int, int], np.ndarray] = {}
            for i in range(d.ncon):
                c = d.contact[i]
                kind = pair_kind(c.geom1, c.geom2)
                res.pairs.add(tuple(sorted((m.geom(c.geom1).name, m.geom(c.geom2).name))))
                if kind is None:
                    continue
                res.penetration[kind] = max(res.penetration[kind], -c.dist)
                mujoco.mj_contactForce(m, d, i, force)
                frame = c.frame.reshape(3, 3)  # rows: normal, two tangents
                key = (c.geom1, c.geom2)
                pair_force[key] = pair_force.get(key, np.zeros(3)) + frame.T @ force[:3]
                pair_normal[key] = frame[0]
            if d.time < sc.settle:
                continue
            # friction use of each touching pair: |tangential| / (mu * normal) of the
            # pair's total force (the split among a pair's points is indeterminate)
            for key, f in pair_force.items():
                n = pair_normal[key]
                fn = float(f @ n)
                kind = pair_kind(*key)
                if kind is not None and fn > 1.0:
                    use = float(np.linalg.norm(f - fn * n)) / (fn * m.geom_friction[key[0], 0])
                    res.friction_use[kind] = max(res.friction_use[kind], use)
            pmat = d.xmat[plank].reshape(3, 3)
            if not started:
                started = True
                x0 = d.xpos[roller][0]
                s0 = world.prop_state(d).roller_on_board
                sole0 = {s: pmat.T @ (d.site_xpos[sid] - d.xpos[plank]) for s, sid in world.sole_sites.items()}
            centre = d.xpos[roller].copy()
            spin += body_velocity(m, d, roller)[1] * dt
            tilt += body_velocity(m, d, plank)[1] * dt
            bottom = centre - np.array([0.0, 0.0, R])
            res.plate_slip_velocity += point_velocity(m, d, roller, bottom)[:2] * dt
            normal = pmat[:, 2]
            top = centre + R * normal
            rel = point_velocity(m, d, plank, top) - point_velocity(m, d, roller, top)
            res.plank_slip_velocity += (pmat.T @ (rel - normal * (normal @ rel)))[:2] * dt
            for s, sid in world.sole_sites.items():
                drift = pmat.T @ (d.site_xpos[sid] - d.xpos[plank]) - sole0[s]
                res.foot_slip = max(res.foot_slip, float(np.linalg.norm(drift[:2])))
    prop = world.prop_state(d)
    res.rolled_on_plate = d.xpos[roller][0] - x0
    res.rolled_under_plank = prop.roller_on_board - s0
    res.plate_slip_kinematic = res.rolled_on_plate - R * spin
    # rolling without slip: ds = -R (dφ - dθ); what is left is the plank's slip
    res.plank_slip_kinematic = -(res.rolled_under_plank + R * (spin - tilt))
    res.final_tilt = prop.board_angle
    res.final_sole_contacts = sum(1 for i in range(d.ncon) if {d.contact[i].geom1, d.contact[i].geom2} & soles)
    res.final_pelvis_height = float(d.xpos[pelvis][2])
    return res


@pytest.fixture(scope="module")
def rolling() -> dict[str, RollingResult]:
    return {name: run_nominal_rolling(sc) for name, sc in SCENARIOS.items()}


def test_contact_time_constant_is_at_least_twice_the_timestep() -> None:
    ph = PhysicsOptions()
    assert ph.contact_solref[0] >= 2 * ph.timestep
    assert ph.equality_solref[0] >= 2 * ph.timestep
    m = World.load("bongo", "contact").model
    for name in ("roller", "force_plate", "board_ply", "left_sole"):
        np.testing.assert_allclose(m.geom(name).solref, ph.contact_solref)
        np.testing.assert_allclose(m.geom(name).solimp[:3], ph.solimp)
        assert m.geom(name).friction[0] == pytest.approx(ph.friction)
    assert m.opt.noslip_iterations == ph.noslip_iterations
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


@pytest.mark.parametrize("name", SCENARIOS)
def test_rolling_is_nominal(rolling: dict[str, RollingResult], name: str) -> None:
    """The motion is the one intended: 100-150 mm rolled, humanoid on its feet, only
    the expected contacts, friction well inside the cone."""
    r, sc = rolling[name], SCENARIOS[name]
    assert 0.10 <= abs(r.rolled_on_plate) <= 0.15
    assert 0.09 <= abs(r.rolled_under_plank) <= 0.15
    assert r.final_tilt == pytest.approx(sc.tilt, abs=0.05)
    assert r.final_sole_contacts == 8  # four corners per sole
    assert r.final_pelvis_height > 0.95
    expected = {
        ("board_ply", "left_sole"),
        ("board_ply", "right_sole"),
        ("force_plate", "roller"),
        ("board_ply", "roller"),
    }
    assert r.pairs <= expected, r.pairs - expected
    for kind, use in r.friction_use.items():
        assert use < FRICTION_USE_LIMIT[kind], f"{kind} uses {use:.0%} of the friction cone: not nominal rolling"


@pytest.mark.parametrize("name", SCENARIOS)
def test_roller_slip_on_force_plate(rolling: dict[str, RollingResult], name: str) -> None:
    r = rolling[name]
    assert r.plate_slip_per_100mm < SLIP_LIMIT_M_PER_100MM / MARGIN, f"{r.plate_slip_per_100mm * 1e3:.4f} mm/100 mm"
    assert abs(r.plate_slip_velocity[0] - r.plate_slip_kinematic) < METRIC_AGREEMENT_M
    assert abs(r.plate_slip_velocity[1]) < SLIP_LIMIT_M_PER_100MM / MARGIN  # along the roller axis


@pytest.mark.parametrize("name", SCENARIOS)
def test_plank_slip_on_roller(rolling: dict[str, RollingResult], name: str) -> None:
    r = rolling[name]
    assert r.plank_slip_per_100mm < SLIP_LIMIT_M_PER_100MM / MARGIN, f"{r.plank_slip_per_100mm * 1e3:.4f} mm/100 mm"
    assert abs(r.plank_slip_velocity[0] - r.plank_slip_kinematic) < METRIC_AGREEMENT_M
    assert abs(r.plank_slip_velocity[1]) < SLIP_LIMIT_M_PER_100MM / MARGIN


@pytest.mark.parametrize("name", SCENARIOS)
def test_penetration(rolling: dict[str, RollingResult], name: str) -> None:
    r = rolling[name]
    for kind, pen in r.penetration.items():
        assert 0.0 < pen < PENETRATION_LIMIT_M / MARGIN, f"{kind}: {pen * 1e3:.4f} mm"


@pytest.mark.parametrize("name", SCENARIOS)
def test_feet_do_not_slip_on_plank(rolling: dict[str, RollingResult], name: str) -> None:
    assert rolling[name].foot_slip < FOOT_SLIP_LIMIT_M / MARGIN


def test_measurement_detects_softer_contacts() -> None:
    """The measurement can fail: without no-slip iterations and with a softer contact
    the same motion shows clearly more slip, penetration and foot drift."""
    soft = PhysicsOptions(noslip_iterations=0, contact_solref=(0.004, 1.0))
    sc = SCENARIOS["tilting_fast"]
    base, worse = run_nominal_rolling(sc), run_nominal_rolling(sc, soft)
    assert worse.plank_slip_per_100mm > 3 * base.plank_slip_per_100mm
    assert worse.plate_slip_per_100mm > 3 * base.plate_slip_per_100mm
    assert worse.foot_slip > 3 * base.foot_slip
    for kind in base.penetration:
        assert worse.penetration[kind] > 2 * base.penetration[kind]


# ---------------------------------------------------------------------- standing load


def _settle(world: World, seconds: float = 0.3) -> mujoco.MjData:
    d = world.new_data()
    hold = StanceHold(world, d)
    for _ in range(round(seconds / TICK_S)):
        hold(d)
        mujoco.mj_step(world.model, d, nstep=round(TICK_S / world.model.opt.timestep))
    return d


def _weld_error(world: World, data: mujoco.MjData) -> tuple[float, float]:
    """Largest (distance [m], angle [rad]) between a sole site and its anchor."""
    dist = ang = 0.0
    for side, sid in world.sole_sites.items():
        aid = world.model.site(f"{side}_sole_anchor").id
        dist = max(dist, float(np.linalg.norm(data.site_xpos[aid] - data.site_xpos[sid])))
        rel = data.site_xmat[aid].reshape(3, 3).T @ data.site_xmat[sid].reshape(3, 3)
        ang = max(ang, float(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1.0, 1.0))))
    return dist, ang


@pytest.mark.parametrize("task", ["stand", "seesaw", "bongo"])
def test_ideal_weld_sag_under_standing_load(task: str) -> None:
    world = World.load(task, "ideal")
    d = _settle(world)
    dist, ang = _weld_error(world, d)
    assert dist < 1e-4  # measured about 0.01 mm
    assert ang < 1e-3  # measured about 0.1 mrad


def test_ideal_rolling_constraint_violation() -> None:
    """The ideal plant rolls the same motion: its rolling constraints (fixed-tendon
    equalities) and foot welds stay satisfied to a few micrometres."""
    world = World.load("bongo", "ideal")
    m, d = world.model, world.new_data()
    hold = StanceHold(world, d)
    sc = SCENARIOS["tilting_fast"]
    pelvis, plank = world.body_id("pelvis"), world.body_id("board")
    drive_w = 2 * np.pi * SPOTTER_DRIVE_HZ
    kp, kd = SPOTTER_DRIVE_MASS * drive_w**2, 2 * SPOTTER_DRIVE_DAMPING_RATIO * drive_w * SPOTTER_DRIVE_MASS
    rolling_err = weld = 0.0
    for _ in range(round((sc.settle + sc.duration + sc.hold) / TICK_S)):
        hold(d)
        blend = min_jerk((d.time - sc.settle) / sc.duration)
        prop = world.prop_state(d)
        d.xfrc_applied[pelvis, 0] = (
            SPOTTER_TILT_KP * (sc.tilt * blend - prop.board_angle) - SPOTTER_TILT_KD * prop.board_rate
        )
        d.xfrc_applied[plank, 0] = (
            kp * (2 * sc.roller_travel * blend - d.xpos[plank][0]) - kd * body_velocity(m, d, plank)[3]
        )
        for _ in range(round(TICK_S / m.opt.timestep)):
            mujoco.mj_step(m, d)
            rolling_err = max(rolling_err, float(np.max(np.abs(d.ten_length))))
            weld = max(weld, _weld_error(world, d)[0])
    prop = world.prop_state(d)
    assert abs(prop.roller_x) > 0.10
    assert prop.board_angle == pytest.approx(sc.tilt, abs=0.05)
    assert rolling_err < 1e-4  # measured about 3 µm
    assert weld < 1e-4


@pytest.mark.parametrize("plant", ["ideal", "contact"])
def test_sag_and_plate_load_under_standing_load(plant: str) -> None:
    """Under the standing load the plank sits within 0.1 mm of its rigid height, the
    soles within 0.1 mm of the plank's top, and the force plate reads the weight."""
    world = World.load("bongo", plant)
    d = _settle(world)
    plank = world.body_id("board")
    sag = props.FORCE_PLATE_PROUD_M + 2 * R - d.xpos[plank][2]
    assert -1e-6 < sag < 1e-4  # contact: about 0.03 mm; ideal: 0 by construction
    pmat = d.xmat[plank].reshape(3, 3)
    for sid in world.sole_sites.values():
        sink = props.BOARD_THICKNESS_M - (pmat.T @ (d.site_xpos[sid] - d.xpos[plank]))[2]
        assert abs(sink) < 1e-4
    weight = float(world.model.body_subtreemass[0]) * -world.model.opt.gravity[2]  # the plate has no mass
    assert d.sensor("plate_force").data[2] == pytest.approx(weight, rel=0.01)
