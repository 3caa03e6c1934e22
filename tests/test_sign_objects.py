"""Sign laws as objects (friction.SmoothSign / ExactSign / a user's AbstractSign) wherever a
public function takes ``sign=``: the same results as the string aliases, the object's own
slope used, hand values for the friction moment, and the alias recorded in metadata."""

import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import fit_least_squares, validate
from identification.output_error import fit_output_error
from mecjax import dynamics, excitation, friction, reproduction, trajectories
from mecjax.simulation import simulate_recording

SLOPE = 5.0
"""The object's slope [s/rad], not the default 10: a law whose slope were dropped would differ."""
PHI_DOT = jnp.array([0.05, -0.02, 0.3, -0.01])  # within a few 1/slope of zero: the sign law matters [rad/s]
PHI_DDOT = jnp.array([0.4, -0.1, 0.2, 0.3])  # [rad/s^2]
TAU = jnp.array([0.02, -0.01, 0.03, 0.015])  # [N m]
V_BODY = jnp.array([0.02, -0.01, 0.05])  # [m/s, m/s, rad/s]


class Logistic(friction.AbstractSign):
    """The bipolar sigmoid (4.2) written out with s = 5 s/rad: a user's law, outside mecjax."""

    def __call__(self, x):
        return 2.0 / (1.0 + jnp.exp(-SLOPE * x)) - 1.0


DYNAMICS = {
    "inverse_dynamics": lambda p, m, **kw: dynamics.inverse_dynamics(p, PHI_DOT, PHI_DDOT, model=m, **kw),
    "forward_dynamics": lambda p, m, **kw: dynamics.forward_dynamics(p, PHI_DOT, TAU, model=m, **kw),
    "body_acceleration": lambda p, m, **kw: dynamics.body_acceleration(p, V_BODY, TAU, model=m, **kw),
    "platform_acceleration_world": lambda p, m, **kw: dynamics.platform_acceleration_world(
        p, 0.3, V_BODY, TAU, model=m, **kw),
    "power": lambda p, m, **kw: jnp.stack(dynamics.power(p, PHI_DOT, TAU, **kw)),
}


@pytest.mark.parametrize("model", ["rigid", "paper"])
@pytest.mark.parametrize("name", sorted(DYNAMICS))
def test_dynamics_take_sign_objects(params, model, name):
    fn = DYNAMICS[name]
    smooth = fn(params, model, sign=friction.SmoothSign(SLOPE))  # the default slope (10) is overridden
    np.testing.assert_array_equal(smooth, fn(params, model, sign="smooth", slope=SLOPE))
    assert np.abs(np.asarray(smooth) - np.asarray(fn(params, model, sign="smooth"))).max() > 1e-6
    np.testing.assert_array_equal(fn(params, model, sign=friction.ExactSign()), fn(params, model, sign="exact"))
    np.testing.assert_allclose(fn(params, model, sign=Logistic()), smooth, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="sign must be one of"):
        fn(params, model, sign="tanh")


def test_friction_moments_by_hand(params):
    n_f = float(params.m_pc * params.g / 4 * params.f)  # N f (3.47)
    x = np.asarray(PHI_DOT)
    np.testing.assert_allclose(friction.rolling_friction_moment(params, PHI_DOT, friction.SmoothSign(SLOPE)),
                               n_f * np.tanh(SLOPE * x / 2), rtol=1e-13)
    np.testing.assert_allclose(friction.rolling_friction_moment(params, PHI_DOT, friction.ExactSign()),
                               n_f * np.sign(x), rtol=1e-15)
    # the paper's (3.28) at rest acceleration: tau = N f sgn(phi_dot), exactly
    tau = dynamics.inverse_dynamics(params, PHI_DOT, jnp.zeros(4), model="paper", sign=friction.ExactSign())
    np.testing.assert_allclose(tau, n_f * np.sign(x), rtol=1e-14)
    assert friction.name_of(friction.SmoothSign(3.0)) == "smooth" and friction.name_of("exact") == "exact"
    assert friction.name_of(Logistic()) == "Logistic()"


def test_set_and_excitation_torques_take_sign_objects(params):
    exc = excitation.default_excitation(duration=4.0)
    t = jnp.linspace(0.0, 4.0, 9)
    a = exc.torque_samples(params, t, sign=friction.SmoothSign(SLOPE))
    np.testing.assert_array_equal(a, exc.torque_samples(params, t, sign="smooth", slope=SLOPE))
    np.testing.assert_array_equal(excitation.excitation_torques(params, exc, t=t, sign=friction.SmoothSign(SLOPE)), a)
    control = exc.torques(params, sign=friction.SmoothSign(SLOPE))  # the law's slope becomes traced data
    assert (control.sign, float(control.slope)) == ("smooth", SLOPE)
    np.testing.assert_allclose(control(t[3]), a[3], rtol=1e-13)
    pose = trajectories.StraightLine().pose
    st = trajectories.set_torques(params, pose, sign=friction.SmoothSign(SLOPE))
    assert (st.sign, float(st.slope)) == ("smooth", SLOPE)
    np.testing.assert_array_equal(st(1.0), trajectories.set_torques(params, pose, sign="smooth", slope=SLOPE)(1.0))
    assert trajectories.set_torques(params, pose, sign=friction.ExactSign()).sign == "exact"


DT = 0.02
TORQUES = 0.05 * np.sin(np.arange(100)[:, None] * DT * np.array([3.0, 5.0, 7.0, 4.0]))  # (100, 4) [N m], 2 s


@pytest.fixture(scope="module")
def recordings():
    p = mecjax.RobotParams.paper()
    by_object = simulate_recording(p, TORQUES, DT, sign=friction.SmoothSign(SLOPE))
    by_name = simulate_recording(p, TORQUES, DT, sign="smooth", slope=SLOPE)
    return by_object, by_name


def test_simulation_takes_sign_objects_and_records_the_alias(recordings):
    by_object, by_name = recordings
    np.testing.assert_array_equal(by_object.phi_dot, by_name.phi_dot)
    assert (by_object.meta["sign"], by_object.meta["slope"]) == ("smooth", SLOPE)


def test_reproduction_takes_sign_objects():
    kw = dict(scenario=trajectories.StraightLine(T=1.0), dt=0.01)
    a = reproduction.compute(sign=friction.ExactSign(), **kw)
    b = reproduction.compute(sign="exact", **kw)
    np.testing.assert_array_equal(a.simulated.pose, b.simulated.pose)
    assert a.settings["sign"] == "exact"


@pytest.mark.filterwarnings("ignore:the lm optimiser stopped")  # 2 iterations: enough to compare the two runs
def test_identification_takes_sign_objects(recordings):
    rec = recordings[0]
    ls_obj = fit_least_squares(rec, sign=friction.SmoothSign(SLOPE))
    ls_str = fit_least_squares(rec, sign="smooth", slope=SLOPE)
    assert ls_obj.extra["sign"] == "smooth" and ls_obj.extra["slope"] == SLOPE
    np.testing.assert_array_equal(ls_obj.base_values, ls_str.base_values)
    v_obj, v_str = validate(ls_obj, rec, sign=friction.SmoothSign(SLOPE)), validate(ls_str, rec)
    assert v_obj["torque"]["rms"] == v_str["torque"]["rms"]
    oe = {k: fit_output_error(rec, init=ls_str, max_iter=2, segments=1, sign=s, slope=sl)
          for k, (s, sl) in {"object": (friction.SmoothSign(SLOPE), 10.0), "name": ("smooth", SLOPE)}.items()}
    assert oe["object"].extra["sign"] == "smooth"
    np.testing.assert_array_equal(oe["object"].base_values, oe["name"].base_values)
