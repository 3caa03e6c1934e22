"""Smoke tests of the benchmark harness (no timing assertions) and of rollout's save_every.

The NumPy baseline is an independent implementation of both models, so
agreeing with mecjax.rollout to rounding is also a cross-check of the core.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax.benchmarks import ceiling, numpy_baseline, suite, timing, workload

B, N, DT = 3, 40, 1e-3


def _final(traj):
    return np.concatenate([np.asarray(traj.pose[:, -1]).T, np.asarray(traj.phi[:, -1]).T,
                           np.asarray(traj.phi_dot[:, -1]).T])


@pytest.mark.parametrize("model", ["paper", "rigid"])
@pytest.mark.parametrize("method", ["rk4", "semi_implicit_euler"])
def test_numpy_baseline_matches_mecjax(model, method):
    y = numpy_baseline.NumpyRobots(workload.params_values(B), model).rollout(
        numpy_baseline.initial_state(B), DT, N, method)
    fn = suite.mecjax_final_state(model, method, N)
    s = fn(workload.batch_params(B), workload.batch_state(B))
    got = np.concatenate([np.asarray(s.pose).T, np.asarray(s.phi).T, np.asarray(s.phi_dot).T])
    assert np.abs(y).max() > 1e-3  # the robots moved
    np.testing.assert_allclose(y, got, rtol=0, atol=1e-12)


def test_workload_torques_have_no_null_space_component():
    t = np.linspace(0.0, 3.0, 7)
    tau = np.stack([workload.torque(ti, np) for ti in t])
    np.testing.assert_allclose(tau @ np.array([1.0, 1.0, -1.0, -1.0]), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(workload.torque(jnp.asarray(0.7))), workload.torque(0.7, np), atol=1e-15)


def test_save_every_keeps_every_kth_state_bitwise(params):
    tau = jnp.asarray(np.stack([workload.torque(k * DT, np) for k in range(N)]))
    full = mecjax.rollout(params, mecjax.State.zeros(), tau, DT)
    for k, ce in ((N, None), (8, 16), (20, 4)):
        part = mecjax.rollout(params, mecjax.State.zeros(), tau, DT, save_every=k, checkpoint_every=ce)
        assert part.pose.shape == (N // k + 1, 3)
        for a, b in zip(part, full):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[::k]))
    with pytest.raises(ValueError, match="save_every must divide"):
        mecjax.rollout(params, mecjax.State.zeros(), tau, DT, save_every=7)
    with pytest.raises(ValueError, match="save_every must be a positive integer"):
        mecjax.rollout(params, mecjax.State.zeros(), tau, DT, save_every=0)


def test_count_ops_counts_scan_iterations():
    def f(x):
        return jax.lax.scan(lambda c, _: (jnp.sin(c) + jnp.tanh(c), None), x, None, length=5)[0]

    assert ceiling.count_ops(f, jnp.zeros(3)) == {"sin": 15, "tanh": 15}


def test_ceiling_adds_the_time_of_each_operation():
    c = ceiling.ceiling({"sin": 2, "tanh": 4}, 100, {"sin": 1e8, "tanh": 1e9, "flop": 1e10})
    # 2/1e8 + 4/1e9 + 100/1e10 = 2e-8 + 4e-9 + 1e-8 = 3.4e-8 s
    assert c["steps_per_s"] == pytest.approx(1 / 3.4e-8)


def test_timing_memory_and_cost_report_numbers():
    t = timing.compile_and_time(lambda x: jnp.sin(x) @ x, jnp.ones((64, 64)), min_runs=2, max_runs=2)
    assert t["runs"] == 2 and t["median_s"] > 0 and t["compile_s"] > 0
    assert timing.memory(t["compiled"])["peak_bytes"] >= 64 * 64 * 8
    assert timing.cost(t["compiled"])["flops"] >= 2 * 64**3 - 64**2
    m = timing.machine()
    assert m["backend"] == "cpu" and m["device"]


def test_suite_writes_json_and_table(tmp_path, capsys):
    settings = suite.Settings(n_steps=5, batches=(1, 2), other_batches=(), sections=("forward",), dtypes=("float32",))
    out = tmp_path / "bench.json"
    report = suite.run(out=out, settings=settings)
    on_disk = json.loads(out.read_text())
    assert on_disk["machine"]["device"] == report["machine"]["device"]
    rows = on_disk["forward"]
    assert len(rows) == 2  # the headline configuration at 2 batch sizes
    assert {r["dtype"] for r in rows} == {"float32"}
    assert all(r["robot_steps_per_s"] > 0 and r["compile_s"] > 0 for r in rows)
    assert "robot-steps/s" in capsys.readouterr().out
    with pytest.raises(FileExistsError, match="overwrite"):
        suite.run(out=out, settings=settings)
    with pytest.raises(ValueError, match="unknown section"):
        suite.run(settings=settings, sections=("nope",))


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    from mecjax.cli import main

    out = tmp_path / "exists.json"
    out.write_text("{}")
    assert main(["bench", "--quick", "--out", str(out)]) == 1
    assert "exists" in capsys.readouterr().err
    assert out.read_text() == "{}"
