"""experiments/mujoco_validation.py, briefly (1 s of simulated time per case).

Skipped only when mujoco (the ``validation`` extra) is not installed.
"""

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import mecjax  # noqa: E402
from mecjax import kinematics  # noqa: E402
from experiment_loader import load_experiment  # noqa: E402


@pytest.fixture(scope="module")
def mv():
    return load_experiment("mujoco_validation")


@pytest.fixture(scope="module")
def sim(mv):
    return mv.Sim(mecjax.RobotParams.paper())


def test_model_mass_and_inertia(mv, sim):
    p = mecjax.RobotParams.paper()
    assert float(np.sum(sim.model.body_mass)) == pytest.approx(float(p.m_pc), rel=1e-12)
    # MuJoCo's own joint-space mass matrix at the platform's joints and the wheels:
    # m_pc on x and y, I_pc = I_pzp + 4 I_kzp on yaw, I_k on each wheel (rollers included).
    data = mujoco.MjData(sim.model)
    mujoco.mj_forward(sim.model, data)
    M = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, data, M)
    x, y, yaw = sim.v_pose
    assert M[x, x] == pytest.approx(float(p.m_pc), rel=1e-10)
    assert M[y, y] == pytest.approx(float(p.m_pc), rel=1e-10)
    assert M[yaw, yaw] == pytest.approx(float(p.I_pc), rel=1e-9)
    for i in sim.v_wheel:
        assert M[i, i] == pytest.approx(float(p.I_k), rel=1e-9)
    # The wheel envelope is round: depth R + r to ~40 um, contact lever < 0.3 mm.
    a = mv.roller_semi_axis(float(p.R), float(p.r), 12)
    _, depth, lever = mv.envelope(float(p.R), float(p.r), 12, a)
    assert np.abs(depth - float(p.rho)).max() < 5e-5
    assert np.abs(lever).max() < 3e-4


def test_kinematic_directions_and_magnitudes(mv, sim):
    """Torques along ``kinematics.inverse`` of a unit forward, sideways and yaw
    velocity move the MuJoCo robot that way, and (from rest, 0.5 s) as far as the
    rigid model says to within 5 % (measured 3-4 % short: stiction at the start)."""
    p = mecjax.RobotParams.paper()
    moved = mv.direction_check(sim, torque=0.05, seconds=0.5)
    for axis, name in enumerate(("forward", "sideways", "rotation")):
        d = np.asarray(moved[name])
        assert d[axis] > 0, name
        others = np.delete(np.abs(d), axis)
        assert np.all(others < 1e-3 * d[axis]), (name, d)
        v = np.zeros(3)
        v[axis] = 1.0
        pattern = np.asarray(kinematics.inverse(p, jnp.asarray(v)))
        tau = 0.05 * pattern / np.abs(pattern).max()
        n = int(0.5 / sim.dt)
        traj = mecjax.rollout(p, mecjax.State.zeros(jnp.float64), jnp.tile(jnp.asarray(tau), (n // 10, 1)), 10 * sim.dt, model="rigid")
        ours = float(traj.pose[-1, axis])
        assert d[axis] == pytest.approx(ours, rel=0.05), name


def test_rigid_model_is_closer_to_mujoco_while_turning(mv, tmp_path):
    # (the full script also runs the paper's line and the circle from rest;
    # measured at 1 s: 2.5 mm and 1.4 cm, the same for both models)
    cases = ("coasting turn, no torque, no friction", "turn in motion, rigid-model torques")
    summary, results = mv.compute(duration=1.0, cases=cases)
    # Issue 3's example: measured at 1 s, rigid 1.5 mm, paper 20 cm from MuJoCo.
    d = summary[cases[0]]["distance_from_mujoco"]
    assert d["rigid"]["final_position_m"] < 0.01
    assert d["rigid"]["final_position_m"] < 0.05 * d["paper"]["final_position_m"]
    for name in cases[1:]:
        d = summary[name]["distance_from_mujoco"]
        # Measured at 1 s: rigid 1.2 mm, paper 19 cm from MuJoCo's path.
        assert d["rigid"]["final_position_m"] < 0.01, name
        assert d["rigid"]["final_position_m"] < 0.05 * d["paper"]["final_position_m"], name
    files = mv.plot(results, tmp_path)
    assert Path(files[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.dumps(summary)  # the summary is plain JSON


def test_cli_refuses_its_own_existing_files(mv, tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    (tmp_path / "summary.json").write_text("old")
    assert mv.main(["--out", str(tmp_path), "--duration", "0.1"]) == 2
    assert "summary.json' exists; pass --overwrite" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text() == "mine" and (tmp_path / "summary.json").read_text() == "old"


def test_lateral_gain_is_the_roller_tilt(mv):
    """Coasting sideways (no friction), the MuJoCo robot moves sideways per wheel turn
    ``roller_tilt_gain(12)`` = 0.9885 times as far as the ideal wheel's kinematics say
    (the tilt of the contacting roller's axis, derived by hand in its docstring), while
    forward motion per wheel turn is that of the ideal wheel."""
    p = mecjax.RobotParams.paper()
    assert mv.roller_tilt_gain(12) == pytest.approx(0.988511, abs=1e-6)
    assert mv.roller_tilt_gain(10_000) == pytest.approx(1.0, abs=1e-7)
    sim = mv.Sim(p.replace(f=0.0))
    n = int(1.0 / sim.dt)
    for axis, v in ((1, (0.0, 0.3, 0.0)), (0, (0.3, 0.0, 0.0))):
        poses, _ = sim.run(np.zeros((n, 4)), v_world0=v)
        phi = sim.data.qpos[sim.q_wheel] - sim._rest_qpos[sim.q_wheel]
        ideal = np.asarray(kinematics.forward(p, jnp.asarray(phi)))  # body displacement the wheel turns imply
        gain = (poses[-1, axis] - poses[0, axis]) / ideal[axis]
        expect = mv.roller_tilt_gain(12) if axis == 1 else 1.0
        assert gain == pytest.approx(expect, abs=1.5e-3), (axis, gain)
