"""Output-error (simulation-error) identification.

The model is simulated from the recorded wheel torques (zero-order hold, what
a log records: ``tau_k`` acts over ``[t_k, t_k+1)``) with
:func:`mecjax.rollout`, and its parameters are chosen to minimise the
weighted mismatch between the simulated and the recorded motion (wheel angles
``phi``, wheel speeds ``phi_dot`` and/or the pose ``x, y, beta``, whichever
the recording has), each channel divided by its noise standard deviation
``sigma`` (the caller's ``weights``, else the recording's ``meta["noise"]``,
else the data's own level, :mod:`identification.noise_level`, which needs no
model, else a default)::

    cost(theta, s) = 1/2 sum_k |(y_k - y_model(t_k; theta, s)) / sigma|^2
                   + 1/2 sum_j |(x_end,j - s_j+1) / sigma_c|^2

The free quantities are parameterised by the logarithms of the free linear
coordinates ``m_pc, I_pc, I_k, m_pc f`` (all four with nothing fixed), so
every iterate is physical by construction: ``m_pc, I_pc, I_k, f > 0``.

Undetermined directions are held, not wandered along. At the start the
information of the log-parameters (initial states marginalised) is
eigen-decomposed; a direction is held at its start value (least squares by
default) when it is structural (the paper model's ``I_k`` at fixed ``m_e, I_e,
m_pc f`` without counter-spinning wheels, :data:`COUNTER_SPIN_MIN`), has
(numerically) no information (eigenvalue below :data:`INFO_RTOL` of the
largest), or a standard deviation above :data:`REL_SD_MAX` (its 95 % interval
wider than the value) at the start's variance factor. If the optimum's
covariance finds a further such direction, it is held too and the fit redone
from the start. Levenberg-Marquardt moves only in the other directions; the
report names what is determined.

Covariance: with at least 10 segments (``identification.uncertainty.MIN_CLUSTERS``)
the cluster-robust sandwich over the segments, at least as large as the
model-based one (:func:`.covariance._covariance`); ``fit["variance_factor"]`` (``2 cost /
dof``, about 1 when the model explains the data to the given noise levels)
and ``fit["groups"]`` per motion group; above 4
(:data:`identification.uncertainty.VARIANCE_FACTOR_WARN`) a warning. With the
noise levels from the sensors (stated, or measured from the data without the
model) it compares the model's residuals with the sensors' noise; ``fit["noise"]``
says where each group's level came from. The dynamics of
both models depend on the masses and inertias only through
``m_pc = m_p + 4 m_k`` and ``I_pc = I_pzp + 4 I_kzp`` (3.7)-(3.8), so those are
what can be estimated.

Multiple shooting: a recording can be split into ``segments``, each simulated
from its own initial state ``s_j`` (estimated, initialised from the data),
with continuity penalties (second sum, ``sigma_c`` small) between the end of
one segment and the start of the next. Short segments keep the sensitivities
of long logs bounded and the residuals of errors-in-the-torques short-lived.

The default optimiser is Levenberg-Marquardt on the residual Jacobian, which
forward mode (``jax.jvp`` pushed along the few parameter directions, vmapped
over segments) gives at the cost of a few rollouts (the columns of the
initial wheel angles and position need none: the motion depends on them
additively); the normal equations are
assembled from per-segment blocks, so memory grows with the segment length,
not with the number of parameters times samples. ``method="lbfgs"`` or
``"adam"`` uses optax on the same cost with reverse-mode gradients
(preconditioned by the Gauss-Newton diagonal); see the benchmark in
``docs/identification_study.md`` for why LM is the default.

Uncertainty at the optimum comes from the Gauss-Newton information
``J^T J`` (the residuals are already divided by the noise levels, so this is
the Fisher information): the Cramer-Rao bound at the given noise levels is
its inverse; the reported covariance scales it by the a-posteriori variance
factor ``2 cost / (n - p)``.

The package, one job per module:

* :mod:`.options`: :class:`OutputErrorOptions`, the fit's settings (typed, frozen).
* :mod:`.parameterisation`: log coordinates, start values, held directions.
* :mod:`.states`: the native state vector of a segment and the output channels.
* :mod:`.data`: checks of a recording, noise levels, initial states, segments.
* :mod:`.inputs`: the actuators in the loop (current, duty), the input delay, the sub-steps.
* :mod:`.simulate`: the segments' simulated outputs and residuals, :func:`simulate_outputs`.
* :mod:`.jacobian`: compiled per-segment residuals and normal-equation blocks (forward mode).
* :mod:`.normal_equations`: the normal equations over all recordings and segments.
* :mod:`.optimiser`: Levenberg-Marquardt, optax's L-BFGS and Adam.
* :mod:`.covariance`: covariance at the optimum and per-group residual statistics.
* :mod:`.fit`: :func:`fit_output_error` and the estimate it returns.
"""

from .data import (AUTO_SEGMENT_S, CONTINUITY_REL, GEOMETRY, NOISE_AUTO, UNIFORM_RTOL,  # noqa: F401 (_prepare,
                   _prepare, parse_noise)  # _blocks, _segment: the tests)
from .fit import fit_output_error
from .jacobian import _blocks
from .options import METHODS, OutputErrorOptions
from .parameterisation import COUNTER_SPIN_MIN, INFO_RTOL, PHYSICAL, REL_SD_MAX
from .simulate import _segment, simulate_outputs

__all__ = ["fit_output_error", "simulate_outputs", "parse_noise", "OutputErrorOptions", "PHYSICAL", "METHODS",
           "GEOMETRY", "AUTO_SEGMENT_S", "CONTINUITY_REL", "COUNTER_SPIN_MIN", "REL_SD_MAX", "INFO_RTOL", "NOISE_AUTO",
           "UNIFORM_RTOL"]
