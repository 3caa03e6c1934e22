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

from mecjax.losses import Losses
from mecjax.params import RobotParams, with_losses

from .. import plausible
from ..lumped import LumpedParams
from ..result import Estimate
from ..uncertainty import quantile

# The physical quantities the models depend on (besides the known geometry).
PHYSICAL = ("m_pc", "I_pc", "I_k", "f")


# Paper model: below this counter-spin fraction of the wheel speeds its I_k is held (see _structural_holds).
COUNTER_SPIN_MIN = 0.05


# A direction of the log-parameters whose standard deviation exceeds this is not determined: its 95 %
# interval (+-1.96 sd, relative) is wider than the value itself (2 x 1.96 x sd > 1).
REL_SD_MAX = 1.0 / (2.0 * quantile(0.95))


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
            [kg, kg m^2, kg m^2, kg]; with the friction family or the body damping (15, p) and (15,):
            ``q`` then continues with the losses ``tau_c`` (4,), ``b`` (4,), ``d`` (3,) of the simulated
            robot (:mod:`mecjax.losses`), and its ``m_pc f`` is 0 when the Coulomb moments replace ``N f``.
        free_dirs: (p, r) orthonormal directions of ``z`` the optimiser moves in (the others are held
            at their start values); ``None``: all.
        report: ``(M_r (4, p), c_r (4,))``, the map to the reported ``[m_pc, I_pc, I_k, m_pc f]`` when it
            differs from ``(M, c)`` (with losses); ``None``: ``(M, c)``.
        extras: ``(name, column)`` of the free coordinates that are the log of a loss coefficient
            (``tau_c_1``, ``b``, ``d_y``...).
    """

    names: tuple
    M: np.ndarray
    c: np.ndarray
    free_dirs: np.ndarray | None = None
    report: tuple | None = None
    extras: tuple = ()

    @property
    def p(self) -> int:
        """The number of free coordinates."""
        return len(self.names)

    @functools.cached_property
    def lin(self) -> tuple:
        """``(M, c)`` as JAX arrays, the compiled functions' argument."""
        return jnp.asarray(self.M), jnp.asarray(self.c)

    @functools.cached_property
    def report_lin(self) -> tuple:
        """``(M_r, c_r)`` (4, p), (4,): the map to ``q = [m_pc, I_pc, I_k, m_pc f]`` for the report
        (with the friction family ``m_pc f`` of the equivalent rolling law ``N f = mean(tau_c)``);
        ``lin`` itself without the losses."""
        if self.report is None:
            return self.lin
        return jnp.asarray(self.report[0]), jnp.asarray(self.report[1])


def _robot(geometry, q) -> RobotParams:
    """A :class:`RobotParams` with the given ``geometry`` (6,) ``[R, r, s_x, s_y, g, lateral_gain]``
    and linear coordinates ``q`` (4,) ``[m_pc, I_pc, I_k, m_pc f]``
    (:class:`identification.lumped.LumpedParams`, nominal split of ``m_pc``, ``I_pc``:
    neither model depends on it); a (15,) ``q`` continues with the losses
    ``tau_c`` (4,), ``b`` (4,), ``d`` (3,) (:class:`mecjax.losses.Losses`)."""
    params = LumpedParams.from_linear(q[:4], geometry).to_robot()
    if q.shape[0] == 4:
        return params
    return with_losses(params, Losses(tau_c=q[4:8], b=q[8:12], d=q[12:15]))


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


# Rows of the losses in the simulated robot's q (15,): tau_c (4), b (4), d (3) after [m_pc, I_pc, I_k, m_pc f].
_LOSS_ROWS = {"tau_c": 4, "b": 8, "d": 12}


def loss_names(friction: str, shared: bool, damping: str) -> tuple:
    """Names of the loss coefficients fitted with ``friction``, ``shared`` and ``damping`` (as least squares')."""
    from .. import regressor

    return regressor.friction_names(friction, shared) + regressor.damping_names(damping)


def _loss_rows(name: str) -> list:
    """Rows of the 15-vector that the coefficient ``name`` sets (``tau_c`` shared: all four wheels')."""
    if name.startswith("d_"):
        return [_LOSS_ROWS["d"] + ("d_x", "d_y", "d_beta").index(name)]
    kind, _, wheel = name.rpartition("_") if name[-1].isdigit() else (name, "", "")
    base = _LOSS_ROWS[kind]
    return [base + int(wheel) - 1] if wheel else list(range(base, base + 4))


def _with_losses(names, M, c, z0, extras_start: dict, coulomb: bool, g: float):
    """The coordinates of :func:`_coordinates` extended by the logs of the loss coefficients.

    Returns:
        ``(names, M (15, p), c (15,), z0 (p,), (M_r (4, p), c_r (4,)), extras)``: with ``coulomb``
        the rolling coordinate ``log m_pc f`` is dropped (the simulated robot's ``f`` is 0) and the
        report's ``m_pc f`` is the equivalent ``4 mean(tau_c) / g = sum(tau_c) / g`` (the shared
        ``tau_c`` counted for each wheel).
    """
    names, M, z0 = list(names), np.asarray(M, float), np.asarray(z0, float)
    if coulomb and "log m_pc_f" in names:
        j = names.index("log m_pc_f")
        names.pop(j)
        M = np.delete(M, j, axis=1)
        z0 = np.delete(z0, j)
    k, e = M.shape[1], len(extras_start)
    M15 = np.zeros((15, k + e))
    M15[:4, :k] = M
    c15 = np.zeros(15)
    c15[:4] = c
    if coulomb:
        M15[3] = 0.0
        c15[3] = 0.0
    extras = []
    for i, (name, v) in enumerate(extras_start.items()):
        M15[_loss_rows(name), k + i] = 1.0
        extras.append((name, k + i))
        names.append(f"log {name}")
    R = np.zeros((4, 15))
    R[:3, :3] = np.eye(3)
    if coulomb:
        R[3, 4:8] = 1.0 / g
    else:
        R[3, 3] = 1.0
    z = np.concatenate([z0, np.log(np.asarray(list(extras_start.values()), float))])
    return tuple(names), M15, c15, z, (R @ M15, R @ c15), tuple(extras)


def given_value(source, name):
    """The value of ``name`` that a start ``source`` gives (an :class:`Estimate`'s parameter or a dict's
    entry), or ``None``."""
    if isinstance(source, Estimate) and name in source.parameters:
        return source.parameters[name].value
    if isinstance(source, dict):
        return source.get(name)
    return None


def _extra_start(init, names, start, geometry) -> dict:
    """Start values of the loss coefficients ``names``: from ``init`` (an :class:`Estimate` or a dict)
    where it gives a positive value, else a small floor (1 % of a typical size: ``N f`` for ``tau_c``,
    ``N f / (10 rad/s)`` for ``b``, ``m_pc / 1 s`` and ``I_pc / 1 s`` for ``d``), which the fit moves
    from or, where the data do not determine it, holds."""
    Nf = start["m_pc"] * geometry["g"] / 4.0 * start["f"]
    floor = {"tau_c": Nf, "b": Nf / 10.0, "d_x": start["m_pc"], "d_y": start["m_pc"], "d_beta": start["I_pc"]}
    out = {}
    for n in names:
        v = given_value(init, n)
        key = n if n.startswith("d_") else ("b" if n.startswith("b") else "tau_c")
        small = 1e-2 * floor[key]
        out[n] = float(v) if v is not None and np.isfinite(v) and v > small else small
    return out


def _physical_values(init, what) -> dict:
    if init is None:
        return {}
    if isinstance(init, RobotParams):
        return {"m_pc": float(init.m_pc), "I_pc": float(init.I_pc), "I_k": float(init.I_k), "f": float(init.f)}
    if isinstance(init, Estimate):
        # a value on (or beyond) its bound, e.g. least squares' I_k = 0 or m_pc = 1e-9, is no start for a
        # log coordinate (the default start's value replaces it)
        return {k: float(init.parameters[k].value) for k in PHYSICAL if usable_start(init.parameters[k])}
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
    # loss coefficients (see _extra_start) and input parameters k_i, k_v, b_emf (see .inputs)
    # and the input delay (see .inputs.resolve_delay)
    for k in [k for k in out if k.startswith(("tau_c", "b", "d_")) or k in ("k_i", "k_v", "delay")]:
        out.pop(k)
    unknown = set(out) - set(PHYSICAL)
    if unknown:
        raise ValueError(f"{what}: unknown parameter(s) {sorted(unknown)}; expected some of {PHYSICAL}")
    for k, v in out.items():
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{what}[{k!r}] must be positive and finite (log-parameterised), got {v!r}")
    return {k: float(v) for k, v in out.items()}


def plausible_start(start, source_estimate, fixed, geometry) -> tuple[dict, str | None]:
    """``start`` with a least-squares ``I_pc`` that the data do not determine and that is implausible
    replaced by its geometry prior: the shared rule of :mod:`identification.plausible`
    (:func:`~identification.plausible.plausible_values`, the band ``I_PC_PLAUSIBLE`` times
    ``m (s_x^2 + s_y^2)``), applied with the start's ``m_pc`` as ``m`` where least squares determines it
    (identifiable and off its bound) or it is fixed, else least squares' determined effective mass
    ``m_e``, else not at all (:func:`~identification.plausible.mass_scale`).

    Least squares applies the same rule to what it reports (``extra["held_at_start"]``): where the start's
    ``I_pc`` is that reported prior, the value checked here is least squares' own estimate, so the start is
    the prior of the start's ``m_pc`` either way.

    Args:
        start: the start values ``m_pc, I_pc, I_k, f`` (SI).
        source_estimate: the least-squares :class:`~identification.result.Estimate` the start came from
            (``None``: a start the user gave, kept as it is).
        fixed: the fixed values (a fixed ``I_pc`` is kept).
        geometry: ``s_x, s_y`` [m].

    Returns:
        ``(start, note)``: ``note`` says what was replaced (``None`` when nothing was).
    """
    if source_estimate is None or "I_pc" in fixed:
        return start, None
    pe = source_estimate.parameters.get("I_pc")
    if pe is None or pe.identifiable:
        return start, None
    value = start["I_pc"]
    reported = (source_estimate.extra or {}).get("held_at_start", {}).get("I_pc")
    if reported and reported.get("source") == plausible.PRIOR_SOURCE and value == reported.get("start"):
        value = reported["estimate"]  # least squares reported its prior: check its own value
    masses, ident, at_bound, fixed_mass = plausible.masses_of(source_estimate)
    if "m_pc" in fixed:
        fixed_mass = fixed_mass | {"m_pc"}
    values, replaced = plausible.plausible_values({**masses, "m_pc": start["m_pc"], "I_pc": value},
                                                  {**ident, "I_pc": False}, geometry, fixed=fixed_mass,
                                                  at_bound=at_bound, who="least squares' value")
    if "I_pc" not in replaced:
        return {**start, "I_pc": value}, None
    return {**start, "I_pc": values["I_pc"]}, "I_pc start: " + replaced["I_pc"].note


def usable_start(pe) -> bool:
    """Whether a least-squares :class:`~identification.result.ParameterEstimate` can start output error:
    a finite, positive value that is not on its bound."""
    v = pe.value
    return bool(np.isfinite(v) and v > 0 and not getattr(pe, "bound_active", False))


def _default_init(recordings, model, fixed, losses=None):
    """Start values: least squares (fast, and close for any reasonable excitation)
    where it determines a positive value off its bound, else the paper's robot.

    A least-squares value on its bound (``bound_active``: e.g. ``m_pc`` at 1e-9 kg on a slow window
    that does not determine it) is where the constrained solver stopped, not an estimate: started
    there, output error would hold it there (its log-coordinate has no information to leave it).

    ``losses``: ``dict(friction=..., shared_friction=..., damping=...)`` to fit least squares with
    (then its estimate is returned too, for the loss coefficients' start), or ``None``.

    Returns:
        ``(start, source)``, or ``(start, source, estimate or None)`` with ``losses``.
    """
    start, source = dict(_GENERIC), "generic (paper's robot)"
    est = None
    try:
        from ..least_squares import fit_least_squares

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = fit_least_squares(recordings, model=model, fixed=fixed or None, **(losses or {}))
        used = []
        for k in PHYSICAL:
            if usable_start(est.parameters[k]):
                v = est.parameters[k].value
                start[k] = float(v)
                used.append(k)
        if used:
            source = f"least squares ({', '.join(used)})"
    except (ImportError, ValueError, np.linalg.LinAlgError):  # LS needs e.g. enough samples to filter
        est = None
    return (start, source) if losses is None else (start, source, est)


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
