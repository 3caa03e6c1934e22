"""Output error with the friction family and the body damping (log-parameterised, positive by construction).

Data: the simulator with the losses (mecjax.losses) on the coarse 2 s rich excitation of test_output_error.
"""

import math

import numpy as np
import pytest
from test_output_error import _perturbed, _recording

import mecjax
from identification.output_error import fit_output_error
from mecjax.losses import Losses

TAU_C = (0.015, 0.02, 0.018, 0.022)  # [N m] per wheel, in place of N f
D = (0.5, 2.0, 0.02)  # [N s/m, N s/m, N m s/rad]


@pytest.fixture(scope="module")
def lossy_rec():
    return _recording(mecjax.RobotParams.paper(f=0.0, losses=Losses(tau_c=TAU_C, d=D)), "rigid")


def test_noise_free_recovers_the_losses(lossy_rec):
    init = {**_perturbed(mecjax.RobotParams.paper()), **{f"tau_c_{i}": 0.01 for i in range(1, 5)},
            "d_x": 0.3, "d_y": 3.0, "d_beta": 0.01}
    est = fit_output_error(lossy_rec, model="rigid", init=init, friction="coulomb", damping="body")
    truth = {**{f"tau_c_{i}": v for i, v in enumerate(TAU_C, 1)}, "d_x": D[0], "d_y": D[1], "d_beta": D[2],
             "m_pc": 3.6, "I_pc": float(mecjax.RobotParams.paper().I_pc), "I_k": 5e-4}
    for name, true in truth.items():
        pe = est.parameters[name]
        assert pe.identifiable, name
        assert pe.value == pytest.approx(true, rel=1e-6), name
        assert pe.ci95[0] <= true <= pe.ci95[1] or pe.value == pytest.approx(true, rel=1e-9), name
    P = mecjax.RobotParams.paper()
    assert est.parameters["f"].value == pytest.approx(np.mean(TAU_C) / float(P.N), rel=1e-6)  # the equivalent f
    assert "equivalent" in est.parameters["f"].note
    assert est.extra["converged"]
    # the start is recorded whole (the losses at their start values), and the fitted system, losses included,
    # reproduces its own noise-free log where the start does not (identification.adequacy judges both so)
    assert all(est.extra["init"][k] == pytest.approx(v, rel=1e-12) for k, v in init.items() if k != "f")
    from identification import adequacy

    (e0, e1), = adequacy.start_and_end_errors(est, lossy_rec)
    assert e1 < 1e-5 < e0


def test_a_loss_the_data_lack_stays_positive_and_is_not_claimed(lossy_rec):
    """No viscous friction in the data: b (log-parameterised) stays > 0, small, and is not called determined
    to better than its own size."""
    rec = _recording(mecjax.RobotParams.paper(f=0.0, losses=Losses(tau_c=0.018)), "rigid")  # shared, as fitted
    init = {**_perturbed(mecjax.RobotParams.paper()), "tau_c": 0.01, "b": 1e-4}
    est = fit_output_error(rec, model="rigid", init=init, friction="coulomb-viscous", shared_friction=True)
    b = est.parameters["b"]
    assert b.value > 0 and b.value < 1e-4  # [N m s/rad]: against N f / (10 rad/s) = 1.8e-3
    assert (not b.identifiable) or b.ci95[0] < 1e-6
    assert est.parameters["tau_c"].value == pytest.approx(0.018, rel=1e-4)
    assert est.parameters["m_pc"].value == pytest.approx(3.6, rel=1e-4)
    with pytest.raises(ValueError, match="contradict"):
        fit_output_error(lossy_rec, model="rigid", friction="coulomb", fixed={"f": 0.002})
