"""Least squares on real-robot logs (issue 13): current and duty inputs through the motor model, irregular
time bases with stale rows, and the input delay, against the truth of short simulated logs (mecjax's rollout
with the DC motor in the loop, tests/actuated_logs.py) and hand values."""

import json
import math

import numpy as np
import pytest

from identification import actuation, differentiation
from identification.least_squares import centre_held_torques, fit_least_squares

import actuated_logs


@pytest.fixture(scope="module")
def duty_log():
    """13 kg robot, duty input, 40 Hz +-20 % jitter, 2 % stale rows, odometry pose and twist, 20 ms delay."""
    return actuated_logs.log(0, duration=12.0)


def rel(est, truth, name):
    return est.parameters[name].value / truth[name] - 1.0


# -- hand values ------------------------------------------------------------------------------------------


def test_held_average_against_quadrature():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.02, 0.03, 30))
    u = rng.normal(size=(30, 2))
    grid = np.linspace(t[0], t[-1], 30)
    # uniform grid on the sample times, no delay: the mean of neighbours (centre_held_torques)
    tu = np.arange(30) * 0.025
    np.testing.assert_allclose(actuation.held_average(tu, u, tu), centre_held_torques(np.c_[u, u]).reshape(30, 4)[:, :2],
                               rtol=1e-12, atol=1e-12)
    # any grid and delay: the cell mean of the delayed step function, by fine quadrature
    d = 0.0137
    out = actuation.held_average(t, u, grid, d)
    h = grid[1] - grid[0]
    for g in (3, 11, 20):
        s = np.linspace(grid[g] - h / 2, grid[g] + h / 2, 200001)
        k = np.clip(np.searchsorted(t, s - d, side="right") - 1, 0, 29)
        np.testing.assert_allclose(out[g], u[k].mean(axis=0), rtol=0, atol=2e-4)


def test_stencil_average_against_quadrature():
    """The held input through the acceleration's stencil: the window means a difference of speeds is."""
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.02, 0.03, 40))
    u = rng.normal(size=(40, 2))
    h = 0.025
    grid = t[0] + h * np.arange(int((t[-1] - t[0]) / h))
    d = 0.0137

    def held(s):
        return u[np.clip(np.searchsorted(t, s - d, side="right") - 1, 0, 39)]

    def mean(g, a, b, n=200001):  # the held, delayed input's mean over [grid[g] + a, grid[g] + b], fine quadrature
        return held(np.linspace(grid[g] + a, grid[g] + b, n)).mean(axis=0)

    c = actuation.stencil_average(t, u, grid, d, "central", 1)
    f = actuation.stencil_average(t, u, grid, d, "five_point", 1)
    c2 = actuation.stencil_average(t, u, grid, d, "central", 2)
    for g in (5, 17, 30):
        np.testing.assert_allclose(c[g], mean(g, -h, h), atol=2e-4)
        np.testing.assert_allclose(f[g], 4 / 3 * mean(g, -h, h) - 1 / 3 * mean(g, -2 * h, 2 * h), atol=2e-4)
        # two central differences: the triangle of half-width 2h (the mean of the means over [s - h, s + h])
        s = np.linspace(grid[g] - h, grid[g] + h, 2001)
        tri = np.mean([held(np.linspace(x - h, x + h, 2001)).mean(axis=0) for x in s], axis=0)
        np.testing.assert_allclose(c2[g], tri, atol=2e-3)
    with pytest.raises(ValueError, match="stencil must be one of"):
        actuation.stencil_average(t, u, grid, d, "spline", 1)


def test_actuation_cases_and_derived_constants():
    G, kt, ke, Ra = 19.2, 0.0135, 0.0186, 1.3
    full = dict(gear_ratio=G, k_t=kt, k_e=ke, resistance=Ra)
    a = actuation.actuation("duty", full)
    assert a.names == () and math.isclose(a.known["k_v"], G * kt / Ra) and math.isclose(a.known["b_emf"], G**2 * kt * ke / Ra)
    assert actuation.actuation("duty", {**full, "k_e": None}).names == ("b_emf",)
    r = actuation.actuation("duty", {**full, "k_t": None})
    assert r.names == ("k_v",) and math.isclose(r.ratio, G * ke)
    both = actuation.actuation("duty", {**full, "k_t": None, "k_e": None})
    assert both.names == ("k_v", "b_emf")
    k_v, b = G * kt / Ra, G**2 * kt * ke / Ra
    dc = actuation.derived_constants(both, {"k_v": k_v, "b_emf": b})
    assert math.isclose(dc["k_t"], kt) and math.isclose(dc["k_e"], ke)
    assert math.isclose(actuation.derived_constants(r, {"k_v": k_v})["k_t"], kt)
    cur = actuation.actuation("current", {"gear_ratio": G, "k_t": None}, efficiency=0.9)
    assert cur.names == ("k_i",)
    assert math.isclose(actuation.derived_constants(cur, {"k_i": G * kt * 0.9})["k_t"], kt)
    assert actuation.actuation("current", {"gear_ratio": G, "k_t": kt}, 0.9).known == {"k_i": pytest.approx(G * kt * 0.9)}
    # coast: no back-EMF torque over the zero-duty part of a cell
    rec, _ = actuated_logs.log(9, duration=10.0, stale=0.0, jitter=0.0, rate=50.0, delay=0.0)
    grid = rec.t
    w = np.ones((grid.size, 4))
    coast = actuation.input_terms(rec, grid, w, zero_power="coast")["emf"]
    brake = actuation.input_terms(rec, grid, w, zero_power="brake")["emf"]
    on = (rec.duty != 0).astype(float)
    np.testing.assert_allclose(coast[1:], -0.5 * (on[1:] + on[:-1]))
    np.testing.assert_allclose(brake, -1.0)


def test_sidecar_efficiency_scales_the_current_torque_and_is_validated():
    G, kt = 19.2, 0.0135
    motor = {"gear_ratio": G, "k_t": kt, "efficiency": 0.8}
    assert actuation.actuation("current", motor).known["k_i"] == pytest.approx(G * kt * 0.8)
    assert actuation.actuation("current", motor, efficiency=0.5).known["k_i"] == pytest.approx(G * kt * 0.5)
    assert actuation.actuation("current", {"gear_ratio": G, "k_t": kt, "efficiency": None}).efficiency == 1.0
    rec, _ = actuated_logs.log(3, duration=2.0, kind="current", rate=50.0, stale=0.0)
    with pytest.raises(ValueError, match=r"\['efficiency'\].*\(0, 1\]"):
        rec.replace(motor={"gear_ratio": G, "k_t": kt, "efficiency": 1.2})


def test_wheel_motion_irregular_and_stale_against_the_truth(duty_log):
    rec, truth = duty_log
    motion = differentiation.wheel_motion(rec, source="twist")
    assert motion.resampled and motion.stale.size == truth["stale"].size
    np.testing.assert_array_equal(motion.stale, truth["stale"])
    # the grid is uniform at the mean rate; rows in stale gaps are marked
    assert np.allclose(np.diff(motion.t), np.diff(motion.t).mean()) and motion.missing.sum() >= truth["stale"].size
    # the wheel speeds against the truth's (the kinematics of the logged twist at fresh samples)
    import mecjax

    p = mecjax.RobotParams.competition()
    fresh = np.setdiff1d(np.arange(rec.n), truth["stale"])
    import jax

    w_true = np.asarray(jax.vmap(lambda v: mecjax.kinematics.inverse(p, v))(rec.twist[fresh]))
    w_grid = np.stack([np.interp(rec.t[fresh], motion.t, motion.phi_dot[:, j]) for j in range(4)], axis=1)
    inner = (rec.t[fresh] > 1.5) & (rec.t[fresh] < rec.t[-1] - 1.5)
    err = np.sqrt(np.mean((w_grid - w_true)[inner] ** 2)) / np.sqrt(np.mean(w_true[inner] ** 2))
    assert err < 0.05  # the 5 Hz filter rounds off the response to the duty steps


# -- fits against the truth --------------------------------------------------------------------------------


def test_duty_known_motor_irregular_stale(duty_log):
    rec, truth = duty_log
    est = fit_least_squares(rec, delay=0.02)
    for name in ("m_pc", "I_pc", "f"):
        assert abs(rel(est, truth, name)) < 0.03, (name, est.parameters[name])
    r0 = est.fit["recordings"][0]
    assert r0["stale_rows"] == truth["stale"].size and r0["rows_dropped"] >= truth["stale"].size
    assert r0["resampled"] and r0["input"]["kind"] == "duty"
    zp = r0["zero_power"]  # the driver brakes; the sidecar does not say
    assert zp["value"] == "brake" and not zp["given"]
    assert zp["residual_rms"]["brake"] < 0.5 * zp["residual_rms"]["coast"]
    assert est.extra["delay"] == {"value": 0.02, "stderr": 0.0, "ci95": [0.02, 0.02], "fixed": True}
    assert any("stale rows" in w for w in est.warnings)


def test_delay_auto_recovers_20_ms(duty_log):
    rec, truth = duty_log
    est = fit_least_squares(rec, delay="auto", fixed={"m_pc": truth["m_pc"]})
    d = est.extra["delay"]
    assert abs(d["value"] - 0.02) < 0.002, d
    assert d["ci95"][0] < 0.02 < d["ci95"][1] and d["ci95"][1] - d["ci95"][0] < 0.004
    # the profile: the residual at the truth is far below the residual without a delay
    prof = d["profile"]
    assert prof["residual_ss"][0] > 2 * min(prof["residual_ss"])
    assert est.parameters["delay"].value == pytest.approx(d["value"])


def test_duty_unknown_motor_confounded_unless_a_mass_is_weighed():
    rec, truth = actuated_logs.log(1, duration=12.0, motor_known=False, rate=100.0)
    with pytest.raises(ValueError, match="torque scale and the mass scale are confounded"):
        fit_least_squares(rec, delay=0.02)
    est = fit_least_squares(rec, delay=0.02, fixed={"m_pc": truth["m_pc"]})
    for name in ("k_v", "b_emf", "I_pc"):
        if name != "I_pc":  # with the torque scale free, I_pc is determined much less well (+-8 % here)
            assert abs(rel(est, truth, name)) < 0.05, (name, est.parameters[name])
        lo, hi = est.parameters[name].ci95
        assert lo <= truth[name] <= hi, (name, est.parameters[name], truth[name])
    assert "k_t" not in est.parameters  # nothing known to split k_v = G k_t / R_a


def test_coast_is_chosen_for_a_coasting_driver():
    rec, truth = actuated_logs.log(2, duration=10.0, zero_power="coast", stale=0.0)
    est = fit_least_squares(rec, delay=0.02)
    zp = est.fit["recordings"][0]["zero_power"]
    assert zp["value"] == "coast" and zp["residual_rms"]["coast"] < 0.5 * zp["residual_rms"]["brake"]
    assert abs(rel(est, truth, "I_pc")) < 0.03


def test_current_input_unknown_torque_constant():
    rec, truth = actuated_logs.log(3, duration=10.0, kind="current", rate=200.0, stale=0.0,
                                   motor_known=False)
    rec = rec.replace(motor={"gear_ratio": 19.2, "k_t": None})
    est = fit_least_squares(rec, delay=0.02, fixed={"m_pc": truth["m_pc"]})
    assert abs(rel(est, truth, "k_i")) < 0.01 and abs(rel(est, truth, "k_t")) < 0.01
    assert abs(rel(est, truth, "I_pc")) < 0.01


def test_20_hz_works():
    rec, truth = actuated_logs.log(4, duration=10.0, rate=20.0)
    est = fit_least_squares(rec, delay=0.02)
    for name in ("m_pc", "I_pc", "f"):
        assert abs(rel(est, truth, name)) < 0.06, (name, est.parameters[name])


def test_viscous_friction_competes_with_back_emf():
    rec, truth = actuated_logs.log(1, duration=10.0, motor_known=False, rate=100.0, stale=0.0)
    est = fit_least_squares(rec, delay=0.02, fixed={"m_pc": truth["m_pc"]}, friction="coulomb-viscous",
                            shared_friction=True)
    assert any("only their sum" in w and "zero_power is not determined" in w for w in est.warnings)
    # the truth brakes (b_emf = 0.071, no viscous friction); coasting with b = b_emf explains it as well
    b, b_emf = est.parameters["b"].value, est.parameters["b_emf"].value
    assert abs((b + b_emf) / truth["b_emf"] - 1.0) < 0.1
    # neither is determined alone, whatever the rounding of the two equal residuals: the tie is coasting
    assert not est.parameters["b_emf"].identifiable and not est.parameters["b"].identifiable
    assert all("only b + b_emf is determined" in est.parameters[n].note for n in ("b", "b_emf"))
    zp = est.fit["recordings"][0]["zero_power"]
    assert "not determined" in zp["note"] and zp["value"] == "coast"


def test_cli_delay_auto_writes_the_delay(tmp_path, duty_log):
    from mecjax.cli import main
    from mecjax.recording import save

    rec, truth = duty_log
    save(rec, tmp_path / "duty.npz")
    out = tmp_path / "fit"
    assert main(["identify", str(tmp_path / "duty.npz"), "--delay", "auto", "--out", str(out), "--no-figures",
                 "--quiet"]) == 0
    r = json.loads((out / "result.json").read_text())
    assert abs(r["delay"]["value"] - 0.02) < 0.002 and not r["delay"]["fixed"]
    assert r["parameters"]["delay"]["ci95"][0] < 0.02 < r["parameters"]["delay"]["ci95"][1]
    assert main(["identify", str(tmp_path / "duty.npz"), "--delay", "soon", "--out", str(tmp_path / "x")]) == 2


def test_torque_recording_is_the_motor_model():
    import jax
    import jax.numpy as jnp

    import mecjax
    from mecjax import actuators
    from mecjax.params import MotorParams

    rec, truth = actuated_logs.log(9, duration=10.0, jitter=0.0, stale=0.0, delay=0.02)
    est = fit_least_squares(rec, delay=0.02)
    from identification.fitted import fitted_system, torque_recording

    tr = torque_recording(fitted_system(est, rec), rec)
    assert tr.input_kind == "tau" and tr.meta["hold"] == "zoh" and np.array_equal(tr.t, rec.t)
    # the DC motor's torque at the true wheel speeds, with the duty logged 20 ms (= 0.5 sample) earlier
    p = mecjax.RobotParams.competition()
    m = MotorParams.gobilda_5203_312rpm()
    motor = actuators.DCMotor(G=m.gear_ratio, k_t=m.k_t, k_e=m.k_e, R_a=m.resistance, V=12.0)
    w = jax.vmap(lambda v: mecjax.kinematics.inverse(p, v))(jnp.asarray(rec.twist))
    k = np.clip(np.searchsorted(rec.t, rec.t - 0.02, side="right") - 1, 0, rec.n - 1)
    hand = np.asarray(jax.vmap(motor.torque)(jnp.asarray(rec.duty[k]), w))
    inner = slice(40, -40)
    err = np.sqrt(np.mean((tr.tau - hand)[inner] ** 2)) / np.sqrt(np.mean(hand[inner] ** 2))
    # the back-EMF is taken from the fit's 5 Hz zero-phase filtered speeds: against the motor at the true
    # speeds filtered by SciPy's forward-backward Butterworth directly, the recording is exact ...
    from scipy import signal

    w_f = signal.sosfiltfilt(signal.butter(4, 5.0, fs=40.0, output="sos"), np.asarray(w), axis=0)
    hand_f = np.asarray(jax.vmap(motor.torque)(jnp.asarray(rec.duty[k]), jnp.asarray(w_f)))
    err_f = np.sqrt(np.mean((tr.tau - hand_f)[inner] ** 2)) / np.sqrt(np.mean(hand_f[inner] ** 2))
    assert err_f < 1e-6
    # ... and against the true speeds it is off by no more than the filter's rounding of the braking stops
    # (0.0500006 on this log, where the held duty switches exactly at t_k + delay)
    filt = np.sqrt(np.mean((hand_f - hand)[inner] ** 2)) / np.sqrt(np.mean(hand[inner] ** 2))
    assert err < filt + 1e-6 and filt < 0.06
