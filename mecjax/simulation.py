"""Simulated recordings with known truth: :func:`mecjax.rollout` written as a
:class:`~mecjax.recording.Recording`, optionally through noisy sensors.

Sampling convention. A log records, at each sample time ``t_k``, the state
and the torque applied from ``t_k`` on. With torque *samples* and
``hold="zoh"``, ``N`` samples drive ``N`` steps and the recording keeps the
``N`` states at which they were applied (the final state, which no logged
torque follows, is not part of the log); replaying the recording with
``mecjax.rollout(..., hold="zoh")`` from its first state reproduces it.
With ``hold="linear"`` ``N`` samples give ``N - 1`` steps and ``N`` states.
With a torque *function* and ``n_steps``, the recording has ``n_steps + 1``
samples and ``tau[k] = tau(t_k)`` (the function itself drives the
integrator at its stage times, so RK4 keeps fourth order).
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import controls, trajectories
from .fixed_step import rollout
from .friction import DEFAULT_SLOPE
from .friction import name_of as sign_name
from .friction import resolve as resolve_sign
from .params import FIELDS, RobotParams, check_for_model
from .kinematics import forward as body_velocity
from .recording import ALL_MOTION_GROUPS, Recording
from .sensors import SensorNoise, apply_noise
from .state import State

TORQUE_HOLDS = ("function", "zoh", "linear")

__all__ = ["simulate_recording", "simulate_excitation", "simulate_set_trajectory", "params_truth", "motion_groups", "losses_truth"]


def _torques_at(fn, t):
    return controls.evaluate(fn, t)


def losses_truth(params: RobotParams) -> dict | None:
    """The true losses of ``params`` (for ``meta["losses"]``), or ``None`` without losses.

    Args:
        params: one robot.

    Returns:
        ``{"tau_c": [4 floats] [N m], "b": [4] [N m s/rad], "d": [3] [N s/m, N s/m, N m s/rad]}``
        (:class:`mecjax.losses.Losses`), or ``None`` when ``params.losses`` is ``None``.
    """
    losses = getattr(params, "losses", None)
    if losses is None:
        return None
    return {name: [float(v) for v in np.asarray(getattr(losses, name), dtype=np.float64).ravel()]
            for name in ("tau_c", "b", "d")}


def params_truth(params: RobotParams) -> dict:
    """All :class:`~mecjax.RobotParams` fields as floats (for ``meta["truth"]``).

    Args:
        params: one robot (every field a scalar, SI units).

    Returns:
        dict field name -> float, in the SI units of the fields (``R, r, s_x,
        s_y`` [m], ``m_p, m_k`` [kg], ``I_k, I_pzp, I_kzp`` [kg m^2], ``f`` [m],
        ``g`` [m/s^2]).

    Raises:
        ValueError: if a field is batched (not a scalar), naming the field.
    """
    out = {}
    for name in FIELDS:
        value = np.asarray(getattr(params, name))
        if value.ndim:
            raise ValueError(f"simulate one robot at a time: RobotParams.{name} has shape {value.shape}")
        out[name] = float(value)
    return out


def _check_record(record) -> tuple[str, ...]:
    if isinstance(record, str):
        record = (record,)
    record = tuple(record)
    if not record:
        raise ValueError(f"record must name at least one motion group of {ALL_MOTION_GROUPS}")
    for g in record:
        if g not in ALL_MOTION_GROUPS:
            raise ValueError(f"record: unknown motion group {g!r}; expected some of {ALL_MOTION_GROUPS}")
    if set(record) <= {"yaw_rate"}:
        raise ValueError("record: yaw_rate alone gives only the heading rate; add phi, phi_dot, pose or twist")
    return tuple(g for g in ALL_MOTION_GROUPS if g in record)


def motion_groups(params: RobotParams, traj, record, keep) -> dict:
    """The motion groups ``record`` of the trajectory ``traj`` at the state indices ``keep``.

    ``phi``, ``phi_dot``, ``pose`` are the state's; the odometry ``twist`` is
    the body velocity ``[v_x, v_y, beta_dot]`` (2.16)-(2.18) of the wheel
    speeds, and the gyro's ``yaw_rate`` its ``beta_dot``.

    Args:
        params: the robot (its geometry gives the kinematics).
        traj: a :class:`~mecjax.Trajectory` of one robot.
        record: motion group names (validated), some of
            :data:`~mecjax.recording.ALL_MOTION_GROUPS`.
        keep: (N,) state indices to keep.

    Returns:
        dict group -> float64 array: ``phi``, ``phi_dot`` (N, 4), ``pose``,
        ``twist`` (N, 3), ``yaw_rate`` (N,) [rad, rad/s, m and rad, m/s and rad/s, rad/s].
    """
    out = {g: np.asarray(getattr(traj, g), dtype=np.float64)[keep] for g in record if g in ("phi", "phi_dot", "pose")}
    if "twist" in record or "yaw_rate" in record:
        twist = np.asarray(body_velocity(params, np.asarray(traj.phi_dot)[keep]), dtype=np.float64)
        if "twist" in record:
            out["twist"] = twist
        if "yaw_rate" in record:
            out["yaw_rate"] = twist[:, 2].copy()
    return out


def _check_finite_trajectory(traj, dt):
    for name in ("pose", "phi", "phi_dot"):
        arr = np.asarray(getattr(traj, name))
        bad = ~np.isfinite(arr)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            raise ValueError(
                f"the simulation diverged: {name} is not finite from step {step} (t = {step * dt:g} s) on; "
                "try a smaller dt"
            )


def simulate_recording(
    params: RobotParams,
    torques,
    dt,
    *,
    model: str = "rigid",
    state0: State | None = None,
    sample_every: int = 1,
    noise: SensorNoise | None = None,
    seed=0,
    hold: str = "zoh",
    record=("phi", "phi_dot", "pose"),
    method: str = "rk4",
    n_steps: int | None = None,
    t0=0.0,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    meta: dict | None = None,
) -> Recording:
    """Simulate one robot and return what its logger would record.

    Args:
        params: the true :class:`~mecjax.RobotParams` (one robot).
        torques: ``(N, 4)`` torque samples [N m] at ``t0 + k dt``, or a
            function ``tau(t) -> (4,)`` (then ``n_steps`` is required).
        dt: integration step [s].
        model: ``"rigid"`` (default) or ``"paper"``.
        state0: initial :class:`~mecjax.State` (default: at rest at the origin).
        sample_every: keep every ``sample_every``-th step (log rate
            ``1 / (sample_every dt)``); the torque column is the torque at
            the kept sample times.
        noise: :class:`~mecjax.sensors.SensorNoise` (default: perfect sensors).
        seed: seed of the noise (``int``, numpy Generator or jax key).
        hold: ``"zoh"`` or ``"linear"`` for torque samples (see the module
            docstring for how many samples are recorded).
        record: motion groups to record, some of ``("phi", "phi_dot", "pose",
            "twist", "yaw_rate")`` (:func:`motion_groups`).
        method: integrator, ``"rk4"`` (default), ``"semi_implicit_euler"``, ``"euler"``.
        n_steps: number of steps for a torque function.
        t0: initial time [s].
        sign, slope: friction sign (``"smooth"`` (4.2) or ``"exact"``, or a sign law:
            ``friction.SmoothSign(slope)``, ``friction.ExactSign()``, your own
            :class:`~mecjax.friction.AbstractSign`) and slope [s/rad].
        meta: extra metadata to store.

    Returns:
        A :class:`~mecjax.recording.Recording` with ``geometry`` from ``params``
        and ``meta`` holding ``truth`` (all parameter fields), ``losses``
        (:func:`losses_truth`), ``model``,
        ``method``, ``dt``, ``hold``, ``sample_every``, ``sample_rate_hz``,
        ``noise`` and ``noise_seed``.

    Examples:
        >>> import numpy as np, mecjax
        >>> from mecjax.simulation import simulate_recording
        >>> p = mecjax.RobotParams.paper()
        >>> rec = simulate_recording(p, np.full((100, 4), 0.05), 1e-2)
        >>> rec.n, rec.tau.shape
        (100, (100, 4))
    """
    truth = params_truth(params)
    check_for_model(params, model)
    sign, slope = resolve_sign(sign, slope)
    record = _check_record(record)
    if isinstance(sample_every, bool) or int(sample_every) != sample_every or sample_every < 1:
        raise ValueError(f"sample_every must be a positive integer, got {sample_every!r}")
    sample_every = int(sample_every)
    if noise is not None and not isinstance(noise, SensorNoise):
        raise ValueError(f"noise must be a SensorNoise or None, got {type(noise).__name__}")
    if noise is not None and noise.roller_ripple > 0 and "phi" not in record:
        raise ValueError("SensorNoise.roller_ripple needs the wheel angles phi in the recording (record 'phi')")
    if state0 is None:
        dtype = jnp.result_type(float) if callable(torques) else jnp.result_type(jnp.asarray(torques).dtype, float)
        state0 = State.zeros(dtype)
    traj = rollout(
        params, state0, torques, dt, model=model, method=method, hold=hold, t0=t0, n_steps=n_steps,
        sign=sign, slope=slope,
    )
    _check_finite_trajectory(traj, float(dt))
    t = np.asarray(traj.t, dtype=np.float64)
    if callable(torques):
        tau = np.asarray(_torques_at(torques, traj.t), dtype=np.float64)
        keep = np.arange(t.shape[0])
    else:
        tau = np.asarray(torques, dtype=np.float64)
        keep = np.arange(tau.shape[0])  # zoh: N states; linear: N states (N - 1 steps)
    keep = keep[::sample_every]
    groups = motion_groups(params, traj, record, keep)
    if "phi" in groups:
        _check_sample_rate(groups["phi"], float(dt) * sample_every, sample_every)
    info = {
        "source": "mecjax.simulation.simulate_recording",
        "truth": truth,
        "model": model,
        "method": method,
        "dt": float(dt),
        "hold": None if callable(torques) else hold,
        "sample_every": sample_every,
        "sample_rate_hz": 1.0 / (float(dt) * sample_every),
        "sign": sign_name(sign),
        "slope": float(slope),
        "units": {"t": "s", "tau": "N m", "phi": "rad", "phi_dot": "rad/s", "pose": "m, m, rad",
                  "twist": "m/s, m/s, rad/s", "yaw_rate": "rad/s"},
        "noise": None,
        "noise_seed": None,
        "losses": losses_truth(params),
    }
    info.update(meta or {})
    geometry = {k: truth[k] for k in ("R", "r", "s_x", "s_y", "g")}
    # the kinematics the log was made with, the ideal wheel's 1 included: a simulated log knows its rollers (a real
    # log without lateral_gain or n_rollers has the estimators assume 1 and widen their intervals for it,
    # identification.assumed_constants)
    geometry["lateral_gain"] = float(params.lateral_gain)
    rec = Recording(t[keep], tau[keep], geometry=geometry, meta=info, **groups)
    if noise is not None:
        rec = apply_noise(rec, noise, seed)
    return rec


def _check_sample_rate(phi, interval, sample_every):
    """The simulated wheel angles are radians and continuous: a jump of more than pi between
    two kept samples means the sample rate is too low for the motion (a real log would then be
    taken for degrees, counts or wrapped angles, and :class:`Recording` refuses it)."""
    jumps = np.abs(np.diff(phi, axis=0))
    if not jumps.size or jumps.max() <= math.pi:
        return
    i, col = np.unravel_index(int(np.argmax(jumps > math.pi)), jumps.shape)
    rate = 1.0 / interval
    needed = rate * float(jumps.max()) / math.pi
    every = f", every {sample_every}th step of dt = {interval / sample_every:g} s" if sample_every > 1 else ""
    raise ValueError(
        f"the sample rate {rate:g} Hz (samples {interval:g} s apart{every}) is too low for this motion: wheel "
        f"{col + 1} turns {jumps[i, col]:.4g} rad between samples {i + 1} and {i + 2}, more than half a revolution, "
        f"so its angles cannot be recorded unambiguously; sample faster than {needed:.3g} Hz (several times that "
        "for accuracy), or record only phi_dot and pose"
    )


@functools.partial(jax.jit, static_argnums=0)
def _set_state0(pose_fn, params, t0):
    """The state on the set trajectory at ``t0`` (pose and world velocity by ``jvp``)."""
    pose0, pose_dot0, _ = trajectories.pose_derivatives(pose_fn, t0)
    return State.from_world(params, pose0, pose_dot0)


def _n_steps(duration, dt) -> int:
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    n = int(round(duration / dt))
    if n < 1 or not math.isclose(n * dt, duration, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"duration {duration!r} s must be a whole number of steps dt = {dt!r} s")
    return n


def simulate_excitation(
    params: RobotParams,
    excitation=None,
    dt: float = 1e-3,
    *,
    model: str = "rigid",
    duration: float | None = None,
    torque_model: str | None = None,
    torque_hold: str = "function",
    **kwargs,
) -> Recording:
    """Simulate the torques that drive an excitation trajectory (one call).

    The torques come from the inverse dynamics of ``torque_model``
    (default: ``model``) along the excitation's body velocity
    (:meth:`~mecjax.excitation.FourierExcitation.torques`), and drive the
    forward simulation of ``model`` from the excitation's initial state.
    With the same model both ways the simulated motion follows the design.

    Args:
        params: the true parameters.
        excitation: a :class:`~mecjax.excitation.FourierExcitation`
            (default: :func:`~mecjax.excitation.default_excitation`).
        dt: step and sample interval [s] (sample rate ``1 / dt``).
        model: the simulated model, ``"rigid"`` or ``"paper"``.
        duration: simulated time [s] (default: the excitation's duration).
        torque_model: the model whose inverse dynamics gives the torques.
        torque_hold: how the torques drive the simulation: ``"function"``
            (the torque function at the integrator's stage times: the
            motion follows the design to the integrator's order), or
            ``"zoh"`` / ``"linear"`` (the ``n + 1`` samples at the sample
            times, held: then ``mecjax.rollout(..., hold=torque_hold)`` of
            the recorded torques replays the recording exactly, which is
            what an output-error fit does). All give ``n + 1`` samples.
        **kwargs: passed on to :func:`simulate_recording` (``noise``,
            ``seed``, ``record``, ``sample_every``, ``method``, ``sign``, ``slope``, ``meta``).

    Returns:
        The :class:`~mecjax.recording.Recording`; ``meta["excitation"]``
        describes the excitation.
    """
    from . import excitation as _excitation

    exc = _excitation.default_excitation() if excitation is None else excitation
    duration = exc.duration if duration is None else duration
    n = _n_steps(duration, dt)
    sign = kwargs.get("sign", "smooth")
    slope = kwargs.get("slope", DEFAULT_SLOPE)
    tau = exc.torques(params, model=torque_model or model, sign=sign, slope=slope)
    meta = {"excitation": exc.describe(), "torque_model": torque_model or model}
    meta.update(kwargs.pop("meta", None) or {})
    return _drive(params, tau, dt, n, exc.initial_state(params), model, torque_hold, meta, kwargs)


def _drive(params, tau_fn, dt, n, state0, model, torque_hold, meta, kwargs):
    """``simulate_recording`` of a torque function, or of its held samples."""
    if torque_hold not in TORQUE_HOLDS:
        raise ValueError(f"torque_hold must be one of {TORQUE_HOLDS}, got {torque_hold!r}")
    if "hold" in kwargs or "n_steps" in kwargs:
        raise ValueError("give torque_hold (not hold or n_steps) to simulate a trajectory")
    meta = dict(meta, torque_hold=torque_hold)
    if torque_hold == "function":
        return simulate_recording(params, tau_fn, dt, model=model, state0=state0, n_steps=n, meta=meta, **kwargs)
    dtype = jnp.result_type(state0.pose)
    t = jnp.asarray(kwargs.get("t0", 0.0), dtype) + jnp.arange(n + 1, dtype=dtype) * jnp.asarray(dt, dtype)
    samples = _torques_at(tau_fn, t)
    if torque_hold == "zoh":  # n + 1 samples drive n + 1 steps; n + 1 states are kept
        return simulate_recording(params, samples, dt, model=model, state0=state0, hold="zoh", meta=meta, **kwargs)
    return simulate_recording(params, samples, dt, model=model, state0=state0, hold="linear", meta=meta, **kwargs)


def simulate_set_trajectory(
    params: RobotParams,
    pose_fn: Callable,
    duration: float,
    dt: float = 1e-3,
    *,
    model: str = "rigid",
    torque_model: str | None = None,
    torque_hold: str = "function",
    **kwargs,
) -> Recording:
    """Simulate the torques that drive a world-frame set trajectory
    ``pose_fn(t) -> [x, y, beta]`` (e.g. :class:`mecjax.trajectories.StraightLine`'s
    ``pose``), via :func:`mecjax.trajectories.set_torques`.

    Args:
        params: the true parameters.
        pose_fn: the set pose as a function of time [s] -> (3,).
        duration: simulated time [s].
        dt: step and sample interval [s].
        model, torque_model: simulated model and the model of the inverse dynamics.
        torque_hold: ``"function"``, ``"zoh"`` or ``"linear"``, as in :func:`simulate_excitation`.
        **kwargs: passed on to :func:`simulate_recording`.
    """
    n = _n_steps(duration, dt)
    sign = kwargs.get("sign", "smooth")
    slope = kwargs.get("slope", DEFAULT_SLOPE)
    tau = trajectories.set_torques(params, pose_fn, model=torque_model or model, sign=sign, slope=slope)
    t0 = jnp.asarray(kwargs.get("t0", 0.0), jnp.result_type(float))
    state0 = _set_state0(pose_fn, params, t0)
    meta = {"torque_model": torque_model or model}
    meta.update(kwargs.pop("meta", None) or {})
    return _drive(params, tau, dt, n, state0, model, torque_hold, meta, kwargs)
