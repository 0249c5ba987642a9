"""The mixing problem's assembly (``MixingController.build_problem`` and the sub-policies'
rows) against independent re-derivations of each block from the tick's quantities, by
the plain formulas of §4.3–4.4 (dense wrench rows, ``np.cross``, ``np.vstack``): the
cached and vectorized assembly must give the same stacked problem to 1e-12 on stand
and the seesaw (on its stop and free), with the adaptations on and off, both solve
modes."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from _mixing_cases import mixing_options
from ipcontrol.adaptation import ADAPTATIONS
from ipcontrol.dynamics import DynamicsState
from ipcontrol.estimation.kinematic import EstimatedState
from ipcontrol.policies.mixing import MixingController, MixingOptions
from ipcontrol.policies.mixing.problem import MixingProblem, foot_inequalities
from ipcontrol.world import World

TOL = 1e-12
EXTRA: dict[str, Any] = {
    "balance.mode": "load",
    "posture.mode": "torque",
    "contact.mode": "difference",
    "adaptation.offdiag_scale": 0.8,
    "posture.joints": ("left_knee", "right_knee", "left_ankle_pitch"),
}


@pytest.fixture(scope="module")
def worlds() -> dict[str, World]:
    return {t: World.load(t, "ideal") for t in ("stand", "seesaw")}


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _wrench(ctrl: MixingController, dyn: DynamicsState, point: np.ndarray) -> np.ndarray:
    L = ctrl.layout
    W = np.zeros((6, L.n))
    for side in ("left", "right"):
        c = L.nv + ctrl.foot_cols[side].start
        W[:3, c : c + 3] = np.eye(3)
        W[3:, c : c + 3] = _skew(dyn.sole_pos[side] - point)
        W[3:, c + 3 : c + 6] = np.eye(3)
    return W


def _reference(
    ctrl: MixingController, dyn: DynamicsState, est: EstimatedState, board: float, prev_stop: float
) -> dict[str, tuple[Any, Any]]:
    """Each block of the problem just built, re-derived from ctrl's recorded choices
    (desired CoP, desired CoM, stop) by the plain formulas.  ``prev_stop``: the stop
    flag before the build (the plank observer's term in the bias reads it: the bias
    is formed before this tick's stop test)."""
    d = dyn
    L = ctrl.layout
    nv, nc = L.nv, L.nc
    jc = np.vstack([d.jc] + ([np.eye(nv)[ctrl.board_dof][None]] if ctrl.board_dof >= 0 else []))
    c = np.array(d.bias, dtype=float)
    if ctrl.board_dof >= 0 and ctrl._plank_ext and not prev_stop:
        c[ctrl.board_dof] -= ctrl._plank_ext
    if ctrl.enabled["rhs_offset"]:
        c = c + ctrl.rhs.correction
    if ctrl.enabled["contact_integrator"]:
        c = c + jc.T @ ctrl.integrator.integral
    M = np.array(d.mass_matrix, dtype=float)
    if ctrl.inertia.offdiag_scale != 1.0:
        M = ctrl.inertia.offdiag_scale * M + (1 - ctrl.inertia.offdiag_scale) * np.diag(np.diag(M))
    M[ctrl.act_dofs, ctrl.act_dofs] += ctrl.inertia.diagonal_offset
    A = np.block([[M, -jc.T, -d.actuation], [jc, np.zeros((nc, nc + L.nu))]])
    jdot = np.concatenate([d.jdot_v, [0.0] * (nc - len(d.jdot_v))])
    b = np.concatenate([d.passive - c, -jdot])
    if ctrl.board_dof >= 0 and not ctrl._stop:
        A[-1] = np.eye(L.n)[nv + nc - 1]
        b[-1] = 0.0
    out: dict[str, tuple[Any, Any]] = {"dynamics": (A, b)}
    bal = ctrl.balance
    point = bal.last_cop_des
    if bal.mode == "cop":
        n = d.support_plane[1]
        ty = np.array([0.0, 1.0, 0.0]) - n[1] * n
        ty /= np.linalg.norm(ty)
        tx = np.cross(ty, n)
        W = _wrench(ctrl, d, point)
        out["balance"] = (np.vstack([tx @ W[3:], ty @ W[3:]]), np.zeros(2))
    else:
        com3 = np.array([*est_com(ctrl)[:2], d.com[2]])
        out["balance"] = (_wrench(ctrl, d, com3), None)
    po = ctrl.posture
    has_shift = po.shift is not None and po.shift_pose is not None
    shift = float(po.shift(None)) if has_shift else 0.0  # type: ignore[arg-type,misc]
    j = po.joints
    q0 = po.q_init
    if po._mirrored():
        idx, sgn = po.mirror  # type: ignore[misc]
        if po.shift_pose is None or shift == 0.0:
            left, right = q0, sgn * q0[idx]
        else:
            dq = po.shift_pose - q0
            left, right = q0 + shift * dq, sgn * (q0 + (2.0 - shift) * dq)[idx]
        alpha = float(np.clip((board - po.board_init) / (-2.0 * po.board_init), 0.0, 1.0))
        q_des = (1 - alpha) * left + alpha * right
        slope = (right - left) / (-2.0 * po.board_init)
    else:
        q_des, slope = q0, np.zeros_like(q0)
    if not po.follow_rate:
        slope = np.zeros_like(q0)
    rate = float(est.qvel[ctrl.board_dof]) if ctrl.board_dof >= 0 else 0.0
    jp, jv = est.qpos[ctrl.world.actuated_qpos], est.qvel[ctrl.world.actuated_dofs]
    u = -po.kp * (jp[j] - q_des[j]) - po.kd * (jv[j] - slope[j] * rate)
    J = np.zeros((len(j), L.n))
    for r, jj in enumerate(j):
        if po.mode == "acceleration":
            J[r, ctrl.act_dofs[jj]] = 1.0
            if ctrl.board_dof >= 0 and po.follow_rate:
                J[r, ctrl.board_dof] = -slope[jj]
        else:
            J[r, L.tau.start + jj] = 1.0
    out["posture"] = (J, u)
    co = ctrl.contact
    k = "xyz".index(co.axis)
    rows = []
    for side in ("left", "right"):
        row = np.zeros(L.n)
        col = nv + ctrl.foot_cols[side].start + 3
        row[col : col + 3] = d.sole_mat[side][:, k]
        rows.append(row)
    if co.mode == "each":
        out["contact"] = (np.vstack(rows), np.full(2, co.value))
    else:
        out["contact"] = ((rows[0] - rows[1])[None], np.array([co.value]))
    return out


_COM: dict[int, np.ndarray] = {}


def est_com(ctrl: MixingController) -> np.ndarray:
    return _COM[id(ctrl)]


def _close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.shape == b.shape, (what, a.shape, b.shape)
    err = float(np.max(np.abs(a - b), initial=0.0))
    assert err <= TOL * max(1.0, float(np.max(np.abs(b), initial=0.0))), (what, err)


def _snapshot(p: MixingProblem) -> list[np.ndarray]:
    return [a.copy() for a in (*p.equality, *p.inequality)] + [
        a.copy() for r in p.policies for a in (r.jacobian, r.desired)
    ]


def _problems(
    world: World, opts: MixingOptions
) -> list[tuple[MixingController, DynamicsState, EstimatedState, float, MixingProblem, float]]:
    """Problems built at seeded states; each checked against the reference right
    after it is built (the reference reads the controller's choices of that build)."""
    ctrl = MixingController(world, opts)
    out = []
    snaps = []
    boards = (-0.1745, -0.12) if world.task == "seesaw" else (0.0,)
    for board in boards:
        base = world.stance_qpos_at(board) if board else world.stance_qpos()
        for seed in range(3):
            rng = np.random.default_rng(seed)
            q = base.copy()
            q[world.actuated_qpos] += 0.02 * rng.standard_normal(world.nu)
            v = np.zeros(world.nv)
            v[world.actuated_dofs] = 0.1 * rng.standard_normal(world.nu)
            if ctrl.board_dof >= 0 and seed == 2:
                v[ctrl.board_dof] = 0.3
            est = EstimatedState(1.0 + 0.01 * seed, q, v, None)
            if not ctrl._switched:
                ctrl._switch(est, ctrl.dynamics.state(q, v), board)
            # adaptation states away from zero, so that they show in the rows
            ctrl.rhs._sum = rng.standard_normal(world.nv)
            ctrl.rhs._n = 5
            ctrl.integrator.integral = rng.standard_normal(ctrl.layout.nc)
            ctrl._plank_ext = 2.0 * seed
            dyn = ctrl.dynamics.state(q, v, 1.0)
            com = dyn.com[:2] + np.array([0.01 * seed, -0.005])
            _COM[id(ctrl)] = com
            for stop in (None, False):
                prev_stop = ctrl._stop
                p = ctrl.build_problem(dyn, est, com, dyn.com_vel[:2], board, stop=stop)
                out.append((ctrl, dyn, est, board, p, prev_stop))
                snaps.append(_snapshot(p))
                check_against_reference(ctrl, dyn, est, board, p, prev_stop)
    # later builds leave earlier problems as they were (no shared row buffers)
    for (*_, p, _prev), snap in zip(out, snaps, strict=True):
        for a, b in zip(_snapshot(p), snap, strict=True):
            assert np.array_equal(a, b)
    return out


def check_against_reference(
    ctrl: MixingController, dyn: DynamicsState, est: EstimatedState, board: float, p: MixingProblem, prev_stop: float
) -> None:
    ref = _reference(ctrl, dyn, est, board, prev_stop)
    A, b = p.equality
    _close(A, ref["dynamics"][0], "A")
    _close(b, ref["dynamics"][1], "b")
    rows = {r.name: r for r in p.policies}
    assert [r.name for r in p.policies] == ["balance", "posture", "contact", "board"]
    for name in ("balance", "posture", "contact"):
        J, U = ref[name]
        _close(rows[name].jacobian, J, f"{name} J")
        if U is not None:
            _close(rows[name].desired, U, f"{name} U")
    if ctrl.balance.mode == "load":
        st = dyn
        a = (est_com(ctrl) - ctrl.balance.last_cop_des[:2]) * float(np.linalg.norm(st.gravity))
        a = a / float(st.com[2] - st.support_plane[0][2])
        force = st.humanoid_mass * (np.array([a[0], a[1], 0.0]) - st.gravity)
        _close(rows["balance"].desired, np.concatenate([force, np.zeros(3)]), "balance U (load)")
    if ctrl.options.solve.mode == "qp":
        G, h = foot_inequalities(
            ctrl.layout,
            ctrl.foot_cols,
            dict(dyn.sole_mat),
            ctrl.world.sole_half_size,
            torque_limits=ctrl.world.torque_limits,
        )
        _close(p.inequality[0], G, "G")
        _close(p.inequality[1], h, "h")
    else:
        assert p.inequality[0].shape == (0, ctrl.layout.n)


@pytest.mark.parametrize("task", ["stand", "seesaw"])
@pytest.mark.parametrize("adapt", [True, False])
@pytest.mark.parametrize("mode", ["qr", "qp"])
@pytest.mark.parametrize("extra", [False, True])
def test_assembly_matches_reference(worlds: dict[str, World], task: str, adapt: bool, mode: str, extra: bool) -> None:
    opts = mixing_options(
        {"solve.mode": mode, "adaptation.disable": () if adapt else tuple(ADAPTATIONS), **(EXTRA if extra else {})}
    )
    built = _problems(worlds[task], opts)
    if task == "seesaw":  # both the stop row and the free-plank row were exercised
        assert {bool(p.equality[0][-1, built[0][0].board_dof]) for *_, p, _s in built} == {True, False}


def test_reference_can_fail(worlds: dict[str, World]) -> None:
    """The comparison sees a wrong row: a balance CoP moved by 1 mm."""
    ctrl, dyn, est, board, p, prev = _problems(worlds["stand"], MixingOptions())[-1]
    ctrl.balance.last_cop_des = ctrl.balance.last_cop_des + np.array([1e-3, 0.0, 0.0])
    with pytest.raises(AssertionError, match="balance J"):
        check_against_reference(ctrl, dyn, est, board, p, prev)
