"""k-step-ahead prediction (identification.prediction) against independent values: closed-form motion
of a robot pushed from rest (torque, and a DC motor whose back-EMF is in the loop), the constant-velocity
baseline on a constant-velocity log, and the true model on noise-free logs simulated at a finer step."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import prediction as P
from mecjax import actuators
from mecjax.recording import Recording

MOTOR = {"gear_ratio": 19.2, "k_t": 0.0111, "k_e": 0.0111, "resistance": 2.3}


def _geometry(p):
    return {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}


def _at_rest(p, n=41, dt=0.025, **inputs):
    """A log of a robot that stands still at the origin (pose and wheel speeds zero) under ``inputs``."""
    t = np.arange(n) * dt
    return Recording(t=t, pose=np.zeros((n, 3)), phi_dot=np.zeros((n, 4)), geometry=_geometry(p), **inputs)


def test_horizon_keys_and_parsing():
    assert [P.horizon_key(h) for h in (0.25, 0.5, 1)] == ["0.25", "0.5", "1.0"]
    assert P.parse_horizons("0.25,0.5,1") == (0.25, 0.5, 1.0)
    for bad in ("0.25,,1", "0.5,-1", "a", "0.5,nan"):
        with pytest.raises(ValueError, match="--horizons: item"):
            P.parse_horizons(bad)


def test_hand_values_torque_from_rest(params):
    """The log says the robot stood still while pushed: the model's error at H is its closed-form travel
    ``a H^2 / 2`` (forward push) and turn ``alpha H^2 / 2`` (turning torques); the baseline's is 0."""
    p = params.replace(f=0.0)
    c = 0.02
    rho, L = float(p.rho), float(p.L)
    m_e = float(p.m_pc) + 4 * float(p.I_k) / rho**2
    I_e = float(p.I_pc) + 4 * float(p.I_k) * L**2 / rho**2
    H = (0.25, 0.5)
    push = P.predict(p, _at_rest(p, tau=np.full((41, 4), c)), H, max_starts=8)
    turn = P.predict(p, _at_rest(p, tau=np.tile([-c, c, -c, c], (41, 1))), H, max_starts=8)
    for h in H:
        key = P.horizon_key(h)
        a, alpha = 4 * c / (rho * m_e), 4 * c * L / (rho * I_e)
        np.testing.assert_allclose(push["prediction"][key]["position_rms_m"], a * h**2 / 2, rtol=1e-9)
        assert push["prediction"][key]["heading_rms_rad"] < 1e-12
        np.testing.assert_allclose(turn["prediction"][key]["heading_rms_rad"], alpha * h**2 / 2, rtol=1e-9)
        assert turn["prediction"][key]["position_rms_m"] < 1e-12
        assert push["baseline"][key]["position_rms_m"] == 0.0
        # every start whose horizon ends inside the 1 s log counts
        assert push["prediction"][key]["n_starts"] == 8
    assert push["prediction_setup"]["inputs"].startswith("recorded torques")


@pytest.mark.parametrize("zero_power", ["brake", "coast"])
def test_hand_values_dc_motor_in_the_loop(params, zero_power):
    """Constant duty from rest: the speed rises as ``v_inf (1 - exp(-t/T))`` (back-EMF damping), so the
    travel is ``v_inf (H - T (1 - exp(-H/T)))``; a replayed stall torque would give ``a H^2 / 2``."""
    p = params.replace(f=0.0)
    u, V = 0.3, 12.0
    n = 41
    rec = _at_rest(p, duty=np.full((n, 4), u), voltage=np.full(n, V), motor={**MOTOR, "zero_power": zero_power})
    out = P.predict(p, rec, (0.5,), max_starts=6)
    G, kt, ke, Ra = (MOTOR[k] for k in ("gear_ratio", "k_t", "k_e", "resistance"))
    rho = float(p.rho)
    m_e = float(p.m_pc) + 4 * float(p.I_k) / rho**2
    A = 4 * G * kt * u * V / (rho * Ra * m_e)
    B = 4 * G**2 * kt * ke / (rho**2 * Ra * m_e)
    v_inf, T, H = A / B, 1 / B, 0.5
    hand = v_inf * (H - T * (1 - math.exp(-H / T)))
    np.testing.assert_allclose(out["prediction"]["0.5"]["position_rms_m"], hand, rtol=1e-6)
    assert hand < 0.5 * A * H**2  # the back-EMF matters at this horizon
    assert "DC motor in the loop" in out["prediction_setup"]["inputs"]
    # coasting at zero duty: no torque at all, the robot stays where it is
    if zero_power == "coast":
        still = P.predict(p, rec.replace(duty=np.zeros((n, 4))), (0.5,), max_starts=6)
        assert still["prediction"]["0.5"]["position_rms_m"] == 0.0


def test_constant_velocity_log_gives_zero_baseline(params):
    """A log moving at constant world velocity and yaw rate (irregular time stamps, odometry twist as the
    velocity): the baseline predicts it exactly; the model (pushed by no torque, braked by friction) not."""
    rng = np.random.default_rng(0)
    n = 60
    t = np.cumsum(np.r_[0.0, 0.025 * (1 + 0.2 * rng.uniform(-1, 1, n - 1))])
    v = np.array([0.3, -0.1, 0.4])
    pose = np.array([1.0, 2.0, 0.5]) + t[:, None] * v
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    twist = np.stack([c * v[0] + s * v[1], -s * v[0] + c * v[1], np.full(n, v[2])], 1)
    rec = Recording(t=t, tau=np.zeros((n, 4)), pose=pose, twist=twist, geometry=_geometry(params))
    out = P.predict(params, rec, (0.25, 1.0), max_starts=10)
    for key in ("0.25", "1.0"):
        assert out["baseline"][key]["position_rms_m"] < 1e-12
        assert out["baseline"][key]["heading_rms_rad"] < 1e-12
        assert out["prediction"][key]["position_rms_m"] > 1e-3
    assert out["prediction_setup"]["state_from"] == "twist"


def _duty_log(p, delay, zero_power="brake", n=101, dt=0.02, fine=5e-4, seed=1):
    """A duty-driven log at 50 Hz simulated at a 0.5 ms step (zero-order-held duties, input delay)."""
    rng = np.random.default_rng(seed)
    duty = np.clip(np.cumsum(rng.normal(0, 0.15, (n, 4)), axis=0), -0.8, 0.8)
    duty[30:40] = 0.0  # a stop: brake or coast
    V = 11.5 + 0.5 * np.sin(np.arange(n) * dt)
    t_s = jnp.asarray(np.arange(n) * dt)
    u = jnp.asarray(duty * V[:, None])

    def applied(t):  # the sample in force at t - delay (the fine steps land on the sample edges)
        i = jnp.clip(jnp.floor((t - delay) / dt + 1e-6).astype(int), 0, n - 1)
        return u[i]

    motor = actuators.DCMotor(MOTOR["gear_ratio"], MOTOR["k_t"], MOTOR["k_e"], MOTOR["resistance"], V=1.0,
                              zero_power=zero_power)
    every = int(round(dt / fine))
    tr = mecjax.rollout(p, mecjax.State.zeros(), actuators.drive(motor, applied), fine, n_steps=(n - 1) * every,
                        save_every=every)
    return Recording(t=np.asarray(tr.t), duty=duty, voltage=V, pose=np.asarray(tr.pose), phi=np.asarray(tr.phi),
                     phi_dot=np.asarray(tr.phi_dot), geometry=_geometry(p),
                     motor={**MOTOR, "zero_power": zero_power})


def test_true_model_predicts_a_noise_free_duty_log(params):
    """The true parameters, delay and motor predict a duty-driven log (simulated at a finer step) to
    within the steps' error; a wrong delay or zero-power mode predicts it worse; the baseline far worse."""
    rec = _duty_log(params, delay=0.03)
    good = P.predict(params, rec, (0.25, 1.0), delay=0.03, max_starts=20)
    no_delay = P.predict(params, rec, (0.25, 1.0), delay=0.0, max_starts=20)
    coast = P.predict(params, rec, (0.25, 1.0), delay=0.03, motor={"zero_power": "coast"}, max_starts=20)
    for key in ("0.25", "1.0"):
        err = good["prediction"][key]["position_rms_m"]
        base = good["baseline"][key]["position_rms_m"]
        assert err < 2e-3 * base, (key, err, base)
        assert good["prediction"][key]["heading_rms_rad"] < 2e-3 * good["baseline"][key]["heading_rms_rad"]
        assert no_delay["prediction"][key]["position_rms_m"] > 20 * err
        assert coast["prediction"][key]["position_rms_m"] > 20 * err
    assert good["prediction_setup"]["state_from"] == "phi_dot"
    # the velocities differentiated from the encoder angles instead (filtered): still a close prediction
    # (the filter's start-up leaves no 1 s horizon in this 2 s log: none is reported)
    enc = P.predict(params, rec.replace(phi_dot=None), (0.25, 1.0), delay=0.03, max_starts=20)
    assert enc["prediction"]["0.25"]["position_rms_m"] < 0.05 * enc["baseline"]["0.25"]["position_rms_m"]
    assert enc["prediction"]["1.0"]["n_starts"] == 0
    assert enc["prediction_setup"]["state_from"] == "phi"


def test_what_cannot_be_predicted_is_named(params):
    n = 20
    t = np.arange(n) * 0.02
    g = _geometry(params)
    no_pose = Recording(t=t, tau=np.zeros((n, 4)), phi_dot=np.zeros((n, 4)), geometry=g)
    with pytest.raises(ValueError, match="no pose and no wheel angles"):
        P.predict(params, no_pose)
    unknown = Recording(t=t, current=np.zeros((n, 4)), pose=np.zeros((n, 3)), geometry=g, motor={"gear_ratio": 19.2})
    with pytest.raises(ValueError, match="k_t"):
        P.predict(params, unknown)
    # a horizon longer than the log: no start, reported as such
    short = P.predict(params, _at_rest(params, n=n, tau=np.zeros((n, 4))), (0.25, 5.0), max_starts=4)
    assert short["prediction"]["5.0"] == {"position_rms_m": math.nan, "heading_rms_rad": math.nan, "n_starts": 0} \
        or short["prediction"]["5.0"]["n_starts"] == 0
    assert short["prediction"]["0.25"]["n_starts"] == 4


def test_true_model_predicts_a_log_with_jittered_time_stamps(params):
    """Sample times jittered by +-20 % (inputs held from each stamp): the prediction steps on a grid that
    no longer meets the stamps, so the error is first order in the step, still far below the baseline's,
    and far below the error of a delay left out."""
    rng = np.random.default_rng(2)
    fine, n = 5e-4, 81
    idx = np.r_[0, np.cumsum(rng.integers(32, 49, n - 1))]  # 16-24 ms apart
    ts = idx * fine
    duty = np.clip(np.cumsum(rng.normal(0, 0.15, (n, 4)), axis=0), -0.8, 0.8)
    V = np.full(n, 12.0)
    u, t_s, delay = jnp.asarray(duty * V[:, None]), jnp.asarray(ts), 0.03

    def applied(t):
        return u[jnp.clip(jnp.searchsorted(t_s, t - delay + 1e-9, side="right") - 1, 0, n - 1)]

    motor = actuators.DCMotor(MOTOR["gear_ratio"], MOTOR["k_t"], MOTOR["k_e"], MOTOR["resistance"], V=1.0)
    tr = mecjax.rollout(params, mecjax.State.zeros(), actuators.drive(motor, applied), fine, n_steps=int(idx[-1]))
    rec = Recording(t=ts, duty=duty, voltage=V, pose=np.asarray(tr.pose)[idx], phi_dot=np.asarray(tr.phi_dot)[idx],
                    geometry=_geometry(params), motor={**MOTOR, "zero_power": "brake"})
    assert not rec.is_uniform()
    good = P.predict(params, rec, (0.25, 1.0), delay=delay, max_starts=20)
    late = P.predict(params, rec, (0.25, 1.0), delay=0.0, max_starts=20)
    for key in ("0.25", "1.0"):
        err = good["prediction"][key]["position_rms_m"]
        assert err < 0.01 * good["baseline"][key]["position_rms_m"], (key, err, good["baseline"][key])
        assert late["prediction"][key]["position_rms_m"] > 10 * err


def test_the_motor_combinations_a_fit_identifies_drive_the_same_motor(params):
    """Least squares identifies k_v = G k_t / R_a and b_emf = G^2 k_t k_e / R_a where the sidecar leaves
    k_t and R_a unknown: the DC motor built from them gives the datasheet motor's torque (hand formula)."""
    n = 5
    G, kt, ke, Ra = (MOTOR[k] for k in ("gear_ratio", "k_t", "k_e", "resistance"))
    rec = Recording(t=np.arange(n) * 0.02, duty=np.full((n, 4), 0.4), voltage=np.full(n, 12.0),
                    pose=np.zeros((n, 3)), geometry=_geometry(params),
                    motor={"gear_ratio": G, "k_t": None, "k_e": ke, "resistance": None})
    kind, act, u, text = P.actuator_of(rec, {"k_v": G * kt / Ra, "b_emf": G**2 * kt * ke / Ra})
    w = jnp.array([3.0, -1.0, 0.0, 10.0])
    hand = G * kt * (0.4 * 12.0 - G * ke * np.asarray(w)) / Ra
    np.testing.assert_allclose(act.torque(jnp.asarray(u[0]), w), hand, rtol=1e-12)
    assert kind == "duty" and "DC motor in the loop" in text and "assumed" in text
    with pytest.raises(ValueError, match="k_t, resistance"):
        P.actuator_of(rec)
