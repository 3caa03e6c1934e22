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

GEOMETRY = ("R", "r", "s_x", "s_y", "g")


# Default noise levels [SI] when neither the caller nor the recording's meta
# gives one (the fit itself does not need them; the covariance is rescaled by
# the a-posteriori variance factor anyway).
_DEFAULT_SD = {"phi": 2 * math.pi / 4096 / math.sqrt(12.0), "phi_dot": 1e-2, "pose": (1e-3, 1e-3, 1e-3)}


# Segment length of the automatic multiple shooting (segments=None) [s].
AUTO_SEGMENT_S = 1.0


# Continuity sd of multiple shooting, relative to the noise sd of the channel.
CONTINUITY_REL = 1.0


def _uniform_dt(rec, i) -> float:
    if rec.n < 3:
        raise ValueError(f"recording {i}: output-error fitting needs at least 3 samples, got {rec.n}")
    d = np.diff(rec.t)
    if np.any(np.abs(d - d.mean()) > 1e-6 * d.mean()):
        row = int(np.argmax(np.abs(d - d.mean())))
        raise ValueError(
            f"recording {i}: output-error fitting needs uniformly sampled t; interval at row {row + 1} is "
            f"{d[row]:g} s, the mean is {d.mean():g} s (resample the log first)"
        )
    return float(d.mean())


def _geometry(rec, i) -> np.ndarray:
    missing = [k for k in GEOMETRY if k not in rec.geometry]
    if missing:
        raise ValueError(f"recording {i}: geometry is missing {missing} (give them in the JSON sidecar)")
    return np.array([rec.geometry[k] for k in GEOMETRY], dtype=np.float64)


def _noise_sd(rec, weights, i) -> dict:
    """Noise sd per motion group: the caller's ``weights``, else the
    recording's ``meta["noise"]``, else defaults."""
    noise = rec.meta.get("noise", {}) if isinstance(rec.meta, dict) else {}
    noise = noise if isinstance(noise, dict) else {}
    sd = {}
    counts = noise.get("encoder_counts")
    sd["phi"] = 2 * math.pi / float(counts) / math.sqrt(12.0) if counts else noise.get("phi_sd")
    sd["phi_dot"] = noise.get("speed_sd")
    pose_sd = noise.get("pose_sd")
    sd["pose"] = tuple(pose_sd) if pose_sd is not None and np.any(np.asarray(pose_sd) > 0) else None
    for k in sd:
        if sd[k] is not None and np.all(np.asarray(sd[k]) == 0):
            sd[k] = None
    for k, v in (weights or {}).items():
        if k not in _GROUPS:
            raise ValueError(f"weights: unknown motion group {k!r}; expected one of {tuple(_GROUPS)}")
        sd[k] = v
    out = {}
    for k in _GROUPS:
        v = sd.get(k)
        v = _DEFAULT_SD[k] if v is None else v
        n = _GROUPS[k].stop - _GROUPS[k].start
        arr = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) if np.ndim(v) == 0 else np.asarray(v, float)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"recording {i}: noise sd of {k!r} must be positive and finite with {n} entries, got {v!r}")
        out[k] = arr
    return out


def _smooth_speed(phi, k, dt, half=5):
    """Wheel speeds (4,) at sample ``k`` from a local linear fit of the angles."""
    lo, hi = max(0, k - half), min(phi.shape[0], k + half + 1)
    if hi - lo < 2:
        return np.zeros(4)
    tt = (np.arange(lo, hi) - k) * dt
    A = np.stack([np.ones_like(tt), tt], axis=1)
    coef, *_ = np.linalg.lstsq(A, phi[lo:hi], rcond=None)
    return coef[1]


@jax.jit
def _kinematic_matrices(params):
    """``J_od`` (3, 4) and ``J`` (4, 3) of ``params``, in one compiled call."""
    return kinematics.J_od(params), kinematics.J(params)


def _initial_states(rec, model, starts, dt, params) -> np.ndarray:
    """Native initial states (K, ns) at the given sample indices, from the data."""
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
        elif rec.phi is not None:
            w = _smooth_speed(rec.phi, k, dt)
        else:
            vw = _smooth_speed(pose, k, dt)
            w = Jm @ np.asarray(kinematics.world_to_body(pose[k, 2], vw))
        S[j, sv] = Jod @ w if model == "rigid" else w
    return S


class _Rec(NamedTuple):
    """One recording, cut into K equal segments of Ls samples (padded, weight 0)."""

    tau: np.ndarray  # (K, Ls, 4)
    y: np.ndarray  # (K, Ls, 11)
    w: np.ndarray  # (K, Ls, 11)
    S0: np.ndarray  # (K, ns)
    free_state: np.ndarray  # (ns,) bool
    wc: np.ndarray  # (ns,) continuity weights
    geometry: np.ndarray  # (5,)
    dt: float
    n_obs: int
    torque_var: float  # known torque noise variance [N^2 m^2] (0: unknown / none)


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
    found = {r.torque_hold for r in recs}
    if len(found) != 1 or not found <= set(HOLDS):
        raise ValueError(f"hold: the recordings' torques are held differently ({sorted(found)}); pass hold= explicitly")
    return found.pop()


def _prepare(rec, i, model, segments, weights, ref_params, torque_sd=None, hold="zoh") -> _Rec:
    dt = _uniform_dt(rec, i)
    geometry = _geometry(rec, i)
    if not rec.groups:
        raise ValueError(f"recording {i}: needs at least one motion group (phi, phi_dot or pose)")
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
    sd = _noise_sd(rec, weights, i)
    y = np.zeros((total, _N_OUT))
    w = np.zeros((total, _N_OUT))
    pose = rec.unwrapped_pose()
    for name, arr in (("phi", rec.phi), ("phi_dot", rec.phi_dot), ("pose", pose)):
        if arr is not None:
            y[:N, _GROUPS[name]] = arr
            w[:N, _GROUPS[name]] = 1.0 / sd[name]
    # torques per segment: Ls samples held (zoh), or Ls + 1 interpolated (linear, the last one
    # shared with the next segment); beyond the data the last sample is repeated (weight 0 there)
    extra = 1 if hold == "linear" else 0
    tau = np.empty((total + extra, 4))
    tau[:N] = rec.tau
    tau[N:] = rec.tau[-1]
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
    L = geometry[2] + geometry[3]
    speed_sd = min(float(np.min(sd["phi_dot"])), float(np.min(sd["phi"])) / dt)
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
        dt=dt,
        n_obs=int(np.count_nonzero(w)),
        torque_var=_torque_sd(rec, torque_sd, i) ** 2,
    )


def _check_motion(recs_in):
    for i, rec in enumerate(recs_in):
        arrays = [a for a in (rec.phi, rec.phi_dot, rec.pose) if a is not None]
        moving = any(np.any(np.abs(np.asarray(a) - np.asarray(a)[0]) > 0) for a in arrays)
        if not moving and not np.any(np.asarray(rec.tau) != 0):
            raise ValueError(
                f"recording {i}: no excitation: the torques are zero and the motion constant throughout, "
                "so it determines no parameter")
