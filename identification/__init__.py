"""identification: estimate a mecanum robot's masses, inertias and rolling friction
from recorded wheel torques and motion, on top of the mecjax models.

* :mod:`~identification.lumped`: the lumped parameters and the one mapping to/from ``RobotParams``.
* :mod:`~identification.adequacy`: model-error checks (least squares against output error).
* :mod:`~identification.base_parameters`: the combinations each model is linear in,
  fixing known values, the map back to physical parameters.
* :mod:`~identification.differentiation`: wheel speeds/accelerations by zero-phase filtering.
* :mod:`~identification.regressor`: the inverse-dynamics regressor.
* :mod:`~identification.least_squares`: IDIM-LS (ordinary / weighted, batched).
* :mod:`~identification.output_error`: simulation-error fitting.
* :mod:`~identification.uncertainty`: covariance, Cramer-Rao bound, conditioning.
* :mod:`~identification.noise_level`: model-free noise levels of recorded signals.
* :mod:`~identification.identifiability`: what the data determine.
* :mod:`~identification.validation`: prediction of held-out recordings.
* :mod:`~identification.report`: tables, ``result.json`` and figures.

Importing this package does not change JAX's configuration; the estimators
compute in float64, so call ``jax.config.update("jax_enable_x64", True)``
first (the ``mecjax identify`` command does).
"""

from . import (actuation, adequacy, base_parameters, differentiation, identifiability, least_squares, lumped,
               regressor, uncertainty, validation)
from .base_parameters import PAPER, RIGID, BaseParameters, parse_fixed, resolve_fixed
from .differentiation import FilterSpec
from .least_squares import fit_least_squares
from .lumped import LumpedParams
from .result import REPORTED, Estimate, ParameterEstimate
from .validation import validate

__all__ = [
    "Estimate",
    "ParameterEstimate",
    "LumpedParams",
    "REPORTED",
    "BaseParameters",
    "RIGID",
    "PAPER",
    "FilterSpec",
    "fit_least_squares",
    "fit_output_error",
    "validate",
    "parse_fixed",
    "resolve_fixed",
    "actuation",
    "adequacy",
    "base_parameters",
    "lumped",
    "differentiation",
    "identifiability",
    "least_squares",
    "regressor",
    "uncertainty",
    "validation",
]


def fit_output_error(*args, **kwargs):
    """Output-error fit: :func:`identification.output_error.fit_output_error` (imported on first use)."""
    from .output_error import fit_output_error as _fit

    return _fit(*args, **kwargs)
