"""Excitation design: the Fisher information of an excitation, and its optimisation."""

import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import design
from mecjax import excitation, kinematics

BOUNDS = dict(v_max=0.4, beta_dot_max=1.0, a_max=0.8, beta_ddot_max=2.0)
T_GRID = jnp.linspace(0.0, 2.0, 60)  # the optimisation grid of the tests below (one compilation)


@pytest.fixture(scope="module")
def p():
    return mecjax.RobotParams.paper()


def test_regressor_matches_the_rigid_model_by_hand(p):
    """d tau / d m_e = J_od^T [dv_x/dt, dv_y/dt, 0] (min-norm torques of
    diag(m_e, m_e, I_e) dV/dt + ...), and d tau / d I_e = J_od^T [0, 0, d beta_dot/dt]."""
    exc = excitation.fourier_body_velocity(2, 2.0, seed=3, **BOUNDS)
    t = T_GRID
    Y, _ = design._regressor(p, exc, t, "rigid")
    _, v_dot = jax_vmap_rate(exc, t)
    Jod = np.asarray(kinematics.J_od(p))
    names = design.design_names("rigid")
    for k in range(t.shape[0]):
        np.testing.assert_allclose(Y[k][:, names.index("m_e")], Jod.T @ [v_dot[k, 0], v_dot[k, 1], 0.0], atol=1e-12)
        np.testing.assert_allclose(Y[k][:, names.index("I_e")], Jod.T @ [0.0, 0.0, v_dot[k, 2]], atol=1e-12)


def jax_vmap_rate(exc, t):
    import jax

    v, v_dot = jax.vmap(exc.velocity_and_rate)(t)
    return np.asarray(v), np.asarray(v_dot)


def test_fisher_information_scales_with_the_noise(p):
    exc = excitation.fourier_body_velocity(2, 2.0, seed=3, **BOUNDS)
    t = T_GRID
    F1, names = design.fisher_information(p, exc, t=t, noise_sd=1.0)
    F2, _ = design.fisher_information(p, exc, t=t, noise_sd=0.5)
    assert names == ("m_e", "m_pc", "I_e", "m_pc_f")
    np.testing.assert_allclose(F2, 4.0 * F1, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(np.asarray(F1)) > 0)
    # the paper's model, without counter-spinning wheels, cannot see I_k: designed for the other three
    Fp, names_p = design.fisher_information(p, exc, model="paper", t=t)
    assert names_p == ("m_e", "I_e", "m_pc_f") and Fp.shape == (3, 3)


@pytest.mark.parametrize("criterion", ["logdet", "cond"])
def test_optimised_design_carries_more_information_within_bounds(p, criterion):
    res = design.design_excitation(p, n_harmonics=2, period=2.0, bounds=BOUNDS, steps=15, n_grid=60, seed=3,
                                   criterion=criterion, learning_rate=0.1)
    assert res.objective > res.objective_initial
    if criterion == "logdet":
        assert res.logdet > res.logdet_initial
    else:
        assert res.cond < res.cond_initial
    # bounds hold on the fine grid (the design is scaled onto them, never clipped)
    peaks = excitation.peaks(res.excitation)
    for key, bound in (("v", "v_max"), ("beta_dot", "beta_dot_max"), ("a", "a_max"), ("beta_ddot", "beta_ddot_max")):
        assert peaks[key] <= BOUNDS[bound] * (1 + 1e-9), key
    assert max(peaks[k] / BOUNDS[b] for k, b in (("v", "v_max"), ("beta_dot", "beta_dot_max"), ("a", "a_max"),
                                                  ("beta_ddot", "beta_ddot_max"))) == pytest.approx(1.0, rel=1e-6)
    # the reported numbers are the criterion of the returned excitation
    assert res.logdet == pytest.approx(design.design_objective(p, res.excitation, criterion="logdet"), rel=1e-9)


def test_bad_arguments(p):
    with pytest.raises(ValueError, match="criterion"):
        design.design_excitation(p, criterion="trace", steps=0)
    with pytest.raises(ValueError, match="bounds"):
        design.design_excitation(p, bounds={"speed": 1.0}, steps=0)
