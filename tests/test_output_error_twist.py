"""Output error reads odometry's body twist and a gyro's yaw rate (issue 13).

References, independent of output error: the twist by the paper's forward kinematics written out by
hand (eqs. (2.16)-(2.18)) from the simulated wheel speeds, and a duty log simulated by
``mecjax.rollout`` piece by piece (:func:`tests.test_output_error_actuators.reference`).
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax.recording import Recording
from identification.output_error import fit_output_error, parse_noise, simulate_outputs
from identification.output_error.data import _prepare
from identification.output_error.states import _GROUPS

from tests.test_output_error_actuators import DELAY, MOTOR, P, _duties, _times, reference

jax.config.update("jax_enable_x64", True)

# the data are made by the model with the ideal wheel: the geometry says so (no assumed lateral gain)
GEOMETRY = dict(R=float(P.R), r=float(P.r), s_x=float(P.s_x), s_y=float(P.s_y), g=float(P.g),
                lateral_gain=float(P.lateral_gain))


def _hand_twist(phi_dot):
    """(N, 3) [v_x, v_y, beta_dot] of wheel speeds (N, 4), eqs. (2.16)-(2.18) with rho = R + r, L = s_x + s_y
    (the competition robot's ideal rollers: lateral gain 1)."""
    rho, L = float(P.R + P.r), float(P.s_x + P.s_y)
    w1, w2, w3, w4 = phi_dot.T
    return np.stack([rho / 4 * (w1 + w2 + w3 + w4), rho / 4 * (-w1 + w2 + w3 - w4),
                     rho / (4 * L) * (-w1 + w2 - w3 + w4)], axis=1)


def _twist_log(n=121, meta=None, **groups):
    t = _times(n=n)
    u = _duties(t, stops=False)
    ref = reference(t, u, "duty", "brake")
    twist = _hand_twist(ref[:, 4:8])
    return t, u, ref, Recording(t, duty=u, voltage=np.full(t.shape, 12.0), twist=twist, yaw_rate=twist[:, 2].copy(),
                                geometry=GEOMETRY, meta={"hold": "zoh", **(meta or {})},
                                motor={**MOTOR.to_sidecar(), "zero_power": "brake"}, **groups)


def test_simulated_twist_and_yaw_rate_are_the_body_velocity_of_the_wheel_speeds():
    assert float(P.lateral_gain) == 1.0
    t, u, ref, rec = _twist_log(n=49)
    s0 = mecjax.State(jnp.asarray(ref[0, 8:]), jnp.asarray(ref[0, :4]), jnp.asarray(ref[0, 4:8]))
    sim = simulate_outputs(P, rec, state0=s0, delay=DELAY)
    np.testing.assert_allclose(sim["twist"], _hand_twist(sim["phi_dot"]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim["yaw_rate"], sim["twist"][:, 2], rtol=0, atol=0)
    # against the independent rollout's motion: RK4 at 1 ms sub-steps (the pose agrees to 3e-7 m)
    assert np.max(np.abs(sim["twist"] - rec.twist)) < 1e-5
    # the twist is the body-frame velocity: the pose's rate, rotated into the body frame (central differences)
    pose = sim["pose"]
    mid = slice(1, -1)
    vw = (pose[2:] - pose[:-2]) / (t[2:] - t[:-2])[:, None]
    c, s = np.cos(pose[mid, 2]), np.sin(pose[mid, 2])
    body = np.stack([c * vw[:, 0] + s * vw[:, 1], -s * vw[:, 0] + c * vw[:, 1], vw[:, 2]], axis=1)
    # (central differences at 40 Hz: 2.1 % of the rms twist, measured; the world-frame velocity: 30 % off)
    assert np.sqrt(np.mean((body - sim["twist"][mid]) ** 2)) < 0.05 * np.sqrt(np.mean(sim["twist"] ** 2))


def test_noise_free_twist_only_duty_log_is_fitted_exactly():
    """No pose, no encoders: the odometry twist and the gyro alone determine the parameters (the motor constants
    known, total mass fixed): the noise-free log returns the truth."""
    t, u, ref, rec = _twist_log()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = fit_output_error(rec, segments=2, delay=DELAY, fixed={"m_pc": float(P.m_pc)},
                               weights={"twist": 1e-6, "yaw_rate": 1e-6})
    truth = {"I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}
    for name, v in truth.items():
        assert abs(est.parameters[name].value / v - 1) < 1e-5, (name, est.parameters[name].value, v)
    assert set(est.fit["noise"]) == {"twist", "yaw_rate"}
    assert est.fit["groups"]["twist"]["rms"] < 1e-8


def test_sidecar_twist_and_yaw_rate_noise_are_the_weights():
    noise = {"twist_sd": [0.02, 0.03, 0.04], "yaw_rate_sd": 0.005}
    t, u, ref, rec = _twist_log(n=49, meta={"noise": noise})
    r = _prepare(rec, 0, "rigid", 2, None, P)
    w = r.w.reshape(-1, r.w.shape[-1])[: rec.n]
    from mecjax.recording import stale_rows

    keep = np.setdiff1d(np.arange(rec.n), stale_rows(rec))
    np.testing.assert_allclose(w[keep][:, _GROUPS["twist"]], np.tile([1 / 0.02, 1 / 0.03, 1 / 0.04], (keep.size, 1)))
    np.testing.assert_allclose(w[keep][:, _GROUPS["yaw_rate"]], 1 / 0.005)
    assert r.noise_source["twist"] == r.noise_source["yaw_rate"] == "sidecar"
    assert not np.any(w[:, _GROUPS["pose"]])  # no pose recorded: no weight
    # the caller's --noise wins over the sidecar
    given = _prepare(rec, 0, "rigid", 2, parse_noise(["twist=0.1,0.2,0.3"]), P)
    np.testing.assert_allclose(given.noise_sd["twist"], [0.1, 0.2, 0.3])
    assert given.noise_source["twist"] == "given" and given.noise_source["yaw_rate"] == "sidecar"


def test_parse_noise_takes_twist_and_yaw_rate():
    assert parse_noise(["twist=0.02,0.02,0.05", "yaw_rate=0.003"]) == {"twist": (0.02, 0.02, 0.05), "yaw_rate": 0.003}
    with pytest.raises(ValueError, match="yaw_rate takes 1 or 1"):
        parse_noise(["yaw_rate=0.1,0.2"])


def test_current_noise_counts_as_the_torque_noise_it_drives():
    """A current log with its current noise ``sd_i`` (sidecar) gives the covariance of the torque log
    ``tau = k_i i`` with torque noise ``k_i sd_i``: the same sandwich, the one through the actuator's sub-steps
    (current path), the other through the sample steps (torque path, an independent code path). On a uniform
    1 kHz log the sub-steps are the sample steps."""
    n, dt = 241, 1e-3
    t = np.arange(n) * dt
    i = 6.0 * _duties(t, seed=3)
    k_i = float(MOTOR.gear_ratio * MOTOR.k_t)
    sd_i = 0.05
    state = mecjax.State(jnp.array([0.1, -0.2, 0.3]), jnp.zeros(4), jnp.zeros(4))
    traj = mecjax.rollout(P, state, jnp.asarray(k_i * i[:-1]), dt, model="rigid")
    pose, phi_dot = np.asarray(traj.pose), np.asarray(traj.phi_dot)
    groups = dict(pose=pose, twist=_hand_twist(phi_dot), geometry=GEOMETRY)
    cur = Recording(t, current=i, meta={"hold": "zoh", "noise": {"current_sd": sd_i}}, motor=MOTOR.to_sidecar(),
                    **groups)
    tau = Recording(t, tau=k_i * i, meta={"hold": "zoh", "noise": {"torque_sd_total": k_i * sd_i}}, **groups)
    kw = dict(segments=1, init={"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)},
              weights={"pose": (1e-4, 1e-4, 1e-4), "twist": (1e-3, 1e-3, 1e-3)}, fixed={"m_pc": float(P.m_pc)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = fit_output_error(cur, **kw), fit_output_error(tau, **kw)
    assert a.extra["covariance"].startswith("sandwich") and b.extra["covariance"].startswith("sandwich")
    ca, cb = a.extra["cov_log"], b.extra["cov_log"]
    np.testing.assert_allclose(ca, cb, rtol=1e-5, atol=1e-9 * np.max(np.abs(cb)))
    # and the input noise counts: without it, the covariance is the variance factor's (here far smaller)
    quiet = cur.replace(meta={"hold": "zoh"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = fit_output_error(quiet, **kw)
    assert not c.extra["covariance"].startswith("sandwich")
    assert np.trace(c.extra["cov_log"]) < 1e-2 * np.trace(ca)
