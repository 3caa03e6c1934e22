"""Output error with the actuator in the loop (issue 13): current and duty recordings, delay, brake and coast.

The reference is independent of output error's sub-steps: ``mecjax.rollout``
of ``actuators.drive(DCMotor or Current, constant input)``, one rollout per
*piece* of the recorded time base over which the delayed, held input is
constant (the pieces cut at the sample times and at the delayed input times),
chained in Python. The sample times are irregular floats (on no grid), the
delay is no multiple of anything.
"""

from __future__ import annotations

import functools
import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import actuators
from mecjax.params import MotorParams
from mecjax.recording import Recording
from identification.output_error import fit_output_error, inputs, simulate_outputs

jax.config.update("jax_enable_x64", True)

P = mecjax.RobotParams.competition()
MOTOR = MotorParams.gobilda_5203_312rpm()
G, KT, KE, RA = MOTOR.gear_ratio, MOTOR.k_t, MOTOR.k_e, MOTOR.resistance
K_V, B_EMF, K_I = G * KT / RA, G**2 * KT * KE / RA, G * KT
DELAY = 0.0137  # [s]
SUB = 32  # reference sub-steps per piece (~0.4 ms)


@functools.partial(jax.jit, static_argnames=("kind", "zero_power"))
def _piece(params, state, u, h, kind, zero_power):
    """One piece of constant input ``u``: ``SUB`` RK4 steps of ``h`` with the actuator in the loop."""
    act = (actuators.DCMotor(G, KT, KE, RA, V=12.0, zero_power=zero_power) if kind == "duty"
           else actuators.Current(G, KT))
    traj = mecjax.rollout(params, state, actuators.drive(act, u), h, n_steps=SUB, model="rigid")
    return mecjax.State(traj.pose[-1], traj.phi[-1], traj.phi_dot[-1])


def reference(t, u, kind="duty", zero_power="brake", delay=DELAY, params=P, state0=None):
    """States (N, 11) ``[phi, phi_dot, pose]`` at the sample times: the input logged at ``t_k`` acts on
    ``[t_k + delay, t_k+1 + delay)`` (the first row's before ``t_0 + delay``)."""
    cuts = sorted(set(t.tolist()) | {s for s in (t + delay).tolist() if t[0] < s < t[-1]})
    state = state0 or mecjax.State(jnp.array([0.1, -0.2, 0.3]), jnp.zeros(4), jnp.zeros(4))
    out = {float(t[0]): state}
    for a, b in zip(cuts[:-1], cuts[1:]):
        k = max(0, int(np.searchsorted(t + delay, a, side="right")) - 1)  # the input acting on [a, b)
        state = _piece(params, state, jnp.asarray(u[k]), (b - a) / SUB, kind, zero_power)
        out[b] = state
    return np.array([np.concatenate([out[float(s)].phi, out[float(s)].phi_dot, out[float(s)].pose]) for s in t])


def _times(n=49, rate=40.0, jitter=0.2, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([[0.0], np.cumsum(rng.uniform(1 - jitter, 1 + jitter, n - 1) / rate)])


def _duties(t, seed=1, stops=False):
    rng = np.random.default_rng(seed)
    f, ph = rng.uniform(0.3, 1.5, (4, 3)), rng.uniform(0, 2 * np.pi, (4, 3))
    u = 0.25 * np.stack([np.sin(2 * np.pi * f[j] * t[:, None] + ph[j]).sum(1) for j in range(4)], 1)
    if stops:  # exactly zero on every wheel: the driver brakes or coasts
        u[((t > 0.45) & (t < 0.75)) | ((t > 2.0) & (t < 2.3))] = 0.0
    return u


def _recording(t, u, states, kind="duty", motor=None):
    # made by the model with the ideal wheel: the geometry says so (no assumed lateral gain)
    geometry = dict(R=float(P.R), r=float(P.r), s_x=float(P.s_x), s_y=float(P.s_y), g=float(P.g),
                    lateral_gain=float(P.lateral_gain))
    body = np.array(jax.vmap(lambda w: mecjax.kinematics.forward(P, w))(jnp.asarray(states[:, 4:8])))
    inputs = dict(duty=u, voltage=np.full(t.shape, 12.0)) if kind == "duty" else dict(current=u)
    return Recording(t, pose=states[:, 8:], twist=body, geometry=geometry, meta={"hold": "zoh"},
                     motor=MOTOR.to_sidecar() if motor is None else motor, **inputs)


@pytest.mark.parametrize("kind,zero_power", [("duty", "brake"), ("duty", "coast"), ("current", "brake")])
def test_simulation_is_the_rollout_with_the_actuator_on_irregular_times(kind, zero_power, monkeypatch):
    t = _times()
    u = _duties(t, stops=True) * (1.0 if kind == "duty" else 8.0)
    ref = reference(t, u, kind, zero_power)
    rec = _recording(t, u, ref, kind, {**MOTOR.to_sidecar(), "zero_power": zero_power})
    s0 = mecjax.State(jnp.asarray(ref[0, 8:]), jnp.asarray(ref[0, :4]), jnp.asarray(ref[0, 4:8]))
    sim = simulate_outputs(P, rec, state0=s0, delay=DELAY)
    err = np.max(np.abs(sim["pose"] - ref[:, 8:]))
    assert err < 3e-7, err  # RK4 at output error's 1 ms sub-steps (measured 1.2e-8 to 1.3e-7 m)
    assert np.max(np.abs(sim["phi_dot"] - ref[:, 4:8])) < 1e-5
    if kind == "duty" and zero_power == "brake":  # finer sub-steps converge to the reference (measured 3e-10 m)
        monkeypatch.setattr(inputs, "MAX_SUBSTEP", 5e-4)
        fine = simulate_outputs(P, rec, state0=s0, delay=DELAY)
        assert np.max(np.abs(fine["pose"] - ref[:, 8:])) < 3e-9
    # the same without the delay, or braking where the driver coasts, is visibly another motion
    other = simulate_outputs(P, rec, state0=s0, delay=0.0)
    assert np.max(np.abs(other["pose"] - ref[:, 8:])) > 1e-4
    if kind == "duty":
        flipped = rec.replace(motor={**rec.motor, "zero_power": "brake" if zero_power == "coast" else "coast"})
        assert np.max(np.abs(simulate_outputs(P, flipped, state0=s0, delay=DELAY)["pose"] - ref[:, 8:])) > 1e-4


def _fit(rec, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_output_error(rec, segments=2, weights={"pose": (1e-6, 1e-6, 1e-6)}, **kw)  # noise-free data


@pytest.mark.parametrize("zero_power", ["brake", "coast"])
def test_noise_free_duty_log_is_fitted_exactly_with_the_back_emf_identified(zero_power):
    """k_e unknown (null): output error fits b_emf (and every physical parameter) with the duty's back-EMF
    in the loop; the driver's zero-power mode comes from least squares' choice (not in the sidecar)."""
    t = _times(n=121)
    u = _duties(t, stops=True)
    ref = reference(t, u, "duty", zero_power)
    rec = _recording(t, u, ref, "duty", {**MOTOR.to_sidecar(), "k_e": None})
    from identification.least_squares import fit_least_squares

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ls = fit_least_squares(rec, delay=DELAY)
    est = _fit(rec, init=ls)
    assert est.extra["delay"]["value"] == pytest.approx(DELAY) and "least squares" in est.extra["delay"]["source"]
    zp = est.fit["recordings"][0]["zero_power"]
    assert zp["value"] == zero_power, zp
    truth = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f), "b_emf": B_EMF}
    for name, v in truth.items():  # I_k enters m_e = m_pc + 4 I_k / rho^2 at 4 %: 1e-8 m of RK4 is 1e-5 of it
        pe = est.parameters[name]
        assert pe.identifiable and abs(pe.value / v - 1) < (2e-5 if name == "I_k" else 1e-6), (name, pe.value, v)
    assert "identified by output error" in est.fit["input_parameters"]["b_emf"]
    assert "known" in est.fit["input_parameters"]["k_v"]


def test_unknown_motor_with_voltage_input_confounds_the_torque_and_mass_scales():
    """Every motor constant unknown, no mass weighed: scaling the masses, inertias, friction, k_v and b_emf
    together leaves the motion unchanged, so that direction is held and reported; the ratios are determined
    (b_emf / k_v = G k_e exactly). (A weighed m_pc separates the scale only through the rigid model's Coriolis
    term m_pc beta_dot [-v_y, v_x], too weakly excited by this short log to test here.)"""
    t = _times(n=121)
    u = _duties(t)
    ref = reference(t, u)
    rec = _recording(t, u, ref, "duty", {k: None for k in ("gear_ratio", "k_t", "k_e", "resistance")})
    start = {"m_pc": 10.0, "I_pc": 0.2, "I_k": 3e-4, "f": 3e-3, "k_v": 0.15, "b_emf": 0.05}
    est = _fit(rec, init=start, delay=DELAY)
    assert not est.parameters["m_pc"].identifiable and not est.parameters["k_v"].identifiable
    assert any("not determined" in w for w in est.warnings)
    values = est.extra["values"]
    assert abs(values["b_emf"] / values["k_v"] / (G * KE) - 1) < 1e-6
    assert abs(values["m_pc"] * values["f"] / values["k_v"] / (float(P.m_pc) * float(P.f) / K_V) - 1) < 1e-5


def test_current_log_with_coulomb_and_viscous_friction_fitted_exactly():
    """Current input through Current(G, k_t) in the loop, gearbox Coulomb and viscous friction in the truth
    and the fit (the loss family with the actuator)."""
    from mecjax.losses import Losses

    truth = P.replace(losses=Losses(tau_c=jnp.full(4, 0.06), b=jnp.full(4, 0.004), d=jnp.zeros(3)))
    t = _times(n=121)
    u = _duties(t) * 8.0
    ref = reference(t, u, "current", params=truth)
    rec = _recording(t, u, ref, "current")
    start = {"m_pc": 12.0, "I_pc": 0.2, "I_k": 3e-4, "f": 2e-3, "tau_c": 0.05, "b": 0.003}
    est = _fit(rec, init=start, delay=DELAY, friction="coulomb-viscous", shared_friction=True)
    n_f = float(P.m_pc) * float(P.g) / 4 * float(P.f)  # the rolling law's N f joins the Coulomb moment
    for name, v in (("m_pc", float(P.m_pc)), ("tau_c", 0.06 + n_f), ("b", 0.004), ("I_pc", float(P.I_pc))):
        pe = est.parameters[name]
        assert pe.identifiable and abs(pe.value / v - 1) < 1e-5, (name, pe.value, v)
    assert est.fit["recordings"][0]["input"]["kind"] == "current"


def test_cli_output_error_takes_a_fixed_delay(tmp_path):
    """--delay SECONDS is held as given (--delay auto, estimated: tests/test_output_error_delay.py)."""
    from mecjax.cli import main

    t = _times(n=121)
    u = _duties(t)
    rec = _recording(t, u, reference(t, u), "duty")
    path = tmp_path / "duty.npz"
    from mecjax.recording import save

    save(rec, path)
    rc = main(["identify", str(path), "--method", "output-error", "--delay", str(DELAY), "--out",
               str(tmp_path / "b"), "--no-figures", "--segments", "2", "--quiet"])
    assert rc == 0
    res = json.loads((tmp_path / "b" / "result.json").read_text())
    assert res["delay"]["value"] == pytest.approx(DELAY) and res["delay"]["source"] == "given"
    assert res["fit"]["recordings"][0]["input"]["kind"] == "duty"
    assert abs(res["parameters"]["m_pc"]["value"] / float(P.m_pc) - 1) < 1e-4
