"""``mecjax identify``: outputs, fixing, identifiability, and bad recordings leaving no output."""

import json
from pathlib import Path

import numpy as np
import pytest

import mecjax
from mecjax import excitation, recording, sensors, simulation
from mecjax.cli import main

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("cli_identify")

P = mecjax.RobotParams.paper()
GEOM = dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158, g=9.81)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("recs")
    noise = sensors.SensorNoise.realistic()
    rich = simulation.simulate_excitation(P, excitation.default_excitation(duration=5.0), 1e-3, noise=noise, seed=4,
                                          sample_every=4, record=("phi",))
    # straight ahead: equal torques on all wheels, beta_dot = 0 (no Coriolis excitation)
    t = np.arange(1000) * 4e-3
    tau = (0.05 * np.sin(2 * np.pi * 0.5 * t) + 0.02)[:, None] * np.ones(4)
    straight = simulation.simulate_recording(P, tau, 4e-3, noise=noise, seed=5, record=("phi",))
    recording.save(rich, d / "rich.npz")
    recording.save(rich.slice(0, 600), d / "part.csv")
    recording.save(straight, d / "straight.npz")
    return d


def _result(out):
    return json.loads((out / "result.json").read_text())


def test_identify_writes_table_json_and_figures(files, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = main(["identify", str(files / "rich.npz"), "--out", str(out), "--validate", str(files / "part.csv"),
               "--fix", "m_k=0.4"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "95 % interval" in text and "m_pc" in text
    res = _result(out)
    assert res["model"] == "rigid" and res["method"] == "ls"
    for name in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
        entry = res["parameters"][name]
        assert set(entry) >= {"value", "stderr", "ci95", "identifiable"} and len(entry["ci95"]) == 2
    assert res["parameters"]["m_pc"]["identifiable"]
    assert res["parameters"]["m_pc"]["value"] == pytest.approx(3.6, rel=0.02)
    # m_k fixed separates m_p = m_pc - 4 m_k; I_pzp/I_kzp stay only in combination
    assert res["parameters"]["m_p"]["identifiable"] and res["parameters"]["m_p"]["value"] == pytest.approx(2.0, rel=0.05)
    assert res["parameters"]["m_k"]["fixed"]
    assert not res["parameters"]["I_pzp"]["identifiable"] and "I_pc = I_pzp + 4 I_kzp" in res["parameters"]["I_pzp"]["note"]
    assert set(res["base_parameters"]) == {"m_e", "m_pc", "I_e", "m_pc_f"}
    assert res["fit"]["residual_relative"] < 0.1
    (val,) = res["validation"]  # one entry per --validate file
    assert val["file"] == str(files / "part.csv")
    assert val["torque"]["relative"] < 0.1
    assert set(val["motion"]) == {"phi"}
    for f in ("torques_fit_1.png", "motion_fit_1.png", "residuals.png", "torques_validation_1.png"):
        assert (out / f).stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["fit"]  # no temp folder left behind
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    # provenance: versions, the command line, the inputs' hashes, the stages' times
    prov = res["provenance"]
    assert prov["dtype"] == "float64" and prov["backend"] == "cpu" and prov["mecjax_version"] == mecjax.__version__
    assert "--fix m_k=0.4" in prov["command_line"]
    import hashlib

    digests = {Path(i["path"]).name: i["sha256"] for i in prov["inputs"]}
    assert digests["rich.npz"] == hashlib.sha256((files / "rich.npz").read_bytes()).hexdigest()
    assert {"rich.npz", "rich.json", "part.csv", "part.json"} <= set(digests)
    assert any(k.startswith("fitting") for k in prov["stages_s"]) and prov["wall_s"] > 0
    assert res["truth"]["m_pc"] == pytest.approx(3.6)


def test_straight_line_reports_m_pc_and_I_k_not_separable(files, tmp_path):
    out = tmp_path / "s"
    assert main(["identify", str(files / "straight.npz"), "--out", str(out), "--no-figures"]) == 0
    res = _result(out)
    for name in ("m_pc", "I_k"):
        assert not res["parameters"][name]["identifiable"]
    assert any({"m_pc", "I_k"} <= set(g) for g in res["identifiability"]["not_separable"])
    assert res["base_parameters"]["m_e"]["identifiable"] and not res["base_parameters"]["m_pc"]["identifiable"]


def _write_bad(d, name, sidecar=True, **arrays):
    base = dict(t=np.arange(200) * 1e-3, tau=np.zeros((200, 4)), phi=np.zeros((200, 4)))
    base.update(arrays)
    base = {k: v for k, v in base.items() if v is not None}
    np.savez(d / f"{name}.npz", **base)
    if sidecar:
        (d / f"{name}.json").write_text(json.dumps(GEOM))
    return d / f"{name}.npz"


def _bad_cases(d):
    t = np.arange(200) * 1e-3
    nan_tau = np.zeros((200, 4))
    nan_tau[17, 2] = np.nan
    jump = np.zeros((200, 4))
    jump[50:, 0] = 4.0  # a jump of more than pi between two 1 kHz samples
    return {
        "non-increasing t": _write_bad(d, "dec", t=np.concatenate([t[:100], t[100:][::-1]])),
        "duplicate t": _write_bad(d, "dup", t=np.concatenate([t[:100], t[99:199]])),
        "NaN": _write_bad(d, "nan", tau=nan_tau),
        "infinite": _write_bad(d, "inf", phi=np.where(np.arange(200)[:, None] == 3, np.inf, 0.0) * np.ones(4)),
        "wrong shape": _write_bad(d, "shape", tau=np.zeros((200, 3))),
        "no motion": _write_bad(d, "nomotion", phi=None),
        "implausible units": _write_bad(d, "jump", phi=jump),
        "no sidecar": _write_bad(d, "noside", sidecar=False),
    }


def test_bad_recordings_fail_cleanly_without_output(tmp_path, capsys):
    d = tmp_path / "bad"
    d.mkdir()
    for case, path in _bad_cases(d).items():
        out = tmp_path / f"out_{path.stem}"
        rc = main(["identify", str(path), "--out", str(out)])
        err = capsys.readouterr().err
        assert rc != 0, case
        assert "mecjax identify: error:" in err, case
        assert not out.exists(), case
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"]
    # the geometry missing a key
    p = _write_bad(d, "nogeom")
    (d / "nogeom.json").write_text(json.dumps({"R": 0.035, "g": 9.81}))
    assert main(["identify", str(p), "--out", str(tmp_path / "o")]) == 1
    assert "s_x" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_out_folder_is_protected(files, tmp_path, capsys):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    # a folder with other files is fine: only result.json is added
    assert main(["identify", str(files / "rich.npz"), "--out", str(out), "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "result.json"]
    first = (out / "result.json").read_bytes()
    # this command's own file exists: refused (usage, exit 2) without --overwrite, nothing touched
    assert main(["identify", str(files / "rich.npz"), "--out", str(out), "--no-figures"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "result.json").read_bytes() == first
    assert main(["identify", str(files / "rich.npz"), "--out", str(tmp_path / "new"), "--fix", "mass=3"]) == 1
    assert "cannot fix" in capsys.readouterr().err and not (tmp_path / "new").exists()
    assert main(["identify", str(files / "rich.npz"), "--out", str(out), "--no-figures", "--overwrite"]) == 0
    assert (out / "result.json").exists() and (out / "mine.txt").read_text() == "keep"


@pytest.mark.slow
def test_output_error_method(files, tmp_path):
    pytest.importorskip("identification.output_error")
    out = tmp_path / "oe"
    rc = main(["identify", str(files / "part.csv"), "--method", "output-error", "--out", str(out), "--max-iter", "20"])
    assert rc == 0
    res = _result(out)
    assert res["method"] == "output-error"
    assert res["parameters"]["m_pc"]["value"] == pytest.approx(3.6, rel=0.1)
    assert (out / "trace.png").exists() and len(res["trace"]) >= 2


def test_identify_says_what_it_found(files, tmp_path, capsys):
    out = tmp_path / "said"
    argv = ["identify", str(files / "rich.npz"), "--out", str(out), "--validate", str(files / "part.csv"),
            str(files / "straight.npz"), "--no-figures"]
    assert main(argv) == 0
    text, err = capsys.readouterr()
    lines = text.splitlines()
    res = _result(out)
    torque = res["fit"]["groups"]["torque"]
    (rms_line,) = [ln for ln in lines if ln.startswith("relative residual RMS: ")]
    assert rms_line.startswith(f"relative residual RMS: torque {100 * torque['relative_rms']:.3g} % "
                               f"(lag-1 autocorrelation {torque['lag1_autocorrelation']:.2f})")
    assert f"variance factor {res['fit']['variance_factor']:.3g}" in text
    # one validation line per --validate file, with the numbers of result.json
    for v in res["validation"]:
        name = Path(v["file"]).name
        (line,) = [ln for ln in lines if ln.startswith(f"validation {name}:")]
        assert f"torque {100 * v['torque']['relative']:.3g} %" in line and "phi" in line
        # k-step-ahead prediction at the default horizons, beside the constant-velocity baseline
        assert list(v["prediction"]) == list(v["baseline"]) == ["0.25", "0.5", "1.0"]
        assert v["prediction_setup"]["pose_from"] == "phi (odometry)"  # no pose recorded: encoder odometry
        s, b = v["prediction"]["0.25"], v["baseline"]["0.25"]
        assert s["n_starts"] == b["n_starts"] > 10 and s["position_rms_m"] < b["position_rms_m"]
        i = lines.index(f"prediction {name}: RMS error at the horizon, model (constant velocity)")
        assert lines[i + 2].split()[:4] == ["0.25", "s", f"{s['position_rms_m']:.3g}", f"({b['position_rms_m']:.3g})"]
    assert [v["file"] for v in res["validation"]] == [str(files / "part.csv"), str(files / "straight.npz")]
    (run_line,) = [ln for ln in lines if ln.startswith("run time ")]
    assert "fitting (least squares, rigid model)" in run_line
    assert lines[-1] == f"wrote {out / 'result.json'}"
    # progress on stderr, one plain line per stage (stderr is not a terminal here)
    progress = [ln for ln in err.splitlines() if ln.startswith("mecjax identify: [")]
    assert len(progress) == len(res["provenance"]["stages_s"]) + 1 >= 5  # the last stage writes the provenance
    assert main([*argv, "--overwrite", "--quiet"]) == 0
    text, err = capsys.readouterr()
    assert err == "" and "relative residual RMS" in text


def test_horizons(files, tmp_path, capsys):
    out = tmp_path / "h"
    assert main(["identify", str(files / "part.csv"), "--validate", str(files / "part.csv"), "--horizons", "0.1,0.3",
                 "--out", str(out), "--no-figures"]) == 0
    (v,) = _result(out)["validation"]
    assert list(v["prediction"]) == ["0.1", "0.3"] and v["prediction"]["0.1"]["n_starts"] > 0
    capsys.readouterr()
    assert main(["identify", str(files / "part.csv"), "--horizons", "0.5,-1", "--out", str(tmp_path / "x")]) == 2
    assert "item 2 ('-1') must be a positive number of seconds" in capsys.readouterr().err


def test_a_flipped_wheel_is_refused_and_named_unless_forced(files, tmp_path, capsys):
    rec = recording.load(files / "rich.npz")
    tau = np.array(rec.tau)
    tau[:, 1] *= -1.0  # wheel 2 wired the wrong way round
    recording.save(rec.replace(tau=tau), tmp_path / "flipped.npz")
    argv = ["identify", str(tmp_path / "flipped.npz"), "--out", str(tmp_path / "f"), "--no-figures"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("mecjax identify: error: ")]
    assert f"{tmp_path / 'flipped.npz'}: wheel 2's sign is flipped in tau" in line and "--force" in line
    assert not (tmp_path / "f").exists()  # nothing written
    assert main([*argv, "--force"]) == 0
    err = capsys.readouterr().err
    res = _result(tmp_path / "f")
    assert any("wheel 2's sign is flipped in tau" in w for w in res["warnings"])
    assert res["warnings"] and all(f"warning: {' '.join(w.split())}" in err for w in res["warnings"])
    for name in ("m_pc", "I_pc", "I_k", "f"):
        v = res["parameters"][name]["value"]
        if v is not None and v < 0:
            assert any(w.startswith(f"{name} = ") and "physically impossible" in w for w in res["warnings"])


@pytest.mark.slow
def test_method_both_writes_each_fit_and_their_comparison(files, tmp_path, capsys):
    out = tmp_path / "both"
    assert main(["identify", str(files / "part.csv"), "--method", "both", "--out", str(out), "--no-figures",
                 "--max-iter", "20"]) == 0
    text = capsys.readouterr().out
    ls, oe = (json.loads((out / m / "result.json").read_text()) for m in ("ls", "output-error"))
    assert ls["method"] == "ls" and oe["method"] == "output-error"
    comparison = json.loads((out / "comparison.json").read_text())
    assert set(comparison["parameters"]["m_pc"]) == {"ls", "output-error"}
    assert comparison["parameters"]["m_pc"]["ls"]["value"] == ls["parameters"]["m_pc"]["value"]
    assert "== least squares against output error" in text
    # rich data of the model itself, with noise: the two agree
    assert comparison["warnings"] == [] and "they agree within their combined 95 % intervals" in text


def test_friction_family_for_both_estimators(files, tmp_path, monkeypatch, capsys):
    out = tmp_path / "cv"
    assert main(["identify", str(files / "rich.npz"), "--friction", "coulomb-viscous", "--shared-friction",
                 "--out", str(out), "--no-figures"]) == 0
    res = _result(out)
    assert res["parameters"]["tau_c"]["value"] >= 0 and res["parameters"]["b"]["value"] >= 0
    # output error gets the family and the damping (tests/test_output_error_losses.py checks its fits)
    from identification import output_error

    seen = {}

    class Stop(Exception):
        pass

    def spy(recs, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(output_error, "fit_output_error", spy)
    rc = main(["identify", str(files / "part.csv"), "--method", "output-error", "--friction", "coulomb",
               "--shared-friction", "--damping", "body", "--out", str(tmp_path / "oe"), "--no-figures"])
    assert rc != 0 and "Stop" in capsys.readouterr().err  # the spy stopped it before any fit
    assert (seen["friction"], seen["shared_friction"], seen["damping"]) == ("coulomb", True, "body")


def test_body_damping_option(files, tmp_path):
    out = tmp_path / "damped"
    assert main(["identify", str(files / "rich.npz"), "--damping", "body", "--out", str(out), "--no-figures"]) == 0
    res = _result(out)
    for name in ("d_x", "d_y", "d_beta"):  # the rich log has no damping: each is >= 0 and its interval reaches 0
        assert res["parameters"][name]["value"] >= 0 and res["parameters"][name]["ci95"][0] == 0.0


def test_noise_option_sets_output_error_noise_levels(files, tmp_path):
    out = tmp_path / "noise"
    rc = main(["identify", str(files / "part.csv"), "--method", "output-error", "--out", str(out), "--max-iter", "3",
               "--no-figures", "--noise", "phi=0.002"])
    assert rc == 0
    assert _result(out)["fit"]["noise"] == {"phi": {"sd": [0.002] * 4, "source": "given"}}


@pytest.mark.parametrize("extra", [
    ["--method", "ls", "--noise", "phi=0.002"],  # least squares has no noise weights
    ["--method", "output-error", "--noise", "pose=0.001,0.002"],  # pose takes 1 or 3 values
    ["--method", "output-error", "--noise", "speed=0.01"],  # no such group
    ["--method", "output-error", "--noise", "phi=-1"],
    ["--method", "output-error", "--noise", "auto", "phi=0.002"],
])
def test_bad_noise_option_is_a_usage_error_before_any_work(files, tmp_path, capsys, extra):
    out = tmp_path / "bad"
    assert main(["identify", str(files / "part.csv"), "--out", str(out), *extra]) == 2
    assert "--noise" in capsys.readouterr().err
    assert not out.exists()
