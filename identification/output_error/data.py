"""Data preparation: checks of a recording, noise levels, initial states, segments.

:func:`_prepare` turns one :class:`mecjax.recording.Recording` into a
:class:`_Rec`: its torques, outputs and weights cut into equal multiple-shooting
segments (padded with weight 0), the segments' initial states estimated from
the data, and the continuity weights between segments.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import numpy as np

from mecjax import kinematics
from mecjax.fixed_step import HOLDS

from .states import _GROUPS, _N_OUT, _n_state, _state_slices

GEOMETRY = ("R", "r", "s_x", "s_y", "g", "lateral_gain")


# Default noise levels [SI] when neither the caller nor the recording's meta
# gives one (the fit itself does not need them; the covariance is rescaled by
# the a-posteriori variance factor anyway).
_DEFAULT_SD = {"phi": 2 * math.pi / 4096 / math.sqrt(12.0), "phi_dot": 1e-2, "pose": (1e-3, 1e-3, 1e-3),
               "twist": (1e-2, 1e-2, 1e-2), "yaw_rate": 1e-2}


# Segment length of the automatic multiple shooting (segments=None) [s].
AUTO_SEGMENT_S = 1.0


# Continuity sd of multiple shooting, relative to the noise sd of the channel.
CONTINUITY_REL = 1.0


# Sample intervals equal to within this (relative to their mean) count as uniform: the fit then
# integrates with one step, their mean; otherwise on the recorded sample times, step by step.
UNIFORM_RTOL = 1e-6


def _sample_steps(rec, i):
    """The integration steps of a recording: its sample interval [s] (a float) when the
    sample times are uniform to :data:`UNIFORM_RTOL`, else the (N-1,) intervals
    ``t_k+1 - t_k`` [s] themselves (each step of the simulation spans one interval)."""
    if rec.n < 3:
        raise ValueError(f"recording {i}: output-error fitting needs at least 3 samples, got {rec.n}")
    d = np.diff(np.asarray(rec.t, dtype=np.float64))
    if not np.all(d > 0):
        row = int(np.argmin(d))
        raise ValueError(f"recording {i}: t must be strictly increasing; row {row + 2} (t = {rec.t[row + 1]:g} s) "
                         f"does not follow row {row + 1} (t = {rec.t[row]:g} s)")
    if np.all(np.abs(d - d.mean()) <= UNIFORM_RTOL * d.mean()):
        return float(d.mean())
    return d


def _mean_step(dt) -> float:
    """The mean sample interval [s] of :func:`_sample_steps`'s result."""
    return float(dt) if np.ndim(dt) == 0 else float(np.mean(dt))


def _geometry(rec, i) -> np.ndarray:
    """(6,) ``[R, r, s_x, s_y, g, lateral_gain]`` of recording ``i`` (the gain: :func:`mecjax.recording.lateral_gain_of`)."""
    from mecjax.recording import lateral_gain_of

    missing = [k for k in GEOMETRY[:5] if k not in rec.geometry]
    if missing:
        raise ValueError(f"recording {i}: geometry is missing {missing} (give them in the JSON sidecar)")
    return np.array([rec.geometry[k] for k in GEOMETRY[:5]] + [lateral_gain_of(rec.geometry)[0]], dtype=np.float64)


def parse_noise(items) -> dict:
    """``--noise`` values -> output error's ``weights``: the noise sd per motion group.

    Args:
        items: strings ``GROUP=SD`` or ``GROUP=SD1,SD2,...`` with ``GROUP`` one of
            ``phi`` (4 wheels) [rad], ``phi_dot`` (4) [rad/s], ``pose`` (``x, y,
            beta``: 3) [m, m, rad], ``twist`` (odometry's body-frame ``v_x, v_y,
            beta_dot``: 3) [m/s, m/s, rad/s], ``yaw_rate`` (a gyro: 1) [rad/s]; one
            number applies to the whole group. E.g.
            ``["pose=0.005,0.005,0.01", "twist=0.02,0.02,0.05", "phi=4e-4"]``.

    Returns:
        dict group -> float or tuple of floats, e.g. ``{"pose": (0.005, 0.005, 0.01), "phi": 0.0004}``.

    Raises:
        ValueError: naming the item: not ``GROUP=VALUES``, an unknown or repeated group,
            the wrong count, or a value that is not a positive finite number.
    """
    out = {}
    for item in items or ():
        name, sep, values = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--noise expects GROUP=SD or GROUP=SD1,SD2,... (GROUP one of {', '.join(_GROUPS)}), "
                             f"got {item!r}")
        if name not in _GROUPS:
            raise ValueError(f"--noise {item}: unknown motion group {name!r}; expected one of {', '.join(_GROUPS)}")
        if name in out:
            raise ValueError(f"--noise names {name} twice")
        n = _GROUPS[name].stop - _GROUPS[name].start
        parts = [v.strip() for v in values.split(",")]
        if len(parts) not in (1, n):
            raise ValueError(f"--noise {item}: {name} takes 1 or {n} standard deviations, got {len(parts)}")
        vals = []
        for j, v in enumerate(parts):
            try:
                x = float(v)
            except ValueError:
                raise ValueError(f"--noise {item}: value {j + 1} ({v!r}) is not a number") from None
            if not math.isfinite(x) or x <= 0:
                raise ValueError(f"--noise {item}: value {j + 1} ({v}) must be a positive finite standard deviation")
            vals.append(x)
        out[name] = vals[0] if len(vals) == 1 else tuple(vals)
    return out


def _noise_sd(rec, weights, i) -> dict:
    """Noise sd per motion group: the caller's ``weights``, else the recording's
    ``meta["noise"]``, else the data's (:mod:`identification.noise_level`), else defaults."""
    return _noise_levels(rec, weights, i)[0]


# Channel names of the motion groups, for the notes of the noise levels.
_CHANNELS = {"phi": ("wheel 1", "wheel 2", "wheel 3", "wheel 4"),
             "phi_dot": ("wheel 1", "wheel 2", "wheel 3", "wheel 4"), "pose": ("x", "y", "beta"),
             "twist": ("v_x", "v_y", "beta_dot"), "yaw_rate": ("yaw rate",)}


def _noise_levels(rec, weights, i):
    """``(sd, source, info)``: the noise sd per motion group (arrays of the group's size), where each
    came from and how.

    Per group, the first of: the caller's ``weights`` (source ``"given"``), the recording's
    ``meta["noise"]`` (``"sidecar"``: ``encoder_counts``, ``phi_sd``, ``speed_sd``, ``pose_sd``,
    ``twist_sd``, ``yaw_rate_sd``: what :func:`mecjax.sensors.apply_noise` and ``mecjax simulate`` write),
    the model-free estimate from the group's own samples (``"data"``,
    :func:`identification.noise_level.recording_noise`), else :data:`_DEFAULT_SD`
    (``"default"``; a group whose estimate failed for some channels only takes the default for
    those: ``"data and default"``). ``info`` per group: ``method`` (how the data estimate was
    found) and ``note`` (why a channel fell back), for ``fit["noise"]``."""
    noise = rec.meta.get("noise", {}) if isinstance(rec.meta, dict) else {}
    noise = noise if isinstance(noise, dict) else {}
    sd = {}
    counts = noise.get("encoder_counts")
    sd["phi"] = 2 * math.pi / float(counts) / math.sqrt(12.0) if counts else noise.get("phi_sd")
    sd["phi_dot"] = noise.get("speed_sd")
    pose_sd = noise.get("pose_sd")
    sd["pose"] = tuple(pose_sd) if pose_sd is not None and np.any(np.asarray(pose_sd) > 0) else None
    twist_sd = noise.get("twist_sd")
    sd["twist"] = tuple(twist_sd) if twist_sd is not None and np.any(np.asarray(twist_sd) > 0) else None
    sd["yaw_rate"] = noise.get("yaw_rate_sd")
    for k in sd:
        if sd[k] is not None and np.all(np.asarray(sd[k]) == 0):
            sd[k] = None
    source = {k: "sidecar" for k, v in sd.items() if v is not None}
    info = {}
    for k, v in (weights or {}).items():
        if k not in _GROUPS:
            raise ValueError(f"weights: unknown motion group {k!r}; expected one of {tuple(_GROUPS)}")
        sd[k] = v
        source[k] = "given"
    from ..noise_level import recording_noise

    todo = [k for k in _GROUPS if sd.get(k) is None and getattr(rec, k, None) is not None]
    for k, level in (recording_noise(rec, todo) if todo else {}).items():
        if not level.ok.any():
            notes = level.note if len(set(level.note)) > 1 else level.note[:1]
            names = _CHANNELS[k] if len(notes) > 1 else ("",)
            info[k] = {"note": "; ".join(f"{c}: {n}" if c else n for c, n in zip(names, notes))
                               + " (the default level is used)"}
            continue
        default = np.broadcast_to(np.asarray(_DEFAULT_SD[k], np.float64), level.sd.shape)
        sd[k] = tuple(np.where(level.ok, level.sd, default))
        source[k] = "data" if level.ok.all() else "data and default"
        info[k] = {"method": ", ".join(f"{c}: {_method_text(level, j)}" for j, c in enumerate(_CHANNELS[k]))}
        if not level.ok.all():
            info[k]["note"] = "; ".join(f"{c}: {n} (the default level is used)"
                                        for c, n, ok in zip(_CHANNELS[k], level.note, level.ok) if not ok)
    out = {}
    for k in _GROUPS:
        v = sd.get(k)
        if v is None:
            v, source[k] = _DEFAULT_SD[k], "default"
        n = _GROUPS[k].stop - _GROUPS[k].start
        arr = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) if np.ndim(v) == 0 else np.asarray(v, float)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"recording {i}: noise sd of {k!r} must be positive and finite with {n} entries, got {v!r}")
        out[k] = arr
    return out, {k: source[k] for k in _GROUPS}, info


def _method_text(level, j) -> str:
    """How channel ``j`` of a :class:`~identification.noise_level.NoiseLevel` was found, in words."""
    if not level.ok[j]:
        return "default"
    if level.method[j] == "quantisation":
        return f"quantisation step {level.quantum[j]:.6g} / sqrt(12)"
    return f"differences of order {level.order[j]}"


# Output error's weights="auto": the groups left at the default (no given, recorded or data-estimated
# level) take the RMS of their residuals at a first fit's optimum as their noise sd.
NOISE_AUTO = "auto"


def _noise_from_residuals(residuals, recs) -> list:
    """Per recording, the noise sd of its ``"default"`` groups from the residuals at an optimum.

    Args:
        residuals: per recording, the weighted residuals (K, Ls, 15) at the start.
        recs: the prepared recordings (:class:`_Rec`) the residuals belong to.

    Returns:
        per recording a dict group -> sd: one number for ``phi`` [rad] and ``phi_dot``
        [rad/s] (pooled over the wheels) and ``yaw_rate`` [rad/s], three for ``pose``
        [m, m, rad] and ``twist`` [m/s, m/s, rad/s] (per channel); a group whose
        residuals are all zero keeps its default.
    """
    out = []
    for r, res in zip(recs, residuals):
        found = {}
        for name, sl in _GROUPS.items():
            w = r.w[..., sl]
            if r.noise_source[name] != "default" or not np.any(w > 0):
                continue
            e = np.where(w > 0, res[..., sl] / np.where(w > 0, w, 1.0), 0.0).reshape(-1, w.shape[-1])
            m = (w > 0).reshape(-1, w.shape[-1])
            if name in ("pose", "twist"):
                rms = np.sqrt(np.sum(e**2, axis=0) / np.maximum(np.sum(m, axis=0), 1))
                sd = tuple(float(x) for x in rms) if np.all(rms > 0) and np.all(np.isfinite(rms)) else None
            else:
                rms = float(np.sqrt(np.sum(e**2) / max(int(np.sum(m)), 1)))
                sd = rms if rms > 0 and math.isfinite(rms) else None
            if sd is not None:
                found[name] = sd
        out.append(found)
    return out


def _smooth_speed(phi, k, dt, half=5, t=None):
    """Rates (columns of ``phi``) at sample ``k`` from a local linear fit over ``2 half + 1`` samples:
    at the uniform interval ``dt`` [s], or at the sample times ``t`` (N,) [s] where given."""
    lo, hi = max(0, k - half), min(phi.shape[0], k + half + 1)
    if hi - lo < 2:
        return np.zeros(phi.shape[1])
    tt = (np.arange(lo, hi) - k) * dt if t is None else np.asarray(t[lo:hi], np.float64) - float(t[k])
    A = np.stack([np.ones_like(tt), tt], axis=1)
    coef, *_ = np.linalg.lstsq(A, phi[lo:hi], rcond=None)
    return coef[1]


@jax.jit
def _kinematic_matrices(params):
    """``J_od`` (3, 4) and ``J`` (4, 3) of ``params``, in one compiled call."""
    return kinematics.J_od(params), kinematics.J(params)


def _initial_states(rec, model, starts, dt, params) -> np.ndarray:
    """Native initial states (K, ns) at the given sample indices, from the data (``dt``: as
    :func:`_sample_steps` returns it; rates are fitted on the sample times where they are irregular)."""
    t = None if np.ndim(dt) == 0 else np.asarray(rec.t, np.float64)
    ns = _n_state(model)
    sp, sv, sq = _state_slices(model)
    S = np.zeros((len(starts), ns))
    pose = rec.unwrapped_pose()
    Jod, Jm = (np.asarray(a) for a in _kinematic_matrices(params))
    for j, k in enumerate(starts):
        if rec.phi is not None:
            S[j, sp] = rec.phi[k]
        if pose is not None:
            S[j, sq] = pose[k]
        if rec.phi_dot is not None:
            w = rec.phi_dot[k]
        elif rec.twist is not None:  # odometry: the body velocity itself
            w = Jm @ np.asarray(rec.twist[k], dtype=np.float64)
        elif rec.phi is not None:
            w = _smooth_speed(rec.phi, k, dt, t=t)
        else:
            vw = _smooth_speed(pose, k, dt, t=t)
            w = Jm @ np.asarray(kinematics.world_to_body(pose[k, 2], vw))
        S[j, sv] = Jod @ w if model == "rigid" else w
    return S


class _Rec(NamedTuple):
    """One recording, cut into K equal segments of Ls samples (padded, weight 0)."""

    tau: np.ndarray  # (K, Ls, 4)
    y: np.ndarray  # (K, Ls, 15)
    w: np.ndarray  # (K, Ls, 15)
    S0: np.ndarray  # (K, ns)
    free_state: np.ndarray  # (ns,) bool
    wc: np.ndarray  # (ns,) continuity weights
    geometry: np.ndarray  # (6,) [R, r, s_x, s_y, g, lateral_gain]
    dt: object  # the step [s]: a float (uniform sample times), or (K, Ls) per step (the recorded intervals)
    n_obs: int
    torque_var: float  # known torque noise variance [N^2 m^2] (0: unknown / none)
    noise_sd: dict | None = None  # per motion group, the noise sd (group size,) the weights are 1 / of
    noise_source: dict | None = None  # per motion group, where noise_sd came from (see _noise_levels)
    noise_info: dict | None = None  # per motion group, how a data estimate was found / why it fell back
    actuator: tuple | None = None  # (kind, zero_power) when simulated through sub-steps (tau is then (Micro, motor
    # map), see .inputs); None: the torques above, on the sample steps dt
    input_noise: tuple | None = None  # with actuator: (Sources, direction) of the input noise (see .inputs.setup);
    # torque_var is then the variance of one input sample's channel (torque, current) or of the supply voltage


def _segment_steps(d, K, Ls) -> np.ndarray:
    """The (K, Ls) steps [s] of K segments of Ls samples: step ``k`` of segment ``j`` spans the
    interval from sample ``j Ls + k`` to the next; past the data the last interval is repeated."""
    steps = np.empty(K * Ls)
    steps[: d.shape[0]] = d
    steps[d.shape[0]:] = d[-1]
    return steps.reshape(K, Ls)


def _torque_sd(rec, torque_sd, i) -> float:
    """The torque noise sd [N m]: the caller's, else the recording's ``meta["noise"]``, else 0."""
    if torque_sd is None:
        noise = rec.meta.get("noise") if isinstance(rec.meta, dict) else None
        torque_sd = (noise or {}).get("torque_sd_total", 0.0) if isinstance(noise, dict) else 0.0
    v = float(np.broadcast_to(np.asarray(torque_sd, float), (max(i + 1, 1),))[i]) if np.ndim(torque_sd) else float(torque_sd)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"torque_sd of recording {i} must be a finite non-negative sd [N m], got {torque_sd!r}")
    return v


def _resolve_hold(recs, hold) -> str:
    """The torque hold of the fit (one for all recordings), see :func:`fit_output_error`."""
    if hold in HOLDS:
        return hold
    if hold != "auto":
        raise ValueError(f"hold must be 'auto' or one of {HOLDS}, got {hold!r}")
    found = {_input_hold(r) for r in recs}
    if len(found) != 1 or not found <= set(HOLDS):
        raise ValueError(f"hold: the recordings' torques are held differently ({sorted(found)}); pass hold= explicitly")
    return found.pop()


def _input_hold(rec) -> str:
    """How a recording's input samples act between samples (:func:`.inputs.input_hold`)."""
    from .inputs import input_hold

    return input_hold(rec)


def _prepare(rec, i, model, segments, weights, ref_params, torque_sd=None, hold="zoh") -> _Rec:
    dt = _sample_steps(rec, i)
    geometry = _geometry(rec, i)
    if not set(rec.motion_groups) - {"yaw_rate"}:
        raise ValueError(f"recording {i}: needs at least one motion group that determines the motion (phi, phi_dot, "
                         "pose or twist; yaw_rate alone gives the heading rate only)")
    N = rec.n
    if segments is None:  # automatic: one segment per AUTO_SEGMENT_S of recording
        K = max(1, int(round((rec.t[-1] - rec.t[0]) / AUTO_SEGMENT_S)))
    else:
        K = int(segments) if not isinstance(segments, bool) else 0
        if K != segments or K < 1:
            raise ValueError(f"segments must be None or a positive integer, got {segments!r}")
    Ls = -(-N // K)
    if Ls < 2:
        raise ValueError(f"recording {i}: {K} segments of {N} samples leave fewer than 2 samples per segment")
    K = -(-N // Ls)
    total = K * Ls
    sd, sources, noise_info = _noise_levels(rec, weights, i)
    y = np.zeros((total, _N_OUT))
    w = np.zeros((total, _N_OUT))
    pose = rec.unwrapped_pose()
    yaw = None if rec.yaw_rate is None else np.asarray(rec.yaw_rate, np.float64)[:, None]
    for name, arr in (("phi", rec.phi), ("phi_dot", rec.phi_dot), ("pose", pose), ("twist", rec.twist),
                      ("yaw_rate", yaw)):
        if arr is not None:
            y[:N, _GROUPS[name]] = arr
            w[:N, _GROUPS[name]] = 1.0 / sd[name]
    # stale rows (motion repeated while the inputs changed, mecjax.recording.stale_rows): missing
    from mecjax.recording import stale_rows

    w[stale_rows(rec)] = 0.0
    # torques per segment: Ls samples held (zoh), or Ls + 1 interpolated (linear, the last one
    # shared with the next segment); beyond the data the last sample is repeated (weight 0 there)
    extra = 1 if hold == "linear" else 0
    tau = np.empty((total + extra, 4))
    tau[:N] = rec.tau if rec.tau is not None else 0.0  # current, duty: sub-steps instead (see .inputs)
    tau[N:] = tau[N - 1]
    starts = list(range(0, total, Ls))
    ns = _n_state(model)
    sp, sv, sq = _state_slices(model)
    free_state = np.zeros(ns, bool)
    free_state[sv] = True
    free_state[sp] = rec.phi is not None
    free_state[sq] = pose is not None
    # continuity sd: a small fraction of one sample's noise in each native coordinate
    wc = np.zeros(ns)
    rho = geometry[0] + geometry[1]
    L = geometry[2] / geometry[5] + geometry[3]
    speed_sd = min(float(np.min(sd["phi_dot"])), float(np.min(sd["phi"])) / _mean_step(dt))
    wc[sp] = 1.0 / (CONTINUITY_REL * sd["phi"])
    wc[sq] = 1.0 / (CONTINUITY_REL * sd["pose"])
    if model == "rigid":
        wc[sv] = 1.0 / (CONTINUITY_REL * speed_sd * rho * np.array([0.5, 0.5, 0.5 / L]))
    else:
        wc[sv] = 1.0 / (CONTINUITY_REL * speed_sd)
    wc = wc * free_state
    return _Rec(
        tau=np.stack([tau[k * Ls : k * Ls + Ls + extra] for k in range(K)]),
        y=y.reshape(K, Ls, _N_OUT),
        w=w.reshape(K, Ls, _N_OUT),
        S0=_initial_states(rec, model, starts, dt, ref_params),
        free_state=free_state,
        wc=wc,
        geometry=geometry,
        dt=dt if np.ndim(dt) == 0 else _segment_steps(dt, K, Ls),
        n_obs=int(np.count_nonzero(w)),
        torque_var=_torque_sd(rec, torque_sd, i) ** 2,
        noise_sd=sd,
        noise_source=sources,
        noise_info=noise_info,
    )


def _check_motion(recs_in):
    for i, rec in enumerate(recs_in):
        arrays = [a for a in (rec.phi, rec.phi_dot, rec.pose, rec.twist, rec.yaw_rate) if a is not None]
        moving = any(np.any(np.abs(np.asarray(a) - np.asarray(a)[0]) > 0) for a in arrays)
        if not moving and not np.any(np.asarray(rec.inputs) != 0):
            raise ValueError(
                f"recording {i}: no excitation: the inputs are zero and the motion constant throughout, "
                "so it determines no parameter")
