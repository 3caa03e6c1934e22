"""Output error's noise levels: ``parse_noise`` (the CLI's ``--noise``) and ``weights="auto"``
(issue 13, "Noise levels that fit the sensors")."""

import dataclasses
import math

import numpy as np
import pytest

import mecjax
from identification.output_error import fit_output_error, parse_noise
from mecjax.sensors import SensorNoise
from mecjax.simulation import simulate_recording


def test_parse_noise_reads_groups_and_names_bad_items():
    assert parse_noise(["pose=0.005,0.005,0.01", "phi=4e-4"]) == {"pose": (0.005, 0.005, 0.01), "phi": 4e-4}
    assert parse_noise([]) == {}
    for bad, said in ((["pose=1,2"], "1 or 3"), (["speed=1"], "unknown motion group 'speed'"),
                      (["phi=0"], "positive"), (["phi=nan"], "positive"), (["phi=x"], r"\('x'\) is not a number"),
                      (["phi"], "GROUP=SD"), (["phi=1", "phi=2"], "twice")):
        with pytest.raises(ValueError, match=said):
            parse_noise(bad)


def test_auto_noise_levels_are_the_sensors_noise():
    """Encoders (4096 counts) and pose noise of known sd (2, 3 mm and 5 mrad), not recorded in meta: ``weights="auto"`` takes the
    residual RMS of a first fit per channel, which is that noise (100 samples: about 7 % sampling
    error, less the fitted states' share), and the variance factor is then at most about 1 -- the
    default 1 mm / 1 mrad makes it several times larger. (The residuals at the least-squares start are no
    such estimate: with pose data alone they were 3-13 times the noise.)"""
    p = mecjax.RobotParams.paper()
    t = np.arange(100) * 0.02
    rng = np.random.default_rng(0)
    tau = sum(0.05 * rng.normal(size=(1, 4)) * np.sin(np.pi * k * t[:, None] + rng.uniform(0, 6, (1, 4)))
              for k in (1, 2, 3))
    sd = (2e-3, 3e-3, 5e-3)
    rec = simulate_recording(p, tau, 0.02, noise=SensorNoise(pose_sd=sd, encoder_counts=4096), seed=1,
                             record=("phi", "pose"))
    rec = dataclasses.replace(rec, meta={**rec.meta, "noise": None})
    est = fit_output_error(rec, weights="auto")
    noise = est.fit["noise"]
    assert set(noise) == {"phi", "pose"} and noise["pose"]["source"] == "residuals of a first fit"
    np.testing.assert_allclose(noise["pose"]["sd"], sd, rtol=0.3)
    assert est.fit["variance_factor"] < 1.5  # measured 0.45
    assert math.isfinite(est.parameters["m_pc"].value)
    default = fit_output_error(rec)
    assert default.fit["noise"]["pose"]["source"] == "default" and default.fit["variance_factor"] > 3
