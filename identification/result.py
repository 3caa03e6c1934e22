"""The result type every estimator returns."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

# Physical parameters reported for every fit, in this order.
REPORTED = ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp")


@dataclasses.dataclass(frozen=True)
class ParameterEstimate:
    """One parameter's estimate.

    Attributes:
        value: the estimate (SI units), ``nan`` when not identifiable.
        stderr: its standard error (``nan`` when not available).
        ci95: the 95 % interval ``(low, high)``.
        identifiable: whether the data determine it on its own (``False`` when
            it enters only in a combination, e.g. ``m_p`` and ``m_k`` through
            ``m_pc = m_p + 4 m_k``); ``True`` for a value the user fixed.
        fixed: whether the user fixed it to a known value.
        note: a short explanation (the combination it enters, or why not).
        bound_active: whether the estimate sits on its physical bound (``m_pc``,
            ``I_pc`` at a tiny positive floor; ``I_k``, ``f`` and the friction
            family at 0): the data alone would have put it beyond. Its interval
            is then the unconstrained one cut to the feasible side
            (see :mod:`identification.least_squares`).
    """

    value: float
    stderr: float
    ci95: tuple[float, float]
    identifiable: bool
    fixed: bool = False
    note: str = ""
    bound_active: bool = False

    def to_json(self) -> dict:
        """A JSON-ready ``dict`` (``value, stderr, ci95, identifiable, fixed, note, bound_active``); non-finite numbers become ``None``."""
        def num(x):
            x = float(x)
            return x if np.isfinite(x) else None

        return {
            "value": num(self.value),
            "stderr": num(self.stderr),
            "ci95": [num(self.ci95[0]), num(self.ci95[1])],
            "identifiable": bool(self.identifiable),
            "fixed": bool(self.fixed),
            "note": self.note,
            "bound_active": bool(self.bound_active),
        }


@dataclasses.dataclass(frozen=True)
class Estimate:
    """What an estimator returns.

    Attributes:
        model: ``"rigid"`` or ``"paper"``.
        method: ``"ls"`` or ``"output-error"``.
        base_names: names of the base parameters (the combinations the
            model's equations are linear in, see ``base_parameters``).
        base_values: (p,) their estimates.
        base_cov: (p, p) their covariance (Gauss-Newton / Fisher information).
        parameters: physical name -> :class:`ParameterEstimate`, at least the
            names in :data:`REPORTED`.
        rank: numerical rank of the regressor / sensitivity matrix.
        condition_number: its condition number.
        fit: residual statistics on the fitted data (RMS and relative).
        trace: optimisation trace (iteration -> cost), empty for least squares.
        warnings: human-readable warnings (ill-conditioning, non-convergence).
        extra: estimator-specific details.
    """

    model: str
    method: str
    base_names: tuple[str, ...]
    base_values: np.ndarray
    base_cov: np.ndarray
    parameters: dict[str, ParameterEstimate]
    rank: int
    condition_number: float
    fit: dict = dataclasses.field(default_factory=dict)
    trace: list = dataclasses.field(default_factory=list)
    warnings: list = dataclasses.field(default_factory=list)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def base_stderr(self) -> np.ndarray:
        """(p,) standard errors of the base parameters."""
        return np.sqrt(np.clip(np.diag(self.base_cov), 0.0, np.inf))
