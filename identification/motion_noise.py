r"""Errors in the variables of the least-squares regression: the measured motion's noise.

Least squares builds its regressor from the *measured* motion (filtered and
differentiated odometry twist, encoder angles, pose), so the regressor's
columns carry the sensor noise. Ordinary least squares then underestimates
the coefficients of the noisy columns (attenuation, by about the noise's
share of each column's energy) and, where the same noise is in the target
(a DC motor's back-EMF ``-b_emf phi_dot`` with known constants), pulls the
viscous friction with it. On the 13 kg competition robot with 0.01 m/s
odometry-twist noise (issue 13's acceptance study) this was -20 % in ``I_k``
at 1 kHz and +12..+31 % in ``b_i`` at 40 Hz.

Correction (bias-compensated least squares). With the regression rows
``[A | b]`` made of noise-free parts plus noise, ``E[A^T A] = A_0^T A_0 +
S_AA`` and ``E[A^T b] = A_0^T b_0 + S_Ab``; the estimate solving

    (A^T A - S_AA) z = A^T b - S_Ab

is free of the attenuation to first order in the noise. The moments ``S``
are measured by *perturbation*: the recorded motion gets ``n_draws`` times
an extra draw of white Gaussian noise of the estimated level, each goes
through the whole pipeline (stale rows, resampling, filter, differentiation,
regressor, back-EMF, the regression filter), and ``S = mean_k dx_k^T dx_k``
of the changes ``dx_k`` of the rows ``x = [W | U | y]``
(:func:`perturbation_moments`). To first order the changes have the
covariance of the noise already in the rows, so nothing is assumed about
the pipeline beyond smoothness.

Noise level (:func:`white_noise_sd`): per channel of the motion group, the
model-free level of :mod:`identification.noise_level` (output error's default
weights come from the same function) on the fresh (not stale) samples' own,
possibly irregular, times; the competition robot's 0.01 m/s twist noise is
estimated within a few per cent. A channel without an established level is
not corrected. The noise is assumed white between samples and independent
between channels.
"""

from __future__ import annotations

import numpy as np

from . import differentiation
from .regression_data import RegressionData, prepare

# Noise draws of the perturbation (each a pass of the whole pipeline); the moments' relative
# sampling error is about sqrt(2 / (draws x independent samples in the band)), ~1 % on 30 s at 5 Hz.
DEFAULT_DRAWS = 16
# The noise draws' seed (fixed: a fit is reproducible).
SEED = 20261217


def white_noise_sd(t, values, fresh=None) -> np.ndarray:
    """Standard deviation of white noise on sampled channels, model-free, for the correction.

    The level output error uses too: :func:`identification.noise_level.noise_level` (the noise floor
    of the channels' divided differences on their own, possibly irregular, times; encoder counts by
    their quantisation step). A channel whose level it cannot establish (noise-free, not smooth at the
    sample scale, correlated noise, too few rows: its ``note`` says which) gets 0: no correction there.

    Args:
        t: (N,) sample times [s], strictly increasing (irregular allowed).
        values: (N, k) samples (e.g. the odometry twist [m/s, m/s, rad/s]).
        fresh: (N,) bool, the rows to use (default: all); stale rows repeat a
            previous value and are no measurement.

    Returns:
        (k,) float64 noise sd per channel (the unit of ``values``).
    """
    from .noise_level import noise_level

    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(values, dtype=np.float64).reshape(t.shape[0], -1)
    level = noise_level(t, x, valid=None if fresh is None else np.asarray(fresh, dtype=bool))
    return np.where(level.ok, np.nan_to_num(level.sd), 0.0)


def source_values(recording, source: str) -> np.ndarray:
    """The recorded samples of a motion group as perturbed (pose with its heading unwrapped), (N, k)."""
    if source == "pose":
        return np.asarray(recording.unwrapped_pose(), dtype=np.float64)
    return np.asarray(getattr(recording, source), dtype=np.float64).reshape(recording.n, -1)


def perturbed(recording, source: str, sd, rng):
    """The recording with white Gaussian noise of sd ``sd`` (k,) added to its ``source`` group."""
    v = source_values(recording, source)
    v = v + rng.standard_normal(v.shape) * np.asarray(sd, dtype=np.float64)[None, :]
    return recording.replace(**{source: v.reshape(np.shape(getattr(recording, source)))})


def perturbation_moments(recording, source: str, sd, rows_of, base_rows, n_draws: int = DEFAULT_DRAWS,
                         seed: int = SEED) -> np.ndarray:
    """``S = mean_k dx_k^T dx_k`` over noise draws: the second moments the motion noise adds to the rows.

    Args:
        recording: the :class:`mecjax.recording.Recording`.
        source: its motion group the regression differentiates (``"phi"``, ``"phi_dot"``, ``"twist"``, ``"pose"``).
        sd: (k,) the noise sd of that group's channels (:func:`white_noise_sd`).
        rows_of: ``rows_of(perturbed_recording) -> (n, 4, q)`` the regression rows ``x`` of a recording
            (the same rows, trimming and missing rows as ``base_rows``).
        base_rows: (n, 4, q) the rows of ``recording`` itself.
        n_draws: noise draws.
        seed: their seed.

    Returns:
        (q, q) float64: ``S`` summed over rows and wheels, averaged over draws.
    """
    rng = np.random.default_rng(seed)
    base = np.asarray(base_rows, dtype=np.float64)
    q = base.shape[-1]
    S = np.zeros((q, q))
    for _ in range(int(n_draws)):
        dx = (np.asarray(rows_of(perturbed(recording, source, sd, rng)), dtype=np.float64) - base).reshape(-1, q)
        S += dx.T @ dx
    return S / int(n_draws)


def noise_moments_z(d: RegressionData, used_cols, M, offset, in_names, n_base_x, k):
    """The noise moments of one recording's rows ``x = [W | U | y]`` (``d.noise_xx``) mapped to the
    regression's ``[A | b]``: ``(S_AA (k, k), S_Ab (k,), S_bb)``.

    ``A = [(W diag(used_cols)) M | -U]`` (the input columns in the order ``in_names``) and
    ``b = y - W diag(used_cols) offset``, a linear map ``[A | b] = x L``, so ``S = L^T S_xx L``.
    """
    p = M.shape[0]
    m = 0 if d.U is None else d.U.shape[2]
    q = p + m + 1
    if d.noise_xx.shape != (q, q):
        raise ValueError(f"prepared data {d.name!r}: noise_xx has shape {d.noise_xx.shape}, the rows [W | U | y] "
                         f"need ({q}, {q})")
    L = np.zeros((q, k + 1))
    L[:p, :n_base_x] = used_cols[:, None] * M
    L[:p, k] = -used_cols * offset
    for j, name in enumerate(d.input_names):
        L[p + j, in_names.index(name) + n_base_x] = -1.0
    L[q - 1, k] = 1.0
    S = L.T @ d.noise_xx @ L
    return S[:k, :k], S[:k, k], float(S[k, k])


def compensated_rows(As, bs, S_AA, S_Ab, max_noise_share: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(C, c)`` with ``C^T C = As^T As - S_AA`` and ``C^T c = As^T bs - S_Ab`` (bias-compensated
    least squares, :mod:`identification.motion_noise`), so ``||C z - c||^2`` is the corrected criterion
    ``z^T (As^T As - S_AA) z - 2 z^T (As^T bs - S_Ab)`` up to a constant.

    Computed in column-scaled coordinates from the SVD ``As = U s V^T``: in the directions of the
    generalised eigenproblem ``S_AA v = nu As^T As v`` the correction keeps the share ``1 - nu`` of the
    information. A direction whose information is more than ``max_noise_share`` noise (``nu`` above it:
    e.g. a column the motion excites less than its noise) is not determined by the data and is
    dropped (zero rows), like the directions ``As`` itself leaves undetermined; the identity above
    then holds on the rest.

    Args:
        As: (n, k) rows; bs: (n,) targets; S_AA: (k, k) and S_Ab: (k,) the noise moments.
        max_noise_share: the largest noise share ``nu`` of a direction kept (default 0.5).

    Returns:
        ``(C (k, k), c (k,))``.
    """
    k = As.shape[1]
    norms = np.linalg.norm(As, axis=0)
    d_ = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)
    _, s, vt = np.linalg.svd(As * d_[None, :], full_matrices=False)
    ok = s > 1e-12 * max(float(s[0]) if s.size else 0.0, 1e-300)
    V, s = vt[ok].T, s[ok]  # (k, r), (r,)
    N = (V.T @ (d_[:, None] * S_AA * d_[None, :]) @ V) / np.outer(s, s)  # the noise share, whitened by As
    nu, R = np.linalg.eigh(0.5 * (N + N.T))
    keep = nu <= max_noise_share
    B = (s[:, None] * R[:, keep]) * np.sqrt(1.0 - nu[keep])[None, :]  # H_c = V B B^T V^T (scaled)
    C = np.zeros((k, k))
    c = np.zeros(k)
    m = int(keep.sum())
    C[:m] = (B.T @ V.T) / d_[None, :]
    g = V.T @ (d_ * (As.T @ bs - S_Ab))  # (r,) the scaled right-hand side in the basis V
    if m:  # C^T c = V B c: B c = g (exact when nothing is dropped, else on the kept directions)
        c[:m] = np.linalg.lstsq(B, g, rcond=None)[0]
    return C, c


# Below this share of the noise in every regressor column's energy the errors-in-variables correction is
# left out (its effect on the estimates is of that order: far below their standard errors).
EIV_NEGLIGIBLE = 1e-6


# Above this share in some column the first-order correction may be incomplete: a warning says so.
EIV_LARGE = 0.3


MOTION_NOISE = ("auto", "none")


def motion_noise_sd(recording, motion, motion_noise, i):
    """The noise sd (k,) of the recording's motion group the regression differentiates, or ``None`` (no correction).

    ``motion_noise``: ``"auto"`` (estimated, :func:`identification.motion_noise.white_noise_sd`: the
    model-free level of :mod:`identification.noise_level`), ``"none"``, or the sds themselves (one number
    for all channels, or one per channel, or a sequence of those, one per recording).
    """
    values = source_values(recording, motion.source)
    n_ch = values.shape[1]
    if isinstance(motion_noise, str):
        if motion_noise not in MOTION_NOISE:
            raise ValueError(f"motion_noise must be one of {MOTION_NOISE} or noise sds, got {motion_noise!r}")
        if motion_noise == "none":
            return None
        fresh = np.ones(recording.n, bool)
        fresh[motion.stale] = False
        sd = white_noise_sd(recording.t, values, fresh)
    else:
        given = motion_noise
        if isinstance(given, (list, tuple)) and given and isinstance(given[0], (list, tuple, np.ndarray)):
            given = given[i]
        sd = np.broadcast_to(np.asarray(given, dtype=np.float64).reshape(-1), (n_ch,)).copy() if np.size(given) in (
            1, n_ch) else None
        if sd is None or np.any(~np.isfinite(sd)) or np.any(sd < 0):
            raise ValueError(f"motion_noise for recording {i}: expected one non-negative sd or {n_ch} (one per "
                             f"column of {motion.source!r}), got {motion_noise!r}")
    if not np.any(sd > 0):
        return None
    return sd


def noise_xx(recording, motion, sd, n_draws, keep=None, min_share=EIV_NEGLIGIBLE, **kw) -> np.ndarray | None:
    """The moments ``S_xx`` (q, q) the motion noise adds to the rows ``[W | U | y]`` of :func:`prepare`
    (``kw``: its options), by perturbation (:func:`identification.motion_noise.perturbation_moments`);
    ``None`` when they are negligible (below :data:`EIV_NEGLIGIBLE` of every column's energy).

    ``keep``: the grid rows the fit uses (the low-speed rows, chosen on the recorded motion, are left
    out of every draw alike: the draws are prepared without ``low_speed`` and cut to ``keep``).
    ``min_share``: the moments are returned only where some column's noise share exceeds it (default
    :data:`EIV_NEGLIGIBLE`; a negative number: always, e.g. for the variance factor,
    :mod:`identification.ls_adequacy`).
    """
    kw = {**kw, "low_speed": 0.0}

    def rows(d):
        parts = [d.W] + ([] if d.U is None else [d.U]) + [d.y[..., None]]
        x = np.concatenate(parts, axis=2)
        return x if keep is None else x[np.isin(d.keep, keep)]

    def rows_of(rec):
        m = differentiation.wheel_motion(rec, motion.spec, motion.source, stale=motion.stale)
        return rows(prepare(rec, motion=m, source=motion.source, **kw))

    base = rows(prepare(recording, motion=motion, source=motion.source, **kw))
    S = perturbation_moments(recording, motion.source, sd, rows_of, base, n_draws)
    energy = np.sum(base.reshape(-1, base.shape[-1]) ** 2, axis=0)
    share = np.diag(S)[:-1] / np.where(energy[:-1] > 0, energy[:-1], np.inf)
    if not np.any(share > min_share):
        return None
    return S


def report_noise(est, data, sds, motions, n_draws) -> None:
    """``fit["recordings"][i]["motion_noise"]`` and a warning where the correction is large."""
    for i, (d, sd, m, rep) in enumerate(zip(data, sds, motions, est.fit["recordings"])):
        if sd is None:
            rep["motion_noise"] = {"corrected": False, "note": "no motion noise (estimated or given)"}
            continue
        entry = {"source": m.source, "sd": [float(x) for x in sd], "draws": int(n_draws),
                 "corrected": d.noise_xx is not None}
        if d.noise_xx is not None:
            xx = d.noise_xx
            p = d.W.shape[2]
            energy = np.sum(d.W.reshape(-1, p) ** 2, axis=0)
            share = np.diag(xx)[:p] / np.where(energy > 0, energy, np.inf)
            entry["largest_noise_share"] = float(share.max())
            if share.max() > EIV_LARGE:
                est.warnings.append(
                    f"recording {i}: the {m.source} noise (sd {', '.join(f'{x:.3g}' for x in sd)}) is "
                    f"{share.max():.0%} of a regressor column's energy: the errors-in-variables correction is "
                    "first order and may be incomplete (a lower filter cut-off or a less noisy motion group helps)")
        else:
            entry["note"] = f"the noise is below {EIV_NEGLIGIBLE:g} of every regressor column's energy: not corrected"
        rep["motion_noise"] = entry
