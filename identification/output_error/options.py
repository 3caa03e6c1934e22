"""The settings of one output-error fit: :class:`OutputErrorOptions`.

:func:`identification.output_error.fit_output_error` builds one from its
keyword arguments (those are the public contract); the modules of the fit
read it instead of a dict.
"""

from __future__ import annotations

import dataclasses

from mecjax.fixed_step import HOLDS

__all__ = ["OutputErrorOptions", "METHODS"]

METHODS = ("lm", "lbfgs", "adam")


@dataclasses.dataclass(frozen=True)
class OutputErrorOptions:
    """Settings of one output-error fit (immutable; see :func:`~identification.output_error.fit_output_error`).

    Attributes:
        model: ``"rigid"`` or ``"paper"``, the simulated model.
        optimizer: ``"lm"`` (Levenberg-Marquardt), ``"lbfgs"`` or ``"adam"`` (optax), one of :data:`METHODS`.
        integrator: the rollout's integration method (:func:`mecjax.rollout`'s ``method``), e.g. ``"rk4"``.
        sign: the friction sign function of :func:`mecjax.rollout` (``"smooth"`` (4.2) or ``"exact"``).
        slope: slope of the smooth sign at zero wheel speed [s/rad].
        hold: how the torque samples act between samples, resolved: ``"zoh"`` or ``"linear"``.
        max_iter: iteration limit of the optimiser (positive integer).
        ftol: stop when the relative cost decrease of an iteration is below this [-].
        xtol: LM: stop when the largest log-parameter step is below this [-] (relative change of the
            parameter, since the coordinates are logarithms).
        learning_rate: Adam's step size in the Jacobi-scaled variables [-].
        progress: print one line per iteration to stderr.
    """

    model: str = "rigid"
    optimizer: str = "lm"
    integrator: str = "rk4"
    sign: str = "smooth"
    slope: float = 10.0
    hold: str = "zoh"
    max_iter: int = 100
    ftol: float = 1e-12
    xtol: float = 1e-10
    learning_rate: float = 1e-2
    progress: bool = False

    def __post_init__(self):
        if self.optimizer not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.optimizer!r}")
        if self.hold not in HOLDS:
            raise ValueError(f"hold must be one of {HOLDS} once resolved, got {self.hold!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")

    def static(self) -> dict:
        """The compiled functions' static arguments: ``model``, ``method`` (the integrator), ``sign``, ``hold``."""
        return dict(model=self.model, method=self.integrator, sign=self.sign, hold=self.hold)
