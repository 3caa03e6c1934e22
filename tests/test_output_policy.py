"""One output policy for every command (mecjax.outputs): a folder holding the
input recording and an unrelated file survives each command, with and
without ``--overwrite``, byte for byte; ``--out .`` and ``--out`` equal to the
input's folder work; an output that would replace an input is refused; a
failure leaves nothing behind."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import mecjax
from mecjax import excitation, recording, simulation
from mecjax.cli import main
from mecjax.outputs import OutputExistsError, Outputs, UsageError


def snapshot(folder: Path) -> dict:
    """Every file under ``folder``: relative path -> bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_kept(before: dict, folder: Path):
    after = snapshot(folder)
    for name, content in before.items():
        assert name in after, f"{name} was deleted"
        assert after[name] == content, f"{name} was changed"
    hidden = [p for p in folder.rglob(".*")]
    assert not hidden, f"left behind: {hidden}"


@pytest.fixture()
def data(tmp_path):
    """A folder with a short recording (and its sidecar) and an unrelated file."""
    d = tmp_path / "data"
    d.mkdir()
    rec = simulation.simulate_excitation(mecjax.RobotParams.paper(), excitation.default_excitation(duration=3.0),
                                         1e-3, sample_every=4, record=("phi",))
    recording.save(rec, d / "run.npz")
    (d / "notes.txt").write_text("lab notes\n")
    return d


def _twice(argv, folder, outputs):
    """Run ``argv``, then again without and with --overwrite; the folder's other files never change."""
    before = snapshot(folder)
    assert main(argv) == 0
    assert_kept(before, folder)
    made = snapshot(folder)
    for name in outputs:
        assert name in made, f"{name} not written"
    assert main(argv) == 2  # its own outputs exist now: refused without --overwrite, nothing touched
    assert snapshot(folder) == made
    assert main([*argv, "--overwrite"]) == 0
    assert_kept(before, folder)
    assert set(snapshot(folder)) == set(made)  # --overwrite replaced only its own files


def test_identify_into_the_inputs_folder(data):
    _twice(["identify", str(data / "run.npz"), "--out", str(data), "--no-figures"], data, ["result.json"])


def test_identify_out_dot_with_figures(data, monkeypatch):
    monkeypatch.chdir(data)
    _twice(["identify", "run.npz", "--out", ".", "--validate", "run.npz"], data,
           ["result.json", "torques_fit_1.png", "residuals.png", "torques_validation_1.png"])


def test_simulate_beside_its_input(tmp_path):
    d = tmp_path / "sim"
    d.mkdir()
    (d / "params.json").write_text(json.dumps({"m_p": 2.5}))
    (d / "notes.txt").write_text("keep me")
    argv = ["simulate", "--out", str(d / "run.npz"), "--duration", "0.3", "--rate", "100",
            "--params-json", str(d / "params.json")]
    _twice(argv, d, ["run.npz", "run.json"])
    assert recording.load(d / "run.npz").meta["truth"]["m_p"] == 2.5


def test_reproduce_paper_into_a_used_folder(data, monkeypatch):
    monkeypatch.chdir(data)
    _twice(["reproduce-paper", "--out", ".", "--dt", "0.01", "--duration", "2", "--no-figures"], data,
           ["summary.json"])
    summary = json.loads((data / "summary.json").read_text())
    assert summary["provenance"]["command_line"].startswith("mecjax reproduce-paper --out .")


def test_bench_into_a_used_folder(data):
    _twice(["bench", "--sections", "rates", "--out", str(data / "bench.json"), "--markdown", str(data / "bench.md")],
           data, ["bench.json", "bench.md"])
    report = json.loads((data / "bench.json").read_text())
    assert "rates" in report and report["provenance"]["command_line"].startswith("mecjax bench --sections rates")


@pytest.mark.slow
def test_demo_into_the_recordings_folder(data):
    _twice(["demo", "--recording", str(data / "run.npz"), "--out", str(data)], data,
           ["ls/result.json", "output-error/result.json", "output-error/trace.png"])
    result = json.loads((data / "ls" / "result.json").read_text())
    assert result["truth"]["m_pc"] == pytest.approx(3.6)  # the truth the demo compares with is written
    assert result["provenance"]["inputs"][0]["path"].endswith("run.npz")


def test_import_beside_its_log_and_map(tmp_path):
    pytest.importorskip("rosbags")
    import shutil

    examples = Path(__file__).resolve().parents[1] / "docs" / "examples" / "data"
    d = tmp_path / "logs"
    shutil.copytree(examples / "example_bag", d / "example_bag")
    shutil.copy(examples / "example_map.toml", d / "map.toml")
    (d / "notes.txt").write_text("keep me")
    _twice(["import", str(d / "example_bag"), "--map", str(d / "map.toml"), "--out", str(d / "run.npz")], d,
           ["run.npz", "run.json"])


def test_a_panel_constant_up_to_rounding_is_drawn_flat():
    """Fig 15's bottom panel (beta_dot = 0 up to 1e-16) was autoscaled into a block of rounding noise."""
    import numpy as np

    from mecjax import plotting

    t = np.linspace(0.0, 1.0, 200)
    noise = 1e-16 * np.random.default_rng(0).standard_normal(200)
    fig = plotting.time_panels(t, [("v [m/s]", {"v": np.sin(t)}), ("w [rad/s]", {"w": noise})])
    live, flat = fig.axes
    assert flat.get_ylim() == pytest.approx((-1e-3, 1e-3), rel=1e-6, abs=1e-15)
    assert any("rounding" in txt.get_text() for txt in flat.texts)
    assert live.get_ylim()[1] - live.get_ylim()[0] > 0.5 and not live.texts


def test_an_output_that_is_an_input_is_refused(data, capsys):
    # simulate onto its own --params-json file
    (data / "p.json").write_text("{}")
    before = snapshot(data)
    assert main(["simulate", "--out", str(data / "p.npz"), "--params-json", str(data / "p.json"),
                 "--duration", "0.1", "--rate", "100", "--overwrite"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert snapshot(data) == before
    # identify writing result.json over the sidecar of a recording named result.npz
    recording.save(recording.load(data / "run.npz"), data / "result.npz")
    before = snapshot(data)
    assert main(["identify", str(data / "result.npz"), "--out", str(data), "--overwrite", "--no-figures"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert snapshot(data) == before


def test_unwritable_or_impossible_destinations_fail_first(data, tmp_path, capsys):
    cases = {
        "below a file": str(data / "notes.txt" / "sub"),
        "a file as the folder": str(data / "notes.txt"),
        "in /proc": "/proc/mecjax-test/out",
    }
    for case, out in cases.items():
        before = snapshot(data)
        rc = main(["identify", str(data / "run.npz"), "--out", out, "--no-figures"])
        err = capsys.readouterr().err
        assert rc in (1, 2), case
        assert err.count("\n") == 1 and "mecjax identify: error:" in err, (case, err)
        assert "Traceback" not in err and ".mecjax-partial" not in err, case
        assert "fitting" not in err, f"{case}: the fit ran before the destination was checked"
        assert snapshot(data) == before, case
    # simulate onto a folder named like a file
    (tmp_path / "d.npz").mkdir()
    assert main(["simulate", "--out", str(tmp_path / "d.npz"), "--overwrite", "--duration", "0.1", "--rate", "100"]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "data"]
    assert list((tmp_path / "d.npz").iterdir()) == []


def test_outputs_commit_is_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "new" / "b.txt"
    a.write_text("old")
    with pytest.raises(RuntimeError):
        with Outputs([a, b], overwrite=True) as outs:
            outs.path(a).write_text("new")
            raise RuntimeError("the work failed")
    assert a.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # the created folder is gone again
    with Outputs([a, b], overwrite=True) as outs:
        outs.path(a).write_text("new")
        outs.path(b).write_text("B")
        assert a.read_text() == "old"  # nothing is in place before the end
    assert a.read_text() == "new" and b.read_text() == "B" and outs.written == [a, b]
    assert not [p for p in tmp_path.rglob(".*")]
    with pytest.raises(OutputExistsError):
        Outputs([a]).check()
    with pytest.raises(UsageError):
        Outputs([a], overwrite=True, inputs=[a]).check()
    with pytest.raises(ValueError, match="not one of the named outputs"):
        with Outputs([tmp_path / "c.txt"]) as outs:
            outs.path(tmp_path / "d.txt")
    assert not (tmp_path / "c.txt").exists()


def test_outputs_keep_permissions_usual(tmp_path):
    out = tmp_path / "made" / "deeper"
    with Outputs([out / "x.txt"]) as outs:
        outs.path(out / "x.txt").write_text("x")
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o777 & ~umask)
    assert ((out / "x.txt").stat().st_mode & 0o777) == (0o666 & ~umask)
