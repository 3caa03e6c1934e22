"""Output-error identification: recovery from noise-free data, multiple vs single
shooting, positivity, uncertainty against a Monte-Carlo-free check, progress."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import base_parameters as bp
from identification.output_error import fit_output_error, simulate_outputs
from mecjax.kinematics import J
from mecjax.sensors import SensorNoise
from mecjax.simulation import simulate_recording

DT = 0.02  # coarse: 100 samples over 2 s
T = 2.0


def _torques(kind="rich", seed=0):
    """Torque samples [N m] (held constant over each step, what a log records).

    ``"rich"``: three harmonics per wheel with random amplitudes and phases (the
    robot turns while it translates, and the wheels counter-spin in the paper's
    model). ``"straight"``: ``tau = J [cos a, sin a, 0] u(t)``, a force along one
    direction and no yaw moment, so the robot stays on a straight line.
    """
    t = np.arange(int(round(T / DT))) * DT
    rng = np.random.default_rng(seed)
    if kind == "straight":
        u = 0.08 * np.sin(2 * np.pi * t / T) + 0.04 * np.sin(6 * np.pi * t / T + 0.3)
        d = np.array([np.cos(0.5), np.sin(0.5), 0.0])
        return u[:, None] * np.asarray(J(mecjax.RobotParams.paper()) @ d)[None, :] * 0.05
    tau = np.zeros((t.shape[0], 4))
    for w in range(4):
        for k in (1, 2, 3):
            tau[:, w] += 0.05 * rng.normal() * np.sin(np.pi * k * t + rng.uniform(0, 2 * np.pi))
    return tau


def _recording(params, model, kind="rich", noise=None, seed=0, record=("phi", "phi_dot", "pose"), pose0=None):
    state0 = None if pose0 is None else mecjax.State(jnp.asarray(pose0), jnp.zeros(4), jnp.zeros(4))
    return simulate_recording(params, _torques(kind, seed), DT, model=model, state0=state0, noise=noise, seed=seed,
                              record=record)


def _truth_base(params, model):
    return np.asarray(bp.base_parameters(model).base_from_physical(params))


def _perturbed(params, factors=(1.2, 0.8, 1.2, 0.8)):
    return {k: float(v) * s for (k, v), s in zip(
        (("m_pc", params.m_pc), ("I_pc", params.I_pc), ("I_k", params.I_k), ("f", params.f)), factors)}


@pytest.fixture(scope="module")
def paper_params():
    return mecjax.RobotParams.paper()


@pytest.fixture(scope="module")
def rigid_rec(paper_params):
    return _recording(paper_params, "rigid")


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_noise_free_recovers_every_base_parameter(model, paper_params, rigid_rec):
    p = paper_params
    # (the paper's model needs counter-spinning wheels, torques along n, to tell I_k from m_pc:
    # the random wheel torques have such a part)
    rec = rigid_rec if model == "rigid" else _recording(p, "paper")
    est = fit_output_error(rec, model=model, init=_perturbed(p))
    assert est.method == "output-error" and est.model == model
    assert est.rank == 4
    truth = _truth_base(p, model)
    np.testing.assert_allclose(est.base_values, truth, rtol=1e-6)
    for name, true in (("m_pc", p.m_pc), ("I_pc", p.I_pc), ("I_k", p.I_k), ("f", p.f)):
        pe = est.parameters[name]
        assert pe.identifiable, name
        assert abs(pe.value / float(true) - 1) <= 1e-6, name
    for name in ("m_p", "m_k", "I_pzp", "I_kzp"):
        assert not est.parameters[name].identifiable and math.isnan(est.parameters[name].value)
    assert est.extra["converged"]
    # the cost decreased monotonically (LM only accepts descent steps)
    costs = [row["cost"] for row in est.trace]
    assert all(b <= a for a, b in zip(costs, costs[1:])) and costs[-1] < 1e-12 * costs[0]


def test_multiple_shooting_agrees_with_single_shooting(paper_params):
    p = paper_params
    rec = _recording(p, "rigid", noise=SensorNoise(encoder_counts=4096), record=("phi",))
    single = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=1)
    multi = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=4)
    assert single.extra["segments"] == [1] and multi.extra["segments"] == [4]
    se = np.sqrt(single.base_stderr() ** 2 + multi.base_stderr() ** 2)
    assert np.all(se > 0)
    # same data, same model: the two estimates differ by much less than their uncertainty,
    # and each is within a few standard errors of the truth
    assert np.all(np.abs(multi.base_values - single.base_values) <= se)
    truth = _truth_base(p, "rigid")
    for est in (single, multi):
        assert np.all(np.abs(est.base_values - truth) <= 4 * est.base_stderr())


def test_the_torque_hold_of_the_recording_is_used(paper_params):
    """Torques interpolated linearly between samples (meta["hold"] = "linear"): the fit
    simulates the same hold and recovers the parameters exactly; forcing a zero-order hold
    on the same data does not."""
    p = paper_params
    rec = simulate_recording(p, _torques(), DT, model="rigid", hold="linear", record=("phi", "phi_dot", "pose"))
    assert rec.meta["hold"] == "linear"
    est = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=1)
    np.testing.assert_allclose(est.base_values, _truth_base(p, "rigid"), rtol=1e-6)
    wrong = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=1, hold="zoh")
    assert np.max(np.abs(wrong.base_values / _truth_base(p, "rigid") - 1)) > 1e-4
    with pytest.raises(ValueError, match="hold"):
        fit_output_error(rec, hold="cubic")


def test_several_recordings_are_fitted_together(paper_params, rigid_rec):
    """Two runs of one robot share the parameters; each gets its own initial states."""
    p = paper_params
    other = _recording(p, "rigid", seed=1, pose0=[1.0, -0.5, 0.3])
    est = fit_output_error([rigid_rec, other], model="rigid", init=_perturbed(p))
    np.testing.assert_allclose(est.base_values, _truth_base(p, "rigid"), rtol=1e-6)
    assert len(est.extra["initial_states"]) == 2
    np.testing.assert_allclose(est.extra["initial_states"][1][0, 7:], [1.0, -0.5, 0.3], atol=1e-9)


def test_positivity_from_a_start_far_off(paper_params, rigid_rec):
    """Log-parameters: from a start a factor 5-10 off, every iterate stays positive."""
    p = paper_params
    est = fit_output_error(rigid_rec, model="rigid", init=_perturbed(p, (5.0, 0.2, 10.0, 0.1)), max_iter=200)
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert est.parameters[name].value > 0
    np.testing.assert_allclose(est.base_values, _truth_base(p, "rigid"), rtol=1e-6)


def test_default_start_comes_from_least_squares(paper_params, rigid_rec):
    est = fit_output_error(rigid_rec, model="rigid")
    assert est.extra["init_source"].startswith("least squares")
    np.testing.assert_allclose(est.base_values, _truth_base(paper_params, "rigid"), rtol=1e-6)


def test_fixed_values_are_held(paper_params, rigid_rec):
    p = paper_params
    est = fit_output_error(rigid_rec, model="rigid", init=_perturbed(p), fixed={"m_p": 2.0, "m_k": 0.4, "f": float(p.f)})
    assert est.parameters["m_pc"].fixed and est.parameters["m_pc"].value == pytest.approx(3.6)
    assert est.extra["free"] == ("log I_pc", "log I_k")  # f fixed too: m_pc f = f m_pc
    assert est.parameters["I_k"].value == pytest.approx(float(p.I_k), rel=1e-6)
    assert est.parameters["m_p"].fixed and est.parameters["m_k"].fixed


def test_straight_line_cannot_separate_m_pc_from_I_k(paper_params):
    """No turning: no Coriolis force, so the rigid model sees m_pc and I_k only in
    m_e (and, without rotation, nothing of I_e)."""
    p = paper_params
    rec = _recording(p, "rigid", kind="straight")
    assert np.max(np.abs(rec.pose[:, 2])) < 1e-12  # it did not turn
    est = fit_output_error(rec, model="rigid", init=_perturbed(p))
    assert est.rank == 2
    for name in ("m_pc", "I_k", "I_pc"):
        assert not est.parameters[name].identifiable, name
    assert any("rank-deficient" in w for w in est.warnings)
    # what the data do determine, m_e = m_pc + 4 I_k / rho^2 and m_pc f, comes back exactly
    truth = _truth_base(p, "rigid")
    ident = dict(zip(est.base_names, est.extra["base_identifiable"]))
    assert ident == {"m_e": True, "m_pc": False, "I_e": False, "m_pc_f": True}
    for name in ("m_e", "m_pc_f"):
        i = est.base_names.index(name)
        assert est.base_values[i] == pytest.approx(truth[i], rel=1e-6)


def test_stderr_is_the_cramer_rao_bound_scaled_by_the_variance_factor(paper_params):
    """Encoder quantisation only: the information J^T J / sigma^2 gives the CRB; the reported
    covariance is it times the a-posteriori variance factor, which is about 1 with the right sigma."""
    p = paper_params
    rec = _recording(p, "rigid", noise=SensorNoise(encoder_counts=1024), record=("phi",))
    est = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=4)
    vf = est.extra["variance_factor"]
    assert 0.5 < vf < 2.0  # quantisation error of step q has variance q^2 / 12, as weighted
    np.testing.assert_allclose(est.base_cov, vf * est.extra["cramer_rao_base"], rtol=1e-9, atol=1e-30)
    # the intervals are symmetric, 1.96 standard errors wide
    lo, hi = est.parameters["I_pc"].ci95
    assert (hi - lo) / 2 == pytest.approx(1.959964 * est.parameters["I_pc"].stderr, rel=1e-5)


def test_torque_noise_widens_the_covariance_by_the_sandwich(paper_params):
    """With torque noise (recorded in the metadata) the simulation is driven by noisy inputs:
    the covariance is A^-1 (A + sigma_tau^2 G G^T) A^-1, never smaller than the sensor-only bound A^-1."""
    p = paper_params
    rec = _recording(p, "rigid", noise=SensorNoise(torque_sd_rel=0.02, encoder_counts=1024), record=("phi",))
    assert rec.meta["noise"]["torque_sd_total"] > 0
    est = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=4)
    assert est.extra["covariance"].startswith("sandwich")
    extra = est.base_cov - est.extra["cramer_rao_base"]
    assert np.min(np.linalg.eigvalsh(0.5 * (extra + extra.T))) >= -1e-12 * np.max(np.abs(est.base_cov))
    assert np.all(est.base_stderr() > est.extra["base_stderr_crb"])
    # without the torque noise level the covariance falls back to the variance-factor-scaled bound
    est2 = fit_output_error(rec, model="rigid", init=_perturbed(p), segments=4, torque_sd=0.0)
    assert est2.extra["covariance"].startswith("Gauss-Newton")


@pytest.mark.slow  # compiling reverse mode through the scan and L-BFGS's line search takes a while
def test_lbfgs_alternative_converges(paper_params, rigid_rec):
    p = paper_params
    est = fit_output_error(rigid_rec, model="rigid", init=_perturbed(p, (1.05, 0.95, 1.05, 0.95)), method="lbfgs",
                           max_iter=40, fixed={"f": float(p.f)})
    np.testing.assert_allclose(est.base_values, _truth_base(p, "rigid"), rtol=1e-2)
    assert est.trace[-1]["cost"] < 1e-4 * est.trace[0]["cost"]


def test_progress_display_prints_a_line_per_iteration(paper_params, rigid_rec, capsys):
    est = fit_output_error(rigid_rec, model="rigid", init=_perturbed(paper_params), max_iter=3, progress=True)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("[output-error lm] iter")]
    assert len(lines) == len(est.trace) == 4
    assert "cost" in lines[-1]


def test_simulate_outputs_reproduces_the_recording(paper_params, rigid_rec):
    out = simulate_outputs(paper_params, rigid_rec, model="rigid")
    np.testing.assert_allclose(out["phi"], rigid_rec.phi, atol=1e-9)
    np.testing.assert_allclose(out["pose"], rigid_rec.pose, atol=1e-9)


def test_bad_input_is_rejected(paper_params, rigid_rec):
    with pytest.raises(ValueError, match="method"):
        fit_output_error(rigid_rec, method="newton")
    with pytest.raises(ValueError, match="segments"):
        fit_output_error(rigid_rec, segments=0)
    with pytest.raises(ValueError, match="init"):
        fit_output_error(rigid_rec, init={"m_pc": -1.0})
    with pytest.raises(ValueError, match="weights must be"):  # irregular t is fitted: test_output_error_time_base.py
        fit_output_error(rigid_rec, weights="loud")
    with pytest.raises(ValueError, match="weights"):
        fit_output_error(rigid_rec, weights={"encoder": 1.0})
