"""Excitation design: choose the Fourier coefficients of a body-velocity
trajectory for the information it carries about the base parameters.

The excitation is a :class:`mecjax.excitation.FourierExcitation` (a
multi-sine body velocity ``V(t) = [v_x, v_y, beta_dot](t)``). Along it the
model's inverse dynamics gives the torques ``tau_k(theta)`` at the grid times
``t_k``; with torque noise of sd ``sigma`` (the inverse-dynamics view of the
identification problem) the Fisher information of the base parameters
``theta`` is

    F = sum_k (d tau_k / d theta)^T (d tau_k / d theta) / sigma^2,

computed by forward-mode differentiation of the model itself
(:func:`mecjax.dynamics.inverse_dynamics` through
:meth:`FourierExcitation.torques`), never a hand-written regressor. The
design maximises ``log det F`` (D-optimality) or minimises the condition
number of the column-scaled regressor, over the coefficients, by gradient
ascent (optax Adam) on a smooth penalty for the bounds on speed, yaw rate,
acceleration and yaw acceleration (quadratic in the relative excess of each
bound on the grid). The result is finally scaled by one common factor onto
the bounds with :func:`mecjax.excitation.scale_to_bounds` (never clipped), so
the returned design respects every bound exactly.

For the paper's model, motions without slip leave ``I_k`` undetermined
(``n^T phi_ddot = 0``), so the design uses the base parameters such motions
determine, ``m_e, I_e, m_pc f``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from mecjax import excitation as _exc
from mecjax.params import RobotParams, check_model

from .lumped import GEOMETRY, LumpedParams

from . import base_parameters as bp

__all__ = ["fisher_information", "design_objective", "design_excitation", "DesignResult", "CRITERIA", "design_names"]

CRITERIA = ("logdet", "cond")
_BOUND_KEYS = ("v_max", "beta_dot_max", "a_max", "beta_ddot_max")


def design_names(model: str) -> tuple:
    """Base parameters a no-slip excitation can determine in ``model``.

    Args:
        model: ``"rigid"`` or ``"paper"``.

    Returns:
        tuple of base-parameter names (``base_parameters(model).names``,
        without ``I_k`` for ``"paper"``).
    """
    names = bp.base_parameters(model).names
    return tuple(n for n in names if not (model == "paper" and n == "I_k"))


def _with_base(params: RobotParams, T_inv, theta):
    """``params`` with its inertia/friction replaced so that its base parameters are
    ``theta``, ``q = T^-1 theta`` (JAX-traceable; the split of ``m_pc`` and ``I_pc``
    is irrelevant to the models)."""
    q = jnp.asarray(T_inv, dtype=jnp.result_type(theta)) @ theta
    return LumpedParams.from_linear(q, {k: getattr(params, k) for k in GEOMETRY}).to_robot()


@functools.partial(jax.jit, static_argnames=("model", "sign"))
def _regressor_jit(params, exc, t, T_inv, model, sign, slope):
    structure = bp.base_parameters(model)
    theta0 = jnp.asarray(structure.base_from_physical(params), dtype=jnp.result_type(exc.a, float))

    def torques(theta):
        return exc.torque_samples(_with_base(params, T_inv, theta), t, model=model, sign=sign, slope=slope)

    return jax.jacfwd(torques)(theta0), theta0


def _regressor(params, exc, t, model, sign="smooth", slope=10.0):
    """``d tau_k / d theta`` (M, 4, p) along the excitation, with respect to the base parameters."""
    geometry = {k: float(getattr(params, k)) for k in bp.GEOMETRY}
    T_inv = np.linalg.inv(bp.base_parameters(model).transform(geometry))
    return _regressor_jit(params, exc, jnp.asarray(t), jnp.asarray(T_inv), model, sign, slope)


@functools.partial(jax.jit, static_argnames=("sign",))
def _com_regressor_jit(params, exc, t, sign, slope):
    """``d tau_k / d h`` (M, 4, 2) of the first moments ``h = m_pc (c_x, c_y)`` [kg m] (rigid model)."""
    m = params.m_pc

    def torques(h):
        return exc.torque_samples(params.replace(c_x=h[0] / m, c_y=h[1] / m), t, model="rigid", sign=sign,
                                  slope=slope)

    return jax.jacfwd(torques)(jnp.zeros(2, jnp.result_type(exc.a, float)))


def fisher_information(params: RobotParams, exc, *, model: str = "rigid", t=None, noise_sd: float = 1.0,
                       sign: str = "smooth", slope: float = 10.0, relative: bool = True, com_offset: bool = False):
    """Fisher information of the base parameters carried by an excitation.

    Args:
        params: the robot (its current best parameter values).
        exc: :class:`mecjax.excitation.FourierExcitation`.
        model: ``"rigid"`` or ``"paper"``.
        t: (M,) sample times [s] (default: 1 kHz over the duration... capped
            to the excitation's fine grid :meth:`~FourierExcitation.grid`).
        noise_sd: torque noise standard deviation [N m] of one sample.
        relative: information about the *relative* base parameters
            ``theta_i / theta_i0`` (dimensionless, so ``log det`` does not
            depend on units); otherwise about ``theta`` itself.
        com_offset: also the first moments ``m_pc_c_x, m_pc_c_y`` [kg m] of the centre-of-mass
            offset (rigid model; least squares' ``com_offset``), relative to ``m_pc (s_x + s_y) / 10``
            (an offset may be 0) with ``relative``.

    Returns:
        ``(F, names)``: ``F`` (p, p) for the base parameters ``names`` that a
        no-slip motion determines (:func:`design_names`).
    """
    check_model(model)
    if com_offset and model != "rigid":
        from .regressor import COM_NEEDS_RIGID

        raise ValueError(COM_NEEDS_RIGID)
    t = jnp.asarray(exc.grid() if t is None else t)
    Y, theta0 = _regressor(params, exc, t, model, sign, slope)
    names = bp.base_parameters(model).names
    keep = [names.index(n) for n in design_names(model)]
    Y = Y[..., jnp.asarray(keep)]
    if relative:
        Y = Y * theta0[jnp.asarray(keep)]
    names = design_names(model)
    if com_offset:
        from .regressor import COM_NAMES

        Yh = _com_regressor_jit(params, exc, t, sign, slope)
        if relative:
            Yh = Yh * (params.m_pc * (params.s_x + params.s_y) / 10.0)
        Y = jnp.concatenate([Y, Yh], axis=-1)
        names = names + COM_NAMES
    Y = Y.reshape(-1, len(names)) / noise_sd
    return Y.T @ Y, names


def _criterion(F, criterion):
    if criterion == "logdet":
        sign, logdet = jnp.linalg.slogdet(F)
        return logdet
    d = jnp.sqrt(jnp.diag(F))
    s = jnp.linalg.eigvalsh(F / d[:, None] / d[None, :])
    return -0.5 * jnp.log(s[-1] / s[0])  # -log cond of the column-scaled regressor


def design_objective(params, exc, *, model="rigid", criterion="logdet", t=None, noise_sd=1.0):
    """The design criterion of ``exc``: ``log det F`` (``"logdet"``) or
    ``-log cond`` of the column-scaled regressor (``"cond"``); larger is better.

    Args:
        params: the robot (its current best parameter values).
        exc: :class:`mecjax.excitation.FourierExcitation`.
        model: ``"rigid"`` or ``"paper"``.
        criterion: ``"logdet"`` or ``"cond"``.
        t: (M,) sample times [s] (default: the excitation's grid).
        noise_sd: torque noise standard deviation [N m] of one sample.

    Returns:
        The criterion as a float (dimensionless: ``F`` is the information on
        the relative base parameters of :func:`fisher_information`).

    Raises:
        ValueError: if ``criterion`` is unknown.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    F, _ = fisher_information(params, exc, model=model, t=t, noise_sd=noise_sd)
    return float(_criterion(F, criterion))


def _penalty(exc, t, bounds):
    """Smooth bound penalty: sum of squared relative excesses over the grid."""
    v, v_dot = jax.vmap(exc.velocity_and_rate)(t)
    speed = jnp.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + 1e-12)
    acc = v_dot[:, :2] + v[:, 2:3] * jnp.stack([-v[:, 1], v[:, 0]], axis=1)
    acc = jnp.sqrt(jnp.sum(acc**2, axis=1) + 1e-12)
    total = 0.0
    for key, x in (("v_max", speed), ("beta_dot_max", jnp.abs(v[:, 2])), ("a_max", acc),
                   ("beta_ddot_max", jnp.abs(v_dot[:, 2]))):
        if bounds.get(key) is not None:
            total = total + jnp.sum(jax.nn.relu(x / bounds[key] - 1.0) ** 2)
    return total


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """An optimised excitation.

    Attributes:
        excitation: the design, scaled onto the bounds.
        initial: the initial guess, scaled onto the same bounds.
        objective, objective_initial: the criterion of each (larger is better).
        logdet, logdet_initial: ``log det`` of the relative Fisher information.
        cond, cond_initial: condition numbers of the column-scaled regressor.
        peaks: the design's peak speed, yaw rate, accelerations.
        history: criterion (before the final scaling) per optimisation step.
        names: the base parameters designed for.
    """

    excitation: object
    initial: object
    objective: float
    objective_initial: float
    logdet: float
    logdet_initial: float
    cond: float
    cond_initial: float
    peaks: dict
    history: list
    names: tuple


def _summary(params, exc, model, t, noise_sd):
    F, _ = fisher_information(params, exc, model=model, t=t, noise_sd=noise_sd)
    F = np.asarray(F)
    logdet = float(np.linalg.slogdet(F)[1])
    d = np.sqrt(np.diag(F))
    ev = np.linalg.eigvalsh(F / d[:, None] / d[None, :])
    return logdet, float(math.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else math.inf


def design_excitation(
    params: RobotParams,
    *,
    model: str = "rigid",
    init=None,
    n_harmonics: int = 5,
    period: float = 10.0,
    duration: float | None = None,
    bounds: dict | None = None,
    criterion: str = "logdet",
    noise_sd: float = 1.0,
    steps: int = 150,
    learning_rate: float = 0.05,
    penalty: float = 1e3,
    n_grid: int = 400,
    seed: int = 0,
) -> DesignResult:
    """Optimise a Fourier-series excitation for the information it carries.

    Args:
        params: the robot (nominal parameter values: the design is local).
        model: ``"rigid"`` or ``"paper"``.
        init: initial :class:`~mecjax.excitation.FourierExcitation`; default
            :func:`mecjax.excitation.fourier_body_velocity` with ``n_harmonics``,
            ``period``, ``duration`` and ``seed``.
        bounds: ``v_max`` [m/s], ``beta_dot_max`` [rad/s], ``a_max`` [m/s^2],
            ``beta_ddot_max`` [rad/s^2] (default
            :data:`mecjax.excitation.DEFAULT_BOUNDS`).
        criterion: ``"logdet"`` (maximise ``log det F``) or ``"cond"``
            (minimise the column-scaled regressor's condition number).
        noise_sd: torque noise sd [N m] (shifts ``log det`` only).
        steps, learning_rate: Adam iterations and step size (on coefficients
            normalised by their initial RMS).
        penalty: weight of the bound penalty.
        n_grid: grid points of the optimisation (the final scaling and the
            reported numbers use the excitation's fine grid).

    Returns:
        :class:`DesignResult`.
    """
    import optax

    check_model(model)
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    if int(steps) != steps or steps < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    bounds = dict(_exc.DEFAULT_BOUNDS if bounds is None else bounds)
    unknown = set(bounds) - set(_BOUND_KEYS)
    if unknown:
        raise ValueError(f"bounds: unknown key(s) {sorted(unknown)}; expected some of {_BOUND_KEYS}")
    if init is None:
        init = _exc.fourier_body_velocity(n_harmonics, period, duration=duration, seed=seed, **bounds)
    else:
        init = _exc.scale_to_bounds(init, **bounds)
    t_opt = jnp.linspace(0.0, init.duration, int(n_grid))
    scale = float(np.sqrt(np.mean(np.concatenate([np.ravel(init.a), np.ravel(init.b)]) ** 2)))

    def unpack(u):
        return init.replace(a=u[0] * scale, b=u[1] * scale, offset=u[2] * scale)

    def loss(u):
        exc = unpack(u)
        F, _ = fisher_information(params, exc, model=model, t=t_opt, noise_sd=noise_sd)
        return -_criterion(F, criterion) + penalty * _penalty(exc, t_opt, bounds)

    u = (jnp.asarray(init.a) / scale, jnp.asarray(init.b) / scale, jnp.asarray(init.offset) / scale)
    opt = optax.adam(learning_rate)
    state = opt.init(u)

    @jax.jit
    def step(u, state):
        value, grad = jax.value_and_grad(loss)(u)
        updates, state = opt.update(grad, state, u)
        return optax.apply_updates(u, updates), state, value

    history = []
    best_u, best = u, math.inf
    for _ in range(int(steps)):
        u_new, state, value = step(u, state)
        value = float(value)
        history.append(-value)
        if value < best:
            best, best_u = value, u
        u = u_new
    design = _exc.scale_to_bounds(unpack(best_u), **bounds)
    t_fine = jnp.asarray(design.grid())
    ld, cd = _summary(params, design, model, t_fine, noise_sd)
    ld0, c0 = _summary(params, init, model, t_fine, noise_sd)
    obj = ld if criterion == "logdet" else -math.log(cd)
    obj0 = ld0 if criterion == "logdet" else -math.log(c0)
    if obj < obj0:  # never return a worse design than the start
        design, ld, cd, obj = init, ld0, c0, obj0
    return DesignResult(
        excitation=design,
        initial=init,
        objective=obj,
        objective_initial=obj0,
        logdet=ld,
        logdet_initial=ld0,
        cond=cd,
        cond_initial=c0,
        peaks=_exc.peaks(design),
        history=history,
        names=design_names(model),
    )
