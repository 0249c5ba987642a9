"""The dynamics layer (thesis §3.2) against finite differences and against MuJoCo.

MuJoCo enforces the ideal plant's welds and rolling tendons, and the contact plant's
contacts, as *soft* constraints: with impedance ``d`` the constraint force solves
``(A + ε·diag A) λ = ...`` with ``ε = (1 - d)/d``.  Our KKT model is the rigid limit
``ε → 0``.  The comparisons therefore build the world at three stiff impedances
(ε = 1e-4, 2e-4, 4e-4; ``solimp = (d, d, ...)`` keeps ``d`` constant) and extrapolate
MuJoCo's result quadratically to ε = 0 (Richardson); the raw result at ε = 1e-4 must
also agree to the softness's first-order size.  MuJoCo's Newton solver converges in
one iteration on these equality-only problems, so solver tolerance plays no part.
"""

from __future__ import annotations

from functools import cache

import mujoco
import numpy as np
import pytest

from ipcontrol.dynamics import (
    ConstraintSet,
    DynamicsModel,
    DynamicsState,
    StaleStateError,
    convex_hull_2d,
    project_position,
    project_velocity,
)
from ipcontrol.errors import InvalidValue
from ipcontrol.world import PLANTS, TASKS, PhysicsOptions, World, world_xml

ALL_WORLDS = [(t, p) for t in TASKS for p in PLANTS]

# --- named tolerances ------------------------------------------------------------
FD_STEP = 1e-6
"""Central-difference step along the tangent space [m, rad]."""
FD_REL_TOL = 1e-6
"""Finite-difference agreement of Jc and J̇c·v, relative to the largest entry."""
SOFTNESS = (1e-4, 2e-4, 4e-4)
"""ε = (1 - d)/d of the stiff MuJoCo worlds used as references."""
RAW_SOFT_REL_TOL = 1e-2
"""MuJoCo at ε = 1e-4 vs the rigid model: the first-order softness error is about
κ·ε, with κ (the spread of the constraint-space inertia's diagonal) up to ~50 here
(observed: ≤ 1e-3 for q̈, ≤ 3.1e-3 for the foot wrenches)."""
EXTRAPOLATED_REL_TOL = 5e-6
"""MuJoCo extrapolated to ε = 0 vs the rigid model (observed ≲ 1e-6)."""
MACHINE_REL_TOL = 1e-9
"""Agreement of two exact computations of the same quantity."""


@cache
def world(task: str, plant: str, softness: float | None = None) -> World:
    """A task world; with ``softness`` ε, MuJoCo's constraints have constant impedance
    d = 1/(1+ε) and the joint limits are off (so MuJoCo's constraint rows are exactly
    the task's constraints)."""
    if softness is None:
        return World(world_xml(task, plant))
    d = 1.0 / (1.0 + softness)
    return World(world_xml(task, plant, PhysicsOptions(solimp=(d, d, 0.001), joint_limits=False)))


@cache
def dynamics(task: str, plant: str, softness: float | None = None) -> DynamicsModel:
    return DynamicsModel(world(task, plant, softness))


def manifold_state(
    dm: DynamicsModel, seed: int, q_scale: float = 0.05, v_scale: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """A seeded random (q, v) on the constraint manifold near the stance: the hinge and
    slide joints are perturbed, then q and v are projected onto the constraints."""
    rng = np.random.default_rng(seed)
    m = dm.model
    q = dm.world.stance_qpos()
    dq = rng.normal(size=m.nv) * q_scale
    for j in range(m.njnt):
        if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)):
            n = 6 if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) else 3
            dq[m.jnt_dofadr[j] : m.jnt_dofadr[j] + n] = 0.0
    mujoco.mj_integratePos(m, q, dq, 1.0)
    q = project_position(dm, q)
    v = rng.normal(size=m.nv) * v_scale
    v = project_velocity(dm.state(q, v), v)
    return q, v


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the largest entry of the reference ``b`` (≠ 0)."""
    scale = float(np.max(np.abs(b)))
    if scale == 0.0:
        raise AssertionError("the reference is identically zero: the comparison would be vacuous")
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


def dense_efc_jacobian(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """MuJoCo's constraint Jacobian as a dense (nefc x nv) array (dense or sparse storage)."""
    if not mujoco.mj_isSparse(m):
        return np.array(d.efc_J[: d.nefc * m.nv]).reshape(d.nefc, m.nv)
    out = np.zeros((d.nefc, m.nv))
    mujoco.mju_sparse2dense(out, d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr, d.efc_J_colind)
    return out


def extrapolate(values: list[np.ndarray]) -> np.ndarray:
    """Quadratic (Lagrange) extrapolation of values at SOFTNESS to ε = 0."""
    e0, e1, e2 = SOFTNESS
    w0 = e1 * e2 / ((e0 - e1) * (e0 - e2))
    w1 = e0 * e2 / ((e1 - e0) * (e1 - e2))
    w2 = e0 * e1 / ((e2 - e0) * (e2 - e1))
    return w0 * values[0] + w1 * values[1] + w2 * values[2]


def mj_data_at(w: World, q: np.ndarray, v: np.ndarray, ctrl: np.ndarray) -> mujoco.MjData:
    """MuJoCo's forward dynamics at (q, v) with ``ctrl``; on the ideal plant its only
    constraint rows must be the task's equality constraints."""
    d = mujoco.MjData(w.model)
    d.qpos[:] = q
    d.qvel[:] = v
    d.ctrl[:] = ctrl
    mujoco.mj_forward(w.model, d)
    if w.plant == "ideal":
        assert set(d.efc_type.tolist()) == {int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)}
    return d


# ================================================================== constraint set
@pytest.mark.parametrize(
    ("task", "plant", "n_rows"),
    [
        ("stand", "ideal", 12),
        ("seesaw", "ideal", 12),
        ("bongo", "ideal", 14),
        ("stand", "contact", 12),
        ("seesaw", "contact", 12),
        ("bongo", "contact", 22),
    ],
)
def test_constraint_rows(task: str, plant: str, n_rows: int) -> None:
    """Thesis §3.2: 12 foot rows, plus 2 rolling rows on the bongo-board."""
    cs = ConstraintSet.for_world(world(task, plant))
    assert cs.n == n_rows
    assert cs.names[:6] == tuple(f"left_foot.{c}" for c in ("fx", "fy", "fz", "mx", "my", "mz"))
    assert cs.names[6] == "right_foot.fx"
    if (task, plant) == ("bongo", "ideal"):
        assert cs.names[12:] == ("floor_rolling", "board_rolling")
    assert list(cs.rows("right_foot")) == list(range(6, 12))
    with pytest.raises(InvalidValue, match=r"groups: .*left_foot, right_foot"):
        cs.rows("hand")


@pytest.mark.parametrize(("task", "plant"), ALL_WORLDS)
def test_jdot_v_matches_finite_difference(task: str, plant: str) -> None:
    """J̇c·v = (Jc(q ⊕ εv) - Jc(q ⊖ εv))/(2ε) · v at seeded random states (off the manifold)."""
    dm = dynamics(task, plant)
    m = dm.model
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = dm.world.stance_qpos()
        mujoco.mj_integratePos(m, q, rng.normal(size=m.nv) * 0.1, 1.0)
        v = rng.normal(size=m.nv)
        st = dm.state(q, v)
        qp, qm = q.copy(), q.copy()
        mujoco.mj_integratePos(m, qp, v, FD_STEP)
        mujoco.mj_integratePos(m, qm, v, -FD_STEP)
        jdot = (dm.state(qp, v).jc - dm.state(qm, v).jc) / (2 * FD_STEP)
        assert rel_err(st.jdot_v, jdot @ v) < FD_REL_TOL


@pytest.mark.parametrize(("task", "plant"), ALL_WORLDS)
def test_jacobian_matches_residual_derivative(task: str, plant: str) -> None:
    """On the manifold, every column of Jc (holonomic rows) is d residual / d q_i."""
    dm = dynamics(task, plant)
    m = dm.model
    q, _ = manifold_state(dm, seed=5)
    st = dm.state(q, np.zeros(m.nv))
    h = st.holonomic
    fd = np.zeros((st.nc, m.nv))
    for i in range(m.nv):
        e = np.zeros(m.nv)
        e[i] = 1.0
        qp, qm = q.copy(), q.copy()
        mujoco.mj_integratePos(m, qp, e, FD_STEP)
        mujoco.mj_integratePos(m, qm, e, -FD_STEP)
        fd[:, i] = (dm.state(qp, e).constraints.residual - dm.state(qm, e).constraints.residual) / (2 * FD_STEP)
    assert rel_err(st.jc[h], fd[h]) < FD_REL_TOL
    assert np.max(np.abs(st.constraints.residual)) < 1e-12


@pytest.mark.parametrize("task", TASKS)
def test_constraint_rows_span_mujoco_equalities(task: str) -> None:
    """Ideal plant: our rows (built from body Jacobians) span the same space as the
    rows MuJoCo builds for its welds and rolling tendons (efc_J), on the manifold."""
    dm = dynamics(task, "ideal", SOFTNESS[0])
    w = dm.world
    q, v = manifold_state(dm, seed=3)
    st = dm.state(q, v)
    d = mj_data_at(w, q, v, np.zeros(w.nu))
    efc_J = dense_efc_jacobian(w.model, d)
    assert d.nefc == st.nc
    # project MuJoCo's rows onto ours: nothing may be left over
    coef = np.linalg.lstsq(st.jc.T, efc_J.T, rcond=None)[0]
    assert rel_err(coef.T @ st.jc, efc_J) < 1e-9
    assert np.linalg.matrix_rank(st.jc) == st.nc


def test_tendon_residual_is_mujoco_tendon_length() -> None:
    dm = dynamics("bongo", "ideal", SOFTNESS[0])
    w = dm.world
    q, v = manifold_state(dm, seed=8, q_scale=0.2)
    rng = np.random.default_rng(8)
    q[w.model.jnt_qposadr[w.model.joint("roller_x").id]] += rng.normal() * 0.05  # leave the manifold
    st = dm.state(q, v)
    d = mj_data_at(w, q, v, np.zeros(w.nu))
    rows = [st.constraint_names.index(n) for n in ("floor_rolling", "board_rolling")]
    assert np.allclose(st.constraints.residual[rows], d.ten_length - w.model.tendon_length0, atol=1e-14)
    assert abs(st.constraints.residual[rows[0]]) > 1e-3


# ================================================================== KKT vs MuJoCo
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("v_scale", [0.0, 0.5])
def test_kkt_forward_matches_mujoco(task: str, v_scale: float) -> None:
    """Constrained accelerations and constraint forces agree with MuJoCo's (ideal plant,
    seeded random torques at a random state on the manifold)."""
    qacc, qfrc_c = [], []
    for eps in SOFTNESS:
        dm = dynamics(task, "ideal", eps)
        q, v = manifold_state(dm, seed=21, v_scale=v_scale)
        tau = np.random.default_rng(22).normal(size=dm.world.nu) * 5.0
        st = dm.state(q, v)
        ours = st.forward(tau)
        d = mj_data_at(dm.world, q, v, tau)
        assert int(d.solver_niter[0]) <= 2
        qacc.append(d.qacc.copy())
        qfrc_c.append(d.qfrc_constraint.copy())
    assert rel_err(qacc[0], ours.qacc) < RAW_SOFT_REL_TOL
    assert rel_err(extrapolate(qacc), ours.qacc) < EXTRAPOLATED_REL_TOL
    assert rel_err(extrapolate(qfrc_c), st.jc.T @ ours.lam) < EXTRAPOLATED_REL_TOL
    # the J̇c·v term matters: dropping it must be visible at this tolerance
    if v_scale:
        no_drift_term = st.solve_kkt(st.generalized_force(tau), np.zeros(st.nc)).qacc
        assert rel_err(extrapolate(qacc), no_drift_term) > 100 * EXTRAPOLATED_REL_TOL


def _weld_wrenches(dm: DynamicsModel, st: DynamicsState, d: mujoco.MjData) -> dict[str, np.ndarray]:
    """Per-foot wrench (world, at the sole site) from MuJoCo's weld constraint forces."""
    m = dm.model
    efc_J = dense_efc_jacobian(m, d)
    out = {}
    for side, rows in st.foot_rows.items():
        eq = m.equality(f"{side}_foot").id
        mine = np.flatnonzero(d.efc_id == eq)
        qfrc = efc_J[mine].T @ d.efc_force[mine]
        out[side] = np.linalg.lstsq(st.jc[rows].T, qfrc, rcond=None)[0]
    return out


def _contact_wrench(m: mujoco.MjModel, d: mujoco.MjData, body: int, point: np.ndarray) -> np.ndarray:
    """Total contact wrench on ``body`` (world force, moment about ``point``)."""
    total = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if body not in (b1, b2):
            continue
        f6 = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)  # rows: normal (geom1 → geom2), tangents
        f, t = frame.T @ f6[:3], frame.T @ f6[3:]
        sign = 1.0 if b2 == body else -1.0  # the force acts on geom2
        total += sign * np.concatenate([f, t + np.cross(c.pos - point, f)])
    return total


def _static_solution(dm: DynamicsModel) -> tuple[DynamicsState, np.ndarray, np.ndarray]:
    """Stance at rest with the least-torque static torques (q̈ = 0)."""
    w = dm.world
    st = dm.state(w.stance_qpos(), np.zeros(w.nv))
    inv = st.solve_inverse(np.zeros(w.nv))
    return st, inv.tau, st.forward(inv.tau).lam


def _expected_sole_sensor(
    m: mujoco.MjModel, d: mujoco.MjData, st: DynamicsState, side: str, qacc: np.ndarray, lam: np.ndarray, sole_body: int
) -> np.ndarray:
    """What the sole's force/torque sensors should read, from our λ and q̈ (at v = 0):
    the wrench the foot (parent) exerts on the sole plate, by Newton-Euler on the
    plate, in the site frame, moment about the site."""
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jp, jr, d.xipos[sole_body], sole_body)
    a, alpha = jp @ qacc, jr @ qacc
    mass = m.body_mass[sole_body]
    Ri = d.ximat[sole_body].reshape(3, 3)
    inertia = (Ri * m.body_inertia[sole_body]) @ Ri.T
    wrench = lam[st.foot_rows[side]]
    force = mass * (a - st.gravity) - wrench[:3]
    moment = inertia @ alpha + np.cross(d.xipos[sole_body] - st.sole_pos[side], mass * (a - st.gravity)) - wrench[3:]
    R = st.sole_mat[side]
    return np.concatenate([R.T @ force, R.T @ moment])


@pytest.mark.parametrize("task", TASKS)
def test_foot_wrench_matches_weld_forces_and_sole_sensors(task: str) -> None:
    """λ of each foot = MuJoCo's weld force (via its generalized force), and the
    ``<side>_sole_force``/``_torque`` sensors read the wrench the foot exerts on the
    sole plate (site frame, moment about the site): Newton-Euler on the plate with our
    λ and q̈ (random torques, at rest)."""
    welds: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    sensors: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    expected: dict[str, np.ndarray] = {}
    for eps in SOFTNESS:
        dm = dynamics(task, "ideal", eps)
        q, v = manifold_state(dm, seed=4, v_scale=0.0)
        tau = np.random.default_rng(4).normal(size=dm.world.nu) * 5.0
        st = dm.state(q, v)
        sol = st.forward(tau)
        d = mj_data_at(dm.world, q, v, tau)
        for side, wrench in _weld_wrenches(dm, st, d).items():
            welds[side].append(wrench)
            sensors[side].append(
                np.concatenate([d.sensor(f"{side}_sole_force").data, d.sensor(f"{side}_sole_torque").data])
            )
            expected[side] = _expected_sole_sensor(dm.model, d, st, side, sol.qacc, sol.lam, dm.world.sole_bodies[side])
    for side in ("left", "right"):
        ours = sol.lam[st.foot_rows[side]]
        assert rel_err(welds[side][0], ours) < RAW_SOFT_REL_TOL
        assert rel_err(extrapolate(welds[side]), ours) < EXTRAPOLATED_REL_TOL
        assert rel_err(sensors[side][0], expected[side]) < RAW_SOFT_REL_TOL
        assert rel_err(extrapolate(sensors[side]), expected[side]) < EXTRAPOLATED_REL_TOL


@pytest.mark.parametrize("task", ["stand", "seesaw"])
def test_contact_plant_foot_wrench_matches_contact_forces(task: str) -> None:
    """Contact plant: with the static torques of the flat-feet model, MuJoCo's total
    contact wrench on each sole is our λ (the feet stick, so the rigid limit applies)."""
    values: list[np.ndarray] = []
    for eps in SOFTNESS:
        dm = dynamics(task, "contact", eps)
        st, tau, lam = _static_solution(dm)
        d = mj_data_at(dm.world, st.qpos, st.qvel, tau)
        values.append(
            np.concatenate(
                [_contact_wrench(dm.model, d, dm.world.sole_bodies[s], st.sole_pos[s]) for s in ("left", "right")]
            )
        )
    ours = np.concatenate([lam[st.foot_rows[s]] for s in ("left", "right")])
    assert rel_err(values[0], ours) < RAW_SOFT_REL_TOL
    assert rel_err(extrapolate(values), ours) < EXTRAPOLATED_REL_TOL


def test_static_stance_cop_is_com_projection() -> None:
    """Stand, ideal plant, at rest with torques from inverse dynamics (q̈ = 0): the
    robot does not accelerate, carries its weight on its feet, and the total CoP lies
    under the CoM -- in our model exactly, and from MuJoCo's sole sensors."""
    dm = dynamics("stand", "ideal")
    st, tau, lam = _static_solution(dm)
    sol = st.forward(tau)
    assert np.max(np.abs(sol.qacc)) < 1e-9
    weight = st.humanoid_mass * float(np.linalg.norm(st.gravity))
    feet = st.foot_wrenches(lam)
    total_force = feet["left"].force_world + feet["right"].force_world
    assert np.allclose(total_force, [0.0, 0.0, weight], rtol=0, atol=1e-9 * weight)
    cop = st.center_of_pressure(lam)
    assert np.allclose(cop[:2], st.com[:2], atol=1e-9)
    assert abs(cop[2]) < 1e-9  # on the floor
    for w in feet.values():
        assert np.all(np.abs(w.cop_sole) <= np.array(dm.sole_half_size))  # inside each sole
    # MuJoCo's sensors, extrapolated to rigid welds: CoP from the sensed wrenches
    cops = []
    for eps in SOFTNESS:
        dme = dynamics("stand", "ideal", eps)
        d = mj_data_at(dme.world, st.qpos, st.qvel, tau)
        lam_sensed = np.zeros(st.nc)
        for side in ("left", "right"):
            R = st.sole_mat[side]
            sole_weight = dme.model.body_mass[dme.world.sole_bodies[side]] * st.gravity
            f = -(R @ d.sensor(f"{side}_sole_force").data) - sole_weight
            mom = -(R @ d.sensor(f"{side}_sole_torque").data)
            lam_sensed[st.foot_rows[side]] = np.concatenate([f, mom])
        cops.append(st.center_of_pressure(lam_sensed))
    assert np.allclose(extrapolate(cops)[:2], st.com[:2], atol=1e-6)
    assert np.max(np.abs(cops[0][:2] - st.com[:2])) < 1e-3


# ================================================================== CoM, momentum, energy
@pytest.mark.parametrize(("task", "plant"), [("stand", "ideal"), ("bongo", "ideal"), ("bongo", "contact")])
def test_com_and_momentum_match_mujoco(task: str, plant: str) -> None:
    dm = dynamics(task, plant, SOFTNESS[0])
    w = dm.world
    pelvis = w.model.body("pelvis").id
    rng = np.random.default_rng(31)
    for _ in range(3):
        q = w.stance_qpos()
        mujoco.mj_integratePos(w.model, q, rng.normal(size=w.nv) * 0.2, 1.0)
        v = rng.normal(size=w.nv)
        st = dm.state(q, v)
        d = mj_data_at(w, q, v, np.zeros(w.nu))
        mujoco.mj_subtreeVel(w.model, d)
        assert rel_err(st.com, d.subtree_com[pelvis]) < MACHINE_REL_TOL
        assert rel_err(st.com_vel, d.subtree_linvel[pelvis]) < MACHINE_REL_TOL
        assert rel_err(st.system_com, d.subtree_com[0]) < MACHINE_REL_TOL
        assert rel_err(st.system_com_vel, d.subtree_linvel[0]) < MACHINE_REL_TOL
        assert rel_err(st.momentum[:3], st.humanoid_mass * d.subtree_linvel[pelvis]) < MACHINE_REL_TOL
        assert rel_err(st.momentum[3:], d.subtree_angmom[pelvis]) < MACHINE_REL_TOL
        angmom_mat = np.zeros((3, w.nv))
        mujoco.mj_angmomMat(w.model, d, angmom_mat, pelvis)
        assert rel_err(st.momentum_matrix[3:], angmom_mat) < MACHINE_REL_TOL
        assert abs(st.humanoid_mass - 92.0) < 1e-3


@pytest.mark.parametrize(("task", "plant"), ALL_WORLDS)
def test_momentum_rate_and_com_acceleration(task: str, plant: str) -> None:
    """Along the KKT motion, d/dt of the centroidal momentum (central differences)
    equals gravity plus the foot wrenches λ -- which checks λ's frame, point and sign
    -- and the CoM acceleration is J_com q̈ + J̇_com v."""
    dm = dynamics(task, plant)
    m = dm.model
    q, v = manifold_state(dm, seed=13)
    st = dm.state(q, v)
    sol = st.forward(np.random.default_rng(13).normal(size=st.nu) * 10.0)
    h = 1e-6

    def at(sign: float) -> DynamicsState:
        qs = q.copy()
        mujoco.mj_integratePos(m, qs, v, sign * h)
        return dm.state(qs, v + sign * h * sol.qacc)

    plus, minus = at(1.0), at(-1.0)
    assert rel_err(st.momentum_rate(sol.lam), (plus.momentum - minus.momentum) / (2 * h)) < FD_REL_TOL
    com_acc = (plus.com_vel - minus.com_vel) / (2 * h)
    assert rel_err(st.com_jacobian @ sol.qacc + st.com_jdot_v, com_acc) < FD_REL_TOL
    assert rel_err(st.momentum_rate(sol.lam)[:3], st.humanoid_mass * com_acc) < FD_REL_TOL


@pytest.mark.parametrize(("task", "plant"), ALL_WORLDS)
def test_energy_matches_mujoco(task: str, plant: str) -> None:
    w = world(task, plant)
    m = w.model
    dm = dynamics(task, plant)
    q, v = w.stance_qpos(), np.random.default_rng(2).normal(size=w.nv)
    st = dm.state(q, v)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, v
    saved = m.opt.enableflags
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    try:
        mujoco.mj_forward(m, d)
    finally:
        m.opt.enableflags = saved
    assert abs(st.potential_energy - d.energy[0]) < 1e-9 * abs(d.energy[0]) + 1e-9
    assert abs(st.kinetic_energy - d.energy[1]) < 1e-9 * d.energy[1]


# ================================================================== inverse dynamics, S
def test_actuation_matrix_selects_actuated_dofs() -> None:
    dm = dynamics("bongo", "ideal")
    expected = np.zeros((dm.world.nv, dm.world.nu))
    expected[dm.world.actuated_dofs, np.arange(dm.world.nu)] = 1.0
    assert np.array_equal(dm.actuation, expected)


@pytest.mark.parametrize(("task", "plant"), ALL_WORLDS)
def test_inverse_dynamics_round_trip(task: str, plant: str) -> None:
    """forward(τ) → (q̈, λ) → inverse gives S τ back; solve_inverse(q̈) finds torques
    that reproduce q̈ (not necessarily τ: the feet's internal force is free)."""
    dm = dynamics(task, plant)
    q, v = manifold_state(dm, seed=17)
    st = dm.state(q, v)
    tau = np.random.default_rng(17).normal(size=st.nu) * 10.0
    sol = st.forward(tau)
    assert rel_err(st.inverse(sol.qacc, sol.lam), st.actuation @ tau) < MACHINE_REL_TOL
    assert np.max(np.abs(st.jc @ sol.qacc + st.jdot_v)) < 1e-9
    inv = st.solve_inverse(sol.qacc)
    assert np.max(np.abs(inv.force_residual)) < 1e-8
    assert np.max(np.abs(inv.constraint_residual)) < 1e-9
    assert np.linalg.norm(inv.tau) <= np.linalg.norm(tau) + 1e-9
    assert rel_err(st.forward(inv.tau).qacc, sol.qacc) < 1e-8
    # an inconsistent q̈ is reported, not hidden
    bad = st.solve_inverse(np.zeros(st.nv) + 1.0)
    assert np.max(np.abs(bad.constraint_residual)) > 1e-3


# ================================================================== wrenches, CoP, polygon
def test_foot_cop_of_a_point_force() -> None:
    """A pure force applied at a known point of the sole has its CoP there."""
    dm = dynamics("seesaw", "ideal")
    q, _ = manifold_state(dm, seed=9, q_scale=0.05)
    st = dm.state(q, np.zeros(dm.model.nv))
    lam = np.zeros(st.nc)
    point_sole = np.array([0.07, -0.02])
    for side, normal in (("left", 300.0), ("right", -5.0)):
        R = st.sole_mat[side]
        f = R @ np.array([10.0, -4.0, normal])
        r = R @ np.array([point_sole[0], point_sole[1], 0.0])
        lam[st.foot_rows[side]] = np.concatenate([f, np.cross(r, f)])
    w = st.foot_wrenches(lam)
    assert np.allclose(w["left"].cop_sole, point_sole, atol=1e-12)
    assert np.allclose(w["left"].cop_world, st.sole_pos["left"] + st.sole_mat["left"][:, :2] @ point_sole, atol=1e-12)
    assert w["left"].normal_force == pytest.approx(300.0)
    assert np.all(np.isnan(w["right"].cop_sole))  # pulling: no CoP


def test_support_polygon_stand() -> None:
    dm = dynamics("stand", "ideal")
    st = dm.state(dm.world.stance_qpos(), np.zeros(dm.model.nv))
    hx, hy = dm.sole_half_size
    corners = st.support_corners
    assert corners.shape == (8, 3)
    assert np.allclose(corners[:, 2], 0.0, atol=1e-9)  # on the floor (the stance solve's tolerance)
    for k in (0, 4):  # each sole: a 2hx x 2hy rectangle
        c = corners[k : k + 4]
        edges = sorted(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1))
        assert np.allclose(edges, [2 * hy, 2 * hy, 2 * hx, 2 * hx], atol=1e-12)
    hull = st.support_hull_xy
    x = hull[:, 0]
    y = hull[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    spacing = abs(st.sole_pos["right"][0] - st.sole_pos["left"][0])
    assert area == pytest.approx((spacing + 2 * hy) * 2 * hx, rel=1e-9)  # counter-clockwise, both feet
    assert _inside(hull, st.com[:2])


def _inside(hull: np.ndarray, p: np.ndarray) -> bool:
    edges = np.roll(hull, -1, axis=0) - hull
    rel = p - hull
    return bool(np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] > 0))


def test_convex_hull_2d() -> None:
    rng = np.random.default_rng(0)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pts = np.vstack([square, rng.uniform(0.1, 0.9, size=(20, 2)), [[0.5, 0.0]]])
    hull = convex_hull_2d(pts)
    assert {tuple(p) for p in hull} == {tuple(p) for p in square}
    assert not _inside(hull, np.array([1.2, 0.5]))


# ================================================================== freshness, validation
def test_state_freshness_and_immutability() -> None:
    dm = dynamics("stand", "ideal")
    d = dm.world.new_data()
    d.time = 1.25
    st = dm.state_from(d)
    assert st.is_fresh(d)
    st.require_fresh(d)
    d.qvel[3] = 0.1
    assert not st.is_fresh(d)
    with pytest.raises(StaleStateError, match=r"qvel differ.*DynamicsModel.state_from"):
        st.require_fresh(d)
    with pytest.raises(ValueError, match="read-only"):
        st.com_jacobian[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        st.constraints.jacobian[0, 0] = 1.0
    # the caller's data is only read
    before = d.qacc.copy()
    dm.state(dm.world.stance_qpos(), np.ones(dm.model.nv))
    assert np.array_equal(d.qacc, before)


def test_validation_messages() -> None:
    dm = dynamics("stand", "ideal")
    st = dm.state(dm.world.stance_qpos(), np.zeros(dm.model.nv))
    with pytest.raises(InvalidValue, match=r"expected tau of shape \(34,\)"):
        st.forward(np.zeros(3))
    with pytest.raises(InvalidValue, match="must be finite"):
        dm.state(np.full(dm.model.nq, np.nan), np.zeros(dm.model.nv))
    with pytest.raises(InvalidValue, match="valid choices: left, right"):
        st.foot_wrench(np.zeros(st.nc), "middle")


def test_cross3_is_numpy_cross_bit_for_bit() -> None:
    """The dynamics layer's 3-vector cross product gives ``np.cross``'s values bit
    for bit (signed zeros and infinities included) over random and special vectors."""
    import itertools

    from ipcontrol.dynamics.constraints import cross3

    rng = np.random.default_rng(7)
    vecs = list(rng.standard_normal((200, 3)) * 10.0 ** rng.integers(-8, 8, (200, 1)))
    vecs += [np.array(v, dtype=float) for v in ([0.0, -0.0, 1.0], [np.inf, 1.0, -2.0], [1e308, -1e308, 3.0])]
    for a, b in itertools.pairwise(vecs):
        with np.errstate(all="ignore"):
            want = np.cross(a, b)
            got = cross3(a, b)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
