"""Issue 12: estimates that are always physical, identifiability that holds for both
estimators and both models, intervals that survive model error, adequacy checks.

Data the models do not contain come from the project's MuJoCo roller model
(tests/mismatch_data.py: 12 passive rollers per wheel, soft contacts); where the
point is the estimator's logic, data of the rigid model itself are used.
"""

import math

import numpy as np
import pytest

import mecjax
from identification import adequacy, least_squares as ls
from identification import base_parameters as bp
from identification.output_error import fit_output_error
from identification.report import table
from identification.result import Estimate, ParameterEstimate
from mecjax import sensors, simulation
from mecjax.recording import Recording

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("physical_consistency")

P = mecjax.RobotParams.paper()
PHYSICAL = ("m_pc", "I_pc", "I_k", "f")
GEOMETRY = {k: float(getattr(P, k)) for k in ("R", "r", "s_x", "s_y")}


def _straight(seconds=4.0, dt=4e-3, seed=1):
    t = np.arange(int(seconds / dt)) * dt
    tau = (0.05 * np.sin(2 * np.pi * 0.5 * t) + 0.02)[:, None] * np.ones(4)
    return simulation.simulate_recording(P, tau, dt, noise=sensors.SensorNoise(torque_sd_rel=0.01), seed=seed,
                                         record=("phi",))


def _physical(est):
    for name in PHYSICAL:
        pe = est.parameters[name]
        assert math.isnan(pe.value) or pe.value >= 0, (est.method, name, pe.value)
        if name in ("m_pc", "I_pc") and not math.isnan(pe.value):
            assert pe.value > 0
        if not math.isnan(pe.value):  # (a value held without an interval has none: NaN)
            assert not pe.ci95[0] < 0, (name, pe.ci95)


def test_weighed_mass_fixed_too_heavy_puts_I_k_on_its_bound():
    """Straight line, m_pc fixed at twice the truth: the data determine m_e = m_pc + 4 I_k/rho^2, so the
    unconstrained I_k = (m_e - m_pc) rho^2/4 is negative (checked here by numpy's lstsq on the same rows);
    the bounded solve puts it at 0, says so, and cuts its interval there."""
    rec = _straight()
    fixed = {"m_pc": 2 * float(P.m_pc)}
    est = ls.fit_least_squares(rec, model="rigid", fixed=fixed)
    # the unconstrained solution of the same regression, independently
    d = ls.prepare(rec, "rigid")
    g = bp.check_geometry(rec.geometry)
    sub = bp.substitution(fixed)
    M = bp.RIGID.transform(g) @ sub.S
    A = (d.W @ M).reshape(-1, M.shape[1])
    b = (d.y - d.W @ (bp.RIGID.transform(g) @ sub.c)).reshape(-1)
    z_free, *_ = np.linalg.lstsq(A, b, rcond=1e-10)
    assert z_free[sub.free.index("I_k")] < 0
    pe = est.parameters["I_k"]
    assert pe.value == 0.0 and pe.bound_active and pe.ci95[0] == 0.0 and pe.ci95[1] > 0
    assert pe.to_json()["bound_active"] is True
    assert any("I_k is at its physical bound" in w for w in est.warnings)
    assert "(at bound)" in table(est)
    _physical(est)
    # the true mass: nothing at a bound, I_k near the truth
    good = ls.fit_least_squares(rec, model="rigid", fixed={"m_pc": float(P.m_pc)})
    assert not any(pe.bound_active for pe in good.parameters.values())
    assert good.parameters["I_k"].value == pytest.approx(float(P.I_k), rel=0.2)


def test_all_zero_recording_is_a_clear_error():
    t = np.arange(3000) * 1e-3
    z = np.zeros((3000, 4))
    rec = Recording(t, z, phi=z, phi_dot=z, pose=np.zeros((3000, 3)),
                    geometry=dict(R=P.R, r=P.r, s_x=P.s_x, s_y=P.s_y, g=P.g))
    with pytest.raises(ValueError, match="recording 0.*no excitation"):
        ls.fit_least_squares(rec, model="rigid")
    with pytest.raises(ValueError, match="recording 0.*no excitation"):
        fit_output_error(rec, model="rigid")


def test_straight_line_output_error_holds_what_it_cannot_determine():
    """Straight line from a start 20-50 % off: m_pc, I_k and I_pc are not determined; output error holds
    them: I_pc (nearly no information) stays near its start, m_pc and I_k move only as far as the
    determined m_e = m_pc + 4 I_k/rho^2 requires (both positive, m_pc below m_e: no 1e7 kg), and m_e is
    recovered."""
    rec = _straight(2.0, 2e-2, seed=2)
    start = {"m_pc": 1.5 * float(P.m_pc), "I_pc": 0.5 * float(P.I_pc), "I_k": 1.5 * float(P.I_k), "f": float(P.f)}
    est = fit_output_error(rec, model="rigid", init=start)
    for name in ("m_pc", "I_k", "I_pc"):
        assert not est.parameters[name].identifiable
    v = est.extra["values"]
    assert v["I_pc"] == pytest.approx(start["I_pc"], rel=0.15)  # (the yaw of torque noise: nearly nothing)
    m_e = float(P.m_pc + 4 * P.I_k / P.rho**2)
    assert 0 < v["m_pc"] < 1.02 * m_e and 0 < v["I_k"] < 1.02 * m_e * float(P.rho) ** 2 / 4
    assert 0.5 * start["f"] < v["f"] < 2.0 * start["f"]
    _physical(est)
    truth = np.asarray(bp.RIGID.base_from_physical(P))
    i = est.base_names.index("m_e")
    assert est.extra["base_identifiable"][i]
    assert est.base_values[i] == pytest.approx(truth[i], rel=0.02)


@pytest.fixture(scope="module")
def mj_straight():
    """MuJoCo straight line, 2 s at 50 Hz, encoders only, realistic noise (seed 2), 12 rollers per wheel."""
    pytest.importorskip("mujoco")
    import mismatch_data
    from mecjax.sensors import SensorNoise, apply_noise

    clean = mismatch_data.mujoco_log("straight", 2.0, rate=50.0)
    return apply_noise(clean, SensorNoise.realistic(), 2).replace(pose=None, phi_dot=None,
                                                                  geometry={**clean.geometry, "n_rollers": 12})


def test_straight_line_on_roller_data_least_squares_reports_I_pc_at_its_prior(mj_straight):
    """The same MuJoCo straight line, least squares: its own I_pc is not determined and implausible
    (measured 0.0185 kg m^2, -75 %, with I_k on its bound 0, so it is the base parameter
    I_e = I_pc + 4 I_k L^2/rho^2 itself). Reported instead: the geometry prior 0.5 m_pc (s_x^2 + s_y^2)
    (by hand from the paper's s_x = 0.095 m, s_y = 0.158 m and the reported m_pc), still not identifiable,
    its interval at least the plausible band [1/6, 1.5] m_pc (s_x^2 + s_y^2) (never narrow around the
    prior) and covering the truth; marked as output error marks held values (note, warning,
    extra["held_at_start"]), also in result.json."""
    from identification.report import result_dict

    est = ls.fit_least_squares(mj_straight, model="rigid")
    d2 = 0.095**2 + 0.158**2
    m_pc = est.parameters["m_pc"].value
    pe = est.parameters["I_pc"]
    assert pe.value == pytest.approx(0.5 * m_pc * d2, rel=1e-12)
    assert not pe.identifiable and not pe.bound_active and "geometry prior" in pe.note
    assert pe.ci95[0] <= m_pc * d2 / 6 and pe.ci95[1] >= 1.5 * m_pc * d2  # no narrow interval
    assert pe.ci95[0] <= float(P.I_pc) <= pe.ci95[1]
    held = est.extra["held_at_start"]["I_pc"]
    assert held["source"] == "the geometry prior" and held["start"] == pe.value
    raw = held["estimate"]  # the regression's own value: I_e with I_k at 0
    assert est.parameters["I_k"].value == 0.0
    assert raw == pytest.approx(est.base_values[est.base_names.index("I_e")], rel=1e-9)
    assert not m_pc * d2 / 6 <= raw <= 1.5 * m_pc * d2
    assert any(w.startswith("I_pc: least squares' value") and "geometry prior" in w for w in est.warnings)
    js = result_dict(est)["parameters"]["I_pc"]
    assert js["value"] == pytest.approx(pe.value) and js["identifiable"] is False and "geometry prior" in js["note"]
    _physical(est)


def test_straight_line_on_roller_data_holds_I_pc_at_a_plausible_value(mj_straight):
    """MuJoCo straight line (2 s at 50 Hz, encoders only, realistic noise): least squares' I_pc is not
    determined and implausible (-75 %), so output error starts I_pc at the geometry prior
    0.5 m_pc (s_x^2 + s_y^2) and holds it there. Plausible here: I_pc within [1/6, 1.5] m_pc (s_x^2 + s_y^2)
    (half a uniform plate over the wheelbase, 1/3, up to 1.5 times all of the mass at the wheel centres;
    the truth is 0.60), I_k within
    (0, m_e rho^2 / 4) (the determined m_e = m_pc + 4 I_k / rho^2 bounds it). Before, I_pc was held at least
    squares' -75 % (or released and wandered: +640 % median in the mismatch study)."""
    est = fit_output_error(mj_straight, model="rigid")
    rho2 = float(P.s_x) ** 2 + float(P.s_y) ** 2
    m_e = float(P.m_pc + 4 * P.I_k / P.rho**2)
    start = est.extra["init"]
    assert est.extra["init_source"].startswith("least squares") and "geometry prior" in est.extra["init_source"]
    assert start["I_pc"] == pytest.approx(0.5 * start["m_pc"] * rho2, rel=1e-12)
    for name in ("I_pc", "I_k"):
        pe = est.parameters[name]
        assert not pe.identifiable and name in est.extra["held_at_start"] and "held at" in pe.note, (name, pe)
    assert est.extra["held_at_start"]["I_pc"]["source"] == "the geometry prior"
    # m_pc (and f = m_pc f / m_pc) only through m_e with I_k held: not identifiable either (least squares agrees)
    for name in ("m_pc", "f"):
        assert not est.parameters[name].identifiable, (name, est.parameters[name])
    I_pc, I_k = est.parameters["I_pc"].value, est.parameters["I_k"].value
    assert float(P.m_pc) * rho2 / 6 < I_pc < 1.5 * float(P.m_pc) * rho2, I_pc
    assert I_pc == pytest.approx(start["I_pc"], rel=0.05)
    assert 0 < I_k < m_e * float(P.rho) ** 2 / 4
    _physical(est)


@pytest.fixture(scope="module")
def mj_rich():
    pytest.importorskip("mujoco")
    import mismatch_data

    return mismatch_data.mujoco_log("multisine", 10.0)


def test_paper_model_on_roller_data_never_separates_m_pc_from_I_k(mj_rich):
    """MuJoCo's wheels do not counter-spin (no-slip rollers): both methods say m_pc, I_pc and I_k are
    determined only through m_e, I_e, and print no impossible value."""
    for est in (ls.fit_least_squares(mj_rich, model="paper"), fit_output_error(mj_rich, model="paper")):
        for name in ("m_pc", "I_pc", "I_k", "f"):
            assert not est.parameters[name].identifiable, (est.method, name)
        assert any("do not counter-spin" in w for w in est.warnings), est.method
        _physical(est)
        i = est.base_names.index("m_e")
        assert est.extra["base_identifiable"][i]
        m_e = float(P.m_pc + 4 * P.I_k / P.rho**2)
        if est.method == "ls":
            assert est.base_values[i] == pytest.approx(m_e, rel=0.05)  # measured +3.6 %
        else:  # the paper model has no Coriolis force: its motion fit is off (measured: m_e -13 %), and says so
            assert any("not the truth" in w for w in est.warnings)


def test_rigid_model_on_roller_data_warns_and_its_intervals_cover(mj_rich):
    """Rigid model on MuJoCo roller data: physical values, the output-error variance factor far above the
    noise level with the model-error warning, residual groups reported, and the (cluster-robust) 95 %
    intervals cover the truth for at least 3 of the 4 parameters with each method."""
    truth = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}
    est_ls = ls.fit_least_squares(mj_rich, model="rigid")
    est_oe = fit_output_error(mj_rich, model="rigid")
    for est in (est_ls, est_oe):
        _physical(est)
        assert set(est.fit["groups"]) and all(
            set(g) == {"rms", "relative_rms", "variance_factor", "lag1_autocorrelation"} for g in est.fit["groups"].values())
        assert np.isfinite(est.fit["variance_factor"])
        covered = sum(est.parameters[k].ci95[0] <= truth[k] <= est.parameters[k].ci95[1] for k in truth)
        assert covered >= 3, (est.method, {k: est.parameters[k].ci95 for k in truth})
    assert est_oe.fit["variance_factor"] > 4
    assert any("not the truth" in w for w in est_oe.warnings)
    # the residuals of a model error are correlated in time, unlike sensor noise
    assert est_oe.fit["groups"]["phi"]["lag1_autocorrelation"] > 0.5


def _estimate(values, stderrs, model="rigid", init=None):
    params = {}
    for name in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
        if name in values:
            v, s = values[name], stderrs[name]
            params[name] = ParameterEstimate(v, s, (v - 1.96 * s, v + 1.96 * s), True)
        else:
            params[name] = ParameterEstimate(math.nan, math.nan, (math.nan, math.nan), False)
    names = ("m_e", "m_pc", "I_e", "m_pc_f")
    theta = np.zeros(4)
    if all(k in values for k in PHYSICAL):  # the base parameters of the values (what a simulation of the fit takes)
        assert bp.base_parameters(model).names == names
        theta = np.asarray(bp.base_parameters(model).base_from_physical(bp.params_from_physical(values, GEOMETRY)))
    return Estimate(model, "x", names, theta, np.zeros((4, 4)), params, 4, 1.0,
                    extra={"init": init, "values": values, "base_identifiable": np.ones(4, bool)})


def test_adequacy_flags_disagreement_beyond_the_combined_interval():
    """Hand values: 3.6 +- 0.01 against 3.65 +- 0.01 differ by 3.5 combined standard errors (flagged);
    I_pc 0.07 +- 0.01 against 0.08 +- 0.01 by 0.7 (not)."""
    a = _estimate({"m_pc": 3.6, "I_pc": 0.07}, {"m_pc": 0.01, "I_pc": 0.01})
    b = _estimate({"m_pc": 3.65, "I_pc": 0.08}, {"m_pc": 0.01, "I_pc": 0.01})
    d = adequacy.disagreements(a, b)
    assert [x["name"] for x in d] == ["m_pc"] and d[0]["z"] == pytest.approx(0.05 / math.hypot(0.01, 0.01))
    warn = adequacy.compare(a, b)
    assert len(warn) == 1 and "m_pc" in warn[0]
    # 3.6 +- 1e-7 against 3.6000036: 25 combined standard errors apart, but 1e-6 of the value (numerics alone)
    tiny_a = _estimate({"m_pc": 3.6}, {"m_pc": 1e-7})
    tiny_b = _estimate({"m_pc": 3.6 * (1 + 1e-6)}, {"m_pc": 1e-7})
    assert adequacy.disagreements(tiny_a, tiny_b) == []
    assert len(adequacy.disagreements(tiny_a, tiny_b, min_relative=0.0)) == 1


def test_adequacy_flags_an_output_error_fit_worse_than_its_start_on_held_out_data():
    """Held-out data simulated with the true parameters: a fit that moved from the truth (its start) to
    wrong values predicts them worse, and compare says so; the reverse does not fire."""
    truth = {"m_pc": float(P.m_pc), "I_pc": float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}
    wrong = {"m_pc": 1.3 * truth["m_pc"], "I_pc": 0.7 * truth["I_pc"], "I_k": truth["I_k"], "f": truth["f"]}
    t = np.arange(100) * 0.02
    rng = np.random.default_rng(0)
    tau = 0.05 * np.sin(np.pi * t[:, None] * np.array([1, 2, 3, 1.5]) + rng.uniform(0, 6, 4))
    held = simulation.simulate_recording(P, tau, 0.02, model="rigid", record=("phi", "pose"))
    ls_like = _estimate(truth, {k: 1.0 for k in truth})
    worse = adequacy.compare(ls_like, _estimate(wrong, {k: 1.0 for k in truth}, init=truth), held_out=held)
    assert any("worse than its start" in w for w in worse)
    better = adequacy.compare(ls_like, _estimate(truth, {k: 1.0 for k in truth}, init=wrong), held_out=held)
    assert not any("worse than its start" in w for w in better)


def test_all_translation_log_determines_only_m_e_and_m_pc_f():
    """Forces in varying directions, no yaw moment: the robot translates without turning, so there is no
    Coriolis force (m_pc and I_k enter only through m_e) and no rotation (I_pc not at all). Neither method
    calls those identifiable, both recover m_e, and no value is impossible."""
    from mecjax.kinematics import J

    dt = 1e-2
    t = np.arange(400) * dt
    fx = 0.6 * np.sin(2 * np.pi * 0.4 * t) + 0.3 * np.sin(2 * np.pi * 1.1 * t)
    fy = 0.5 * np.sin(2 * np.pi * 0.7 * t + 1.0) + 0.2 * np.sin(2 * np.pi * 1.7 * t)
    Jm = np.asarray(J(P))
    tau = np.stack([fx, fy, np.zeros_like(t)], axis=1) @ Jm.T * float(P.rho) / 4
    rec = simulation.simulate_recording(P, tau, dt, model="rigid", noise=sensors.SensorNoise(encoder_counts=4096),
                                        seed=3, record=("phi", "pose"))
    assert np.max(np.abs(rec.pose[:, 2])) < 1e-9 and np.ptp(rec.pose[:, 0]) > 0.05 and np.ptp(rec.pose[:, 1]) > 0.05
    truth = np.asarray(bp.RIGID.base_from_physical(P))
    i = bp.RIGID.names.index("m_e")
    est_ls = ls.fit_least_squares(rec, model="rigid", spec=ls.FilterSpec(cutoff_hz=10.0))
    est_oe = fit_output_error(rec, model="rigid")
    for est in (est_ls, est_oe):
        for name in ("m_pc", "I_k", "I_pc"):
            assert not est.parameters[name].identifiable, (est.method, name)
        _physical(est)
        assert est.extra["base_identifiable"][i]
        assert est.base_values[i] == pytest.approx(truth[i], rel=0.03), est.method


def test_held_parameters_are_printed_at_their_value_and_a_missing_one_says_why():
    """The last 10 s of the MuJoCo multisine (slow wheels), output error: rank 2-3 of 4, m_pc, I_pc, I_k held at
    their least-squares start, their directions numerically null at the optimum, so the report's information
    gave them no value (NaN) and the table printed none at all. A held parameter is reported at the fit's value
    (positive, near its start), not identifiable, without an interval; one neither determined nor held (f here)
    keeps no value, and one line under the table says so."""
    from identification.output_error.fit import _held_at_start

    nan = math.nan
    blank = {n: ParameterEstimate(nan, nan, (nan, nan), False, note="not determined by this data")
             for n in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp")}
    fitted = {"m_pc": 1e-9, "I_pc": 0.0643, "I_k": 0.00262, "f": 8.4e6}
    est = Estimate("rigid", "output-error", ("m_e", "m_pc", "I_e", "m_pc_f"), np.array([4.2, 1e-9, 0.34, 0.0084]),
                   np.eye(4), blank, 3, 1.0, extra={"values": fitted, "free": ["log m_pc", "log I_pc", "log I_k",
                                                                                 "log m_pc_f"]})
    names = ["log m_pc", "log I_pc", "log I_k", "log m_pc_f"]
    held = np.eye(4)[:, :3]  # m_pc, I_pc, I_k held; log m_pc_f free
    start = {"m_pc": 1e-9, "I_pc": 0.0640, "I_k": 0.00252, "f": 9.2e6}
    est = _held_at_start(est, start, {k: "least squares" for k in start}, held, names)
    assert set(est.extra["held_at_start"]) == {"m_pc", "I_pc", "I_k"}
    for name in ("m_pc", "I_pc", "I_k"):
        pe = est.parameters[name]
        assert pe.value == fitted[name] and not pe.identifiable and math.isnan(pe.stderr)
        assert "held at" in pe.note and "from least squares" in pe.note
    assert math.isnan(est.parameters["f"].value)
    text = table(est, show_warnings=False)
    rows = {line.split()[0]: line for line in text.splitlines() if line.split()}
    assert "0.0643" in rows["I_pc"] and "1e-09" in rows["m_pc"]
    assert rows["I_pc"].split()[2:4] == ["-", "-"]  # no standard error, no interval
    assert "no value for f: the data determine 3 of 4 parameter combinations" in text


def test_a_least_squares_value_on_its_bound_does_not_start_output_error():
    """Least squares' m_pc on its bound (1e-9 kg, where the constrained solver stopped on a window that does
    not determine it) is no start: output error would hold it there. The default start's value is used
    instead, as for least squares' I_k = 0; a positive value off its bound is used as it is."""
    from identification.output_error.parameterisation import _GENERIC, _physical_values

    nan = math.nan
    params = {"m_pc": ParameterEstimate(1e-9, nan, (0.0, 5.0), False, bound_active=True),
              "I_pc": ParameterEstimate(0.064, 0.01, (0.04, 0.08), True),
              "I_k": ParameterEstimate(0.0, nan, (0.0, 1e-3), False, bound_active=True),
              "f": ParameterEstimate(0.002, 1e-4, (0.0018, 0.0022), True)}
    ls = Estimate("rigid", "ls", (), np.zeros(0), np.zeros((0, 0)), params, 0, 1.0)
    assert _physical_values(ls, "init") == {"I_pc": 0.064, "f": 0.002}
    assert _GENERIC["m_pc"] > 1.0  # what replaces it: the paper's robot
