"""The offset-free CoM-bias observer of the receding-horizon policy
(``ipcontrol.policies.rhc.observer``), on the linear task model of the ``rhc``
controller: the continuous model it samples, the bias estimate's convergence, and the
closed loop (RHC + observer) recovering from a 1 cm CoM-estimate offset from rest,
which the same RHC without the observer does not survive."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from ipcontrol.errors import InvalidValue
from ipcontrol.policies.rhc import NodeModel
from ipcontrol.policies.rhc.observer import (
    BiasObserver,
    ObserverNoise,
    continuous_from_node,
    disturbance_observability_rank,
)
from ipcontrol.tasks.bongo import BongoOptions
from ipcontrol.tasks.bongo.task_policy import make_solver

# the rhc controller's nominal task model (ideal plant, base pose policy, fixed-body
# features + the pose along the board_tilt axis and its rate; 0.2 s), as built by
# BongoController(World.load("bongo", "ideal")).model
TASK_A = np.array(
    [
        [0.65848940032628, -0.14173778778857, 0.17251320813601, -0.00869085377891, 0.24591599705063, 0.00857818862733],
        [0.27411855712176, 1.27422933203896, 0.02345349510837, 0.21719891662682, -0.19084347868986, -0.00714390367655],
        [-3.18500983153285, -1.41350449490179, 0.64556658823422, -0.13756580779701, 2.05192362063130, 0.08096344896039],
        [2.60692761569530, 2.81237549935104, 0.29374782118916, 1.26860398427887, -1.64796928910441, -0.06732418637473],
        [-0.00144930770920, 0.00057535012708, 0.00034167674536, -0.00009394461004, 0.47743510916134, 0.02322809127633],
        [
            -0.00991660261422,
            0.00075069226459,
            0.00057207315133,
            -0.00011702425663,
            -2.35192923044286,
            -0.09999192850290,
        ],
    ]
)
TASK_B = np.array(
    [
        [0.05722421447643],
        [-0.04954248534490],
        [0.75121717372462],
        [-0.61162314676232],
        [0.52211512103942],
        [2.35270918439762],
    ]
)
COM = 1  # com_rel_roller.x
MEAS = (1e-3, 1e-3, 0.03, 0.03, 1e-3, 0.03)
PROC = (1e-3, 1e-3, 0.05, 0.05, 1e-3, 0.05)
INITIAL = (0.05, 0.05, 0.1, 0.1, 0.05, 0.1, 0.02)
WEIGHTS = (1 / 0.05**2, 1 / 0.02**2, 1 / 0.2**2, 1 / 0.1**2, 1 / 0.2**2, 1.0)


def _model() -> NodeModel:
    return NodeModel(TASK_A, TASK_B, np.zeros(6), np.zeros(6))


def _observer(bias_noise: float = 0.001) -> BiasObserver:
    return BiasObserver(_model(), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, bias_noise), initial_std=INITIAL)


def test_continuous_model_samples_back_to_the_node_model() -> None:
    rng = np.random.default_rng(3)
    x_ref, x_next = rng.normal(size=6) * 0.01, rng.normal(size=6) * 0.01
    nm = NodeModel(TASK_A, TASK_B, x_ref, x_next)
    Ac, Bc, gc = continuous_from_node(nm, 0.2)
    # independent reference: scipy's zero-order-hold discretisation (the affine term as a
    # second, constant input)
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, np.hstack([Bc, gc[:, None]]), np.eye(6), np.zeros((6, 2))), 0.2)
    np.testing.assert_allclose(Ad, TASK_A, atol=1e-9)
    np.testing.assert_allclose(Bd[:, :1], TASK_B, atol=1e-9)
    np.testing.assert_allclose(Bd[:, 1], x_next - x_ref, atol=1e-9)
    # physically meaningful: the position rows are the rates
    np.testing.assert_allclose(Ac[0, 2], 1.0, atol=0.02)
    np.testing.assert_allclose(Ac[1, 3], 1.0, atol=0.02)
    # the observer's per-tick model is this one sampled at its tick dt (scipy's
    # zero-order hold: equal, measured 0; bound 1e-12, round-off of another expm path)
    ob = BiasObserver(nm, 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001))
    assert ob.dt == 0.001
    Fd, Gd, *_ = scipy.signal.cont2discrete((Ac, np.hstack([Bc, gc[:, None]]), np.eye(6), np.zeros((6, 2))), ob.dt)
    np.testing.assert_allclose(ob.F, Fd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.column_stack([ob.G, ob.g]), Gd, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bias_estimate_converges_to_the_injected_offset(seed: int) -> None:
    """At rest with a 1 cm bias on the CoM measurement (and the realistic noise): the
    estimate is within 3 mm after 1 s and within 1 mm on average over 5-10 s (the
    start transient, documented in docs/rhc.md); the state estimate is bias-free."""
    ob = _observer()
    rng = np.random.default_rng(seed)
    bias = np.zeros(6)
    bias[COM] = 0.01
    d, x = [], []
    for _ in range(10_000):
        s = ob.update(bias + rng.standard_normal(6) * MEAS, np.zeros(1))
        d.append(float(s.d[0]))
        x.append(s.x[COM])
    assert abs(d[999] - 0.01) < 3e-3, d[999]
    assert abs(np.mean(d[5000:]) - 0.01) < 1e-3
    assert abs(np.mean(x[5000:])) < 1e-3  # the corrected CoM estimate: over the roller


def test_without_motion_nothing_is_taken_for_bias() -> None:
    """The observer does not invent a bias: a true 1 cm CoM displacement (the model's
    own response, no measurement bias) is tracked as state."""
    ob = _observer()
    x = np.zeros(6)
    x[COM] = 0.01
    for _ in range(300):  # 0.3 s of the free (unstable) response
        s = ob.update(x, np.zeros(1))
        x = ob.F @ x + ob.g
    assert abs(s.d[0]) < 2e-3
    np.testing.assert_allclose(s.x[COM], x[COM], atol=2e-3)


def _closed_loop(observer: bool, bias: float, seed: int, seconds: float = 10.0) -> tuple[bool, np.ndarray]:
    rhc = make_solver(_model(), BongoOptions(), np.zeros(6), WEIGHTS)
    ob = _observer()
    rng = np.random.default_rng(seed)
    alpha = 1 - np.exp(-1 / 30)  # the 30 ms feature low-pass used without the observer
    b = np.zeros(6)
    b[COM] = bias
    x, u, xh = np.zeros(6), np.zeros(1), None
    for _ in range(int(seconds * 1000)):
        y = x + b + rng.standard_normal(6) * MEAS
        if observer:
            xh = ob.update(y, u).x
        elif xh is None:
            xh = y
        else:
            xh = xh + alpha * (y - xh)
        u = rhc.solve(xh, elapsed=0.001).u0
        x = ob.F @ x + ob.G @ u + ob.g
        if abs(x[0]) > 0.3:
            return False, x
    return True, x


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_is_offset_free_on_the_linear_model(seed: int) -> None:
    """1 cm CoM-estimate offset from rest: the RHC with the observer recovers and holds
    the true CoM over the roller; the RHC on the low-passed measurement diverges."""
    ok, x = _closed_loop(True, 0.01, seed)
    assert ok
    assert abs(x[COM]) < 5e-3 and abs(x[0]) < 0.05  # noise-driven wander only
    ok_without, _ = _closed_loop(False, 0.01, seed)
    assert not ok_without


def test_a_mode_that_dies_within_one_node_is_clamped() -> None:
    """Doubling the base policy's damping gives the pose mode λ ≈ −7e-5 per node
    (round-off of a mode that is gone within 0.2 s): it becomes λ = 1e-3, the rest of
    the model is sampled back exactly."""
    A = np.diag([1.87, 0.5, -6.56e-5])
    nm = NodeModel(A, np.ones((3, 1)), np.zeros(3), np.zeros(3))
    Ac, _, _ = continuous_from_node(nm, 0.2)
    Ad = scipy.linalg.expm(Ac * 0.2)
    np.testing.assert_allclose(np.diag(Ad), [1.87, 0.5, 1e-3], atol=1e-9)
    assert Ac[2, 2] == pytest.approx(np.log(1e-3) / 0.2)


def test_bad_arguments_name_the_value() -> None:
    with pytest.raises(InvalidValue, match=r"bias_features must be distinct feature indices in \[0, 5\], got \[7\]"):
        BiasObserver(_model(), 0.2, 0.001, [7], ObserverNoise(MEAS, PROC, 0.001))
    with pytest.raises(InvalidValue, match="measurement needs 6"):
        BiasObserver(_model(), 0.2, 0.001, [1], ObserverNoise(MEAS[:3], PROC, 0.001))
    with pytest.raises(InvalidValue, match="measurement needs 6 positive numbers"):  # zero is not positive
        ObserverNoise((0.0, *MEAS[1:]), PROC, 0.001).validate(6)
    with pytest.raises(InvalidValue, match="process needs 6 positive numbers"):
        ObserverNoise(MEAS, (*PROC[:5], 0.0), 0.001).validate(6)
    with pytest.raises(InvalidValue, match=r"bias must be a positive number, got 0\.0$"):  # zero is not positive
        ObserverNoise(MEAS, PROC, 0.0).validate(6)
    with pytest.raises(
        InvalidValue, match=r"^input_disturbance=True needs ObserverNoise\.input \(the disturbance random walk\)$"
    ):
        BiasObserver(_model(), 0.2, 0.001, [1], ObserverNoise(MEAS, PROC, 0.001), input_disturbance=True)
    # the prior's message lists the input disturbances only for an observer that has them
    with pytest.raises(InvalidValue, match=r"^initial_std needs 7 positive numbers \(features, then biases\), got"):
        BiasObserver(_model(), 0.2, 0.001, [1], ObserverNoise(MEAS, PROC, 0.001), initial_std=(1.0,))
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01)
    with pytest.raises(
        InvalidValue,
        match=r"^initial_std needs 8 positive numbers \(features, then biases, then input disturbances\), got",
    ):
        BiasObserver(_model(), 0.2, 0.001, [1], noise, initial_std=(1.0,), input_disturbance=True)
    # a tick or a node interval that is not positive, either one alone
    for interval, dt in ((0.2, 0.0), (0.0, 0.001), (0.2, -0.001)):
        got = re.escape(f"{dt!r}, {interval!r}")
        with pytest.raises(InvalidValue, match=rf"dt and interval must be > 0 \[s\], got {got}$"):
            BiasObserver(_model(), interval, dt, [1], ObserverNoise(MEAS, PROC, 0.001))
    flip = NodeModel(-np.eye(2), np.ones((2, 1)), np.zeros(2), np.zeros(2))
    with pytest.raises(InvalidValue, match="no continuous model"):
        continuous_from_node(flip, 0.2)


# ---------------------------------------------------------------- input disturbance


def _input_observer() -> BiasObserver:
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01)
    return BiasObserver(_model(), 0.2, 0.001, [COM], noise, initial_std=(*INITIAL, 0.05), input_disturbance=True)


def test_augmented_pair_is_observable_and_a_degenerate_one_is_refused() -> None:
    """The offset-free detectability rank (independent check: the Kalman observability
    matrix of the augmented per-tick pair has full rank), and an input disturbance that
    cannot be told from the CoM bias is refused with the rank in the message."""
    ob = _input_observer()
    rank, need = disturbance_observability_rank(ob.F, ob.G, ob.E, True)
    assert (rank, need) == (8, 8)
    na = 8
    Fa, H = ob._Fa, ob._H
    O = np.vstack([H @ np.linalg.matrix_power(Fa, k) for k in range(na)])
    assert np.linalg.matrix_rank(O, tol=1e-12 * np.abs(O).max()) == na
    # G d_u moving only the biased feature, at rest: (F − I) E ∝ G makes them indistinguishable
    A = np.diag([0.5, 1.2])
    B = ((A - np.eye(2)) @ np.array([[0.0], [1.0]])).reshape(2, 1)
    flat = NodeModel(A, B, np.zeros(2), np.zeros(2))
    with pytest.raises(
        InvalidValue, match=r"not observable: rank 3 < 4 \(bias features \(1,\), input disturbance True\)$"
    ):
        BiasObserver(
            flat, 0.2, 0.2, [1], ObserverNoise((1e-3,) * 2, (1e-3,) * 2, 1e-3, input=0.01), input_disturbance=True
        )


@pytest.mark.parametrize("seed", [0, 1])
def test_input_disturbance_estimate_converges_to_the_injected_one(seed: int) -> None:
    """The plant sees u + 0.03 and the CoM measurement carries a 5 mm bias; the plant is
    held near rest by an LQR that knows the disturbance (the observer is told only the
    command u): both are identified to within 10 %."""
    ob = _input_observer()
    K = _lqr_tick(ob)
    rng = np.random.default_rng(seed)
    b = np.zeros(6)
    b[COM] = 0.005
    x = np.zeros(6)
    x[0] = 0.01
    du, dd = [], []
    for _ in range(6000):
        u = -K @ x - 0.03
        s = ob.update(x + b + rng.standard_normal(6) * MEAS, u)
        du.append(float(s.d_u[0]))
        dd.append(float(s.d[0]))
        x = ob.F @ x + ob.G @ (u + 0.03) + ob.g
    assert abs(np.mean(du[4000:]) - 0.03) < 3e-3, np.mean(du[4000:])
    assert abs(np.mean(dd[4000:]) - 0.005) < 5e-4, np.mean(dd[4000:])


def _lqr_tick(ob: BiasObserver) -> np.ndarray:
    P = scipy.linalg.solve_discrete_are(ob.F, ob.G, np.diag(WEIGHTS) * 1e-3, np.eye(1) * 1e-2)
    return np.linalg.solve(np.eye(1) * 1e-2 + ob.G.T @ P @ ob.G, ob.G.T @ P @ ob.F)


def _closed_loop_input(
    with_input: bool, seed: int, d_true: float = 0.03, seconds: float = 10.0
) -> tuple[bool, np.ndarray]:
    rhc = make_solver(_model(), BongoOptions(), np.zeros(6), WEIGHTS)
    ob = _input_observer() if with_input else _observer()
    rng = np.random.default_rng(seed)
    b = np.zeros(6)
    b[COM] = 0.005
    x, u = np.zeros(6), np.zeros(1)
    late = []
    steps = int(seconds * 1000)
    for k in range(steps):
        s = ob.update(x + b + rng.standard_normal(6) * MEAS, u)
        u = rhc.solve(s.x, elapsed=0.001, action_offset=s.d_u if with_input else None).u0
        x = ob.F @ x + ob.G @ (u + d_true) + ob.g
        if abs(x[0]) > 0.3:
            return False, x
        if k >= steps // 2:
            late.append(x.copy())
    return True, np.mean(late, axis=0)  # the mean true state over the second half


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_is_offset_free_with_an_input_disturbance(seed: int) -> None:
    """A constant input disturbance (0.03, 30 % of the action bound) and a 5 mm CoM
    bias: the RHC planning for the disturbance-corrected command holds the true state at
    the target (the CoM over the roller, the roller still); the CoM-bias observer alone
    takes the input error for a CoM bias and the true CoM ends off the roller."""
    ok, x = _closed_loop_input(True, seed)
    print("with input disturbance: mean true state over 5-10 s", x)
    assert ok
    assert abs(x[COM]) < 1e-3 and abs(x[0]) < 0.01, x
    ok2, x2 = _closed_loop_input(False, seed)
    print("CoM bias only:", ok2, x2)
    assert not ok2 or abs(x2[COM]) > 2e-3, x2


@pytest.mark.parametrize("input_disturbance", [False, True])
def test_compiled_steady_update_equals_the_numpy_matvecs(input_disturbance: bool) -> None:
    """The steady-state update as one compiled call against the NumPy mat-vecs it
    replaces: equal to round-off over 3000 ticks (through the transient's end at 2 s),
    fed the same measurements and commands."""
    from ipcontrol.policies.rhc import observer as obs

    if obs._steady_kernel is None:
        pytest.skip("numba not installed")
    fast, ref = (_input_observer() if input_disturbance else _observer() for _ in range(2))
    ref.compiled = False
    rng = np.random.default_rng(4)
    x = np.zeros(6)
    steady = 0
    for _ in range(3000):
        y, u = x + rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        z, in_steady = ref.internal_state(), ref._k >= len(ref.gains)
        a, b = fast.update(y, u), ref.update(y, u)
        if in_steady:  # compiled=False: exactly the NumPy mat-vecs
            numpy_z = ref._M @ z + ref._N @ u + ref.K @ (y - ref.x_ref) + ref._c
            np.testing.assert_array_equal(ref.internal_state(), numpy_z)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.d, b.d, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.d_u, b.d_u, rtol=1e-12, atol=1e-15)
        steady += int(fast._k >= len(fast.gains))
        x = 0.999 * x + 0.001 * rng.standard_normal(6)
    assert steady > 900  # the compiled branch ran


def test_by_default_every_steady_update_is_one_compiled_call(monkeypatch: pytest.MonkeyPatch) -> None:
    """A new observer has ``compiled`` set: each steady-state update (every update after
    the first, without a prior) is one call of the compiled kernel; with
    ``compiled=False`` none is, and the estimates agree to round-off (measured 4.6e-13
    relative; bound 1e-12)."""
    from ipcontrol.policies.rhc import observer as obs

    if obs._steady_kernel is None:
        pytest.skip("numba not installed")
    kernel, calls = obs._steady_kernel, [0]

    def counted(*args: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return kernel(*args)

    monkeypatch.setattr(obs, "_steady_kernel", counted)
    fast, ref = (BiasObserver(_model(), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001)) for _ in range(2))
    assert fast.compiled and not fast.gains
    ref.compiled = False
    rng = np.random.default_rng(8)
    for k in range(50):
        y, u = rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        a = fast.update(y, u)
        assert calls[0] == k
        b = ref.update(y, u)
        assert calls[0] == k  # the NumPy path
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.d, b.d, rtol=1e-12, atol=1e-15)


@pytest.mark.filterwarnings("ignore:logm result may be inaccurate:RuntimeWarning")
def test_a_complex_pair_on_the_negative_axis_has_no_continuous_model() -> None:
    """Eigenvalues −0.5 ± 1e-11 i: a pair on the negative real axis up to round-off,
    past the real-eigenvalue test; its matrix logarithm comes out with an imaginary part
    of 2e-5 (measured; scipy warns it may be inaccurate), 2000 times the 1e-8 at which
    the model is refused."""
    V = np.array([[1.0, 0.3], [0.2, 1.0]])
    A = V @ np.array([[-0.5, -1e-11], [1e-11, -0.5]]) @ np.linalg.inv(V)
    assert np.all(np.abs(np.linalg.eigvals(A).imag) > 1e-12)  # not taken for real eigenvalues
    with pytest.raises(InvalidValue, match=r"^the node model's matrix logarithm is not real; no continuous model$"):
        continuous_from_node(NodeModel(A, np.array([[0.1], [0.2]]), np.zeros(2), np.zeros(2)), 0.2)


def test_a_per_action_input_noise_equals_the_scalar_one() -> None:
    """``ObserverNoise.input`` as one value per action sets the same random walk (and so
    the same gain) as the scalar; its value matters, and a tuple of the wrong length is
    refused."""

    def gain(value: float | tuple[float, ...]) -> np.ndarray:
        noise = ObserverNoise(MEAS, PROC, 0.001, input=value)
        return BiasObserver(_model(), 0.2, 0.001, [COM], noise, input_disturbance=True).K

    scalar, per_action, other = gain(0.01), gain((0.01,)), gain((0.03,))
    np.testing.assert_array_equal(per_action, scalar)
    assert np.max(np.abs(other - per_action)) > 1e-3 * np.max(np.abs(scalar))
    with pytest.raises(InvalidValue, match="needs 1 values"):
        gain((0.01, 0.01))


def test_without_a_prior_the_first_update_starts_at_the_measurement() -> None:
    """No ``initial_std``: the first update returns ``x̂ = y``, ``d̂ = 0`` and, with an
    input disturbance, ``d̂_u = 0`` (one per action)."""
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01)
    for input_disturbance in (False, True):
        ob = BiasObserver(_model(), 0.2, 0.001, [COM], noise, input_disturbance=input_disturbance)
        y = np.array([0.01, -0.002, 0.03, 0.0, 0.004, -0.05])
        s = ob.update(y, np.zeros(1))
        np.testing.assert_array_equal(s.x, y)
        np.testing.assert_array_equal(s.d, np.zeros(1))
        np.testing.assert_array_equal(s.d_u, np.zeros(1 if input_disturbance else 0))
        assert ob.internal_state().shape == (6 + 1 + int(input_disturbance),)


def test_a_reset_observer_starts_again_like_a_new_one() -> None:
    """After ``reset`` the observer is not started; fed the same measurements it gives a
    new observer's estimates (the prior, then the start transient's gains), also when
    an internal state is restored into it, bit for bit."""
    rng = np.random.default_rng(6)
    ob = _observer()
    for _ in range(30):
        ob.update(rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1))
    z = ob.internal_state()
    ob.reset()
    assert not ob.started
    new = _observer()
    for _ in range(3):
        y, u = rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        a, b = ob.update(y, u), new.update(y, u)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.d, b.d)
    ob.reset()
    new = _observer()
    ob.set_internal_state(z)
    new.set_internal_state(z)
    y, u = rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
    np.testing.assert_array_equal(ob.update(y, u).x, new.update(y, u).x)


def test_an_observer_restored_from_an_internal_state_continues_from_it() -> None:
    """A new observer given another's internal state makes the same steady-state update
    as the one it came from, bit for bit."""
    rng = np.random.default_rng(2)
    noise = ObserverNoise(MEAS, PROC, 0.001)
    ob = BiasObserver(_model(), 0.2, 0.001, [COM], noise)
    for _ in range(20):
        ob.update(rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1))
    restored = BiasObserver(_model(), 0.2, 0.001, [COM], noise)
    restored.set_internal_state(ob.internal_state())
    assert restored.started
    for _ in range(5):
        y, u = rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        a, b = ob.update(y, u), restored.update(y, u)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.d, b.d)


def test_the_start_transient_is_the_kalman_recursion_with_the_affine_term() -> None:
    """With a prior (``initial_std``) the updates of the start transient are
    ``z⁻ = F_a z + G_a u + g_a``, ``z = z⁻ + K_k (Δy − H z⁻)`` with the k-th precomputed gain,
    on a node model with an affine term (``x_next ≠ x_ref``: g ≠ 0); ``transient_s`` sets
    the number of gains, one at least."""
    rng = np.random.default_rng(9)
    nm = NodeModel(TASK_A, TASK_B, np.zeros(6), rng.normal(scale=0.01, size=6))
    ob = BiasObserver(nm, 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001), initial_std=INITIAL)
    assert len(ob.gains) == 2000 and np.max(np.abs(ob.g)) > 1e-5
    ob.update(rng.standard_normal(6) * MEAS, np.zeros(1))
    for k in (1, 2, 3):
        z, y, u = ob.internal_state(), rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        prior = ob._Fa @ z + ob._Ga @ u + ob._ga
        expected = prior + ob.gains[k] @ (y - ob.x_ref - ob._H @ prior)
        ob.update(y, u)
        np.testing.assert_array_equal(ob.internal_state(), expected)  # the same operations
    for transient_s, count in ((0.0, 1), (0.002, 2)):
        short = BiasObserver(
            _model(), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001), INITIAL, transient_s=transient_s
        )
        assert len(short.gains) == count


def test_an_observer_that_cannot_converge_is_refused() -> None:
    """A bias random walk of 1e-20 per √s: the bias is never learnt, the estimation error's
    spectral radius rounds to 1, and the observer is refused with it in the message."""
    with pytest.raises(InvalidValue, match=r"the observer is not stable \(error spectral radius 1\.000000\)"):
        BiasObserver(_model(), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 1e-20))


def test_two_actions_without_an_input_disturbance_and_the_bias_time() -> None:
    """A node model with two actions and no input disturbance: the augmented model has no
    input-disturbance columns and the commands act through both columns of G; the bias
    time is the slowest estimation-error mode's time constant, ``−dt / ln ρ`` > 0."""
    B2 = np.hstack([TASK_B, 0.5 * TASK_B[::-1]])
    ob = BiasObserver(
        NodeModel(TASK_A, B2, np.zeros(6), np.zeros(6)), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001)
    )
    assert ob.G.shape == (6, 2) and ob._Fa.shape == (7, 7) and ob.n_input == 0
    np.testing.assert_array_equal(ob._Fa[:6, :6], ob.F)
    np.testing.assert_array_equal(ob._Fa[:6, 6:], np.zeros((6, 1)))
    ob.update(np.zeros(6), np.zeros(2))
    z = ob.internal_state()
    u = np.array([0.01, -0.02])
    s = ob.predict(u)
    np.testing.assert_allclose(s.x, ob.F @ z[:6] + ob.G @ u + ob.g, rtol=1e-12, atol=1e-15)
    rho = np.max(np.abs(np.linalg.eigvals((np.eye(7) - ob.K @ ob._H) @ ob._Fa)))
    assert ob.bias_time_s == pytest.approx(-0.001 / np.log(rho), rel=1e-9) and ob.bias_time_s > 0


def test_every_non_finite_command_is_counted_and_taken_as_zero() -> None:
    """Two non-finite commands: both counted (``faults()``), each update the one a zero
    command gives."""
    ob, ref = (BiasObserver(_model(), 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001)) for _ in range(2))
    y = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    for bad in (np.array([np.nan]), np.array([np.inf])):
        np.testing.assert_array_equal(ob.update(y, bad).x, ref.update(y, np.zeros(1)).x)
    assert ob.bad_commands == 2 and ob.faults()["observer.non_finite_command"] == 2 and ref.bad_commands == 0


def test_a_bias_noise_too_small_for_a_steady_state_filter_is_a_clear_error() -> None:
    """A bias noise of 1e-16 leaves the Riccati equation without a stabilising
    solution (scipy's symplectic pencil has eigenvalues on the unit circle): the
    observer refuses it with an :class:`InvalidValue` naming the noise, not scipy's
    ``LinAlgError``; 1e-14 still builds."""
    with pytest.raises(InvalidValue, match="bias 1e-16"):
        _observer(1e-16)
    _observer(1e-14)


def test_bad_features_priors_and_input_noises_name_the_value() -> None:
    """Empty, repeated or out-of-range bias features (index 6 of 6 features), a prior
    with a zero, negative or non-finite spread, and an input noise that is not a
    positive finite number (or a tuple of them) are refused with the whole message."""
    noise = ObserverNoise(MEAS, PROC, 0.001)
    for features in ([], [1, 1], [6]):
        with pytest.raises(
            InvalidValue,
            match=r"^bias_features must be distinct feature indices in \[0, 5\], got "
            + re.escape(repr(features))
            + "$",
        ):
            BiasObserver(_model(), 0.2, 0.001, features, noise)
    for bad in (0.0, -0.01, np.nan, np.inf):
        prior = (*INITIAL[:3], bad, *INITIAL[4:])
        with pytest.raises(InvalidValue, match=r"^initial_std needs 7 positive numbers \(features, then biases\), got"):
            BiasObserver(_model(), 0.2, 0.001, [COM], noise, initial_std=prior)
    for value in (0.0, -0.01, np.inf, np.nan, (), (0.01, 0.0)):
        with pytest.raises(
            InvalidValue,
            match=r"^ObserverNoise\.input must be a positive number \(or one per action\) or None, got "
            + re.escape(repr(value))
            + "$",
        ):
            ObserverNoise(MEAS, PROC, 0.001, input=value).validate(6)  # type: ignore[arg-type]
    assert ObserverNoise(MEAS, PROC, 0.001, input=(0.01, 0.02)).validate(6).input == (0.01, 0.02)


def test_a_real_eigenvalue_at_minus_the_least_is_refused_and_one_inside_is_clamped() -> None:
    """``continuous_from_node`` refuses a real eigenvalue ``<= −min_eigenvalue``: −1e-3
    itself is refused; −0.999e-3 (inside the band) is clamped to 1e-3, a continuous rate
    of ``ln(1e-3)/0.2``."""
    B = np.ones((2, 1))
    with pytest.raises(
        InvalidValue, match=r"^the node model has a real eigenvalue <= 0 \(-0\.001\); no continuous model$"
    ):
        continuous_from_node(NodeModel(np.diag([-1e-3, 0.5]), B, np.zeros(2), np.zeros(2)), 0.2)
    Ac, _, _ = continuous_from_node(NodeModel(np.diag([-0.999e-3, 0.5]), B, np.zeros(2), np.zeros(2)), 0.2)
    np.testing.assert_allclose(np.diag(Ac), np.log([1e-3, 0.5]) / 0.2, rtol=1e-12)


def test_the_bias_of_an_integrated_feature_cannot_be_told_from_it() -> None:
    """``F = diag(1, 0.5)``: feature 0 is a pure integrator, so a constant bias on it and
    its own value enter the measurement only as their sum.  The rank test finds it
    (rank 2 < 3) and the bias on feature 1 observable (3 of 3), as the Kalman
    observability matrix of the augmented pair does (independent check); without an
    input disturbance the test has no input-disturbance columns."""
    F, G = np.diag([1.0, 0.5]), np.array([[0.1], [0.2]])
    for feature, expected in ((0, (2, 3)), (1, (3, 3))):
        E = np.zeros((2, 1))
        E[feature, 0] = 1.0
        assert disturbance_observability_rank(F, G, E, False) == expected
        Fa = np.eye(3)
        Fa[:2, :2] = F
        H = np.hstack([np.eye(2), E])
        O = np.vstack([H @ np.linalg.matrix_power(Fa, k) for k in range(3)])
        assert np.linalg.matrix_rank(O) == expected[0]


def test_the_steady_update_with_two_actions_and_an_affine_term_is_the_kalman_step() -> None:
    """Two actions and ``x_next ≠ x_ref`` (g ≠ 0), no prior: every steady-state update,
    compiled or on the NumPy path, is the Kalman step ``z⁻ = F_a z + G_a u + g_a``,
    ``z = z⁻ + K (Δy − H z⁻)`` computed here in that form (not from the update's
    ``M, N, c``): equal to 4.3e-16 relative (measured), bound 1e-12."""
    rng = np.random.default_rng(3)
    B2 = np.hstack([TASK_B, 0.5 * TASK_B[::-1]])
    nm = NodeModel(TASK_A, B2, np.zeros(6), rng.normal(scale=0.01, size=6))
    for compiled in (True, False):
        ob = BiasObserver(nm, 0.2, 0.001, [COM], ObserverNoise(MEAS, PROC, 0.001))
        assert np.max(np.abs(ob.g)) > 1e-4
        ob.compiled = compiled
        ob.update(rng.standard_normal(6) * MEAS, np.zeros(2))
        for _ in range(20):
            z, y, u = ob.internal_state(), rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(2)
            prior = ob._Fa @ z + ob._Ga @ u + ob._ga
            expected = prior + ob.K @ (y - ob.x_ref - ob._H @ prior)
            ob.update(y, u)
            np.testing.assert_allclose(ob.internal_state(), expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))


def test_the_estimates_move_with_the_reference_point() -> None:
    """The same node model about ``x_ref = r`` (and ``x_next = r``) fed the measurements
    shifted by r: the state estimates are shifted by r and the biases unchanged, through
    the start transient and the steady state (measured 5.6e-17; bound 1e-14)."""
    r = np.array([0.1, -0.02, 0.3, 0.05, -0.2, 0.4])
    noise = ObserverNoise(MEAS, PROC, 0.001)
    a, b = (
        BiasObserver(nm, 0.2, 0.001, [COM], noise, initial_std=INITIAL, transient_s=0.005)
        for nm in (_model(), NodeModel(TASK_A, TASK_B, r, r))
    )
    rng = np.random.default_rng(5)
    for _ in range(20):
        y, u = rng.standard_normal(6) * MEAS, 0.01 * rng.standard_normal(1)
        sa, sb = a.update(y, u), b.update(y + r, u)
        np.testing.assert_allclose(sb.x, sa.x + r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(sb.d, sa.d, rtol=0, atol=1e-14)


def test_the_first_update_with_a_prior_is_the_posterior_mean() -> None:
    """With a prior (mean 0, spreads ``initial_std``) the first update is the Gaussian
    posterior mean, here in information form ``(P₀⁻¹ + Hᵀ R⁻¹ H)⁻¹ Hᵀ R⁻¹ Δy``: equal to
    5e-17 (measured, on estimates of 0.06), bound 1e-14."""
    ob = _observer()
    y = np.random.default_rng(7).standard_normal(6) * MEAS + 0.01
    s = ob.update(y, np.zeros(1))
    H, Rinv = ob._H, np.diag(1 / np.square(MEAS))
    post = np.linalg.solve(np.diag(1 / np.square(INITIAL)) + H.T @ Rinv @ H, H.T @ Rinv @ y)
    np.testing.assert_allclose(np.concatenate([s.x, s.d]), post, rtol=0, atol=1e-14)


def test_a_new_observers_internal_state_is_the_prior_mean_of_every_state() -> None:
    """Not started: the internal state is zeros, one per feature, bias and input
    disturbance (6 + 2 + 1), the length of a started observer's state."""
    noise = ObserverNoise(MEAS, PROC, 0.001, input=0.01)
    ob = BiasObserver(_model(), 0.2, 0.001, [0, COM], noise, input_disturbance=True)
    np.testing.assert_array_equal(ob.internal_state(), np.zeros(9))
    ob.update(np.full(6, 0.01), np.zeros(1))
    assert ob.internal_state().shape == (9,)


def test_an_internal_state_restored_from_integers_is_held_as_floats() -> None:
    """A state read back from a file may come as integers (JSON ``[0, 0, ...]``): it is
    held as floats and as a copy, so the caller's array is not aliased."""
    ob = _observer()
    z = [0, 0, 0, 0, 0, 0, 0]
    ob.set_internal_state(z)
    held = ob.internal_state()
    assert held.dtype == np.float64
    np.testing.assert_array_equal(held, np.zeros(7))
    src = np.zeros(7)
    ob.set_internal_state(src)
    src[0] = 1.0
    assert ob.internal_state()[0] == 0.0
