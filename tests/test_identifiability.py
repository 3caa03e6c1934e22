"""Uncertainty helpers and the identifiability report."""

import math

import numpy as np
import pytest

from identification import uncertainty


def test_quantiles_match_tables():
    assert uncertainty.quantile(0.95) == pytest.approx(1.959964, abs=1e-6)
    assert uncertainty.quantile(0.95, dof=10) == pytest.approx(2.228139, abs=1e-6)
    lo, hi = uncertainty.confidence_interval(1.0, 0.5, dof=10)
    assert (lo, hi) == pytest.approx((1.0 - 2.228139 * 0.5, 1.0 + 2.228139 * 0.5), abs=1e-6)


def test_covariance_matches_monte_carlo_and_cramer_rao():
    """OLS on y = A z + e: the empirical covariance over replicates equals sigma^2 (A^T A)^-1."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(40, 3)) * np.array([1.0, 100.0, 0.01])  # badly scaled columns
    z = np.array([1.0, -2.0, 3.0])
    sd = 0.1
    est, covs = [], []
    for _ in range(3000):
        y = A @ z + sd * rng.normal(size=40)
        zh, *_ = np.linalg.lstsq(A, y, rcond=None)
        est.append(zh)
        covs.append(uncertainty.covariance(A, y - A @ zh).cov)
    emp = np.cov(np.array(est).T)
    crb = uncertainty.cramer_rao_bound(A, sd)
    np.testing.assert_allclose(np.diag(emp), np.diag(crb), rtol=0.08)
    np.testing.assert_allclose(np.mean(covs, axis=0), crb, rtol=0.03, atol=1e-12)
    np.testing.assert_allclose(crb, sd**2 * np.linalg.inv(A.T @ A), rtol=1e-9)
    # weighted: rows of weight w have variance sd^2 / w
    w = rng.uniform(0.5, 2.0, size=40)
    np.testing.assert_allclose(
        uncertainty.cramer_rao_bound(A, sd, weights=w), sd**2 * np.linalg.inv(A.T @ (w[:, None] * A)), rtol=1e-9
    )


def test_conditioning_rank_and_null_space():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(30, 2))
    A = np.column_stack([a[:, 0], a[:, 1], 2 * a[:, 0] - 1e3 * a[:, 1], np.zeros(30)])
    c = uncertainty.conditioning(A, names=["a", "b", "c", "d"])
    assert c.rank == 2 and math.isinf(c.condition_number)
    assert c.zero_columns == (3,)
    assert "rank-deficient" in c.warning and "d not excited" in c.warning
    # A z = a0 (z_a + 2 z_c) + a1 (z_b - 1e3 z_c): those two combinations are determined, z_a alone is not
    assert not uncertainty.is_determined([1, 0, 0, 0], c)
    assert uncertainty.is_determined([1, 0, 2, 0], c)
    assert uncertainty.is_determined([3, 1, 6 - 1e3, 0], c)
    assert not uncertainty.is_determined([0, 0, 0, 1], c)
    # ill-conditioning: nearly collinear columns
    B = np.column_stack([a[:, 0], a[:, 0] + 1e-6 * a[:, 1]])
    cb = uncertainty.conditioning(B)
    assert cb.rank == 2 and cb.condition_number > 1e5 and "ill-conditioned" in cb.warning
    # column scaling makes the condition number unit-free
    assert uncertainty.conditioning(a * [1.0, 1e6]).condition_number == pytest.approx(
        uncertainty.conditioning(a).condition_number, rel=1e-9
    )


def test_bad_inputs():
    with pytest.raises(ValueError, match="finite"):
        uncertainty.conditioning(np.array([[1.0, np.nan]]))
    with pytest.raises(ValueError, match="more residuals"):
        uncertainty.noise_variance(np.zeros(2), 2)
    with pytest.raises(ValueError, match="noise_sd"):
        uncertainty.cramer_rao_bound(np.eye(2), -1.0)


def test_report_of_a_straight_line_recording():
    """Straight ahead (equal torques): the rigid model's m_pc and I_k are not separable, I_e not excited;
    the paper's model cannot see I_k in no-slip motion either."""
    import mecjax
    from identification import identifiability
    from mecjax import sensors, simulation

    P = mecjax.RobotParams.paper()
    t = np.arange(1000) * 4e-3
    tau = (0.05 * np.sin(2 * np.pi * 0.5 * t) + 0.02)[:, None] * np.ones(4)
    rec = simulation.simulate_recording(P, tau, 4e-3, noise=sensors.SensorNoise(torque_sd_rel=0.01), seed=1,
                                        record=("phi",))
    rep = identifiability.analyse(rec, model="rigid")
    # (least squares solves in the linear coordinates q = [m_pc, I_pc, I_k, m_pc f], where the physical bounds are
    # simple; the dependent columns there leave round-off, not exact zeros)
    assert rep["rank"] == 2 and rep["n_base"] == 4 and (rep["condition_number"] is None or rep["condition_number"] > 1e12)
    assert rep["base_parameters"]["m_e"]["identifiable"] and rep["base_parameters"]["m_pc_f"]["identifiable"]
    assert not rep["base_parameters"]["m_pc"]["identifiable"] and not rep["base_parameters"]["I_e"]["identifiable"]
    assert not identifiability.separable(rep, "m_pc", "I_k")
    assert any({"m_pc", "I_k"} <= set(g) for g in rep["not_separable"])
    assert "m_pc + 4 I_k/rho^2" in rep["parameters"]["m_pc"]["note"]
    for name in ("m_p", "m_k", "I_pzp", "I_kzp"):
        assert not rep["parameters"][name]["identifiable"]
    assert any("rank-deficient" in w for w in rep["warnings"])
    text = "\n".join(identifiability.summary_lines(rep))
    assert "not separable by this data" in text and "rank 2 of 4" in text
    # a yaw rate that is only sensor noise (independent noise on each encoder): the Coriolis column is
    # noise, not zero; the statistics still report m_pc and I_k as not separable
    rng = np.random.default_rng(0)
    step = 2 * np.pi / 4096
    noisy = rec.replace(phi=np.round((rec.phi + rng.normal(scale=2e-4, size=rec.phi.shape)) / step) * step)
    rep_n = identifiability.analyse(noisy, model="rigid")
    assert not rep_n["parameters"]["m_pc"]["identifiable"] and not rep_n["parameters"]["I_k"]["identifiable"]
    # the correction for the errors in the variables finds the Coriolis column to be mostly encoder noise, so
    # m_pc is not determined at all (not merely "poorly determined", as ordinary least squares said)
    assert "not determined by this data" in rep_n["parameters"]["m_pc"]["note"]
    assert any({"m_pc", "I_k"} <= set(g) for g in rep_n["not_separable"])
    assert rep_n["base_parameters"]["m_e"]["identifiable"] and not rep_n["base_parameters"]["m_pc"]["identifiable"]
    # with m_pc known, the same data give I_k
    rep = identifiability.analyse(rec, model="rigid", fixed={"m_pc": 3.6})
    assert rep["parameters"]["I_k"]["identifiable"] and rep["parameters"]["m_pc"]["fixed"]
    # the paper's model: I_k needs counter-spinning wheels
    rep = identifiability.analyse(rec, model="paper")
    assert not rep["base_parameters"]["I_k"]["identifiable"] and rep["base_parameters"]["m_e"]["identifiable"]
