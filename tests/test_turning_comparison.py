"""experiments/turning_comparison.py at a coarse setting."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from experiment_loader import load_experiment

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("turning_comparison")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def script():
    return load_experiment("turning_comparison")


@pytest.fixture(scope="module")
def ran(script, tmp_path_factory):
    out = tmp_path_factory.mktemp("turning") / "out"
    # dt = 10 ms: at 50 ms RK4 is unstable on the paper model's counter-spin
    # mode (rate N f slope / (2 I_k) ~ 177 1/s with friction), not a model gap.
    argv = ["--out", str(out), "--dt", "0.01", "--duration", "2", "--straight-duration", "2"]
    assert script.main(argv) == 0
    return out, json.loads((out / "summary.json").read_text()), argv


def test_writes_figures_and_summary(script, ran):
    out, summary, _ = ran
    assert sorted(p.name for p in out.iterdir()) == sorted(script.FIGURES + (script.SUMMARY,))
    for name in script.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000, name
    turn, straight = summary["turn"], summary["straight"]
    # Straight line: the models agree to rounding, in torques and in paths.
    assert straight["torque_difference_max_Nm"] < 1e-15
    for key in ("paper_torques", "rigid_torques"):
        assert straight["open_loop"][key]["max_position_difference_m"] < 1e-12
    # Turn: the same torques give clearly different paths (tens of cm in 2 s).
    for key in ("paper_torques", "rigid_torques"):
        assert turn["open_loop"][key]["final_position_difference_m"] > 0.1
    # Each model follows the set path with its own torques (linear hold at 10 ms).
    for m in ("paper", "rigid"):
        assert turn["closed_loop_tracking"][m]["max_position_difference_m"] < 1e-4
        assert straight["closed_loop_tracking"][m]["max_position_difference_m"] < 1e-4


def test_refuses_its_own_existing_files(script, ran, capsys):
    out, summary, argv = ran
    assert script.main(argv) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text()) == summary  # untouched


def test_circle_set_path_and_torque_gap(script, ran):
    """The set path is a circle of radius v / beta_dot, and the torques of the
    two models differ by the centripetal force ``m_pc r beta_dot^2`` spread over
    the wheels by ``J_od^T``: ``(rho / 4) m_pc r beta_dot^2 [-1, 1, 1, -1]``,
    largest at the end (t = 2 s), where ``beta_dot = sigmoid(5 (2 - 1))`` rad/s."""
    p = mecjax.RobotParams.paper()
    radius, yaw_rate = 0.5, 1.0
    pose_fn = script.circle_pose(radius, yaw_rate)
    t = jnp.linspace(0.0, 2.0, 21)
    sp = np.asarray(jax.vmap(pose_fn)(t))
    np.testing.assert_allclose(np.hypot(sp[:, 0], sp[:, 1] - radius), radius, rtol=1e-12)
    beta_dot = np.asarray(jax.vmap(lambda s: mecjax.trajectories.pose_derivatives(pose_fn, s)[1][2])(t))
    np.testing.assert_allclose(beta_dot, yaw_rate * jax.nn.sigmoid(5.0 * (t - 1.0)), rtol=1e-12)
    _, summary, _ = ran
    end_rate = float(jax.nn.sigmoid(5.0))
    expected = float(p.rho) / 4 * float(p.m_pc) * radius * end_rate**2
    assert summary["turn"]["torque_difference_max_Nm"] == pytest.approx(expected, rel=1e-10)


def test_bad_arguments(script, tmp_path, capsys):
    assert script.main(["--out", str(tmp_path / "a"), "--dt", "0.03", "--duration", "1"]) == 1
    assert "multiple" in capsys.readouterr().err
    assert script.main(["--out", str(tmp_path / "b"), "--yaw-rate", "0"]) == 1
    assert "yaw_rate" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
