"""Output error's noise levels: ``parse_noise`` (the CLI's ``--noise``), the default levels from the
data (identification/noise_level.py), their precedence and ``weights="auto"`` (issue 13, "Noise levels
that fit the sensors"; issue 12, a variance factor that compares the residuals with the sensors' noise)."""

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


def _pose_log(n=300, record=("phi", "pose"), pose_sd=(2e-3, 3e-3, 5e-3)):
    """The model's own log: 50 Hz, 4096-count encoders and pose noise, nothing of it in ``meta``."""
    p = mecjax.RobotParams.paper()
    t = np.arange(n) * 0.02
    rng = np.random.default_rng(0)
    tau = sum(0.05 * rng.normal(size=(1, 4)) * np.sin(np.pi * k * t[:, None] + rng.uniform(0, 6, (1, 4)))
              for k in (1, 2, 3))
    rec = simulate_recording(p, tau, 0.02, noise=SensorNoise(pose_sd=pose_sd, encoder_counts=4096), seed=1,
                             record=record)
    return dataclasses.replace(rec, meta={**rec.meta, "noise": None})


def test_noise_level_precedence_and_fallback():
    """Per group: the caller's weights, then meta["noise"] (the sidecar), then the data, then the default;
    a group the data cannot measure (noise-free pose) falls back to the default and says why."""
    from identification.output_error.data import _DEFAULT_SD, _noise_levels

    rec = _pose_log(n=200, pose_sd=(0.0, 0.0, 0.0))  # an exact pose
    sd, source, info = _noise_levels(rec, None, 0)
    assert source == {"phi": "data", "phi_dot": "default", "pose": "default", "twist": "default",
                      "yaw_rate": "default"}  # (no phi_dot recorded)
    assert "no noise floor" in info["pose"]["note"] and "default level is used" in info["pose"]["note"]
    np.testing.assert_array_equal(sd["pose"], _DEFAULT_SD["pose"])
    meta = {**rec.meta, "noise": {"encoder_counts": 1000, "pose_sd": [1e-3, 1e-3, 2e-3]}}
    sd, source, _ = _noise_levels(rec.replace(meta=meta), {"phi_dot": 0.05}, 0)
    assert source == {"phi": "sidecar", "phi_dot": "given", "pose": "sidecar", "twist": "default", "yaw_rate": "default"}
    np.testing.assert_allclose(sd["phi"], 2 * math.pi / 1000 / math.sqrt(12))


def test_auto_replaces_only_the_levels_left_at_the_default():
    """``weights="auto"``: the pose, noise-free here, has no data level; it takes its residual RMS at a first
    fit's optimum, while the encoders keep the level of their quantisation."""
    rec = _pose_log(n=100, pose_sd=(0.0, 0.0, 0.0))
    est = fit_output_error(rec, weights="auto")
    noise = est.fit["noise"]
    assert noise["pose"]["source"] == "residuals of a first fit" and noise["phi"]["source"] == "data"
    np.testing.assert_allclose(noise["phi"]["sd"], 2 * math.pi / 4096 / math.sqrt(12), rtol=1e-9)
    assert all(0 < v < 1e-3 for v in noise["pose"]["sd"])  # exact pose: far below the 1 mm default
    assert math.isfinite(est.parameters["m_pc"].value)


@pytest.fixture(scope="module")
def cli_logs(tmp_path_factory):
    """Two 2 s logs at 250 Hz with encoders and 1 mm / 2 mrad motion capture, whose sidecars state no
    noise: the model's own, and one whose wheels also have viscous friction (b = 3e-3 N m s/rad) that
    the fitted rolling-friction model lacks."""
    from mecjax import excitation, recording, simulation
    from mecjax.losses import Losses

    d = tmp_path_factory.mktemp("noise_logs")
    p = mecjax.RobotParams.paper()
    noise = SensorNoise(torque_sd_rel=0.02, encoder_counts=4096, pose_sd=(1e-3, 1e-3, 2e-3))
    for name, robot in (("model", p), ("viscous", p.replace(losses=Losses(b=3e-3)))):
        rec = simulation.simulate_excitation(robot, excitation.default_excitation(duration=2.0), 1e-3, noise=noise,
                                             seed=4, sample_every=4, record=("phi", "pose"))
        rec = rec.replace(meta={k: v for k, v in rec.meta.items() if k not in ("noise", "noise_seed", "losses")})
        recording.save(rec, d / f"{name}.npz")
    return d


def test_cli_warns_on_a_mismatch_log_and_not_on_the_models_own(cli_logs, tmp_path, capsys):
    """With the noise levels from the data (no sidecar noise, no --noise: pose within 10 % of the simulated
    noise at 500 samples, encoders exactly count / sqrt(12)), the variance factor is about 1 on the model's
    own log (measured 1.4) and hundreds on the log with unmodelled viscous friction (measured 374): the
    model-error warning fires there, on stderr and in result.json, and only there. (With the old fixed
    defaults, 1 mm / 1 mrad, a 50 Hz log with 2-5 mm of pose noise gave 6.55 on the model's own data.)"""
    import json

    from mecjax.cli import main

    results = {}
    for name in ("model", "viscous"):
        out = tmp_path / name
        assert main(["identify", str(cli_logs / f"{name}.npz"), "--method", "output-error", "--out", str(out),
                     "--no-figures"]) == 0
        captured = capsys.readouterr()
        assert "noise levels from: phi data, pose data" in captured.out
        results[name] = json.loads((out / "result.json").read_text()), captured.err
    for res, _ in results.values():
        assert {g: v["source"] for g, v in res["fit"]["noise"].items()} == {"phi": "data", "pose": "data"}
        np.testing.assert_allclose(res["fit"]["noise"]["pose"]["sd"], (1e-3, 1e-3, 2e-3), rtol=0.1)
        np.testing.assert_allclose(res["fit"]["noise"]["phi"]["sd"], 2 * math.pi / 4096 / math.sqrt(12), rtol=1e-9)
        assert "quantisation" in res["fit"]["noise"]["phi"]["method"]
        assert "differences" in res["fit"]["noise"]["pose"]["method"]
    model, model_err = results["model"]
    viscous, viscous_err = results["viscous"]
    assert model["fit"]["variance_factor"] < 4 and not any("variance factor" in w for w in model["warnings"])
    assert "variance factor" not in model_err
    assert viscous["fit"]["variance_factor"] > 20
    assert any("variance factor" in w and "does not explain" in w for w in viscous["warnings"])
    assert "does not explain the data to the noise level" in viscous_err
