"""Least squares with the centre-of-mass offset (``com_offset=True``, ``--com-offset``).

* the first moments' regressor columns against the Newton-Euler terms written out here by hand;
* noise-free rows made by experiments/mismatch_dynamics.py (Newton-Euler about S, its own matrix
  inverse; its load shift cancelled by per-wheel friction factors, so the rigid model with the offset is
  exact): least squares recovers every parameter and ``c_x, c_y``; without the flag ``I_pc`` is biased;
* the paper's model, output error and the CLI refuse the option with one line.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from identification import fit_least_squares, regressor
from identification.output_error import fit_output_error
from identification.regression_data import prepare_arrays
from mecjax import kinematics

from experiment_loader import load_experiment

SLOPE = 10.0
C = (0.012, -0.007)


def _geometry(p):
    return {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}


def test_columns_are_the_newton_euler_terms():
    p = mecjax.RobotParams.paper()
    rng = np.random.default_rng(0)
    w, wd = rng.normal(size=(6, 4)) * 5.0, rng.normal(size=(6, 4)) * 20.0
    cols = regressor.com_columns("rigid", _geometry(p), w, wd)
    Jod = np.asarray(kinematics.J_od(p))
    for k in range(6):
        (v_x, v_y, b), (a_x, a_y, bd) = Jod @ w[k], Jod @ wd[k]
        F_hx = [-b * b, bd, a_y + b * v_x]  # d/dh_x of m (a_S - bd c_y - b^2 c_x ...), the yaw row's c x a_S
        F_hy = [-bd, -b * b, -(a_x - b * v_y)]
        np.testing.assert_allclose(cols[k], Jod.T @ np.array([F_hx, F_hy]).T, rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def rows():
    """Noise-free rows (t, tau, phi_dot, phi_ddot) at random states, by mismatch_dynamics' Newton-Euler."""
    md = load_experiment("mismatch_dynamics")
    p = mecjax.RobotParams.paper(f=0.004)
    ratio = md.normal_loads(p, C) / (float(p.m_pc) * float(p.g) / 4.0)
    k = md._constants(p, md.Effects(com_offset=C, friction_scale=tuple(1.0 / ratio)), SLOPE)
    rng = np.random.default_rng(1)
    n = 400
    V = rng.normal(size=(n, 3)) * np.array([0.5, 0.5, 3.0])
    tau = rng.normal(size=(n, 4)) * 0.2
    y = np.asarray(jax.jit(jax.vmap(md._derivative, in_axes=(None, 0, 0)))(
        k, jnp.concatenate([jnp.zeros((n, 4)), jnp.asarray(V)], axis=1), jnp.asarray(tau)))
    K = np.asarray(k["K"])
    return p, np.arange(n) * 0.01, tau, V @ K.T, y[:, 4:7] @ K.T


def _fit(p, t, tau, w, wd, com_offset, friction="rolling"):
    d = prepare_arrays(t, tau, w, wd, "rigid", _geometry(p), slope=SLOPE, com_offset=com_offset, friction=friction)
    return fit_least_squares(None, data=[d], geometry=_geometry(p), slope=SLOPE, com_offset=com_offset,
                             friction=friction)


def test_noise_free_newton_euler_rows_give_the_offset(rows):
    p, t, tau, w, wd = rows
    est = _fit(p, t, tau, w, wd, True)
    for name, truth in (("m_pc", p.m_pc), ("I_pc", p.I_pc), ("I_k", p.I_k), ("f", p.f)):
        assert est.parameters[name].value == pytest.approx(float(truth), rel=1e-6), name
    for name, truth in zip(("c_x", "c_y"), C):
        pe = est.parameters[name]
        assert pe.value == pytest.approx(truth, abs=1e-9) and pe.identifiable
        assert pe.ci95[0] <= pe.value <= pe.ci95[1] and pe.stderr < 1e-9  # (noise-free: an interval of rounding)
    assert est.parameters["m_pc_c_x"].value == pytest.approx(float(p.m_pc) * C[0], rel=1e-6)
    assert est.parameters["m_pc_c_y"].identifiable
    # the lumped parameters carry the first moments both ways (h = m_pc c, c = h / m_pc)
    from identification.lumped import LumpedParams

    lp = LumpedParams.from_robot(p.replace(c_x=C[0], c_y=C[1]))
    assert lp.first_moments[0] == pytest.approx(float(p.m_pc) * C[0], rel=1e-15)
    back = lp.to_robot()
    assert (float(back.c_x), float(back.c_y)) == pytest.approx(C, rel=1e-14)
    assert LumpedParams.from_robot(p).first_moments is None and LumpedParams.from_robot(p).to_robot().c_x is None


def test_without_the_flag_the_same_rows_bias_the_yaw_inertia(rows):
    p, t, tau, w, wd = rows
    plain = _fit(p, t, tau, w, wd, False)
    assert abs(plain.parameters["I_pc"].value / float(p.I_pc) - 1.0) > 0.01
    assert "c_x" not in plain.parameters


def test_paper_model_output_error_and_cli_refuse_the_offset(rows, tmp_path, capsys):
    p, t, tau, w, wd = rows
    with pytest.raises(ValueError, match="needs the rigid model"):
        regressor.com_columns("paper", _geometry(p), w[:3], wd[:3])
    d = prepare_arrays(t, tau, w, wd, "paper", _geometry(p), slope=SLOPE)
    with pytest.raises(ValueError, match="needs the rigid model"):
        fit_least_squares(None, data=[d], geometry=_geometry(p), model="paper", com_offset=True)
    rec = mecjax.recording.Recording(t, tau, phi_dot=w, geometry=_geometry(p))
    with pytest.raises(ValueError, match="output error does not fit the centre-of-mass offset"):
        fit_output_error(rec, com_offset=True)
    with pytest.raises(ValueError, match="output error does not fit the centre-of-mass offset"):
        fit_output_error(rec, init=p.replace(c_x=0.01))
    from mecjax.cli import main

    path = tmp_path / "log.npz"
    mecjax.recording.save(rec, path)
    for extra, why in ((["--method", "output-error"], "use --method ls"), (["--method", "both"], "use --method ls"),
                       (["--model", "paper"], "needs --model rigid")):
        assert main(["identify", str(path), "--out", str(tmp_path / "o"), "--com-offset", *extra]) == 2
        assert why in capsys.readouterr().err


def test_design_information_of_the_first_moments():
    """The excitation design's Fisher information gains the first moments' block: the Newton-Euler columns."""
    from identification import design
    from mecjax import excitation

    p = mecjax.RobotParams.paper()
    exc = excitation.fourier_body_velocity(2, 2.0, seed=3, v_max=0.4, beta_dot_max=1.0, a_max=0.8, beta_ddot_max=2.0)
    t = jnp.linspace(0.0, 2.0, 60)
    F, names = design.fisher_information(p, exc, t=t, relative=False, com_offset=True)
    assert names == ("m_e", "m_pc", "I_e", "m_pc_f", "m_pc_c_x", "m_pc_c_y")
    v, v_dot = (np.asarray(x) for x in jax.jit(jax.vmap(exc.velocity_and_rate))(t))
    Jod = np.asarray(kinematics.J_od(p))
    H = np.zeros((2, 2))
    for (v_x, v_y, b), (a_x, a_y, bd) in zip(v, v_dot):
        cols = Jod.T @ np.array([[-b * b, bd, a_y + b * v_x], [-bd, -b * b, -(a_x - b * v_y)]]).T
        H += cols.T @ cols
    np.testing.assert_allclose(F[4:, 4:], H, rtol=1e-10)
    d = np.sqrt(np.diag(np.asarray(F)))
    assert np.all(np.linalg.eigvalsh(np.asarray(F) / np.outer(d, d)) > 1e-6)  # all six determined (it turns)
    with pytest.raises(ValueError, match="rigid model"):
        design.fisher_information(p, exc, t=t, model="paper", com_offset=True)
