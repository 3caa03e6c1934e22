r"""Base parameters: the parameter combinations each model's equations are linear in.

With the geometry ``R, r, s_x, s_y, g`` known (``rho = R + r``,
``L = s_x + s_y``), both models depend on the eight physical inertia and
friction parameters only through four *linear coordinates*

    q = [m_pc, I_pc, I_k, m_pc f],    m_pc = m_p + 4 m_k,  I_pc = I_pzp + 4 I_kzp,

so ``m_p, m_k`` enter only through ``m_pc`` and ``I_pzp, I_kzp`` only through
``I_pc``: always, in both models, for any data. Fix one of each pair to
separate the other (``m_k = (m_pc - m_p)/4``).

Rigid-body model (``mecjax.models.rigid``). With ``V = [v_x, v_y, beta_dot]``
and the friction moment ``N f sgn(phi_dot) = (m_pc f)(g/4) sgn(J V)``,

    J^T tau = diag(m_e, m_e, I_e) dV/dt + m_pc beta_dot [-v_y, v_x, 0]
              + (m_pc f)(g/4) J^T sgn(J V),

    m_e = m_pc + 4 I_k / rho^2,        I_e = I_pc + 4 I_k L^2 / rho^2,

which is linear in the base parameters ``theta = [m_e, m_pc, I_e, m_pc f]``.
The torques' null-space part ``n^T tau`` (``n = [1, 1, -1, -1]``,
``J^T n = 0``) does not enter, so only the three generalised forces carry
information. ``m_pc`` is told apart from ``I_k`` only through the Coriolis
term ``m_pc beta_dot [-v_y, v_x]``, i.e. only when the robot turns while it
translates; a straight-line or pure-rotation recording determines ``m_e``
but not ``m_pc`` and ``I_k`` separately. Back to physical values:

    m_pc = theta_2,  I_k = (m_e - m_pc) rho^2 / 4,  I_pc = I_e - (m_e - m_pc) L^2,
    f = (m_pc f) / m_pc.

Paper's model (``mecjax.models.paper``). ``tau = M phi_ddot + N f sgn(phi_dot)``
with ``M = A P_A + B P_B + C I`` (3.27), ``A = m_pc rho^2/8``,
``B = I_pc rho^2/(16 L^2)``, ``C = I_k``. ``M`` leaves the range of ``J`` and
its complement ``n`` invariant (``M n = I_k n``), so with the orthogonal
projector ``P = J J_od`` it splits exactly into

    tau = J_od^T diag(m_e, m_e, I_e) J_od phi_ddot + I_k n (n^T phi_ddot)/4
          + (m_pc f)(g/4) sgn(phi_dot),

(using ``J^T M J = diag(m_e, m_e, I_e)``), linear in
``theta = [m_e, I_e, m_pc f, I_k]``. The paper's model has no Coriolis term,
so without counter-spinning wheels (``n^T phi_ddot = 0``: every no-slip
motion) the null-space equation ``n^T tau = (m_pc f)(g/4) n^T sgn(phi_dot)``
brings no new parameter and ``I_k`` (hence ``m_pc``, ``I_pc``) is not
determined; the numerical rank of each recording's regressor decides.

Fixed values. :func:`substitution` turns user-known values into an affine map
``q = S z + c`` from the free coordinates ``z``; a fixed ``f`` makes
``m_pc f = f m_pc``. Fixing the pair ``m_p, m_k`` fixes ``m_pc`` (likewise
``I_pzp, I_kzp``); fixing one of a pair separates the other.

:func:`physical_estimates` maps any estimator's free coordinates, their
covariance and the conditioning of its Jacobian to the reported physical and
base parameters (delta method, identifiability per parameter). The output
error estimator uses it with its own (e.g. log) coordinates.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from mecjax.models._common import body_mass_diagonal
from mecjax.params import RobotParams, check_model

from . import uncertainty
from .result import REPORTED, ParameterEstimate

# The linear coordinates both models are linear in (given the geometry).
LINEAR = ("m_pc", "I_pc", "I_k", "m_pc_f")
LINEAR_UNITS = {"m_pc": "kg", "I_pc": "kg m^2", "I_k": "kg m^2", "m_pc_f": "kg m"}
UNITS = {
    "m_pc": "kg",
    "I_pc": "kg m^2",
    "I_k": "kg m^2",
    "f": "m",
    "m_p": "kg",
    "m_k": "kg",
    "I_pzp": "kg m^2",
    "I_kzp": "kg m^2",
}
GEOMETRY = ("R", "r", "s_x", "s_y", "g", "lateral_gain")
FIXABLE = REPORTED


def check_geometry(geometry: Mapping) -> dict:
    """The known geometry as floats, or a ``ValueError`` naming the missing/bad key.

    Args:
        geometry: mapping with ``R, r, s_x, s_y`` [m] and ``g`` [m/s^2] (``g``
            defaults to 9.81 when absent), and optionally the rollers' lateral
            kinematic gain ``lateral_gain`` [-] or the roller count ``n_rollers``
            (:func:`mecjax.recording.lateral_gain_of`: the gain, else the
            tilted-roller formula of the count, else 1).

    Returns:
        dict with float ``R, r, s_x, s_y`` [m], ``g`` [m/s^2] and ``lateral_gain`` [-].
    """
    from mecjax.recording import lateral_gain_of

    if geometry is None:
        raise ValueError("the geometry (R, r, s_x, s_y, g) is required")
    out = {}
    for key in GEOMETRY:
        if key == "lateral_gain":
            g_y = lateral_gain_of(geometry)[0]
            if not np.isfinite(g_y) or g_y <= 0:
                raise ValueError(f"geometry lateral_gain must be a positive finite number, got {g_y!r}")
            out[key] = g_y
            continue
        if key not in geometry:
            if key == "g":
                out["g"] = 9.81
                continue
            raise ValueError(f"geometry is missing {key!r} (need R, r, s_x, s_y [m] and g [m/s^2])")
        v = float(geometry[key])
        if not np.isfinite(v) or v < 0 or (v == 0 and key != "r"):
            raise ValueError(f"geometry {key} must be a positive finite number, got {geometry[key]!r}")
        out[key] = v
    return out


def check_model_geometry(model: str, geometry: Mapping) -> None:
    """Refuse a lateral gain other than 1 for the paper's model (its kinematics are the ideal wheel's).

    Args:
        model: ``"rigid"`` or ``"paper"``.
        geometry: the geometry (:func:`check_geometry`'s keys, or a recording's).

    Raises:
        ValueError: for ``model="paper"`` with ``lateral_gain != 1`` (given, or from ``n_rollers``).
    """
    from mecjax.recording import lateral_gain_of

    g_y, source = lateral_gain_of(geometry)
    if model == "paper" and g_y != 1.0:
        raise ValueError(f"the geometry's lateral gain g_y = {g_y:.5g} ({source}) needs the rigid model: the paper's "
                         "model has the ideal wheel's kinematics (2.1)-(2.4) (fit model='rigid', or set the "
                         "geometry's lateral_gain to 1)")


@dataclasses.dataclass(frozen=True)
class BaseParameters:
    """A model's base parameters ``theta = T(geometry) q`` of the linear coordinates ``q``.

    Attributes:
        model: ``"rigid"`` or ``"paper"``.
        names: identifiers of the base parameters (``theta`` order).
        expressions: each as a formula of the physical parameters.
        units: each one's SI unit.
        enters: physical parameter -> the base parameters it enters.
    """

    model: str
    names: tuple
    expressions: tuple
    units: tuple
    enters: Mapping[str, tuple]

    @property
    def size(self) -> int:
        """Number of base parameters ``p``."""
        return len(self.names)

    def transform(self, geometry: Mapping) -> np.ndarray:
        """(p, 4) matrix ``T`` with ``theta = T q``, ``q = [m_pc, I_pc, I_k, m_pc f]``.

        Args:
            geometry: the known geometry, keys ``R, r, s_x, s_y`` [m] (see
                :func:`check_geometry`).

        Returns:
            (p, 4) float array: rows of ``m_e = m_pc + 4 I_k/rho^2``,
            ``I_e = I_pc + 4 I_k L^2/rho^2`` (entries [1/m^2] and [1]),
            ``m_pc``, ``m_pc f`` or ``I_k``, in the order of :attr:`names`;
            with a lateral gain ``g_y`` the lever is ``L_g = s_x/g_y + s_y``.
        """
        g = check_geometry(geometry)
        rho, L = g["R"] + g["r"], g["s_x"] / g["lateral_gain"] + g["s_y"]
        a, b = 4.0 / rho**2, 4.0 * L**2 / rho**2
        rows = {
            "m_e": [1.0, 0.0, a, 0.0],
            "m_pc": [1.0, 0.0, 0.0, 0.0],
            "I_e": [0.0, 1.0, b, 0.0],
            "m_pc_f": [0.0, 0.0, 0.0, 1.0],
            "I_k": [0.0, 0.0, 1.0, 0.0],
        }
        return np.array([rows[n] for n in self.names])

    def base_from_linear(self, q, geometry: Mapping):
        """``theta = T q`` (p,) (JAX-traceable in ``q``).

        Args:
            q: (4,) linear coordinates ``[m_pc, I_pc, I_k, m_pc f]``
                [kg, kg m^2, kg m^2, kg m].
            geometry: the known geometry, keys ``R, r, s_x, s_y`` [m] (see
                :func:`check_geometry`).

        Returns:
            (p,) base parameters in the order of :attr:`names` (SI units of
            :attr:`units`), dtype of ``q``.
        """
        return jnp.asarray(self.transform(geometry), dtype=jnp.result_type(q)) @ q

    def linear_from_base(self, theta, geometry: Mapping):
        """``q = T^-1 theta`` (4,): ``[m_pc, I_pc, I_k, m_pc f]`` (JAX-traceable).

        Args:
            theta: (p,) base parameters in the order of :attr:`names` (SI).
            geometry: the known geometry, keys ``R, r, s_x, s_y`` [m] (see
                :func:`check_geometry`).

        Returns:
            (4,) linear coordinates [kg, kg m^2, kg m^2, kg m], dtype of ``theta``.
        """
        t_inv = np.linalg.inv(self.transform(geometry))
        return jnp.asarray(t_inv, dtype=jnp.result_type(theta)) @ theta

    def base_from_physical(self, params: RobotParams):
        """The base parameters (p,) of a :class:`~mecjax.RobotParams` (differentiable).

        ``m_e`` and ``I_e`` come from the models' own body-space inertia
        (``J^T M J``, with the paper's ``M`` of eq. (3.27) for that model),
        so this is the identity the regressors are built on.

        Args:
            params: the robot parameters.

        Returns:
            (p,) base parameters in the order of :attr:`names` (SI units of
            :attr:`units`).
        """
        m_e, _, I_e = body_mass_diagonal(params)
        values = {"m_e": m_e, "m_pc": params.m_pc, "I_e": I_e, "m_pc_f": params.m_pc * params.f, "I_k": params.I_k}
        return jnp.stack([jnp.asarray(values[n]) for n in self.names])

    def physical_from_base(self, theta, geometry: Mapping, fixed: Mapping | None = None) -> dict:
        """Physical values (floats) from base parameters: name -> value for :data:`REPORTED`.

        ``m_p, m_k`` (``I_pzp, I_kzp``) are ``nan`` unless one of the pair is
        in ``fixed`` (then the other follows from ``m_pc``, resp. ``I_pc``).
        The values are the algebra only; whether the data determine them is
        :func:`physical_estimates`' business.

        Args:
            theta: (p,) base parameters (SI).
            geometry: the known geometry, keys ``R, r, s_x, s_y`` [m] (see
                :func:`check_geometry`).
            fixed: known values, names of :data:`FIXABLE` -> SI value.

        Returns:
            dict name -> float for :data:`REPORTED` (``m_pc`` [kg], ``I_pc``
            [kg m^2], ``I_k`` [kg m^2], ``f`` [m], ``m_p, m_k`` [kg],
            ``I_pzp, I_kzp`` [kg m^2]).
        """
        fixed = resolve_fixed(fixed or {})
        q = np.asarray(self.linear_from_base(np.asarray(theta, dtype=np.float64), geometry))
        return _physical_dict(q, fixed)

    def params_from_base(self, theta, geometry: Mapping, fixed: Mapping | None = None) -> RobotParams:
        """A :class:`~mecjax.RobotParams` that has these base parameters (for simulation).

        Both models depend on ``m_p, m_k`` only through ``m_pc`` and on
        ``I_pzp, I_kzp`` only through ``I_pc``; unless fixed, the split used
        is ``m_p = m_pc/2, m_k = m_pc/8`` and ``I_pzp = I_pc/2, I_kzp = I_pc/8``.
        Raises ``ValueError`` (from RobotParams) when a value is not physical.

        Args:
            theta: (p,) base parameters (SI).
            geometry: the known geometry, keys ``R, r, s_x, s_y`` [m] (see
                :func:`check_geometry`).
            fixed: known values, names of :data:`FIXABLE` -> SI value.

        Returns:
            :class:`~mecjax.RobotParams` with the given geometry.
        """
        phys = self.physical_from_base(theta, geometry, fixed)
        return params_from_physical(phys, geometry)


def _physical_dict(q, fixed: Mapping) -> dict:
    m_pc, I_pc, I_k, mf = (float(x) for x in q)
    out = {"m_pc": m_pc, "I_pc": I_pc, "I_k": I_k, "f": mf / m_pc if m_pc != 0 else math.nan}
    out.update(_split(m_pc, "m_p", "m_k", fixed))
    out.update(_split(I_pc, "I_pzp", "I_kzp", fixed))
    return out


def _split(total, a, b, fixed):
    if a in fixed:
        return {a: fixed[a], b: (total - fixed[a]) / 4.0}
    if b in fixed:
        return {a: total - 4.0 * fixed[b], b: fixed[b]}
    return {a: math.nan, b: math.nan}


def params_from_physical(phys: Mapping, geometry: Mapping) -> RobotParams:
    """RobotParams from ``m_pc, I_pc, I_k, f`` (and ``m_p``/``m_k``, ``I_pzp``/``I_kzp`` when
    known), with the nominal split of :meth:`BaseParameters.params_from_base` otherwise.

    Args:
        phys: physical values, at least ``m_pc`` [kg], ``I_pc`` [kg m^2],
            ``I_k`` [kg m^2] and ``f`` [m]; ``m_p, m_k`` [kg] and
            ``I_pzp, I_kzp`` [kg m^2] are used where both of a pair are
            present and finite (else the nominal split).
        geometry: ``R, r, s_x, s_y`` [m] and optionally ``g`` [m/s^2]
            (default 9.81).

    Returns:
        :class:`~mecjax.RobotParams` (validated on construction).
    """
    from .lumped import LumpedParams

    g = check_geometry(geometry)
    m_pc = float(phys["m_pc"])
    parts = {}
    for a, b in (("m_p", "m_k"), ("I_pzp", "I_kzp")):
        va, vb = float(phys.get(a, math.nan)), float(phys.get(b, math.nan))
        if np.isfinite(va) and np.isfinite(vb):
            parts.update({a: va, b: vb})
    q = [m_pc, float(phys["I_pc"]), float(phys["I_k"]), m_pc * float(phys["f"])]
    return LumpedParams.from_linear(q, g, parts).to_robot()


RIGID = BaseParameters(
    model="rigid",
    names=("m_e", "m_pc", "I_e", "m_pc_f"),
    expressions=("m_pc + 4 I_k/rho^2", "m_pc", "I_pc + 4 I_k L^2/rho^2", "m_pc f"),
    units=("kg", "kg", "kg m^2", "kg m"),
    enters={
        "m_pc": ("m_e", "m_pc", "m_pc_f"),
        "I_k": ("m_e", "I_e"),
        "I_pc": ("I_e",),
        "f": ("m_pc_f",),
        "m_p": ("m_e", "m_pc", "m_pc_f"),
        "m_k": ("m_e", "m_pc", "m_pc_f"),
        "I_pzp": ("I_e",),
        "I_kzp": ("I_e",),
    },
)

PAPER = BaseParameters(
    model="paper",
    names=("m_e", "I_e", "m_pc_f", "I_k"),
    expressions=("m_pc + 4 I_k/rho^2", "I_pc + 4 I_k L^2/rho^2", "m_pc f", "I_k"),
    units=("kg", "kg m^2", "kg m", "kg m^2"),
    enters={
        "m_pc": ("m_e", "m_pc_f"),
        "I_k": ("m_e", "I_e", "I_k"),
        "I_pc": ("I_e",),
        "f": ("m_pc_f",),
        "m_p": ("m_e", "m_pc_f"),
        "m_k": ("m_e", "m_pc_f"),
        "I_pzp": ("I_e",),
        "I_kzp": ("I_e",),
    },
)

_STRUCTURES = {"rigid": RIGID, "paper": PAPER}


def base_parameters(model: str) -> BaseParameters:
    """The :class:`BaseParameters` of ``model`` (``"rigid"`` or ``"paper"``).

    Args:
        model: ``"rigid"`` (``m_e, m_pc, I_e, m_pc f``) or ``"paper"``
            (``m_e, I_e, m_pc f, I_k``).

    Returns:
        :class:`BaseParameters`.
    """
    return _STRUCTURES[check_model(model)]


# ----------------------------------------------------------------------
# Fixed (known) values


def resolve_fixed(fixed: Mapping) -> dict:
    """Validate user-known values and add what they imply.

    Accepts the names of :data:`FIXABLE`. ``m_p`` and ``m_k`` together give
    ``m_pc = m_p + 4 m_k`` (``I_pzp, I_kzp`` give ``I_pc``); if ``m_pc`` is
    also given it must agree. Raises ``ValueError`` naming the parameter.

    Args:
        fixed: name -> known value (SI: masses [kg], inertias [kg m^2],
            ``f`` [m]); non-negative, and positive for ``m_pc, m_p, I_pc, I_pzp``.

    Returns:
        dict name -> float: the values given plus the totals they imply.
    """
    out = {}
    for name, value in dict(fixed).items():
        if name not in FIXABLE:
            raise ValueError(f"cannot fix {name!r}: fixable parameters are {', '.join(FIXABLE)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"fixed value of {name} must be a number, got {value!r}") from None
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"fixed value of {name} must be finite and non-negative, got {value!r}")
        if v == 0 and name in ("m_pc", "m_p", "I_pc", "I_pzp"):
            raise ValueError(f"fixed value of {name} must be positive, got {value!r}")
        out[name] = v
    for total, a, b in (("m_pc", "m_p", "m_k"), ("I_pc", "I_pzp", "I_kzp")):
        if a in out and b in out:
            implied = out[a] + 4.0 * out[b]
            if total in out and not math.isclose(out[total], implied, rel_tol=1e-9):
                raise ValueError(f"fixed {total}={out[total]} contradicts {a} + 4 {b} = {implied}")
            out[total] = implied
        if total in out:
            for part, other in ((a, b), (b, a)):
                if part in out and other not in out:
                    rest = out[total] - out[part] if part == a else out[total] - 4.0 * out[part]
                    if rest < 0:
                        raise ValueError(f"fixed {part}={out[part]} exceeds the fixed total {total}={out[total]}")
    return out


def parse_fixed(items) -> dict:
    """``["m_pc=3.6", "I_k=5e-4"]`` -> ``{"m_pc": 3.6, "I_k": 5e-4}`` (validated).

    Args:
        items: ``NAME=VALUE`` strings (the CLI's ``--fix``), SI values, or ``None``.

    Returns:
        dict name -> float of the given values (checked by :func:`resolve_fixed`;
        a name given twice is a ``ValueError``).
    """
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--fix expects NAME=VALUE, got {item!r}")
        if name in out:
            raise ValueError(f"--fix names {name} twice")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--fix {name}: {value!r} is not a number") from None
    resolve_fixed(out)
    return out


@dataclasses.dataclass(frozen=True)
class Substitution:
    """Affine map ``q = S z + c`` from the free coordinates ``z`` to ``q = [m_pc, I_pc, I_k, m_pc f]``.

    Attributes:
        free: names of the free coordinates (a subset of :data:`LINEAR`, in that order).
        S: (4, k).
        c: (4,).
        fixed: the resolved fixed values.
    """

    free: tuple
    S: np.ndarray
    c: np.ndarray
    fixed: dict

    def linear(self, z):
        """``q = S z + c`` (4,) (JAX-traceable).

        Args:
            z: (k,) free coordinates, in the order of :attr:`free`.

        Returns:
            (4,) ``q = [m_pc, I_pc, I_k, m_pc f]`` [kg, kg m^2, kg m^2, kg m].
        """
        dt = jnp.result_type(z)
        return jnp.asarray(self.S, dt) @ z + jnp.asarray(self.c, dt)

    def free_from_linear(self, q) -> np.ndarray:
        """The free coordinates of ``q`` (the entries named in :attr:`free`).

        Args:
            q: (4,) ``[m_pc, I_pc, I_k, m_pc f]``.

        Returns:
            (k,) float64 array of the free entries.
        """
        q = np.asarray(q, dtype=np.float64)
        return np.array([q[LINEAR.index(n)] for n in self.free])


def substitution(fixed: Mapping | None = None) -> Substitution:
    """The :class:`Substitution` for the given known values (see :func:`resolve_fixed`).

    Args:
        fixed: name -> known value (SI), or ``None``.

    Returns:
        :class:`Substitution` ``q = S z + c``.
    """
    fixed = resolve_fixed(fixed or {})
    known = {n: fixed[n] for n in ("m_pc", "I_pc", "I_k") if n in fixed}
    if "f" in fixed and "m_pc" in fixed:
        known["m_pc_f"] = fixed["f"] * fixed["m_pc"]
    free = tuple(n for n in LINEAR if n not in known and not (n == "m_pc_f" and "f" in fixed))
    S = np.zeros((4, len(free)))
    c = np.zeros(4)
    for i, n in enumerate(LINEAR):
        if n in known:
            c[i] = known[n]
        elif n in free:
            S[i, free.index(n)] = 1.0
    if "f" in fixed and "m_pc" not in fixed:  # m_pc f = f * m_pc, with m_pc free
        S[3, free.index("m_pc")] = fixed["f"]
    return Substitution(free, S, c, fixed)


# ----------------------------------------------------------------------
# From an estimator's free coordinates to the reported parameters


def _physical_functions(fixed: Mapping) -> dict:
    """name -> function of ``q`` (JAX) for the physical parameters that are not fixed."""
    fns = {
        "m_pc": lambda q: q[0],
        "I_pc": lambda q: q[1],
        "I_k": lambda q: q[2],
        "f": lambda q: q[3] / q[0],
    }
    for total, idx, a, b in (("m_pc", 0, "m_p", "m_k"), ("I_pc", 1, "I_pzp", "I_kzp")):
        if a in fixed and b not in fixed:
            fns[b] = (lambda i, va: lambda q: (q[i] - va) / 4.0)(idx, fixed[a])
        elif b in fixed and a not in fixed:
            fns[a] = (lambda i, vb: lambda q: q[i] - 4.0 * vb)(idx, fixed[b])
    return {k: v for k, v in fns.items() if k not in fixed}


def _combination_note(name, structure: BaseParameters, fixed, partners) -> str:
    if name in ("m_p", "m_k") and not ({"m_p", "m_k"} & set(fixed)):
        return "enters only through m_pc = m_p + 4 m_k; fix m_p or m_k to separate"
    if name in ("I_pzp", "I_kzp") and not ({"I_pzp", "I_kzp"} & set(fixed)):
        return "enters only through I_pc = I_pzp + 4 I_kzp; fix I_pzp or I_kzp to separate"
    combos = [
        f"{b} = {e}" if b != e else b
        for b, e in zip(structure.names, structure.expressions)
        if b in structure.enters.get(name, ())
    ]
    note = "not determined by this data"
    if partners:
        note += f"; not separable from {', '.join(partners)}"
    if combos:
        note += "; enters " + "; ".join(combos)
    if name in ("m_pc", "I_k"):
        if structure.model == "rigid":
            note += " (the rigid model tells m_pc from I_k only by turning while translating)"
        else:
            note += " (the paper's model tells I_k from m_pc only by counter-spinning wheels, n^T phi_ddot != 0)"
    return note


def physical_estimates(
    structure: BaseParameters,
    geometry: Mapping,
    z,
    cov_z,
    cond: uncertainty.Conditioning,
    linear_fn: Callable,
    *,
    fixed: Mapping | None = None,
    dof: int | None = None,
    level: float = 0.95,
    max_rel_stderr: float | None = None,
    det_tol: float = 1e-6,
    bound_active: Mapping[str, bool] | None = None,
):
    """Reported physical and base parameters from an estimate in free coordinates.

    Args:
        structure: the model's :class:`BaseParameters`.
        geometry: the known geometry.
        z: (k,) estimate of the free coordinates.
        cov_z: (k, k) its covariance (pseudo-inverse on the determined subspace).
        cond: :class:`~identification.uncertainty.Conditioning` of the Jacobian in ``z``.
        linear_fn: ``z -> q`` (4,) ``[m_pc, I_pc, I_k, m_pc f]``, JAX-traceable
            (``Substitution.linear`` for least squares; the output-error fit
            passes its own map, e.g. from log-parameters).
        fixed: the user's known values (reported as fixed, identifiable).
        dof: residual degrees of freedom for Student's t (normal when ``None``).
        level: confidence level of the intervals.
        max_rel_stderr: a parameter the data determine only with a relative
            standard error above this is reported as not identifiable
            ("poorly determined"). ``None`` (default): the rule of the
            relative precision, a parameter whose interval at ``level`` is
            wider than its value (``2 q stderr > |value|``, i.e. a relative
            standard error above ``1 / (2 q)`` = 0.255 at 95 %) is not identifiable.
        det_tol: tolerance of :func:`~identification.uncertainty.is_determined`.
        bound_active: physical name (``m_pc``, ``I_pc``, ``I_k``, ``f``) -> whether the
            estimate sits on its physical lower bound; such a parameter's
            interval is cut at the bound (its lower end is the bound) and it is
            marked ``bound_active``.

    Returns:
        ``(parameters, base)``: ``parameters`` maps each name of :data:`REPORTED`
        to a :class:`ParameterEstimate`; ``base`` is a dict with ``values``
        (p,), ``cov`` (p, p), ``stderr``, ``ci95`` (p, 2) and ``identifiable`` (p,) bools.
    """
    fixed = resolve_fixed(fixed or {})
    active = dict(bound_active or {})
    q_level = uncertainty.quantile(level, dof)
    rel_max = 1.0 / (2.0 * q_level) if max_rel_stderr is None else float(max_rel_stderr)
    z = jnp.asarray(np.asarray(z, dtype=np.float64))
    cov_z = np.asarray(cov_z, dtype=np.float64)
    q_hat = np.asarray(linear_fn(z))

    # base parameters
    def theta_fn(zz):
        return structure.base_from_linear(linear_fn(zz), geometry)

    theta = np.asarray(theta_fn(z))
    g_theta = np.asarray(jax.jacfwd(theta_fn)(z)).reshape(structure.size, -1)
    cov_theta = uncertainty.propagate(cov_z, g_theta)
    se_theta = uncertainty.standard_errors(cov_theta)
    lo, hi = uncertainty.confidence_interval(theta, se_theta, dof=dof, level=level)
    det_theta = np.array([uncertainty.is_determined(g, cond, det_tol) for g in g_theta])
    # determined, but statistically not: poorly determined
    det_theta = det_theta & ~(se_theta > rel_max * np.abs(theta))
    base = {
        "names": structure.names,
        "expressions": structure.expressions,
        "units": structure.units,
        "values": theta,
        "cov": cov_theta,
        "stderr": se_theta,
        "ci95": np.stack([lo, hi], axis=-1),
        "identifiable": det_theta,
    }

    # physical parameters
    fns = _physical_functions(fixed)
    grads, values, determined = {}, {}, {}
    for name, fn in fns.items():
        def scalar(zz, fn=fn):
            return fn(linear_fn(zz))

        values[name] = float(scalar(z))
        grads[name] = np.asarray(jax.grad(scalar)(z)).reshape(-1)
        determined[name] = uncertainty.is_determined(grads[name], cond, det_tol) and np.isfinite(values[name])

    def partners_of(name):
        # other undetermined parameters that move along the same null directions
        if name not in grads or cond.null_space.shape[1] == 0:
            return []
        gs = grads[name] * cond.column_scale
        mine = np.abs(gs @ cond.null_space) > det_tol * max(np.linalg.norm(gs), 1e-300)
        out = []
        for other in ("m_pc", "I_k", "I_pc", "f"):
            if other == name or other not in grads or determined.get(other, True):
                continue
            go = grads[other] * cond.column_scale
            theirs = np.abs(go @ cond.null_space) > det_tol * max(np.linalg.norm(go), 1e-300)
            if np.any(mine & theirs):
                out.append(other)
        return out

    params = {}
    for name in REPORTED:
        if name in fixed:
            v = fixed[name]
            params[name] = ParameterEstimate(v, 0.0, (v, v), True, fixed=True, note="fixed by the user")
            continue
        if name not in fns:
            params[name] = ParameterEstimate(
                math.nan, math.nan, (math.nan, math.nan), False,
                note=_combination_note(name, structure, fixed, []),
            )
            continue
        if not determined[name]:
            params[name] = ParameterEstimate(
                math.nan, math.nan, (math.nan, math.nan), False,
                note=_combination_note(name, structure, fixed, partners_of(name)),
            )
            continue
        var = float(grads[name] @ cov_z @ grads[name])
        se = math.sqrt(max(var, 0.0))
        ci = uncertainty.confidence_interval(values[name], se, dof=dof, level=level)
        ok, note = True, ""
        v = values[name]
        at_bound = bool(active.get(name, False))
        if se > rel_max * abs(v):
            ok = False
            note = (
                f"poorly determined by this data: standard error {se:.3g} "
                f"is {se / abs(v) if v else math.inf:.3g} of the estimate"
            )
        if name in ("m_pc", "I_pc", "I_k", "f", "m_p", "m_k", "I_pzp", "I_kzp"):
            ci = (max(ci[0], 0.0), max(ci[1], 0.0))  # physical parameters are non-negative
        if at_bound:
            ci = (v, max(ci[1], v))
            note = (note + "; " if note else "") + (
                "at its physical bound: the data alone would put it below; the interval is one-sided")
        params[name] = ParameterEstimate(v, se, ci, ok, note=note, bound_active=at_bound)

    # name the partners of poorly determined parameters: strongly correlated, also poorly determined
    poor = [n for n, pe in params.items() if n in grads and not pe.identifiable and pe.note.startswith("poorly")]
    for name in poor:
        ga = grads[name]
        va = float(ga @ cov_z @ ga)
        partners = []
        for other in poor:
            if other == name:
                continue
            gb = grads[other]
            vb = float(gb @ cov_z @ gb)
            if va > 0 and vb > 0 and abs(float(ga @ cov_z @ gb)) / math.sqrt(va * vb) > 0.9:
                partners.append(other)
        pe = params[name]
        note = pe.note
        if partners:
            note += f"; practically not separable from {', '.join(partners)} (|correlation| > 0.9)"
        combos = [f"{b} = {e}" if b != e else b for b, e in zip(structure.names, structure.expressions)
                  if b in structure.enters.get(name, ())]
        if combos:
            note += "; enters " + "; ".join(combos)
        params[name] = dataclasses.replace(pe, note=note)
    return params, base
