"""The example bag and map shipped for docs/your-robot.md: small, regenerable, and
importing to the simulated recording that docs/examples/data/make_example_bag.py writes."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the example bag needs the rosbags library (pip install 'mecjax[ros]')")

from mecjax.io import import_log, mapping


DATA = Path(__file__).resolve().parents[1] / "docs" / "examples" / "data"


def _script():
    spec = importlib.util.spec_from_file_location("make_example_bag", DATA / "make_example_bag.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_bag_is_small():
    files = list((DATA / "example_bag").iterdir())
    assert sorted(p.name for p in files) == ["example_bag.mcap", "metadata.yaml"]
    assert sum(p.stat().st_size for p in files) < 300 * 1024


def test_example_bag_imports_to_the_simulation_it_was_made_from(tmp_path):
    script = _script()
    truth = script.example_recording()  # a fresh simulation, not the bag
    shipped, report = import_log(DATA / "example_bag", DATA / "example_map.toml")
    assert report["format"] == "rosbag2 (mcap)" and report["stale_rows"] == [] and report["dropped_samples"] == 0
    np.testing.assert_allclose(shipped.t, truth.t, rtol=0, atol=1e-9)
    for name in ("tau", "phi", "phi_dot", "pose", "twist", "yaw_rate"):
        np.testing.assert_allclose(getattr(shipped, name), getattr(truth, name), rtol=1e-9, atol=1e-12, err_msg=name)
    assert shipped.geometry == pytest.approx(truth.geometry, rel=1e-12)
    # The script regenerates the same bag content.
    fresh, _ = import_log(script.main(tmp_path / "again"), mapping.load(DATA / "example_map.toml"))
    for name in ("t", "tau", "phi", "phi_dot", "pose", "twist", "yaw_rate"):
        np.testing.assert_allclose(getattr(fresh, name), getattr(shipped, name), rtol=1e-9, atol=1e-12, err_msg=name)


def test_the_guides_maps_parse(tmp_path):
    """Every TOML map in docs/your-robot.md is a valid mapping (the guide shows working maps)."""
    import re

    guide = (DATA.parents[1] / "your-robot.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", guide, re.S)
    assert len(blocks) >= 2
    for k, block in enumerate(blocks):
        (tmp_path / f"m{k}.toml").write_text(block)
        mapping.load(tmp_path / f"m{k}.toml")
    mapping.load(DATA / "example_map.toml")


def test_identify_reads_the_bag_with_the_map(tmp_path):
    """``mecjax identify BAG --map MAP`` fits the same recording as ``import`` then ``identify``."""
    import json

    from mecjax.cli import main

    bag, map_file = DATA / "example_bag", DATA / "example_map.toml"
    assert main(["import", str(bag), "--map", str(map_file), "--out", str(tmp_path / "run.npz")]) == 0
    assert main(["identify", str(tmp_path / "run.npz"), "--out", str(tmp_path / "a"), "--no-figures"]) == 0
    assert main(["identify", str(bag), "--map", str(map_file), "--out", str(tmp_path / "b"), "--no-figures"]) == 0
    a, b = (json.loads((tmp_path / d / "result.json").read_text()) for d in "ab")
    for name in ("m_pc", "I_pc", "I_k", "f"):
        assert b["parameters"][name]["value"] == pytest.approx(a["parameters"][name]["value"], rel=1e-12)
    hashed = {Path(i["path"]).name for i in b["provenance"]["inputs"]}
    assert {"example_bag", "example_map.toml"} <= hashed
