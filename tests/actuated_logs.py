"""Short simulated logs of a motor-driven competition robot (issue 13), for the least-squares tests.

The truth is mecjax's own rigid-body rollout (``RobotParams.competition()``)
with a :class:`mecjax.actuators.DCMotor` (``MotorParams.gobilda_5203_312rpm()``)
or a :class:`~mecjax.actuators.Current` actuator in the loop, integrated by
RK4 at 1 ms; the logged duty (or current) is held from its (jittered) sample
time until the next one and acts ``delay`` seconds later, switching exactly at
``t_k + delay`` as ``mecjax simulate`` does (:func:`mecjax.robot_logs.step_inputs`:
one held value per integration step, ``actuators.drive(act, controls.Samples(u))``,
the motor's back-EMF still evaluated at RK4's stage times). Sample times and the
delay are whole milliseconds, so the logged motion is the rollout's state there.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import mecjax
from mecjax import actuators, controls
from mecjax.params import MotorParams
from mecjax.recording import Recording
from mecjax.robot_logs import step_inputs

DT = 1e-3  # simulation step [s]


def sample_times(duration, rate, jitter, rng) -> np.ndarray:
    """Whole-millisecond sample times at ``rate`` [Hz] with intervals jittered uniformly by +-``jitter``."""
    h = 1.0 / rate
    n = int(duration * rate * 1.2) + 2
    steps = np.maximum(1, np.round(h * rng.uniform(1 - jitter, 1 + jitter, n) / DT)).astype(int)
    ms = np.concatenate([[0], np.cumsum(steps)])
    ms = ms[ms * DT <= duration]
    return ms


def excitation(t, rng, amplitude=0.6, zero_fraction=0.15) -> np.ndarray:
    """Duty-like inputs (N, 4) in ``[-amplitude, amplitude]``: random sums of sines per wheel (0.1-1.5 Hz),
    with stops (exactly zero on all wheels) over about ``zero_fraction`` of the time."""
    f = rng.uniform(0.1, 1.5, (4, 5))
    ph = rng.uniform(0, 2 * np.pi, (4, 5))
    a = rng.uniform(0.5, 1.0, (4, 5))
    u = np.stack([np.sum(a[j] * np.sin(2 * np.pi * f[j] * t[:, None] + ph[j]), axis=1) for j in range(4)], axis=1)
    u = amplitude * u / np.max(np.abs(u))
    period = 4.0
    stop = (t % period) > period * (1 - zero_fraction)
    u[stop] = 0.0
    return u


@functools.partial(jax.jit, static_argnames=("n_steps", "zero_power", "kind"))
def _simulate(params, steps, motor_vals, n_steps, zero_power, kind):
    """The rollout with the actuator driven by ``steps`` (n_steps, 4), one held input per integration step."""
    if kind == "duty":
        G, kt, ke, Ra, V = motor_vals
        act = actuators.DCMotor(G=G, k_t=kt, k_e=ke, R_a=Ra, V=V, zero_power=zero_power)
    else:
        act = actuators.Current(G=motor_vals[0], k_t=motor_vals[1])
    ctrl = actuators.drive(act, controls.Samples(steps))
    return mecjax.rollout(params, mecjax.State.zeros(), ctrl, DT, n_steps=n_steps, model="rigid")


def log(seed=0, *, kind="duty", rate=40.0, jitter=0.2, stale=0.02, delay=0.02, duration=20.0,
        zero_power="brake", voltage=12.0, motor_known=True, pose_noise=0.0, twist=True, sidecar_zero_power=None):
    """A simulated log and its truth.

    Args:
        seed: random seed.
        kind: ``"duty"`` (DC motor, duty times ``voltage``) or ``"current"`` (currents [A]).
        rate, jitter: mean sample rate [Hz] and the intervals' relative jitter (uniform).
        stale: fraction of rows repeated (stale) after the first second.
        delay: input delay [s] (whole milliseconds).
        duration: [s].
        zero_power: the driver's ``"brake"`` or ``"coast"``.
        motor_known: write the motor constants into the sidecar (else ``null``).
        pose_noise: sd of white noise on x, y [m] (beta: the same in rad / 0.2 m).
        twist: log the body twist as well as the pose.
        sidecar_zero_power: the sidecar's ``zero_power`` (default: not given).

    Returns:
        ``(recording, truth)``: truth has the RobotParams fields, ``k_v``, ``b_emf`` (or ``k_i``) and ``delay``.
    """
    rng = np.random.default_rng(seed)
    p = mecjax.RobotParams.competition()
    mp = MotorParams.gobilda_5203_312rpm()
    ms = sample_times(duration, rate, jitter, rng)
    t = ms * DT
    u = excitation(t, rng, amplitude=0.6 if kind == "duty" else 3.0)
    n_steps = int(round(duration / DT))
    steps = jnp.asarray(step_inputs(t, u, delay, n_steps, DT))
    if kind == "duty":
        vals = (mp.gear_ratio, mp.k_t, mp.k_e, mp.resistance, voltage)
    else:
        vals = (mp.gear_ratio, mp.k_t, 0.0, 1.0, 1.0)
    traj = _simulate(p, steps, tuple(float(v) for v in vals), n_steps, zero_power, kind)
    pose = np.array(traj.pose)[ms]
    phi_dot = np.asarray(traj.phi_dot)[ms]
    body = np.array(jax.vmap(lambda w: _body_twist(p, w))(jnp.asarray(phi_dot)))
    if pose_noise:
        pose = pose + rng.normal(0.0, pose_noise, pose.shape) * np.array([1.0, 1.0, 5.0])
    n = t.shape[0]
    stale_idx = np.zeros(0, int)
    if stale:
        cand = np.flatnonzero(t > 1.0)[:-2]
        stale_idx = np.sort(rng.choice(cand, size=max(1, int(round(stale * n))), replace=False))
        for k in stale_idx:
            pose[k] = pose[k - 1]
            body[k] = body[k - 1]
    motor = mp.to_sidecar() if motor_known else {k: None for k in ("gear_ratio", "k_t", "k_e", "resistance")}
    if sidecar_zero_power is not None:
        motor["zero_power"] = sidecar_zero_power
    geometry = dict(R=float(p.R), r=float(p.r), s_x=float(p.s_x), s_y=float(p.s_y), g=float(p.g))
    fields = dict(pose=pose, geometry=geometry, motor=motor, twist=body if twist else None)
    if kind == "duty":
        rec = Recording(t, duty=u, voltage=np.full(n, voltage), **fields)
    else:
        rec = Recording(t, current=u, **fields)
    truth = {k: float(getattr(p, k)) for k in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp")}
    G = mp.gear_ratio
    truth.update(k_v=G * mp.k_t / mp.resistance, b_emf=G**2 * mp.k_t * mp.k_e / mp.resistance, k_i=G * mp.k_t,
                 k_t=mp.k_t, k_e=mp.k_e, delay=delay, stale=stale_idx)
    return rec, truth


def _body_twist(p, phi_dot):
    """Body-frame ``[v_x, v_y, beta_dot]`` of the wheel speeds (no slip)."""
    return mecjax.kinematics.forward(p, phi_dot)


__all__ = ["log", "sample_times", "excitation"]
