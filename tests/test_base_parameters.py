"""Base parameters: the algebra against the models, fixing, and the reported identifiability."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import base_parameters as bp
from identification import uncertainty

GEOM = dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158, g=9.81)


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_base_from_physical_matches_hand_values(params, model):
    s = bp.base_parameters(model)
    theta = dict(zip(s.names, np.asarray(s.base_from_physical(params))))
    rho, L = 0.05, 0.253
    # hand values: m_pc = 2 + 4*0.4, I_pc = 0.0178 + 4*0.0139
    assert theta["m_e"] == pytest.approx(3.6 + 4 * 0.0005 / rho**2, rel=1e-14)
    assert theta["I_e"] == pytest.approx(0.0734 + 4 * 0.0005 * L**2 / rho**2, rel=1e-14)
    assert theta["m_pc_f"] == pytest.approx(3.6 * 0.002, rel=1e-14)
    # the same numbers through the transform of the linear coordinates
    q = np.array([3.6, 0.0734, 0.0005, 0.0072])
    np.testing.assert_allclose(s.base_from_linear(q, GEOM), s.base_from_physical(params), rtol=1e-14)


@pytest.mark.parametrize("model", ["rigid", "paper"])
def test_physical_from_base_round_trip(params, model):
    s = bp.base_parameters(model)
    theta = s.base_from_physical(params)
    phys = s.physical_from_base(theta, GEOM, fixed={"m_k": 0.4, "I_pzp": 0.0178})
    for name in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
        assert phys[name] == pytest.approx(float(getattr(params, name)), rel=1e-12), name
    # without a fixed member of each pair the split is unknown
    phys = s.physical_from_base(theta, GEOM)
    assert math.isnan(phys["m_p"]) and math.isnan(phys["I_kzp"])
    p2 = s.params_from_base(theta, GEOM)
    assert float(p2.m_pc) == pytest.approx(3.6) and float(p2.I_pc) == pytest.approx(0.0734)


def test_paper_mass_matrix_splits_into_base_parameters(params):
    """M = J_od^T diag(m_e, m_e, I_e) J_od + I_k n n^T / 4 (the paper model's base set)."""
    M = np.asarray(mecjax.models.paper.mass_matrix(params))
    Jod = np.asarray(mecjax.kinematics.J_od(params))
    m_e, I_e = float(params.m_pc + 4 * params.I_k / params.rho**2), float(params.I_pc + 4 * params.I_k * params.L**2 / params.rho**2)
    n = np.array([1.0, 1.0, -1.0, -1.0])
    M2 = Jod.T @ np.diag([m_e, m_e, I_e]) @ Jod + float(params.I_k) * np.outer(n, n) / 4
    np.testing.assert_allclose(M, M2, rtol=1e-13, atol=1e-16)


def test_resolve_and_parse_fixed():
    assert bp.resolve_fixed({"m_p": 2.0, "m_k": 0.4})["m_pc"] == pytest.approx(3.6)
    with pytest.raises(ValueError, match="contradicts"):
        bp.resolve_fixed({"m_p": 2.0, "m_k": 0.4, "m_pc": 4.0})
    with pytest.raises(ValueError, match="cannot fix 'mass'"):
        bp.resolve_fixed({"mass": 1.0})
    with pytest.raises(ValueError, match="I_k"):
        bp.resolve_fixed({"I_k": -1.0})
    assert bp.parse_fixed(["m_pc=3.6", "I_k=5e-4"]) == {"m_pc": 3.6, "I_k": 5e-4}
    with pytest.raises(ValueError, match="NAME=VALUE"):
        bp.parse_fixed(["m_pc"])
    with pytest.raises(ValueError, match="not a number"):
        bp.parse_fixed(["m_pc=abc"])


def test_substitution_moves_fixed_values():
    sub = bp.substitution({"m_pc": 3.6, "f": 0.002})
    assert sub.free == ("I_pc", "I_k")
    q = np.asarray(sub.linear(jnp.array([0.07, 5e-4])))
    np.testing.assert_allclose(q, [3.6, 0.07, 5e-4, 0.0072])
    sub = bp.substitution({"f": 0.002})  # m_pc f = f m_pc with m_pc free
    assert sub.free == ("m_pc", "I_pc", "I_k")
    q = np.asarray(sub.linear(jnp.array([3.0, 0.07, 5e-4])))
    np.testing.assert_allclose(q, [3.0, 0.07, 5e-4, 0.006])


def _report(model, A, z, fixed=None):
    s = bp.base_parameters(model)
    sub = bp.substitution(fixed)
    cov = uncertainty.covariance(A, noise_var=1e-6)
    return bp.physical_estimates(s, GEOM, z, cov.cov, cov.conditioning, sub.linear, fixed=fixed)


def test_physical_estimates_straight_line_structure():
    """Rigid model, no Coriolis and no rotation: only m_e and m_pc f are determined."""
    s = bp.RIGID
    T = s.transform(GEOM)
    rng = np.random.default_rng(0)
    # a regressor in theta with the m_pc (Coriolis) and I_e columns absent
    phi_theta = rng.normal(size=(50, 4)) * np.array([1.0, 0.0, 0.0, 1.0])
    A = phi_theta @ T  # in q = [m_pc, I_pc, I_k, m_pc f]
    q = np.array([3.6, 0.0734, 0.0005, 0.0072])
    params, base = _report("rigid", A, q)
    assert base["identifiable"].tolist() == [True, False, False, True]
    for name in ("m_pc", "I_k", "I_pc", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
        assert not params[name].identifiable, name
    assert "I_k" in params["m_pc"].note and "m_e = m_pc + 4 I_k/rho^2" in params["m_pc"].note
    assert "m_pc = m_p + 4 m_k" in params["m_p"].note


def test_physical_estimates_full_rank_and_fixed():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(60, 4)) @ bp.RIGID.transform(GEOM)
    q = np.array([3.6, 0.0734, 0.0005, 0.0072])
    params, base = _report("rigid", A, q)
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert params[name].identifiable
    assert params["f"].value == pytest.approx(0.002)
    assert not params["m_p"].identifiable and not params["I_kzp"].identifiable
    # fixing m_k separates m_p; the standard error of m_p is that of m_pc
    params, _ = _report("rigid", A, q, fixed={"m_k": 0.4})
    assert params["m_p"].identifiable and params["m_p"].value == pytest.approx(2.0)
    assert params["m_p"].stderr == pytest.approx(params["m_pc"].stderr)
    assert params["m_k"].fixed and params["m_k"].value == 0.4


def test_lumped_params_round_trip_and_split(params):
    """LumpedParams: m_pc = m_p + 4 m_k and I_pc = I_pzp + 4 I_kzp by hand; back to RobotParams with the
    known parts kept, unknown pairs split nominally (m_p = m_pc/2, m_k = m_pc/8), traceable under jit."""
    import jax

    from identification.lumped import LumpedParams

    lp = LumpedParams.from_robot(params)
    assert float(lp.m_pc) == pytest.approx(float(params.m_p) + 4 * float(params.m_k), rel=1e-12)
    assert float(lp.I_pc) == pytest.approx(float(params.I_pzp) + 4 * float(params.I_kzp), rel=1e-12)
    back = lp.to_robot()
    for k in ("m_p", "m_k", "I_pzp", "I_kzp", "I_k", "f", "R", "s_y"):
        assert float(getattr(back, k)) == pytest.approx(float(getattr(params, k)), rel=1e-12), k
    geom = {k: float(getattr(params, k)) for k in ("R", "r", "s_x", "s_y", "g")}
    nominal = LumpedParams.from_linear([4.0, 0.08, 5e-4, 0.008], geom, {"m_p": 3.0}).to_robot()
    assert float(nominal.m_k) == pytest.approx(0.25) and float(nominal.I_pzp) == pytest.approx(0.04)
    assert float(nominal.I_kzp) == pytest.approx(0.01) and float(nominal.f) == pytest.approx(0.002)
    m_pc = jax.jit(lambda q: LumpedParams.from_linear(q, geom).to_robot().m_pc)(jnp.array([4.0, 0.08, 5e-4, 0.008]))
    assert float(m_pc) == pytest.approx(4.0)
