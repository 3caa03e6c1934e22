"""Output error on a recorded, irregular time base (issue 13, "Real time bases").

A jittery log (sample intervals 5 ms +-20 %, zero-order-held torques) of the
paper's robot, its motion integrated interval by interval by SciPy's DOP853
at tight tolerances on :func:`mecjax.vector_field` (the truth, independent
of mecjax's fixed-step integrators). The simulation on the recorded sample
times must follow it to RK4's accuracy, where taking the samples as uniform
(the mean interval) is far off; and the fit recovers the parameters.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mecjax
from identification.output_error import fit_output_error, simulate_outputs
from mecjax.core import Args, vector_field
from mecjax.recording import Recording
from mecjax.simulation import params_truth

P = mecjax.RobotParams.paper()
H, T = 0.005, 0.6  # mean interval [s], duration [s]


@pytest.fixture(scope="module")
def jittery():
    """``(recording, truth (N, 11) [pose, phi, phi_dot])`` on a +-20 % jittered time base."""
    rng = np.random.default_rng(3)
    n = int(round(T / H))
    t = np.concatenate([[0.0], np.cumsum(H * (1 + rng.uniform(-0.2, 0.2, n - 1)))])
    tau = np.zeros((n, 4))
    for w in range(4):
        for k in (1, 2, 3):
            tau[:, w] += 0.05 * rng.normal() * np.sin(np.pi * k * t + rng.uniform(0, 2 * np.pi))
    field = jax.jit(lambda y, u: vector_field(0.0, mecjax.State(y[:3], y[3:7], y[7:]), Args(P, u)))

    def rhs(_, y, u):
        d = field(jnp.asarray(y), jnp.asarray(u))
        return np.concatenate([np.asarray(d.pose), np.asarray(d.phi), np.asarray(d.phi_dot)])

    y = np.zeros(11)
    y[:3] = [0.3, -0.2, 0.7]
    ys = [y]
    for k in range(n - 1):  # tau_k held over [t_k, t_k+1)
        y = solve_ivp(rhs, (t[k], t[k + 1]), y, args=(tau[k],), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        ys.append(y)
    Y = np.array(ys)
    truth = params_truth(P)
    geometry = {k: truth[k] for k in ("R", "r", "s_x", "s_y", "g")}
    rec = Recording(t, tau, phi=Y[:, 3:7], phi_dot=Y[:, 7:], pose=Y[:, :3], geometry=geometry, meta={"hold": "zoh"})
    assert not rec.is_uniform()
    return rec, Y


def test_simulation_on_the_recorded_sample_times_follows_the_truth(jittery):
    rec, Y = jittery
    s0 = mecjax.State(jnp.asarray(Y[0, :3]), jnp.asarray(Y[0, 3:7]), jnp.asarray(Y[0, 7:]))
    sim = simulate_outputs(P, rec, state0=s0)
    assert np.max(np.abs(sim["pose"] - Y[:, :3])) < 2e-5  # measured 3.2e-6 (RK4 at 5 ms)
    assert np.max(np.abs(sim["phi"] - Y[:, 3:7])) < 2e-4  # measured 2.6e-5 rad
    # the same samples taken as uniform (their mean interval) are far off: the time base matters
    uniform = Recording(np.arange(rec.n) * np.mean(np.diff(rec.t)), rec.tau, phi=rec.phi, phi_dot=rec.phi_dot,
                        pose=rec.pose, geometry=rec.geometry, meta=rec.meta)
    assert np.max(np.abs(simulate_outputs(P, uniform, state0=s0)["pose"] - Y[:, :3])) > 1e-3  # measured 1.3e-2


def test_fit_on_a_jittery_time_base_recovers_the_parameters(jittery):
    rec, _ = jittery
    est = fit_output_error(rec, model="rigid")
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert est.parameters[name].value == pytest.approx(float(getattr(P, name)), rel=1e-3), name
