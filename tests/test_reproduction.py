"""The paper's study (mecjax.reproduction, ``mecjax reproduce-paper``).

Coarse settings keep this file fast; the 1e-9 m requirement itself is checked
at the real setting (RK4, dt = 1 ms, 10 s) without figures.
"""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from mecjax import plotting, reproduction
from mecjax.cli import main as cli_main
from mecjax.trajectories import StraightLine
from experiment_loader import load_experiment

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("reproduction")

SUMMARY_KEYS = ("max_position_error_m", "max_angle_error_rad", "max_velocity_error_m_s", "peak_torques_Nm")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The full study at dt = 10 ms (1000 RK4 steps), figures included."""
    out = tmp_path_factory.mktemp("study") / "out"
    summary = reproduction.reproduce(out, dt=1e-2)
    return out, summary


@pytest.fixture(scope="module")
def fine_study():
    """The README's setting: RK4, dt = 1 ms, torques as a function of time, 10 s."""
    return reproduction.compute(dt=1e-3)


def test_writes_every_figure_and_the_summary(coarse):
    out, summary = coarse
    for name in reproduction.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert len(data) > 10_000, name  # a drawn figure, not an empty canvas
    assert sorted(p.name for p in out.iterdir()) == sorted(reproduction.FIGURES + ("summary.json",))
    on_disk = json.loads((out / "summary.json").read_text())
    for key in SUMMARY_KEYS:
        assert key in on_disk
    assert on_disk["n_steps"] == 1000 and on_disk["dt"] == 0.01 and on_disk["method"] == "rk4"
    assert on_disk["max_position_error_m"] == summary["max_position_error_m"]
    peaks = np.asarray(on_disk["peak_torques_Nm"])
    assert peaks.shape == (4,) and np.all(np.isfinite(peaks)) and np.all(peaks > 0)


def test_rk4_error_bound_and_fourth_order(coarse, fine_study):
    # The requirement: at most 1e-9 m with RK4 at dt = 1 ms (measured ~1.4e-12 m).
    fine = reproduction.summarize(fine_study)
    assert fine["max_position_error_m"] <= 1e-9
    assert fine["max_velocity_error_m_s"] <= 1e-9
    # At dt = 10 ms the 1e-9 m bound scaled by RK4's order, (10 ms / 1 ms)^4, allows 1e-5 m;
    # measured ~1.4e-8 m. Fourth order itself: the ratio over a factor 10 in dt is ~10^4.
    c = coarse[1]
    assert c["max_position_error_m"] <= 1e-9 * 10**4
    order = math.log10(c["max_position_error_m"] / fine["max_position_error_m"])
    assert 3.7 < order < 4.3, order
    # The heading is held constant and the wheels never slip in this scenario.
    assert c["max_angle_error_rad"] <= 1e-12
    assert c["max_slip_residual_rad_s"] <= 1e-12


def test_set_motion_symmetry_and_hand_values(fine_study, params):
    s = fine_study
    phi_dot, tau = np.asarray(s.phi_dot), np.asarray(s.tau)
    # Section 5: wheels 1, 4 and wheels 2, 3 have equal speeds and equal torques.
    np.testing.assert_allclose(phi_dot[:, 0], phi_dot[:, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(phi_dot[:, 1], phi_dot[:, 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau[:, 0], tau[:, 3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(tau[:, 1], tau[:, 2], rtol=0, atol=1e-14)
    # Mid-run (t = 5 s) the speed is v_ust up to 2 exp(-15), along alpha - beta0 = 75 deg in the
    # platform frame: phi_dot = v (cos 75 -+ sin 75) / (R + r) by (2.5)-(2.8) ...
    k = int(round(5.0 / s.settings["dt"]))
    theta = s.scenario.alpha - s.scenario.beta0
    v = s.scenario.v_ust
    rho = params.R + params.r
    w14 = v * (math.cos(theta) - math.sin(theta)) / rho
    w23 = v * (math.cos(theta) + math.sin(theta)) / rho
    np.testing.assert_allclose(phi_dot[k], [w14, w23, w23, w14], rtol=1e-5)
    # ... and at constant speed each wheel needs just the rolling friction N f sgn(phi_dot),
    # N = (m_p + 4 m_k) g / 4 (3.47).
    nf = (params.m_p + 4 * params.m_k) * params.g / 4 * params.f
    np.testing.assert_allclose(tau[k], nf * np.sign([w14, w23, w23, w14]), rtol=1e-5)
    # The set trajectory starts at the origin on the line y = tan(alpha) x (5.1).
    pose = np.asarray(s.set_pose)
    np.testing.assert_allclose(pose[0], [0.0, 0.0, s.scenario.beta0], atol=1e-15)
    np.testing.assert_allclose(pose[:, 1], math.tan(s.scenario.alpha) * pose[:, 0], atol=1e-12)


def test_holds_order_the_errors(coarse):
    # Samples with zero-order hold are first order (~2.5e-3 m at 10 ms), linear hold second;
    # both far worse than the torque function at the same dt. Short runs (2 s = 200 steps):
    # their first 2 s are the same as the coarse study's, whose error is a max over 10 s.
    sc = StraightLine(T=2.0)
    errs = {h: reproduction.summarize(reproduction.compute(scenario=sc, dt=1e-2, hold=h))["max_position_error_m"]
            for h in ("linear", "zoh")}
    assert coarse[1]["max_position_error_m"] < errs["linear"] < errs["zoh"]
    assert errs["zoh"] > 1e-4


def _script():
    """experiments/paper_reproduction.py as a module."""
    return load_experiment("paper_reproduction")


def test_cli_keeps_other_files_and_refuses_its_own_without_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    # Zero-order hold at the setting of test_holds_order_the_errors: the compiled rollout is reused.
    argv = ["reproduce-paper", "--out", str(out), "--dt", "0.01", "--duration", "2", "--no-figures", "--hold", "zoh"]
    assert cli_main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_steps"] == 200 and summary["duration"] == 2.0 and summary["hold"] == "zoh"
    zoh_paper = summary["max_position_error_m"]
    # Its own file exists: refused (exit 2) without --overwrite; a user's file is left alone either way.
    (out / "notes.txt").write_text("mine")
    (out / "summary.json").write_text("old")
    assert cli_main(argv) == 2
    assert "summary.json' exists; pass --overwrite" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == "old"
    # The experiment script (same options), here with the rigid-body model.
    assert _script().main(argv[1:] + ["--overwrite", "--model", "rigid"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "rigid" and summary["n_steps"] == 200
    # With beta_dot = 0 the rigid-body model moves exactly like the paper's (ERRATA).
    np.testing.assert_allclose(summary["max_position_error_m"], zoh_paper, rtol=1e-6)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "summary.json"]
    # --out naming a file is refused too (usage), before any work.
    assert cli_main(["reproduce-paper", "--out", str(out / "notes.txt"), "--no-figures"]) == 2
    assert "is a file; expected a folder" in capsys.readouterr().err


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="multiple of dt"):
        reproduction.compute(scenario=StraightLine(T=1.0), dt=0.3)
    with pytest.raises(ValueError, match="hold"):
        reproduction.compute(hold="cubic")
    with pytest.raises(ValueError, match="dt"):
        reproduction.compute(dt=-1e-3)
    assert cli_main(["reproduce-paper", "--out", str(tmp_path / "x"), "--method", "rk4", "--dt", "0.3",
                     "--duration", "1"]) == 1


def test_float32(params):
    s = reproduction.compute(scenario=StraightLine(T=1.0), dt=1e-2, dtype=jnp.float32)
    assert s.simulated.pose.dtype == jnp.float32 and s.tau.dtype == jnp.float32
    e = reproduction.summarize(s)
    assert np.isfinite(e["max_position_error_m"]) and e["max_position_error_m"] < 1e-5


def test_platform_outline_by_hand(params):
    # Turned by 90 degrees the front-left corner (s_x, s_y) goes to (-s_y, s_x).
    body = plotting.platform_outline(params, [1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(body[0], [1.0 - params.s_y, 2.0 + params.s_x], atol=1e-12)
    np.testing.assert_allclose(body[0], body[-1])
    wheels = plotting.wheel_outlines(params, [0.0, 0.0, 0.0])
    # Wheel 2 (front-right) is centred on (s_x, -s_y) and 2 R long.
    np.testing.assert_allclose(wheels[1, :4].mean(axis=0), [params.s_x, -params.s_y], atol=1e-12)
    np.testing.assert_allclose(np.ptp(wheels[1, :, 0]), 2 * params.R)
    with pytest.raises(ValueError, match="shape"):
        plotting.time_panels(np.arange(3.0), [("x [m]", {"x": np.arange(4.0)})])
