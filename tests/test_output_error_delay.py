"""Output error estimates the input delay (issue 13: ``--delay auto``), by the profile of its cost over the delay.

The log is the independent reference of :mod:`test_output_error_actuators`: chained
``mecjax.rollout`` pieces with the DC motor in the loop, on irregular 40 Hz sample
times, the duty held and acting ``DELAY`` = 13.7 ms later (a multiple of nothing).
All cases use one log shape, so one compiled fit serves them.
"""

from __future__ import annotations

import json
import warnings

import jax
import numpy as np
import pytest

from identification.output_error import delay_profile, fit, fit_output_error, inputs, jacobian, normal_equations
from identification.output_error import simulate as oe_simulate
from test_output_error_actuators import DELAY, P, _duties, _recording, _times, reference

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("output_error_delay")

jax.config.update("jax_enable_x64", True)

POSE_SD = 1e-4  # [m, m, rad] white noise of the noisy log


@pytest.fixture(scope="module")
def logs():
    t = _times(n=121)  # 3 s at 40 Hz, +-20 % jitter
    u = _duties(t, stops=True)
    rec = _recording(t, u, reference(t, u), "duty")
    rng = np.random.default_rng(3)
    return rec, rec.replace(pose=rec.pose + rng.normal(0.0, POSE_SD, rec.pose.shape))


def _fit(rec, sd, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_output_error(rec, segments=2, weights={"pose": (sd, sd, sd)}, **kw)


@pytest.fixture(scope="module")
def traces():
    """Calls of the per-segment simulation (each a trace of the compiled fit, not a run of it)."""
    calls = []
    original = oe_simulate._segment

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    oe_simulate._segment = counted
    yield calls
    oe_simulate._segment = original


# start values 10-20 % off, and the delay 1.7 ms off (no least-squares start: the range searched is
# the start +- a tenth of the median sample interval)
START = {"m_pc": 14.0, "I_pc": 0.2, "I_k": 3.3e-4, "f": 2.3e-3, "delay": 0.012}


@pytest.fixture(scope="module")
def captured():
    """What the fits of this module passed to the delay's input-noise variance (the last call)."""
    return {}


@pytest.fixture(scope="module")
def auto(logs, traces, captured):
    original, original_regrid = fit._delay_input_variance, inputs.regrid

    def capture(*args):
        captured["args"] = args
        return original(*args)

    def capture_regrid(recs_in, recs, grids, d):
        captured["grids"] = grids
        return original_regrid(recs_in, recs, grids, d)

    fit._delay_input_variance, inputs.regrid = capture, capture_regrid
    try:
        return _fit(logs[1], POSE_SD, delay="auto", init=START)
    finally:
        fit._delay_input_variance, inputs.regrid = original, original_regrid


def test_auto_delay_interval_covers_the_truth(auto):
    """Noisy pose (sd 0.1 mm): the reported 95 % interval covers the true delay and is narrow (a fraction of a
    millisecond), so the estimate is within that interval's half-width of the truth; the search started from
    init's delay, and its range holds the truth."""
    d = auto.extra["delay"]
    lo, hi = d["ci95"]
    assert not d["fixed"] and d["identifiable"]
    assert lo <= DELAY <= hi, (d["value"], d["ci95"])
    assert 0 < hi - lo < 1e-3
    assert abs(d["value"] - DELAY) <= 0.5 * (hi - lo)
    assert d["stderr"] == pytest.approx(np.sqrt(auto.extra["delay_variance"]))
    assert d["start"] == {"value": START["delay"], "ci95": None, "source": "init"}
    assert d["bounds"][0] < DELAY < d["bounds"][1]
    pe = auto.parameters["delay"]
    assert pe.value == d["value"] and not pe.fixed and pe.identifiable and tuple(pe.ci95) == (lo, hi)
    for name, v in (("m_pc", float(P.m_pc)), ("I_pc", float(P.I_pc)), ("f", float(P.f))):
        assert abs(auto.parameters[name].value / v - 1) < 0.02, name


def test_auto_delay_widens_the_other_parameters_intervals(logs, auto):
    """The delay's variance is added to the other parameters' covariance: a parameter's variance is that of the
    fit with the delay held fixed at the same value (the fixed-delay code path) plus (d theta / d delay)^2
    var(delay), the slope by central differences of two more fixed-delay fits, 0.5 ms either side."""
    d, var = auto.extra["delay"]["value"], auto.extra["delay_variance"]
    held, plus, minus = (_fit(logs[1], POSE_SD, delay=d + e, init=START) for e in (0.0, 5e-4, -5e-4))
    assert held.parameters["delay"].fixed
    for name in ("I_pc", "I_k", "f"):
        a, h = auto.parameters[name], held.parameters[name]
        assert a.value == pytest.approx(h.value, rel=1e-4), name
        slope = (plus.parameters[name].value - minus.parameters[name].value) / 1e-3
        assert a.stderr > h.stderr, name
        assert a.stderr == pytest.approx(np.sqrt(h.stderr**2 + slope**2 * var), rel=0.05), name


def test_no_recompilation_between_delays(logs, auto, traces):
    """The delay changes only the sub-steps' values (padded to one shape): the profile's delays and a second fit
    at other delays trace the compiled fit no further."""
    rec = logs[1]
    t, u = rec.t, inputs.input_samples(rec)
    K, Ls = 2, 61
    width = inputs.micro_width(t, K, Ls, (0.0, 0.04))
    grids = [inputs.micro_grid(t, u, K, Ls, delay=d, width=width) for d in (0.0, 0.0137, 0.031)]
    assert len({g.h.shape for g in grids}) == 1
    for g in grids:  # every grid spans the same sample times: its sub-steps add up to the segments' spans
        assert np.allclose(g.h.sum(axis=1), [t[Ls] - t[0], t[-1] - t[Ls]])
    with pytest.raises(ValueError, match="width"):
        inputs.micro_grid(t, u, K, Ls, delay=0.0137, width=1)
    assert len(auto.extra["delay"]["profile"]["delays"]) >= 5
    n_first = len(traces)
    assert n_first > 0
    again = _fit(rec, POSE_SD, delay="auto", max_iter=2, init=auto)  # started from the estimate: other delays
    assert again.extra["delay"]["profile"]["delays"] != auto.extra["delay"]["profile"]["delays"]
    assert len(traces) == n_first


def test_cli_output_error_and_both_estimate_the_delay(logs, tmp_path):
    from mecjax.cli import main
    from mecjax.recording import save

    path = tmp_path / "duty.npz"
    save(logs[1], path)
    for method in ("output-error", "both"):
        out = tmp_path / method
        rc = main(["identify", str(path), "--method", method, "--delay", "auto", "--out", str(out), "--no-figures",
                   "--segments", "2", "--noise", f"pose={POSE_SD},{POSE_SD},{POSE_SD}", "--quiet"]
                  + (["--max-iter", "2"] if method == "output-error" else []))
        assert rc == 0
        res = json.loads(((out / "output-error") if method == "both" else out).joinpath("result.json").read_text())
        d = res["delay"]
        assert d["fixed"] is False and d["ci95"][0] <= DELAY <= d["ci95"][1], d
        assert res["parameters"]["delay"]["value"] == pytest.approx(d["value"])
        if method == "both":  # output error refined least squares' estimate, searching around it
            ls = json.loads((out / "ls" / "result.json").read_text())["delay"]
            assert d["start"]["value"] == pytest.approx(ls["value"]) and "least squares" in d["start"]["source"]
            assert abs(d["value"] - DELAY) < abs(ls["value"] - DELAY)


def test_delay_variance_adds_the_input_noise_share():
    """Hand values: sigma^2 / C'' plus input / C''^2; the cluster-robust one where it is larger."""
    var, kind = delay_profile.delay_variance(4.0, 2.0, None, 8.0)
    assert var == pytest.approx(2.0 / 4.0 + 8.0 / 16.0) and "input's noise" in kind
    var, kind = delay_profile.delay_variance(4.0, 2.0, None, None)
    assert var == pytest.approx(0.5) and "input" not in kind
    g = np.full(12, 3.0)  # 12 segments: cluster-robust 12 * 9 / 16 = 6.75 > 1
    assert delay_profile.delay_variance(4.0, 2.0, g, 8.0)[0] == pytest.approx(6.75)


def test_profile_slope_is_the_parabola_slope():
    """The slope at the minimum of a quantity known at three points: exact for a quadratic."""
    d, pts = 0.02, (0.0195, 0.02, 0.0205)
    prof = delay_profile.DelayProfile(d, 0.0, 1.0, np.zeros(1), None, None, [], [], (0, 1), False,
                                      tuple((p, None) for p in pts))
    q = [np.array([3.0 + 5.0 * (p - d) + 7.0 * (p - d) ** 2, -2.0 * (p - d)]) for p in pts]
    np.testing.assert_allclose(delay_profile.profile_slope(prof, q), [5.0, -2.0], rtol=1e-9)


VOLTAGE_SD = 0.05  # [V]


def test_input_noise_of_the_delay_matches_finite_differences_of_the_input(logs, auto, captured):
    """The recorded input's noise is process noise to output error: the delay's variance adds
    ``sum_s var ((dr/dd)^T dr/du_s)^2 / C''^2``. Its sum (by one VJP through the sub-steps), for a supply-voltage
    reading with noise sd 0.05 V (one reading for the four wheels): each sample's gradient against central
    finite differences along random directions of the recorded voltage, the log re-gridded and simulated again
    at the optimum, the change of the residuals' projection on the profile's residual slope ``dr/dd``. Without a
    known input noise the fit adds nothing."""
    assert auto.extra["delay_input_score_variance"] is None and "input" not in auto.extra["delay"]["method"]
    prof, x, recs, layout, opts, coords, S_ref = captured["args"]
    noisy = [r._replace(torque_var=VOLTAGE_SD**2) for r in recs]
    value = fit._delay_input_variance(prof, x, noisy, layout, opts, coords, S_ref)
    cot = np.asarray(delay_profile.profile_slope(prof, [pt[3].residuals[0] for _, pt in prof.points]))
    z, S_list = normal_equations._unpack(x, recs, S_ref, layout.p)
    rec, r = logs[1], recs[0]

    def projection(voltage):
        rp = inputs.regrid([rec.replace(voltage=voltage)], recs, captured["grids"], prof.value)[0]
        res = jacobian._residuals(z, coords.lin, S_list[0], rp.tau, r.y, r.w, r.geometry, r.dt, opts.slope,
                                  **opts.static(), actuator=r.actuator)[0]
        return float(np.sum(cot * np.asarray(res)))

    g = normal_equations._input_sample_gradients(z, S_list, recs, opts, coords, [cot])[0]  # (N,) per voltage sample
    assert g.shape == rec.voltage.shape and value == pytest.approx(VOLTAGE_SD**2 * float(np.sum(g**2)), rel=1e-12)
    v0 = np.asarray(rec.voltage, dtype=np.float64)
    eps = 1e-4  # [V]
    rng = np.random.default_rng(0)
    for _ in range(3):  # the voltage moved along random directions: the change is g . direction
        e = rng.normal(size=v0.shape)
        fd = (projection(v0 + eps * e) - projection(v0 - eps * e)) / (2 * eps)
        assert fd == pytest.approx(float(g @ e), rel=1e-4)


def _linear_profile_problem(prior_sd):
    """A linear least-squares problem in three log-parameters ``z`` (the second, ``z_1``, plays ``log I_k``),
    two initial states and the delay ``d``: residuals ``r = J x + j d - y``. Returns ``(J, j, y, inner)``,
    ``inner(h)`` the delay profile's inner fit with ``z_1`` held at ``h`` (the other variables solved exactly),
    returning what :func:`fit._profile_delay`'s inner fits return (an ``_Eval`` with the full gradient ``J^T r``
    and normal matrix ``J^T J``)."""
    rng = np.random.default_rng(5)
    n, nv, p = 40, 5, 3
    J = rng.normal(size=(n, nv))
    J[:, 1] *= 0.05  # the held direction: weakly determined
    j = rng.normal(size=n) * 10.0 + 400.0 * J[:, 1]  # [1/s] the delay's column, correlated with z_1
    y = J @ np.array([0.1, -0.3, 0.2, 0.5, -0.4]) + j * 0.02 + rng.normal(0.0, 0.1, n)
    free = [0, 2, 3, 4]

    def inner_at(h):
        def inner(d, x_warm, distance):
            x = np.zeros(nv)
            x[1] = h
            x[free] = np.linalg.lstsq(J[:, free], y - j * d - J[:, 1] * h, rcond=None)[0]
            r = J @ x + j * d - y
            ev = normal_equations._Eval(0.5 * float(r @ r), J.T @ J, J.T @ r, [r])
            return ev.cost, x, None, ev, None
        return inner

    return J, j, y, p, inner_at


def test_held_direction_widens_the_delay_by_its_variance_through_the_delays_sensitivity():
    """The delay's profile holds the directions the fit held (``I_k`` at its start): its curvature gives the
    delay's variance *given* them, as if they were known. :func:`fit._delay_held_terms` and
    :func:`delay_profile.held_share` add their share, checked on a linear problem (exact Gaussian) against two
    independent computations: the sensitivity ``dd*/dh`` against the profile searched again with the held value
    moved +-0.05 either way, and the total variance against the delay's entry of the inverse of the joint
    information over every variable and the delay (the held direction with its prior). The interval is wider
    than with the held value known (the profile's curvature alone). With the start off (0.3), the start's offset
    the data see against the held direction's step to the joint optimum with the prior (an augmented
    least-squares solve), and its part of the share."""
    prior_sd = 0.4
    J, j, y, p, inner_at = _linear_profile_problem(prior_sd)
    h0, s2 = 0.0, 0.01
    prof = delay_profile.profile(inner_at(h0), (0.0, 0.05), 0.02, (0.0, 0.1), xatol=1e-9)
    held = np.eye(p)[:, [1]]
    cross, F_hh, H, grad = fit._delay_held_terms(prof, held, prof.best[3], p)
    share, sens, Sigma_h, _, _ = delay_profile.held_share(prof.curvature, cross, F_hh, s2, prior_sd=prior_sd)
    # refits at the held value moved: the delay's sensitivity
    dh = 0.05
    moved = [delay_profile.profile(inner_at(h0 + e), (0.0, 0.05), 0.02, (0.0, 0.1), xatol=1e-9).value
             for e in (dh, -dh)]
    assert abs(H[1, 0]) == pytest.approx(1.0)  # H spans z_1 (its sign is the QR's)
    assert sens[0] * H[1, 0] == pytest.approx((moved[0] - moved[1]) / (2 * dh), rel=1e-4)
    # the joint information over (x, d), the held direction with its prior: the delay's marginal variance
    K = np.column_stack([J, j])
    info = K.T @ K
    info[1, 1] += s2 / prior_sd**2
    exact = s2 * np.linalg.inv(info)[-1, -1]
    given = s2 / prof.curvature
    assert given + share == pytest.approx(exact, rel=1e-6)
    assert share > 0.5 * given  # widened: the held direction matters here
    # the start's offset the data see: the held direction's step to the joint optimum of every variable and the
    # delay with the prior about the start (an augmented least-squares solve)
    h0 = 0.3
    prof = delay_profile.profile(inner_at(h0), (0.0, 0.05), 0.02, (0.0, 0.1), xatol=1e-9)
    cross, F_hh, H, grad = fit._delay_held_terms(prof, held, prof.best[3], p)
    total, sens, Sigma_h, delta, part = delay_profile.held_share(prof.curvature, cross, F_hh, s2, prior_sd=prior_sd,
                                                                 gradient=grad)
    row = np.zeros(K.shape[1])
    row[1] = np.sqrt(s2) / prior_sd
    joint = np.linalg.lstsq(np.vstack([K, row]), np.append(y, row[1] * h0), rcond=None)[0]
    assert delta[0] * H[1, 0] == pytest.approx(joint[1] - h0, rel=1e-6)
    assert part == pytest.approx((sens[0] * delta[0]) ** 2) and total == pytest.approx(share + part, rel=1e-6)
    # nothing held: nothing added
    assert delay_profile.held_share(prof.curvature, np.zeros(0), np.zeros((0, 0)), s2, gradient=np.zeros(0))[0] == 0.0
    assert fit._delay_held_terms(prof, np.zeros((p, 0)), prof.best[3], p) is None


def test_a_parameter_mostly_in_a_held_direction_is_not_identifiable():
    """Issue 13's 40 Hz logs: the fit held a direction 0.94 ``log I_k`` (0.34 ``log I_pc``) and reported ``I_k``
    identifiable at +80 % with the all-free covariance's 13 % standard error about the start's value. A
    parameter whose log coordinate lies more than HELD_SHARE (0.5) in the held directions is not identifiable
    and is reported held at its start; one lying less in them (``I_pc``, 0.34) keeps its call. The information
    is large (every parameter determined with all directions free), so only the held share decides."""
    from types import SimpleNamespace

    from identification.result import ParameterEstimate

    names = ("log m_pc", "log I_pc", "log I_k", "log m_pc_f")
    h = np.array([0.0, -0.34, 0.94, 0.0])
    held = (h / np.linalg.norm(h))[:, None]
    params = {n: ParameterEstimate(1.0, 0.01, (0.98, 1.02), True) for n in ("m_pc", "I_pc", "I_k", "f")}
    est = SimpleNamespace(parameters=dict(params), extra={})
    ev = SimpleNamespace(A=np.eye(4) * 1e6)
    est = fit._determined_only_given_held(est, ev, 4, 1.0, held, names)
    assert not est.parameters["I_k"].identifiable and "held at the start" in est.parameters["I_k"].note
    assert all(est.parameters[n].identifiable for n in ("m_pc", "I_pc", "f"))
    start = {"m_pc": 13.0, "I_pc": 0.25, "I_k": 3e-4, "f": 0.004}
    est = fit._held_at_start(est, start, {"I_k": "least squares"}, held, names)
    assert est.extra["held_at_start"] == {"I_k": {"start": 3e-4, "source": "least squares"}}
