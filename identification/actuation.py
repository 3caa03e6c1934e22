r"""The recorded inputs as wheel torques for the least-squares regression: torque, current or duty.

Each recording's input kind (:attr:`mecjax.recording.Recording.input_kind`)
and its motor constants (the sidecar's ``motor``: ``gear_ratio`` ``G``,
``k_t`` [N m/A], ``k_e`` [V s/rad], ``resistance`` ``R_a`` [Ohm], a number
or ``None`` for unknown) give the wheel torque as the sum of a known part and
columns times free *input parameters*, all linear (the actuators of
:mod:`mecjax.actuators`):

* ``tau``: the torques themselves, nothing free.
* ``current`` ``i`` [A]: ``tau = k_i i`` with ``k_i = G k_t eta``
  [N m/A] (``eta`` the gearbox efficiency, default 1). Known when ``G`` and
  ``k_t`` are, else ``k_i`` is a free parameter (column ``i``).
* ``duty`` ``u`` in ``[-1, 1]`` with the supply ``V`` [V]: the DC motor
  ``tau = G k_t (u V - G k_e phi_dot) / R_a = k_v (u V) - b_emf phi_dot``
  with ``k_v = G k_t / R_a`` [N m/V] and the back-EMF damping
  ``b_emf = G^2 k_t k_e / R_a`` [N m s/rad]. At zero duty the driver either
  shorts the windings (``zero_power="brake"``: the same formula, back-EMF
  braking acts) or opens them (``"coast"``: no torque, so the ``b_emf``
  column is ``phi_dot`` masked by ``u != 0``). Known constants make ``k_v``,
  ``b_emf`` known; with ``G`` and ``k_e`` known but ``k_t`` or ``R_a``
  unknown only ``k_v`` is free and ``b_emf = (G k_e) k_v``; with ``k_e``
  alone unknown only ``b_emf`` is free; otherwise both are.

Moving an unknown input scale to the regressor side makes the regression
homogeneous: ``W theta - k_v (u V) + ... = 0`` is solved by any multiple of
a solution, so with every motor constant unknown the data determine only
ratios (``m_e / k_v``, ...), never the scale; a weighed mass (``--fix
m_pc=...``) or a known motor constant sets it. Viscous friction
``b phi_dot`` and the back-EMF damping ``b_emf phi_dot`` enter braking
motors through the same column: only their sum is determined then.

Time. A logged input is held from its sample time until the next one
(zero-order hold), delayed by ``delay`` [s] (the input acting at ``t`` is the
one logged at ``t - delay``). The regression's acceleration on the grid is a
difference of the measured motion (:mod:`identification.differentiation`:
the central difference ``(phi_dot_{g+1} - phi_dot_{g-1}) / (2 h)``, or the
five-point one below 100 times the filter's cut-off), and a difference of
speed samples is *exactly* an average of the acceleration over a window:
``(phi_dot_{g+1} - phi_dot_{g-1}) / (2 h)`` is the mean of ``phi_ddot`` over
``[t_g - h, t_g + h]``; the five-point stencil is ``4/3`` of that mean minus
``1/3`` of the mean over ``[t_g - 2h, t_g + 2h]``. So the input that matches
the acceleration row is the held input seen through the same stencil: the
stencil applied to the exact integral of the held, delayed input at the grid
times (twice, to its double integral, when the acceleration is a second
difference of angles or poses): :func:`stencil_average`. The motion's
speed terms (back-EMF, friction) stay point values, which the five-point
stencil matches to ``(2 pi f h)^4 / 30`` (1.3e-2 at 5 Hz and 40 Hz).

Why. The average over the grid cell ``[t_g - h/2, t_g + h/2]``
(:func:`held_average`, the re-centring ``(u_{k-1} + u_k) / 2`` of
:func:`identification.least_squares.centre_held_torques`) is centred as
well, but it weights the band the filter passes differently from the
acceleration's stencil (``1 - (2 pi f h)^2 / 24`` against ``1 - (2 pi f
h)^4 / 30``: 2.6 % less at 5 Hz and 40 Hz); with a motor whose back-EMF
damps the motion within a few samples (a mechanical time constant of tens
of milliseconds) the fit absorbed that mismatch partly in the delay: a
noise-free 40 Hz log read a 20 ms delay as 20.5 ms (20.06 ms with the
stencil average; docs/identification_study.md, issue 13). Both averages
are continuous and piecewise linear in the delay, so the delay can be
estimated by a 1-D search. Inputs sampled from a smooth function
(``hold="linear"``) are interpolated linearly instead.
"""

from __future__ import annotations

import dataclasses

import numpy as np

INPUT_KINDS = ("tau", "current", "duty")
ZERO_POWER = ("brake", "coast")
# Free input parameters and their units.
UNITS = {"k_i": "N m/A", "k_v": "N m/V", "b_emf": "N m s/rad", "k_t": "N m/A", "k_e": "V s/rad",
         "resistance": "Ohm", "gear_ratio": "-", "delay": "s"}
MOTOR_CONSTANTS = ("gear_ratio", "k_t", "k_e", "resistance")


@dataclasses.dataclass(frozen=True)
class Actuation:
    """How one recording's inputs become torques (see the module docstring).

    Attributes:
        kind: ``"tau"``, ``"current"`` or ``"duty"``.
        names: the free input parameters, a subset of ``("k_i",)`` or ``("k_v", "b_emf")``.
        known: the input parameters that are known, name -> value (SI).
        ratio: ``G k_e`` [V s/rad] when only ``k_v`` is free and ``b_emf = ratio k_v``; else ``None``.
        motor: the motor constants (``gear_ratio, k_t, k_e, resistance``: a number or ``None``).
        efficiency: the gearbox efficiency ``eta`` of a current input.
    """

    kind: str
    names: tuple
    known: dict
    ratio: float | None
    motor: dict
    efficiency: float = 1.0

    def describe(self) -> dict:
        """JSON-ready: ``kind``, ``free``, ``known`` and the motor constants."""
        return {"kind": self.kind, "free": list(self.names), "known": dict(self.known),
                "motor": {k: self.motor.get(k) for k in MOTOR_CONSTANTS},
                **({"efficiency": self.efficiency} if self.kind == "current" else {})}


def actuation(kind: str, motor: dict | None = None, efficiency: float | None = None) -> Actuation:
    """The :class:`Actuation` of an input kind with the motor constants ``motor`` (sidecar ``motor``).

    Args:
        kind: ``"tau"``, ``"current"`` or ``"duty"``.
        motor: ``gear_ratio`` [-], ``k_t`` [N m/A], ``k_e`` [V s/rad],
            ``resistance`` [Ohm]: a positive number, or ``None``/absent for unknown.
        efficiency: gearbox efficiency in ``(0, 1]`` (current input only);
            ``None`` (default): the sidecar's ``motor["efficiency"]``, else 1.

    Returns:
        The :class:`Actuation`.
    """
    if kind not in INPUT_KINDS:
        raise ValueError(f"input kind must be one of {INPUT_KINDS}, got {kind!r}")
    if efficiency is None:
        efficiency = (motor or {}).get("efficiency")
    eff = 1.0 if efficiency is None else float(efficiency)
    if not (0.0 < eff <= 1.0):
        raise ValueError(f"efficiency must be in (0, 1], got {efficiency!r}")
    m = {k: (None if (motor or {}).get(k) is None else float(motor[k])) for k in MOTOR_CONSTANTS}
    G, kt, ke, Ra = (m[k] for k in MOTOR_CONSTANTS)
    if kind == "tau":
        return Actuation(kind, (), {}, None, m, eff)
    if kind == "current":
        if G is not None and kt is not None:
            return Actuation(kind, (), {"k_i": G * kt * eff}, None, m, eff)
        return Actuation(kind, ("k_i",), {}, None, m, eff)
    if None not in (G, kt, Ra):
        k_v = G * kt / Ra
        if ke is not None:
            return Actuation(kind, (), {"k_v": k_v, "b_emf": k_v * G * ke}, None, m, eff)
        return Actuation(kind, ("b_emf",), {"k_v": k_v}, None, m, eff)
    if G is not None and ke is not None:
        return Actuation(kind, ("k_v",), {}, G * ke, m, eff)
    return Actuation(kind, ("k_v", "b_emf"), {}, None, m, eff)


def held_average(t, values, t_grid, delay: float = 0.0) -> np.ndarray:
    """Averages over the grid cells of the zero-order-held samples ``values``, delayed by ``delay``.

    The held signal is ``values[k]`` on ``[t_k, t_k+1)`` (``values[0]`` before
    ``t_0``, the last value after the last sample); the input acting at time
    ``s`` is that signal at ``s - delay``. Its exact mean over each cell
    ``[t_g - h_g/2, t_g + h_g/2]`` (``h_g`` the grid spacing around ``t_g``)
    is taken from the signal's integral, which is piecewise linear.

    Args:
        t: (N,) sample times [s], increasing.
        values: (N, ...) samples held between them.
        t_grid: (M,) grid times [s], increasing (at least 2).
        delay: input delay [s].

    Returns:
        (M, ...) float64 cell averages.
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    tg = np.asarray(t_grid, dtype=np.float64)
    flat = v.reshape(v.shape[0], -1)
    # integral of the held signal from t_0 at the knots
    c = np.concatenate([np.zeros((1, flat.shape[1])), np.cumsum(flat[:-1] * np.diff(t)[:, None], axis=0)])

    def integral(s):
        k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.shape[0] - 1)
        return c[k] + flat[k] * (s - t[k])[:, None]  # before t_0 (k = 0): values[0] (s - t_0)

    h = np.diff(tg)
    lo = tg - 0.5 * np.concatenate([h[:1], h])
    hi = tg + 0.5 * np.concatenate([h, h[-1:]])
    out = (integral(hi - delay) - integral(lo - delay)) / (hi - lo)[:, None]
    return out.reshape((tg.shape[0],) + v.shape[1:])


def _held_integrals(t, values, s, n: int):
    """The ``n``-fold integral from ``t_0`` (``n`` = 1 or 2) of the held samples at the times ``s``."""
    dt = np.diff(t)
    c1 = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values[:-1] * dt[:, None], axis=0)])
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.shape[0] - 1)
    x = (s - t[k])[:, None]  # before t_0 (k = 0): values[0] held back in time
    if n == 1:
        return c1[k] + values[k] * x
    c2 = np.concatenate([np.zeros((1, values.shape[1])),
                         np.cumsum(c1[:-1] * dt[:, None] + 0.5 * values[:-1] * dt[:, None] ** 2, axis=0)])
    return c2[k] + c1[k] * x + 0.5 * values[k] * x**2


def stencil_average(t, values, t_grid, delay: float = 0.0, stencil: str = "central", n_differences: int = 1):
    """The held, delayed samples ``values`` seen through the acceleration's difference stencil.

    The held signal (as in :func:`held_average`) is integrated exactly
    ``n_differences`` times and sampled at the grid times minus ``delay``;
    the stencil that differentiated the motion
    (:data:`identification.differentiation.STENCILS`: ``"central"`` or
    ``"five_point"``), applied ``n_differences`` times, gives back the
    input averaged over exactly the window over which the motion's
    difference averages the acceleration (see the module docstring: on a
    uniform grid, for ``"central"`` and one difference, the mean over
    ``[t_g - h, t_g + h]``).

    Args:
        t: (N,) sample times [s], increasing.
        values: (N, ...) samples held between them.
        t_grid: (M,) uniform grid times [s] (at least 5 for ``"five_point"``).
        delay: input delay [s].
        stencil: ``"central"`` or ``"five_point"``.
        n_differences: 1 (accelerations from speeds) or 2 (from angles or poses).

    Returns:
        (M, ...) float64 averages (the stencil's own end rows at the first and last samples).
    """
    from .differentiation import STENCILS

    if stencil not in STENCILS:
        raise ValueError(f"stencil must be one of {tuple(STENCILS)}, got {stencil!r}")
    if n_differences not in (1, 2):
        raise ValueError(f"n_differences must be 1 or 2, got {n_differences!r}")
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    tg = np.asarray(t_grid, dtype=np.float64)
    flat = v.reshape(v.shape[0], -1)
    h = float(np.mean(np.diff(tg)))
    out = _held_integrals(t, flat, tg - delay, n_differences)
    for _ in range(n_differences):
        out = STENCILS[stencil](out, h)
    return out.reshape((tg.shape[0],) + v.shape[1:])


def interpolated(t, values, t_grid, delay: float = 0.0) -> np.ndarray:
    """Samples of a smooth input, linearly interpolated at ``t_grid - delay`` (held constant beyond the ends).

    Args:
        t: (N,) sample times [s]; values: (N, k) samples; t_grid: (M,) [s]; delay: [s].

    Returns:
        (M, k) float64.
    """
    v = np.asarray(values, dtype=np.float64)
    flat = v.reshape(v.shape[0], -1)
    s = np.asarray(t_grid, dtype=np.float64) - delay
    out = np.column_stack([np.interp(s, t, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((s.shape[0],) + v.shape[1:])


def input_terms(recording, t_grid, phi_dot, *, delay: float = 0.0, zero_power: str = "brake",
                hold: str = "zoh", stencil: tuple | None = None) -> dict:
    """The input signals the torque is linear in, on the grid (before the model's projection).

    Args:
        recording: the :class:`mecjax.recording.Recording`.
        t_grid: (M,) grid times [s].
        phi_dot: (M, 4) wheel speeds on the grid [rad/s] (the back-EMF acts without delay).
        delay: input delay [s].
        zero_power: ``"brake"`` or ``"coast"`` (duty input).
        hold: ``"zoh"`` (:func:`stencil_average` with ``stencil``, else
            :func:`held_average`) or ``"linear"`` (:func:`interpolated`).
        stencil: ``(name, n_differences)`` of the motion's acceleration
            (:class:`identification.differentiation.WheelMotion` ``stencil``,
            ``n_differences``), for the held inputs; ``None``: the cell average.
            (The coasting mask of the back-EMF, which multiplies a point speed, stays a cell average.)

    Returns:
        ``{"tau": (M, 4)}`` [N m], ``{"i": (M, 4)}`` [A], or for duty
        ``{"uV": (M, 4)}`` [V] and ``{"emf": (M, 4)}`` [rad/s]: ``-phi_dot``,
        times the fraction of the cell with non-zero duty when coasting.
    """
    if zero_power not in ZERO_POWER:
        raise ValueError(f"zero_power must be one of {ZERO_POWER}, got {zero_power!r}")
    if hold != "zoh":
        sample = interpolated
    elif stencil is not None:
        def sample(t_, v_, g_, d_):
            return stencil_average(t_, v_, g_, d_, stencil[0], int(stencil[1]))
    else:
        sample = held_average
    t = recording.t
    kind = recording.input_kind
    if kind == "tau":
        return {"tau": sample(t, recording.tau, t_grid, delay)}
    if kind == "current":
        return {"i": sample(t, recording.current, t_grid, delay)}
    uv = np.asarray(recording.duty) * np.asarray(recording.voltage)[:, None]
    emf = -np.asarray(phi_dot, dtype=np.float64)
    if zero_power == "coast":
        on = (np.asarray(recording.duty) != 0).astype(np.float64)
        emf = emf * (held_average if hold == "zoh" else interpolated)(t, on, t_grid, delay)
    return {"uV": sample(t, uv, t_grid, delay), "emf": emf}


def has_zero_duty(recording) -> bool:
    """Whether a duty recording ever commands exactly zero duty (where brake and coast differ)."""
    return recording.input_kind == "duty" and bool(np.any(np.asarray(recording.duty) == 0))


def torque_columns(act: Actuation, terms: dict) -> tuple[np.ndarray, np.ndarray]:
    """The torque ``known + columns @ p`` (``p`` the free input parameters ``act.names``).

    Args:
        act: the :class:`Actuation`.
        terms: :func:`input_terms`.

    Returns:
        ``(known (M, 4) [N m], columns (M, 4, len(act.names)))``.
    """
    if act.kind == "tau":
        tau = terms["tau"]
        return tau, np.zeros(tau.shape + (0,))
    if act.kind == "current":
        i = terms["i"]
        if not act.names:
            return act.known["k_i"] * i, np.zeros(i.shape + (0,))
        return np.zeros_like(i), i[..., None]
    uv, emf = terms["uV"], terms["emf"]
    if not act.names:
        return act.known["k_v"] * uv + act.known["b_emf"] * emf, np.zeros(uv.shape + (0,))
    if act.names == ("b_emf",):
        return act.known["k_v"] * uv, emf[..., None]
    if act.names == ("k_v",):
        return np.zeros_like(uv), (uv + act.ratio * emf)[..., None]
    return np.zeros_like(uv), np.stack([uv, emf], axis=-1)


def derived_constants(act: Actuation, values: dict) -> dict:
    """Motor constants the free input parameters determine, given the known ones.

    Args:
        act: the :class:`Actuation`.
        values: free input parameter name -> value (e.g. ``{"k_v": ..., "b_emf": ...}``),
            as JAX-traceable numbers (for the delta method).

    Returns:
        name -> value of the unknown constants among ``gear_ratio, k_t, k_e,
        resistance`` that are determined (``{}`` when none is).
    """
    m = act.motor
    G, kt, ke, Ra = (m.get(k) for k in MOTOR_CONSTANTS)
    out = {}
    if act.kind == "current" and "k_i" in values:
        k_i = values["k_i"] / act.efficiency
        if G is not None and kt is None:
            out["k_t"] = k_i / G
        elif kt is not None and G is None:
            out["gear_ratio"] = k_i / kt
        return out
    if act.kind != "duty" or not act.names:
        return out
    kv = values.get("k_v", act.known.get("k_v"))
    b = values.get("b_emf")
    if b is None and act.ratio is not None:
        b = act.ratio * kv
    if act.names == ("b_emf",):  # only k_e unknown
        out["k_e"] = b / (kv * G)
        return out
    if G is not None:
        if ke is None and b is not None:
            out["k_e"] = b / (G * kv)
        if kt is None and Ra is not None:
            out["k_t"] = kv * Ra / G
        if Ra is None and kt is not None:
            out["resistance"] = G * kt / kv
    elif kt is not None and Ra is not None:
        out["gear_ratio"] = kv * Ra / kt
        if ke is None:
            out["k_e"] = b / (out["gear_ratio"] * kv)
    return out

