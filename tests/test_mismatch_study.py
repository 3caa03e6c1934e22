"""experiments/mismatch_study.py (quick mode) and its dynamics helper experiments/mismatch_dynamics.py.

The checks are on the study's machinery (its data, its table, its refusal to
overwrite), not on the estimators' current accuracy: those numbers are what
the study measures.
"""

import importlib.util
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax

from experiment_loader import load_experiment as _load


@pytest.fixture(scope="module")
def ms():
    return _load("mismatch_study")


@pytest.fixture(scope="module")
def md():
    return _load("mismatch_dynamics")


def _has_mujoco():
    return importlib.util.find_spec("mujoco") is not None


def test_dynamics_without_effects_is_mecjax_rigid_model(md):
    """The body-frame Newton-Euler model with no effect reproduces mecjax's wheel-space rigid model."""
    from mecjax.excitation import default_excitation
    from mecjax.simulation import simulate_recording

    p = mecjax.RobotParams.paper()
    exc = default_excitation(2.0)
    t = np.arange(2000) * 1e-3
    tau = np.asarray(exc.torque_samples(p, jnp.asarray(t), model="rigid")) + 0.01 * np.sin(3 * t)[:, None]
    rec = simulate_recording(p, tau, 1e-3, model="rigid", record=("phi", "phi_dot"))
    phi, phi_dot = md.simulate(p, tau, 1e-3)
    assert np.abs(phi - rec.phi).max() < 1e-11
    assert np.abs(phi_dot - rec.phi_dot).max() < 1e-10
    assert np.abs(rec.phi[-1]).max() > 0.1  # it moved


def test_lateral_gain_family_is_mecjax_rigid_model_with_the_gain(md):
    """The Newton-Euler helper's lateral gain (its K built from the ideal wheel's J with the lever
    s_x/g_y + s_y and the v_y column over g_y, M = M_S + I_k K^T K) against mecjax's rigid model with
    RobotParams.lateral_gain (its closed-form coefficients), and its pose against mecjax's."""
    from mecjax.excitation import default_excitation
    from mecjax.simulation import simulate_recording

    p = mecjax.RobotParams.paper()
    g = 0.97
    t = np.arange(1500) * 1e-3
    tau = np.asarray(default_excitation(1.5).torque_samples(p, jnp.asarray(t), model="rigid"))
    rec = simulate_recording(p.replace(lateral_gain=g), tau, 1e-3, model="rigid", record=("phi", "phi_dot", "pose"))
    phi, phi_dot, pose = md.simulate(p, tau, 1e-3, md.Effects(lateral_gain=g), with_pose=True)
    assert np.abs(phi - rec.phi).max() < 1e-11
    assert np.abs(phi_dot - rec.phi_dot).max() < 1e-10
    assert np.abs(pose - rec.pose).max() < 1e-10
    ideal, _ = md.simulate(p, tau, 1e-3)
    assert np.abs(ideal - phi).max() > 1e-4  # the gain changes the motion


def test_com_offset_matches_euler_lagrange_of_a_free_body(md):
    """With I_k = 0 and no friction the body-frame equations with a centre-of-mass
    offset equal Euler-Lagrange (by autodiff) of ``T = m |r_c'|^2 / 2 + I_c beta'^2 / 2``
    in world coordinates, ``r_c = (x, y) + R(beta) c``, under the same body-frame load."""
    p = mecjax.RobotParams.paper().replace(I_k=0.0, f=0.0)
    c = np.array([0.01, -0.004])
    m, I_S = float(p.m_pc), float(p.I_pc)
    I_c = I_S - m * c @ c
    k = md._constants(p, md.Effects(com_offset=tuple(c)), 10.0)
    K = np.asarray(k["K"])
    beta, V = 0.7, np.array([0.3, -0.2, 1.1])
    F = np.array([0.5, -0.3, 0.05])  # body-frame force at S [N] and moment about S [N m]
    tau = K @ np.linalg.solve(K.T @ K, F)  # K^T tau = F
    V_dot = np.asarray(jax.jit(md._derivative)(k, jnp.concatenate([jnp.zeros(4), jnp.asarray(V)]), jnp.asarray(tau)))[4:]

    def rot(b):
        return jnp.array([[jnp.cos(b), -jnp.sin(b)], [jnp.sin(b), jnp.cos(b)]])

    def T(q, qd):
        rc_dot = qd[:2] + qd[2] * rot(q[2]) @ jnp.array([-c[1], c[0]])
        return 0.5 * m * rc_dot @ rc_dot + 0.5 * I_c * qd[2] ** 2

    @jax.jit
    def euler_lagrange(q, qd, Q):  # M(q) qdd + (d/dq dT/dqd) qd - dT/dq = Q
        M = jax.hessian(T, argnums=1)(q, qd)
        mixed = jax.jacfwd(jax.grad(T, argnums=1), argnums=0)(q, qd)
        return jnp.linalg.solve(M, Q + jax.grad(T, argnums=0)(q, qd) - mixed @ qd)

    qd = jnp.concatenate([rot(beta) @ V[:2], jnp.array([V[2]])])
    qdd = euler_lagrange(jnp.array([0.2, -0.1, beta]), qd, jnp.concatenate([rot(beta) @ F[:2], jnp.array([F[2]])]))
    # body frame: d/dt (R^T v) = R^T a - w S R^T v, S = [[0, -1], [1, 0]]
    v_b = np.asarray(rot(beta).T @ qd[:2])
    expect = np.concatenate([np.asarray(rot(beta).T @ qdd[:2]) - V[2] * np.array([-v_b[1], v_b[0]]), [float(qdd[2])]])
    np.testing.assert_allclose(V_dot, expect, rtol=1e-10, atol=1e-12)


def test_normal_loads_balance_the_weight(md):
    p = mecjax.RobotParams.paper()
    c = (0.01, 0.02)
    N = md.normal_loads(p, c)
    pos = np.array([[sx * float(p.s_x), sy * float(p.s_y)] for sx, sy in md.WHEEL_SIGNS])
    W = float(p.m_pc) * float(p.g)
    assert N.sum() == pytest.approx(W, rel=1e-12)
    np.testing.assert_allclose(N @ pos, W * np.array(c), rtol=1e-12)  # moments about S
    assert np.all(N > 0)


def test_correlated_noise_has_the_set_correlation(ms):
    from mecjax.excitation import default_excitation

    rec, truth = ms.synthetic_recording("correlated_noise", 5.0, 3)
    p = mecjax.RobotParams.paper()
    clean = np.asarray(default_excitation(5.0).torque_samples(p, jnp.asarray(rec.t), model="rigid"))
    e = rec.tau - clean
    rho1 = np.mean([np.corrcoef(e[:-1, i], e[1:, i])[0, 1] for i in range(4)])
    assert rho1 == pytest.approx(math.exp(-1e-3 / ms.NOISE_TAU_C), abs=0.01)
    assert e.std() == pytest.approx(rec.meta["noise"]["torque_sd_total"], rel=0.15)
    assert truth == {"m_pc": 3.6, "I_pc": pytest.approx(0.0734), "I_k": 5e-4, "f": 0.002}


@pytest.mark.skipif(not _has_mujoco(), reason="mujoco (validation extra) not installed")
def test_mujoco_truth_is_the_robot(ms):
    mv = _load("mujoco_validation")
    p = mecjax.RobotParams.paper()
    truth = ms.mujoco_truth(mv.Sim(p))
    assert truth["m_pc"] == pytest.approx(float(p.m_pc), rel=1e-12)
    assert truth["I_pc"] == pytest.approx(float(p.I_pc), rel=1e-9)
    assert truth["I_k"] == pytest.approx(float(p.I_k), rel=1e-9)
    assert truth["f"] == pytest.approx(float(p.f), rel=1e-12)


def test_refuses_to_replace_its_outputs(ms, tmp_path, capsys):
    (tmp_path / "mismatch_study.md").write_text("mine")
    assert ms.main(["--out", str(tmp_path), "--quick"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "mismatch_study.md").read_text() == "mine"


# The quick run fits a sample of the cases (both synthetic code paths: the delayed input and the
# Newton-Euler helper's effects; two MuJoCo excitations, open loop and feedback): every case costs
# two fits of the same kind. That every family makes its data is checked without fits below.
QUICK_FAMILIES = ("delay", "com_offset")
QUICK_MUJOCO = ("straight", "feedback")


def test_every_family_makes_finite_data_that_differs_from_none(ms):
    base, _ = ms.synthetic_recording("none", 0.5, 0, noise_free=True)
    for fam in ms.FAMILIES:
        rec, truth = ms.synthetic_recording(fam, 0.5, 0, noise_free=fam != "correlated_noise")
        assert rec.n == base.n and np.isfinite(rec.phi).all() and np.isfinite(rec.tau).all(), fam
        assert all(math.isfinite(v) and v > 0 for v in truth.values()), fam
        if fam != "none":
            assert np.abs(rec.phi - base.phi).max() + np.abs(rec.tau - base.tau).max() > 1e-6, fam


def test_quick_run_table_has_every_case(ms, tmp_path):
    (tmp_path / "keep.txt").write_text("not the study's")
    only = [*QUICK_FAMILIES, *(QUICK_MUJOCO if _has_mujoco() else ())]
    assert ms.main(["--out", str(tmp_path), "--quick", "--only", *only]) == 0
    assert (tmp_path / "keep.txt").read_text() == "not the study's"
    data = json.loads((tmp_path / "mismatch_study.json").read_text())
    cases = set(only)
    got = {(s["case"], s["estimator"]) for s in data["summary"]}
    assert got == {(c, e) for c in cases for e in ms.ESTIMATORS}
    table = (tmp_path / "mismatch_study.md").read_text()
    for s in data["summary"]:
        name = f"MuJoCo {s['case']}" if s["source"] == "mujoco" else f"rigid + {s['case']}"
        assert f"| {name} | {s['window_s']:g} | {s['windows']} | {s['estimator']} |" in table
        for k in ms.PARAMS:
            assert 0 <= s[k]["covered"] <= s["windows"]
    for r in data["fits"]:
        if r["error"] is not None:  # a failed fit is recorded as such, and counts as a warning
            assert r["warned"] and r["params"] == {}
            continue
        for k in ms.PARAMS:
            q = r["params"][k]
            assert math.isfinite(q["truth"]) and q["truth"] > 0
            if q["value"] is not None:
                assert math.isfinite(q["value"]) and q["rel_error"] == pytest.approx(q["value"] / q["truth"] - 1)
            lo, hi = q["ci95"]
            if lo is not None and hi is not None:
                assert lo <= hi and q["covered"] == (lo <= q["truth"] <= hi)
                assert q["half_width_rel"] == pytest.approx(0.5 * (hi - lo) / q["truth"])
        assert r["warned"] == bool(r["warnings"])
    # against itself, the comparison table shows every case unchanged
    cmp = ms.comparison(data["summary"], data["summary"]).splitlines()[2:]
    assert len(cmp) == len(data["summary"])
    for line in cmp:
        cells = [c.strip() for c in line.strip("|").split("|")][3:]
        assert all(a == b for a, b in (c.split(" -> ") for c in cells)), line
    for fig in ms.OUTPUTS[2:]:
        assert (tmp_path / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if _has_mujoco():  # the MuJoCo logs are saved, and a second run can reuse them
        rec_dir = tmp_path / ms.RECORDINGS
        assert sorted(p.name for p in rec_dir.iterdir()) == sorted(ms.recording_files(QUICK_MUJOCO))
        recs = ms.mujoco_recordings(ms.Setting.quick(), reuse=rec_dir, names=QUICK_MUJOCO, progress=False)
        assert recs["straight"].n == int(ms.Setting.quick().mujoco_duration * ms.RATE)


@pytest.mark.parametrize("estimator", ["ls", "oe"])
def test_friction_law_reaches_the_fits(ms, monkeypatch, estimator):
    """--friction: fit_one hands the law to the estimator (rigid model) and records it, with the friction
    family's coefficients the estimator returned (tau_c_i, b_i; not the motor's b_emf), and the table's
    header names a law other than the default. The estimator is replaced by one that returns known
    values (the per-wheel fits themselves: docs/identification_study.md, "Why com_offset and
    friction_per_wheel miss"), so the check is of the study's plumbing, in milliseconds."""
    import identification
    from identification.result import Estimate, ParameterEstimate

    truth = {"m_pc": 3.6, "I_pc": 0.0734, "I_k": 5e-4, "f": 0.002}
    values = {**{k: v * 1.01 for k, v in truth.items()}, "tau_c_1": 0.023, "tau_c_2": 0.014, "tau_c_3": 0.019,
              "tau_c_4": 0.014, "b_1": 1e-3, "b_2": 2e-3, "b_3": 3e-3, "b_4": 4e-3, "b_emf": 0.5}
    seen = {}

    def fake(rec, **kw):
        seen.update(kw, rec=rec)
        params = {k: ParameterEstimate(v, 0.02 * v, (0.96 * v, 1.04 * v), True) for k, v in values.items()}
        return Estimate("rigid", estimator, (), np.zeros(0), np.zeros((0, 0)), params, 0, 1.0)

    monkeypatch.setattr(identification, "fit_least_squares" if estimator == "ls" else "fit_output_error", fake)
    row = ms.fit_one(estimator, "the recording", truth, friction="coulomb-viscous")
    assert seen == {"rec": "the recording", "model": "rigid", "friction": "coulomb-viscous", "com_offset": False}
    assert row["friction"] == "coulomb-viscous" and row["error"] is None
    assert row["friction_coefficients"] == {
        k: {"value": values[k], "stderr": pytest.approx(0.02 * values[k])} for k in
        ("tau_c_1", "tau_c_2", "tau_c_3", "tau_c_4", "b_1", "b_2", "b_3", "b_4")}
    for k in ms.PARAMS:
        assert row["params"][k]["covered"] and row["params"][k]["rel_error"] == pytest.approx(0.01)
    summary = ms.summarise([{**row, "source": "synthetic", "case": "friction_per_wheel", "window_s": 2.0}])
    info = {"mode": "quick", "date": "today", "commit": "x", "runtime_s": 1.0}
    assert "fits with `friction='coulomb-viscous'`" in ms.markdown(summary, {**info, "friction": "coulomb-viscous"})
    assert "friction=" not in ms.markdown(summary, {**info, "friction": "rolling"})
    assert "friction=" not in ms.markdown(summary, info)  # a run from before the option


def test_friction_option_refuses_an_unknown_law(ms, capsys):
    with pytest.raises(SystemExit) as exc:
        ms.main(["--out", "unused", "--friction", "viscous"])
    assert exc.value.code == 2
    assert "coulomb-viscous" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["d_optimal", "d_optimal_wide"])
def test_d_optimal_excitation_is_the_saved_design_within_bounds(ms, name):
    """A D-optimal excitation comes from the saved design of D_OPTIMAL_DESIGNS, stays within its
    bounds (reaching one), and carries more information than the multisine scaled to the same bounds
    by the design's own criterion (log det of the rigid model's Fisher information, computed here by
    identification.design)."""
    from identification import design
    from mecjax import excitation as ex

    saved = json.loads(ms.D_OPTIMAL_FILE.read_text())[name]
    assert saved["design"] == ms.D_OPTIMAL_DESIGNS[name]  # the study loads it instead of designing afresh
    bounds = ms.D_OPTIMAL_DESIGNS[name]["bounds"]
    exc = ms._excitation(name, 20.0)
    peaks = ex.peaks(exc)
    ratios = [peaks[k.removesuffix("_max")] / b for k, b in bounds.items()]
    assert max(ratios) == pytest.approx(1.0, abs=1e-6)
    p = mecjax.RobotParams.paper()
    t = jnp.linspace(0.0, 20.0, 801)
    multisine = ex.default_excitation(20.0, bounds=bounds)
    assert design.design_objective(p, exc, t=t) > design.design_objective(p, multisine, t=t) + 1.0
