r"""The recorded inputs of output error: the actuator in the loop, the hold, the delay, the sub-steps.

A recording's input (:attr:`mecjax.recording.Recording.input_kind`) drives
the simulated robot through its actuator (:mod:`mecjax.actuators`), with the
free *input parameters* of :mod:`identification.actuation` (the combinations
the data can determine) in place of the motor constants:

* ``tau``: :class:`~mecjax.actuators.Torque`, ``tau = u``;
* ``current`` ``i`` [A]: :class:`~mecjax.actuators.Current`, ``tau = k_i i``
  with ``k_i = G k_t eta`` [N m/A];
* ``duty`` with ``voltage``: :class:`~mecjax.actuators.DCMotor` driven by the
  applied voltage ``u V`` [V], ``tau = k_v (u V) - b_emf phi_dot`` with
  ``k_v = G k_t / R_a`` [N m/V] and ``b_emf = G^2 k_t k_e / R_a``
  [N m s/rad]; the back-EMF acts through the *simulated* wheel speeds at every
  stage of the integrator. At zero duty the driver brakes (the same formula)
  or coasts (no torque), ``zero_power``.

The input parameters are ``k = Mm exp(z) + cm`` ([k_i, k_v, b_emf], (3,)):
the known ones (from the sidecar's motor constants) in ``cm``, the unknown
ones the exponentials of free log coordinates (positive by construction), and
``b_emf = (G k_e) k_v`` where only ``k_v`` is free (:func:`motor_map`).

Time base. The input logged at ``t_k`` is held (``hold="zoh"``) from ``t_k +
delay`` to ``t_k+1 + delay`` (the first row's input before, the last after),
or interpolated linearly (``"linear"``). The simulation steps from sample
time to sample time over *pieces* cut at the sample times and at the delayed
input times ``t_k + delay``, so that the input is exactly constant (or
exactly linear) over each piece; a piece longer than ``h_max`` is cut into
equal sub-steps no longer than it (:func:`micro_grid`). The state is
compared with the data at the sample times, which are piece boundaries.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from mecjax import actuators, controls

# The input parameters, in the order of the motor vector k = Mm exp(z) + cm.
INPUT_PARAMETERS = ("k_i", "k_v", "b_emf")

# Longest sub-step [s] of a recording simulated with its actuator (or a delay).
MAX_SUBSTEP = 1e-3

# Sub-steps per fastest damping time 1 / |lambda| at the start values (RK4: h |lambda| <= 0.5, well inside
# its stability bound 2.78).
STEPS_PER_DAMPING_TIME = 2.0

# Delayed input times closer than this (relative to the median sample interval) to a sample time are that
# sample time (a delay of a whole number of sample intervals on a uniform log adds no pieces).
MERGE_RTOL = 1e-6

# Typical sizes of the input parameters, the start where neither the caller nor least squares gives one.
TYPICAL = {"k_i": 0.05, "k_v": 0.01, "b_emf": 0.005}


class Drive(controls.AbstractFeedback):
    """The actuator's torque over one step, its input ``a + (s / h) (b - a)`` at the step's time ``s``.

    Evaluated at the integrator's stages with the stage's wheel speeds (the DC
    motor's back-EMF in the loop). ``a == b`` for a held input.

    Attributes:
        actuator: a :class:`mecjax.actuators.AbstractActuator`.
        a, b: (4,) the input at the step's start and end; h: the step [s] (0: a padding step).
    """

    actuator: Any
    a: Any
    b: Any
    h: Any

    def __call__(self, t, state):
        """Wheel torques (4,) [N m] at the step's time ``t`` [s] (from 0) in ``state``."""
        frac = t / jnp.where(self.h > 0, self.h, 1.0)
        return self.actuator.torque(self.a + frac * (self.b - self.a), state.phi_dot)


def actuator(kind: str, zero_power: str, k):
    """The :mod:`mecjax.actuators` actuator of the input parameters ``k`` (3,) ``[k_i, k_v, b_emf]``.

    Args:
        kind: ``"tau"``, ``"current"`` or ``"duty"``.
        zero_power: ``"brake"`` or ``"coast"`` (duty).
        k: (3,) [N m/A, N m/V, N m s/rad].

    Returns:
        ``Torque()``, ``Current(1, k_i)`` or ``DCMotor(1, k_v, b_emf / k_v, 1, V=1, zero_power)``
        (whose input is the applied voltage ``u V`` [V]).
    """
    if kind == "tau":
        return actuators.Torque()
    if kind == "current":
        return actuators.Current(1.0, k[0])
    return actuators.DCMotor(1.0, k[1], k[2] / k[1], 1.0, V=1.0, zero_power=zero_power)


def input_samples(rec) -> np.ndarray:
    """The samples (N, 4) the actuator takes: torques [N m], currents [A] or ``duty * voltage`` [V]."""
    kind = rec.input_kind
    if kind == "tau":
        return np.asarray(rec.tau, dtype=np.float64)
    if kind == "current":
        return np.asarray(rec.current, dtype=np.float64)
    return np.asarray(rec.duty, dtype=np.float64) * np.asarray(rec.voltage, dtype=np.float64)[:, None]


def input_hold(rec) -> str:
    """How the recording's input samples act between samples: its ``meta["hold"]`` (``None`` there, a
    continuous function, is ``"linear"``), else ``"zoh"`` (what a driver applies and a log records)."""
    meta = rec.meta if isinstance(rec.meta, dict) else {}
    hold = meta.get("hold", "zoh")
    return "linear" if hold is None else str(hold)


def motor_map(act, columns: dict, p: int):
    """The motor vector's map ``k = Mm exp(z) + cm`` of one recording.

    Args:
        act: its :class:`identification.actuation.Actuation`.
        columns: input-parameter name -> column of ``z`` (the free ones).
        p: the number of free coordinates.

    Returns:
        ``(Mm (3, p), cm (3,))``.
    """
    Mm, cm = np.zeros((3, p)), np.zeros(3)
    for name, v in act.known.items():
        cm[INPUT_PARAMETERS.index(name)] = float(v)
    for name in act.names:
        Mm[INPUT_PARAMETERS.index(name), columns[name]] = 1.0
    if act.ratio is not None:  # only k_v free: b_emf = (G k_e) k_v
        Mm[2, columns["k_v"]] = float(act.ratio)
    return Mm, cm


class Micro(NamedTuple):
    """One recording's sub-steps, per segment (padded with steps of length 0).

    Attributes:
        h: (K, Lm) the sub-steps [s].
        a, b: (K, Lm, 4) the actuator's input at each sub-step's start and end.
        out: (K, Ls) int, the index of each sample's state among the segment's Lm + 1 states.
        end: (K,) int, the index of the state at the next segment's first sample.
    """

    h: np.ndarray
    a: np.ndarray
    b: np.ndarray
    out: np.ndarray
    end: np.ndarray


class Sources(NamedTuple):
    """Which input samples each sub-step's input comes from (:func:`micro_grid`, ``sources=True``): the input at a
    sub-step's start is ``(1 - wa) u[ia] + wa u[ia + 1]`` and at its end ``(1 - wb) u[ib] + wb u[ib + 1]``
    (``w = 0`` for a held input; padding steps point at the last sample, weight 0). All (K, Lm)."""

    ia: np.ndarray
    wa: np.ndarray
    ib: np.ndarray
    wb: np.ndarray


def _position(t, s, N, hold):
    """``(i, w)``: the sample index and the weight of the next sample at the (delay-shifted) times ``s``:
    the held sample (``w = 0``) or the interpolation between samples ``i`` and ``i + 1`` (as ``np.interp``)."""
    if hold == "zoh":
        return np.clip(np.searchsorted(t, s, side="right") - 1, 0, N - 1), np.zeros(s.shape)
    x = np.interp(s, t, np.arange(N, dtype=np.float64))
    i = np.clip(np.floor(x).astype(int), 0, N - 2)
    return i, x - i


def micro_grid(t, u, K: int, Ls: int, *, delay: float = 0.0, hold: str = "zoh", h_max: float = MAX_SUBSTEP,
               sources: bool = False, width: int | None = None):
    """The sub-steps of a recording cut into ``K`` segments of ``Ls`` samples (see the module docstring).

    Args:
        t: (N,) sample times [s], increasing.
        u: (N, 4) input samples.
        K, Ls: segments and samples per segment (``K Ls >= N``; the samples past ``N`` are padding).
        delay: input delay [s] (the input logged at ``t_k`` acts from ``t_k + delay``), ``>= 0``.
        hold: ``"zoh"`` or ``"linear"``.
        h_max: the longest sub-step [s].
        sources: also return which samples feed each sub-step's input.
        width: pad every segment to this many sub-steps (``Lm``; at least the grid's own), so that grids of
            different delays have one shape (:func:`micro_width`) and one compiled fit serves them all.

    Returns:
        :class:`Micro`, or ``(Micro, Sources)`` with ``sources``.

    Raises:
        ValueError: ``width`` smaller than the grid needs.
    """
    t = np.asarray(t, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    N = t.shape[0]
    tol = MERGE_RTOL * float(np.median(np.diff(t)))
    cuts = t + delay
    cuts = cuts[(cuts > t[0] + tol) & (cuts < t[-1] - tol)]
    if cuts.size:
        near = np.abs(t[np.clip(np.searchsorted(t, cuts), 0, N - 1)] - cuts)
        near = np.minimum(near, np.abs(t[np.clip(np.searchsorted(t, cuts) - 1, 0, N - 1)] - cuts))
        cuts = cuts[near > tol]
    B = np.union1d(t, cuts)
    L = np.diff(B)
    n = np.maximum(1, np.ceil(L / h_max - 1e-9)).astype(int)
    h = np.repeat(L / n, n)
    starts = np.repeat(B[:-1], n) + (np.arange(h.shape[0]) - np.repeat(np.cumsum(n) - n, n)) * h
    ends = starts + h
    if hold == "zoh":
        k = np.clip(np.searchsorted(t, starts + 0.5 * h - delay, side="right") - 1, 0, N - 1)
        ua = ub = u[k]
        src = (k, np.zeros(k.shape), k, np.zeros(k.shape))
    else:
        ua = np.column_stack([np.interp(starts - delay, t, u[:, j]) for j in range(u.shape[1])])
        ub = np.column_stack([np.interp(ends - delay, t, u[:, j]) for j in range(u.shape[1])])
        src = _position(t, starts - delay, N, hold) + _position(t, ends - delay, N, hold)
    bounds = np.concatenate([starts, B[-1:]])
    pos = np.searchsorted(bounds, t - 0.5 * tol)  # sample k is boundary pos[k] (the states' index)
    first = pos[np.minimum(np.arange(K) * Ls, N - 1)]
    last = pos[np.minimum((np.arange(K) + 1) * Ls, N - 1)]
    Lm = max(1, int(np.max(last - first)))
    if width is not None:
        if int(width) < Lm:
            raise ValueError(f"micro_grid: width {width} is less than the {Lm} sub-steps a segment needs at "
                             f"delay {delay!r} s")
        Lm = int(width)
    H = np.zeros((K, Lm))
    A = np.repeat(u[-1:][None], K, 0).repeat(Lm, 1)
    Bv = A.copy()
    out = np.zeros((K, Ls), dtype=np.int32)
    S = [np.full((K, Lm), N - 1, dtype=np.int64), np.zeros((K, Lm)), np.full((K, Lm), N - 1, dtype=np.int64),
         np.zeros((K, Lm))]
    for j in range(K):
        m = last[j] - first[j]
        H[j, :m] = h[first[j]:last[j]]
        A[j, :m] = ua[first[j]:last[j]]
        Bv[j, :m] = ub[first[j]:last[j]]
        for dst, a in zip(S, src):
            dst[j, :m] = a[first[j]:last[j]]
        ks = j * Ls + np.arange(Ls)
        out[j] = np.where(ks < N, pos[np.minimum(ks, N - 1)] - first[j], m)
    micro = Micro(H, A, Bv, out, (last - first).astype(np.int32))
    return (micro, Sources(*S)) if sources else micro


def micro_width(t, K: int, Ls: int, bounds, h_max: float = MAX_SUBSTEP) -> int:
    """The most sub-steps a segment of :func:`micro_grid` can need at any delay in ``bounds``.

    A delayed input time inside a sample interval cuts it in two, adding at most one sub-step
    (``ceil(a / h) + ceil(b / h) <= ceil((a + b) / h) + 1``), so a segment needs at most its
    sub-steps without delay plus the number of delayed input times that can fall in it: the samples
    in ``[T_start - high, T_end - low]`` for the segment's span ``[T_start, T_end]``.

    Args:
        t: (N,) sample times [s]; K, Ls: segments and samples per segment.
        bounds: ``(low, high)`` [s], the delays (``0 <= low <= high``).
        h_max: the longest sub-step [s].

    Returns:
        ``Lm`` for :func:`micro_grid`'s ``width``.
    """
    t = np.asarray(t, dtype=np.float64)
    N = t.shape[0]
    lo, hi = (float(b) for b in bounds)
    n = np.maximum(1, np.ceil(np.diff(t) / h_max - 1e-9)).astype(int)
    csum = np.concatenate([[0], np.cumsum(n)])
    width = 1
    for j in range(K):
        a, b = min(j * Ls, N - 1), min((j + 1) * Ls, N - 1)
        cuts = np.searchsorted(t, t[b] - lo, side="right") - np.searchsorted(t, t[a] - hi, side="left")
        width = max(width, int(csum[b] - csum[a]) + int(cuts))
    return width


def substep(params, model: str, kind: str, k, slope: float) -> float:
    """The longest sub-step [s]: :data:`MAX_SUBSTEP`, and at most :data:`STEPS_PER_DAMPING_TIME` per fastest
    damping time of ``params`` with the actuator of ``k`` (:func:`identification.prediction.damping_rate`)."""
    from ..prediction import damping_rate

    act = actuator(kind, "brake", [float(x) for x in k])  # a DC motor's G^2 k_t k_e / R_a is b_emf
    rate = damping_rate(params, model, act, slope)
    return min(MAX_SUBSTEP, STEPS_PER_DAMPING_TIME / rate if rate > 0 and math.isfinite(rate) else math.inf)


# delay="auto" without a start estimate: the profile's range [0, max(DELAY_PERIODS median sample intervals,
# DELAY_SPAN_MIN)] [s]
DELAY_PERIODS = 4
DELAY_SPAN_MIN = 0.05


def resolve_delay(delay, init) -> dict:
    """Output error's input delay: fixed, given, least squares', or ``"auto"`` (estimated).

    Args:
        delay: a number of seconds (``>= 0``), ``None`` (default: the delay of ``init`` when it has one,
            an estimate's (least squares' with ``--method both``) or a dict's ``"delay"``, held fixed, else 0) or ``"auto"``:
            output error estimates it (:mod:`.delay_profile`), started from ``init``'s delay when it has one
            (an estimate's ``extra["delay"]``, or a dict's ``"delay"`` [s]).
        init: the fit's ``init``.

    Returns:
        ``result.json``'s ``delay``: ``value`` [s], ``stderr``, ``ci95`` (those of least squares' estimate
        when it came from there, else 0 and ``[value, value]``), ``fixed: True`` (output error holds it),
        ``source``. With ``"auto"``: ``auto: True``, ``fixed: False`` and the start ``value`` (``None``
        without one) with ``start``, the estimate it came from (its ``value``, ``ci95``, ``source``) or
        ``None``.

    Raises:
        ValueError: a string other than ``"auto"``, or not a non-negative finite number.
    """
    from ..result import Estimate

    found = (init.extra or {}).get("delay") if isinstance(init, Estimate) else None
    found = found if isinstance(found, dict) and found.get("value") is not None else None
    if isinstance(delay, str):
        if delay != "auto":
            raise ValueError(f"delay must be a number of seconds, None or 'auto', got {delay!r}")
        start = None
        if isinstance(init, dict) and init.get("delay") is not None:  # a start value given with the others
            v = float(init["delay"])
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"init['delay'] must be a non-negative number of seconds, got {init['delay']!r}")
            return {"value": v, "auto": True, "fixed": False, "start": {"value": v, "ci95": None, "source": "init"},
                    "source": "estimated by output error"}
        if found is not None:
            what = ("output error's estimate" if found.get("source") and not found.get("fixed")
                    else "the start's delay" if found.get("source") else
                    "the delay given to least squares" if found.get("fixed") else "least squares' estimate")
            start = {"value": float(found["value"]), "ci95": found.get("ci95"), "source": what}
        return {"value": None if start is None else start["value"], "auto": True, "fixed": False, "start": start,
                "source": "estimated by output error"}
    if delay is None:
        if isinstance(init, dict) and init.get("delay") is not None:
            delay, src = init["delay"], "init"
        elif found is not None:
            if found.get("source") and found.get("fixed", True):  # an output-error start's fixed delay, as it was
                return dict(found)
            if found.get("source"):  # an output-error start's estimate: held now
                return {**{k: v for k, v in found.items() if k != "profile"}, "fixed": True,
                        "source": "output error's estimate of the start, held fixed"}
            what = "given to least squares" if found.get("fixed") else "least squares' estimate"
            return {**{k: v for k, v in found.items() if k != "profile"}, "fixed": True,
                    "source": f"{what}, held fixed by output error"}
        else:
            delay = 0.0
            src = "default (no delay)"
    else:
        src = "given"
    d = float(delay)
    if not (math.isfinite(d) and d >= 0):
        raise ValueError(f"delay must be a non-negative number of seconds, got {delay!r}")
    return {"value": d, "stderr": 0.0, "ci95": [d, d], "fixed": True, "source": src}


def delay_bracket(start, recs_in) -> tuple:
    """The range ``(low, high)`` [s] output error's delay profile searches, and its start [s].

    With a start estimate (least squares' ``--delay auto``): centred on it, half as wide as the full
    width of its 95 % interval on each side (about four standard errors), at least a tenth of the median
    sample interval and 1 ms; without: ``[0, max(DELAY_PERIODS median intervals, DELAY_SPAN_MIN)]``
    from its middle. ``low >= 0`` (a delay is not negative).
    """
    dt = float(np.median(np.concatenate([np.diff(np.asarray(r.t, dtype=np.float64)) for r in recs_in])))
    if start is None or start.get("value") is None or not math.isfinite(float(start["value"])):
        hi = max(DELAY_PERIODS * dt, DELAY_SPAN_MIN)
        return (0.0, hi), 0.5 * hi
    v = max(float(start["value"]), 0.0)
    ci = start.get("ci95")
    width = float(ci[1]) - float(ci[0]) if ci and None not in ci and all(map(math.isfinite, map(float, ci))) else 0.0
    half = max(width, 0.1 * dt, 1e-3)
    return (max(0.0, v - half), v + half), v


def free_input_parameters(recs_in) -> tuple:
    """The input parameters (of :data:`INPUT_PARAMETERS`) some recording's motor model leaves free."""
    from .. import actuation

    free = set()
    for r in recs_in:
        free.update(actuation.actuation(r.input_kind, r.motor).names)
    return tuple(n for n in INPUT_PARAMETERS if n in free)


def _start_value(name, sources):
    """A positive start of the input parameter ``name`` from the first of ``sources`` (estimates or dicts)
    that has one, and where it came from; else :data:`TYPICAL`."""
    from ..result import Estimate

    from .parameterisation import given_value

    for src in sources:
        v = given_value(src, name)
        if v is not None and math.isfinite(float(v)) and float(v) > 0:
            return float(v), ("least squares" if isinstance(src, Estimate) and src.method == "ls" else "init")
    return TYPICAL[name], "typical size (no start given)"


def zero_power_of(rec, i, sources) -> dict:
    """What recording ``i``'s motor driver does at zero duty: the sidecar's ``motor["zero_power"]``, else least
    squares' per-recording choice (``fit["recordings"][i]["zero_power"]`` of an estimate in ``sources``), else
    ``"brake"``; ``{"value", "source"}``."""
    from .. import actuation
    from ..result import Estimate

    given = (rec.motor or {}).get("zero_power")
    if given:
        return {"value": given, "source": "recording (motor.zero_power)"}
    if not actuation.has_zero_duty(rec):
        return {"value": "brake", "source": "the duty is never exactly 0, where brake and coast differ"}
    for src in sources:
        reps = (src.fit or {}).get("recordings") if isinstance(src, Estimate) else None
        if reps and i < len(reps) and isinstance(reps[i], dict):
            zp = reps[i].get("zero_power")
            if isinstance(zp, dict) and zp.get("value") in actuation.ZERO_POWER:
                return {"value": zp["value"], "source": zp.get("source") or f"chosen by {src.method}"
                        + (f" ({zp['note']})" if zp.get("note") else "")}
    return {"value": "brake", "source": "not given: assumed (give motor.zero_power in the sidecar)"}


def input_noise(rec, torque_var: float):
    """The noise of a recording's input samples, for output error's covariance (the simulation is driven by the
    *recorded* input, so its noise acts as process noise through the actuator's gain).

    Args:
        rec: a :class:`mecjax.recording.Recording`.
        torque_var: a torque recording's torque noise variance [N^2 m^2] (:func:`.data._torque_sd` squared).

    Returns:
        ``(var, direction)``: torques: ``torque_var``, ``None`` (the wheels' noises independent); currents:
        ``meta["noise"]["current_sd"]`` squared [A^2], ``None``; duty: the supply voltage reading's
        ``meta["noise"]["voltage_sd"]`` squared [V^2] and the duties (N, 4) (one voltage read for all wheels: the
        applied voltage ``u V`` moves by ``u dV``; the duties themselves are commanded, exact). ``var`` 0:
        unknown (``mecjax simulate --current-noise`` / ``--voltage-noise`` write these keys).

    Raises:
        ValueError: a noise sd that is not a finite non-negative number (naming the key).
    """
    kind = rec.input_kind
    if kind == "tau":
        return float(torque_var), None
    noise = rec.meta.get("noise") if isinstance(rec.meta, dict) else None
    key = "current_sd" if kind == "current" else "voltage_sd"
    sd = (noise or {}).get(key) if isinstance(noise, dict) else None
    sd = 0.0 if sd is None else sd
    try:
        sd = float(sd)
    except (TypeError, ValueError):
        sd = math.nan
    if not (math.isfinite(sd) and sd >= 0):
        raise ValueError(f"meta['noise']['{key}'] must be a finite non-negative sd, got {noise[key]!r}")
    return sd**2, (None if kind == "current" else np.asarray(rec.duty, dtype=np.float64))


class Setup(NamedTuple):
    """The coordinates extended by the input parameters, and the recordings with their sub-steps."""

    names: tuple
    M: np.ndarray
    c: np.ndarray
    z0: np.ndarray
    report: tuple | None
    extras: tuple
    recs: list
    info: list  # per recording: fit["recordings"][i] (input, zero_power, sub-steps)
    sources: dict  # input parameter -> where its value comes from
    grids: list | None = None  # with delay_range: per recording (h_max, width, hold) for :func:`regrid`


def setup(recs_in, recs, names, M, c, z0, report, extras, *, sources, delay, ref, model, slope,
          delay_range=None) -> Setup:
    """Add the free input parameters to the coordinates and give each actuated (or delayed) recording its sub-steps.

    Args:
        recs_in: the recordings; recs: their prepared :class:`.data._Rec`.
        names, M, c, z0, report, extras: the coordinates so far (:mod:`.parameterisation`).
        sources: estimates or dicts to take start values and zero-power choices from (init, least squares).
        delay: the input delay [s] (:func:`resolve_delay`'s ``value``).
        ref: the robot at the start values (:class:`mecjax.RobotParams`), for the sub-step.
        model: ``"rigid"`` or ``"paper"``; slope: the smooth sign's slope [s/rad].
        delay_range: ``(low, high)`` [s] the delay will take (an estimated delay, :func:`regrid`): every
            recording gets sub-steps, padded to the width any delay there needs (:func:`micro_width`), so
            the grids of all those delays have one shape.

    Returns:
        :class:`Setup`: the torque recordings without delay keep their sample steps (``actuator`` None).
    """
    from .. import actuation

    free = free_input_parameters(recs_in)
    names, M, z0 = list(names), np.asarray(M, float), np.asarray(z0, float)
    p0 = M.shape[1]
    columns, starts, origin = {}, [], {}
    for j, name in enumerate(free):
        v, src = _start_value(name, sources)
        columns[name] = p0 + j
        starts.append(math.log(v))
        names.append(f"log {name}")
        origin[name] = f"identified by output error (log-parameterised, started from {src})"
    p = p0 + len(free)
    pad = np.zeros((M.shape[0], len(free)))
    M = np.concatenate([M, pad], axis=1)
    if report is not None:
        report = (np.concatenate([report[0], np.zeros((report[0].shape[0], len(free)))], axis=1), report[1])
    extras = tuple(extras) + tuple((name, columns[name]) for name in free)
    z0 = np.concatenate([z0, np.asarray(starts, float)])
    out, info, grids = [], [], []
    for i, (rec, r) in enumerate(zip(recs_in, recs)):
        act = actuation.actuation(rec.input_kind, rec.motor)
        for name, v in act.known.items():
            origin.setdefault(name, "known from the recording's motor constants")
        entry = {"input": act.describe()}
        if rec.input_kind == "tau" and delay == 0.0 and delay_range is None:
            out.append(r)
            info.append(entry)
            grids.append(None)
            continue
        zp = zero_power_of(rec, i, sources) if rec.input_kind == "duty" else None
        Mm, cm = motor_map(act, columns, p)
        k0 = Mm @ np.exp(z0) + cm
        h_max = substep(ref, model, rec.input_kind, k0, slope)
        K, Ls = r.y.shape[:2]
        hold = input_hold(rec)
        width = None if delay_range is None else micro_width(rec.t, K, Ls, delay_range, h_max)
        grids.append((h_max, width, hold))
        micro, src = micro_grid(rec.t, input_samples(rec), K, Ls, delay=delay, hold=hold, h_max=h_max, sources=True,
                                width=width)
        entry.update(hold=hold, substep_s=h_max, substeps=int(np.count_nonzero(micro.h)))
        if zp is not None:
            entry["zero_power"] = zp
        var, direction = input_noise(rec, r.torque_var)
        out.append(r._replace(tau=(tuple(jnp.asarray(a) for a in micro), (jnp.asarray(Mm), jnp.asarray(cm))),
                              dt=0.0, actuator=(rec.input_kind, zp["value"] if zp else "brake"), torque_var=var,
                              input_noise=(src, direction)))
        info.append(entry)
    return Setup(tuple(names), M, np.asarray(c, float), z0, report, extras, out, info, origin,
                 grids if delay_range is not None else None)


def regrid(recs_in, recs, grids, delay: float) -> list:
    """The prepared recordings ``recs`` (of :func:`setup` with ``delay_range``) with the sub-steps of another
    ``delay`` [s]: the same shapes (``grids``' widths), so the compiled fit runs them without recompiling.

    Args:
        recs_in: the recordings; recs: :attr:`Setup.recs`; grids: :attr:`Setup.grids`.
        delay: the input delay [s], inside the ``delay_range`` given to :func:`setup`.

    Returns:
        list of :class:`.data._Rec`, their ``tau`` (sub-steps) and input-noise sources replaced.
    """
    out = []
    for rec, r, (h_max, width, hold) in zip(recs_in, recs, grids):
        K, Ls = r.y.shape[:2]
        micro, src = micro_grid(rec.t, input_samples(rec), K, Ls, delay=float(delay), hold=hold, h_max=h_max,
                                sources=True, width=width)
        out.append(r._replace(tau=(tuple(jnp.asarray(a) for a in micro), r.tau[1]),
                              input_noise=(src, r.input_noise[1])))
    return out
