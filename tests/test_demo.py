"""``mecjax demo`` and its bundled recording."""

import numpy as np
import pytest

import mecjax
from identification import base_parameters as bp
from identification.least_squares import fit_least_squares
from mecjax import recording
from mecjax.cli import demo, main


@pytest.fixture(scope="module")
def bundled():
    return recording.load(demo.demo_recording_path())


def test_bundled_recording_is_what_the_docs_say(bundled):
    path = demo.demo_recording_path()
    assert path.stat().st_size < 400_000  # small enough to ship
    assert bundled.groups == ("phi",)
    assert bundled.sample_rate == pytest.approx(250.0)
    assert bundled.duration == pytest.approx(demo.DEMO_DURATION, abs=0.01)
    truth = bundled.meta["truth"]
    for k, v in mecjax.RobotParams.paper().to_dict().items():
        assert truth[k] == pytest.approx(float(v)), k
    assert bundled.meta["model"] == "rigid" and bundled.meta["dt"] == 1e-3
    assert bundled.meta["noise"]["torque_sd_rel"] == 0.02 and bundled.meta["noise"]["encoder_counts"] == 4096
    # the angles really are 4096-count encoder readings
    counts = bundled.phi / (2 * np.pi / 4096)
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6


def test_least_squares_on_the_bundled_recording(bundled):
    """The demo's least-squares step: every base parameter within 2 % and within its 95 % interval."""
    est = fit_least_squares(bundled, model="rigid")
    truth = np.asarray(bp.RIGID.base_from_physical(mecjax.RobotParams.paper()))
    assert np.all(np.abs(est.base_values - truth) / truth < 0.02)
    lo, hi = est.extra["base_ci95"].T
    assert np.all((lo <= truth) & (truth <= hi))


def test_make_demo_recording_reproduces_the_bundle(bundled, tmp_path):
    """Regenerating the bundle gives it again: to rounding for the torques (a change in the order of the
    model's floating-point operations moves them by an ulp), exactly for the times and the encoder counts."""
    rec = demo.make_demo_recording(tmp_path / "again.npz")
    np.testing.assert_array_equal(rec.t, bundled.t)
    np.testing.assert_allclose(rec.tau, bundled.tau, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rec.phi, bundled.phi)


@pytest.mark.slow
def test_demo_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "least squares" in text and "output error" in text and "m_pc" in text
    assert (out / "ls" / "result.json").exists() and (out / "output-error" / "result.json").exists()
    assert (out / "output-error" / "trace.png").exists()
