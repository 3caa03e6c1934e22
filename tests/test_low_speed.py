"""Least squares' low-speed rows (identification.low_speed): the mask against hand cases, the filter's
support against an independent impulse response, and the bias of a sticking wheel's friction removed.

The log with "stiction" is made by the rigid model with a friction law far steeper than the estimator's
(4.2): ``N f tanh(slope / 2 phi_dot)`` with slope 60 s/rad, as MuJoCo's joint ``frictionloss``, a
Coulomb law regularised over a few hundredths of a rad/s (79 % of ``N f`` at 0.02-0.05 rad/s). Its
wheels creep at a few hundredths of a rad/s where the applied torque is below ``N f``, i.e. stick.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

import mecjax
from identification import differentiation as dif
from identification import least_squares as ls
from identification import low_speed
from mecjax.excitation import default_excitation
from mecjax.friction import SmoothSign
from mecjax.simulation import simulate_recording

jax.config.update("jax_enable_x64", True)
P = mecjax.RobotParams.paper()
TRUTH = {"m_pc": float(P.m_p + 4 * P.m_k), "I_pc": float(P.I_pzp + 4 * P.I_kzp), "I_k": float(P.I_k),
         "f": float(P.f)}


def test_mask_marks_slow_wheels_and_reversals_and_dilates_by_hand():
    w = np.full((12, 4), 2.0)
    w[5, 2] = 0.3  # below 0.5 rad/s (no reversal)
    w[7, 3] = -0.3  # reverses and back: rows 6, 7, 8
    w[10:, 0] = -2.0  # wheel 1 reverses between rows 9 and 10, never slower than 2 rad/s
    got = low_speed.low_speed_rows(w, 0.5)
    assert np.flatnonzero(got).tolist() == [5, 6, 7, 8, 9, 10]
    got = low_speed.low_speed_rows(w, 0.5, margin=1)
    assert np.flatnonzero(got).tolist() == list(range(4, 12))
    w2 = np.full((10, 4), 1.0)
    w2[2, 1], w2[8, 3] = 0.1, 0.2
    assert np.flatnonzero(low_speed.low_speed_rows(w2, 0.5, margin=2)).tolist() == [0, 1, 2, 3, 4, 6, 7, 8, 9]
    assert np.flatnonzero(low_speed.low_speed_rows(w2, 0.15, margin=1)).tolist() == [1, 2, 3]
    assert np.flatnonzero(low_speed.low_speed_rows(w, 2.5)).tolist() == list(range(12))  # every wheel is slower
    assert not low_speed.low_speed_rows(w, 0.0, margin=3).any()  # 0: off
    with pytest.raises(ValueError, match="low_speed"):
        low_speed.low_speed_rows(w, -1.0)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        low_speed.low_speed_rows(w[:, :3], 0.5)


def test_filter_support_against_the_autocorrelation_of_the_one_pass_response():
    # forward-backward filtering = the one-pass impulse response correlated with itself
    fs, spec = 1000.0, dif.FilterSpec()
    sos = signal.butter(spec.order, spec.cutoff_hz, fs=fs, output="sos")
    x = np.zeros(8000)
    x[0] = 1.0
    h1 = signal.sosfilt(sos, x)
    h = np.abs(np.correlate(h1, h1, mode="full"))  # centred at len(h1) - 1
    c, total = h1.size - 1, None
    total = h.sum()
    for tol in (0.1, 0.01):
        K = low_speed.filter_support(spec, fs, tol)
        outside = lambda k: total - h[c - k: c + k + 1].sum()
        assert outside(K) <= tol * total < outside(K - 1)
    assert low_speed.filter_support(dif.FilterSpec("none"), fs) == 0


@pytest.fixture(scope="module")
def sticky():
    T = 10.0
    exc = default_excitation(T)
    t = np.arange(int(T * 1000)) / 1000.0
    tau = np.asarray(exc.torque_samples(P, jnp.asarray(t), model="rigid"))
    return simulate_recording(P, tau, 1e-3, model="rigid", state0=exc.initial_state(P), record=("phi",),
                              sign=SmoothSign(60.0))


def _errors(est):
    return {k: est.parameters[k].value / TRUTH[k] - 1 for k in TRUTH}


def test_sticking_friction_biases_least_squares_and_the_low_speed_rows_remove_it(sticky):
    off = ls.fit_least_squares(sticky, model="rigid", low_speed=0.0)
    off_default = ls.fit_least_squares(sticky, model="rigid")  # the default keeps every row
    assert off_default.fit["low_speed"]["rows_dropped"] == 0
    on = ls.fit_least_squares(sticky, model="rigid", low_speed=low_speed.STICTION_LOW_SPEED)  # 0.5 rad/s
    e_off, e_on = _errors(off), _errors(on)
    # the estimator's gentle tanh(5 phi_dot) against a sticking wheel: I_pc, I_k and f off by about 1 %
    assert max(abs(e_off[k]) for k in ("I_pc", "I_k", "f")) > 0.008, e_off
    assert max(abs(v) for v in e_on.values()) < 0.003, e_on
    n = off.fit["low_speed"]["rows_kept"]
    assert off.fit["low_speed"]["rows_dropped"] == 0
    rep = on.fit["low_speed"]
    assert rep["threshold"] == 0.5 and rep["rows_dropped"] + rep["rows_kept"] == n
    # the rows left out are those with a wheel slower than 0.5 rad/s (or reversing) in the filtered motion
    m = dif.wheel_motion(sticky)
    inner = m.phi_dot[m.edge: -m.edge]
    assert rep["rows_dropped"] >= int(np.sum(np.any(np.abs(inner) < 0.5, axis=1)))
    assert 0.1 * n < rep["rows_dropped"] < 0.6 * n
    assert on.fit["recordings"][0]["low_speed"]["rows_dropped"] == rep["rows_dropped"]
    # a margin leaves out more
    wide = ls.fit_least_squares(sticky, model="rigid", low_speed=0.5, low_speed_margin=0.05)
    assert wide.fit["low_speed"]["rows_dropped"] > rep["rows_dropped"]


def test_every_row_slow_is_a_clear_error(sticky):
    with pytest.raises(ValueError, match="low-speed row.*lower low_speed"):
        ls.fit_least_squares(sticky, model="rigid", low_speed=1e3)
    with pytest.raises(ValueError, match="low_speed_margin must be a finite number of s >= 0"):
        ls.fit_least_squares(sticky, model="rigid", low_speed=0.5, low_speed_margin=-0.1)


def test_identify_flags_and_report(sticky, tmp_path, capsys):
    from mecjax import recording
    from mecjax.cli import main

    path = tmp_path / "sticky.npz"
    recording.save(sticky.slice(0, 4000), path)
    assert main(["identify", str(path), "--out", str(tmp_path / "a"), "--no-figures", "--low-speed", "0.5"]) == 0
    text = capsys.readouterr().out
    res = json.loads((tmp_path / "a" / "result.json").read_text())
    slow = res["fit"]["low_speed"]
    assert slow["threshold"] == 0.5 and slow["rows_dropped"] > 0
    assert f"low-speed samples left out: {slow['rows_dropped']} of {slow['rows_dropped'] + slow['rows_kept']}" in text
    assert main(["identify", str(path), "--out", str(tmp_path / "b"), "--no-figures"]) == 0  # default: off
    assert "low-speed samples" not in capsys.readouterr().out
    res = json.loads((tmp_path / "b" / "result.json").read_text())
    assert res["fit"]["low_speed"]["rows_dropped"] == 0
    assert main(["identify", str(path), "--out", str(tmp_path / "c"), "--no-figures", "--low-speed", "-1"]) == 2
    assert "--low-speed" in capsys.readouterr().err


def test_covariance_blocks_are_blocks_of_time_across_gaps():
    # rows 0-2 and 10-13 of a 0.1 s grid, blocks of 0.3 s: [0, 0.3) holds rows 0-2, the blocks inside the
    # gap hold none, [0.9, 1.2) rows 10-11, [1.2, 1.4) rows 12-13 (not a short tail: 2 of 3 grid steps)
    keep = np.array([0, 1, 2, 10, 11, 12, 13])
    t = 0.1 * keep
    a = np.ones((7, 1, 1))
    r = np.arange(7.0).reshape(7, 1)
    got = [float(s[0]) for s in ls._block_scores(a, r, t, 0.3, keep)]
    assert got == [0 + 1 + 2, 3 + 4, 5 + 6]
    # without gaps: blocks of rows (4 of 0.1 s), a tail under half a block (1 row) joined to the last one
    r9 = np.arange(9.0).reshape(9, 1)
    got = [float(s[0]) for s in ls._block_scores(np.ones((9, 1, 1)), r9, 0.1 * np.arange(9), 0.4)]
    assert got == [0 + 1 + 2 + 3, 4 + 5 + 6 + 7 + 8]
