"""The humanoid model and the task worlds: structure, stance, props, sensors, errors."""

from __future__ import annotations

import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ipcontrol.errors import InvalidChoice
from ipcontrol.world import ACTUATED_JOINTS, PLANTS, TASKS, World, props
from ipcontrol.world.anthropometry import DE_LEVA_MALE, total_mass_fraction
from ipcontrol.world.humanoid import (
    ARM_JOINTS,
    LEG_JOINTS,
    MASS_KG,
    NECK_JOINTS,
    STATURE_M,
    TRUNK_JOINTS,
    dimensions,
    humanoid_xml,
    joint_specs,
    shipped_humanoid_xml,
)
from ipcontrol.world.worlds import CONTACT_PRELOAD_M

DOCS = Path(__file__).resolve().parents[1] / "docs"
WORLDS = [(t, p) for t in TASKS for p in PLANTS]
GEOM_TOL_M = 1e-6
"""Geometric tolerance on stance placement [m]."""


@pytest.fixture(scope="module")
def humanoid() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(shipped_humanoid_xml())


@pytest.fixture(scope="module", params=WORLDS, ids=[f"{t}-{p}" for t, p in WORLDS])
def world(request: pytest.FixtureRequest) -> World:
    task, plant = request.param
    return World.load(task, plant)


# ---------------------------------------------------------------------- humanoid


def test_humanoid_has_34_actuated_hinges_in_the_primus_layout(humanoid: mujoco.MjModel) -> None:
    """Thesis §1.1: 34 joints, seven in each limb, three in the trunk, three in the neck."""
    m = humanoid
    assert len(ACTUATED_JOINTS) == 34
    hinges = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert hinges == list(ACTUATED_JOINTS)
    assert m.njnt == 35 and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE  # floating base
    groups = {
        "trunk": [n for n in hinges if n.startswith("torso_")],
        "neck": [n for n in hinges if n.startswith("neck_")],
    }
    for side in ("left", "right"):
        groups[f"{side}_arm"] = [
            n for n in hinges if n.startswith(side) and n.split("_", 1)[1] in {j.name for j in ARM_JOINTS}
        ]
        groups[f"{side}_leg"] = [
            n for n in hinges if n.startswith(side) and n.split("_", 1)[1] in {j.name for j in LEG_JOINTS}
        ]
    sizes = {k: len(v) for k, v in groups.items()}
    assert sizes == {"trunk": 3, "neck": 3, "left_arm": 7, "right_arm": 7, "left_leg": 7, "right_leg": 7}
    assert sum(sizes.values()) == 34
    assert len(TRUNK_JOINTS) == len(NECK_JOINTS) == 3


def test_humanoid_mass_and_height(humanoid: mujoco.MjModel) -> None:
    m = humanoid
    assert total_mass_fraction() == pytest.approx(100.0, abs=1e-9)
    assert m.body_subtreemass[m.body("pelvis").id] == pytest.approx(MASS_KG, abs=1e-6)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # qpos0: straight legs, soles on the floor
    head = m.geom("head").id
    top = d.geom_xpos[head][2] + m.geom_size[head][0]
    sole_bottom = d.site("left_sole").xpos[2]
    assert sole_bottom == pytest.approx(0.0, abs=1e-9)
    # 1.567 m: the segment chain of de Leva's table scaled to 1.6 m leaves out the
    # suprasternale-cervicale offset at the neck (docs/humanoid.md)
    assert top - sole_bottom == pytest.approx(STATURE_M, abs=0.05)


def test_humanoid_torque_limits_and_ranges(humanoid: mujoco.MjModel) -> None:
    m = humanoid
    specs = dict(joint_specs())
    assert m.nu == 34
    for a in range(m.nu):
        name = m.actuator(a).name
        assert m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.joint(m.actuator_trnid[a, 0]).name == name
        assert m.actuator_ctrllimited[a]
        lo, hi = m.actuator_ctrlrange[a]
        assert hi == pytest.approx(specs[name].torque_limit)
        assert lo == -hi
        assert 0 < hi < np.inf
    for name, spec in specs.items():
        j = m.joint(name).id
        assert m.jnt_limited[j]
        np.testing.assert_allclose(m.jnt_range[j], spec.range_rad, atol=1e-4)
        assert spec.range_rad[0] < spec.range_rad[1]


def test_humanoid_segment_masses_follow_the_table(humanoid: mujoco.MjModel) -> None:
    m = humanoid
    seg = dimensions().segments
    mass = {m.body(b).name: float(m.body_mass[b]) for b in range(1, m.nbody)}
    assert mass["pelvis"] == pytest.approx(seg["lower_trunk"].mass)
    assert mass["torso"] == pytest.approx(seg["middle_trunk"].mass + seg["upper_trunk"].mass)
    assert mass["head"] == pytest.approx(seg["head"].mass)
    for side in ("left", "right"):
        assert mass[f"{side}_thigh"] == pytest.approx(seg["thigh"].mass)
        assert mass[f"{side}_foot"] + mass[f"{side}_sole"] == pytest.approx(seg["foot"].mass)
        assert mass[f"{side}_hand"] == pytest.approx(seg["hand"].mass)


def test_shipped_humanoid_is_regenerated() -> None:
    """assets/humanoid.xml must be the output of humanoid_xml(); if this fails, run
    ``python -m ipcontrol.world.humanoid``."""
    assert shipped_humanoid_xml() == humanoid_xml()


def test_docs_table_matches_the_code() -> None:
    """docs/humanoid.md reproduces the anthropometric table; keep it in sync."""
    text = (DOCS / "humanoid.md").read_text()
    for seg in DE_LEVA_MALE.values():
        row = re.search(rf"^\| `{seg.name}` \|([^\n]*)$", text, re.M)
        assert row is not None, seg.name
        cells = [float(c) for c in row.group(1).split("|")[:6]]
        expected = [seg.length_mm, seg.mass_pct, seg.com_pct, seg.r_sagittal_pct, seg.r_transverse_pct]
        expected.append(seg.r_longitudinal_pct)
        assert cells == pytest.approx(expected), seg.name


# ---------------------------------------------------------------------- worlds


def test_world_compiles(world: World) -> None:
    m = world.model
    assert world.nu == 34 and world.nv == m.nv and world.nq == m.nq
    assert m.opt.timestep == pytest.approx(0.0005)
    assert m.body_subtreemass[m.body("pelvis").id] == pytest.approx(MASS_KG)
    np.testing.assert_array_equal(world.torque_limits, [spec.torque_limit for _, spec in joint_specs()])
    d = world.new_data()
    mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qacc))
    assert world.instance().model is not m  # an independent instance


def test_stance_satisfies_the_constraints(world: World) -> None:
    """Ideal plant: every equality (foot welds, rolling) is satisfied at the stance;
    contact plant: the soles and props touch with no penetration and no gap."""
    d = world.new_data()
    if world.plant == "ideal":
        rows = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        expected = 12 + (2 if world.task == "bongo" else 0)
        assert int(rows.sum()) == expected
        assert np.max(np.abs(d.efc_pos[: d.nefc][rows])) < 1e-9
        assert d.ncon == 0
    else:
        assert d.ncon >= 8  # four corners per sole (plus the roller's contacts)
        for i in range(d.ncon):
            assert abs(d.contact[i].dist) < GEOM_TOL_M + CONTACT_PRELOAD_M
    qpos = world.stance_qpos()
    m = world.model
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            q = qpos[m.jnt_qposadr[j]]
            assert m.jnt_range[j][0] <= q <= m.jnt_range[j][1], m.joint(j).name


def _support_height(task: str, plant: str) -> float:
    if task == "stand":
        return 0.0
    if task == "seesaw":
        return props.SEESAW_PIVOT_HEIGHT_M + props.SEESAW_THICKNESS_M / 2
    # contact plant: roller, plank and soles each start CONTACT_PRELOAD_M into their support
    preload = 3 * CONTACT_PRELOAD_M if plant == "contact" else 0.0
    return props.FORCE_PLATE_PROUD_M + 2 * props.ROLLER_RADIUS_M + props.BOARD_THICKNESS_M - preload


def test_soles_flat_on_their_surface(world: World) -> None:
    d = world.new_data()
    spacing = {"stand": 0.20, "seesaw": props.SEESAW_FOOT_SPACING_M, "bongo": props.BONGO_FOOT_SPACING_M}[world.task]
    z = _support_height(world.task, world.plant)
    centres = {}
    for side, sid in world.sole_sites.items():
        centres[side] = d.site_xpos[sid].copy()
        axis = d.site_xmat[sid].reshape(3, 3)[:, 2]
        assert math.acos(min(1.0, axis[2])) < 1e-9  # sole normal is vertical
        assert centres[side][2] == pytest.approx(z, abs=GEOM_TOL_M)
        g = world.model.geom(f"{side}_sole").id
        gmat = d.geom_xmat[g].reshape(3, 3)
        bottom = d.geom_xpos[g][2] - np.abs(gmat[2]) @ world.model.geom_size[g]
        assert bottom == pytest.approx(z, abs=GEOM_TOL_M)
    # the robot faces +y: its right foot is at +x, the feet at the task's spacing
    assert centres["right"][0] - centres["left"][0] == pytest.approx(spacing, abs=GEOM_TOL_M)
    assert centres["right"][1] == pytest.approx(centres["left"][1], abs=GEOM_TOL_M)
    com = d.subtree_com[world.model.body("pelvis").id]
    mid = 0.5 * (centres["left"] + centres["right"])
    assert com[:2] == pytest.approx(mid[:2], abs=1e-3)  # CoM above the middle of the soles


@pytest.mark.parametrize("plant", PLANTS)
def test_seesaw_range_and_floor_strike(plant: str) -> None:
    """§1.1: a 20° total range; each end of the plank reaches the floor at the limit."""
    assert math.degrees(props.SEESAW_HALF_RANGE_RAD) == pytest.approx(10.0)
    world = World.load("seesaw", plant)
    m = world.model
    lo, hi = m.joint("board_tilt").range
    if plant == "ideal":
        assert (lo, hi) == pytest.approx((-props.SEESAW_HALF_RANGE_RAD, props.SEESAW_HALF_RANGE_RAD))
    else:  # the floor, not the joint limit, stops the plank
        assert hi > props.SEESAW_HALF_RANGE_RAD and lo < -props.SEESAW_HALF_RANGE_RAD
    d = mujoco.MjData(m)
    adr = m.jnt_qposadr[m.joint("board_tilt").id]
    for angle in (-props.SEESAW_HALF_RANGE_RAD, props.SEESAW_HALF_RANGE_RAD):
        d.qpos[:] = world.stance_qpos()
        d.qpos[adr] = angle
        mujoco.mj_kinematics(m, d)
        state = world.prop_state(d)
        assert state.board_angle == pytest.approx(angle)
        assert state.board_lowest_z == pytest.approx(0.0, abs=1e-9)
        d.qpos[adr] = 0.98 * angle
        mujoco.mj_kinematics(m, d)
        assert world.prop_state(d).board_lowest_z > 1e-3


def test_bongo_props() -> None:
    """§6.2: a 6 inch roller; the plank is 3/8 inch plywood with 1x2 strips."""
    assert math.isclose(2 * props.ROLLER_RADIUS_M, 0.1524)
    assert math.isclose(props.BOARD_THICKNESS_M, 0.375 * 0.0254, abs_tol=1e-4)
    for plant in PLANTS:
        m = World.load("bongo", plant).model
        roller = m.geom("roller").id
        assert m.geom_type[roller] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert 2 * m.geom_size[roller][0] == pytest.approx(0.1524)
        assert m.body("roller").mass[0] == pytest.approx(props.roller_mass(), rel=1e-5)
        assert m.body("board").mass[0] == pytest.approx(props.board_mass(), rel=1e-5)
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        axis = d.geom_xmat[roller].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-12)  # axis forward (y)


# ---------------------------------------------------------------------- sensors


def _sensor(m: mujoco.MjModel, name: str) -> tuple[mujoco.mjtSensor, str]:
    s = m.sensor(name)
    objtype = mujoco.mjtObj(int(s.objtype[0]))
    obj = mujoco.mj_id2name(m, objtype, int(s.objid[0]))
    return mujoco.mjtSensor(int(s.type[0])), obj


def test_sensors_present(world: World) -> None:
    m = world.model
    S = mujoco.mjtSensor
    for joint in ACTUATED_JOINTS:
        assert _sensor(m, f"q_{joint}") == (S.mjSENS_JOINTPOS, joint)
        assert _sensor(m, f"v_{joint}") == (S.mjSENS_JOINTVEL, joint)
        assert _sensor(m, f"tau_{joint}") == (S.mjSENS_JOINTACTFRC, joint)
    for side in ("left", "right"):
        assert _sensor(m, f"{side}_sole_force") == (S.mjSENS_FORCE, f"{side}_sole")
        assert _sensor(m, f"{side}_sole_torque") == (S.mjSENS_TORQUE, f"{side}_sole")
    assert _sensor(m, "imu_quat") == (S.mjSENS_FRAMEQUAT, "imu")
    assert _sensor(m, "imu_gyro") == (S.mjSENS_GYRO, "imu")
    assert _sensor(m, "imu_accel") == (S.mjSENS_ACCELEROMETER, "imu")
    assert m.body(m.site("imu").bodyid[0]).name == "torso"  # chest IMU (§1.1)
    names = {m.sensor(i).name for i in range(m.nsensor)}
    if world.has_board:
        assert _sensor(m, "board_quat") == (S.mjSENS_FRAMEQUAT, "board_imu")
        assert _sensor(m, "board_gyro") == (S.mjSENS_GYRO, "board_imu")
        assert m.body(m.site("board_imu").bodyid[0]).name == "board"
    else:
        assert "board_quat" not in names
    if world.has_roller:
        assert _sensor(m, "plate_force")[0] == S.mjSENS_FORCE
        assert _sensor(m, "plate_torque")[0] == S.mjSENS_TORQUE
    else:
        assert "plate_force" not in names


# ---------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("task", "plant", "message"),
    [
        ("nope", "ideal", "unknown task 'nope'; valid choices: stand, seesaw, bongo"),
        ("bongo", "rigid", "unknown plant 'rigid'; valid choices: ideal, contact"),
    ],
)
def test_bad_task_or_plant_names_the_choices(task: str, plant: str, message: str) -> None:
    with pytest.raises(InvalidChoice, match=re.escape(message)) as info:
        World.load(task, plant)
    assert isinstance(info.value, ValueError)


def test_unknown_body_lists_the_valid_names() -> None:
    world = World.load("bongo", "contact")
    with pytest.raises(InvalidChoice, match=r"unknown body 'nope'; valid choices: ") as info:
        world.body_id("nope")
    msg = str(info.value)
    for name in ("roller", "board", "plank", "pelvis", "chest", "left_sole", "force_plate"):
        assert name in msg
    assert world.body_id("plank") == world.body_id("board")
    stand = World.load("stand", "ideal")
    with pytest.raises(InvalidChoice) as info:
        stand.body_id("roller")
    assert "roller" not in str(info.value).split("valid choices:")[1]


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("task", ["seesaw", "bongo"])
def test_locked_board_removes_the_prop_dofs(task: str, plant: str) -> None:
    from ipcontrol.dynamics import DynamicsModel
    from ipcontrol.world import PhysicsOptions, world_xml

    world = World(world_xml(task, plant, PhysicsOptions(board_locked=True)))
    assert world.nv == 40  # the humanoid alone
    assert world.model.ntendon == 0
    state = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv))
    assert state.nc == 12  # the two feet on the (now static) plank
    prop = world.prop_state(world.new_data())
    assert prop.board_angle == pytest.approx(0.0, abs=1e-12)
