"""The fitted system (identification.fitted): every fitted loss, motor and delay value reaches the
simulation that validates it, and the k-step prediction of an estimate is the one of the same robot,
motor and delay built by hand (identification.prediction.predict)."""

import dataclasses

import numpy as np
import pytest

import mecjax
from identification import fitted, prediction, validation
from identification.base_parameters import base_parameters
from identification.result import Estimate, ParameterEstimate
from mecjax.losses import Losses
from mecjax.recording import Recording

G, KT, KE, RA = 19.2, 0.0135, 0.0186, 1.30  # a gear motor (goBILDA-like), sidecar 'motor'
K_V, B_EMF = G * KT / RA, G**2 * KT * KE / RA
TAU_C = (0.03, 0.04, 0.05, 0.06)  # [N m] (small enough that +30 % keeps the 1 ms motor step: one compilation)
B = (0.004, 0.005, 0.006, 0.007)  # [N m s/rad]
D = (2.0, 6.0, 0.3)  # [N s/m, N s/m, N m s/rad]
DELAY = 0.02  # [s]
M_PC, I_PC, I_K, F = 13.0, 0.27, 2.9e-4, 0.003
HORIZON = (0.5,)


def _robot():
    """The true competition robot with the masses above (m_pc = m_p + 4 m_k, I_pc = I_pzp + 4 I_kzp)."""
    p = mecjax.RobotParams.competition()
    return p.replace(m_p=M_PC - 4 * float(p.m_k), I_pzp=I_PC - 4 * float(p.I_kzp), I_k=I_K, f=F)


def _geometry(p):
    return {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}


def _recording(motor):
    """3 s at 40 Hz: distinct duties per wheel (forward, sideways and turning motion; each wheel turning),
    stepped every 0.5 s and 0 (all wheels) for a quarter of each step; a body twist to start from."""
    p = _robot()
    t = np.arange(121) * 0.025
    rng = np.random.default_rng(3)
    levels = rng.uniform(-0.6, 0.6, (7, 4)) + np.array([0.3, -0.2, 0.25, 0.35])
    duty = levels[np.minimum((t / 0.5).astype(int), 6)]
    duty[(t % 0.5) > 0.375] = 0.0
    twist = np.column_stack([0.3 + 0.1 * np.sin(t), 0.2 * np.cos(2 * t), 0.5 * np.sin(1.5 * t)])
    pose = np.column_stack([0.3 * t, 0.1 * t, 0.2 * t])
    return Recording(t, duty=duty, voltage=np.full(t.size, 12.0), pose=pose, twist=twist, geometry=_geometry(p),
                     motor=motor)


def _pe(v):
    return ParameterEstimate(float(v), 0.0, (float(v), float(v)), True)


def _estimate(**changes):
    """A least-squares-like Estimate of the robot above (Coulomb and viscous friction per wheel, body
    damping, k_v and b_emf identified, the delay, 'coast' chosen); ``changes``: parameter -> value."""
    p = _robot()
    g = _geometry(p)
    structure = base_parameters("rigid")
    q = np.array([M_PC, I_PC, I_K, M_PC * F])
    names = {**{f"tau_c_{i + 1}": v for i, v in enumerate(TAU_C)}, **{f"b_{i + 1}": v for i, v in enumerate(B)},
             **dict(zip(("d_x", "d_y", "d_beta"), D)), "k_v": K_V, "b_emf": B_EMF, "delay": DELAY}
    names.update({k: v for k, v in changes.items() if k != "zero_power"})
    pars = {"m_pc": _pe(M_PC), "I_pc": _pe(I_PC), "I_k": _pe(I_K), "f": _pe(F), **{n: _pe(v) for n, v in names.items()}}
    return Estimate(model="rigid", method="ls", base_names=tuple(structure.names),
                    base_values=np.asarray(structure.base_from_linear(q, g), dtype=float),
                    base_cov=np.zeros((len(structure.names),) * 2), parameters=pars, rank=4, condition_number=1.0,
                    fit={"recordings": [{"zero_power": {"value": changes.get("zero_power", "coast"), "given": False}}]},
                    extra={"delay": {"value": names["delay"]}, "fixed": {}, "sign": "smooth", "slope": 10.0})


UNKNOWN = {"gear_ratio": G, "k_t": None, "k_e": None, "resistance": None}


def test_fitted_system_holds_every_fitted_term():
    rec = _recording(UNKNOWN)
    s = fitted.fitted_system(_estimate(), rec)
    np.testing.assert_allclose(s.params.losses.tau_c, TAU_C)
    np.testing.assert_allclose(s.params.losses.b, B)
    np.testing.assert_allclose(s.params.losses.d, D)
    assert float(s.params.f) == 0.0  # the Coulomb moments replace N f
    np.testing.assert_allclose([float(s.params.m_pc), float(s.params.I_pc), float(s.params.I_k)], [M_PC, I_PC, I_K])
    assert s.delay == DELAY and s.motor["zero_power"] == "coast" and s.zero_power_source == "fit"
    assert (s.friction, s.shared_friction, s.damping) == ("coulomb-viscous", False, "body")
    # the motor: the hand DC motor's torque tau = G k_t (u V - G k_e w) / R_a, coasting at zero duty
    _, act, _, _ = s.actuator(rec)
    w = np.array([3.0, -1.0, 0.0, 10.0])
    uV = np.array([4.8, -2.0, 0.0, 6.0])
    hand = G * KT * (uV - G * KE * w) / RA
    hand[2] = 0.0
    np.testing.assert_allclose(np.asarray(act.torque(uV, w)), hand, rtol=1e-12)


PERTURBED = [f"tau_c_{i}" for i in range(1, 5)] + [f"b_{i}" for i in range(1, 5)] + ["d_x", "d_y", "d_beta",
                                                                                     "k_v", "b_emf", "delay"]


def test_each_fitted_value_changes_the_prediction():
    """Perturb one fitted loss, motor or delay value at a time (+30 %; zero power: brake for coast): the
    predicted poses move. A term a validation path dropped would leave them where they are."""
    rec = _recording(UNKNOWN)
    est = _estimate()

    def poses(e):
        out = prediction.predict_system(fitted.fitted_system(e, rec), rec, HORIZON, max_starts=8, return_series=True)
        return out["series"]["0.5"]["predicted"]

    base = poses(est)
    moved = {}
    for name in PERTURBED:
        moved[name] = float(np.max(np.abs(poses(_estimate(**{name: 1.3 * est.parameters[name].value})) - base)))
    moved["zero_power"] = float(np.max(np.abs(poses(_estimate(zero_power="brake")) - base)))
    assert all(v > 1e-5 for v in moved.values()), moved


def test_prediction_of_an_estimate_is_predict_of_the_same_system_built_by_hand():
    """predict_estimate (the system from the fit's k_v, b_emf) against predict with the robot, its
    losses, the datasheet motor and the delay written out by hand."""
    rec = _recording(UNKNOWN)
    mine = prediction.predict_estimate(_estimate(), rec, HORIZON, max_starts=8)
    hand_robot = _robot().replace(f=0.0, losses=Losses(tau_c=TAU_C, b=B, d=D))
    motor = {"gear_ratio": G, "k_t": KT, "k_e": KE, "resistance": RA, "zero_power": "coast"}
    hand = prediction.predict(hand_robot, rec.replace(motor=motor), HORIZON, delay=DELAY, max_starts=8)
    for key in ("position_rms_m", "heading_rms_rad"):
        np.testing.assert_allclose(mine["prediction"]["0.5"][key], hand["prediction"]["0.5"][key], rtol=1e-9)
    # dropping the losses (what --validate did before) predicts something else
    lossless = prediction.predict(_robot(), rec.replace(motor=motor), HORIZON, delay=DELAY, max_starts=8)
    assert abs(lossless["prediction"]["0.5"]["position_rms_m"] - hand["prediction"]["0.5"]["position_rms_m"]) > 1e-3


def test_known_motor_is_kept_and_residuals_use_the_losses():
    """A sidecar that knows the motor and a fit that identified none of it: the sidecar's constants are
    used as they are. The torque residual of validate includes every fitted loss:
    the residual moves when one is changed."""
    motor = {"gear_ratio": G, "k_t": KT, "k_e": KE, "resistance": RA, "zero_power": "brake"}
    rec = _recording(motor)
    est = _estimate()
    est = dataclasses.replace(est, parameters={k: v for k, v in est.parameters.items() if k not in ("k_v", "b_emf")})
    s = fitted.fitted_system(est, rec)
    assert s.motor == {**motor} and s.zero_power_source == "sidecar" and s.motor_fitted == {}
    v0 = validation.validate(est, rec)
    assert v0["system"]["losses"]["d"] == list(D)
    for name in ("tau_c_2", "b_3", "d_y"):
        v1 = validation.validate(_estimate_without_motor(**{name: 2 * est.parameters[name].value}), rec)
        assert v1["torque"]["rms"] != pytest.approx(v0["torque"]["rms"], rel=1e-6), name


def _estimate_without_motor(**changes):
    est = _estimate(**changes)
    return dataclasses.replace(est, parameters={k: v for k, v in est.parameters.items() if k not in ("k_v", "b_emf")})


def test_undetermined_terms_are_named():
    rec = _recording(UNKNOWN)
    with pytest.raises(ValueError, match="b_2 is not determined"):
        fitted.fitted_system(_estimate(b_2=float("nan")), rec)
    est = _estimate()
    est = dataclasses.replace(est, parameters={k: v for k, v in est.parameters.items() if k != "b_emf"})
    out = prediction.predict_estimate(est, rec, HORIZON, max_starts=8)
    assert out["prediction"] is None and "b_emf" in out["prediction_skipped"]
