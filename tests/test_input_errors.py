"""The bad inputs of issue 11, one test each, through ``mecjax.cli.main`` as a user meets them:
each ends with exit status 1 and one clear message (no traceback), names the file once, shows
plain numbers and 1-based rows and columns, and creates nothing."""

import json

import numpy as np
import pytest

from test_cli_fuzz import GEOMETRY, check_cli


def _recording(folder, name, n=600, **changes):
    t = np.arange(n) / 250.0
    arrays = dict(t=t, tau=np.full((n, 4), 0.05), phi=np.outer(t, [1.0, -1.0, 0.5, 2.0]))
    arrays.update(changes)
    np.savez(folder / name, **arrays)
    (folder / name).with_suffix(".json").write_text(json.dumps(GEOMETRY))
    return arrays


def _error(argv, folder, inputs, stderr=None):
    code, _, err = check_cli(argv, folder, inputs=inputs)
    if stderr is not None:
        stderr.append(err)
    assert code == 1, err
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert len(lines) == 1, err  # one error line (besides progress and warnings)
    assert "Traceback" not in err
    return lines[0]


def test_a_text_file_named_npz(tmp_path):
    (tmp_path / "x.npz").write_text("t,tau1,tau2,tau3,tau4\n0,0,0,0,0\n")
    line = _error(["identify", "x.npz", "--out", "fit"], tmp_path, ["x.npz"])
    assert line == (
        "mecjax identify: error: x.npz: is a text file, not an .npz archive (a zip of named arrays t, tau, phi, "
        "phi_dot, pose, as numpy.savez writes); a CSV recording must be named .csv"
    )
    assert "pickle" not in line


def test_a_utf8_csv_with_a_byte_order_mark_is_identified(tmp_path):
    n = 600
    t = np.arange(n) / 250.0
    rng = np.random.default_rng(0)
    table = np.column_stack([t, 0.05 + 0.01 * rng.standard_normal((n, 4)), np.cumsum(rng.uniform(0, 0.01, (n, 4)), 0)])
    text = "t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in table)
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    (tmp_path / "bom.json").write_text(json.dumps(GEOMETRY))
    code, out, err = check_cli(["identify", "bom.csv", "--out", "fit", "--no-figures"], tmp_path, ["bom.csv", "bom.json"])
    assert code == 0, err
    assert "\\ufeff" not in err and (tmp_path / "fit" / "result.json").exists()


def test_nan_in_a_file_names_the_file_once_and_the_row_and_column_from_1(tmp_path):
    n = 600
    tau = np.full((n, 4), 0.05)
    tau[11, 2] = np.nan  # the 12th sample of wheel 3
    _recording(tmp_path, "nan_tau.npz", tau=tau)
    line = _error(["identify", "nan_tau.npz", "--out", "fit"], tmp_path, ["nan_tau.npz", "nan_tau.json"])
    assert line == (
        "mecjax identify: error: nan_tau.npz: Recording.tau: row 12, column 3 (tau3) is nan (values must be finite)"
    )


def test_a_csv_row_is_counted_from_1_with_its_line(tmp_path):
    (tmp_path / "run.csv").write_text("t,tau1,tau2,tau3,tau4,x,y,beta\n0,0,0,0,0,0,0,0\n0.1,0,0,inf,0,0,0,0\n")
    line = _error(["identify", "run.csv", "--out", "fit"], tmp_path, ["run.csv"])
    assert line == (
        "mecjax identify: error: run.csv: Recording.tau: row 2 (line 3), column 3 (tau3) is inf (values must be finite)"
    )


def test_times_are_shown_as_plain_numbers(tmp_path):
    t = np.arange(600) / 250.0
    t[51] = t[50]  # np.float64(0.2) twice
    _recording(tmp_path, "dup.npz", t=t)
    line = _error(["identify", "dup.npz", "--out", "fit"], tmp_path, ["dup.npz", "dup.json"])
    assert line == (
        "mecjax identify: error: dup.npz: Recording.t must be strictly increasing: row 52 (t = 0.2 s) is a "
        "duplicate of row 51 (t = 0.2 s)"
    )


def test_a_geometry_flag_error_names_the_file_it_applies_to(tmp_path):
    _recording(tmp_path, "run.npz")
    line = _error(["identify", "run.npz", "--out", "fit", "--R", "35"], tmp_path, ["run.npz", "run.json"])
    assert line.startswith("mecjax identify: error: run.npz: Recording.geometry['R'] = 35.0 m is implausibly large")


def test_simulate_at_one_hertz_names_the_sample_rate(tmp_path):
    stderr = []
    line = _error(["simulate", "--rate", "1", "--duration", "10", "--out", "run.npz"], tmp_path, [], stderr)
    err = stderr[0]
    # the 1 s integration step is beyond the friction's stability bound too: a warning says so
    assert "mecjax simulate: warning: dt = 1 s is above the stability bound 0.0383 s" in err
    assert line.startswith("mecjax simulate: error: the sample rate 1 Hz (samples 1 s apart) is too low for this "
                           "motion: wheel ")
    assert "degrees" not in line
    assert not (tmp_path / "run.npz").exists()


@pytest.mark.parametrize("content", ["[1, 2]", '"3.6 kg"'])
def test_sidecar_meta_of_the_wrong_kind(tmp_path, content):
    _recording(tmp_path, "run.npz")
    (tmp_path / "run.json").write_text(json.dumps({**GEOMETRY, "meta": {"truth": json.loads(content)}}))
    line = _error(["identify", "run.npz", "--out", "fit"], tmp_path, ["run.npz", "run.json"])
    assert line.startswith("mecjax identify: error: run.npz: Recording.meta['truth'] must be an object")
