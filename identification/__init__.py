"""identification: estimate a mecanum robot's masses, inertias and rolling friction
from recorded wheel torques and motion, on top of the mecjax models.

Importing this package does not change JAX's configuration; the estimators
compute in float64, so call ``jax.config.update("jax_enable_x64", True)``
first (the ``mecjax identify`` command does).
"""

from .result import Estimate, ParameterEstimate

__all__ = ["Estimate", "ParameterEstimate"]
