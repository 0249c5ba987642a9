"""Step responses of the base pose policy over a (Kp, Ks) grid (thesis Fig. 6.15–6.17),
and the closed-loop linear model of the base policy (§4.6).

Data first, plots apart (STYLE.md): :func:`step_response` runs one trial and returns a
:class:`StepResponse` (time series and metrics); :func:`step_grid` runs a grid;
:func:`plot_step_grid` / :func:`plot_ks_sweep` draw them; :func:`closed_loop_modes`
linearizes the closed loop ``q̈ = f(q, q̇, P_b(q, q̇, a))`` by centred finite differences
of the continuous-time KKT dynamics in the constraint manifold's tangent coordinates.

Command line (writes JSON and PNGs)::

    python -m ipcontrol.experiments.step_response --out docs/figures
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ipcontrol.dynamics import DynamicsModel, project_position, project_velocity
from ipcontrol.experiments.io import save_figure
from ipcontrol.experiments.trial import run_trial
from ipcontrol.options import from_dict
from ipcontrol.policies.base_pose.policy import BasePolicyOptions, BasePosePolicy
from ipcontrol.sim import TrialConfig
from ipcontrol.sim.config import SignalNoise
from ipcontrol.world.world import World
from ipcontrol.world.worlds import PhysicsOptions, world_xml

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of merit (pose displacement along the action axis).

    Attributes:
        amplitude: commanded step [action units].
        overshoot: (peak − amplitude) / amplitude (≥ 0 reported as is; negative: none).
        rise_time_s: 10 % → 90 % of the step [s] (NaN if never reached).
        settling_time_s: from the step until the displacement stays within 5 % of the
            amplitude of its final value [s] (NaN if it never settles).
        final_error: |final displacement − amplitude| / amplitude.
        oscillation_hz: frequency of the displacement's oscillation about its final
            value after the step, from the spacing of its zero crossings [Hz] (0: fewer than
            two crossings, i.e. no oscillation).
        high_frequency_rms: RMS of the joint velocities' content above 5 Hz after the
            step [rad/s] (summed over joints).
        balanced: the trial ran to the end without a failure.
    """

    amplitude: float
    overshoot: float
    rise_time_s: float
    settling_time_s: float
    final_error: float
    oscillation_hz: float
    high_frequency_rms: float
    balanced: bool


@dataclass(frozen=True)
class StepResponse:
    """One step-response trial.

    Attributes:
        Kp, Ks: the gain knobs.
        task, plant, board_locked: the world.
        time: [s]; command, displacement: action units (pose projected on the action axis).
        metrics: :class:`StepMetrics`.
    """

    Kp: float
    Ks: float
    task: str
    plant: str
    board_locked: bool
    time: FloatArray = field(repr=False)
    command: FloatArray = field(repr=False)
    displacement: FloatArray = field(repr=False)
    metrics: StepMetrics

    def to_dict(self, every: int = 5) -> dict[str, Any]:
        """JSON-friendly (time series decimated by ``every``)."""
        return {
            "Kp": self.Kp,
            "Ks": self.Ks,
            "task": self.task,
            "plant": self.plant,
            "board_locked": self.board_locked,
            "metrics": asdict(self.metrics),
            "time": self.time[::every].round(4).tolist(),
            "command": self.command[::every].round(6).tolist(),
            "displacement": self.displacement[::every].round(6).tolist(),
        }


def step_metrics(
    time: FloatArray,
    displacement: FloatArray,
    joint_vel: FloatArray,
    step_time: float,
    amplitude: float,
    balanced: bool,
) -> StepMetrics:
    """Compute :class:`StepMetrics` from a recorded step (see its attributes)."""
    after = time >= step_time
    t, p = time[after] - step_time, displacement[after]
    A = amplitude
    peak = float(np.max(p * np.sign(A)) * np.sign(A))
    overshoot = (peak - A) / A

    def first(level: float) -> float:
        idx = np.flatnonzero(p * np.sign(A) >= level * abs(A))
        return float(t[idx[0]]) if idx.size else float("nan")

    rise = first(0.9) - first(0.1)
    outside = np.flatnonzero(np.abs(p - A) > 0.05 * abs(A))
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] >= len(t) - 1:
        settle = float("nan")
    else:
        settle = float(t[outside[-1] + 1])
    final = float(abs(p[-1] - A) / abs(A))
    # oscillation about the final value (mean of the last 10 %): mean spacing of the
    # zero crossings (two per period); 0 when it crosses fewer than twice
    x = p - float(np.mean(p[-max(1, len(p) // 10) :]))
    crossings = t[1:][np.signbit(x[1:]) != np.signbit(x[:-1])]
    osc = float(1.0 / (2.0 * np.mean(np.diff(crossings)))) if crossings.size >= 2 else 0.0
    # high-frequency content of the joint motion after the step (> 5 Hz), the
    # signature of the thesis's unstable pose loop
    v = joint_vel[after] - joint_vel[after].mean(axis=0)
    dt = float(np.median(np.diff(time)))
    spec = np.fft.rfft(v, axis=0)
    freqs = np.fft.rfftfreq(v.shape[0], dt)
    spec[freqs < 5.0] = 0.0
    hf = np.fft.irfft(spec, n=v.shape[0], axis=0)
    hf_rms = float(np.sqrt(np.mean(np.sum(hf**2, axis=1))))
    return StepMetrics(A, float(overshoot), rise, settle, final, osc, hf_rms, balanced)


def step_response(
    Kp: float = 10.0,
    Ks: float = 1.0,
    amplitude: float = 0.05,
    step_time_s: float = 0.2,
    duration_s: float = 2.0,
    task: str = "bongo",
    plant: str = "ideal",
    board_locked: bool = True,
    realistic_sensors: bool = False,
    seed: int = 0,
    extra_options: dict[str, Any] | None = None,
    delays_ms: dict[str, float] | None = None,
) -> StepResponse:
    """Simulate a step of the board-tilt pose command and measure the response.

    The controller is the ``base`` policy alone with ``action_basis="board_tilt"``;
    by default the controller sees the true state (``estimator="truth"``, no sensor
    noise) so the response is the policy's own.  ``delays_ms`` adds transport delays
    per signal group (e.g. ``{"joint_vel": 20}``, thesis Fig. 6.20) to the sensors
    (realistic or perfect)."""
    opts: dict[str, Any] = {
        "gains": {"Kp": Kp, "Ks": Ks},
        "command": {"action_basis": "board_tilt", "action": [0.0], "step": [amplitude], "step_time_s": step_time_s},
    }
    for group, values in (extra_options or {}).items():  # nested option groups, merged per group
        opts[group] = {**opts[group], **values} if isinstance(values, dict) and group in opts else values
    config = TrialConfig(
        task=task,
        plant=plant,
        controller="base",
        duration_s=duration_s,
        seed=seed,
        physics=PhysicsOptions(board_locked=board_locked),
        estimator="sensors" if realistic_sensors else "truth",
        controller_options=opts,
    )
    if not realistic_sensors:
        config = config.replace(signals={})
    if delays_ms:
        signals = dict(config.signals)
        for name, ms in delays_ms.items():
            signals[name] = replace(signals.get(name, SignalNoise()), delay_ms=float(ms))
        config = config.replace(signals=signals)
    result = run_trial(config)
    tr = result.trace
    world = World(world_xml(task, plant, config.physics, robot=config.robot))
    vel = np.column_stack([tr[f"v.{j}"] for j in world.actuated_joints])
    time = np.asarray(tr["time"], dtype=float)
    disp = np.asarray(tr["ctrl.pose_displacement"], dtype=float)
    metrics = step_metrics(time, disp, vel, step_time_s, amplitude, bool(result.summary["balanced"]))
    return StepResponse(
        Kp, Ks, task, plant, board_locked, time, np.asarray(tr["ctrl.command"], dtype=float), disp, metrics
    )


def _step_job(job: tuple[float, float, dict[str, Any]]) -> StepResponse:
    kp, ks, kwargs = job
    return step_response(Kp=kp, Ks=ks, **kwargs)


def step_grid(Kp_values: list[float], Ks_values: list[float], **kwargs: Any) -> list[StepResponse]:
    """:func:`step_response` for every (Kp, Ks) pair, on the workers of
    :func:`ipcontrol.experiments.sweep_backends.map_items` (``reproduce --workers``)."""
    from ipcontrol.experiments.sweep_backends import map_items

    jobs = [(kp, ks, kwargs) for kp in Kp_values for ks in Ks_values]
    return map_items(_step_job, jobs, desc="step responses")


# ---------------------------------------------------------------------- closed-loop linear model
@dataclass(frozen=True)
class ClosedLoopModes:
    """Eigen-analysis of the base policy's closed loop at its reference.

    Attributes:
        eigenvalues: continuous-time eigenvalues [1/s] (2 n_free).
        n_unstable: eigenvalues with real part > ``tol``.
        unstable_joint_ratio: per unstable mode, |joint-angle part| / |bongo part|
            of its position eigenvector (rad per rad; bongo part = plank tilt and
            roller position / roller radius); small: the mode is a motion of the
            board with the body's joints nearly still.
        max_real_stable: largest real part among the remaining modes [1/s].
    """

    eigenvalues: NDArray[np.complex128]
    n_unstable: int
    unstable_joint_ratio: FloatArray
    max_real_stable: float


def closed_loop_modes(policy: BasePosePolicy, eps: float = 1e-6, tol: float = 1e-6) -> ClosedLoopModes:
    """Linearize ``ż = f(z)`` of the policy's closed loop at its reference pose (zero
    velocity, command 0), in coordinates ``δq = N z`` with ``N`` an orthonormal basis
    of ker Jc (positions projected back onto the constraints, velocities onto
    ``Jc v = 0``), by centred differences, and return its eigenvalues."""
    world = policy.world
    dyn = DynamicsModel(world)
    q0 = policy.q_ref
    st0 = dyn.state(q0, np.zeros(world.nv))
    _, s, vt = np.linalg.svd(st0.jc)
    rank = int(np.sum(s > 1e-9 * s[0]))
    N = vt[rank:].T
    n = N.shape[1]
    a = np.zeros(policy._command.shape)

    def accel(z: FloatArray, zd: FloatArray) -> FloatArray:
        q = q0.copy()
        mujoco.mj_integratePos(world.model, q, N @ z, 1.0)
        q = project_position(dyn, q, tol=1e-13)
        st = dyn.state(q, np.zeros(world.nv))
        v = project_velocity(st, N @ zd)
        st = dyn.state(q, v)
        tau, _, _ = policy.torques(st, a)
        return N.T @ st.forward(tau).qacc  # type: ignore[no-any-return]

    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = eps
        fp = accel(e[:n], e[n:])
        fm = accel(-e[:n], -e[n:])
        A[n:, i] = (fp - fm) / (2 * eps)
    lam, vec = np.linalg.eig(A)
    unstable = np.flatnonzero(lam.real > tol)
    m = world.model
    bongo_idx: list[int] = []
    scale: list[float] = []
    for name, sc in (("board_tilt", 1.0), ("roller_x", 1.0 / world.props.roller_radius)):
        jid = mujoco_joint(m, name)
        if jid >= 0:
            bongo_idx.append(int(m.jnt_dofadr[jid]))
            scale.append(sc)
    ratios = []
    for k in unstable:
        dq = N @ vec[:n, k]
        joints = np.linalg.norm(dq[world.actuated_dofs])
        bongo = np.linalg.norm(dq[bongo_idx] * np.array(scale)) if bongo_idx else 0.0
        ratios.append(float(joints / bongo) if bongo > 0 else float("inf"))
    rest = np.setdiff1d(np.arange(2 * n), unstable)
    return ClosedLoopModes(lam, int(unstable.size), np.array(ratios), float(np.max(lam.real[rest])))


def mujoco_joint(model: Any, name: str) -> int:
    """Joint id by name, −1 if absent."""
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name))


def closed_loop_policy(board_locked: bool, **options: Any) -> BasePosePolicy:
    """A base policy on the ideal bongo world (board free or locked), for :func:`closed_loop_modes`."""
    world = World(world_xml("bongo", "ideal", PhysicsOptions(board_locked=board_locked)))
    return BasePosePolicy(world, from_dict(BasePolicyOptions, options))


# ---------------------------------------------------------------------- plots
def plot_step_grid(responses: list[StepResponse], path: str | Path) -> Path:
    """Displacement vs time, one line per (Kp, Ks) (thesis Fig. 6.15)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kps = sorted({r.Kp for r in responses})
    fig, axes = plt.subplots(1, len(kps), figsize=(4.2 * len(kps), 3.4), sharey=True, squeeze=False)
    for ax, kp in zip(axes[0], kps, strict=True):
        for r in (r for r in responses if r.Kp == kp):
            ax.plot(r.time, r.displacement, label=f"Ks={r.Ks:g}")
        ax.plot(responses[0].time, responses[0].command, "k--", lw=0.8, label="command")
        ax.set_title(f"Kp = {kp:g}")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("pose displacement along board_tilt [rad]")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_ks_sweep(responses: list[StepResponse], path: str | Path) -> Path:
    """Command and displacement for the Ks sweep at one Kp (thesis Figs. 6.16–6.17)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(9, 5.5), sharex=True, sharey=True)
    for ax, r in zip(axes.ravel(), responses, strict=False):
        ax.plot(r.time, r.command, "k--", lw=0.8, label="command")
        ax.plot(r.time, r.displacement, label="displacement")
        m = r.metrics
        ax.set_title(
            f"Kp={r.Kp:g}, Ks={r.Ks:g}: overshoot {100 * max(m.overshoot, 0):.1f} %, "
            f"settle {m.settling_time_s:.2f} s, osc {m.oscillation_hz:.1f} Hz",
            fontsize=8,
        )
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("board_tilt action [rad]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Base-policy step responses over a (Kp, Ks) grid (thesis Fig. 6.15-6.17)"
    )
    parser.add_argument("--out", default="docs/figures", help="folder for base_*.png and base_step_grid.json")
    parser.add_argument("--kp", type=float, nargs="+", default=[5.0, 10.0, 20.0])
    parser.add_argument("--ks", type=float, nargs="+", default=[0.5, 0.67, 0.83, 1.0])
    parser.add_argument("--duration", type=float, default=2.0)
    args = parser.parse_args(argv)
    out = Path(args.out)
    grid = step_grid(args.kp, args.ks, duration_s=args.duration)
    plot_step_grid(grid, out / "base_step_grid.png")
    sweep = [r for r in grid if r.Kp == 10.0]
    if sweep:
        plot_ks_sweep(sweep, out / "base_ks_sweep.png")
    free = closed_loop_modes(closed_loop_policy(board_locked=False))
    locked = closed_loop_modes(closed_loop_policy(board_locked=True))
    summary = {
        "responses": [r.to_dict() for r in grid],
        "closed_loop": {
            name: {
                "n_unstable": cl.n_unstable,
                "unstable_eigenvalues": [[float(z.real), float(z.imag)] for z in cl.eigenvalues if z.real > 1e-6],
                "unstable_joint_ratio": cl.unstable_joint_ratio.tolist(),
                "max_real_stable": cl.max_real_stable,
            }
            for name, cl in (("board_free", free), ("board_locked", locked))
        },
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "base_step_grid.json").write_text(json.dumps(summary, indent=1))
    for r in grid:
        m = r.metrics
        print(
            f"Kp={r.Kp:5g} Ks={r.Ks:4g}  overshoot={100 * m.overshoot:6.1f}%  rise={m.rise_time_s:.3f}s  "
            f"settle={m.settling_time_s:.3f}s  osc={m.oscillation_hz:.2f}Hz  hf_rms={m.high_frequency_rms:.4f}rad/s  "
            f"balanced={m.balanced}"
        )
    for name, cl in (("board free", free), ("board locked", locked)):
        print(
            f"{name}: {cl.n_unstable} unstable, joint/bongo ratio {cl.unstable_joint_ratio}, max Re(stable) {cl.max_real_stable:.3g}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
