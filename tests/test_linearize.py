"""linearize(): centred differences over an interval, projected offsets (thesis §3.5)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg

from ipcontrol.errors import InvalidValue
from ipcontrol.models.linearize import linearize, linearize_continuous
from ipcontrol.policies.pd import pd_closed_loop
from ipcontrol.systems import PlantSystem, SystemState
from ipcontrol.world import World

FD_AGREEMENT = 1e-7
"""Largest |A − A_mujoco|, |B − B_mujoco| allowed on the unconstrained case."""


@pytest.fixture(scope="module")
def free_humanoid() -> tuple[PlantSystem, SystemState, np.ndarray]:
    """The stand world's contact plant with the humanoid lifted 1 m: no contacts, no
    equality constraints -- the plain MuJoCo transition."""
    world = World.load("stand", "contact")
    m = world.model
    plant = PlantSystem(world, control_dt=float(m.opt.timestep), project=False)
    rng = np.random.default_rng(0)
    q = world.stance_qpos()
    q[2] += 1.0
    x = SystemState(q, 0.1 * rng.normal(size=m.nv))
    u = 5.0 * rng.normal(size=m.nu)
    return plant, x, u


def test_agrees_with_mujoco_transition_fd_on_an_unconstrained_case(free_humanoid) -> None:
    plant, x, u = free_humanoid
    m = plant.model
    lm = linearize(plant, x, u, interval=float(m.opt.timestep), eps=1e-6, constraints=False)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = x.qpos, x.qvel, u
    mujoco.mj_forward(m, d)
    A = np.zeros((2 * m.nv, 2 * m.nv))
    B = np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, A, B, None, None)
    assert np.max(np.abs(lm.A - A)) < FD_AGREEMENT
    assert np.max(np.abs(lm.B - B)) < FD_AGREEMENT
    assert lm.interval == pytest.approx(m.opt.timestep)
    assert lm.rollouts == 2 * (2 * m.nv + m.nu) + 1


def test_continuous_variant_is_the_generator_of_the_discrete_one(free_humanoid) -> None:
    plant, x, u = free_humanoid
    h = float(plant.model.opt.timestep)
    lc = linearize_continuous(plant, x, u, constraints=False)
    ld = linearize(plant, x, u, interval=h, eps=1e-6, constraints=False)
    assert lc.continuous and not ld.continuous
    # A_d = exp(A_c h) + O(h²) (the implicit damping of 'implicitfast' is the O(h²) part)
    err = np.linalg.norm(ld.A - scipy.linalg.expm(lc.A * h)) / np.linalg.norm(ld.A - np.eye(ld.A.shape[0]))
    assert err < 0.05
    nv = plant.model.nv
    np.testing.assert_allclose(lc.A[:nv, nv:], np.eye(nv), atol=1e-8)  # d(position)/dt = velocity


def test_constrained_offsets_are_projected_and_predict_the_nonlinear_step() -> None:
    world = World.load("bongo", "ideal")
    plant = PlantSystem(world)
    x = plant.reference_state()
    u = plant.reference_input()
    lm = linearize(plant, x, u, interval=0.01, eps=1e-5)
    N = plant.constraint_tangent_basis(x)
    # the linearized equality constraints annihilate the constraint manifold's tangent space
    nv = world.nv
    ceq_pos = lm.C_eq_x[: int(np.sum(["pos." in n for n in lm.eq_names]))]
    assert np.max(np.abs(ceq_pos @ N)) < 1e-6
    assert lm.C_in_x.shape[0] == len(lm.ineq_names) > 0
    # a small admissible offset: linear prediction vs the nonlinear step
    rng = np.random.default_rng(4)
    dx = N @ rng.normal(size=N.shape[1]) * 1e-3
    x0 = plant.project(plant.displace(x, dx))
    dx = plant.difference(x0, x)
    y = plant.step(x0, u, 0.01)
    pred = lm.A @ dx
    err = plant.difference(y, lm.x_next) - pred
    # measured 0.46 % (seeds 4-6: 0.21-0.46 %, the step's nonlinearity at 1e-3); bound 1 %
    assert np.linalg.norm(err) < 0.01 * np.linalg.norm(pred)
    assert nv == 44
    # the bongo-board on a torque-holding plant falls: the discrete model has an unstable mode
    assert any(not m.stable for m in lm.modes())


def test_a_closed_loop_linearizes_through_its_policy() -> None:
    world = World.load("stand", "ideal")
    loop = pd_closed_loop(world)
    lm = linearize(loop, interval=0.01, eps=1e-5, constraints=False)
    assert lm.B.shape == (2 * world.nv, world.nu)
    # commanding the left knee moves mostly the left knee after 10 ms
    k = world.actuated_joints.index("left_knee")
    dof = int(world.actuated_dofs[k])
    col = np.abs(lm.B[: world.nv, k])
    assert np.argmax(col) == dof


def test_bad_references_are_rejected() -> None:
    world = World.load("stand", "ideal")
    plant = PlantSystem(world)
    x = plant.reference_state()
    off = plant.displace(x, np.r_[np.full(world.nv, 0.01), np.zeros(world.nv)])
    with pytest.raises(InvalidValue, match=r"violates the constraints by .* system.project"):
        linearize(plant, off, interval=0.01)
    bad = SystemState(x.qpos, np.full(world.nv, np.nan))
    with pytest.raises(InvalidValue, match="non-finite"):
        linearize(plant, bad, interval=0.01)
    with pytest.raises(InvalidValue, match="u_ref must have shape"):
        linearize(plant, x, np.zeros(3), interval=0.01)
    with pytest.raises(InvalidValue, match="eps"):
        linearize(plant, x, interval=0.01, eps=-1.0)


def _fd_constraints(
    plant: PlantSystem, x: SystemState, u: np.ndarray, eps: float, cols: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Centred differences of ``plant.constraints`` along the inputs and the given
    state directions, written out independently of ``_constraints_fd``."""
    du = []
    for j in range(len(u)):
        e = np.zeros(len(u))
        e[j] = eps
        cp, cm = plant.constraints(x, u + e), plant.constraints(x, u - e)
        du.append((np.r_[cp.eq, cp.ineq] - np.r_[cm.eq, cm.ineq]) / (2 * eps))
    dx = []
    for i in cols:
        e = np.zeros(plant.tangent_size)
        e[i] = eps
        cp, cm = plant.constraints(plant.displace(x, e), u), plant.constraints(plant.displace(x, -e), u)
        dx.append((np.r_[cp.eq, cp.ineq] - np.r_[cm.eq, cm.ineq]) / (2 * eps))
    return np.column_stack(du), np.column_stack(dx)


def test_constraint_jacobians_equal_their_centred_differences_and_the_model_is_read_only() -> None:
    """The linearized constraints (equalities and inequalities, state and input
    columns) equal centred differences of ``constraints`` taken here (bit for bit: the
    same arithmetic), and every array of the model is read-only."""
    plant = PlantSystem(World.load("bongo", "ideal"))
    x, u = plant.reference_state(), plant.reference_input()
    lm = linearize(plant, x, u, interval=0.005, eps=1e-5)
    ne, ni = len(lm.eq_names), len(lm.ineq_names)
    assert ni > 0 and lm.C_in_u.shape == (ni, len(u)) and lm.C_eq_u.shape == (ne, len(u))
    cols = [0, 7, plant.tangent_size - 1]
    du, dx = _fd_constraints(plant, x, u, 1e-5, cols)
    np.testing.assert_allclose(np.r_[lm.C_eq_u, lm.C_in_u], du, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.r_[lm.C_eq_x, lm.C_in_x][:, cols], dx, rtol=0, atol=1e-12)
    c0 = plant.constraints(x, u)
    np.testing.assert_array_equal(lm.eq_ref, c0.eq)
    np.testing.assert_array_equal(lm.ineq_ref, c0.ineq)
    for name in ("A", "B", "u_ref", "C_eq_x", "C_eq_u", "eq_ref", "C_in_x", "C_in_u", "ineq_ref"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(lm, name)[...] = 0.0


def test_without_constraints_the_rows_are_empty_and_modes_follow_the_time_base(free_humanoid) -> None:
    """``constraints=False``: every constraint array has zero rows of the right width;
    the continuous model's ``xdot_ref`` is ``F(x_ref, u_ref)``; a mode is stable by
    Re λ < 0 (continuous) or |λ| < 1 (discrete), from the eigenvalues taken here."""
    plant, x, u = free_humanoid
    n, m = plant.tangent_size, plant.input_size
    lc = linearize_continuous(plant, x, u, constraints=False)
    ld = linearize(plant, x, u, interval=float(plant.model.opt.timestep), eps=1e-6, constraints=False)
    for lm in (lc, ld):
        assert lm.C_eq_x.shape == lm.C_in_x.shape == (0, n)
        assert lm.C_eq_u.shape == lm.C_in_u.shape == (0, m)
        assert lm.eq_ref.shape == lm.ineq_ref.shape == (0,)
        assert lm.eq_names == lm.ineq_names == ()
    np.testing.assert_array_equal(lc.xdot_ref, plant.derivative(x, u))
    assert ld.xdot_ref is None
    lam_c, lam_d = np.linalg.eigvals(lc.A), np.linalg.eigvals(ld.A)
    assert sorted(mo.stable for mo in lc.modes()) == sorted(bool(v) for v in lam_c.real < 0)
    assert sorted(mo.stable for mo in ld.modes()) == sorted(bool(v) for v in np.abs(lam_d) < 1)
    # the discrete rule applied to the continuous model gives other flags: the check
    # above can tell which rule was used
    assert sum(mo.stable for mo in lc.modes()) != sum(bool(v) for v in np.abs(lam_c) < 1)


def test_the_default_interval_is_the_thesis_node_spacing(free_humanoid, monkeypatch: pytest.MonkeyPatch) -> None:
    """``linearize``'s default interval is 0.2 s, the collocation spacing of the
    thesis's receding-horizon controller (§6.2.1) and of the default reduced models:
    called without one, its first rollout steps the system by 0.2 s (the rollout is
    stopped there; the signature alone does not show the default a call uses)."""
    import inspect

    assert inspect.signature(linearize).parameters["interval"].default == 0.2
    plant, x, u = free_humanoid

    class _Stepped(Exception):
        pass

    def step(_x: object, _u: object, interval: float) -> None:
        raise _Stepped(interval)

    monkeypatch.setattr(plant, "step", step)
    with pytest.raises(_Stepped) as stepped:
        linearize(plant, x, u, constraints=False)
    assert stepped.value.args == (0.2,)


def test_the_model_records_its_system_and_the_defaults_linearize_the_constraints() -> None:
    """A model carries its system's fingerprint (what a cascade compares to decide a
    rebuild); ``linearize_continuous`` linearizes the constraints by default, as
    ``linearize`` does; a reference that is not a SystemState is named in the error;
    ``workers`` reaches the rollouts (0 is rejected there)."""
    plant = PlantSystem(World.load("bongo", "ideal"))
    x, u = plant.reference_state(), plant.reference_input()
    lc = linearize_continuous(plant, x, u)
    assert lc.system_fingerprint == plant.fingerprint() and lc.system_fingerprint
    assert len(lc.eq_names) > 0 and len(lc.ineq_names) > 0
    assert lc.C_eq_x.shape == (len(lc.eq_names), plant.tangent_size)
    with pytest.raises(InvalidValue, match=r"^x_ref must be a SystemState, got tuple$"):
        linearize(plant, (x.qpos, x.qvel), interval=0.01)  # type: ignore[arg-type]
    with pytest.raises(InvalidValue, match=r"workers must be a positive integer \(1: serial\), got 0"):
        linearize(plant, x, u, interval=0.005, workers=0)


class _InputCoupledEqualities:
    """A plant whose equality constraints also depend on the input,
    ``eq(x, u) = eq_plant(x) + G (u − u_ref)``: no library system has such rows, so
    without it the input columns of the equality Jacobian are always zero."""

    def __init__(self, plant: PlantSystem, G: np.ndarray) -> None:
        self._plant, self._G, self._u0 = plant, G, plant.reference_input()

    def __getattr__(self, name: str) -> object:
        return getattr(self._plant, name)

    def constraints(self, x: SystemState, u: np.ndarray):  # type: ignore[no-untyped-def]
        import dataclasses

        c = self._plant.constraints(x, u)
        return dataclasses.replace(c, eq=c.eq + self._G @ (u - self._u0))


def test_the_model_records_what_it_was_built_from() -> None:
    """The equality rows' input columns are the centred difference of an
    input-dependent equality (G, to 1e-9: linear, so only round-off); the model keeps
    its input, build time and a fingerprint that changes with the reference state and
    with the settings; ``linearize_continuous`` defaults to the system's reference
    (state and input) and projects its offsets, as ``linearize``; a constraint
    violation's message says how to fix it."""
    from ipcontrol.models.linearize import _ro

    plant = PlantSystem(World.load("bongo", "ideal"))
    x, u = plant.reference_state(), plant.reference_input()
    ne = len(plant.constraints(x, u).eq)
    G = np.random.default_rng(3).normal(size=(ne, len(u)))
    coupled = linearize(_InputCoupledEqualities(plant, G), x, u, interval=0.005, eps=1e-5)  # type: ignore[arg-type]
    np.testing.assert_allclose(coupled.C_eq_u, G, rtol=0, atol=1e-9)
    assert isinstance(coupled.build_s, float) and coupled.build_s > 0
    np.testing.assert_array_equal(coupled.u_ref, u)
    lc = linearize_continuous(plant)
    ref = linearize_continuous(plant, x, u)
    np.testing.assert_array_equal(lc.A, ref.A)
    np.testing.assert_array_equal(lc.B, ref.B)
    assert isinstance(lc.fingerprint, str) and lc.fingerprint == ref.fingerprint
    unprojected = linearize_continuous(plant, x, u, project=False)
    assert not np.array_equal(unprojected.A, ref.A)
    assert unprojected.fingerprint != ref.fingerprint
    assert linearize_continuous(plant, x, u, eps=2e-6).fingerprint != ref.fingerprint
    moved = plant.step(x, u, 0.01)
    assert linearize_continuous(plant, moved, u, tol=1e-3).fingerprint != ref.fingerprint
    off = plant.displace(x, np.r_[np.full(plant.world.nv, 0.01), np.zeros(plant.world.nv)])
    with pytest.raises(
        InvalidValue, match=r"; move it onto the constraint manifold first with system\.project\(x_ref\)$"
    ):
        linearize_continuous(plant, off)
    ro = _ro([1, 2])
    assert ro.dtype == np.float64 and not ro.flags.writeable


def test_the_fingerprint_follows_every_input_and_bad_references_are_named() -> None:
    """The model's fingerprint changes with the system, the input and the interval
    (what a cache keyed on it must tell apart) and not with an input given as integers;
    the model keeps its reference state, system name, a build time inside the call and
    the continuous B (``B = ∂ẋ/∂u`` by a centred difference taken here, 1e-6
    relative: the same differences, round-off only); each bad reference gets its own
    whole message, and a violation exactly at the tolerance is accepted."""
    import time

    plant = PlantSystem(World.load("bongo", "ideal"))
    x, u = plant.reference_state(), plant.reference_input()
    t0 = time.perf_counter()
    lm = linearize(plant, x, u, interval=0.005, constraints=False)
    wall = time.perf_counter() - t0
    assert lm.x_ref is x and lm.system_name == plant.name
    assert 0 < lm.build_s <= wall
    assert linearize(plant, x, u, interval=0.01, constraints=False).fingerprint != lm.fingerprint
    coarser = PlantSystem(World.load("bongo", "ideal"), control_dt=0.005)
    assert coarser.fingerprint() != plant.fingerprint()
    assert linearize(coarser, x, u, interval=0.005, constraints=False).fingerprint != lm.fingerprint
    pushed = u.copy()
    pushed[0] += 0.5
    assert linearize(plant, x, pushed, interval=0.005, constraints=False).fingerprint != lm.fingerprint
    whole = np.round(u) + 0.0  # (no −0.0: its bytes differ from 0.0)
    as_int = linearize(plant, x, whole.astype(int), interval=0.005, constraints=False)
    assert as_int.fingerprint == linearize(plant, x, whole, interval=0.005, constraints=False).fingerprint
    lc = linearize_continuous(plant, x, u, constraints=False)
    e = np.zeros(len(u))
    e[3] = 1e-6
    col = (plant.derivative(x, u + e) - plant.derivative(x, u - e)) / 2e-6
    assert lc.B.shape == (plant.tangent_size, len(u))
    np.testing.assert_allclose(lc.B[:, 3], col, rtol=0, atol=1e-6 * np.max(np.abs(col)))
    with pytest.raises(InvalidValue, match=r"^eps must be a positive number, got 0\.0$"):
        linearize(plant, x, u, interval=0.005, eps=0.0)
    nq, nv = plant.world.nq, plant.world.nv
    short = SystemState(x.qpos[:-1], x.qvel)
    with pytest.raises(InvalidValue, match=rf"^x_ref must have qpos \({nq},\) and qvel \({nv},\), got \({nq - 1},\), "):
        linearize(plant, short, u, interval=0.005)
    with pytest.raises(InvalidValue, match=r"^x_ref has non-finite entries$"):
        linearize(plant, SystemState(np.full(nq, np.nan), x.qvel), u, interval=0.005)
    with pytest.raises(InvalidValue, match=r"^u_ref has non-finite entries$"):
        linearize(plant, x, np.full(len(u), np.inf), interval=0.005)
    off = plant.displace(x, np.r_[np.full(nv, 1e-3), np.zeros(nv)])
    viol = plant.constraint_violation(off)
    assert viol > 1e-6
    linearize_continuous(plant, off, u, tol=viol, constraints=False)  # accepted: not above the tolerance
