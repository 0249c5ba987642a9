"""The per-tick :class:`DynamicsState` of ``ipcontrol.dynamics.model``: its values
against an independent reference computation (MuJoCo's full position and velocity
stages, :meth:`ConstraintSet.evaluate`, the formulas written out), bit for bit where
the arithmetic is the same; quantities computed on first access and kept; the
estimator's shared kinematics (the same values bit for bit); states read after a
later tick or after the shared kinematics were rewritten; input checks; the mass
solves; read-only arrays."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ipcontrol import _compiled
from ipcontrol.dynamics import DynamicsModel, DynamicsState
from ipcontrol.dynamics import model as MODEL
from ipcontrol.dynamics.kinematics import StateKinematics
from ipcontrol.errors import InvalidValue
from ipcontrol.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

CASES = [
    ("stand", "ideal", False),
    ("seesaw", "ideal", False),
    ("bongo", "ideal", True),
    ("bongo", "ideal", False),
    ("bongo", "contact", False),
]

BITWISE = ("mass_matrix", "bias", "passive", "jc", "com", "com_vel", "com_jacobian", "momentum_matrix", "momentum")
"""Quantities the state computes with the reference's own arithmetic."""

FIELDS = ("qpos", "qvel", "mass_matrix", "bias", "passive", "jc", "jdot_v", "sole_positions", "sole_frames")


def _world(task: str, plant: str, locked: bool) -> World:
    return World(world_xml(task, plant, PhysicsOptions(board_locked=locked)))


def _state(world: World, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = world.stance_qpos()
    q[world.actuated_qpos] += 0.03 * rng.standard_normal(world.nu)
    v = 0.1 * rng.standard_normal(world.nv)
    return q, v


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _reference(dm: DynamicsModel, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    """The quantities from MuJoCo's full stages on a fresh ``MjData``."""
    m = dm.model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = v
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    cv = dm.constraints.evaluate(m, d)
    jcom = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jcom, dm.pelvis)
    A = np.empty((6, m.nv))
    A[:3] = float(m.body_subtreemass[dm.pelvis]) * jcom
    mujoco.mj_angmomMat(m, d, A[3:], dm.pelvis)
    sites = [dm.world.sole_sites[s] for s in ("left", "right")]
    hx, hy = dm.world.sole_half_size
    corners = [
        d.site_xpos[s] + d.site_xmat[s].reshape(3, 3) @ np.array([cx, cy, 0.0])
        for s in sites
        for cx, cy in ((hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))
    ]
    return {
        "mass_matrix": M,
        "bias": d.qfrc_bias.copy(),
        "passive": d.qfrc_passive.copy(),
        "jc": cv.jacobian,
        "jdot_v": cv.jdot_v,
        "residual": cv.residual,
        "com": d.subtree_com[dm.pelvis].copy(),
        "com_vel": jcom @ v,
        "com_jacobian": jcom,
        "momentum_matrix": A,
        "momentum": A @ v,
        "sole_positions": np.array([d.site_xpos[s] for s in sites]),
        "sole_frames": np.array([d.site_xmat[s].reshape(3, 3) for s in sites]),
        "support_corners": np.array(corners),
    }


@pytest.mark.parametrize(("task", "plant", "locked"), CASES)
def test_state_matches_the_full_mujoco_stages(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    dm = DynamicsModel(world)
    for seed in range(3):
        q, v = _state(world, seed)
        st = dm.state(q, v, 0.25)
        ref = _reference(dm, q, v)
        for name in BITWISE:
            assert _bits(getattr(st, name)) == _bits(ref[name]), name
        for name in ("jc", "jdot_v", "residual"):
            key = {"jc": "jacobian"}.get(name, name)
            assert _bits(getattr(st.constraints, key)) == _bits(ref[name]), name
        assert _bits(st.sole_positions) == _bits(ref["sole_positions"])
        assert _bits(st.sole_frames) == _bits(ref["sole_frames"])
        for i, side in enumerate(("left", "right")):
            assert _bits(st.sole_pos[side]) == _bits(ref["sole_positions"][i])
            assert _bits(st.sole_mat[side]) == _bits(ref["sole_frames"][i])
        # the direct rows of J̇c·v and the corners: the same quantities, other arithmetic
        np.testing.assert_allclose(st.jdot_v, ref["jdot_v"], rtol=0, atol=1e-13)
        np.testing.assert_allclose(st.support_corners, ref["support_corners"], rtol=0, atol=1e-15)
        o, n = st.support_plane
        sp, sm = ref["sole_positions"], ref["sole_frames"]
        assert _bits(o) == _bits(0.5 * (sp[0] + sp[1]))
        normal = sm[0][:, 2] + sm[1][:, 2]
        assert _bits(n) == _bits(normal / np.linalg.norm(normal))
        # the two mass solves agree
        np.testing.assert_allclose(st.mass_solve_rows(st.jc).T, st.mass_solve(st.jc.T), atol=1e-10)
        np.testing.assert_allclose(st.mass_solve_rows(st.bias), st.mass_solve(st.bias), atol=1e-10)
        assert st.time == 0.25


def test_the_reference_comparison_can_fail() -> None:
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    q, v = _state(world, 0)
    v2 = v.copy()
    v2[0] += 1e-9
    assert _bits(dm.state(q, v2).bias) != _bits(_reference(dm, q, v)["bias"])


def test_quantities_are_computed_on_first_access_and_kept() -> None:
    world = _world("stand", "ideal", False)
    dm = DynamicsModel(world)
    st = dm.state(*_state(world, 0))
    lazy = ("mass_matrix", "jc", "jdot_v", "com", "constraints", "momentum_matrix", "support_corners")
    assert not any(name in st.__dict__ for name in lazy)
    M = st.mass_matrix
    assert st.mass_matrix is M and "jc" not in st.__dict__
    jc = st.jc
    assert "jdot_v" in st.__dict__ and st.jc is jc  # the rows are built together
    assert st.com_vel is st.com_vel and "momentum_matrix" not in st.__dict__


@pytest.mark.parametrize(("task", "plant", "locked"), CASES)
def test_a_state_read_after_later_ticks_has_its_own_values(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    dm, ref_dm = DynamicsModel(world), DynamicsModel(world)
    q, v = _state(world, 1)
    first = dm.state(q, v, 0.0)
    assert first.is_current() and first.data is dm.data
    q2, v2 = _state(world, 2)
    second = dm.state(q2, v2, 0.001)
    _ = second.mass_matrix
    assert not first.is_current() and second.is_current()
    want = ref_dm.state(q, v, 0.0)
    for name in (*BITWISE, "jdot_v", "support_corners", "com_jdot_v", "kinetic_energy", "potential_energy"):
        assert _bits(getattr(first, name)) == _bits(getattr(want, name)), name
    rhs = np.ascontiguousarray(want.jc)
    assert _bits(first.mass_solve_rows(rhs)) == _bits(want.mass_solve_rows(rhs))
    assert _bits(first.data.qpos) == _bits(q)
    # and the current tick is undisturbed by the spare data's use
    assert second.is_current()
    assert _bits(second.jc) == _bits(ref_dm.state(q2, v2).jc)


@pytest.mark.parametrize(("task", "plant", "locked"), CASES)
def test_shared_kinematics_give_the_same_state_bit_for_bit(task: str, plant: str, locked: bool) -> None:
    world = _world(task, plant, locked)
    own, shared = DynamicsModel(world), DynamicsModel(world)
    kin = StateKinematics(world)
    for seed in range(3):
        q, v = _state(world, seed)
        a = own.state(q, v, 0.1)
        before = kin.compute(q, v).data.site_xpos.copy()
        b = shared.state(q, v, 0.1, kin)
        assert a.data is own.data and b.data is kin.data
        for name in (*FIELDS, "com", "com_vel", "support_corners"):
            assert _bits(getattr(b, name)) == _bits(getattr(a, name)), name
        rhs = np.ascontiguousarray(a.jc)
        assert _bits(b.mass_solve_rows(rhs)) == _bits(a.mass_solve_rows(rhs))
        assert _bits(kin.data.site_xpos) == _bits(before)  # kinematics unchanged
        assert _bits(kin.data.qfrc_bias) == _bits(b.bias)


def test_shared_state_after_the_kinematics_are_rewritten() -> None:
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    kin = StateKinematics(world)
    q, v = _state(world, 0)
    st = dm.state(q, v, 0.0, kin.compute(q, v))
    assert st.is_current() and st.data is kin.data
    q2, v2 = _state(world, 5)
    kin.compute(q2, v2)  # a new estimate
    assert not st.is_current() and st.data is not kin.data
    want = DynamicsModel(world).state(q, v)
    for name in FIELDS:
        assert _bits(getattr(st, name)) == _bits(getattr(want, name)), name
    rhs = np.ascontiguousarray(want.jc)
    assert _bits(st.mass_solve_rows(rhs)) == _bits(want.mass_solve_rows(rhs))


def test_kinematics_of_another_state_are_not_used() -> None:
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    kin = StateKinematics(world)
    q, v = _state(world, 0)
    q2, _ = _state(world, 1)
    assert dm.state(q, v, 0.0, kin.compute(q2, v)).data is dm.data
    kin.invalidate()
    assert dm.state(q, v, 0.0, kin).data is dm.data
    other = StateKinematics(_world("bongo", "ideal", False))  # another model object
    assert dm.state(q, v, 0.0, other.compute(q, v)).data is dm.data


def test_arrays_own_their_memory() -> None:
    """The per-tick arrays are the state's own (no view of an MjData or a buffer that a
    later tick rewrites); the others are read-only."""
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    kin = StateKinematics(world)
    q, v = _state(world, 0)
    for st in (dm.state(q, v), dm.state(q, v, 0.0, kin.compute(q, v))):
        d = st.data
        bufs = (d.qpos, d.qvel, d.site_xpos, d.site_xmat, d.qfrc_bias, d.qfrc_passive, dm._J, dm._Jd, dm._Js)
        for name in (*FIELDS, "com", "support_corners"):
            arr = getattr(st, name)
            for buf in bufs:
                assert not np.shares_memory(arr, buf), name
        for name in ("com", "com_jacobian", "support_corners", "momentum_matrix"):
            assert not getattr(st, name).flags.writeable, name
        assert not st.constraints.jacobian.flags.writeable
    q[0] += 1.0  # the caller's arrays were copied
    assert _bits(st.qpos) != _bits(q)


def test_finite_state_check() -> None:
    rng = np.random.default_rng(0)
    q, v = rng.standard_normal(45), rng.standard_normal(44)
    cases = [(q, v)]
    for arr, i, bad in ((0, 3, math.nan), (1, 7, math.inf), (1, 0, -math.inf), (0, 44, 1e200)):
        qq, vv = q.copy(), v.copy()
        (qq, vv)[arr][i] = bad
        cases.append((qq, vv))
    expected = [True, False, False, False, False]
    py = getattr(MODEL._finite_state, "py_func", MODEL._finite_state)
    with np.errstate(over="ignore", invalid="ignore"):
        for (qq, vv), want in zip(cases, expected, strict=True):
            assert bool(py(qq, vv)) is want
            assert bool(MODEL._finite_state(qq, vv)) is want


@pytest.mark.skipif(not _compiled.AVAILABLE, reason="numba not installed")
def test_compiled_helpers_are_compiled_and_equal_their_python() -> None:
    assert hasattr(MODEL._finite_state, "py_func") and hasattr(MODEL._moving_support_rows, "py_func")
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    st = dm.state(*_state(world, 3))
    _ = st.jc
    args = (dm._J, dm._Js, dm._Jd, dm._Jds, st.qvel, dm._support_rows)
    for a, b in zip(MODEL._moving_support_rows(*args), MODEL._moving_support_rows.py_func(*args), strict=True):
        assert _bits(a) == _bits(b)


def test_input_checks() -> None:
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    q, v = _state(world, 0)
    v[5] = math.nan
    with pytest.raises(InvalidValue, match="finite"):
        dm.state(q, v)
    with pytest.raises(InvalidValue, match=r"expected qpos \(\d+,\) and qvel"):
        dm.state(q[:-1], v)


def test_mass_solve_rows_accepts_any_layout() -> None:
    world = _world("bongo", "ideal", False)
    dm = DynamicsModel(world)
    q, v = _state(world, 1)
    st = dm.state(q, v)
    rhs = np.ascontiguousarray(st.jc)
    fast = st.mass_solve_rows(rhs)
    for other in (np.asfortranarray(rhs), rhs.astype(">f8")):
        assert _bits(st.mass_solve_rows(other)) == _bits(fast)
    assert _bits(st.mass_solve_rows(rhs[2])) == _bits(fast[2])


def test_repr_and_type() -> None:
    world = _world("stand", "ideal", False)
    st = DynamicsModel(world).state(world.stance_qpos(), np.zeros(world.nv), 0.5)
    assert isinstance(st, DynamicsState) and "time=0.5" in repr(st)
