"""The sub-policies of the mixing controller (thesis §4.4): lumped-mass balance
(§4.4.1), static contact load (§4.4.3) and the plank's motion; the body posture PD
(§4.4.2) is in :mod:`ipcontrol.policies.mixing.posture`.

Each is a small object with a ``name``, a ``weight`` and ``rows(tick)`` returning
:class:`~ipcontrol.policies.mixing.problem.ActionRows` over x = [q̈, λ, τ].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsState
from ipcontrol.errors import InvalidChoice, InvalidValue
from ipcontrol.policies.mixing.problem import ActionRows, Layout
from ipcontrol.world.world import World

FloatArray = NDArray[np.float64]

SIDES = ("left", "right")


def check_weight(name: str, weight: float) -> float:
    """A sub-policy weight must be a finite number >= 0 (0 switches it off)."""
    if isinstance(weight, bool) or not isinstance(weight, int | float) or not math.isfinite(weight) or weight < 0:
        raise InvalidValue(f"weight of sub-policy {name!r} must be a finite number >= 0, got {weight!r}")
    return float(weight)


def check_gain(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise InvalidValue(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass
class MixingTick:
    """What the sub-policies see in one tick.

    Attributes:
        state: the (adapted) dynamics state.
        layout: block sizes of x.
        foot_cols: each foot's six columns within λ.
        com_xy: the CoM estimate the balance policy uses (adapted), world [m].
        com_vel_xy: its velocity [m/s].
        com_height: CoM height above the support plane [m].
        board_angle: plank tilt [rad] (0 without a plank).
        time: [s].
        joint_pos, joint_vel: actuated joint angles [rad] and rates [rad/s].
        board_rate: plank tilt rate [rad/s] (0 without a plank).
        board_side: -1 / +1 while the plank rests on its left / right end stop, 0 while
            it is free (or without a plank).
        board_held: the plank is held by an outside agent (a hand): it does not answer
            the CoP, so the balance policy's pivot rules are off (plain LIPM CoP).
        support_plane: the state's support plane, computed once per tick by the
            builder (None: read from ``state``; see :meth:`plane`).
    """

    state: DynamicsState
    layout: Layout
    foot_cols: dict[str, slice]
    com_xy: FloatArray
    com_vel_xy: FloatArray
    com_height: float
    board_angle: float
    time: float
    joint_pos: FloatArray
    joint_vel: FloatArray
    notes: dict[str, float] = field(default_factory=dict)
    board_rate: float = 0.0
    board_side: int = 0
    support_plane: tuple[FloatArray, FloatArray] | None = None
    board_held: bool = False

    def plane(self) -> tuple[FloatArray, FloatArray]:
        """The support plane (point, unit normal): ``support_plane`` when the builder
        passed it (computed once per tick), else the state's."""
        return self.support_plane if self.support_plane is not None else self.state.support_plane


def _plane_tangents(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Tangents of the support plane: t_y along world y (the plank's hinge axis) and
    t_x = t_y × n (≈ world x)."""
    ty = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
    ty /= np.linalg.norm(ty)
    n = normal
    tx = np.array([ty[1] * n[2] - ty[2] * n[1], ty[2] * n[0] - ty[0] * n[2], ty[0] * n[1] - ty[1] * n[0]])
    return tx, ty


def _plane_tangent_rows(normal: FloatArray) -> FloatArray:
    """[t_x; t_y] of :func:`_plane_tangents` as a 2 x 3 array, in scalar arithmetic
    (the same values to rounding; a few numpy calls fewer per tick)."""
    n0, n1, n2 = normal.tolist()
    y0, y1, y2 = -n1 * n0, 1.0 - n1 * n1, -n1 * n2
    s = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / s, y1 / s, y2 / s
    return np.array([[y1 * n2 - y2 * n1, y2 * n0 - y0 * n2, y0 * n1 - y1 * n0], [y0, y1, y2]])


def _sign(x: float) -> int:
    """``int(np.sign(x))`` for a float (0 for NaN)."""
    return (x > 0) - (x < 0)


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


_EYE3 = np.eye(3)


def wrench_about(tick: MixingTick, point: FloatArray) -> FloatArray:
    """Rows (6 x n): the total foot force and its moment about ``point`` from x's λ."""
    J = np.zeros((6, tick.layout.n))
    for side in SIDES:
        c = tick.layout.nv + tick.foot_cols[side].start
        J[:3, c : c + 3] = _EYE3
        J[3:, c : c + 3] = _skew(tick.state.sole_pos[side] - point)
        J[3:, c + 3 : c + 6] = _EYE3
    return J


def moment_rows_about(tick: MixingTick, point: FloatArray, directions: FloatArray) -> FloatArray:
    """Rows (k x n): the components along ``directions`` (k x 3) of the total foot
    moment about ``point`` -- ``directions @ wrench_about(tick, point)[3:]`` without
    forming the 6 x n wrench rows (one skew product per foot)."""
    J = np.zeros((len(directions), tick.layout.n))
    dirs = directions.tolist()
    q0, q1, q2 = point.tolist()
    for side in SIDES:
        c = tick.layout.nv + tick.foot_cols[side].start
        s0, s1, s2 = tick.state.sole_pos[side].tolist()
        r0, r1, r2 = s0 - q0, s1 - q1, s2 - q2
        # d @ skew(r) = d × r
        J[:, c : c + 3] = [[d1 * r2 - d2 * r1, d2 * r0 - d0 * r2, d0 * r1 - d1 * r0] for d0, d1, d2 in dirs]
        J[:, c + 3 : c + 6] = directions
    return J


@dataclass
class LumpedMassBalance:
    """Lumped-mass balance (§4.4.1): a linear policy on the CoM state producing a
    desired CoP (``mode="cop"``) or a desired total CoM load (``mode="load"``),
    kept inside the support region.

    Desired CoM acceleration ``a = -kp (c - c_des) - kd ċ`` (horizontal); the CoP
    of the linear inverted pendulum that produces it, ``p = c - (h/g) a``, clipped
    into the support polygon's bounding box shrunk by ``support_margin``.

    ``cop``: U_err = the total foot moment about the desired CoP, its two
    components tangent to the support plane [N·m] (eq. in §4.4.1).
    ``load``: U_err = [Σf - m(a - g); Σ m + (p_i - c) × f_i] [N, N·m].

    On the seesaw (``plank_gain`` > 0) the lateral (x) CoP is planned relative to the
    plank's pivot, because the plank's angular acceleration is set by it: a robot of
    weight W whose CoP lies p from the pivot gives the plank (effective inertia I)
    ``θ̈ = W p / I`` (≈ 1400 rad/s² per metre here).  Two rules follow (the reduced
    lumped-mass seesaw model of Fig. 4.2):

    * while the plank rests on an end stop and the desired CoM is on that stop's side
      of the pivot, the CoP is kept at least ``pivot_margin`` on that side, so that
      the stop stays loaded (the support region of a plank on its stop is the part of
      the soles on the stop's side);
    * while the plank is off its stops, the CoP is moved by ``-plank_gain ·
      plank_damping · θ̇`` (``plank_gain`` = I / W [m·s²/rad]), a plank-rate damping
      that bounds the plank's speed while the CoM crosses the pivot (a millimetre of
      CoP per 0.1 rad/s; the CoM barely notices), but kept at least
      ``transit_margin`` on the side of the pivot the desired CoM is on: once the
      plank has left its stop it is carried over to the other one instead of being
      rocked back (the LIPM CoP that accelerates the CoM towards its target lies
      behind the CoM, i.e. back across the pivot while the CoM is near it -- the
      rocking the thesis saw on the hardware, §6.1.2).

    Args:
        weight: w >= 0.
        mode: ``cop`` or ``load``.
        kp, kd: [1/s²], [1/s].
        support_margin: [m].
        target: the desired CoM (horizontal) as a function of the tick.
        plank_gain: I / W of the seesaw plank [m·s²/rad] (0: no plank).
        plank_damping: [1/s], see above.
        pivot_x: the pivot's world x [m].
        pivot_margin, transit_margin: [m], see above.
        capture_gain, capture_margin: on a stop, the CoP is also kept so that the
            CoM's capture point stays ``capture_margin`` [m] on the stop's side of the
            pivot rule's edge, approached no faster than ``capture_gain`` [-] times
            ω times its distance (0: off).
    """

    weight: float = 100.0
    mode: str = "cop"
    kp: float = 20.0
    kd: float = 8.0
    support_margin: float = 0.02
    target: Callable[[MixingTick], FloatArray] | None = None
    plank_gain: float = 0.0
    plank_damping: float = 0.0
    pivot_x: float = 0.0
    pivot_margin: float = 0.005
    transit_margin: float = 0.002
    transit_kp: float = 0.0
    transit_kd: float = 0.0
    transit_overshoot: float = 0.02
    transit_cop_max: float = 0.01
    plank_limit: float = 0.1745
    land_blend: float = 0.0
    land_blend_min_free: float = 0.0
    land_rate: float = 0.0
    land_zone: float = 0.03
    capture_gain: float = 0.0
    capture_margin: float = 0.01
    orientation_scale: float = 0.0
    orientation_kp: float = 100.0
    orientation_kd: float = 20.0
    orientation_ref: FloatArray | None = None
    root_dof: int = -1
    root_qadr: int = -1
    name: str = "balance"
    last_cop_des: FloatArray = field(default_factory=lambda: np.zeros(3))
    last_com_des: FloatArray = field(default_factory=lambda: np.zeros(2))
    last_pivot_rule: int = 0
    _free_cop: float | None = None
    _landed_at: float | None = None
    _free_since: float | None = None
    _blend_before: tuple[float | None, float | None] | None = None

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.mode not in ("cop", "load"):
            raise InvalidChoice("lumped-mass balance mode", self.mode, ("cop", "load"))
        check_gain("balance kp", self.kp)
        check_gain("balance kd", self.kd)
        check_gain("balance support_margin", self.support_margin)
        check_gain("balance plank_gain", self.plank_gain)
        check_gain("balance plank_damping", self.plank_damping)
        check_gain("balance pivot_margin", self.pivot_margin)
        check_gain("balance transit_margin", self.transit_margin)

    def rows(self, tick: MixingTick) -> ActionRows:
        st = tick.state
        g0, g1, g2 = st.gravity.tolist()
        g = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        c_des = self.target(tick) if self.target is not None else tick.com_xy
        self.last_com_des = np.array(c_des, dtype=float)
        # a = -kp (c - c_des) - kd ċ and the LIPM CoP c - (h/g) a, in Python floats (the
        # same IEEE arithmetic as numpy's on these 2-vectors, without its per-call cost)
        (cx, cy), (dx, dy), (vx, vy) = tick.com_xy.tolist(), self.last_com_des.tolist(), tick.com_vel_xy.tolist()
        kp, kd, hg = self.kp, self.kd, tick.com_height / g
        a0, a1 = -kp * (cx - dx) - kd * vx, -kp * (cy - dy) - kd * vy
        # the planning below in Python floats (the same IEEE arithmetic as on numpy
        # scalars and 2-vectors, without their per-operation cost)
        cop0, cop1 = cx - hg * a0, cy - hg * a1
        corners = st.support_corners[:, :2]  # the box of the support polygon = the box of its corners
        (m0, m1), (x0, x1) = corners.min(axis=0).tolist(), corners.max(axis=0).tolist()
        sm = self.support_margin
        lo0, lo1 = m0 + sm, m1 + sm
        hi0, hi1 = max(x0 - sm, lo0), max(x1 - sm, lo1)
        self.last_pivot_rule = 0
        px = self.pivot_x
        if self.plank_gain > 0 and not tick.board_held:
            side = tick.board_side
            if side != 0 and side * (dx - px) > 0:
                # resting on the stop the desired CoM is on: keep the stop loaded
                edge = px + side * self.pivot_margin
                if side > 0:
                    lo0 = max(lo0, min(edge, hi0))
                else:
                    hi0 = min(hi0, max(edge, lo0))
                self.last_pivot_rule = side
                if self.capture_gain > 0:
                    # keep the capture point ξ = c + ċ/ω on the stop's side of the edge
                    # (by capture_margin): the CoP is never so far from ξ that ξ reaches
                    # it, d(dist)/dt ≥ -capture_gain·ω·dist, since beyond it no CoP the
                    # rule allows stops the CoM before it tips the plank
                    omega = math.sqrt(g / max(tick.com_height, 1e-6))
                    xi = cx + vx / omega
                    dist = side * (xi - (edge + side * self.capture_margin))
                    if side * (cop0 - xi) > self.capture_gain * dist:
                        cop0 = xi + side * self.capture_gain * dist
            elif side == 0:
                target = _sign(dx - px)
                rate = tick.board_rate
                if self.transit_kp > 0 and target:
                    # carry the plank to the target stop: the CoP that gives it a PD
                    # acceleration towards a point just past the stop (the CoM is left
                    # to drift; it cannot be steered without turning the plank)
                    goal = target * (self.plank_limit + self.transit_overshoot)
                    acc = self.transit_kp * (goal - tick.board_angle) - self.transit_kd * rate
                    to_go = target * (target * self.plank_limit - tick.board_angle)
                    if self.land_rate > 0 and to_go < self.land_zone:
                        # the last land_zone rad: come down on the stop at land_rate
                        acc = -self.transit_kd * (rate - target * self.land_rate)
                    # within transit_cop_max of the pivot, widened to reach the CoM (a CoM
                    # far from the pivot is not left to fall for the plank's sake)
                    cop0 = min(
                        max(px + self.plank_gain * acc, min(px - self.transit_cop_max, cx)),
                        max(px + self.transit_cop_max, cx),
                    )
                    self.last_pivot_rule = 3 * target
                else:
                    cop0 -= self.plank_gain * self.plank_damping * rate
                # the stop the plank is heading for (it may be pushed to the other one)
                heading = _sign(rate) if abs(rate) > 0.02 else target
                to_go = heading * (heading * self.plank_limit - tick.board_angle) if heading else math.inf
                landing = self.land_rate > 0 and to_go < self.land_zone
                if landing and self.transit_kp <= 0:
                    # the last land_zone rad: come down on the stop at land_rate
                    acc = -max(self.transit_kd, 16.0) * (rate - heading * self.land_rate)
                    cop0 = px + min(max(self.plank_gain * acc, -self.transit_cop_max), self.transit_cop_max)
                    self.last_pivot_rule = 4 * heading
                elif target and self.transit_kp <= 0:
                    # the plank is on its way to the stop the desired CoM is over: keep
                    # it going (no CoP back across the pivot, which would rock it back)
                    edge = px + target * self.transit_margin
                    if target > 0:
                        lo0 = max(lo0, min(edge, hi0))
                    else:
                        hi0 = min(hi0, max(edge, lo0))
                    self.last_pivot_rule = 2 * target
        # clipped into the box (np.clip: minimum(maximum(cop, lo), hi))
        cop0, cop1 = min(max(cop0, lo0), hi0), min(max(cop1, lo1), hi1)
        if self.plank_gain > 0 and self.land_blend > 0:
            # after the plank lands on a stop, hand the lateral CoP back from the transit
            # plan to the CoM policy over land_blend seconds (no step in the load split)
            if tick.board_side == 0:
                if self._free_since is None:
                    # the hand-back under way when the plank left (kept if this is a blip)
                    self._free_since = tick.time
                    self._blend_before = (self._free_cop, self._landed_at) if self._landed_at is not None else None
                self._free_cop = cop0
                self._landed_at = None
            elif self._free_cop is not None:
                if self._landed_at is None:
                    self._landed_at = tick.time
                    free_s = tick.time - self._free_since if self._free_since is not None else math.inf
                    if free_s < self.land_blend_min_free:
                        # a blip off the stop, not a flight: no new hand-back (the one under
                        # way, if any, goes on)
                        self._free_cop, self._landed_at = self._blend_before or (None, None)
                self._free_since = None
            if self._free_cop is not None and self._landed_at is not None:
                beta = (tick.time - self._landed_at) / self.land_blend
                if beta >= 1.0:
                    self._free_cop = None
                else:
                    cop0 = min(max((1 - beta) * self._free_cop + beta * cop0, lo0), hi0)
        cop = np.array([cop0, cop1])
        o, n = tick.plane()
        # the CoP point on the support plane (in Python floats: the same IEEE arithmetic
        # as on numpy scalars, without their per-operation overhead)
        o0, o1, o2 = o.tolist()
        n0, n1, n2 = n.tolist()
        p0, p1 = float(cop[0]), float(cop[1])
        z = o2 - (n0 * (p0 - o0) + n1 * (p1 - o1)) / n2
        point = np.array([p0, p1, z])
        self.last_cop_des = point
        if self.mode == "cop":
            J = moment_rows_about(tick, point, _plane_tangent_rows(n))
            U = np.zeros(2)
        else:
            a = (tick.com_xy - cop) * g / tick.com_height  # the acceleration the clipped CoP gives
            com3 = np.array([tick.com_xy[0], tick.com_xy[1], st.com[2]])
            J = wrench_about(tick, com3)
            m = st.humanoid_mass
            force = m * (np.array([a[0], a[1], 0.0]) - st.gravity)
            U = np.concatenate([force, np.zeros(3)])
        if self.orientation_scale > 0 and self.root_dof >= 0 and self.orientation_ref is not None:
            # the key body's orientation (§4.4.1's θ; the pelvis, whose angular
            # acceleration in its own frame is q̈ of the free joint's last three dofs)
            qa = self.root_qadr
            err = np.zeros(3)
            mujoco.mju_subQuat(err, self.orientation_ref, np.asarray(st.qpos[qa + 3 : qa + 7], dtype=float))
            pelvis_rate = np.asarray(st.qvel[self.root_dof + 3 : self.root_dof + 6], dtype=float)
            Jo = np.zeros((3, tick.layout.n))
            Jo[:, tick.layout.qacc.start + self.root_dof + 3 : tick.layout.qacc.start + self.root_dof + 6] = np.eye(3)
            uo = self.orientation_kp * err - self.orientation_kd * pelvis_rate
            J = np.vstack([J, self.orientation_scale * Jo])
            U = np.concatenate([U, self.orientation_scale * uo])
        return ActionRows(self.name, J, U, self.weight, "N·m" if self.mode == "cop" else "N, N·m", False)


CONTACT_SHARES: tuple[str, ...] = ("none", "load")
"""How the static contact load policy shares the feet's loads (:class:`StaticContactLoad`)."""


@dataclass
class StaticContactLoad:
    """Static contact load (§4.4.3): each foot's moment about a sole axis equal to
    a constant (``mode="each"``: U_err = [G m_l - c; G m_r - c]), or the difference
    of the two constant (``mode="difference"``: U_err = G(m_l - m_r) - c) [N·m].
    The seesaw used zero moment about the soles' x axes (forward).

    With ``share="load"``, ``cop`` (a function returning the balance policy's desired
    CoP of this tick, world [m]) and ``loads`` (one returning the feet's normal forces
    n_l, n_r of the last solve [N]) the rows also decide how the feet share what the
    balance and dynamics rows ask of them in total, in proportion to their loads:

    * each foot's moment about the desired CoP along its sole's tangent axis other
      than ``axis`` is zero, U_err = d·(m + (s − p) × f) [N·m] (the two rows sum to
      the balance row along d: each foot's CoP at the desired CoP's);
    * the feet's tangential forces have the same ratio to their loads, U_err =
      (n_r t·f_l − n_l t·f_r) / (n_l + n_r) per sole tangent t [N];
    * every per-foot row (these and ``axis``'s) is scaled by twice the other foot's
      share of the load (1 at equal loads): the lightly loaded foot's rows are held
      first, so that the residual goes to the foot whose load can carry it.

    Without them the split is left to the low-weight posture rows, and a lightly
    loaded foot can be left a moment that tips it over its sole's edge or a shear
    that slides it (§4.4.3: "the PD servo policies can produce undesirable contact
    loads, even when they have very low weights").

    Args:
        axis: sole-frame axis ``x``, ``y`` or ``z``.
        value: c [N·m].
        share: ``"none"`` or ``"load"``.
        cop, loads: see above, needed with ``share="load"``.
    """

    weight: float = 10.0
    axis: str = "x"
    mode: str = "each"
    value: float = 0.0
    name: str = "contact"
    share: str = "none"
    cop: Callable[[], FloatArray] | None = None
    loads: Callable[[], tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)
        if self.axis not in ("x", "y", "z"):
            raise InvalidChoice("contact-load axis", self.axis, ("x", "y", "z"))
        if self.mode not in ("each", "difference"):
            raise InvalidChoice("contact-load mode", self.mode, ("each", "difference"))
        if not math.isfinite(self.value):
            raise InvalidValue(f"contact-load value must be finite, got {self.value!r}")
        if self.share not in CONTACT_SHARES:
            raise InvalidChoice("contact-load share", self.share, CONTACT_SHARES)
        if self.share == "load" and (self.cop is None or self.loads is None):
            raise InvalidValue("contact-load share 'load' needs the desired CoP (cop) and the feet's loads (loads)")

    def rows(self, tick: MixingTick) -> ActionRows:
        k = "xyz".index(self.axis)
        L = tick.layout
        J = np.zeros((2, L.n))  # row i: foot SIDES[i]'s moment about its sole axis k
        for i, side in enumerate(SIDES):
            c = L.nv + tick.foot_cols[side].start + 3
            J[i, c : c + 3] = tick.state.sole_mat[side][:, k]
        if self.share == "load":
            return self._shared(tick, J)
        if self.mode == "each":
            return ActionRows(self.name, J, np.full(2, self.value), self.weight, "N·m", False)
        return ActionRows(self.name, (J[0] - J[1])[None, :], np.array([self.value]), self.weight, "N·m", False)

    def _shared(self, tick: MixingTick, J_axis: FloatArray) -> ActionRows:
        """The rows with ``share="load"`` (see the class); ``J_axis``: each foot's
        moment about its sole's ``axis``."""
        assert self.cop is not None and self.loads is not None
        L, st = tick.layout, tick.state
        n_l, n_r = (max(float(v), 0.0) for v in self.loads())
        total = n_l + n_r
        share = (n_r / total, n_l / total) if total > 0 else (0.5, 0.5)  # the *other* foot's share
        scale = (2.0 * share[0], 2.0 * share[1])
        if self.mode == "each":
            J = [scale[i] * J_axis[i] for i in range(2)]
            U = [scale[i] * self.value for i in range(2)]
        else:
            J, U = [J_axis[0] - J_axis[1]], [self.value]
        p = np.asarray(self.cop(), dtype=float)
        for k in (k for k in (0, 1) if k != "xyz".index(self.axis)):
            for i, side in enumerate(SIDES):  # its moment about the desired CoP along sole axis k
                d = st.sole_mat[side][:, k]
                c = L.nv + tick.foot_cols[side].start
                r = np.zeros(L.n)
                r[c : c + 3] = scale[i] * np.cross(d, st.sole_pos[side] - p)
                r[c + 3 : c + 6] = scale[i] * d
                J.append(r)
                U.append(0.0)
        cl = L.nv + tick.foot_cols[SIDES[0]].start
        cr = L.nv + tick.foot_cols[SIDES[1]].start
        for k in (0, 1):  # the same shear-to-load ratio along sole tangent k
            r = np.zeros(L.n)
            r[cl : cl + 3] = share[0] * st.sole_mat[SIDES[0]][:, k]
            r[cr : cr + 3] = -share[1] * st.sole_mat[SIDES[1]][:, k]
            J.append(r)
            U.append(0.0)
        return ActionRows(self.name, np.array(J), np.array(U), self.weight, "N·m, N", False)


def joint_indices(world: World, names: Sequence[str] | None) -> np.ndarray:
    """Actuated-joint indices of ``names`` (all joints for None).

    Raises:
        InvalidChoice: an unknown joint name (lists the valid ones)."""
    joints = list(world.actuated_joints)
    if names is None:
        return np.arange(len(joints))
    out = []
    for n in names:
        if n not in joints:
            raise InvalidChoice("joint", n, joints)
        out.append(joints.index(n))
    return np.array(out, dtype=int)


@dataclass
class BoardMotion:
    """Seesaw only: the plank's motion between its end stops (the plank is part of
    the reduced seesaw model, Fig. 4.2).  While the plank is off its stops it is
    light (I ≈ 0.37 kg·m²) and a centimetre of CoP offset from the pivot gives it
    ≈ 25 rad/s²; this row asks for ``θ̈ = -kp (θ - θ_target) - kd θ̇`` with the target
    the stop on the side of the estimated CoM, so the mixer moves the CoP to carry
    the plank over at a controlled rate.  U_err = q̈_board - θ̈_des [rad/s²].

    With ``cop`` (a function returning the balance policy's desired lateral CoP of
    this tick) and ``plank_gain`` = I / W the row instead asks for the plank
    acceleration that CoP gives, ``θ̈_des = (p_x - pivot) / plank_gain``: it agrees
    with the balance row, and keeps the mixer from using the free plank as one
    more degree of freedom for the low-weight posture rows (without it, the
    solution jumps when the stop row is dropped: the plank is accelerated and the
    robot pushed up to shave the posture errors)."""

    weight: float = 10.0
    kp: float = 30.0
    kd: float = 11.0
    board_dof: int = -1
    limit: float = 0.1745
    pivot_x: float = 0.0
    cop: Callable[[], float] | None = None
    plank_gain: float = 0.0
    name: str = "board"
    last_target: float = 0.0

    def __post_init__(self) -> None:
        check_weight(self.name, self.weight)

    def rows(self, tick: MixingTick) -> ActionRows:
        L = tick.layout
        J = np.zeros((1, L.n))
        if self.board_dof < 0:
            return ActionRows(self.name, J, np.zeros(1), 0.0, "rad/s²")
        side = math.copysign(1.0, float(tick.com_xy[0]) - self.pivot_x)
        target = side * self.limit
        self.last_target = target
        rate = float(tick.state.qvel[self.board_dof])
        J[0, L.qacc.start + self.board_dof] = 1.0
        if self.cop is not None and self.plank_gain > 0:
            u = (self.cop() - self.pivot_x) / self.plank_gain
        else:
            u = -self.kp * (tick.board_angle - target) - self.kd * rate
        weight = self.weight
        return ActionRows(self.name, J, np.array([u]), weight, "rad/s²", False)
