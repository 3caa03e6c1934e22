"""The friction family in least squares: per-wheel Coulomb and viscous moments.

Data: the rigid model driven along the default excitation, whose recorded torques
then get a viscous part ``b phi_dot`` added, i.e. the torque a motor must supply
when the wheels also have viscous friction (the physics saw ``tau - b phi_dot``).
"""

import numpy as np
import pytest

import mecjax
from identification import least_squares as ls
from identification import regressor
from identification.report import table
from mecjax import excitation, sensors, simulation

P = mecjax.RobotParams.paper()
B = 2e-4  # [N m s/rad]: 5 rad/s -> 1e-3 N m, about 6 % of N f


@pytest.fixture(scope="module")
def viscous():
    rec = simulation.simulate_excitation(P, excitation.default_excitation(duration=12.0), 1e-3, model="rigid")
    return sensors.apply_noise(rec.replace(tau=rec.tau + B * rec.phi_dot), sensors.SensorNoise.realistic(), 0)


def test_columns_are_the_moments_written_out():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(5, 4)) * 3
    cols = regressor.friction_columns("paper", w, "coulomb-viscous")
    for k in range(5):
        np.testing.assert_allclose(cols[k][:, :4], np.diag(np.tanh(5.0 * w[k])), atol=1e-15)
        np.testing.assert_allclose(cols[k][:, 4:], np.diag(w[k]), atol=1e-15)
    shared = regressor.friction_columns("paper", w, "coulomb", shared=True)
    np.testing.assert_allclose(shared[..., 0], np.tanh(5.0 * w), atol=1e-15)
    Pm = np.eye(4) - np.outer([1, 1, -1, -1], [1, 1, -1, -1]) / 4
    rigid = regressor.friction_columns("rigid", w, "coulomb", shared=True)
    np.testing.assert_allclose(rigid[..., 0], np.tanh(5.0 * w @ Pm) @ Pm, atol=1e-15)
    assert regressor.friction_names("coulomb-viscous", shared=True) == ("tau_c", "b")
    with pytest.raises(ValueError, match="friction"):
        regressor.friction_names("stribeck")


def test_coulomb_viscous_absorbs_the_viscous_dissipation(viscous):
    """The rolling law alone biases f (measured +4 %) and its interval misses; with the per-wheel
    Coulomb-viscous family every b_i and tau_c,i = N f is recovered within 3 % and covered."""
    truth_f = float(P.f)
    rolling = ls.fit_least_squares(viscous, model="rigid")
    assert rolling.parameters["f"].value > 1.02 * truth_f
    assert not rolling.parameters["f"].ci95[0] <= truth_f <= rolling.parameters["f"].ci95[1]
    est = ls.fit_least_squares(viscous, model="rigid", friction="coulomb-viscous")
    Nf = float(P.N * P.f)
    for i in range(1, 5):
        for name, true in ((f"tau_c_{i}", Nf), (f"b_{i}", B)):
            pe = est.parameters[name]
            assert pe.identifiable and not pe.bound_active
            assert pe.value == pytest.approx(true, rel=0.03), name
            assert pe.ci95[0] <= true <= pe.ci95[1], name
    assert est.parameters["f"].value == pytest.approx(truth_f, rel=0.01)  # the equivalent rolling coefficient
    for name in ("m_pc", "I_pc", "I_k"):
        assert est.parameters[name].value == pytest.approx(float(getattr(P, name)), rel=0.02)
    text = table(est)
    assert "b_4" in text and "N m s/rad" in text
    assert est.parameters["b_1"].to_json()["bound_active"] is False
    shared = ls.fit_least_squares(viscous, model="rigid", friction="coulomb-viscous", shared_friction=True)
    assert shared.parameters["b"].value == pytest.approx(B, rel=0.03)


def test_friction_family_is_positive_by_construction():
    """No viscous friction at all, and a recording where the fit would want b < 0 (the torques get
    -b phi_dot): every coefficient stays >= 0, the bounded ones marked."""
    rec = simulation.simulate_excitation(P, excitation.default_excitation(duration=6.0), 1e-3, model="rigid")
    neg = rec.replace(tau=rec.tau - B * rec.phi_dot)
    est = ls.fit_least_squares(neg, model="rigid", friction="coulomb-viscous")
    bs = [est.parameters[f"b_{i}"] for i in range(1, 5)]
    assert all(pe.value >= 0 for pe in bs) and any(pe.bound_active for pe in bs)
    assert all(est.parameters[f"tau_c_{i}"].value >= 0 for i in range(1, 5))
    with pytest.raises(ValueError, match="contradict"):
        ls.fit_least_squares(rec, model="rigid", friction="coulomb", fixed={"f": 0.002})
