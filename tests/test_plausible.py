"""The shared rule for the value of a parameter the data do not determine (identification.plausible)."""

import math

import numpy as np
import pytest

import mecjax
from identification import plausible
from identification.result import Estimate, ParameterEstimate

# The paper's robot (Section 4): s_x = 0.095 m, s_y = 0.158 m, m_pc = 3.6 kg.
PAPER = {"s_x": 0.095, "s_y": 0.158}


def test_band_and_prior_of_the_paper_robot_by_hand():
    """s_x^2 + s_y^2 = 0.009025 + 0.024964 = 0.033989 m^2; times 3.6 kg: 0.1223604 kg m^2; the band is
    [1/6, 1.5] of it = [0.0203934, 0.1835406] kg m^2, the prior half of it, 0.0611802 kg m^2."""
    lo, hi = plausible.i_pc_band(3.6, PAPER)
    assert lo == pytest.approx(0.0203934, rel=1e-6) and hi == pytest.approx(0.1835406, rel=1e-6)
    assert plausible.i_pc_prior(3.6, PAPER) == pytest.approx(0.0611802, rel=1e-6)


@pytest.mark.parametrize("preset", ["paper", "competition"])
def test_the_presets_true_yaw_inertia_is_plausible(preset):
    """The rule must never call a real robot's own I_pc implausible: both presets' I_pc (from their own
    masses and inertias) lie inside the band, near the prior (0.60 and 0.59 of m_pc (s_x^2 + s_y^2))."""
    p = getattr(mecjax.RobotParams, preset)()
    geometry = {"s_x": float(p.s_x), "s_y": float(p.s_y)}
    lo, hi = plausible.i_pc_band(float(p.m_pc), geometry)
    assert lo < float(p.I_pc) < hi
    assert 0.5 < float(p.I_pc) / plausible.i_pc_prior(float(p.m_pc), geometry) < 1.5


def test_only_an_undetermined_implausible_value_is_replaced():
    """0.01 kg m^2 is below the band's 0.0204 (hand value above): replaced by the prior 0.0612 when not
    identifiable; kept when identifiable, fixed, or not finite; a plausible 0.05 is kept; with no finite
    mass there is no scale and nothing is replaced."""
    values = {"m_pc": 3.6, "I_pc": 0.01}
    out, rep = plausible.plausible_values(values, {"I_pc": False}, PAPER, who="the fit's value")
    assert out["I_pc"] == pytest.approx(0.0611802, rel=1e-6) and out["m_pc"] == 3.6
    assert rep["I_pc"].estimate == 0.01 and rep["I_pc"].band == pytest.approx((0.0203934, 0.1835406), rel=1e-6)
    assert "the fit's value 0.01" in rep["I_pc"].note and "geometry prior" in rep["I_pc"].note
    assert values["I_pc"] == 0.01  # the input is not changed
    for kwargs in ({"identifiable": {"I_pc": True}}, {"identifiable": {"I_pc": False}, "fixed": ("I_pc",)}):
        assert plausible.plausible_values(values, geometry=PAPER, **kwargs) == (values, {})
    for v in (0.05, math.nan):
        assert plausible.plausible_values({"m_pc": 3.6, "I_pc": v}, {"I_pc": False}, PAPER)[1] == {}
    assert plausible.plausible_values({"m_pc": math.nan, "I_pc": 0.01}, {"I_pc": False}, PAPER)[1] == {}
    assert plausible.plausible_values({"m_pc": 3.6, "I_pc": 1.0}, {"I_pc": False}, PAPER)[0]["I_pc"] == pytest.approx(
        0.0611802, rel=1e-6)  # above the band too


def test_report_keeps_the_interval_honest():
    """An estimate with I_pc = 0.01 +- 0.02 (interval [0, 0.05], not identifiable): reported at the prior,
    not identifiable, with the data's standard error and an interval that spans the data's and the band
    [0.0204, 0.1835] (the hull [0, 0.1835]); a determined m_pc is untouched."""
    params = {"m_pc": ParameterEstimate(3.6, 0.1, (3.4, 3.8), True),
              "I_pc": ParameterEstimate(0.01, 0.02, (0.0, 0.05), False, note="poorly determined", bound_active=True)}
    est = Estimate("rigid", "ls", ("m_e",), np.zeros(1), np.zeros((1, 1)), params, 1, 1.0)
    plausible.report_plausible(est, PAPER)
    pe = est.parameters["I_pc"]
    assert pe.value == pytest.approx(0.0611802, rel=1e-6) and not pe.identifiable and pe.stderr == 0.02
    assert pe.ci95 == pytest.approx((0.0, 0.1835406), rel=1e-6) and not pe.bound_active
    assert pe.note.startswith("not determined by this data: reported at the geometry prior")
    assert pe.note.endswith("; poorly determined")
    assert est.parameters["m_pc"] == params["m_pc"]
    held = est.extra["held_at_start"]
    assert set(held) == {"I_pc"} and held["I_pc"]["start"] == pe.value and held["I_pc"]["estimate"] == 0.01
    assert held["I_pc"]["source"] == "the geometry prior"
    assert held["I_pc"]["band"] == pytest.approx([0.0203934, 0.1835406], rel=1e-6)
    assert len(est.warnings) == 1 and est.warnings[0].startswith("I_pc: least squares' value 0.01")


def test_the_band_needs_a_determined_mass():
    """The MuJoCo multisine's last 10 s (slow wheels): least squares put m_pc on its bound 1e-9 kg, not
    determined, and neither is m_e; scaled by that m_pc the band was [5.7e-12, 5.1e-11] kg m^2 and least squares'
    I_pc of 0.064 became 1.7e-11. With no determined mass there is no scale: nothing is replaced, by either
    entry point. An undetermined m_pc (not on its bound) beside a determined m_e = 4.4 kg: the scale is m_e,
    band [1/6, 1.5] x 4.4 x 0.033989 = [0.02492527, 0.2243274] kg m^2, prior 0.0747758 (by hand). A fixed m_pc
    is a scale even where the fit calls it identifiable or not."""
    values = {"m_pc": 1e-9, "m_e": 4.04, "I_pc": 0.064}
    ident = {"m_pc": False, "m_e": False, "I_pc": False}
    assert plausible.plausible_values(values, ident, PAPER, at_bound=("m_pc",)) == (values, {})
    assert plausible.plausible_values(values, {**ident, "m_pc": True}, PAPER, at_bound=("m_pc",)) == (values, {})
    assert plausible.mass_scale(values, ident) is None
    # the same through an Estimate, as least squares reports it
    params = {"m_pc": ParameterEstimate(1e-9, 21.0, (1e-9, 42.0), False, bound_active=True),
              "I_pc": ParameterEstimate(0.064, 1.4, (0.0, 2.8), False)}
    est = Estimate("rigid", "ls", ("m_e", "m_pc", "I_e", "m_pc_f"), np.array([4.04, 1e-9, 0.32, 0.009]),
                   np.eye(4), params, 4, 1.0, extra={"base_identifiable": np.array([False, False, False, True])})
    plausible.report_plausible(est, PAPER)
    assert est.parameters["I_pc"].value == 0.064 and est.warnings == [] and "held_at_start" not in est.extra
    # m_e determined: it is the scale
    out, rep = plausible.plausible_values({"m_pc": 2.0, "m_e": 4.4, "I_pc": 0.01},
                                          {"m_pc": False, "m_e": True, "I_pc": False}, PAPER)
    assert rep["I_pc"].scale == "m_e" and rep["I_pc"].band == pytest.approx((0.02492527, 0.2243274), rel=1e-6)
    assert out["I_pc"] == pytest.approx(0.0747758, rel=1e-6) and "m_e (s_x^2 + s_y^2)" in rep["I_pc"].note
    est.extra["base_identifiable"] = np.array([True, False, False, True])
    est.base_values[0] = 4.4
    plausible.report_plausible(est, PAPER)  # m_pc on its bound: the scale is m_e
    assert est.parameters["I_pc"].value == 0.064  # 0.064 lies inside m_e's band [0.0249, 0.224]: kept
    assert plausible.mass_scale({"m_pc": 3.6}, {"m_pc": False}, fixed=("m_pc",)) == (3.6, "m_pc")
