"""The paper's numerical study (Sections 4-5, Figs 8-17), as functions.

The study, step by step:

1. the set trajectory: the scenario :class:`~mecjax.trajectories.StraightLine`
   (S on a straight line at ``alpha = pi/6`` with speed (4.1), heading held
   at ``beta = -pi/4``), its pose and velocity by ``jax.jvp``;
2. inverse kinematics along it (3.31)-(3.32), (2.5)-(2.8): wheel speeds
   and accelerations (:func:`~mecjax.trajectories.wheel_motion`);
3. inverse dynamics (3.28) (or the rigid-body model's): the driving torques;
4. forward dynamics from those torques with :func:`mecjax.rollout`, from the
   set trajectory's own state at ``t = 0`` (profile (4.1) is not exactly zero
   there);
5. the errors ``e = set - simulated`` of the pose and of the velocity.

The torques reach the integrator as the function ``tau(t)`` evaluated at
the integrator's stage times (``hold="function"``, the default), or as
samples at the step times ``t_k = k dt`` held by zero-order or linear hold
(``hold="zoh"``/``"linear"``). What each choice costs, with the paper's
robot and the default scenario over 10 s (float64, measured)::

    method               dt     hold      max position error  max velocity error
    rk4                  1 ms   function  1.4e-12 m           7.7e-13 m/s
    rk4                  10 ms  function  1.4e-8 m            8.8e-9 m/s    (order 4)
    rk4                  1 ms   linear    5.1e-7 m            1.7e-7 m/s    (order 2)
    rk4                  1 ms   zoh       2.5e-4 m            3.1e-4 m/s    (order 1)
    euler                1 ms   function  4.4e-4 m            3.4e-4 m/s    (order 1)
    semi_implicit_euler  1 ms   function  2.3e-4 m            3.4e-4 m/s    (order 1)

The rigid-body model gives the same numbers (this scenario has
``beta_dot = 0``, where the two models agree). Use the function input to
verify a model; use samples with zero-order hold to mimic logged torques.

As ERRATA notes, the check runs inverse and forward dynamics of the same
model, so it verifies the integrator and the consistency of (3.28) with
(3.29), not the model against reality.

:func:`compute` does the numbers, :func:`summarize` reduces them to the
JSON summary, :func:`plot` draws Figs 8-17, and :func:`reproduce` does all
three into a folder (what ``mecjax reproduce-paper`` runs).
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import integrators, kinematics, trajectories
from .fixed_step import rollout
from .friction import DEFAULT_SLOPE
from .friction import name_of as sign_name
from .friction import resolve as resolve_sign
from .params import RobotParams, check_model
from .state import State, Trajectory

HOLDS = ("function", "linear", "zoh")

# One PNG per figure of the paper, in its order.
FIGURES = (
    "fig08_trajectory.png",
    "fig09_set_pose.png",
    "fig10_set_velocity.png",
    "fig11_wheel_speeds.png",
    "fig12_wheel_accelerations.png",
    "fig13_torques.png",
    "fig14_forward_pose.png",
    "fig15_forward_velocity.png",
    "fig16_pose_errors.png",
    "fig17_velocity_errors.png",
)

SUMMARY = "summary.json"


class Study(NamedTuple):
    """Everything the figures show; arrays have a leading time axis of ``n + 1``.

    Attributes:
        t: (n+1,) times ``k dt`` [s].
        set_pose: (n+1, 3) set ``[x_s, y_s, beta]`` [m, m, rad] (Fig 9).
        set_velocity: (n+1, 3) set ``[x_s', y_s', beta']`` [m/s, m/s, rad/s] (Fig 10).
        phi_dot: (n+1, 4) set wheel speeds [rad/s] (Fig 11).
        phi_ddot: (n+1, 4) set wheel accelerations [rad/s^2] (Fig 12).
        tau: (n+1, 4) driving torques from inverse dynamics [N m] (Fig 13).
        simulated: the forward-dynamics :class:`~mecjax.Trajectory` (Figs 14-15).
        pose_error: (n+1, 3) ``set_pose - simulated pose`` (Fig 16).
        velocity_error: (n+1, 3) ``set_velocity - simulated velocity`` (Fig 17).
        params: the robot.
        scenario: the :class:`~mecjax.trajectories.StraightLine`.
        settings: ``dict`` of model, method, hold, dt, n_steps, sign, slope.
    """

    t: jax.Array
    set_pose: jax.Array
    set_velocity: jax.Array
    phi_dot: jax.Array
    phi_ddot: jax.Array
    tau: jax.Array
    simulated: Trajectory
    pose_error: jax.Array
    velocity_error: jax.Array
    params: RobotParams
    scenario: trajectories.StraightLine
    settings: dict


def n_steps_for(duration, dt) -> int:
    """The number of steps ``duration / dt``, which must be a positive integer.

    Args:
        duration: the simulated time [s].
        dt: the time step [s].

    Returns:
        ``round(duration / dt)`` as an ``int`` (>= 1).

    Raises:
        ValueError: if ``dt`` or ``duration`` is not positive and finite, or
            ``duration`` is not a whole multiple of ``dt`` (to 1e-9 relative).
    """
    for name, value in (("dt", dt), ("duration", duration)):
        if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number of seconds, got {value!r}")
    n = round(duration / dt)
    if n < 1 or abs(n * dt - duration) > 1e-9 * duration:
        raise ValueError(f"duration ({duration} s) must be a whole multiple of dt ({dt} s)")
    return int(n)


@functools.partial(jax.jit, static_argnames=("scenario", "model", "sign"))
def _set_motion(params, t, scenario, model, sign, slope):
    """Set pose, velocity, wheel speeds, accelerations and torques at the times ``t`` (n,)."""
    tau_fn = trajectories.set_torques(params, scenario.pose, model=model, sign=sign, slope=slope)

    def at(s):
        pose, pose_dot, _ = trajectories.pose_derivatives(scenario.pose, s)
        phi_dot, phi_ddot = trajectories.wheel_motion(params, scenario.pose, s)
        return pose, pose_dot, phi_dot, phi_ddot, tau_fn(s)

    return jax.vmap(at)(t)


def compute(
    params: RobotParams | None = None,
    scenario: trajectories.StraightLine | None = None,
    *,
    model: str = "paper",
    method: str = "rk4",
    hold: str = "function",
    dt=1e-3,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    dtype=None,
) -> Study:
    """Run the study: set trajectory, inverse kinematics and dynamics, forward dynamics, errors.

    Args:
        params: robot (default :meth:`RobotParams.paper`).
        scenario: set trajectory (default ``StraightLine()``: the paper's
            directions with our profile constants, ``T = 10 s``).
        model: ``"paper"`` (3.28)/(3.29) or ``"rigid"``; the same model does
            the inverse and the forward dynamics.
        method: integrator, ``"rk4"``, ``"semi_implicit_euler"`` or ``"euler"``.
        hold: ``"function"`` (``tau(t)`` at the stage times), ``"linear"`` or
            ``"zoh"`` (samples ``tau(k dt)`` with that hold).
        dt: step [s]; ``scenario.T`` must be a whole multiple of it.
        sign, slope: friction sign, ``"smooth"`` (4.2) with ``slope`` [s/rad],
            or ``"exact"``, or a sign law (``friction.SmoothSign(slope)``,
            ``friction.ExactSign()``, your own :class:`~mecjax.friction.AbstractSign`).
        dtype: float dtype of the computation (default: JAX's default float,
            float64 when x64 is enabled).

    Returns:
        A :class:`Study`.
    """
    params = RobotParams.paper() if params is None else params
    scenario = trajectories.StraightLine() if scenario is None else scenario
    check_model(model)
    integrators.get(method)
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    sign, slope = resolve_sign(sign, slope)
    n = n_steps_for(scenario.T, dt)
    dtype = jnp.zeros(()).dtype if dtype is None else jnp.dtype(dtype)
    params = params.astype(dtype)

    tau_fn = trajectories.set_torques(params, scenario.pose, model=model, sign=sign, slope=slope)
    pose0, v0, _ = trajectories.pose_derivatives(scenario.pose, jnp.zeros((), dtype))
    state0 = State.from_world(params, pose0, v0)
    dt_ = jnp.asarray(dt, dtype)
    # The set motion at the rollout's sample times ``k dt``, as rollout computes them.
    t = jnp.arange(n + 1, dtype=dtype) * dt_
    set_pose, set_velocity, phi_dot, phi_ddot, tau = _set_motion(params, t, scenario, model, sign, slope)
    if hold == "function":
        sim = rollout(params, state0, tau_fn, dt_, model=model, method=method, n_steps=n, sign=sign, slope=slope)
    else:  # samples at the step times: N + 1 for linear hold (N steps), N for zero-order hold
        samples = tau if hold == "linear" else tau[:-1]
        sim = rollout(params, state0, samples, dt_, model=model, method=method, hold=hold, sign=sign, slope=slope)
    settings = dict(
        model=model, method=method, hold=hold, dt=float(dt), n_steps=n, sign=sign_name(sign), slope=float(slope),
        dtype=str(jnp.dtype(dtype)),
    )
    return Study(
        t=sim.t,
        set_pose=set_pose,
        set_velocity=set_velocity,
        phi_dot=phi_dot,
        phi_ddot=phi_ddot,
        tau=tau,
        simulated=sim,
        pose_error=set_pose - sim.pose,
        velocity_error=set_velocity - sim.v_world(),
        params=params,
        scenario=scenario,
        settings=settings,
    )


def summarize(study: Study) -> dict:
    """The JSON summary of a study.

    Args:
        study: the :class:`Study` of a reproduction run.

    Returns:
        dict of plain floats, lists, strings and nested dicts (JSON-friendly),
        keys below.

    Keys (all plain floats/lists):
        ``max_position_error_m``: max over time of ``|(e_x, e_y)|`` [m];
        ``max_angle_error_rad``: max ``|e_beta|`` [rad];
        ``max_velocity_error_m_s``: max ``|(e_x', e_y')|`` [m/s];
        ``max_angular_velocity_error_rad_s``: max ``|e_beta'|`` [rad/s];
        ``final_position_error_m``: ``|(e_x, e_y)|`` at the end [m];
        ``peak_torques_Nm``: (4,) max ``|tau_i|`` per wheel [N m];
        ``peak_wheel_speeds_rad_s``: (4,) max ``|phi_dot_i|`` [rad/s];
        ``max_slip_residual_rad_s``: max ``|n . phi_dot / 4|`` of the simulated
        wheel speeds (0 when they satisfy no slip);
        ``distance_m``: path length of the set trajectory [m];
        plus the settings, the scenario and the robot parameters.
    """
    e = np.asarray(study.pose_error)
    ev = np.asarray(study.velocity_error)
    sim = study.simulated
    slip = np.asarray(jax.vmap(kinematics.slip_residual)(sim.phi_dot))
    sc = study.scenario
    return dict(
        max_position_error_m=float(np.max(np.hypot(e[:, 0], e[:, 1]))),
        max_angle_error_rad=float(np.max(np.abs(e[:, 2]))),
        max_velocity_error_m_s=float(np.max(np.hypot(ev[:, 0], ev[:, 1]))),
        max_angular_velocity_error_rad_s=float(np.max(np.abs(ev[:, 2]))),
        final_position_error_m=float(np.hypot(e[-1, 0], e[-1, 1])),
        peak_torques_Nm=[float(v) for v in np.max(np.abs(np.asarray(study.tau)), axis=0)],
        peak_wheel_speeds_rad_s=[float(v) for v in np.max(np.abs(np.asarray(study.phi_dot)), axis=0)],
        max_slip_residual_rad_s=float(np.max(np.abs(slip))),
        distance_m=float(np.hypot(*np.asarray(study.set_pose)[-1, :2])),
        **study.settings,
        duration=float(sc.T),
        scenario=dict(alpha=sc.alpha, beta0=sc.beta0, v_ust=sc.v_ust, c=sc.c, t_r=sc.t_r, t_h=sc.t_h, T=sc.T),
        params={k: float(v) for k, v in study.params.to_dict().items()},
        error_convention="set minus simulated",
    )


def plot(study: Study, out_dir, outline_every=1.0) -> list[str]:
    """Draw Figs 8-17 of the paper as PNG files in ``out_dir`` (which must exist).

    Args:
        study: a :class:`Study`.
        out_dir: folder for the files named in :data:`FIGURES`.
        outline_every: time between the platform outlines of Fig 8 [s].

    Returns:
        The paths written, in the order of :data:`FIGURES`.
    """
    from . import plotting

    out = Path(out_dir)
    t = np.asarray(study.t)
    sp, sv = np.asarray(study.set_pose), np.asarray(study.set_velocity)
    fp, fv = np.asarray(study.simulated.pose), np.asarray(study.simulated.v_world())
    ep, ev = np.asarray(study.pose_error), np.asarray(study.velocity_error)
    how = f"{study.settings['model']} model, {study.settings['method']}, dt = {study.settings['dt']:g} s, " \
          f"hold = {study.settings['hold']}"
    paths = []

    # Fig 8: the path with the platform drawn at intervals.
    fig, (ax,) = plotting.new_figure(figsize=(7.0, 5.5), sharex=False)
    ax.plot(sp[:, 0], sp[:, 1], color="k", lw=1.0, label="set path of S")
    ax.plot(fp[:, 0], fp[:, 1], color="tab:orange", ls="--", lw=1.0, label="forward dynamics")
    stride = max(1, int(round(outline_every / study.settings["dt"])))
    for i, k in enumerate(range(0, len(t), stride)):
        plotting.draw_platform(ax, study.params, sp[k], color="tab:blue", label="platform" if i == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title(f"Fig 8: trajectory of S, platform every {outline_every:g} s")
    paths.append(plotting.save(fig, out / FIGURES[0]))

    def three(title, data, labels, name):
        panels = [(lab, {lab.split(" [")[0]: data[:, i]}) for i, lab in enumerate(labels)]
        plotting.time_panels(t, panels, title=title, path=out / name)
        paths.append(str(out / name))

    pose_labels = ("x_s [m]", "y_s [m]", "beta [rad]")
    vel_labels = ("dx_s/dt [m/s]", "dy_s/dt [m/s]", "dbeta/dt [rad/s]")
    three("Fig 9: set pose of S", sp, pose_labels, FIGURES[1])
    three("Fig 10: set velocity of S", sv, vel_labels, FIGURES[2])

    def wheels(title, data, ylabel, name):
        labels = [f"wheel {i + 1}" for i in range(4)]
        styles = dict(zip(labels, plotting.WHEEL_STYLES))
        series = {lab: np.asarray(data)[:, i] for i, lab in enumerate(labels)}
        plotting.time_panels(t, [(ylabel, series)], title=title, path=out / name, styles=styles,
                             figsize=(7.0, 4.0))
        paths.append(str(out / name))

    wheels("Fig 11: wheel speeds (inverse kinematics)", study.phi_dot, "dphi_i/dt [rad/s]", FIGURES[3])
    wheels("Fig 12: wheel accelerations", study.phi_ddot, "d2phi_i/dt2 [rad/s^2]", FIGURES[4])
    wheels(f"Fig 13: driving torques (inverse dynamics, {study.settings['model']} model)", study.tau,
           "tau_i [N m]", FIGURES[5])
    three(f"Fig 14: forward dynamics, pose\n({how})", fp, pose_labels, FIGURES[6])
    three(f"Fig 15: forward dynamics, velocity\n({how})", fv, vel_labels, FIGURES[7])
    three(f"Fig 16: pose errors, set - simulated\n({how})", ep, ("e_x [m]", "e_y [m]", "e_beta [rad]"),
          FIGURES[8])
    three(f"Fig 17: velocity errors, set - simulated\n({how})", ev,
          ("e_dx/dt [m/s]", "e_dy/dt [m/s]", "e_dbeta/dt [rad/s]"), FIGURES[9])
    return paths


def reproduce(
    out_dir,
    *,
    overwrite: bool = False,
    figures: bool = True,
    params: RobotParams | None = None,
    scenario: trajectories.StraightLine | None = None,
    progress=None,
    annotate=None,
    **settings,
) -> dict:
    """Run the study and write Figs 8-17 and ``summary.json`` into ``out_dir``.

    The files follow mecjax's output policy (:mod:`mecjax.outputs`): only
    ``summary.json`` and the files named in :data:`FIGURES` are written, each
    atomically after the whole study has run; other files in ``out_dir`` are
    never touched.

    Args:
        out_dir: output folder; created if missing (other files in it are kept).
        overwrite: replace this study's files (``summary.json``, the figures)
            if they exist; without it an existing one is refused before any work
            (:class:`~mecjax.outputs.OutputExistsError`).
        figures: draw the PNG files (``False``: summary only).
        params, scenario, settings: as in :func:`compute`.
        progress: an object whose ``stage(name)`` is a context manager around
            each stage (:class:`mecjax.cli.progress.Stages`); ``None``: silent.
        annotate: ``annotate(summary) -> dict`` of extra keys written into
            ``summary.json`` (the command line adds its provenance).

    Returns:
        The summary (also written to ``out_dir/summary.json``), with the
        wall times ``compute_s`` and ``plot_s`` [s] and the files written.
    """
    import contextlib

    from .outputs import Outputs, in_folder

    stage = progress.stage if progress is not None else (lambda name: contextlib.nullcontext())
    out = Path(out_dir)
    names = [SUMMARY, *(FIGURES if figures else ())]
    with Outputs(in_folder(out, names), overwrite=overwrite) as outs:
        staging = outs.path(out / SUMMARY).parent
        start = time.perf_counter()
        with stage("computing the study (inverse and forward dynamics)"):
            study = compute(params, scenario, **settings)
            jax.block_until_ready(study.simulated.pose)
        summary = summarize(study)
        summary["compute_s"] = time.perf_counter() - start
        start = time.perf_counter()
        if figures:
            with stage(f"drawing {len(FIGURES)} figures"):
                plot(study, staging)
        summary["plot_s"] = time.perf_counter() - start
        summary["figures"] = list(FIGURES) if figures else []
        if annotate is not None:
            summary.update(annotate(summary))
        with open(outs.path(out / SUMMARY), "w") as fh:
            json.dump(summary, fh, indent=2)
            fh.write("\n")
    return summary
