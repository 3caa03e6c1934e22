"""Excitation trajectories for identification: Fourier-series body velocities.

A :class:`FourierExcitation` prescribes the body velocity
``V(t) = [v_x, v_y, beta_dot](t)`` [m/s, m/s, rad/s] as a multi-sine

    F(t) = c + sum_{k=1..n} a_k sin(k w t) + b_k cos(k w t),   w = 2 pi / T,

with ``boundary="periodic"`` taken as is (``V = F``), and with
``boundary="rest"`` multiplied by the window ``sin^2(pi t / D)`` over the
duration ``D`` (``V = 0`` outside ``[0, D]``), so the robot starts and ends
at rest with zero acceleration. The rate ``dV/dt`` comes from ``jax.jvp``,
never finite differences; the torques that drive the motion from the
inverse dynamics of either model (:func:`mecjax.dynamics.inverse_dynamics`
with ``phi_dot = J V``, ``phi_ddot = J dV/dt``): only the body velocity and
its rate are needed, not the pose. The pose follows by integrating
``d/dt [x, y, beta] = R(beta) V`` (:meth:`FourierExcitation.pose`).

:func:`fourier_body_velocity` draws (or takes) coefficients and scales them
(one common factor, never clipping) so that, on a fine grid, the speed
``|v| = sqrt(v_x^2 + v_y^2)``, the yaw rate ``|beta_dot|``, the
acceleration of S ``|dv/dt + beta_dot z x v|`` (frame-independent), the yaw
acceleration ``|beta_ddot|`` and optionally the wheel speeds stay within
the user's bounds. :func:`default_excitation` is the fixed, rich excitation
of ``mecjax demo`` and the identification tests (turning while translating,
so the Coriolis force ``m_pc beta_dot z x v`` separates ``m_pc`` from the
wheels' ``I_k``); :func:`straight_excitation` is a poor one (a straight
line, no turning) for the examples of what goes wrong.

A ``FourierExcitation`` is a pytree (coefficients and initial pose are
leaves; period, duration and boundary are static), so an optimiser can
differentiate torques or information measures with respect to its
coefficients.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, kinematics
from .controls import AbstractTimeControl
from .friction import DEFAULT_SLOPE
from .friction import resolve as resolve_sign
from .params import RobotParams
from .state import State

__all__ = [
    "BOUNDARIES",
    "FourierExcitation",
    "ExcitationTorques",
    "fourier_body_velocity",
    "excitation_torques",
    "bundled_excitation",
    "scale_to_bounds",
    "peaks",
    "default_excitation",
    "straight_excitation",
    "turn_excitation",
    "DEFAULT_BOUNDS",
]

BOUNDARIES = ("rest", "periodic")

# Bounds of the default excitation: speed [m/s], yaw rate [rad/s],
# acceleration of S [m/s^2], yaw acceleration [rad/s^2].
DEFAULT_BOUNDS = dict(v_max=0.5, beta_dot_max=1.5, a_max=1.0, beta_ddot_max=3.0)


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


@dataclasses.dataclass(frozen=True)
class FourierExcitation:
    """A Fourier-series body velocity ``[v_x, v_y, beta_dot](t)`` (see the module docstring).

    Attributes:
        a: (3, n) sine coefficients of ``v_x, v_y, beta_dot`` [m/s, m/s, rad/s].
        b: (3, n) cosine coefficients.
        offset: (3,) constant term ``c``.
        pose0: (3,) initial pose ``[x, y, beta]`` [m, m, rad].
        period: fundamental period ``T`` [s] (harmonic ``k`` has frequency ``k / T``).
        duration: length ``D`` of the excitation [s] (default ``T``).
        boundary: ``"rest"`` (windowed: starts and ends at rest) or ``"periodic"``.
    """

    a: jax.Array
    b: jax.Array
    offset: jax.Array
    pose0: jax.Array
    period: float
    duration: float | None = None
    boundary: str = "rest"

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"FourierExcitation.period must be a positive number of seconds, got {self.period!r}")
        object.__setattr__(self, "period", float(self.period))
        duration = self.period if self.duration is None else self.duration
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"FourierExcitation.duration must be a positive number of seconds, got {duration!r}")
        object.__setattr__(self, "duration", float(duration))
        if self.boundary not in BOUNDARIES:
            raise ValueError(f"FourierExcitation.boundary must be one of {BOUNDARIES}, got {self.boundary!r}")
        shapes = {"a": None, "b": None, "offset": (3,), "pose0": (3,)}
        for name, want in shapes.items():
            value = getattr(self, name)
            if not _concrete(value):
                continue
            arr = np.asarray(value)
            if want is None:
                if arr.ndim != 2 or arr.shape[0] != 3 or arr.shape[1] < 1:
                    raise ValueError(f"FourierExcitation.{name} must have shape (3, n_harmonics), got {arr.shape}")
            elif arr.shape != want:
                raise ValueError(f"FourierExcitation.{name} must have shape {want}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"FourierExcitation.{name} must be finite")
        if _concrete(self.a) and _concrete(self.b) and np.shape(self.a) != np.shape(self.b):
            raise ValueError(f"FourierExcitation.a and .b must have the same shape, got {np.shape(self.a)} and {np.shape(self.b)}")

    @property
    def n_harmonics(self) -> int:
        """Number of harmonics ``K`` of each body-velocity component."""
        return int(np.shape(self.a)[1])

    def replace(self, **changes) -> "FourierExcitation":
        """A copy with some fields changed.

        Args:
            **changes: new values of fields (``a, b, offset, pose0, period,
                duration, boundary``), validated like the constructor.

        Returns:
            The new :class:`FourierExcitation`.
        """
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------
    # Motion
    def fourier(self, t):
        """The unwindowed series ``F(t)`` (3,).

        Args:
            t: time [s], a scalar.

        Returns:
            (3,) ``c + sum_k a_k sin(k w t) + b_k cos(k w t)`` [m/s, m/s, rad/s].
        """
        t = jnp.asarray(t)
        dtype = jnp.result_type(t, self.a)
        k = jnp.arange(1, self.n_harmonics + 1, dtype=dtype)
        wt = 2.0 * jnp.pi / self.period * k * t
        a, b = jnp.asarray(self.a, dtype), jnp.asarray(self.b, dtype)
        return jnp.asarray(self.offset, dtype) + a @ jnp.sin(wt) + b @ jnp.cos(wt)

    def body_velocity(self, t):
        """Body velocity ``V(t) = [v_x, v_y, beta_dot]`` (3,) [m/s, m/s, rad/s] at time ``t`` [s].

        Args:
            t: time [s], a scalar (``jax.vmap`` for many).

        Returns:
            (3,) body velocity [m/s, m/s, rad/s]: ``F(t)`` for
            ``boundary="periodic"``, ``sin^2(pi t / D) F(t)`` inside
            ``[0, D]`` and 0 outside for ``"rest"``.
        """
        F = self.fourier(t)
        if self.boundary == "periodic":
            return F
        t = jnp.asarray(t, F.dtype)
        inside = (t >= 0) & (t <= self.duration)
        window = jnp.where(inside, jnp.sin(jnp.pi * t / self.duration) ** 2, 0.0)
        return window * F

    def velocity_and_rate(self, t):
        """``(V, dV/dt)`` (each (3,)) at time ``t``, the rate by ``jax.jvp``.

        Args:
            t: time [s], a scalar.

        Returns:
            ``(V, dV/dt)``: (3,) [m/s, m/s, rad/s] and (3,) [m/s^2, m/s^2, rad/s^2],
            in the body frame (``dV/dt`` is the derivative of the body-frame
            components, not the acceleration of S).
        """
        t = jnp.asarray(t, jnp.result_type(t, self.a, float))
        return jax.jvp(self.body_velocity, (t,), (jnp.ones_like(t),))

    def world_velocity(self, beta, t):
        """``[x_dot, y_dot, beta_dot]`` (3,) at heading ``beta`` [rad] and time ``t``.

        Args:
            beta: heading [rad].
            t: time [s], a scalar.

        Returns:
            (3,) world-frame velocity ``R(beta) V(t)`` [m/s, m/s, rad/s].
        """
        return kinematics.body_to_world(beta, self.body_velocity(t))

    def pose(self, t, substeps: int = 4):
        """Pose ``[x, y, beta]`` at the times ``t`` (M,) [s], from ``pose0`` at ``t = 0``,
        by RK4 integration of ``d/dt pose = R(beta) V(t)`` with ``substeps``
        steps per interval of ``t`` (``t`` must start at 0 and increase).

        Args:
            t: (M,) times [s], starting at 0, strictly increasing.
            substeps: RK4 steps per interval of ``t``.

        Returns:
            (M, 3) poses [m, m, rad].
        """
        t = jnp.asarray(t, jnp.result_type(self.a, float))
        if _concrete(t):
            tn = np.asarray(t)
            if tn.ndim != 1 or tn.shape[0] < 1 or tn[0] != 0 or np.any(np.diff(tn) <= 0):
                raise ValueError("pose: t must be a 1-D increasing array starting at 0")
        return _integrate_pose(self, t, int(substeps))

    def initial_state(self, params: RobotParams) -> State:
        """The :class:`~mecjax.State` at ``t = 0``: ``pose0``, ``phi = 0``, wheel speeds ``J V(0)``.

        Args:
            params: robot parameters (the geometry gives ``J``, eq. (2.11)).

        Returns:
            :class:`~mecjax.State` with ``pose`` (3,) [m, m, rad], ``phi`` (4,)
            [rad] and ``phi_dot`` (4,) [rad/s].
        """
        return _initial_state(self, params)

    # ------------------------------------------------------------------
    # Torques
    def wheel_motion(self, params: RobotParams, t):
        """``(phi_dot, phi_ddot)`` (each (4,)) = ``(J V, J dV/dt)`` at time ``t``.

        Args:
            params: robot parameters (``J`` of eq. (2.11)).
            t: time [s], a scalar.

        Returns:
            ``(phi_dot, phi_ddot)``: wheel speeds (4,) [rad/s] and wheel
            accelerations (4,) [rad/s^2].
        """
        v, v_dot = self.velocity_and_rate(t)
        return kinematics.inverse(params, v), kinematics.inverse(params, v_dot)

    def torques(self, params: RobotParams, model: str = "rigid", sign: str = "smooth", slope=DEFAULT_SLOPE):
        """The torque history ``tau(t) -> (4,)`` [N m] that drives this motion:
        :func:`mecjax.dynamics.inverse_dynamics` of ``model`` (the rigid model's
        minimum-norm torques, or the paper's (3.28)) at ``phi_dot = J V(t)``,
        ``phi_ddot = J dV/dt``.

        The returned control is a pytree whose coefficients and parameters are
        traced: :func:`mecjax.rollout` compiles once for every excitation and
        robot of the same shapes (and the same model, sign, period, duration
        and boundary).

        Args:
            params: robot parameters.
            model: ``"rigid"`` or ``"paper"``.
            sign: friction sign function, ``"smooth"`` or ``"exact"``, or a sign law
                (``friction.SmoothSign(slope)``, ``friction.ExactSign()``, your own
                :class:`~mecjax.friction.AbstractSign`).
            slope: slope of the smooth sign [s/rad] (a ``SmoothSign``'s own slope replaces it).

        Returns:
            :class:`ExcitationTorques`, ``tau(t) -> (4,)`` [N m] for a scalar ``t`` [s].
        """
        return ExcitationTorques(self, params, model, sign, slope)

    def torque_samples(self, params: RobotParams, t, model: str = "rigid", sign="smooth", slope=DEFAULT_SLOPE):
        """Torques (M, 4) [N m] at the times ``t`` (M,).

        Args:
            params: robot parameters.
            t: (M,) times [s].
            model: ``"rigid"`` or ``"paper"`` (the paper's eq. (3.28)).
            sign, slope: friction sign function (a string or a sign law, as in
                :meth:`torques`) and its slope [s/rad].

        Returns:
            (M, 4) wheel torques [N m], wheels 1..4 = front-left, front-right,
            rear-left, rear-right.
        """
        sign, slope = resolve_sign(sign, slope)
        return _torque_samples(self, params, jnp.asarray(t), model, sign, slope)

    # ------------------------------------------------------------------
    def grid(self, points_per_period: int = 100) -> np.ndarray:
        """A fine time grid over ``[0, duration]`` [s] with at least
        ``points_per_period`` points per period of the highest frequency
        present (at least 2001 points).

        Args:
            points_per_period: points per period of the highest frequency.

        Returns:
            (n,) float64 times [s] from 0 to ``duration``, uniformly spaced.
        """
        f_max = self.n_harmonics / self.period + (1.0 / self.duration if self.boundary == "rest" else 0.0)
        n = max(2001, int(math.ceil(points_per_period * f_max * self.duration)) + 1)
        return np.linspace(0.0, self.duration, n)

    def describe(self) -> dict:
        """A JSON-friendly description (for a recording's ``meta``).

        Returns:
            dict with ``type``, ``period`` [s], ``duration`` [s], ``boundary``,
            ``n_harmonics`` and the coefficients ``a, b`` (3, n), ``offset``
            (3,) and ``pose0`` (3,) as nested lists (SI units).
        """
        return {
            "type": "FourierExcitation",
            "period": self.period,
            "duration": self.duration,
            "boundary": self.boundary,
            "n_harmonics": self.n_harmonics,
            "a": np.asarray(self.a).tolist(),
            "b": np.asarray(self.b).tolist(),
            "offset": np.asarray(self.offset).tolist(),
            "pose0": np.asarray(self.pose0).tolist(),
        }

    @classmethod
    def from_description(cls, d: dict) -> "FourierExcitation":
        """Inverse of :meth:`describe`.

        Args:
            d: a dict as returned by :meth:`describe`.

        Returns:
            The :class:`FourierExcitation`.
        """
        return cls(
            a=np.asarray(d["a"], float),
            b=np.asarray(d["b"], float),
            offset=np.asarray(d["offset"], float),
            pose0=np.asarray(d["pose0"], float),
            period=d["period"],
            duration=d["duration"],
            boundary=d["boundary"],
        )


class ExcitationTorques(AbstractTimeControl):
    """``tau(t)`` of :meth:`FourierExcitation.torques`: a pytree control (the excitation's
    coefficients, the robot's parameters and the slope are traced data, the model and
    sign are static), so a new excitation or robot of the same shapes reuses the
    rollout's compilation.

    Attributes:
        excitation, params, model, sign, slope: as given.
    """

    excitation: FourierExcitation
    params: RobotParams
    model: str = eqx.field(static=True, default="rigid")
    sign: str = eqx.field(static=True, default="smooth")
    slope: Any = DEFAULT_SLOPE

    def __init__(self, excitation: FourierExcitation, params: RobotParams, model="rigid", sign="smooth",
                 slope=DEFAULT_SLOPE):
        self.excitation = excitation
        self.params = params
        self.model = model
        # a sign law's own slope becomes traced data, the law its static alias
        self.sign, self.slope = resolve_sign(sign, slope)

    def __call__(self, t):
        phi_dot, phi_ddot = self.excitation.wheel_motion(self.params, t)
        return dynamics.inverse_dynamics(
            self.params, phi_dot, phi_ddot, model=self.model, sign=self.sign, slope=self.slope
        )


def _flatten(e: FourierExcitation):
    return (e.a, e.b, e.offset, e.pose0), (e.period, e.duration, e.boundary)


def _unflatten(aux, children) -> FourierExcitation:
    obj = object.__new__(FourierExcitation)
    for name, value in zip(("a", "b", "offset", "pose0"), children):
        object.__setattr__(obj, name, value)
    for name, value in zip(("period", "duration", "boundary"), aux):
        object.__setattr__(obj, name, value)
    return obj


jax.tree_util.register_pytree_node(FourierExcitation, _flatten, _unflatten)


@jax.jit
def _initial_state(exc, params):
    dtype = jnp.result_type(exc.a, float)
    return State.from_body(params, jnp.asarray(exc.pose0, dtype), exc.body_velocity(jnp.zeros((), dtype)))


@functools.partial(jax.jit, static_argnames=("model", "sign"))
def _torque_samples(exc, params, t, model, sign, slope):
    return jax.vmap(ExcitationTorques(exc, params, model, sign, slope))(t)


@jax.jit
def _integrate_pose_jit(exc, t, ts):
    def f(s, pose):
        return exc.world_velocity(pose[2], s)

    def interval(pose, t_pair):
        t_a, t_b = t_pair
        h = (t_b - t_a) / ts.shape[0]

        def sub(p, j):
            s = t_a + j * h
            k1 = f(s, p)
            k2 = f(s + h / 2, p + h / 2 * k1)
            k3 = f(s + h / 2, p + h / 2 * k2)
            k4 = f(s + h, p + h * k3)
            return p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        pose, _ = jax.lax.scan(sub, pose, ts)
        return pose, pose

    pose0 = jnp.asarray(exc.pose0, t.dtype)
    _, poses = jax.lax.scan(interval, pose0, (t[:-1], t[1:]))
    return jnp.concatenate([pose0[None], poses])


def _integrate_pose(exc, t, substeps):
    return _integrate_pose_jit(exc, t, jnp.arange(substeps, dtype=t.dtype))


# ----------------------------------------------------------------------
# Bounds


@jax.jit
def _velocity_and_rate_at(exc, t):
    return jax.vmap(exc.velocity_and_rate)(t)


def _grid_signals(exc: FourierExcitation, t, params=None):
    t = jnp.asarray(t, jnp.result_type(exc.a, float))
    v, v_dot = _velocity_and_rate_at(exc, t)
    v, v_dot = np.asarray(v), np.asarray(v_dot)
    p = v_dot[:, :2]  # linear in the scale
    q = v[:, 2:3] * np.stack([-v[:, 1], v[:, 0]], axis=1)  # beta_dot z x v: quadratic in the scale
    out = dict(
        v=np.hypot(v[:, 0], v[:, 1]),
        beta_dot=np.abs(v[:, 2]),
        beta_ddot=np.abs(v_dot[:, 2]),
        p=p,
        q=q,
    )
    if params is not None:
        out["phi_dot"] = np.max(np.abs(np.asarray(jax.vmap(lambda w: kinematics.inverse(params, w))(jnp.asarray(v)))), axis=1)
    return out


def peaks(exc: FourierExcitation, params: RobotParams | None = None, t=None) -> dict:
    """Maxima of the bounded quantities on the grid ``t`` (default :meth:`FourierExcitation.grid`).

    Args:
        exc: the excitation.
        params: robot parameters, to include the wheel speeds (optional).
        t: (M,) grid of times [s], or ``None``.

    Returns:
        dict with ``v`` (speed [m/s]), ``beta_dot`` [rad/s], ``a``
        (acceleration of S [m/s^2]), ``beta_ddot`` [rad/s^2] and, with
        ``params``, ``phi_dot`` (largest wheel speed [rad/s]).
    """
    s = _grid_signals(exc, exc.grid() if t is None else t, params)
    out = {
        "v": float(s["v"].max()),
        "beta_dot": float(s["beta_dot"].max()),
        "a": float(np.hypot(*(s["p"] + s["q"]).T).max()),
        "beta_ddot": float(s["beta_ddot"].max()),
    }
    if params is not None:
        out["phi_dot"] = float(s["phi_dot"].max())
    return out


def _check_bound(name, value):
    if value is None:
        return
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number or None, got {value!r}")


def scale_to_bounds(
    exc: FourierExcitation,
    *,
    v_max: float | None = None,
    beta_dot_max: float | None = None,
    a_max: float | None = None,
    beta_ddot_max: float | None = None,
    phi_dot_max: float | None = None,
    params: RobotParams | None = None,
) -> FourierExcitation:
    """Scale all coefficients by one factor so that the excitation stays within the bounds.

    The largest factor is chosen for which, on :meth:`FourierExcitation.grid`,
    ``|v| <= v_max`` [m/s], ``|beta_dot| <= beta_dot_max`` [rad/s],
    ``|a_S| <= a_max`` [m/s^2], ``|beta_ddot| <= beta_ddot_max`` [rad/s^2] and
    ``max |phi_dot| <= phi_dot_max`` [rad/s] (needs ``params``); ``None``
    leaves a quantity free. At least one bound is active (it reaches its
    limit). The speed, rates and wheel speeds scale linearly, the
    acceleration of S has a quadratic Coriolis part ``beta_dot z x v``: its
    factor is found by bisection on the grid. Nothing is clipped.

    Args:
        exc: the excitation to scale.
        v_max: bound on the speed of S [m/s], or ``None``.
        beta_dot_max: bound on the yaw rate [rad/s], or ``None``.
        a_max: bound on the acceleration of S [m/s^2], or ``None``.
        beta_ddot_max: bound on the yaw acceleration [rad/s^2], or ``None``.
        phi_dot_max: bound on every wheel speed [rad/s], or ``None``.
        params: robot parameters (needed with ``phi_dot_max``).

    Returns:
        The scaled :class:`FourierExcitation` (``a, b, offset`` multiplied by
        one factor; ``pose0``, period, duration and boundary unchanged).
    """
    bounds = dict(v_max=v_max, beta_dot_max=beta_dot_max, a_max=a_max, beta_ddot_max=beta_ddot_max, phi_dot_max=phi_dot_max)
    for name, value in bounds.items():
        _check_bound(name, value)
    if phi_dot_max is not None and params is None:
        raise ValueError("phi_dot_max needs params (the wheel speeds depend on the geometry)")
    if all(v is None for v in bounds.values()):
        raise ValueError("scale_to_bounds needs at least one bound")
    s = _grid_signals(exc, exc.grid(), params if phi_dot_max is not None else None)
    factors = [math.inf]
    for key, bound in (("v", v_max), ("beta_dot", beta_dot_max), ("beta_ddot", beta_ddot_max), ("phi_dot", phi_dot_max)):
        if bound is not None:
            peak = float(s[key].max())
            if peak > 0:
                factors.append(bound / peak)
    scale = min(factors)
    if a_max is not None:
        p, q = s["p"], s["q"]

        def acc(c):
            return float(np.hypot(*(c * p + c * c * q).T).max())

        pn, qn = np.hypot(*p.T), np.hypot(*q.T)
        # Conservative (triangle inequality): c |p| + c^2 |q| <= a_max at every point.
        # The positive root of c^2 |q| + c |p| - a_max, in the form without cancellation.
        with np.errstate(divide="ignore"):
            roots = 2.0 * a_max / (pn + np.sqrt(pn * pn + 4.0 * qn * a_max))
        lo = float(np.min(roots[np.isfinite(roots)])) if np.any(np.isfinite(roots)) else math.inf
        if math.isfinite(lo) and lo > 0:
            hi = lo * 2.0
            while acc(hi) <= a_max and hi < min(scale, 1e12):
                lo, hi = hi, hi * 2.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if acc(mid) <= a_max:
                    lo = mid
                else:
                    hi = mid
            scale = min(scale, lo)
    if not math.isfinite(scale):
        raise ValueError("the excitation is identically zero; nothing to scale")
    return exc.replace(a=np.asarray(exc.a) * scale, b=np.asarray(exc.b) * scale, offset=np.asarray(exc.offset) * scale)


# ----------------------------------------------------------------------
# Generators


def fourier_body_velocity(
    n_harmonics: int = 5,
    period: float = 10.0,
    *,
    duration: float | None = None,
    boundary: str = "rest",
    seed: int = 0,
    coefficients=None,
    pose0=(0.0, 0.0, 0.0),
    v_max: float | None = 0.5,
    beta_dot_max: float | None = 1.5,
    a_max: float | None = 1.0,
    beta_ddot_max: float | None = 3.0,
    phi_dot_max: float | None = None,
    params: RobotParams | None = None,
) -> FourierExcitation:
    """A multi-sine body velocity within bounds on speed and acceleration.

    Args:
        n_harmonics: number of harmonics ``n``.
        period: fundamental period ``T`` [s].
        duration: length [s] (default ``T``; e.g. ``3 T`` repeats the series three times).
        boundary: ``"rest"`` (starts and ends at rest) or ``"periodic"``.
        seed: seed of the random coefficients (standard normal, harmonic
            ``k`` divided by ``k`` so the spectrum falls off), used when
            ``coefficients`` is not given.
        coefficients: ``(a, b)`` or ``(a, b, offset)`` with ``a, b`` (3, n)
            and ``offset`` (3,), to be scaled to the bounds.
        pose0: initial pose (3,) [m, m, rad].
        v_max, beta_dot_max, a_max, beta_ddot_max, phi_dot_max, params:
            bounds, see :func:`scale_to_bounds` (all ``None``: no scaling).

    Returns:
        The :class:`FourierExcitation`.
    """
    if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics or n_harmonics < 1:
        raise ValueError(f"n_harmonics must be a positive integer, got {n_harmonics!r}")
    n = int(n_harmonics)
    if coefficients is None:
        rng = np.random.default_rng(seed)
        k = np.arange(1, n + 1)
        a = rng.standard_normal((3, n)) / k
        b = rng.standard_normal((3, n)) / k
        offset = rng.standard_normal(3) * (0.5 if boundary == "rest" else 0.0)
    else:
        if len(coefficients) not in (2, 3):
            raise ValueError("coefficients must be (a, b) or (a, b, offset)")
        a = np.asarray(coefficients[0], float)
        b = np.asarray(coefficients[1], float)
        offset = np.asarray(coefficients[2], float) if len(coefficients) == 3 else np.zeros(3)
        if a.shape != (3, n) or b.shape != (3, n):
            raise ValueError(f"coefficients a and b must have shape (3, {n}), got {a.shape} and {b.shape}")
    exc = FourierExcitation(a, b, offset, np.asarray(pose0, float), period, duration, boundary)
    bounds = dict(v_max=v_max, beta_dot_max=beta_dot_max, a_max=a_max, beta_ddot_max=beta_ddot_max, phi_dot_max=phi_dot_max)
    if all(v is None for v in bounds.values()):
        return exc
    return scale_to_bounds(exc, params=params, **bounds)


# Fixed coefficients of the default excitation (before scaling): six
# harmonics of v_x, v_y and beta_dot with distinct phases, and a constant
# forward speed and yaw rate, so that the robot turns while it translates.
_DEFAULT_A = np.array(
    [
        [0.80, -0.35, 0.30, -0.20, 0.15, 0.10],
        [0.30, 0.60, -0.25, 0.20, -0.15, 0.10],
        [-1.00, 0.80, 0.90, -0.60, 0.40, -0.30],
    ]
)
_DEFAULT_B = np.array(
    [
        [0.20, 0.40, -0.25, 0.15, 0.10, -0.10],
        [-0.60, 0.25, 0.30, -0.20, 0.15, 0.10],
        [0.80, -1.00, 0.50, 0.60, -0.40, 0.20],
    ]
)
_DEFAULT_OFFSET = np.array([0.40, 0.0, 1.20])


def _default_period(duration):
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    return min(10.0, float(duration))


def default_excitation(duration: float = 30.0, bounds: dict | None = None) -> FourierExcitation:
    """The fixed, rich excitation of ``mecjax demo`` and the identification tests.

    Six harmonics of fundamental period ``min(10 s, duration)`` (0.1-0.6 Hz;
    three periods in the default 30 s), a constant forward speed and yaw rate (the robot
    drives loops while its speed and yaw rate vary), windowed to start and
    end at rest, scaled to :data:`DEFAULT_BOUNDS` (0.5 m/s, 1.5 rad/s,
    1 m/s^2, 3 rad/s^2) unless ``bounds`` is given. Deterministic: no seed.

    Args:
        duration: length [s].
        bounds: keyword arguments of :func:`scale_to_bounds`.

    Returns:
        The :class:`FourierExcitation` (``boundary="rest"``, six harmonics).
    """
    return fourier_body_velocity(
        6,
        _default_period(duration),
        duration=duration,
        boundary="rest",
        coefficients=(_DEFAULT_A, _DEFAULT_B, _DEFAULT_OFFSET),
        **(DEFAULT_BOUNDS if bounds is None else bounds),
    )


def straight_excitation(duration: float = 30.0, direction: float = math.pi / 6, bounds: dict | None = None) -> FourierExcitation:
    """A poor excitation: back and forth along one straight line, never turning.

    The body velocity is ``u(t) [cos(direction), sin(direction), 0]`` with a
    multi-sine ``u`` (the same six harmonics and period as :func:`default_excitation`'s
    ``v_x``), so ``beta_dot = 0``: no Coriolis force, and in the rigid model
    ``m_pc`` and ``I_k`` enter only through ``m_pc + 4 I_k / rho^2`` (and
    ``I_pc`` not at all).

    Args:
        duration: length [s].
        direction: direction of travel in the body frame [rad].
        bounds: keyword arguments of :func:`scale_to_bounds` (default :data:`DEFAULT_BOUNDS`).

    Returns:
        The :class:`FourierExcitation` (``boundary="rest"``, six harmonics).
    """
    d = np.array([math.cos(direction), math.sin(direction), 0.0])
    a = d[:, None] * _DEFAULT_A[0][None, :]
    b = d[:, None] * _DEFAULT_B[0][None, :]
    return fourier_body_velocity(
        6, _default_period(duration), duration=duration, boundary="rest", coefficients=(a, b, np.zeros(3)),
        **(DEFAULT_BOUNDS if bounds is None else bounds),
    )


def turn_excitation(duration: float = 30.0, bounds: dict | None = None) -> FourierExcitation:
    """Turning on the spot: ``v = 0``, a multi-sine yaw rate (the same six
    harmonics as :func:`default_excitation`'s ``beta_dot``). It excites
    ``I_pc`` and the wheels' ``I_k`` but not the mass.

    Args:
        duration: length [s].
        bounds: keyword arguments of :func:`scale_to_bounds` (default :data:`DEFAULT_BOUNDS`).

    Returns:
        The :class:`FourierExcitation` (``boundary="rest"``, six harmonics).
    """
    a = np.zeros((3, 6))
    b = np.zeros((3, 6))
    a[2], b[2] = _DEFAULT_A[2], _DEFAULT_B[2]
    return fourier_body_velocity(
        6, _default_period(duration), duration=duration, boundary="rest", coefficients=(a, b, np.array([0.0, 0.0, 1.2])),
        **(DEFAULT_BOUNDS if bounds is None else bounds),
    )


def bundled_excitation() -> FourierExcitation:
    """The excitation bundled with ``mecjax demo``: :func:`default_excitation` (30 s).

    Returns:
        The :class:`FourierExcitation` (30 s, within :data:`DEFAULT_BOUNDS`).
    """
    return default_excitation()


def excitation_torques(
    params: RobotParams,
    exc: FourierExcitation,
    model: str = "rigid",
    *,
    t=None,
    sign: str = "smooth",
    slope=DEFAULT_SLOPE,
):
    """The torques that drive ``exc`` (inverse dynamics of ``model``).

    Args:
        params: robot parameters.
        exc: the excitation.
        model: ``"rigid"`` or ``"paper"``.
        t: sample times (M,) [s], or ``None``.
        sign, slope: friction sign (a string or a sign law, as in
            :meth:`FourierExcitation.torques`) and slope [s/rad].

    Returns:
        With ``t``: torque samples (M, 4) [N m]; without: the function
        ``tau(t) -> (4,)`` (:class:`ExcitationTorques`, for
        :func:`mecjax.rollout` with ``n_steps``).
    """
    if t is None:
        return exc.torques(params, model, sign, slope)
    return exc.torque_samples(params, t, model, sign, slope)
