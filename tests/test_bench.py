"""Smoke tests of the benchmark harness (no timing assertions) and of rollout's save_every.

The NumPy baseline is an independent implementation of both models, so
agreeing with mecjax.rollout to rounding is also a cross-check of the core.
"""

import json
import math
import subprocess
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax.benchmarks import ceiling, numpy_baseline, suite, timing, workload

B, N, DT = 3, 40, 1e-3


@pytest.fixture(autouse=True, scope="module")
def _no_persistent_cache():
    """Compile times here must be compilations: turn off a cache that an earlier in-process ``main()`` enabled."""
    from mecjax.cli import _cache

    _cache.disable()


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
    assert main(["bench", "--quick", "--out", str(out)]) == 2  # usage: the output exists
    assert "exists" in capsys.readouterr().err
    assert out.read_text() == "{}"


# ------------------------------------------------- equal-accuracy step choice
def test_steps_for_dt_accepts_only_steps_dividing_the_duration():
    assert suite.steps_for_dt(2.5e-3, 10.0) == 4000
    assert suite.steps_for_dt(0.3125e-3, 10.0) == 32000
    assert suite.steps_for_dt(3e-3, 10.0) is None  # 3333.3 steps
    assert suite.steps_for_dt(20.0, 10.0) is None
    assert all(suite.steps_for_dt(dt, 10.0) and suite.steps_for_dt(dt, 1.0) for dt in suite.DT_GRID)


def _fake(table):
    calls = []

    def error_of(dt):
        calls.append(dt)
        return table(dt)

    return error_of, calls


def test_scan_dt_goes_from_fine_to_coarse_and_stops_at_the_first_unstable_step():
    grid = (8e-3, 1e-3, 2e-3, 4e-3, 3e-3, 16e-3)  # 3 ms does not divide 1 s: skipped
    error_of, calls = _fake(lambda dt: 1e3 * dt**4 if dt < 5e-3 else float("nan"))
    scan = suite.scan_dt(error_of, grid, 1.0, target=2e-9)  # the finest (1e-9) is accurate enough: no halving
    assert calls == [1e-3, 2e-3, 4e-3, 8e-3]  # 16 ms never tried
    assert [dt for dt, _ in scan] == calls
    assert suite.choose_dt(scan, 1.7e-8) == 2e-3  # 2 ms: 1.6e-8; 4 ms: 2.6e-7
    assert suite.choose_dt(scan, 1.0) == 4e-3  # never the unstable 8 ms
    assert suite.choose_dt(scan, 1e-13) is None


def test_scan_dt_stops_above_the_loosest_target_and_counts_large_errors_as_unstable():
    error_of, calls = _fake(lambda dt: dt)
    scan = suite.scan_dt(error_of, (1e-3, 2e-3, 4e-3, 5e-3), 1.0, target=1e-3, stop_above=2.5e-3)
    assert calls == [1e-3, 2e-3, 4e-3]
    error_of, calls = _fake(lambda dt: dt)
    scan = suite.scan_dt(error_of, (1e-3, 2e-3, 4e-3, 5e-3), 1.0, target=1e-3, diverged=3e-3)
    assert calls == [1e-3, 2e-3, 4e-3]
    assert suite.choose_dt(scan, 1.0, diverged=3e-3) == 2e-3


def test_choose_dt_ignores_a_lucky_coarse_step():
    scan = [(1e-3, 1e-8), (2e-3, 1e-6), (4e-3, 1e-9)]  # 4 ms: errors cancelled by chance
    assert suite.choose_dt(scan, 1e-7) == 1e-3
    assert suite.choose_dt(list(reversed(scan)), 1e-5) == 4e-3  # all accurate enough, any order


def test_scan_dt_halves_the_finest_step_until_accurate_or_at_a_floor():
    error_of, calls = _fake(lambda dt: dt**4)
    scan = suite.scan_dt(error_of, (1e-3, 2e-3), 1.0, target=0.9 * (0.25e-3) ** 4, halvings=5)
    assert calls == [1e-3, 2e-3, 0.5e-3, 0.25e-3, 0.125e-3]
    assert suite.choose_dt(scan, 0.9 * (0.25e-3) ** 4) == 0.125e-3
    error_of, calls = _fake(lambda dt: max(dt**4, 1e-13))  # a floor at 1e-13: halving stops gaining
    suite.scan_dt(error_of, (1e-3,), 1.0, target=1e-20, halvings=10)
    assert calls == [1e-3, 0.5e-3, 0.25e-3]
    error_of, calls = _fake(lambda dt: dt)
    suite.scan_dt(error_of, (3e-3,), 0.009, target=0.0, halvings=10)  # 1.5 ms divides 9 ms, 0.75 ms does not
    assert calls == [3e-3, 1.5e-3]
    with pytest.raises(ValueError, match="divides"):
        suite.scan_dt(error_of, (3e-3,), 1.0, target=0.0)


def test_equal_accuracy_section_goal_and_tables(capsys):
    settings = suite.Settings(equal_accuracy_t1=0.04, equal_accuracy_rtols=(1e-4, 1e-12), equal_accuracy_runs=1,
                              dt_grid=(0.5e-3, 1e-3, 2e-3), dt_halvings=0, budget_s=0.0,
                              sections=("equal_accuracy",))
    report = suite.run(settings=settings)
    rows = report["equal_accuracy"]
    assert [(r["model"], r["rtol"]) for r in rows] == [(m, t) for m in suite.MODELS for t in (1e-4, 1e-12)]
    assert [r["reached"] for r in rows] == [True, False, True, False]  # RK4 at 0.5 ms: ~2e-8; DOP853 1e-12: ~1e-14
    for r in rows:
        scan = r["mecjax_dt_scan"]
        assert [s["dt"] for s in scan] == sorted(s["dt"] for s in scan)
        assert r["scipy_error"] > 0 and r["scipy_s"] > 0
        if r["reached"]:
            assert r["mecjax_error"] <= r["scipy_error"]
            assert r["speedup_equal_accuracy"] == pytest.approx(r["scipy_s"] / r["mecjax_s"])
            coarser = [s for s in scan if s["dt"] > r["mecjax_dt"]]
            assert not coarser or coarser[0]["error"] > r["scipy_error"]  # the coarsest accurate one
    goal = report["goals"]["scipy_speedup_equal_accuracy_min_rtol_0.0001"]
    assert goal["goal"] == 50 and goal["met"] == (goal["value"] >= 50)
    assert goal["value"] == min(r["speedup_equal_accuracy"] for r in rows if r["rtol"] == 1e-4)
    assert not report["goals"]["scipy_speedup_equal_accuracy_min_rtol_1e-12"]["met"]
    for r in rows:  # the adaptive solver: the loosest tried tolerance as accurate as SciPy, or none
        tried = [r["rtol"] * f for f in suite.ADAPTIVE_RTOL_FACTORS]
        assert r["adaptive_rtol"] in tried
        if r["adaptive_reached"]:
            assert r["adaptive_success"] and r["adaptive_error"] <= r["scipy_error"]
            assert r["speedup_equal_accuracy_adaptive"] == pytest.approx(r["scipy_s"] / r["adaptive_s"])
        else:
            assert r["adaptive_rtol"] == tried[-1]
    loose = [r for r in rows if r["rtol"] == 1e-4]
    assert all(r["adaptive_reached"] for r in loose)
    best = report["goals"]["scipy_speedup_equal_accuracy_best_min_rtol_0.0001"]
    assert best["value"] == min(max(r["speedup_equal_accuracy_adaptive"], r["speedup_equal_accuracy"]) for r in loose)
    assert "equal accuracy" in capsys.readouterr().out
    md = suite.markdown(report)
    assert "speed-up at equal accuracy" in md and "final-state error" in md and "mecjax adaptive" in md


# ------------------------------------------------------------ compile time
def test_union_length_counts_overlaps_once():
    assert timing.union_length([(5.0, 6.0), (0.0, 2.0), (1.0, 3.0), (1.5, 2.5)]) == pytest.approx(4.0)
    assert timing.union_length([]) == 0.0


def test_compile_time_sees_the_first_call_only_and_unregisters():
    from mecjax.benchmarks import identify_bench

    x = jnp.arange(7.0)

    @jax.jit
    def f(x):
        return jnp.cumsum(jnp.sin(x) * 3.0)

    first = identify_bench.timed_call(f, x)
    second = identify_bench.timed_call(f, x)
    assert 0 < first["compile_s"] <= first["wall_s"]
    assert first["n_compilations"] == 1 and first["compile_events"]["backend_compile_duration"] > 0
    assert second["compile_s"] == 0.0 and second["n_compilations"] == 0
    with timing.compile_time() as ct:
        pass
    jax.jit(lambda x: x * 2.0 + 1.0)(x).block_until_ready()  # compiled after exit: not seen
    assert ct.spans == [] and ct.seconds == 0.0


# ---------------------------------------------------------------- cli section
class FakeRunner:
    """Stands in for subprocess.run: records each command and fakes what the real one leaves behind."""

    def __init__(self, fail=()):
        self.calls, self.fail = [], fail

    def __call__(self, cmd, env, cwd, timeout):
        cache = env.get("MECJAX_CACHE_DIR")
        self.calls.append(dict(cmd=cmd, cache=cache, no_cache="--no-cache" in cmd,
                               cache_files=len(list(Path(cache).glob("*"))) if cache and Path(cache).exists() else 0))
        if "-c" in cmd:
            out = (json.dumps(dict(import_s=0.01, first_use_s=1.5, heavy=["jax"])) if "import mecjax" in cmd[-1]
                   else "")
            return subprocess.CompletedProcess(cmd, 0, out, "")
        if "identify" in cmd:
            method = cmd[cmd.index("--method") + 1]
            if method in self.fail:
                return subprocess.CompletedProcess(cmd, 1, "", "mecjax identify: error: boom")
            Path(cache).mkdir(exist_ok=True)
            (Path(cache) / f"entry-{len(list(Path(cache).glob('*')))}").write_bytes(b"x" * 1000)
            out = Path(cwd) / cmd[cmd.index("--out") + 1]
            out.mkdir()
            (out / "result.json").write_text(json.dumps(dict(provenance=dict(
                wall_s=0.0, stages_s={"fitting": 0.0, "drawing figures": 0.0}))))
        return subprocess.CompletedProcess(cmd, 0, "", "")


def test_cli_section_runs_each_identify_cold_then_warm_in_a_fresh_cache(tmp_path):
    from mecjax.benchmarks import cli_bench

    runner = FakeRunner()
    settings = suite.Settings.quick()
    out = cli_bench.run(settings, runner=runner, workdir=tmp_path)
    ids = [c for c in runner.calls if "identify" in c["cmd"]]
    sim = [c for c in runner.calls if "simulate" in c["cmd"]]
    assert len(sim) == 1 and sim[0]["no_cache"] and sim[0]["cache"] is None  # the recording: no cache
    assert sim[0]["cmd"][sim[0]["cmd"].index("--duration") + 1] == "30"
    assert runner.calls.index(sim[0]) < runner.calls.index(ids[0])
    assert [c["cmd"][c["cmd"].index("--method") + 1] for c in ids] == ["ls", "ls", "output-error", "output-error"]
    assert ids[0]["cache_files"] == 0 and ids[2]["cache_files"] == 0  # cold: a fresh, empty folder per method
    assert ids[0]["cache"] == ids[1]["cache"] != ids[2]["cache"] == ids[3]["cache"]
    assert all(str(tmp_path) in c["cache"] for c in ids)  # never the user's cache
    assert [(r["method"], r["cache"], r["cache_files"]) for r in out["identify"]] == [
        ("ls", "cold", 1), ("ls", "warm", 2), ("output-error", "cold", 1), ("output-error", "warm", 2)]
    assert out["recording"]["duration_s"] == 30 and out["recording"]["rate_hz"] == 1000
    r = out["identify"][1]
    assert r["stages_s"] == {"fitting": 0.0, "drawing figures": 0.0} and r["startup_s"] == r["wall_s"]
    imp = out["imports"]
    assert imp["ok"] and imp["runs"] == settings.cli_import_runs and imp["import_s"] == 0.01
    assert set(out["goals"]) == {"identify_ls_warm_s", "identify_output_error_warm_s", "import_mecjax_s"}
    full = cli_bench.run(suite.Settings(), runner=FakeRunner(), workdir=tmp_path / "full")
    assert [(r["cache"], r["figures"]) for r in full["identify"]] == [("cold", True), ("warm", True), ("warm", False)] * 2
    assert full["goals"]["identify_ls_warm_s"]["value"] == full["identify"][1]["wall_s"]  # the run with figures


def test_cli_goals_compare_the_warm_runs_and_the_import():
    from mecjax.benchmarks import cli_bench

    section = dict(identify=[dict(method="ls", cache="cold", wall_s=9.0, ok=True),
                             dict(method="ls", cache="warm", wall_s=2.5, ok=True),
                             dict(method="output-error", cache="warm", wall_s=7.0, ok=True)],
                   imports=dict(ok=True, import_s=0.2))
    g = cli_bench.goals(section)
    assert g["identify_ls_warm_s"] == dict(value=2.5, goal=3.0, met=True)
    assert g["identify_output_error_warm_s"] == dict(value=7.0, goal=6.0, met=False)
    assert g["import_mecjax_s"] == dict(value=0.2, goal=1.0, met=True)
    section["identify"][1]["ok"] = False
    section["imports"] = dict(ok=False)
    g = cli_bench.goals(section)
    assert math.isnan(g["identify_ls_warm_s"]["value"]) and not g["identify_ls_warm_s"]["met"]
    assert not g["import_mecjax_s"]["met"]


def test_cli_section_in_the_report_table_and_markdown(tmp_path, monkeypatch, capsys):
    from mecjax.benchmarks import cli_bench

    monkeypatch.setattr(suite, "section_cli", lambda settings: cli_bench.run(
        settings, runner=FakeRunner(fail=("output-error",)), workdir=tmp_path))
    report = suite.run(settings=suite.Settings.quick(), sections=("cli",), out=tmp_path / "b.json")
    on_disk = json.loads((tmp_path / "b.json").read_text())
    assert set(on_disk["cli"]) == {"imports", "recording", "identify", "goals"}
    assert on_disk["goals"]["cli_identify_ls_warm_s"]["goal"] == 3.0
    assert not on_disk["goals"]["cli_identify_output_error_warm_s"]["met"]  # that run failed
    assert on_disk["compilation_cache_dir"] is None
    text = capsys.readouterr().out
    assert "identify --method ls (warm cache)" in text and "failed" in text and "import mecjax" in text
    md = suite.markdown(report)
    assert "`mecjax identify --method ls` | warm" in md and "`import mecjax`" in md and "fitting 0.0" in md


def test_cli_import_probe_in_a_real_interpreter():
    from mecjax.benchmarks import cli_bench

    imp = cli_bench.time_imports(1)
    assert imp["ok"] and 0 < imp["import_s"] < imp["first_use_s"] < imp["process_s"]
    assert imp["heavy"] == ["jax"]  # the first use imports JAX, and nothing heavier


def test_bench_turns_the_persistent_cache_off(tmp_path, monkeypatch):
    from mecjax.cli import bench

    seen = {}

    def fake_run(**kwargs):
        seen["dir"] = jax.config.jax_compilation_cache_dir
        return {}

    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    try:
        monkeypatch.setattr(suite, "run", fake_run)
        args = types.SimpleNamespace(quick=True, out=tmp_path / "b.json", overwrite=False, sections=None, plot=None,
                                     markdown=None)
        assert bench.run(args) == 0
    finally:
        jax.config.update("jax_compilation_cache_dir", None)
    assert seen["dir"] is None
