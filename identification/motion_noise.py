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
