"""Wheel conventions (identification.conventions): every single flipped wheel and every swapped pair is
named, on two excitations, with and without a recorded pose; no alarm on clean logs nor on a MuJoCo
roller-model log (physics the model lacks)."""

import importlib.util

import numpy as np
import pytest

import mecjax
from identification import conventions as C
from mecjax import excitation, sensors, simulation

P = mecjax.RobotParams.paper()
CASES = C.candidates()[:10]  # each wheel flipped (4), each pair swapped (6)


@pytest.fixture(scope="module", params=[4.0, 6.0], ids=["excitation-4s", "excitation-6s"])
def log(request):
    """A noisy 100 Hz log of a Fourier excitation (two fundamental periods: two different motions)."""
    exc = excitation.default_excitation(duration=request.param)
    return simulation.simulate_excitation(P, exc, 5e-3, noise=sensors.SensorNoise.realistic(), seed=3,
                                          sample_every=2, record=("phi", "pose"))


def _corrupt(rec, c, fields=("phi", "tau")):
    """``rec`` with the columns of ``fields`` permuted and flipped by the inverse of correction ``c``
    (so that ``c`` is what repairs it): for a flip or a swap, ``c`` is its own inverse."""
    return rec.replace(**{f: c.apply(getattr(rec, f)) for f in fields})


def _wheels(c):
    """The wheels a flip or swap concerns, as a person would name them (independent of describe())."""
    moved = [i + 1 for i in range(4) if c.perm[i] != i]
    flipped = [i + 1 for i in range(4) if c.sign[i] < 0]
    return f"wheels {moved[0]} and {moved[1]} are swapped" if moved else f"wheel {flipped[0]}'s sign is flipped"


def test_clean_logs_raise_no_alarm(log):
    for rec in (log, log.replace(pose=None)):
        found = C.check(rec)
        assert found.ok and not found.notes, (found.problems, found.notes)
    assert C.check(log).kinematic["as_recorded"] < 0.01


def test_every_flip_and_swap_is_named_with_a_pose(log):
    """With the pose, the wheel motion is checked against the platform's motion, then the torques against
    the motion: the wheel, and the field, are named exactly; the encoder alone flipped is told apart."""
    for c in CASES:
        found = C.check(_corrupt(log, c))
        assert len(found.problems) == 2, (c, found.problems)
        assert found.problems[0].startswith(f"{_wheels(c)} in phi:"), found.problems
        assert found.problems[1].startswith(f"{_wheels(c)} in tau:"), found.problems
        encoder_only = C.check(_corrupt(log, c, ("phi",)))
        assert [p.split(":")[0] for p in encoder_only.problems] == [f"{_wheels(c)} in phi"]


def test_every_flip_and_swap_is_named_from_wheel_data_alone(log):
    """Without a pose only the torques against the wheel motion can tell: a flip is named exactly; a swap
    is named, at most together with its mirror image (1-2 with 3-4 exactly: the left-right mirror image
    of the robot moves its wheels so; 1-3 with 2-4 and 1-4 with 2-3 up to the Coriolis torques), which
    the symmetric robot's wheel data cannot (or can hardly) tell apart."""
    mirror = {(0, 1): (2, 3), (2, 3): (0, 1), (0, 2): (1, 3), (1, 3): (0, 2), (0, 3): (1, 2), (1, 2): (0, 3)}
    rec = log.replace(pose=None)
    for c in CASES:
        (problem,) = C.check(_corrupt(rec, c)).problems
        named = problem.split(":")[0].split(" (wheel data alone")[0]
        names = set(named.replace(", or equally for these data ", "|").replace(" or ", "|").split("|"))
        moved = tuple(i for i in range(4) if c.perm[i] != i)
        assert f"{_wheels(c)} in phi and tau" in names, (c, problem)
        if moved:
            i, j = mirror[moved]
            assert names <= {f"{_wheels(c)} in phi and tau", f"wheels {i + 1} and {j + 1} are swapped in phi and tau"}
            assert (len(names) == 2) == ("mirror image" in problem)
            if moved in ((0, 1), (2, 3)):
                assert len(names) == 2  # an exact mirror image
        else:
            assert len(names) == 1, problem


def test_torques_flipped_all_at_once_are_named(log):
    (problem,) = C.check(log.replace(tau=-np.asarray(log.tau))).problems
    assert problem.startswith("all four wheels' signs are flipped in tau:")


@pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="needs the validation extra (mujoco)")
def test_no_false_alarm_on_a_mujoco_roller_log():
    import mismatch_data

    rec = mismatch_data.mujoco_log("multisine", duration=3.0, rate=250.0)
    for r in (rec, rec.replace(pose=None)):
        found = C.check(r)
        assert found.ok and not found.notes, (found.problems, found.notes)
    # and the same log with wheel 3 flipped is caught
    bad = _corrupt(rec, CASES[2], ("phi", "phi_dot", "tau"))
    assert C.check(bad).problems[0].startswith("wheel 3's sign is flipped in phi/phi_dot:")


def test_import_warns_of_a_flipped_wheel(tmp_path, monkeypatch, capsys):
    """``mecjax import`` of a bag whose wheel 2 counts backwards (encoder and motor): written, with a warning
    naming the wheel."""
    pytest.importorskip("rosbags")
    from test_import import bag_map, run_cli, toml

    from mecjax.io.bag_writer import write_bag

    sim = simulation.simulate_excitation(P, excitation.default_excitation(2.0), 0.01, torque_hold="zoh")
    flip = CASES[1]
    bad = sim.replace(**{f: np.ascontiguousarray(flip.apply(getattr(sim, f))) for f in ("tau", "phi", "phi_dot")})
    bag = write_bag(bad, tmp_path / "run", storage="mcap", mocap=True)
    (tmp_path / "robot.toml").write_text(toml(bag_map(sim)))
    status, _, err = run_cli(monkeypatch, capsys, bag, "--map", tmp_path / "robot.toml", "--out",
                             tmp_path / "rec.npz", "--quiet")
    assert status == 0 and (tmp_path / "rec.npz").exists()
    (line,) = [ln for ln in err.splitlines() if "wheel 2's sign is flipped in phi/phi_dot" in ln]
    assert line.startswith("mecjax import: warning: ") and "--force" in line
