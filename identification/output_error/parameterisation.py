"""The fit's parameterisation: log coordinates, start values and held directions.

The free quantities are the logarithms ``z`` of the free linear coordinates
``q = [m_pc, I_pc, I_k, m_pc f]`` (:func:`_coordinates`, ``q = M exp(z) + c``
with the fixed values in ``c``), so every iterate is physical by
construction: ``m_pc, I_pc, I_k, f > 0``. Directions of ``z`` that the data or
the model's structure do not determine are held at their start values
(:func:`_structural_holds`, :func:`_weak_directions`,
:func:`_imprecise_directions`); :class:`Coordinates` carries the map and the
directions the optimiser may move in.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.params import RobotParams

from ..lumped import LumpedParams
from ..result import Estimate

# The physical quantities the models depend on (besides the known geometry).
PHYSICAL = ("m_pc", "I_pc", "I_k", "f")


# Paper model: below this counter-spin fraction of the wheel speeds its I_k is held (see _structural_holds).
COUNTER_SPIN_MIN = 0.05


# A direction of the log-parameters whose standard deviation exceeds this is not determined: its 95 %
# interval (+-1.96 sd, relative) is wider than the value itself (2 x 1.96 x sd > 1).
REL_SD_MAX = 1.0 / (2.0 * 1.959964)


# Numerical rank of the information of the log-parameters: eigenvalues below this times the largest.
INFO_RTOL = 1e-14


# Rough start when no init is given: the paper's robot, then least squares if it is available.
_GENERIC = {"m_pc": 3.6, "I_pc": 0.0734, "I_k": 5e-4, "f": 2e-3}


@dataclasses.dataclass(frozen=True, eq=False)
class Coordinates:
    """The fit's free coordinates (immutable; a changed hold is a new object, ``dataclasses.replace``).

    Attributes:
        names: the free coordinates' names, e.g. ``("log m_pc", "log I_pc", "log I_k", "log m_pc f")``.
        M: (4, p) and
        c: (4,) the map ``q = M exp(z) + c`` to the linear coordinates ``q = [m_pc, I_pc, I_k, m_pc f]``
            [kg, kg m^2, kg m^2, kg].
        free_dirs: (p, r) orthonormal directions of ``z`` the optimiser moves in (the others are held
            at their start values); ``None``: all.
    """

    names: tuple
    M: np.ndarray
    c: np.ndarray
    free_dirs: np.ndarray | None = None

    @property
    def p(self) -> int:
        """The number of free coordinates."""
        return len(self.names)

    @functools.cached_property
    def lin(self) -> tuple:
        """``(M, c)`` as JAX arrays, the compiled functions' argument."""
        return jnp.asarray(self.M), jnp.asarray(self.c)

def _robot(geometry, q) -> RobotParams:
    """A :class:`RobotParams` with the given ``geometry`` (5,) ``[R, r, s_x, s_y, g]``
    and linear coordinates ``q`` (4,) ``[m_pc, I_pc, I_k, m_pc f]``
    (:class:`identification.lumped.LumpedParams`, nominal split of ``m_pc``, ``I_pc``:
    neither model depends on it)."""
    return LumpedParams.from_linear(q, geometry).to_robot()


def _linear(z, lin):
    """Linear coordinates ``q = M exp(z) + c`` (4,) of the log-coordinates ``z``."""
    M, c = lin
    return M @ jnp.exp(z) + c


_linear_jit = jax.jit(_linear)  # for the estimate's reporting: one compilation, not one per primitive


def _coordinates(model, fixed, start, geometry):
    """The fit's free coordinates ``z`` and the map ``q = M exp(z) + c`` to the
    linear coordinates ``q = [m_pc, I_pc, I_k, m_pc f]``.

    ``z`` are the logarithms of the free linear coordinates (all four with
    nothing fixed), so every iterate has ``m_pc, I_pc, I_k, f > 0``: the
    physical parameters are feasible by construction (and the mass matrices
    positive definite, the friction dissipative).

    Returns:
        ``(names, M (4, k), c (4,), z0 (k,))``.
    """
    from .. import base_parameters as bp

    q0 = np.array([start["m_pc"], start["I_pc"], start["I_k"], start["m_pc"] * start["f"]], dtype=np.float64)
    sub = bp.substitution(fixed)
    z = sub.free_from_linear(q0)
    if np.any(z <= 0):
        raise ValueError(f"init: the free coordinates {sub.free} must be positive, got {z}")
    return tuple(f"log {n}" for n in sub.free), np.asarray(sub.S, float), np.asarray(sub.c, float), np.log(z)


def _physical_values(init, what) -> dict:
    if init is None:
        return {}
    if isinstance(init, RobotParams):
        return {"m_pc": float(init.m_pc), "I_pc": float(init.I_pc), "I_k": float(init.I_k), "f": float(init.f)}
    if isinstance(init, Estimate):
        return {k: float(init.parameters[k].value) for k in PHYSICAL if np.isfinite(init.parameters[k].value)}
    if not isinstance(init, dict):
        raise ValueError(f"{what} must be a dict of {PHYSICAL}, a RobotParams or an Estimate, got {type(init).__name__}")
    out = dict(init)
    # a pair of individual masses/inertias determines the combination
    if "m_pc" not in out and "m_p" in out and "m_k" in out:
        out["m_pc"] = out["m_p"] + 4 * out["m_k"]
    if "I_pc" not in out and "I_pzp" in out and "I_kzp" in out:
        out["I_pc"] = out["I_pzp"] + 4 * out["I_kzp"]
    for k in ("m_p", "m_k", "I_pzp", "I_kzp"):
        out.pop(k, None)
    unknown = set(out) - set(PHYSICAL)
    if unknown:
        raise ValueError(f"{what}: unknown parameter(s) {sorted(unknown)}; expected some of {PHYSICAL}")
    for k, v in out.items():
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{what}[{k!r}] must be positive and finite (log-parameterised), got {v!r}")
    return {k: float(v) for k, v in out.items()}


def _default_init(recordings, model, fixed):
    """Start values: least squares (fast, and close for any reasonable excitation)
    where it determines a positive value, else the paper's robot."""
    start, source = dict(_GENERIC), "generic (paper's robot)"
    try:
        from ..least_squares import fit_least_squares

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = fit_least_squares(recordings, model=model, fixed=fixed or None)
        used = []
        for k in PHYSICAL:
            v = est.parameters[k].value
            if np.isfinite(v) and v > 0:
                start[k] = float(v)
                used.append(k)
        if used:
            source = f"least squares ({', '.join(used)})"
    except (ImportError, ValueError, np.linalg.LinAlgError):  # LS needs e.g. enough samples to filter
        pass
    return start, source


def _counter_spin(rec) -> float:
    """rms of the wheels' counter-spin ``n . phi_dot / 2`` relative to rms ``|phi_dot|`` (0 without wheel data)."""
    w = rec.phi_dot
    if w is None and rec.phi is not None:
        w = np.diff(rec.phi, axis=0)
    if w is None:
        return 0.0
    w = np.asarray(w, dtype=np.float64)
    den = float(np.sum(w**2))
    return math.sqrt(float(np.sum((w @ np.array([1.0, 1.0, -1.0, -1.0]) / 2.0) ** 2)) / den) if den > 0 else 0.0


def _structural_holds(model, recs_in, M, c, z0, geometry):
    """(p, h) directions of the log-parameters the model's structure leaves undetermined, and notes.

    The paper model's ``I_k`` enters on its own only through counter-spinning
    wheels (``n^T phi_ddot``), which no-slip motion lacks: with a counter-spin
    below :data:`COUNTER_SPIN_MIN` of the wheel speeds, the direction that
    moves ``I_k`` at fixed ``m_e``, ``I_e`` and ``m_pc f`` is held.
    """
    from .. import base_parameters as bp

    p = z0.shape[0]
    if model != "paper":
        return np.zeros((p, 0)), []
    spin = math.sqrt(np.mean([_counter_spin(r) ** 2 for r in recs_in]))
    if spin >= COUNTER_SPIN_MIN:
        return np.zeros((p, 0)), []
    T = bp.PAPER.transform(geometry)
    dq = np.linalg.solve(T, np.eye(4)[bp.PAPER.names.index("I_k")])  # q-direction of I_k at fixed m_e, I_e, m_pc f
    # in the free coordinates q = M exp(z) + c: dq = M diag(exp z) dz
    Jz = M * np.exp(z0)[None, :]
    dz, *_ = np.linalg.lstsq(Jz, dq, rcond=None)
    if np.linalg.norm(Jz @ dz - dq) > 1e-9 * np.linalg.norm(dq):  # a fixed value already separates them
        return np.zeros((p, 0)), []
    note = (f"paper model: the wheels do not counter-spin in this data ({spin:.2%} of the wheel speeds, below "
            f"{COUNTER_SPIN_MIN:.0%}), so m_pc, I_pc and I_k are determined only through m_e = m_pc + 4 I_k/rho^2 and "
            "I_e = I_pc + 4 I_k L^2/rho^2 (and f only through m_pc f); I_k is held at its start value")
    return (dz / np.linalg.norm(dz))[:, None], [note]


def _complement(held, p):
    """Orthonormal (p, p - h) basis of the directions not in ``held`` (p, h)."""
    if held.shape[1] == 0:
        return np.eye(p)
    u, sv, _ = np.linalg.svd(held, full_matrices=True)
    r = int(np.sum(sv > 1e-10))
    return u[:, r:]


def _marginal_information(A, p):
    """Information of the first ``p`` variables with the others (initial states)
    marginalised out: the Schur complement ``A_tt - A_ts A_ss^+ A_st``."""
    if A.shape[0] == p:
        return A
    Att, Ats, Ass = A[:p, :p], A[:p, p:], A[p:, p:]
    d = np.sqrt(np.maximum(np.diag(Ass), np.finfo(float).tiny))
    Ass_s = Ass / d[:, None] / d[None, :]
    sol = np.linalg.lstsq(Ass_s, (Ats / d[None, :]).T, rcond=1e-13)[0] / d[:, None]
    F = Att - Ats @ sol
    return 0.5 * (F + F.T)


def _weak_directions(ev, p, s2, structural):
    """Directions of the log-parameters (p, h) held at the start: ``structural`` and, of the rest, those
    with (nearly) no information or a standard deviation above :data:`REL_SD_MAX` at the variance factor ``s2``."""
    F = _marginal_information(ev.A, p)
    E = _complement(structural, p)
    Fr = E.T @ F @ E
    e, V = np.linalg.eigh(0.5 * (Fr + Fr.T))
    emax = max(float(e.max()) if e.size else 0.0, 1e-300)
    weak = (e <= INFO_RTOL * emax) | (np.sqrt(max(s2, 1e-300) / np.maximum(e, 1e-300)) > REL_SD_MAX)
    return np.concatenate([structural, E @ V[:, weak]], axis=1)


def _imprecise_directions(cov_log, free_dirs):
    """Directions within ``free_dirs`` along which ``cov_log`` has a standard deviation above :data:`REL_SD_MAX`."""
    C = free_dirs.T @ cov_log @ free_dirs
    e, V = np.linalg.eigh(0.5 * (C + C.T))
    return free_dirs @ V[:, e > REL_SD_MAX**2]
