r"""k-step-ahead prediction of a recording (MATLAB ``compare``-style), and a constant-velocity baseline.

What a controller needs of a model is how well it predicts a short time
ahead from where the robot is now. From many start samples ``k`` of a
recording the state there is taken from the measurements (the pose, and the
wheel speeds: recorded ``phi_dot``; else the odometry ``twist`` through the
inverse kinematics (2.9), both as logged; else differentiated encoder angles
``phi``; else the differentiated pose, both with the fit's zero-phase filter
on a uniform time base, central differences on the recorded stamps
otherwise), the model
is simulated with the recorded inputs for a horizon ``H``, and the
simulated pose at the recorded sample ``j`` nearest ``t_k + H`` is compared
with the recorded pose there:

    position_rms_m  = sqrt(mean_k |p_sim,k(t_j) - p_j|^2)     (p = [x, y], Euclidean) [m]
    heading_rms_rad = sqrt(mean_k wrap(beta_sim,k(t_j) - beta_j)^2)                 [rad]

the error *at* the horizon (the k-step-ahead prediction error, not the
mean over the horizon), over ``n_starts`` start samples spread evenly over
the recording (at most ``max_starts``; starts and ends on stale rows and
within the filter's start-up at either end are left out).

Inputs (``Recording.input_kind``):

* ``tau``: the recorded wheel torques, zero-order hold (what a motor
  controller applies);
* ``current``: ``tau = G k_t i`` (:class:`mecjax.actuators.Current`), held;
* ``duty`` with ``voltage``: the DC motor is *in the loop*
  (:class:`mecjax.actuators.DCMotor` with the applied voltage ``duty *
  voltage`` held and the back-EMF ``G k_e phi_dot`` from the simulated wheel
  speeds, ``motor.zero_power`` brake or coast), not a replayed torque:
  replaying a torque loses the motor's back-EMF damping.

The motor constants are the recording's sidecar ``motor`` (``gear_ratio``,
``k_t``, ``k_e``, ``resistance``, ``zero_power``); an input delay ``d``
(``delay=``) applies the input recorded at ``t - d`` at time ``t``. For a fit
(:func:`predict_estimate`) the robot, its losses, the motor and the delay are
the fitted system's (:func:`identification.fitted.fitted_system`).

The baseline (``constant_velocity``) moves the start pose on with the start
velocity, constant in the world frame: ``[x, y, beta](t_k + H) = [x, y,
beta]_k + H [x_dot, y_dot, beta_dot]_k`` (the same start state the model
gets, so the two differ only by the model).

The simulation steps at ``h``, a whole fraction of the median sample
interval (on a uniform time base the steps are aligned with the input
samples: a zero-order-held torque is integrated exactly, up to RK4's
error), no longer than a fifth of the fastest damping time (the smooth
friction near rest and the motor's back-EMF), 5 ms (held inputs) or 1 ms (a
DC motor in the loop, :data:`MAX_STEP_MOTOR`). Every start is simulated
once over the longest horizon, and all starts are one ``jax.vmap``-ed
rollout, compiled once; the pose at ``t_j - t_k`` is read off it (linear
interpolation between steps on an irregular time base).

The pose compared with is the recorded ``pose``; a recording without one
but with encoder angles is compared with their no-slip odometry
(:func:`mecjax.kinematics.odometry`, ``pose_from = "phi (odometry)"``); one
with neither is not predicted (the reason is reported).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import mecjax
from mecjax import actuators, kinematics
from mecjax.friction import DEFAULT_SLOPE
from mecjax.recording import stale_rows

from . import differentiation
from .differentiation import FilterSpec

HORIZONS = (0.25, 0.5, 1.0)
"""Default horizons [s] (``mecjax identify --horizons 0.25,0.5,1``)."""

MAX_STARTS = 200
"""Default number of start samples per horizon (spread evenly over the recording)."""

MAX_STEP = 5e-3
"""Longest simulation step [s] for held inputs (torques, currents)."""

MAX_STEP_MOTOR = 1e-3
"""Longest simulation step [s] with a DC motor in the loop: its input is a function of time evaluated at
RK4's stages, and a stage on a sample's edge takes the new sample, which shifts each edge by up to a sixth
of a step (first order in the step; 1 ms keeps it well below a controller's interest)."""

STEPS_PER_DAMPING_TIME = 5
"""Simulation steps per fastest damping time ``1 / |lambda|`` (friction near rest plus back-EMF)."""

MOTOR_NEEDS = {"current": ("gear_ratio", "k_t"), "duty": ("gear_ratio", "k_t", "k_e", "resistance")}


def horizon_key(horizon: float) -> str:
    """The JSON key of a horizon: its seconds as Python writes the float (``0.25 -> "0.25"``, ``1 -> "1.0"``)."""
    return repr(float(horizon))


def parse_horizons(text: str) -> tuple[float, ...]:
    """``"0.25,0.5,1"`` -> ``(0.25, 0.5, 1.0)``; ``ValueError`` naming a bad item (not a positive finite number).

    Args:
        text: comma-separated horizons [s].

    Returns:
        The horizons [s], in the order given, duplicates removed.
    """
    out = []
    for i, item in enumerate(str(text).split(","), start=1):
        try:
            h = float(item)
        except ValueError:
            h = math.nan
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"--horizons: item {i} ({item.strip()!r}) must be a positive number of seconds, "
                             "e.g. --horizons 0.25,0.5,1")
        if h not in out:
            out.append(h)
    return tuple(out)


# ----------------------------------------------------------------------------------------------------------------
# What the recording gives: the target pose, the start velocities, the input and its actuator.


def target_pose(recording, params):
    """The pose to predict (N, 3) [m, m, rad] (heading unwrapped) and where it came from.

    Args:
        recording: a :class:`mecjax.recording.Recording`.
        params: the robot's :class:`mecjax.RobotParams` (its kinematics, for odometry).

    Returns:
        ``(pose, source)``: ``pose`` (N, 3) and ``"pose"`` or ``"phi (odometry)"``; or
        ``(None, reason)`` when the recording has neither a pose nor encoder angles.
    """
    if recording.pose is not None:
        return np.asarray(recording.unwrapped_pose(), dtype=np.float64), "pose"
    if recording.phi is not None:
        pose = kinematics.odometry(params, jnp.asarray(recording.phi, jnp.float64))
        return np.asarray(pose, dtype=np.float64), "phi (odometry)"
    return None, "the recording has no pose and no wheel angles (phi) to compare a predicted pose with"


def _J(params) -> np.ndarray:
    """The inverse-kinematics matrix (4, 3) (2.11) as a float64 NumPy array."""
    return np.asarray(kinematics.J(params), dtype=np.float64)


def _gradient(x, t):
    return np.gradient(np.asarray(x, dtype=np.float64), np.asarray(t, dtype=np.float64), axis=0)


def start_velocities(recording, params, spec: FilterSpec = FilterSpec()):
    """Wheel speeds (N, 4) [rad/s] at every sample, taken from the measured motion.

    In order of preference: recorded ``phi_dot``; ``twist`` through the
    inverse kinematics (2.9); differentiated ``phi``; the differentiated pose
    (world velocity to body frame, then (2.9)). Measured speeds are used as
    logged (unbiased; their noise enters every prediction from them, the
    model's and the baseline's alike). Differentiation uses the
    fit's zero-phase filter ``spec`` on a uniform time base
    (:func:`identification.differentiation.wheel_motion`) and central
    differences on the recorded time stamps otherwise.

    Args:
        recording: a :class:`mecjax.recording.Recording` with at least one of
            ``phi_dot``, ``twist``, ``phi``, ``pose``.
        params: the robot (its kinematics ``R, r, s_x, s_y``).
        spec: the filter for differentiated motion.

    Returns:
        ``(phi_dot, source, edge)``: (N, 4) [rad/s], the group used, and the
        number of samples at each end spoilt by the filter's start-up (0 for
        measured velocities).
    """
    if recording.phi_dot is not None:
        return np.asarray(recording.phi_dot, dtype=np.float64), "phi_dot", 0
    if recording.twist is not None:
        return np.asarray(recording.twist, dtype=np.float64) @ _J(params).T, "twist", 0
    source = "phi" if recording.phi is not None else "pose" if recording.pose is not None else None
    if source is None:
        raise ValueError("the recording has no motion to take the start velocities from (phi_dot, twist, phi or pose)")
    if recording.is_uniform():
        motion = differentiation.wheel_motion(recording, spec, source)
        return np.asarray(motion.phi_dot, dtype=np.float64), source, int(motion.edge)
    t = recording.t
    if source == "phi":
        return _gradient(recording.phi, t), "phi", 1
    pose = np.asarray(recording.unwrapped_pose(), dtype=np.float64)
    v_world = _gradient(pose, t)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    v_body = np.stack([c * v_world[:, 0] + s * v_world[:, 1], -s * v_world[:, 0] + c * v_world[:, 1], v_world[:, 2]], 1)
    return v_body @ _J(params).T, "pose", 1


def actuator_of(recording, motor=None):
    """The actuator between the recorded input and the wheel torque, and the input samples it takes.

    Args:
        recording: a :class:`mecjax.recording.Recording`.
        motor: motor constants overriding the sidecar's (e.g. identified ones), or ``None``.

    Returns:
        ``(kind, actuator, u, description)``: ``kind`` ``"tau"``, ``"current"`` or
        ``"duty"``; the :class:`mecjax.actuators.AbstractActuator`; ``u`` (N, 4),
        the input it takes (torques [N m], currents [A], or the applied voltage
        ``duty * voltage`` [V] for a :class:`~mecjax.actuators.DCMotor` with ``V = 1``);
        a short description for the report.

    Raises:
        ValueError: a current or duty input whose motor constants are unknown (named).
    """
    kind = recording.input_kind
    given = {k: getattr(v, "value", v) for k, v in (motor or {}).items()}  # numbers or ParameterEstimates
    constants = {**(recording.motor or {}), **{k: v for k, v in given.items() if v is not None}}
    if kind == "tau":
        return kind, actuators.Torque(), np.asarray(recording.tau, dtype=np.float64), "recorded torques (held)"
    zero_power = constants.get("zero_power") or "brake"
    assumed = "" if constants.get("zero_power") else ", not given: assumed"
    u_duty = None if kind != "duty" else (np.asarray(recording.duty, dtype=np.float64)
                                          * np.asarray(recording.voltage, dtype=np.float64)[:, None])
    # the combinations least squares identifies (identification.actuation): k_i = G k_t,
    # k_v = G k_t / R_a, b_emf = G^2 k_t k_e / R_a
    if kind == "current" and constants.get("k_i") is not None:
        return (kind, actuators.Current(1.0, float(constants["k_i"])), np.asarray(recording.current, dtype=np.float64),
                "currents through tau = k_i i (held)")
    if kind == "duty" and constants.get("k_v") is not None and constants.get("b_emf") is not None:
        k_v, b_emf = float(constants["k_v"]), float(constants["b_emf"])
        return (kind, actuators.DCMotor(1.0, k_v, b_emf / k_v, 1.0, V=1.0, zero_power=zero_power), u_duty,
                f"DC motor in the loop (duty x voltage held, back-EMF simulated, {zero_power}{assumed})")
    missing = [k for k in MOTOR_NEEDS[kind] if constants.get(k) is None]
    if missing:
        raise ValueError(f"a {kind} input needs the motor constants {', '.join(missing)} (sidecar 'motor'), "
                         "which are unknown")
    G, k_t = float(constants["gear_ratio"]), float(constants["k_t"])
    if kind == "current":
        eta = float(constants.get("efficiency") or 1.0)
        return (kind, actuators.Current(G, k_t, eta), np.asarray(recording.current, dtype=np.float64),
                "currents through tau = G k_t i (held)")
    motor_model = actuators.DCMotor(G, k_t, float(constants["k_e"]), float(constants["resistance"]), V=1.0,
                                    zero_power=zero_power)
    return kind, motor_model, u_duty, f"DC motor in the loop (duty x voltage held, back-EMF simulated, {zero_power}{assumed})"


def _motor_damping(act) -> float:
    """Per-wheel viscous damping [N m s/rad] an actuator adds (``G^2 k_t k_e / R_a`` for a DC motor)."""
    if isinstance(act, actuators.DCMotor):
        return float(act.G) ** 2 * float(act.k_t) * float(act.k_e) / float(act.R_a)
    return 0.0


def damping_rate(params, model: str, act, slope=DEFAULT_SLOPE) -> float:
    """The fastest decay rate ``|lambda|`` [1/s] near rest: smooth friction, the motor's back-EMF, losses.

    Per-wheel damping ``c = N f slope / 2 + G^2 k_t k_e / R_a + max b + max tau_c slope / 2``
    [N m s/rad] (``N = m_pc g / 4``; ``b``, ``tau_c`` the losses' viscous and Coulomb wheel friction);
    rigid model ``max(4 c / (rho^2 m_e) + d_xy / m_e, 4 c L^2 / (rho^2 I_e) + d_beta / I_e)``
    (``d`` the losses' body damping), paper model ``c / I_k`` plus the same body terms (as
    :func:`mecjax.fixed_step.stable_dt` for the friction alone).
    """
    m_pc = float(params.m_p) + 4.0 * float(params.m_k)
    s = abs(float(slope))
    c = m_pc * float(params.g) / 4.0 * float(params.f) * s / 2.0 + _motor_damping(act)
    losses = getattr(params, "losses", None)
    d_xy = d_beta = 0.0
    if losses is not None:
        c += float(np.max(np.asarray(losses.b, dtype=float))) + float(np.max(np.asarray(losses.tau_c, dtype=float))) * s / 2
        d = np.broadcast_to(np.asarray(losses.d, dtype=float), (3,))
        d_xy, d_beta = float(max(d[0], d[1])), float(d[2])
    rho, L, I_k = float(params.rho), float(params.L), float(params.I_k)
    m_e = m_pc + 4.0 * I_k / rho**2
    I_e = float(params.I_pzp) + 4.0 * float(params.I_kzp) + 4.0 * I_k * L**2 / rho**2
    body = max(d_xy / m_e, d_beta / I_e)
    if model == "paper":
        return (c / I_k if c else 0.0) + body
    return max(4.0 * c / (rho**2 * m_e) + d_xy / m_e, 4.0 * c * L**2 / (rho**2 * I_e) + d_beta / I_e)


# ----------------------------------------------------------------------------------------------------------------
# Start points and the simulation.


def end_samples(t, horizon: float):
    """For every sample ``k`` the sample ``j`` nearest ``t_k + horizon`` (N,) int, and whether it lies in the
    recording (``t_k + horizon`` at most half a sample interval past the last sample) and after ``k``."""
    t = np.asarray(t, dtype=np.float64)
    target = t + horizon
    j = np.clip(np.searchsorted(t, target), 1, len(t) - 1)
    prev = j - 1
    j = np.where(np.abs(t[prev] - target) < np.abs(t[j] - target), prev, j)
    inside = (target <= t[-1] + 0.5 * float(np.median(np.diff(t)))) & (j > np.arange(len(t)))
    return j, inside


def _spread(idx, m: int):
    """At most ``m`` of the sorted indices ``idx``, spread evenly (first and last kept)."""
    if idx.size <= m:
        return idx
    return idx[np.unique(np.round(np.linspace(0, idx.size - 1, m)).astype(int))]


def start_indices(t, horizons, usable, max_starts: int = MAX_STARTS):
    """Per horizon at most ``max_starts`` start samples spread evenly over the recording, start and end usable.

    Args:
        t: (N,) sample times [s].
        horizons: the horizons [s].
        usable: (N,) bool, the samples a start or an end may be (not stale, not in the filter's start-up).
        max_starts: at most this many starts per horizon.

    Returns:
        ``(k, ends)``: every horizon's starts together (S,) int, increasing (S may be 0), and per horizon
        ``(j, ok)``: the end sample nearest ``t_k + H`` (S,) int and whether start ``k`` is one of that
        horizon's (S,) bool.
    """
    usable = np.asarray(usable, dtype=bool)
    ends = [end_samples(t, float(H)) for H in horizons]
    chosen = [_spread(np.flatnonzero(usable & inside & usable[j]), max_starts) for j, inside in ends]
    k = np.unique(np.concatenate(chosen)) if chosen else np.zeros(0, int)
    return k, [(j[k], np.isin(k, c)) for (j, _), c in zip(ends, chosen)]


def constant_velocity(pose0, phi_dot0, params, duration):
    """The constant-velocity baseline: poses (S, 3) after ``duration`` (S,) [s] from ``pose0`` (S, 3).

    The start velocity ``[x_dot, y_dot, beta_dot]`` (world frame) is that of
    the wheel speeds ``phi_dot0`` (S, 4) [rad/s] through the forward
    kinematics (2.15) at heading ``beta_0``, held constant in the world frame.
    """
    v_body = np.asarray(phi_dot0, dtype=np.float64) @ np.asarray(kinematics.J_od(params), dtype=np.float64).T
    beta = np.asarray(pose0)[:, 2]
    c, s = np.cos(beta), np.sin(beta)
    v_world = np.stack([c * v_body[:, 0] - s * v_body[:, 1], s * v_body[:, 0] + c * v_body[:, 1], v_body[:, 2]], 1)
    return np.asarray(pose0) + np.asarray(duration)[:, None] * v_world


def _wrap(x):
    return (np.asarray(x) + np.pi) % (2.0 * np.pi) - np.pi


def _errors(pred, target):
    """``(position_rms_m, heading_rms_rad)`` of predicted against target poses (S, 3); NaN for S = 0."""
    if len(pred) == 0:
        return math.nan, math.nan
    d = np.asarray(pred) - np.asarray(target)
    return (float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))), float(np.sqrt(np.mean(_wrap(d[:, 2]) ** 2))))


class _Window(eqx.Module):
    """Input samples ``u`` (W, 4) held from their times ``t`` (W,) [s] (relative to the start), delayed by
    ``delay`` [s]: the value at ``t`` is the last sample at or before ``t - delay`` (a stage exactly on a
    sample time takes the new sample; with ``linear``, interpolated between the samples instead; ``nudge`` [s], a small fraction of a step, keeps a rounding error in
    the stage times from reading the sample before)."""

    t: jax.Array
    u: jax.Array
    delay: jax.Array
    nudge: jax.Array = 0.0
    linear: bool = eqx.field(static=True, default=False)

    def __call__(self, t):
        s = t - self.delay + self.nudge
        i = jnp.clip(jnp.searchsorted(self.t, s, side="right") - 1, 0, self.t.shape[0] - 1)
        if not self.linear:
            return self.u[i]
        i = jnp.minimum(i, self.t.shape[0] - 2)
        w = jnp.clip((s - self.nudge - self.t[i]) / (self.t[i + 1] - self.t[i]), 0.0, 1.0)
        return self.u[i] + w * (self.u[i + 1] - self.u[i])


def _window_arrays(t, u, k, j, delay, margin: int):
    """Per start the input samples around ``[t_k - delay, t_j - delay]``: times relative to ``t_k`` (S, W)
    and values (S, W, 4); windows past the recording's end repeat its last sample (at a later time)."""
    n = len(t)
    W = 16 * int(math.ceil((int(np.max(j - k)) + 2 * margin + 1) / 16))  # a multiple of 16: fewer compilations
    first = np.searchsorted(t, t[k] - delay, side="right") - 1 - margin
    idx = first[:, None] + np.arange(W)[None, :]
    clipped = np.clip(idx, 0, n - 1)
    tt = t[clipped] - t[k][:, None]
    # past the ends keep the times increasing (held values, never reached before the ends' own)
    dt_med = float(np.median(np.diff(t)))
    tt = np.where(idx > n - 1, tt + (idx - (n - 1)) * dt_med, tt)
    tt = np.where(idx < 0, tt + idx * dt_med, tt)
    return tt, u[clipped]


@functools.partial(jax.jit, static_argnames=("n_steps", "model", "method", "sign", "feedback", "linear"))
def _trajectories(params, act, pose0, phi0, phi_dot0, h, tw, uw, delay, slope, *, n_steps, model, method, sign,
                  feedback, linear):
    """Poses (S, n_steps + 1, 3) at the steps ``i h`` from each start: one vmapped rollout, compiled once."""
    nodes = jnp.arange(n_steps, dtype=h.dtype)

    def one(p0, a0, w0, tws, uws):
        window = _Window(tws, uws, delay, 1e-3 * h, linear)
        state0 = mecjax.State(p0, a0, w0)
        if feedback:  # the actuator depends on the simulated wheel speeds: evaluated at the stages
            control = actuators.drive(act, window)
            traj = mecjax.rollout(params, state0, control, h, model=model, method=method, n_steps=n_steps,
                                  sign=sign, slope=slope)
        else:  # inputs at the steps' midpoints, held (steps aligned with the samples: exact zero-order hold)
            u = jax.vmap(window)((nodes + 0.5) * h)
            tau = jax.vmap(lambda x: act.torque(x, jnp.zeros(4, x.dtype)))(u)
            traj = mecjax.rollout(params, state0, tau, h, model=model, method=method, hold="zoh", sign=sign,
                                  slope=slope)
        return traj.pose

    return jax.vmap(one)(pose0, phi0, phi_dot0, tw, uw)


def _at(poses, times, h):
    """Poses (S, 3) at ``times`` (S,) [s] of trajectories (S, n + 1, 3) sampled every ``h`` [s] (linear
    interpolation between the steps; on a uniform time base the times are whole steps)."""
    f = np.asarray(times) / h
    i0 = np.clip(np.floor(f + 1e-6).astype(int), 0, poses.shape[1] - 2)
    w = np.clip(f - i0, 0.0, 1.0)[:, None]
    rows = np.arange(poses.shape[0])
    return (1.0 - w) * poses[rows, i0] + w * poses[rows, i0 + 1]


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a prediction used (reported under ``prediction_setup``)."""

    inputs: str
    hold: str
    state_from: str
    pose_from: str
    delay_s: float
    method: str

    def to_json(self) -> dict:
        """A JSON-ready ``dict``."""
        return dataclasses.asdict(self)


def predict(
    params,
    recording,
    horizons=HORIZONS,
    *,
    model: str = "rigid",
    method: str = "rk4",
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
    delay: float = 0.0,
    motor=None,
    hold: str | None = None,
    spec: FilterSpec = FilterSpec(),
    max_starts: int = MAX_STARTS,
    return_series: bool = False,
) -> dict:
    """k-step-ahead prediction errors of the robot ``params`` on ``recording`` (see the module docstring).

    Args:
        params: :class:`mecjax.RobotParams` (one robot).
        recording: a :class:`mecjax.recording.Recording` with a pose (or
            encoder angles) and motion to take the start velocities from.
        horizons: horizons [s].
        model: ``"rigid"`` or ``"paper"``.
        method: integrator.
        sign, slope: the friction's sign law and slope [s/rad].
        delay: input delay [s] (the input recorded at ``t - delay`` acts at ``t``).
        motor: motor constants overriding the sidecar's (``gear_ratio``, ``k_t``, ``k_e``,
            ``resistance``, ``zero_power``).
        hold: how the input samples act between samples: ``"zoh"`` (held: what a motor driver
            does and logs record) or ``"linear"`` (interpolated); default: the recording's
            ``meta["hold"]`` when it names one, ``"linear"`` for a simulated recording driven by a
            smooth torque function (``meta["hold"] = None``), else ``"zoh"`` (as
            :func:`identification.validation.validate`).
        spec: the filter for differentiated start velocities.
        max_starts: start samples per horizon, at most.
        return_series: also return, per horizon, the start times and the
            predicted, baseline and recorded poses under ``"series"``.

    Returns:
        ``{"prediction": {key: {"position_rms_m", "heading_rms_rad", "n_starts"}},
        "baseline": {same}, "prediction_setup": {...}}`` with ``key`` =
        :func:`horizon_key`; ``position_rms_m`` [m] and ``heading_rms_rad``
        [rad] are NaN where no start fits (a horizon longer than the recording).

    Raises:
        ValueError: no pose to compare with, no motion, unknown motor constants,
            a negative delay.
    """
    if not (math.isfinite(float(delay)) and float(delay) >= 0):
        raise ValueError(f"the input delay must be a non-negative number of seconds, got {delay!r}")
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    target, pose_from = target_pose(recording, params)
    if target is None:
        raise ValueError(pose_from)
    phi_dot, state_from, edge = start_velocities(recording, params, spec)
    kind, act, u, inputs = actuator_of(recording, motor)
    if hold is None:
        meta = recording.meta or {}
        hold = (meta["hold"] if meta["hold"] in ("zoh", "linear") else "linear") if "hold" in meta else "zoh"
    if hold not in ("zoh", "linear"):
        raise ValueError(f"hold must be 'zoh' or 'linear', got {hold!r}")
    if hold == "linear":
        inputs = inputs.replace("held", "interpolated")
    t = np.asarray(recording.t, dtype=np.float64)
    n = len(t)
    usable = np.ones(n, dtype=bool)
    usable[stale_rows(recording)] = False
    if edge:
        usable[:edge] = False
        usable[n - edge:] = False
    phi = np.asarray(recording.phi, dtype=np.float64) if recording.phi is not None else np.zeros((n, 4))
    dt_med = float(np.median(np.diff(t)))
    name = mecjax.models.name_of(model)
    rate = damping_rate(params, name, act, slope if sign == "smooth" else 0.0)
    h_max = min(MAX_STEP_MOTOR if kind == "duty" else MAX_STEP, 1.0 / (STEPS_PER_DAMPING_TIME * rate) if rate > 0 else math.inf)
    steps_per_sample = max(1, math.ceil(dt_med / h_max - 1e-9))
    h = dt_med / steps_per_sample
    horizons = [float(H) for H in horizons]
    k, ends = start_indices(t, horizons, usable, max_starts)
    prediction, baseline, series = {}, {}, {}
    if k.size:
        # one rollout per start over the longest horizon (and the half sample to its nearest end sample),
        # the starts padded to a whole number of max_starts: one compilation for all horizons and starts
        span = max(float(np.max(t[j[ok]] - t[k[ok]])) if ok.any() else 0.0 for j, ok in ends)
        n_steps = max(1, int(math.ceil(span / h - 1e-6)))
        size = max_starts * int(math.ceil(k.size / max_starts))
        pad = np.concatenate([k, np.full(size - k.size, k[0])])
        margin = 2 + int(math.ceil(float(delay) / dt_med))
        last = np.minimum(pad + int(math.ceil(span / dt_med)) + 1, n - 1)
        tw, uw = _window_arrays(t, u, pad, last, float(delay), margin)
        poses = _trajectories(
            params, act, jnp.asarray(target[pad], dtype), jnp.asarray(phi[pad], dtype),
            jnp.asarray(phi_dot[pad], dtype), jnp.asarray(h, dtype), jnp.asarray(tw, dtype), jnp.asarray(uw, dtype),
            jnp.asarray(float(delay), dtype), jnp.asarray(float(slope), dtype), n_steps=n_steps, model=name,
            method=method, sign=sign, feedback=kind == "duty", linear=hold == "linear")
        poses = np.asarray(poses, dtype=np.float64)[: k.size]
    for H, (j, ok) in zip(horizons, ends):
        key = horizon_key(H)
        if not ok.any():
            prediction[key] = {"position_rms_m": math.nan, "heading_rms_rad": math.nan, "n_starts": 0}
            baseline[key] = dict(prediction[key])
            continue
        ks, js = k[ok], j[ok]
        duration = t[js] - t[ks]
        sim = _at(poses[ok], duration, h)
        cv = constant_velocity(target[ks], phi_dot[ks], params, duration)
        pos, head = _errors(sim, target[js])
        if not (math.isfinite(pos) and math.isfinite(head)):
            raise ValueError(f"the prediction diverged at horizon {key} s with these parameters")
        prediction[key] = {"position_rms_m": pos, "heading_rms_rad": head, "n_starts": int(ks.size)}
        b_pos, b_head = _errors(cv, target[js])
        baseline[key] = {"position_rms_m": b_pos, "heading_rms_rad": b_head, "n_starts": int(ks.size)}
        if return_series:
            series[key] = {"t_start": t[ks], "t_end": t[js], "predicted": sim, "baseline": cv, "recorded": target[js]}
    out = {"prediction": prediction, "baseline": baseline,
           "prediction_setup": Setup(inputs, hold, state_from, pose_from, float(delay), method).to_json()}
    if return_series:
        out["series"] = series
    return out


def identified_motor(estimate, recording) -> dict:
    """The fitted actuator of ``recording``'s input as a complete sidecar ``motor`` (empty for a torque
    input): :func:`identification.fitted.fitted_motor`.

    Raises:
        ValueError: the fit has no value for a combination the recording's motor model needs.
    """
    from .fitted import fitted_motor

    return fitted_motor(estimate, recording)[0] or {}


def predict_system(system, recording, horizons=HORIZONS, *, spec: FilterSpec | None = None,
                   max_starts: int = MAX_STARTS, method: str = "rk4", return_series: bool = False) -> dict:
    """:func:`predict` with a :class:`~identification.fitted.FittedSystem`: its robot (losses included),
    model, sign law, delay and fitted motor; the filter ``spec`` defaults to the fit's."""
    return predict(system.params, recording, horizons, model=system.model, method=method, sign=system.sign,
                   slope=system.slope, delay=system.delay, motor=system.motor,
                   spec=system.spec if spec is None else spec, max_starts=max_starts, return_series=return_series)


def predict_estimate(estimate, recording, horizons=HORIZONS, *, spec: FilterSpec | None = None, delay=None,
                     geometry=None, max_starts: int = MAX_STARTS, method: str = "rk4") -> dict:
    """:func:`predict` with the system an :class:`~identification.result.Estimate` describes; never raises on data.

    The system is :func:`identification.fitted.fitted_system`'s: the robot with
    its fitted losses, the fitted motor and zero-power mode, the fit's delay,
    friction sign and slope and filter (``spec``, ``delay`` override them).

    Args:
        estimate: the fit.
        recording: the held-out recording.
        horizons: [s].
        spec: the filter for differentiated start velocities (default: the fit's).
        delay: input delay [s] (default: the fit's, else 0).
        geometry: overrides of the recording's geometry.
        max_starts: start samples per horizon, at most.
        method: integrator.

    Returns:
        :func:`predict`'s dict; or, where the recording or the fit does not
        allow a prediction, ``{"prediction": None, "baseline": None,
        "prediction_skipped": reason}``.
    """
    from .fitted import fitted_system

    try:
        system = fitted_system(estimate, recording, geometry=geometry)
        if delay is not None:
            system = dataclasses.replace(system, delay=float(delay))
        return predict_system(system, recording, horizons, spec=spec, max_starts=max_starts, method=method)
    except ValueError as exc:
        return {"prediction": None, "baseline": None, "prediction_skipped": str(exc)}
