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

from identification.output_error import fit_output_error, inputs
from identification.output_error import simulate as oe_simulate
from test_output_error_actuators import DELAY, P, _duties, _recording, _times, reference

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
def auto(logs, traces):
    return _fit(logs[1], POSE_SD, delay="auto", init=START)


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
