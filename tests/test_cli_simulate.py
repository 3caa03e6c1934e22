"""``mecjax simulate``: writes a valid recording with its sidecar, refuses to
overwrite, and leaves nothing behind on error (exit status 1)."""

import json
import re

import numpy as np
import pytest

import mecjax
from mecjax.cli import main
from mecjax.cli import simulate as simulate_cli
from mecjax.params import FIELDS
from mecjax.recording import load

# Short and coarse: 3 s at 100 Hz (shares compilations with test_simulation).
FAST = ["--duration", "3", "--rate", "100"]


def test_writes_a_recording_with_truth_and_noise(tmp_path, capsys):
    out = tmp_path / "run.npz"
    rc = main(["simulate", "--out", str(out), *FAST, "--torque-noise-rel", "0.02", "--encoder-counts", "4096",
               "--roller-ripple", "0.001", "--n-rollers", "12", "--seed", "5"])
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    rec = load(out)
    assert rec.n == 301 and rec.sample_rate == pytest.approx(100.0)
    assert rec.groups == ("phi", "phi_dot", "pose")
    p = mecjax.RobotParams.paper()
    assert rec.geometry == dict(R=p.R, r=p.r, s_x=p.s_x, s_y=p.s_y, g=p.g, lateral_gain=1.0)  # the ideal wheel, stated
    assert set(rec.meta["truth"]) == set(FIELDS)
    assert rec.meta["model"] == "rigid" and rec.meta["scenario"] == "excitation"
    assert rec.meta["noise"]["torque_sd_rel"] == 0.02 and rec.meta["noise_seed"] == 5
    assert rec.meta["noise"]["roller_ripple"] == 0.001 and rec.meta["noise"]["n_rollers"] == 12
    step = 2 * np.pi / 4096
    np.testing.assert_allclose(rec.phi / step, np.round(rec.phi / step), atol=1e-9)


def test_csv_and_paper_model(tmp_path):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--out", str(out), *FAST, "--model", "paper", "--record", "phi,pose"]) == 0
    rec = load(out)
    assert rec.groups == ("phi", "pose")
    assert rec.meta["model"] == "paper" and rec.meta["noise"] is None
    assert out.read_text().splitlines()[0] == "t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4,x,y,beta"
    assert np.abs(rec.pose[:, :2]).max() > 0.01


def test_params_json_overrides_the_paper_values(tmp_path):
    # Parsed without a simulation (each new parameter set compiles anew).
    pj = tmp_path / "robot.json"
    pj.write_text(json.dumps({"m_p": 2.5, "f": 0.001}))
    p = simulate_cli._params(str(pj))
    assert p == mecjax.RobotParams.paper(m_p=2.5, f=0.001)
    assert simulate_cli._params(None) == mecjax.RobotParams.paper()
    pj.write_text('{"m_p": "heavy"}')
    with pytest.raises(ValueError, match="'m_p' must be a number"):
        simulate_cli._params(str(pj))
    for huge in ("1" + "0" * 400, "1e999"):  # an integer float() cannot hold; JSON's way to write inf
        pj.write_text('{"m_p": %s}' % huge)
        with pytest.raises(ValueError, match="'m_p' must be a finite number"):
            simulate_cli._params(str(pj))


def test_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "run.npz"
    out.write_bytes(b"precious")
    rc = main(["simulate", "--out", str(out), *FAST])
    assert rc == 2  # usage: the output exists
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert not (tmp_path / "run.json").exists()
    # A sidecar alone also blocks, and --overwrite replaces both.
    out2 = tmp_path / "other.npz"
    (tmp_path / "other.json").write_text("{}")
    assert main(["simulate", "--out", str(out2), *FAST]) == 2
    assert not out2.exists()
    assert main(["simulate", "--out", str(out2), *FAST, "--overwrite", "--torque-hold", "zoh"]) == 0
    assert load(out2).n == 301
    assert load(out2).meta["torque_hold"] == "zoh"


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--out", "{d}/run.txt"], "--out must end in .npz or .csv"),
        (["--out", "{d}/run.npz", "--duration", "3.005", "--rate", "100"], "not a whole number of samples"),
        (["--out", "{d}/run.npz", "--duration", "3", "--rate", "-5"], "--rate must be a positive"),
        (["--out", "{d}/run.npz", "--torque-noise-rel", "-0.1"], "torque_sd_rel must be non-negative"),
        (["--out", "{d}/run.npz", "--encoder-counts", "0"], "encoder_counts must be a positive integer"),
        (["--out", "{d}/run.npz", "--pose-noise", "1,2"], "--pose-noise must be one number or x,y,beta"),
        (["--out", "{d}/run.npz", "--record", "phi,speed"], "unknown motion group 'speed'"),
        (["--out", "{d}/run.npz", "--record", "pose", "--roller-ripple", "0.01"], "roller_ripple needs the wheel angles"),
        (["--out", "{d}/run.npz", "--params-json", "{d}/bad.json"], r"unknown field\(s\) \['mass'\]"),
        (["--out", "{d}/run.npz", "--params-json", "{d}/zero_ik.json", "--model", "paper"], "I_k must be positive"),
        (["--out", "{d}/run.npz", "--params-json", "{d}/mm.json"], "RobotParams.R must be"),
        (["--out", "{d}/run.npz", "--params-json", "{d}/none.json"], "no such file"),
    ],
)
def test_errors_exit_1_and_leave_nothing(tmp_path, capsys, extra, message):
    (tmp_path / "bad.json").write_text('{"mass": 3.6}')
    (tmp_path / "zero_ik.json").write_text('{"I_k": 0.0}')
    (tmp_path / "mm.json").write_text('{"R": -35}')
    before = set(tmp_path.iterdir())
    args = [a.format(d=tmp_path) for a in extra]
    if "--duration" not in args:
        args += FAST
    rc = main(["simulate", *args])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.splitlines()[-1].startswith("mecjax simulate: error:")  # after progress lines, if any
    assert re.search(message, err), err
    assert set(tmp_path.iterdir()) == before  # no partial output


def test_bad_choice_is_a_usage_error(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "run.npz"), "--scenario", "zigzag"]) == 2
    assert "invalid choice: 'zigzag'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
