r"""Wheel conventions checked before a fit: a flipped wheel sign or a swapped wheel order, named.

mecjax numbers the wheels 1 front-left, 2 front-right, 3 rear-left, 4 rear-right, and a positive wheel
speed or torque drives the robot forward (ERRATA). A log that breaks this for one wheel (a motor wired
the other way round, an encoder counting backwards, two joints mapped to the wrong wheels) gives a fit
that is wrong without looking wrong. Two checks find it, each by trying the corrections a wiring error
needs (each single wheel's sign flipped, each pair of wheels swapped, all four signs flipped) and asking
whether one of them makes the recording consistent where it is not as it is:

* **Kinematic** (wheel motion ``phi`` / ``phi_dot`` together with platform motion ``pose`` / ``twist``):
  the wheel speeds must be the no-slip speeds of the platform's motion, ``phi_dot = J v_body`` (2.9).
  Score: ``e = ||P (phi_dot M) - J v_body|| / ||J v_body||`` over the samples (both filtered alike and
  differentiated where needed), with ``P = I - n n^T / 4`` removing the wheels' counter-spin along
  ``n = [1, 1, -1, -1]`` (which no platform motion shows) and ``M`` the correction's signed permutation
  of the columns.
* **Dynamic** (wheel motion and a torque or current input): the inputs must be what the model's
  inverse dynamics needs for that motion. Score: the least-squares fit's relative residual of the
  (corrected) inputs on the regressor of the (corrected) motion (:mod:`identification.least_squares`,
  the base parameters kept non-negative, :func:`scipy.optimize.nnls` (the regressor built and factored
  once per wheel-motion correction), so that all four torques flipped
  cannot be fitted by negative masses; a current is a torque up to the scale ``G k_t``, which the fit
  absorbs). Without platform motion the
  corrections are tried on the inputs, on the wheel motion and on both (the whole wheel); with it, the
  kinematic check has settled the wheel motion and the inputs are tried alone. Duty-cycle inputs get the
  kinematic check only.

A correction is *named* when the recording as it is scores above :data:`MISMATCH` (kinematic) or
:data:`DYNAMIC_MISMATCH` (dynamic) and the correction scores at least :data:`IMPROVEMENT` times lower.
Those thresholds: a correct recording scores at its noise level (well under 5 % for encoders, motion
capture and torque sensors; 10-15 % for a MuJoCo roller model with slip and soft contacts), a flipped
or swapped wheel at 50-200 %; a correction that removes the error scores at the noise level again. A
recording above the threshold that no correction explains (a wrong geometry, wrong units, slip) is
reported as a note, not as a convention error. A swap can only be seen when the two wheels move
differently (pure straight driving moves all four alike), and a swap of wheels 1 and 2 together with 3
and 4 is the mirror image of the robot, which no wheel data tell apart; the excitations
:mod:`mecjax.excitation` designs move every wheel differently.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import scipy.optimize

from . import differentiation, regression_data
from .differentiation import FilterSpec

MISMATCH = 0.25
"""Kinematic score above which a recording is suspect (relative RMS of the no-slip residual)."""

DYNAMIC_MISMATCH = 0.1
"""Dynamic score above which a recording is suspect (relative RMS of the least-squares torque residual)."""

IMPROVEMENT = 3.0
"""A correction is named when it lowers the suspect score by at least this factor."""

TIE = 1.5
"""Corrections scoring within this factor of the best are named together (the data do not tell them apart)."""

N_VEC = np.array([1.0, 1.0, -1.0, -1.0])
COUNTER_SPIN_FREE = np.eye(4) - np.outer(N_VEC, N_VEC) / 4.0


@dataclasses.dataclass(frozen=True)
class Correction:
    """A signed permutation of the four wheel columns: corrected column ``c`` is ``sign[c] * column[perm[c]]``.

    Attributes:
        perm: (4,) 0-based source column of each corrected column.
        sign: (4,) +1 or -1.
    """

    perm: tuple = (0, 1, 2, 3)
    sign: tuple = (1, 1, 1, 1)

    def apply(self, x):
        """``x`` (N, 4) with its columns corrected."""
        return np.asarray(x)[:, list(self.perm)] * np.asarray(self.sign, dtype=float)

    @property
    def is_identity(self) -> bool:
        """No change."""
        return self.perm == (0, 1, 2, 3) and self.sign == (1, 1, 1, 1)

    def describe(self, what: str) -> str:
        """``"wheel 2's sign is flipped in tau"`` and the like (wheels numbered from 1)."""
        flipped = [c + 1 for c in range(4) if self.sign[c] < 0]
        moved = [c for c in range(4) if self.perm[c] != c]
        parts = []
        if len(moved) == 2:
            parts.append(f"wheels {moved[0] + 1} and {moved[1] + 1} are swapped")
        elif moved:
            parts.append("the wheel order is " + ", ".join(str(p + 1) for p in self.perm))
        if len(flipped) == 4:
            parts.append("all four wheels' signs are flipped")
        elif len(flipped) == 1:
            parts.append(f"wheel {flipped[0]}'s sign is flipped")
        elif flipped:
            parts.append(f"wheels {', '.join(map(str, flipped))} have their signs flipped")
        return " and ".join(parts) + f" in {what}"


def candidates() -> list[Correction]:
    """The corrections tried: each wheel flipped (4), each pair swapped (6), all four flipped (1)."""
    out = []
    for i in range(4):
        out.append(Correction(sign=tuple(-1 if c == i else 1 for c in range(4))))
    for i, j in itertools.combinations(range(4), 2):
        perm = list(range(4))
        perm[i], perm[j] = j, i
        out.append(Correction(perm=tuple(perm)))
    out.append(Correction(sign=(-1, -1, -1, -1)))
    return out


@dataclasses.dataclass(frozen=True)
class ConventionCheck:
    """What :func:`check` found.

    Attributes:
        problems: one line per named convention error (empty when none): a fit refuses these.
        notes: inconsistencies no correction explains (warnings).
        kinematic: ``{"as_recorded": e, "best": e, "correction": text}`` or ``None`` (not checked).
        dynamic: the same for the dynamic check, or ``None``.
    """

    problems: tuple = ()
    notes: tuple = ()
    kinematic: dict | None = None
    dynamic: dict | None = None

    @property
    def ok(self) -> bool:
        """No convention error named."""
        return not self.problems

    def to_json(self) -> dict:
        """A JSON-ready ``dict``."""
        return {"problems": list(self.problems), "notes": list(self.notes), "kinematic": self.kinematic,
                "dynamic": self.dynamic}


def _smoothed(x, t, spec, uniform):
    x = np.asarray(x, dtype=np.float64)
    if uniform and spec.method != "none":
        return differentiation.lowpass(x, 1.0 / float(np.mean(np.diff(t))), spec)
    return x


def _rate(x, t, uniform):
    if uniform:
        return differentiation.derivative(x, float(np.mean(np.diff(t))))
    return np.gradient(x, np.asarray(t, dtype=np.float64), axis=0)


def _kinematics_matrix(geometry) -> np.ndarray:
    from mecjax.recording import lateral_gain_of

    g_y = lateral_gain_of(geometry)[0]  # (2.11) with the rollers' lateral gain (1: the ideal wheel)
    rho = float(geometry["R"]) + float(geometry["r"])
    L = float(geometry["s_x"]) / g_y + float(geometry["s_y"])
    return np.array([[1, -1 / g_y, -L], [1, 1 / g_y, L], [1, 1 / g_y, -L], [1, -1 / g_y, L]], dtype=np.float64) / rho


def _wheel_and_platform_speeds(recording, spec):
    """Measured wheel speeds (N, 4) and the no-slip wheel speeds of the platform motion (N, 4), or ``None``."""
    speeds = wheel_and_body_speeds(recording, spec)
    if speeds is None:
        return None
    w, v_body, keep = speeds
    v = v_body @ _kinematics_matrix(regression_data.geometry_of(recording)).T
    return w[keep], v[keep]


def wheel_and_body_speeds(recording, spec):
    """Measured wheel speeds and the platform's body velocity, both filtered alike, or ``None``.

    Args:
        recording: a :class:`mecjax.recording.Recording`.
        spec: the zero-phase filter (:class:`~identification.differentiation.FilterSpec`).

    Returns:
        ``(w, v_body, keep)``: (N, 4) wheel speeds [rad/s] (from ``phi_dot``, else
        ``phi``), (N, 3) ``[v_x, v_y, beta_dot]`` [m/s, m/s, rad/s] (from ``twist``,
        else ``pose``) and the slice of samples clear of the filter's edges;
        ``None`` without wheel motion or without platform motion.
    """
    t = np.asarray(recording.t, dtype=np.float64)
    uniform = recording.is_uniform()
    if recording.phi_dot is not None:
        w = _smoothed(recording.phi_dot, t, spec, uniform)
    elif recording.phi is not None:
        w = _rate(_smoothed(recording.phi, t, spec, uniform), t, uniform)
    else:
        return None
    if recording.twist is not None:
        v_body = _smoothed(recording.twist, t, spec, uniform)
    elif recording.pose is not None:
        pose = _smoothed(recording.unwrapped_pose(), t, spec, uniform)
        v_world = _rate(pose, t, uniform)
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        v_body = np.stack([c * v_world[:, 0] + s * v_world[:, 1], -s * v_world[:, 0] + c * v_world[:, 1],
                           v_world[:, 2]], 1)
    else:
        return None
    edge = differentiation.edge_samples(1.0 / float(np.median(np.diff(t))), spec) + 1 if spec.method != "none" else 1
    keep = slice(edge, len(t) - edge) if len(t) > 2 * edge + 10 else slice(None)
    return w, v_body, keep


def _kinematic_score(w, v, corr: Correction) -> float:
    scale = float(np.linalg.norm(v))
    if scale == 0.0:
        return float("nan")
    return float(np.linalg.norm(corr.apply(w) @ COUNTER_SPIN_FREE - v)) / scale


def _best(scores: dict):
    """``(correction, score)`` with the lowest score (the first listed of equal ones)."""
    finite = [(c, s) for c, s in scores.items() if np.isfinite(s)]
    return min(finite, key=lambda cs: cs[1]) if finite else (None, float("nan"))


def _ties(scores: dict, best_score: float) -> list:
    """The keys scoring within :data:`TIE` of the best, best first."""
    near = [(s, i, c) for i, (c, s) in enumerate(scores.items()) if np.isfinite(s) and s <= TIE * best_score + 1e-12]
    return [c for _, _, c in sorted(near)]


def _either(texts: list[str]) -> str:
    if len(texts) == 1:
        return texts[0]
    return texts[0] + ", or equally for these data " + " or ".join(texts[1:])


def _dynamic_scores(recording, motion_fix: Correction, families, model, spec):
    """Relative least-squares residuals of the inputs on the regressor, per ``(what, correction)``.

    The regressor (and its normal equations) depends on the wheel-motion correction only: it is built
    once per motion correction (once in all when only the inputs are tried). The corrected inputs' rows
    need no filtering of their own: the zero-phase filter acts along time and the correction (a signed
    permutation) and the rigid model's projection ``P`` act on each sample alike, so
    ``lowpass(P (u M)) = P (lowpass(u) M)``; the inputs are filtered once.
    """
    from . import regressor

    inputs = recording.tau if recording.tau is not None else recording.current
    geometry = regression_data.geometry_of(recording)
    if (recording.torque_hold if recording.tau is not None else "zoh") == "zoh":
        inputs = regression_data.centre_held_torques(inputs)
    rec = recording.replace(**{g: motion_fix.apply(getattr(recording, g)) for g in ("phi", "phi_dot")
                               if getattr(recording, g) is not None})
    motion = differentiation.wheel_motion(rec, spec, "auto")
    inputs = np.asarray(inputs, dtype=np.float64)
    if motion.t.shape != np.shape(recording.t) or not np.array_equal(motion.t, recording.t):
        raise ValueError("the dynamic check needs a uniform time base")
    if spec.method != "none":
        inputs = differentiation.lowpass(inputs, 1.0 / float(np.mean(np.diff(motion.t))), spec)
    systems, cache = {}, {}

    def system(m_fix: Correction):
        if m_fix not in systems:
            data = regression_data.prepare_arrays(motion.t, np.zeros_like(inputs), m_fix.apply(motion.phi_dot),
                                                m_fix.apply(motion.phi_ddot), model, geometry, spec=spec,
                                                trim=motion.edge)
            systems[m_fix] = (_NonNegative(data.W.reshape(-1, data.W.shape[-1])), data.keep)
        return systems[m_fix]

    def score(m_fix: Correction, u_fix: Correction) -> float:
        key = (m_fix, u_fix)
        if key not in cache:
            solver, keep = system(m_fix)
            cache[key] = solver.residual(regressor.target(model, u_fix.apply(inputs[keep])).reshape(-1))
        return cache[key]

    identity = Correction()
    out = {("as recorded", identity): score(identity, identity)}
    for c in candidates():
        for what in families:
            m_fix = c if what in ("wheel motion", "wheel") else identity
            u_fix = c if what in ("inputs", "wheel") else identity
            out[(what, c)] = score(m_fix, u_fix)
    return out


class _NonNegative:
    """``min ||A theta - y|| / ||y||`` over ``theta >= 0`` for one ``A`` and many ``y`` (the base parameters
    are masses, inertias and friction), solved on the normal equations' Cholesky factor (``A`` may have
    many rows): the factor is computed once."""

    def __init__(self, A):
        scale = np.linalg.norm(A, axis=0)
        scale[scale == 0] = 1.0
        self.As = A / scale
        G = self.As.T @ self.As
        self.G = G + np.eye(G.shape[0]) * 1e-12 * np.trace(G)
        self.R = np.linalg.cholesky(self.G).T  # G = R^T R

    def residual(self, y) -> float:
        """The relative residual for the target ``y`` (rows of ``A``,)."""
        yy = float(y @ y)
        if yy == 0.0:
            return float("nan")
        b = self.As.T @ y
        theta = scipy.optimize.nnls(self.R, np.linalg.solve(self.R.T, b))[0]
        return float(np.sqrt(max(yy - 2.0 * b @ theta + theta @ self.G @ theta, 0.0) / yy))


MAX_SAMPLES = 2500
"""Longer recordings are checked on every ``q``-th sample (a few thousand are plenty for the check)."""

_FIELDS = ("tau", "current", "duty", "voltage", "phi", "phi_dot", "pose", "twist", "yaw_rate")


def _decimated(recording):
    """Every ``q``-th sample of a recording longer than :data:`MAX_SAMPLES` (uniform time bases only)."""
    n = recording.n
    q = int(np.ceil(n / MAX_SAMPLES))
    if q <= 1 or not recording.is_uniform():
        return recording
    arrays = {f: np.asarray(getattr(recording, f))[::q] for f in _FIELDS if getattr(recording, f) is not None}
    return recording.replace(t=np.asarray(recording.t)[::q], **arrays)


def _names(recording):
    motion = "/".join(g for g in ("phi", "phi_dot") if getattr(recording, g) is not None) or "the wheel motion"
    inputs = "tau" if recording.tau is not None else "current" if recording.current is not None else "duty"
    return motion, inputs


def check(recording, *, model: str = "rigid", spec: FilterSpec = FilterSpec()) -> ConventionCheck:
    """Look for a flipped wheel sign or a swapped wheel order in ``recording`` (see the module docstring).

    Args:
        recording: a :class:`mecjax.recording.Recording` with its geometry (``R, r, s_x, s_y``).
        model: the model whose inverse dynamics the dynamic check uses.
        spec: the zero-phase filter for smoothing and differentiation (the fit's).

    Returns:
        :class:`ConventionCheck`; its ``problems`` name the wheels (1-based) and the fields.
    """
    motion_name, input_name = _names(recording)
    recording = _decimated(recording)
    problems, notes = [], []
    kinematic = dynamic = None
    motion_fix = Correction()
    speeds = _wheel_and_platform_speeds(recording, spec)
    if speeds is not None:
        w, v = speeds
        as_is = _kinematic_score(w, v, Correction())
        scores = {c: _kinematic_score(w, v, c) for c in candidates()}
        best, best_score = _best(scores)
        kinematic = {"as_recorded": as_is, "best": best_score,
                     "correction": best.describe(motion_name) if best is not None else None}
        if np.isfinite(as_is) and as_is > MISMATCH:
            if best is not None and best_score * IMPROVEMENT < as_is:
                motion_fix = best
                named = _either([c.describe(motion_name) for c in _ties(scores, best_score)])
                problems.append(f"{named}: the wheel speeds match the platform's motion "
                                f"(no-slip residual {100 * best_score:.3g} %) only when corrected so "
                                f"({100 * as_is:.3g} % as recorded)")
            else:
                notes.append(f"the wheel motion ({motion_name}) does not match the platform's motion (no-slip "
                             f"residual {100 * as_is:.3g} %), and no single flipped or swapped wheel explains it: "
                             "check the geometry (R, r, s_x, s_y), the units and for wheel slip")
    has_wheels = recording.phi is not None or recording.phi_dot is not None
    if recording.input_kind in ("tau", "current") and (has_wheels or recording.pose is not None):
        platform = speeds is not None
        families = ("inputs",) if (platform or not has_wheels) else ("wheel", "inputs", "wheel motion")
        try:
            scores = _dynamic_scores(recording, motion_fix, families, model, spec)
        except ValueError as exc:  # too short for the filter, not uniform, ...
            notes.append(f"the torques were not checked against the motion ({exc})")
            scores = None
        if scores is not None:
            as_is = scores.pop(("as recorded", Correction()))
            (what, best), best_score = _best(scores)
            fields = {"inputs": input_name, "wheel motion": motion_name, "wheel": f"{motion_name} and {input_name}"}
            dynamic = {"as_recorded": as_is, "best": best_score, "correction": best.describe(fields[what])}
            if np.isfinite(as_is) and as_is > DYNAMIC_MISMATCH and best_score * IMPROVEMENT < as_is:
                named = _either([c.describe(fields[w]) for w, c in _ties(scores, best_score)])
                if not platform and has_wheels and len(_ties(scores, best_score)) > 1:
                    named += " (wheel data alone cannot tell the robot from its mirror image; a pose or twist can)"
                problems.append(f"{named}: the {input_name} inputs fit the motion (least-squares "
                                f"residual {100 * best_score:.3g} %) only when corrected so ({100 * as_is:.3g} % "
                                "as recorded)")
    return ConventionCheck(tuple(problems), tuple(notes), kinematic, dynamic)
