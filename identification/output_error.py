"""Output-error (simulation-error) identification.

The model is simulated from the recorded wheel torques (zero-order hold, what
a log records: ``tau_k`` acts over ``[t_k, t_k+1)``) with
:func:`mecjax.rollout`, and its parameters are chosen to minimise the
weighted mismatch between the simulated and the recorded motion (wheel angles
``phi``, wheel speeds ``phi_dot`` and/or the pose ``x, y, beta``, whichever
the recording has), each channel divided by its noise standard deviation::

    cost(theta, s) = 1/2 sum_k |(y_k - y_model(t_k; theta, s)) / sigma|^2
                   + 1/2 sum_j |(x_end,j - s_j+1) / sigma_c|^2

The free quantities are parameterised by the logarithms of the free linear
coordinates ``m_pc, I_pc, I_k, m_pc f`` (all four with nothing fixed), so
every iterate is physical by construction: ``m_pc, I_pc, I_k, f > 0``.

Undetermined directions are held, not wandered along. At the start the
information of the log-parameters (initial states marginalised) is
eigen-decomposed; a direction is held at its start value (least squares by
default) when it is structural (the paper model's ``I_k`` at fixed ``m_e, I_e,
m_pc f`` without counter-spinning wheels, :data:`COUNTER_SPIN_MIN`), has
(numerically) no information (eigenvalue below :data:`INFO_RTOL` of the
largest), or a standard deviation above :data:`REL_SD_MAX` (its 95 % interval
wider than the value) at the start's variance factor. If the optimum's
covariance finds a further such direction, it is held too and the fit redone
from the start. Levenberg-Marquardt moves only in the other directions; the
report names what is determined.

Covariance: with at least 10 segments (``identification.uncertainty.MIN_CLUSTERS``)
the cluster-robust sandwich over the segments, at least as large as the
model-based one (:func:`_covariance`); ``fit["variance_factor"]`` (``2 cost /
dof``, about 1 when the model explains the data to the given noise levels)
and ``fit["groups"]`` per motion group; above 4 a warning. The dynamics of
both models depend on the masses and inertias only through
``m_pc = m_p + 4 m_k`` and ``I_pc = I_pzp + 4 I_kzp`` (3.7)-(3.8), so those are
what can be estimated.

Multiple shooting: a recording can be split into ``segments``, each simulated
from its own initial state ``s_j`` (estimated, initialised from the data),
with continuity penalties (second sum, ``sigma_c`` small) between the end of
one segment and the start of the next. Short segments keep the sensitivities
of long logs bounded and the residuals of errors-in-the-torques short-lived.

The default optimiser is Levenberg-Marquardt on the residual Jacobian, which
forward mode (``jax.jvp`` pushed along the few parameter directions, vmapped
over segments) gives at the cost of a few rollouts (the columns of the
initial wheel angles and position need none: the motion depends on them
additively); the normal equations are
assembled from per-segment blocks, so memory grows with the segment length,
not with the number of parameters times samples. ``method="lbfgs"`` or
``"adam"`` uses optax on the same cost with reverse-mode gradients
(preconditioned by the Gauss-Newton diagonal); see the benchmark in
``docs/identification_study.md`` for why LM is the default.

Uncertainty at the optimum comes from the Gauss-Newton information
``J^T J`` (the residuals are already divided by the noise levels, so this is
the Fisher information): the Cramer-Rao bound at the given noise levels is
its inverse; the reported covariance scales it by the a-posteriori variance
factor ``2 cost / (n - p)``.
"""

from __future__ import annotations

import functools
import math
import sys
import time
import warnings
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mecjax import kinematics
from mecjax.params import RobotParams, check_model
from mecjax.fixed_step import HOLDS, rollout

from .lumped import LumpedParams
from .result import REPORTED, Estimate, ParameterEstimate

__all__ = ["fit_output_error", "PHYSICAL", "METHODS", "simulate_outputs"]

# The physical quantities the models depend on (besides the known geometry).
PHYSICAL = ("m_pc", "I_pc", "I_k", "f")
METHODS = ("lm", "lbfgs", "adam")
GEOMETRY = ("R", "r", "s_x", "s_y", "g")
# Output channels, in this order: phi (4), phi_dot (4), pose (3).
_GROUPS = {"phi": slice(0, 4), "phi_dot": slice(4, 8), "pose": slice(8, 11)}
_N_OUT = 11
# Default noise levels [SI] when neither the caller nor the recording's meta
# gives one (the fit itself does not need them; the covariance is rescaled by
# the a-posteriori variance factor anyway).
_DEFAULT_SD = {"phi": 2 * math.pi / 4096 / math.sqrt(12.0), "phi_dot": 1e-2, "pose": (1e-3, 1e-3, 1e-3)}
# Segment length of the automatic multiple shooting (segments=None) [s].
AUTO_SEGMENT_S = 1.0
# Continuity sd of multiple shooting, relative to the noise sd of the channel.
CONTINUITY_REL = 1.0


# ----------------------------------------------------------------------------
# The model as a function of (log-parameters, initial state)


def _robot(geometry, q) -> RobotParams:
    """A :class:`RobotParams` with the given ``geometry`` (5,) ``[R, r, s_x, s_y, g]``
    and linear coordinates ``q`` (4,) ``[m_pc, I_pc, I_k, m_pc f]``
    (:class:`identification.lumped.LumpedParams`, nominal split of ``m_pc``, ``I_pc``:
    neither model depends on it)."""
    return LumpedParams.from_linear(q, geometry).to_robot()


def _n_state(model: str) -> int:
    """Size of the native initial-state vector: ``[phi (4), v (3 rigid: v_body; 4 paper: phi_dot), pose (3)]``."""
    return 10 if model == "rigid" else 11


def _state_slices(model: str):
    nv = 3 if model == "rigid" else 4
    return slice(0, 4), slice(4, 4 + nv), slice(4 + nv, 7 + nv)


def _state_from_native(params, model, s):
    from mecjax.state import State

    sp, sv, sq = _state_slices(model)
    v = s[sv]
    phi_dot = kinematics.inverse(params, v) if model == "rigid" else v
    return State(s[sq], s[sp], phi_dot)


def _native_from(params, model, phi, phi_dot, pose):
    v = kinematics.J_od(params) @ phi_dot if model == "rigid" else phi_dot
    return jnp.concatenate([phi, v, pose])


def _linear(z, lin):
    """Linear coordinates ``q = M exp(z) + c`` (4,) of the log-coordinates ``z``."""
    M, c = lin
    return M @ jnp.exp(z) + c


_linear_jit = jax.jit(_linear)  # for the estimate's reporting: one compilation, not one per primitive


# XLA's CPU compiler spends most of a fit's compile time generating code for the
# rollout's fused kernels; its older loop emitters do the same work in about 60 %
# of the time and give the same kernels' speed (the results agree to 1e-12).
_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def _jit(fn=None, *, static_argnames=()):
    """``jax.jit`` compiled with :data:`_CPU_COMPILER_OPTIONS` on the CPU backend
    (plain ``jax.jit`` elsewhere, or where this XLA does not know the options)."""
    if fn is None:
        return functools.partial(_jit, static_argnames=static_argnames)
    plain = jax.jit(fn, static_argnames=static_argnames)
    quick = jax.jit(fn, static_argnames=static_argnames, compiler_options=_CPU_COMPILER_OPTIONS)
    state = {"options": True}

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if state["options"] and jax.default_backend() == "cpu":
            try:
                return quick(*args, **kwargs)
            except jax.errors.JaxRuntimeError as exc:
                if "compile option" not in str(exc):
                    raise
                state["options"] = False
        return plain(*args, **kwargs)

    return call


def _segment(z, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh"):
    """Weighted residuals (Ls, 11) of one segment and its end state (native)."""
    params = _robot(geometry, _linear(z, lin))
    traj = rollout(params, _state_from_native(params, model, s), tau, dt, model=model, method=method,
                   hold=hold, sign=sign, slope=slope)
    pred = jnp.concatenate([traj.phi[:-1], traj.phi_dot[:-1], traj.pose[:-1]], axis=1)
    r = (pred - y) * w
    end = _native_from(params, model, traj.phi[-1], traj.phi_dot[-1], traj.pose[-1])
    return r, end


def _segments(z, S, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold="zoh"):
    """Weighted residuals (K, Ls, 11) and end states (K, ns) of a recording's K segments.

    ``jax.vmap`` of :func:`_segment` over the segments. (The natively batched
    :func:`mecjax.rollout`, with the segments as its batch, gives the same
    results, but inside the fit's forward-mode Jacobian it compiled about
    0.3 s slower and ran no faster for the 30 segments of a 30 s, 1 kHz
    recording.)
    """
    return jax.vmap(lambda s, a, b, c: _segment(z, s, a, b, c, geometry, dt, slope, model, method, sign, lin, hold))(
        S, tau, y, w)


def _additive(model):
    """The native state coordinates that enter the motion additively, and their output
    channels: the wheel angles ``phi`` and the position ``x, y``. Neither model's
    dynamics depends on them (nor does any integrator's step), so a segment's
    simulated ``phi`` and ``x, y`` move one-for-one with their initial values and
    nothing else does: their Jacobian columns are the residual weights, exactly."""
    sp, _, sq = _state_slices(model)
    return np.r_[sp.start:sp.stop, sq.start, sq.start + 1], np.r_[_GROUPS["phi"], 8, 9]


def _directions(p, S, model):
    """The forward-mode tangent directions of the block variables ``[theta, s_k]``
    (``P = p + ns``) that are not :func:`_additive`: one per log-parameter and one
    per state coordinate, that coordinate of every segment at once (segment
    ``k`` depends on its own initial state only, so one tangent gives every
    segment's column).

    Returns:
        ``computed`` (n,) those variables' indices among the ``P``, and the
        directions ``d_theta`` (n, p) and ``d_S`` (n, K, ns).
    """
    computed = np.setdiff1d(np.arange(p + S.shape[1]), p + _additive(model)[0])
    eye = jnp.eye(p + S.shape[1], dtype=S.dtype)[computed]
    return computed, eye[:, :p], jnp.broadcast_to(eye[:, None, p:], (len(computed),) + S.shape)


def _tangents(theta_free, S, model, fn):
    """``fn(theta, S) = (residuals (K, Ls, 11), end states (K, ns))`` and their
    derivatives along :func:`_directions` (tangent axis last).

    Returns:
        ``(r, end), (J_r, J_end), computed``.
    """
    computed, d_theta, d_S = _directions(theta_free.shape[0], S, model)
    out = jax.vmap(lambda a, b: jax.jvp(fn, (theta_free, S), (a, b)), out_axes=(None, -1))(d_theta, d_S)
    return out + (computed,)


def _full_residual_jacobian(Jc, computed, w, model, p):
    """The residuals' Jacobian (K, Ls, 11, P) with respect to ``[theta, s_k]``: the
    tangents ``Jc`` (K, Ls, 11, n) in the ``computed`` columns, and the
    :func:`_additive` coordinates' columns, the weights of their channels."""
    additive, channels = _additive(model)
    Jr = jnp.zeros(Jc.shape[:-1] + (p + _n_state(model),), Jc.dtype).at[..., computed].set(Jc)
    return Jr.at[:, :, channels, p + additive].set(w[:, :, channels].astype(Jc.dtype))


@_jit(static_argnames=("model", "method", "sign", "hold"))
def _blocks(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold):
    """Per-segment normal-equation blocks by forward mode.

    Returns ``A`` (K, P, P), ``g`` (K, P), ``cost`` (K,), ``end`` (K, ns),
    ``J_end`` (K, ns, P) and the residuals (K, Ls, 11), with ``P = p + ns`` the
    (free physical, state) variables.
    """
    def f(th, s):
        return _segments(th, s, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold)

    (r, end), (Jc, Jec), computed = _tangents(theta_free, S, model, f)
    p, (K, ns) = theta_free.shape[0], S.shape
    # the additive coordinates' columns are the weights of their channels: J_a[k, t, c_j, j] = w[k, t, c_j]
    additive, channels = _additive(model)
    wa = w[:, :, channels].astype(r.dtype)  # (K, Ls, n_a)
    cross = jnp.einsum("ktjp,ktj->kpj", Jc[:, :, channels], wa)  # (K, n_c, n_a)
    A = jnp.concatenate([
        jnp.concatenate([jnp.einsum("ktcp,ktcq->kpq", Jc, Jc), cross], axis=2),
        jnp.concatenate([jnp.swapaxes(cross, 1, 2), jax.vmap(jnp.diag)(jnp.sum(wa**2, axis=1))], axis=2),
    ], axis=1)
    g = jnp.concatenate([jnp.einsum("ktcp,ktc->kp", Jc, r), jnp.sum(wa * r[:, :, channels], axis=1)], axis=1)
    Je = jnp.concatenate([Jec, jnp.broadcast_to(jnp.eye(ns, dtype=end.dtype)[:, additive], (K, ns, len(additive)))],
                         axis=2)
    # from the order [computed, additive] to the variables' order [theta, s]
    back = np.argsort(np.concatenate([computed, p + additive]))
    A, g, Je = A[:, back][:, :, back], g[:, back], Je[:, :, back]
    return A, g, 0.5 * jnp.sum(r**2, axis=(1, 2)), end, Je, r


@_jit(static_argnames=("model", "method", "sign", "hold"))
def _torque_blocks(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold):
    """Per-segment ``G G^T`` (K, P, P) with ``G = J^T dr/dtau`` (P, Ls*4): how white
    noise on the recorded torques moves the normal equations' right-hand side."""
    def f(th, s, tq):
        return _segments(th, s, tq, y, w, geometry, dt, slope, model, method, sign, lin, hold)[0]

    # one linearisation serves both the tangents along [theta, s] and, transposed, the cotangents on tau
    _, f_lin = jax.linearize(f, theta_free, S, tau)
    computed, d_theta, d_S = _directions(theta_free.shape[0], S, model)
    Jc = jax.vmap(lambda a, b: f_lin(a, b, jnp.zeros_like(tau)), out_axes=-1)(d_theta, d_S)
    Jr = _full_residual_jacobian(Jc, computed, w, model, theta_free.shape[0])  # (K, Ls, 11, P)
    transpose = jax.linear_transpose(lambda dtq: f_lin(jnp.zeros_like(theta_free), jnp.zeros_like(S), dtq), tau)
    G = jax.vmap(lambda ct: transpose(ct)[0])(jnp.moveaxis(Jr, -1, 0))  # (P, K, Ls, 4)
    return jnp.einsum("pkla,qkla->kpq", G, G)


@_jit(static_argnames=("model", "method", "sign", "hold"))
def _residuals(theta_free, lin, S, tau, y, w, geometry, dt, slope, *, model, method, sign, hold):
    """Weighted residuals (K, Ls, 11), end states (K, ns) and cost (K,) of all segments."""
    r, end = _segments(theta_free, S, tau, y, w, geometry, dt, slope, model, method, sign, lin, hold)
    return r, end, 0.5 * jnp.sum(r**2, axis=(1, 2))


def simulate_outputs(params: RobotParams, recording, *, model="rigid", method="rk4", sign="smooth", slope=10.0,
                     state0=None, hold="auto"):
    """Simulate a recording's motion channels from its torques.

    Args:
        params: the robot's parameters.
        recording: a :class:`mecjax.recording.Recording` (uniformly sampled).
        model, method, sign, slope: as in :func:`mecjax.rollout`.
        state0: initial :class:`~mecjax.State`; by default estimated from the
            recording's first samples.
        hold: ``"zoh"``, ``"linear"`` or ``"auto"``, as in :func:`fit_output_error`.

    Returns:
        dict ``phi`` (N, 4), ``phi_dot`` (N, 4), ``pose`` (N, 3) of the simulation
        at the recording's sample times.
    """
    check_model(model)
    dt = _uniform_dt(recording, 0)
    hold = _resolve_hold([recording], hold)
    if state0 is None:
        s0 = _initial_states(recording, model, [0], dt, params)[0]
        state0 = _state_from_native(params, model, jnp.asarray(s0))
    tau = recording.tau if hold == "linear" else recording.tau[:-1]  # N samples -> N states either way
    traj = rollout(params, state0, jnp.asarray(tau), dt, model=model, method=method, hold=hold, sign=sign,
                   slope=slope)
    return {"phi": np.asarray(traj.phi), "phi_dot": np.asarray(traj.phi_dot), "pose": np.asarray(traj.pose)}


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


# ----------------------------------------------------------------------------
# Normal equations over all recordings and segments


class _Layout(NamedTuple):
    p: int  # free physical parameters
    offsets: tuple  # per recording, index of its first state variable
    index: tuple  # per recording, (K, n_free_state) variable indices of its free states
    n_var: int


def _layout(recs, p) -> _Layout:
    offsets, index, k = [], [], p
    for r in recs:
        nf = int(r.free_state.sum())
        K = r.S0.shape[0]
        offsets.append(k)
        index.append(k + np.arange(K * nf).reshape(K, nf))
        k += K * nf
    return _Layout(p, tuple(offsets), tuple(index), k)


def _pack(theta_free, S_list, recs) -> np.ndarray:
    parts = [np.asarray(theta_free)]
    for S, r in zip(S_list, recs):
        parts.append(np.asarray(S)[:, r.free_state].reshape(-1))
    return np.concatenate(parts)


def _unpack(x, recs, S_ref, p):
    theta = np.asarray(x[:p])
    S_list, k = [], p
    for S, r in zip(S_ref, recs):
        K, nf = S.shape[0], int(r.free_state.sum())
        S = np.array(S)
        S[:, r.free_state] = x[k : k + K * nf].reshape(K, nf)
        S_list.append(S)
        k += K * nf
    return theta, S_list


class _Eval(NamedTuple):
    cost: float
    A: np.ndarray | None
    g: np.ndarray | None
    residuals: list  # per recording, the weighted residuals (K, Ls, 11)
    scores: np.ndarray | None = None  # (segments, n_var) each segment's gradient J_k^T r_k (continuity included)


def _static(opts):
    return dict(model=opts["model"], method=opts["integrator"], sign=opts["sign"], hold=opts["hold"])


def _continuity(end, S, r):
    """Continuity residuals (K-1, ns): ``wc * (end_j - s_j+1)``."""
    return r.wc * (end[:-1] - S[1:])


def _evaluate(theta_free, S_list, recs, layout, opts, with_jacobian=True) -> _Eval:
    """The cost at ``(theta_free, S_list)``, with the normal equations ``A``, ``g``
    of all recordings and segments unless ``with_jacobian`` is false."""
    p, n = layout.p, layout.n_var
    A = np.zeros((n, n)) if with_jacobian else None
    g = np.zeros(n) if with_jacobian else None
    cost, residuals = 0.0, []
    scores = []
    th = jnp.asarray(theta_free)
    for r, S, idx in zip(recs, S_list, layout.index):
        args = (th, opts["lin"], jnp.asarray(S), r.tau, r.y, r.w, r.geometry, r.dt, opts["slope"])
        if not with_jacobian:
            res, end, ck = (np.asarray(a) for a in _residuals(*args, **_static(opts)))
            residuals.append(res)
            cost += float(np.sum(ck)) + 0.5 * float(np.sum(_continuity(end, S, r) ** 2))
            continue
        Ak, gk, ck, end, Je, res = (np.asarray(a) for a in _blocks(*args, **_static(opts)))
        residuals.append(res)
        fs = r.free_state
        cols = np.concatenate([np.arange(p), p + np.flatnonzero(fs)])  # block columns that are free
        K = S.shape[0]
        first = len(scores)
        for k in range(K):
            vi = np.concatenate([np.arange(p), idx[k]])
            A[np.ix_(vi, vi)] += Ak[k][np.ix_(cols, cols)]
            g[vi] += gk[k][cols]
            sc = np.zeros(n)
            sc[vi] = gk[k][cols]
            scores.append(sc)
        cost += float(np.sum(ck))
        # continuity between segment k (its theta and state) and the next state
        c = _continuity(end, S, r)
        cost += 0.5 * float(np.sum(c**2))
        for k in range(K - 1):
            Jc_own = (r.wc[:, None] * Je[k])[fs][:, cols]  # (nf, p + nf)
            Jc_next = -np.diag(r.wc)[fs][:, fs]  # (nf, nf)
            ck_ = c[k][fs]
            vi = np.concatenate([np.arange(p), idx[k]])
            vj = idx[k + 1]
            A[np.ix_(vi, vi)] += Jc_own.T @ Jc_own
            A[np.ix_(vj, vj)] += Jc_next.T @ Jc_next
            cross = Jc_own.T @ Jc_next
            A[np.ix_(vi, vj)] += cross
            A[np.ix_(vj, vi)] += cross.T
            g[vi] += Jc_own.T @ ck_
            g[vj] += Jc_next.T @ ck_
            scores[first + k][vi] += Jc_own.T @ ck_
            scores[first + k][vj] += Jc_next.T @ ck_
    return _Eval(cost, A, g, residuals, np.array(scores) if with_jacobian else None)


def _torque_information(theta_free, S_list, recs, layout, opts) -> np.ndarray:
    """``sum_k G_k G_k^T`` over all segments, in the global variable layout
    (the continuity residuals' dependence on the torques is neglected)."""
    p, n = layout.p, layout.n_var
    Bm = np.zeros((n, n))
    for r, S, idx in zip(recs, S_list, layout.index):
        blocks = np.asarray(_torque_blocks(jnp.asarray(theta_free), opts["lin"], jnp.asarray(S), r.tau, r.y, r.w,
                                           r.geometry, r.dt, opts["slope"], **_static(opts)))
        cols = np.concatenate([np.arange(p), p + np.flatnonzero(r.free_state)])
        for k in range(S.shape[0]):
            vi = np.concatenate([np.arange(p), idx[k]])
            Bm[np.ix_(vi, vi)] += blocks[k][np.ix_(cols, cols)] * r.torque_var
    return Bm


# ----------------------------------------------------------------------------
# Optimisers


def _say(progress, msg):
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _levenberg_marquardt(x0, recs, layout, opts, S_ref, ev0=None):
    """Levenberg-Marquardt on the normal equations, restricted to the directions
    ``opts["free_dirs"]`` (p, r) of the log-parameters (orthonormal; the others are
    held at their start values) and all initial states."""
    p = layout.p
    x = np.array(x0)
    lam = 1e-3
    t0 = time.perf_counter()
    ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts) if ev0 is None else ev0
    E_t = opts.get("free_dirs")
    if E_t is None:
        E_t = np.eye(p)
    n_s = layout.n_var - p
    E = np.zeros((layout.n_var, E_t.shape[1] + n_s))
    E[:p, : E_t.shape[1]] = E_t
    E[p:, E_t.shape[1]:] = np.eye(n_s)
    trace = [dict(iteration=0, cost=ev.cost, time=0.0, lam=lam)]
    _say(opts["progress"], f"[output-error lm] iter   0  cost {ev.cost:.6e}")
    converged, n_eval = False, 1
    # Trial points are evaluated with their normal equations (one compiled function, and an
    # accepted step needs no second evaluation) until a step is first rejected; from then on
    # by their cost alone (a rejected step then costs one rollout, not a Jacobian).
    trial_jacobian = True
    for it in range(1, opts["max_iter"] + 1):
        A, g = E.T @ ev.A @ E, E.T @ ev.g
        d = np.diag(A).copy()
        d = np.maximum(d, 1e-12 * max(d.max(), 1e-300))
        accepted = False
        for _ in range(30):
            step = E @ np.linalg.solve(A + lam * np.diag(d), -g)
            x_new = x + step
            trial = _evaluate(*_unpack(x_new, recs, S_ref, p), recs, layout, opts, with_jacobian=trial_jacobian)
            n_eval += 1
            if np.isfinite(trial.cost) and trial.cost <= ev.cost:
                accepted = True
                break
            lam *= 10.0
            trial_jacobian = False
        if not accepted:
            break
        old = ev.cost
        x = x_new
        lam = max(lam * 0.3, 1e-12)
        if trial.A is not None:
            ev = trial
        else:
            ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts)
            n_eval += 1
        dt_ = time.perf_counter() - t0
        trace.append(dict(iteration=it, cost=ev.cost, time=dt_, lam=lam))
        _say(opts["progress"], f"[output-error lm] iter {it:3d}  cost {ev.cost:.6e}  lambda {lam:.1e}  "
                               f"max|d theta| {np.max(np.abs(step[:p])) if p else 0:.2e}  {dt_:.1f} s")
        small_step = p == 0 or np.max(np.abs(step[:p])) < opts["xtol"]
        if ev.cost <= 1e-300 or small_step or (old - ev.cost) <= opts["ftol"] * old:
            converged = True
            break
    return x, ev, trace, converged, n_eval


def _total_cost_fn(recs, opts):
    """The cost as a jax function of the flat variable vector (for optax)."""
    p = opts["p"]
    st = _static(opts)
    masks = [jnp.asarray(r.free_state) for r in recs]

    def cost(x, S_ref):
        theta = x[:p]
        total = 0.0
        k = p
        for r, S0, m in zip(recs, S_ref, masks):
            K, nf = S0.shape[0], int(r.free_state.sum())
            S = S0.at[:, np.flatnonzero(r.free_state)].set(x[k : k + K * nf].reshape(K, nf))
            k += K * nf
            res, end = _segments(theta, S, r.tau, r.y, r.w, r.geometry, r.dt, opts["slope"], st["model"],
                                 st["method"], st["sign"], opts["lin"], st["hold"])
            total = total + 0.5 * jnp.sum(res**2) + 0.5 * jnp.sum((r.wc * (end[:-1] - S[1:])) ** 2)
        return total

    return cost


def _optax_fit(x0, recs, layout, opts, S_ref):
    import optax

    p = layout.p
    ev0 = _evaluate(*_unpack(x0, recs, S_ref, p), recs, layout, opts)
    scale = np.sqrt(np.maximum(np.diag(ev0.A), 1e-12 * np.max(np.diag(ev0.A))))  # Jacobi preconditioner
    cost_x = _total_cost_fn(recs, opts)
    S_ref_j = [jnp.asarray(S) for S in S_ref]
    x0j, scale_j = jnp.asarray(x0), jnp.asarray(scale)

    def f(u):  # u: scaled offsets
        return cost_x(x0j + u / scale_j, S_ref_j)

    if opts["optimizer"] == "lbfgs":
        opt = optax.lbfgs()
        vg = optax.value_and_grad_from_state(f)

        @jax.jit
        def step(u, state):
            value, grad = vg(u, state=state)
            updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=f)
            return optax.apply_updates(u, updates), state, value
    else:
        opt = optax.adam(opts.get("learning_rate", 1e-2))
        vg = jax.value_and_grad(f)

        @jax.jit
        def step(u, state):
            value, grad = vg(u)
            updates, state = opt.update(grad, state, u)
            return optax.apply_updates(u, updates), state, value

    u = jnp.zeros_like(x0j)
    state = opt.init(u)
    t0 = time.perf_counter()
    trace = [dict(iteration=0, cost=ev0.cost, time=0.0)]
    _say(opts["progress"], f"[output-error {opts['optimizer']}] iter   0  cost {ev0.cost:.6e}")
    converged, prev = False, ev0.cost
    for it in range(1, opts["max_iter"] + 1):
        u_new, state, value = step(u, state)
        value = float(value)  # cost at u (before this update)
        dt_ = time.perf_counter() - t0
        if it > 1:
            trace.append(dict(iteration=it - 1, cost=value, time=dt_))
            _say(opts["progress"], f"[output-error {opts['optimizer']}] iter {it - 1:3d}  cost {value:.6e}  {dt_:.1f} s")
        if not np.all(np.isfinite(np.asarray(u_new))):
            break
        du = np.max(np.abs(np.asarray(u_new - u))) if it > 1 else np.inf
        u = u_new
        if it > 2 and (abs(prev - value) <= opts["ftol"] * max(prev, 1e-300) and du < 1e-8):
            converged = True
            break
        prev = value
    x = np.asarray(x0j + u / scale_j)
    ev = _evaluate(*_unpack(x, recs, S_ref, p), recs, layout, opts)
    return x, ev, trace, converged, len(trace)


# ----------------------------------------------------------------------------
# The public function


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


# Rough start when no init is given: the paper's robot, then least squares if it is available.
_GENERIC = {"m_pc": 3.6, "I_pc": 0.0734, "I_k": 5e-4, "f": 2e-3}


def _default_init(recordings, model, fixed):
    """Start values: least squares (fast, and close for any reasonable excitation)
    where it determines a positive value, else the paper's robot."""
    start, source = dict(_GENERIC), "generic (paper's robot)"
    try:
        from .least_squares import fit_least_squares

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


def fit_output_error(
    recordings,
    model: str = "rigid",
    init=None,
    fixed=None,
    method: str = "lm",
    segments: int | None = None,
    weights: dict | None = None,
    max_iter: int = 100,
    progress: bool = False,
    *,
    integrator: str = "rk4",
    sign: str = "smooth",
    slope: float = 10.0,
    ftol: float = 1e-12,
    xtol: float = 1e-10,
    learning_rate: float = 1e-2,
    torque_sd=None,
    hold: str = "auto",
    friction: str = "rolling",
) -> Estimate:
    """Fit the model's parameters to recorded motion by simulation error.

    Args:
        recordings: a :class:`mecjax.recording.Recording`, or a sequence of them
            (several runs of one robot, fitted together with shared parameters),
            each uniformly sampled, with geometry ``R, r, s_x, s_y, g``.
        model: ``"rigid"`` or ``"paper"``.
        init: start values, a dict with some of ``m_pc, I_pc, I_k, f`` (SI), a
            :class:`~mecjax.RobotParams` or an :class:`Estimate` (e.g. from
            least squares). Missing values come from least squares when it is
            available, else the paper's robot.
        fixed: known values, a dict with some of ``m_pc, I_pc, I_k, f`` (or the
            pairs ``m_p, m_k`` / ``I_pzp, I_kzp``); they are held, not fitted.
        method: ``"lm"`` (Levenberg-Marquardt, default), ``"lbfgs"`` or
            ``"adam"`` (optax).
        segments: the number of multiple-shooting segments per recording
            (``1``: single shooting), or ``None`` (default) for one segment per
            :data:`AUTO_SEGMENT_S` (1 s) of recording.
        weights: noise standard deviations per motion group, e.g.
            ``{"phi": 4e-4, "pose": (1e-3, 1e-3, 2e-3)}`` [rad, rad/s, m, rad];
            residuals are divided by them. Default: from the recording's
            ``meta["noise"]`` (encoder counts, speed and pose sd), else defaults.
        max_iter: iteration limit.
        progress: print one line per iteration to stderr.
        integrator: the rollout's method (``"rk4"`` default, as the simulator).
        sign, slope: the friction sign function (as :func:`mecjax.rollout`).
        ftol, xtol: stop when the relative cost decrease is below ``ftol`` and
            the largest log-parameter step below ``xtol``.
        learning_rate: Adam's step size (scaled variables).
        hold: how the recorded torque samples act between samples: ``"zoh"``
            (each held over its interval: what a motor controller applies and a
            log records), ``"linear"`` (interpolated: samples of a continuous
            torque signal), or ``"auto"`` (default): the recording's
            ``meta["hold"]`` when it says (``mecjax.simulation`` writes it;
            ``None`` there means a continuous torque function, taken as
            ``"linear"``), else ``"zoh"``.
        torque_sd: noise sd [N m] of the recorded torques (one number, or one
            per recording); default: the recording's ``meta["noise"]``
            (``torque_sd_total``), else unknown. The simulation is driven by
            the *recorded* torques, so their noise acts as process noise:
            with it known, the covariance is the sandwich
            ``A^-1 (A + sigma_tau^2 G G^T) A^-1`` (``A = J^T J``,
            ``G = J^T dr/dtau``); unknown, it is ``A^-1`` times the
            a-posteriori variance factor.
        friction: the friction law; output error simulates the mecjax models,
            whose friction is the paper's rolling law, so only ``"rolling"``
            is accepted here (the per-wheel Coulomb and viscous families are
            fitted by :func:`~identification.least_squares.fit_least_squares`).

    Returns:
        :class:`~identification.Estimate` with ``method="output-error"``; its
        ``extra`` holds the Cramer-Rao bound, the variance factor, the
        optimiser's statistics and the estimated initial states.
    """
    check_model(model)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    from mecjax.friction import FRICTION_FAMILIES

    if friction not in FRICTION_FAMILIES:
        raise ValueError(f"friction must be one of {FRICTION_FAMILIES}, got {friction!r}")
    if friction != "rolling":
        raise ValueError(
            f"friction={friction!r}: output error simulates the mecjax models, whose friction is the rolling law "
            "N f sgn(phi_dot); the Coulomb and viscous families are fitted by least squares (fit_least_squares)")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    recs_in = [recordings] if not isinstance(recordings, (list, tuple)) else list(recordings)
    if not recs_in:
        raise ValueError("recordings: need at least one recording")
    warn = []
    if jax.dtypes.canonicalize_dtype(jnp.float64) != jnp.float64:
        warn.append("float64 is disabled (jax_enable_x64): the fit runs in float32 and is less accurate")

    from .base_parameters import resolve_fixed

    fixed_all = resolve_fixed(fixed or {})
    fixed_v = {k: fixed_all[k] for k in PHYSICAL if k in fixed_all}
    init_v = {k: v for k, v in _physical_values(init, "init").items() if k not in fixed_v}
    source = "user"
    if any(k not in init_v and k not in fixed_v for k in PHYSICAL):
        default, source = _default_init(recs_in, model, fixed_all)
        init_v = {**default, **init_v}
    start = {k: fixed_v.get(k, init_v.get(k)) for k in PHYSICAL}
    geometry0 = dict(zip(GEOMETRY, _geometry(recs_in[0], 0)))
    coords, M, c, z0 = _coordinates(model, fixed_all, start, geometry0)
    if not coords:
        raise ValueError("fixed: every parameter is fixed, nothing is left to fit")
    ref = _robot(_geometry(recs_in[0], 0), np.array(M @ np.exp(z0) + c))
    hold = _resolve_hold(recs_in, hold)
    recs = [_prepare(r, i, model, segments, weights, ref, torque_sd, hold) for i, r in enumerate(recs_in)]
    opts = dict(model=model, integrator=integrator, sign=sign, slope=slope, p=len(coords), progress=progress, hold=hold,
                max_iter=int(max_iter), ftol=ftol, xtol=xtol, optimizer=method, learning_rate=learning_rate,
                lin=(jnp.asarray(M), jnp.asarray(c)), coords=coords)
    layout = _layout(recs, len(coords))
    S_ref = [r.S0 for r in recs]
    x0 = _pack(z0, S_ref, recs)

    n_obs = sum(r.n_obs for r in recs) + sum(int(r.free_state.sum()) * (r.S0.shape[0] - 1) for r in recs)
    dof = max(n_obs - layout.n_var, 1)
    _check_motion(recs_in)

    t_start = time.perf_counter()
    ev0 = _evaluate(*_unpack(x0, recs, S_ref, layout.p), recs, layout, opts)
    # directions of the log-parameters that are held at their start: structural, then numerical / statistical
    structural, notes = _structural_holds(model, recs_in, M, c, z0, geometry0)
    s2_start = 2.0 * ev0.cost / dof if source.startswith("least squares") else 1.0
    held = _weak_directions(ev0, layout.p, s2_start, structural)
    opts["free_dirs"] = _complement(held, layout.p)
    if method == "lm":
        x, ev, trace, converged, n_eval = _levenberg_marquardt(x0, recs, layout, opts, S_ref, ev0)
        # a direction the fit's final information does not determine (95 % interval wider than the value) is held
        # at its start too, and the fit redone once from the start
        cov_log = _covariance(ev, recs, layout, opts, x, S_ref, dof)[0]
        extra_held = _imprecise_directions(cov_log, opts["free_dirs"])
        if extra_held.shape[1]:
            held = np.concatenate([held, extra_held], axis=1)
            opts["free_dirs"] = _complement(held, layout.p)
            notes.append(f"{extra_held.shape[1]} further parameter direction(s) poorly determined at the first optimum: "
                         "held at the start values and refitted")
            x, ev, trace2, converged, n_eval2 = _levenberg_marquardt(x0, recs, layout, opts, S_ref, ev0)
            trace = trace + trace2[1:]
            n_eval += n_eval2
    else:
        x, ev, trace, converged, n_eval = _optax_fit(x0, recs, layout, opts, S_ref)
    elapsed = time.perf_counter() - t_start
    if not converged:
        warn.append(f"the {method} optimiser stopped after {len(trace) - 1} iterations without meeting the tolerances")
    if held.shape[1]:
        warn.append(
            f"output error: {held.shape[1]} combination(s) of the parameters are not determined by this data and were "
            f"held at the start values ({source}); only the determined combinations are reported")
    warn.extend(notes)

    z, S_fit = _unpack(x, recs, S_ref, layout.p)
    q = M @ np.exp(z) + c
    values = {"m_pc": q[0], "I_pc": q[1], "I_k": q[2], "f": q[3] / q[0]}
    # reported: the information at the optimum, without the structural and the numerically null directions
    # there (the held directions, taken at the start, are those up to the curvature of the log map)
    if ev.A is None:
        ev = _evaluate(*_unpack(x, recs, S_ref, layout.p), recs, layout, opts)
    structural_end, _ = _structural_holds(model, recs_in, M, c, z, geometry0)
    report_held = _weak_directions(ev, layout.p, 0.0, structural_end)
    opts["free_dirs"] = _complement(report_held, layout.p)
    return _make_estimate(
        model, z, coords, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn,
        dict(optimizer=method, iterations=len(trace) - 1, evaluations=n_eval, converged=converged,
             time_s=elapsed, init=start, init_source=source, segments=[r.S0.shape[0] for r in recs],
             held_directions=held, start_cost=ev0.cost, sign=sign, slope=float(slope)),
        opts, x, S_ref,
    )


# Paper model: below this counter-spin fraction of the wheel speeds its I_k is held (see _structural_holds).
COUNTER_SPIN_MIN = 0.05
# A direction of the log-parameters whose standard deviation exceeds this is not determined: its 95 %
# interval (+-1.96 sd, relative) is wider than the value itself (2 x 1.96 x sd > 1).
REL_SD_MAX = 1.0 / (2.0 * 1.959964)
# Numerical rank of the information of the log-parameters: eigenvalues below this times the largest.
INFO_RTOL = 1e-14


def _check_motion(recs_in):
    for i, rec in enumerate(recs_in):
        arrays = [a for a in (rec.phi, rec.phi_dot, rec.pose) if a is not None]
        moving = any(np.any(np.abs(np.asarray(a) - np.asarray(a)[0]) > 0) for a in arrays)
        if not moving and not np.any(np.asarray(rec.tau) != 0):
            raise ValueError(
                f"recording {i}: no excitation: the torques are zero and the motion constant throughout, "
                "so it determines no parameter")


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
    from . import base_parameters as bp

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
    from . import base_parameters as bp

    q0 = np.array([start["m_pc"], start["I_pc"], start["I_k"], start["m_pc"] * start["f"]], dtype=np.float64)
    sub = bp.substitution(fixed)
    z = sub.free_from_linear(q0)
    if np.any(z <= 0):
        raise ValueError(f"init: the free coordinates {sub.free} must be positive, got {z}")
    return tuple(f"log {n}" for n in sub.free), np.asarray(sub.S, float), np.asarray(sub.c, float), np.log(z)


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


def _surrogate_jacobian(F):
    """A (p, p) matrix ``B`` with ``B^T B = F`` (for the SVD-based helpers)."""
    e, V = np.linalg.eigh(F)
    return np.sqrt(np.clip(e, 0.0, None))[:, None] * V.T


def _covariance(ev, recs, layout, opts, x, S_ref, dof, torque=True):
    """Covariance of the log-parameters at the optimum ``ev``.

    The information of the log-parameters (initial states marginalised) is
    projected on the free directions ``opts["free_dirs"]`` (held directions
    carry none). The model-based covariance is the Cramer-Rao bound at the
    given noise levels times the variance factor ``2 cost / dof`` (or, with
    the torque noise known, the torque sandwich); with at least
    :data:`~identification.uncertainty.MIN_CLUSTERS` segments the reported
    covariance is the cluster-robust sandwich over the segments
    ``A^+ (sum_k g_k g_k^T) A^+`` (``g_k`` the segment's gradient), taken
    at least as large as the model-based one in every direction
    (:func:`identification.uncertainty.at_least`).

    Returns:
        ``(cov_log, kind, crb, cond, sigma2, n_clusters)``.
    """
    from . import uncertainty as unc

    p = layout.p
    z, S_fit = _unpack(x, recs, S_ref, p)
    E = opts.get("free_dirs")
    Pi = np.eye(p) if E is None else E @ E.T
    Er = np.eye(p) if E is None else E
    # B (r, p) with B^T B the information on the free directions: exactly rank <= r
    B = _surrogate_jacobian(Er.T @ _marginal_information(ev.A, p) @ Er) @ Er.T
    sigma2 = 2.0 * ev.cost / dof
    free_names = opts.get("coords") or tuple(f"z{j}" for j in range(p))
    cond = unc.conditioning(B, names=free_names, scale=np.ones(p), rtol=math.sqrt(INFO_RTOL))
    crb, _ = unc.information_pinv(B, cond=cond)
    R = cond.row_space
    Dn = cond.column_scale
    proj = (Dn[:, None] * (R @ R.T)) / Dn[None, :]
    # generalised inverse of the full normal matrix (Jacobi-scaled), for the sandwiches
    Afull = ev.A.copy()
    Efull = np.eye(layout.n_var)
    Efull[:p, :p] = Pi
    Afull = Efull @ Afull @ Efull
    dA = np.sqrt(np.maximum(np.diag(Afull), np.finfo(float).tiny))
    e, V = np.linalg.eigh(0.5 * (Afull + Afull.T) / dA[:, None] / dA[None, :])
    keep = e > 1e-13 * e.max()
    A_pinv = ((V[:, keep] / e[keep]) @ V[:, keep].T) / dA[:, None] / dA[None, :]
    torque_known = torque and all(r.torque_var > 0 for r in recs)
    if torque_known:
        Bm = _torque_information(z, S_fit, recs, layout, opts)
        full = A_pinv + A_pinv @ Bm @ A_pinv
        cov_model = proj @ (0.5 * (full[:p, :p] + full[:p, :p].T)) @ proj.T
        kind = "sandwich (sensor noise + torque noise as process noise)"
    else:
        cov_model = sigma2 * crb
        kind = "Gauss-Newton, scaled by the a-posteriori variance factor"
    G = 0 if ev.scores is None else ev.scores.shape[0]
    if G >= unc.MIN_CLUSTERS:
        Sc = ev.scores @ Efull.T
        robust = unc.cluster_robust(A_pinv, Sc)[:p, :p]
        robust = proj @ robust @ proj.T
        cov = unc.at_least(robust, cov_model, cond)
        kind = f"cluster-robust sandwich over {G} segments (at least the {kind.split(' (')[0].lower()})"
    else:
        cov = cov_model
    return cov, kind, crb, cond, sigma2, G


def _group_statistics(ev, recs, dof_share):
    """Per motion group: unweighted RMS, relative RMS, variance factor (mean squared weighted residual,
    per degree of freedom) and the lag-1 autocorrelation of the residuals."""
    out = {}
    for name, sl in _GROUPS.items():
        se = sy = sw = 0.0
        n = 0
        num = den = 0.0
        for r, res in zip(recs, ev.residuals):
            w = r.w[..., sl]
            m = w > 0
            if not m.any():
                continue
            e = np.where(m, res[..., sl] / np.where(m, w, 1.0), 0.0)
            se += float(np.sum(e[m] ** 2))
            sy += float(np.sum(r.y[..., sl][m] ** 2))
            sw += float(np.sum(res[..., sl][m] ** 2))
            n += int(m.sum())
            # lag 1 within each segment (K, Ls, c)
            ee = np.where(m, res[..., sl], np.nan)
            ee = ee - np.nanmean(ee, axis=1, keepdims=True)
            prod = ee[:, 1:] * ee[:, :-1]
            num += float(np.nansum(prod))
            den += float(np.nansum(ee**2))
        if n:
            rms = math.sqrt(se / n)
            out[name] = {
                "rms": rms,
                "relative_rms": rms / math.sqrt(sy / n) if sy > 0 else math.nan,
                "relative": rms / math.sqrt(sy / n) if sy > 0 else math.nan,
                "n": n,
                "variance_factor": sw / max(n * (1.0 - dof_share), 1.0),
                "lag1_autocorrelation": num / den if den > 0 else math.nan,
            }
    return out


def _make_estimate(model, z, coords, values, fixed_all, ev, layout, n_obs, recs, S_fit, trace, warn, info, opts, x,
                   S_ref):
    from . import base_parameters as bp
    from . import uncertainty as unc

    p = layout.p
    free_names = coords
    dof = max(n_obs - layout.n_var, 1)
    geometry = dict(zip(GEOMETRY, (float(g) for g in recs[0].geometry)))
    cov_z, cov_kind, P, cond, sigma2, n_clusters = _covariance(ev, recs, layout, opts, x, S_ref, dof)
    t_dof = n_clusters - 1 if n_clusters >= unc.MIN_CLUSTERS else None

    def linear_fn(zz):  # log-coordinates -> [m_pc, I_pc, I_k, m_pc f]
        return _linear_jit(zz, opts["lin"])

    structure = bp.base_parameters(model)
    # thousands of residual degrees of freedom: normal quantile; cluster-robust: Student's t with G - 1
    q = unc.quantile(0.95, t_dof)
    parameters, base = bp.physical_estimates(structure, geometry, z, cov_z, cond, linear_fn, fixed=fixed_all,
                                             dof=t_dof)
    _, base_crb = bp.physical_estimates(structure, geometry, z, P, cond, linear_fn, fixed=fixed_all)
    if cond.warning:
        warn.append(cond.warning)
    if sigma2 > unc.VARIANCE_FACTOR_WARN:
        warn.append(unc.model_error_warning(sigma2, "output error"))
    for w in warn:
        warnings.warn(w, stacklevel=3)
    extra = dict(info)
    extra.update(
        variance_factor=sigma2,
        covariance=cov_kind,
        dof=dof,
        n_residuals=n_obs,
        n_variables=layout.n_var,
        free=free_names,
        cov_log=cov_z,
        cramer_rao_log=P,
        cramer_rao_base=base_crb["cov"],
        base_stderr_crb=base_crb["stderr"],
        base_ci95=base["ci95"],
        base_identifiable=base["identifiable"],
        base_expressions=base["expressions"],
        initial_states=S_fit,
        values=dict(values),
        quantile=q,
    )
    fit = _group_statistics(ev, recs, layout.n_var / max(n_obs, 1))
    groups = {k: {kk: v[kk] for kk in ("rms", "relative_rms", "variance_factor", "lag1_autocorrelation")}
              for k, v in fit.items()}
    fit["groups"] = groups
    fit["variance_factor"] = sigma2
    fit["covariance"] = cov_kind
    fit["cost"] = ev.cost
    fit["start_cost"] = info.get("start_cost")
    return Estimate(
        model=model,
        method="output-error",
        base_names=tuple(structure.names),
        base_values=np.asarray(base["values"], dtype=np.float64),
        base_cov=np.asarray(base["cov"], dtype=np.float64),
        parameters=parameters,
        rank=cond.rank,
        condition_number=cond.condition_number,
        fit=fit,
        trace=trace,
        warnings=warn,
        extra=extra,
    )
