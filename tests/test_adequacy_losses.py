"""Issue 12, adequacy checks: output error's start and end on held-out data are judged as the whole
fitted system (identification.fitted), its losses included.

The reference is computed by hand: a :func:`mecjax.rollout` of the robot with the given losses from
the held-out log's initial state (at rest), and the relative RMS error per motion group written out
here, independent of identification's simulation path.
"""

import math

import numpy as np
import pytest

import mecjax
from identification import adequacy
from identification import base_parameters as bp
from identification.result import Estimate, ParameterEstimate
from mecjax import simulation
from mecjax.losses import Losses

P = mecjax.RobotParams.paper()
DT = 0.02
LOSSES = Losses(tau_c=0.004, b=0.002, d=(3.0, 8.0, 0.05))  # N m, N m s/rad, (N s/m, N s/m, N m s/rad)
LOSS_VALUES = {"tau_c": 0.004, "b": 0.002, "d_x": 3.0, "d_y": 8.0, "d_beta": 0.05}


def _torques():
    t = np.arange(100) * DT
    rng = np.random.default_rng(0)
    return 0.05 * np.sin(np.pi * t[:, None] * np.array([1, 2, 3, 1.5]) + rng.uniform(0, 6, 4))


@pytest.fixture(scope="module")
def held():
    """2 s at 50 Hz of the rigid robot with Coulomb and viscous wheel friction and body damping (no rolling
    resistance: the Coulomb moments replace it), noise-free, from rest."""
    return simulation.simulate_recording(P.replace(losses=LOSSES, f=0.0), _torques(), DT, model="rigid",
                                         record=("phi", "phi_dot", "pose"))


def _physical(m_scale, I_scale):
    return {"m_pc": m_scale * float(P.m_pc), "I_pc": I_scale * float(P.I_pc), "I_k": float(P.I_k), "f": float(P.f)}


def _estimate(start, end, geometry, losses: bool):
    """An output-error-like Estimate ending at ``end`` and started at ``start`` (physical values and,
    with ``losses``, the loss coefficients in ``LOSS_VALUES``)."""
    if losses:
        start, end = {**start, **LOSS_VALUES}, {**end, **LOSS_VALUES}
    params = {k: ParameterEstimate(v, 0.01 * v, (0.98 * v, 1.02 * v), True) for k, v in end.items()}
    theta = np.asarray(bp.base_parameters("rigid").base_from_physical(bp.params_from_physical(end, geometry)))
    p = len(theta)
    return Estimate("rigid", "output-error", tuple(bp.base_parameters("rigid").names), theta, np.eye(p) * 1e-6,
                    params, p, 1.0, extra={"init": start, "values": end})


def _by_hand(params, held):
    """mean over phi, phi_dot, pose of rms(sim - rec) / rms(rec - rec[0]), the simulation a rollout from rest."""
    traj = mecjax.rollout(params, mecjax.State.zeros(), np.asarray(held.tau)[:-1], DT, model="rigid")
    errs = []
    for sim, rec in ((traj.phi, held.phi), (traj.phi_dot, held.phi_dot), (traj.pose, held.pose)):
        sim, rec = np.asarray(sim), np.asarray(rec)
        errs.append(math.sqrt(np.mean((sim - rec) ** 2)) / math.sqrt(np.mean((rec - rec[0]) ** 2)))
    return float(np.mean(errs))


def test_start_and_end_are_simulated_with_the_fitted_losses(held):
    g = dict(held.geometry)
    wrong, truth = _physical(1.3, 0.7), _physical(1.0, 1.0)
    with_losses = _estimate(wrong, truth, g, losses=True)
    without = _estimate(wrong, truth, g, losses=False)
    (e0, e1), = adequacy.start_and_end_errors(with_losses, held)
    (n0, n1), = adequacy.start_and_end_errors(without, held)
    # by hand: the robots with the losses (Coulomb moments replace N f, so f = 0) and without
    lossy = lambda phys: bp.params_from_physical(phys, g).replace(losses=LOSSES, f=0.0)  # noqa: E731
    bare = lambda phys: bp.params_from_physical(phys, g)  # noqa: E731
    assert e0 == pytest.approx(_by_hand(lossy(wrong), held), rel=1e-6)
    assert e1 == pytest.approx(_by_hand(lossy(truth), held), rel=1e-6, abs=1e-9)
    assert n0 == pytest.approx(_by_hand(bare(wrong), held), rel=1e-6)
    assert n1 == pytest.approx(_by_hand(bare(truth), held), rel=1e-6)
    # the true system reproduces its own log; without its losses it does not
    assert e1 < 1e-6 < 0.05 < n1
    assert abs(e0 - n0) > 0.05 * e0
    # the fit that moved to the truth is judged no worse than its start
    assert not any("worse than its start" in w for w in adequacy.compare(with_losses, with_losses, held_out=held))


def test_a_fit_that_lacks_a_loss_start_is_refused(held):
    est = _estimate(_physical(1.3, 0.7), _physical(1.0, 1.0), dict(held.geometry), losses=True)
    est.extra["init"] = {k: v for k, v in est.extra["init"].items() if k != "d_y"}
    with pytest.raises(ValueError, match="d_y"):
        adequacy.start_and_end_errors(est, held)
