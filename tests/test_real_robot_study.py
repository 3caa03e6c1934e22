"""experiments/real_robot_study.py: its scoring, summary, table and docs markers, on hand-made results
(the study's numbers themselves are what it measures; a --quick run takes minutes, not seconds)."""

from pathlib import Path

import pytest

from experiment_loader import load_experiment as _load


study = _load("real_robot_study")


def _param(value, lo, hi, identifiable=True, fixed=False):
    return {"value": value, "ci95": [lo, hi], "identifiable": identifiable, "fixed": fixed}


def test_scores_against_the_truth_by_hand():
    truth = {"I_pc": 0.25, "f": 0.002, "m_pc": 13.0}
    result = {"parameters": {"I_pc": _param(0.26, 0.255, 0.265), "f": _param(0.00201, 0.0019, 0.0021),
                             "m_pc": _param(13.0, 13.0, 13.0, fixed=True), "I_k": _param(1e-3, 0, 1, False),
                             "tau_c1": _param(0.05, 0.04, 0.06)}}
    s = study.score_parameters(result, truth)
    assert set(s) == {"I_pc", "f", "_no_truth"} and s["_no_truth"] == ["tau_c1"]
    assert s["I_pc"]["rel_error"] == pytest.approx(0.04) and s["I_pc"]["covered"] is False
    assert s["f"]["rel_error"] == pytest.approx(0.005) and s["f"]["covered"] is True
    assert s["I_pc"]["ci95"] == [0.255, 0.265] and s["I_pc"]["stderr"] is None  # the interval kept, for diagnosis
    d = study.score_delay({"delay": {"value": 0.021, "ci95": [0.019, 0.023], "stderr": 0.001}})
    assert set(d) == {"value", "error", "covered", "ci95", "stderr"} and d["covered"] is True
    assert d["error"] == pytest.approx(0.001) and d["ci95"] == [0.019, 0.023] and d["stderr"] == 0.001
    assert study.score_delay({"delay": {"value": 0.024, "ci95": [0.0205, 0.0235]}})["covered"] is False
    d = study.score_delay({"delay": 0.017})
    assert d["error"] == pytest.approx(-0.003) and d["covered"] is None and d["ci95"] is None and d["stderr"] is None
    assert study.score_delay({}) is None


def test_truth_values_add_the_combinations_and_the_motor():
    import mecjax

    p = mecjax.RobotParams.competition()
    sidecar = {"meta": {"truth": p.to_dict()}, "motor": {"k_t": 0.0135, "zero_power": "brake"}}
    truth = study.truth_values(sidecar)
    assert truth["m_pc"] == pytest.approx(12.0 + 4 * 0.25) and truth["k_t"] == 0.0135
    assert "zero_power" not in truth


def test_summary_and_table():
    rows = [{"seed": i, "status": "ok", "parameters": {"I_pc": {"rel_error": e, "covered": c}},
             "delay": {"error": de, "covered": True}, "prediction_fitted_m": pf, "prediction_true_m": 0.2}
            for i, (e, c, de, pf) in enumerate([(0.01, True, 0.001, 0.21), (-0.04, False, 0.003, 0.25),
                                                (0.02, True, -0.0005, 0.19), (0.0, True, 0.0, 0.2)])]
    s = study.summarise(rows)
    assert s["parameters"]["I_pc"] == pytest.approx({"n": 4, "within": 0.75, "coverage": 0.75, "worst": 0.04,
                                                     "mean": -0.0025})
    assert s["delay"]["within"] == 0.75 and s["delay"]["worst"] == pytest.approx(0.003)
    assert s["prediction"]["within"] == 0.75 and s["prediction"]["worst_ratio"] == pytest.approx(1.25)
    refused = study.summarise([{"seed": 0, "status": "not supported", "reason": "mecjax identify: error: no"}])
    caps = {"delay estimate (identify --delay auto)": False}
    text = study.table({"voltage-40Hz": s, "current-1kHz": refused}, caps,
                       {"seeds": 4, "duration": 30.0, "held_duration": 20.0, "method": "ls"})
    assert "| `I_pc` | 4 | 75 % | 75 % | -0.25 % | 4.00 % | no |" in text
    assert "delay estimate (identify --delay auto): **not yet**" in text
    assert "Not yet supported" in text and "mecjax identify: error: no" in text


def test_markers_replace_only_their_section():
    page = "# Study\n\nother text\n"
    once = study.within_markers(page, "table 1")
    assert once.startswith(page) and study.BEGIN in once and "table 1" in once
    twice = study.within_markers(once + "\nafter\n", "table 2")
    assert "table 1" not in twice and "table 2" in twice and twice.endswith("\nafter\n") and "other text" in twice


def test_the_command_lines_use_options_that_exist():
    sim, ident = study.options_of("simulate"), study.options_of("identify")
    caps = study.capabilities()
    args = study.simulate_args("voltage-40Hz", Path("a.npz"), 1, 10.0, caps)
    assert {a for a in args if isinstance(a, str) and a.startswith("--")} <= sim
    args = study.identify_args(Path("a.npz"), Path("b.npz"), Path("out"), 13.0, "ls", caps)
    assert {a for a in args if isinstance(a, str) and a.startswith("--")} <= ident
    assert "m_pc=13.0" in args and all(isinstance(v, bool) for v in caps.values())
    # The acceptance scenario: 40 Hz +-20 %, 2 % stale rows, odometry only, 20 ms delay, 12 V duty.
    v = dict(zip(study.VARIANTS["voltage-40Hz"][::2], study.VARIANTS["voltage-40Hz"][1::2]))
    assert {k: v[k] for k in ("--input", "--voltage", "--rate", "--jitter", "--stale", "--delay", "--record")} == {
        "--input": "duty", "--voltage": "12", "--rate": "40", "--jitter": "0.2", "--stale": "0.02",
        "--delay": "0.02", "--record": "pose,twist"}
    c = dict(zip(study.VARIANTS["current-1kHz"][::2], study.VARIANTS["current-1kHz"][1::2]))
    assert c["--input"] == "current" and c["--rate"] == "1000" and float(c["--delay"]) == study.TRUE_DELAY


def test_friction_truth_folds_the_rolling_law_into_the_coulomb_terms():
    import mecjax

    p = mecjax.RobotParams.competition()
    sidecar = {"meta": {"truth": p.to_dict(), "losses": {"tau_c": [0.06, 0.06, 0.05, 0.07], "b": [0.004] * 4,
                                                          "d": [0.0, 2.0, 0.0]}}}
    truth = study.truth_values(sidecar)
    n_f = 13.0 * 9.81 / 4 * 0.002  # N f: a quarter of the weight times f
    assert truth["tau_c_3"] == pytest.approx(0.05 + n_f) and truth["b_2"] == 0.004 and truth["d_y"] == 2.0
    assert truth["f"] == pytest.approx((0.06 + n_f) / (13.0 * 9.81 / 4))
