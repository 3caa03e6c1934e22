r"""The inverse-dynamics regressor: torques as a linear function of the base parameters.

For each sample the model's inverse dynamics is linear in its base parameters
``theta`` (see :mod:`identification.base_parameters`):

    rigid:  P tau = J_od^T (diag(m_e, m_e, I_e) dV/dt + m_pc beta_dot [-v_y, v_x, 0])
                    + (m_pc f)(g/4) P sgn(phi_dot),       P = J J_od = I - n n^T / 4,
    paper:  tau   = J_od^T diag(m_e, m_e, I_e) J_od phi_ddot + I_k n (n^T phi_ddot)/4
                    + (m_pc f)(g/4) sgn(phi_dot),

with ``V = J_od phi_dot``. So ``tau_model = W(phi_dot, phi_ddot) theta`` with
the (4, p) regressor ``W = d tau_model / d theta``. Rather than writing the
columns out a second time, :func:`base_regressor` takes ``W`` as the exact
forward-mode Jacobian (``jax.jacfwd``) of the models' own inverse dynamics
(``mecjax.models.rigid.inverse_dynamics``, the minimum-norm torques ``P tau``,
and ``mecjax.models.paper.inverse_dynamics``) with respect to ``theta``; the
map is linear, so the Jacobian is the regressor at any point. The tests
compare it with the columns above written by hand.

The rigid model says nothing about the null-space part ``n^T tau`` of the
torques (``J^T n = 0``), so its regression target is the projection
``P tau`` (:func:`target`): for independent torque noise of variance
``sigma^2`` this is the best linear unbiased estimator, and its residuals have
three degrees of freedom per sample.
"""

from __future__ import annotations

import functools
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from mecjax import dynamics, kinematics
from mecjax.friction import DEFAULT_SLOPE, SIGNS
from mecjax.params import RobotParams, check_model

from .base_parameters import BaseParameters, base_parameters, check_geometry
from .lumped import LumpedParams

ROWS_OF_INFORMATION = {"rigid": 3, "paper": 4}


def _params_from_theta(structure: BaseParameters, theta, geometry: Mapping) -> RobotParams:
    """Traceable RobotParams with base parameters ``theta`` (split of m_pc, I_pc arbitrary)."""
    return LumpedParams.from_linear(structure.linear_from_base(theta, geometry), geometry).to_robot()


@functools.partial(jax.jit, static_argnames=("model", "sign", "geometry_items"))
def _regressor(phi_dot, phi_ddot, slope, *, model, sign, geometry_items):
    geometry = dict(geometry_items)
    structure = base_parameters(model)
    dtype = jnp.result_type(phi_dot)
    # any point with m_pc != 0 will do: the torques are linear in theta
    theta0 = structure.base_from_linear(jnp.ones(4, dtype), geometry)

    def tau_of(theta, w, wd):
        p = _params_from_theta(structure, theta, geometry)
        return dynamics.inverse_dynamics(p, w, wd, model=model, sign=sign, slope=slope)

    jac = jax.jacfwd(tau_of)
    return jax.vmap(lambda w, wd: jac(theta0, w, wd))(phi_dot, phi_ddot)


def base_regressor(model: str, geometry: Mapping, phi_dot, phi_ddot, *, sign: str = "smooth", slope=DEFAULT_SLOPE):
    """The regressor ``W`` (N, 4, p) with ``tau_model[k] = W[k] @ theta``.

    Args:
        model: ``"rigid"`` or ``"paper"``.
        geometry: known ``R, r, s_x, s_y`` [m], ``g`` [m/s^2].
        phi_dot: (N, 4) wheel speeds [rad/s].
        phi_ddot: (N, 4) wheel accelerations [rad/s^2].
        sign, slope: the friction sign of the model (``"smooth"`` (4.2) with
            ``slope`` [s/rad], or ``"exact"``).

    Returns:
        (N, 4, p) array (NumPy, the dtype of ``phi_dot``); column ``j`` multiplies
        ``base_parameters(model).names[j]``.
    """
    check_model(model)
    if sign not in SIGNS:
        raise ValueError(f"sign must be one of {SIGNS}, got {sign!r}")
    g = check_geometry(geometry)
    phi_dot = jnp.asarray(phi_dot)
    phi_ddot = jnp.asarray(phi_ddot, dtype=phi_dot.dtype)
    for name, a in (("phi_dot", phi_dot), ("phi_ddot", phi_ddot)):
        if a.ndim != 2 or a.shape[1] != 4:
            raise ValueError(f"{name} must have shape (N, 4), got {a.shape}")
    if phi_dot.shape != phi_ddot.shape:
        raise ValueError(f"phi_dot {phi_dot.shape} and phi_ddot {phi_ddot.shape} must have the same shape")
    out = _regressor(phi_dot, phi_ddot, slope, model=model, sign=sign, geometry_items=tuple(sorted(g.items())))
    return np.asarray(out)


def target(model: str, tau) -> np.ndarray:
    """The part of the measured torques (N, 4) the model explains.

    ``"paper"``: all of ``tau``. ``"rigid"``: ``P tau = tau - lambda n`` with
    ``lambda = n . tau / 4`` (:func:`mecjax.dynamics.null_space_component`),
    the projection onto the range of ``J``.

    Args:
        model: ``"rigid"`` or ``"paper"``.
        tau: (N, 4) measured wheel torques [N m].

    Returns:
        (N, 4) float64 torques [N m] to compare with :func:`predict`.
    """
    check_model(model)
    tau = np.asarray(tau, dtype=np.float64)
    if model == "paper":
        return tau
    lam = np.asarray(dynamics.null_space_component(jnp.asarray(tau)))
    return tau - lam[..., None] * np.asarray(kinematics.NULL_SPACE)


def predict(model: str, geometry: Mapping, theta, phi_dot, phi_ddot, **kw) -> np.ndarray:
    """Model torques (N, 4) ``W theta`` (rigid: the minimum-norm torques ``P tau``).

    Args:
        model: ``"rigid"`` or ``"paper"``.
        geometry: known ``R, r, s_x, s_y`` [m], ``g`` [m/s^2].
        theta: (p,) base parameters in the order of
            ``base_parameters(model).names`` (SI units).
        phi_dot: (N, 4) wheel speeds [rad/s].
        phi_ddot: (N, 4) wheel accelerations [rad/s^2].
        **kw: ``sign``, ``slope`` of :func:`base_regressor`.

    Returns:
        (N, 4) model torques [N m] (NumPy), comparable with :func:`target`.
    """
    return base_regressor(model, geometry, phi_dot, phi_ddot, **kw) @ np.asarray(theta, dtype=np.float64)


def friction_names(friction: str, shared: bool = False) -> tuple[str, ...]:
    """Names of the friction family's coefficients beyond the rolling law.

    Args:
        friction: one of :data:`mecjax.friction.FRICTION_FAMILIES`.
        shared: one coefficient of each kind for all wheels.

    Returns:
        ``()`` for ``"rolling"``; ``tau_c_1..4`` [N m] (or ``tau_c``) for
        ``"coulomb"``; those and ``b_1..4`` [N m s/rad] (or ``b``) for ``"coulomb-viscous"``.
    """
    from mecjax.friction import FRICTION_FAMILIES

    if friction not in FRICTION_FAMILIES:
        raise ValueError(f"friction must be one of {FRICTION_FAMILIES}, got {friction!r}")
    if friction == "rolling":
        return ()
    wheels = ("",) if shared else tuple(f"_{i}" for i in range(1, 5))
    names = tuple(f"tau_c{w}" for w in wheels)
    if friction == "coulomb-viscous":
        names += tuple(f"b{w}" for w in wheels)
    return names


def friction_columns(model: str, phi_dot, friction: str, *, shared: bool = False, sign: str = "smooth",
                     slope=DEFAULT_SLOPE) -> np.ndarray:
    """Regressor columns (N, 4, e) of the friction family's coefficients (:func:`friction_names`).

    The Jacobian of :func:`mecjax.friction.family_moments` with respect to the
    coefficients (the moments are linear in them). For the rigid model the
    wheel speeds are read through the body velocity (``P phi_dot``, as its
    rolling-friction column) and the columns projected by ``P`` like its target.

    Args:
        model: ``"rigid"`` or ``"paper"``.
        phi_dot: (N, 4) wheel speeds [rad/s].
        friction, shared: the family, see :func:`friction_names`.
        sign, slope: the friction sign.

    Returns:
        (N, 4, e) float64 columns (e = ``len(friction_names(friction, shared))``).
    """
    from mecjax.friction import family_moments

    names = friction_names(friction, shared)
    w = np.asarray(phi_dot, dtype=np.float64)
    if not names:
        return np.zeros(w.shape[:1] + (4, 0))
    Pm = np.eye(4) - np.outer(kinematics.NULL_SPACE, kinematics.NULL_SPACE) / 4.0
    if model == "rigid":
        w = w @ Pm
    nc = 1 if shared else 4
    viscous = friction == "coulomb-viscous"

    def moments(coef, wk):
        c = coef[0] if shared else coef[:nc]
        v = (coef[nc] if shared else coef[nc:]) if viscous else None
        return family_moments(wk, c, v, sign, slope)

    coef0 = jnp.ones(len(names), dtype=jnp.float64 if w.dtype == np.float64 else jnp.float32)
    cols = np.asarray(jax.vmap(lambda wk: jax.jacfwd(moments)(coef0, wk))(jnp.asarray(w)))
    if model == "rigid":
        cols = np.einsum("ij,njk->nik", Pm, cols)
    return cols


DAMPINGS = ("none", "body")
"""The body-frame damping choices of the estimators (``damping=``; ``mecjax identify --damping``):
``"none"`` (default) or ``"body"``, the platform's viscous damping ``D = diag(d_x, d_y, d_beta)``
of :mod:`mecjax.losses`."""


def damping_names(damping: str) -> tuple[str, ...]:
    """Names of the body-frame damping coefficients: ``()`` for ``"none"``, ``(d_x, d_y, d_beta)`` for ``"body"``.

    Args:
        damping: one of :data:`DAMPINGS`.

    Returns:
        The names, in the columns' order ([N s/m, N s/m, N m s/rad]).
    """
    if damping not in DAMPINGS:
        raise ValueError(f"damping must be one of {DAMPINGS}, got {damping!r}")
    return () if damping == "none" else ("d_x", "d_y", "d_beta")


def damping_columns(geometry: Mapping, phi_dot, damping: str) -> np.ndarray:
    """Regressor columns (N, 4, e) of the body-frame damping ``D = diag(d_x, d_y, d_beta)``.

    The damping force ``-D V`` on the platform (``V = J_od phi_dot``) has the
    wheel-space generalised forces ``-J_od^T D V`` (virtual work, see
    :mod:`mecjax.losses`), so the inverse dynamics gain ``J_od^T D J_od phi_dot``,
    linear in ``d``: column ``j`` is ``J_od[j, :] V_j`` (the ``j``-th row of
    ``J_od`` times the ``j``-th body velocity). Both models' columns are the
    same: ``J_od^T`` lies in the range of ``J``, so the rigid model's projection
    ``P`` leaves them unchanged, and ``V`` is the same for ``phi_dot`` and ``P phi_dot``.

    Args:
        geometry: known ``R, r, s_x, s_y`` [m].
        phi_dot: (N, 4) wheel speeds [rad/s].
        damping: one of :data:`DAMPINGS`.

    Returns:
        (N, 4, e) float64 columns [m/s times m, ...] (e = ``len(damping_names(damping))``).
    """
    names = damping_names(damping)
    w = np.asarray(phi_dot, dtype=np.float64)
    if not names:
        return np.zeros(w.shape[:1] + (4, 0))
    g = check_geometry(geometry)
    g_y = g["lateral_gain"]
    rho, L = g["R"] + g["r"], g["s_x"] / g_y + g["s_y"]  # the lever L_g with the lateral gain
    J_od = rho / 4.0 * np.array([[1.0, 1.0, 1.0, 1.0], [-g_y, g_y, g_y, -g_y],
                                 [-1.0 / L, 1.0 / L, -1.0 / L, 1.0 / L]])
    V = w @ J_od.T  # (N, 3)
    return J_od.T[None, :, :] * V[:, None, :]


COM_NAMES = ("m_pc_c_x", "m_pc_c_y")
COM_NEEDS_RIGID = ("the centre-of-mass offset (com_offset, --com-offset) needs the rigid model: the paper's model "
                   "has the centre of mass at S (fit model='rigid')")
"""The first moments of mass about S [kg m], ``m_pc c_x`` and ``m_pc c_y`` (``RobotParams.c_x, c_y``: the
centre of mass's offset from S in the body frame), fitted with ``com_offset=True`` (``--com-offset``)."""


def com_names(com_offset: bool) -> tuple[str, ...]:
    """Names of the first-moment coefficients: ``()`` or :data:`COM_NAMES`.

    Args:
        com_offset: whether the fit has the centre-of-mass offset.

    Returns:
        The names, in the columns' order ([kg m]).
    """
    return COM_NAMES if com_offset else ()


@functools.partial(jax.jit, static_argnames=("geometry_items",))
def _com_regressor(phi_dot, phi_ddot, *, geometry_items):
    from mecjax.models import rigid

    geometry = dict(geometry_items)
    dtype = jnp.result_type(phi_dot)
    base = LumpedParams.from_linear(jnp.array([1.0, 1.0, 0.0, 0.0], dtype), geometry).to_robot()

    def tau_of(h, w, wd):  # m_pc = 1: c = h; no friction, and the offset's torques do not depend on the rest
        p = base.replace(c_x=h[0], c_y=h[1])
        return rigid.inverse_dynamics(p, w, wd)

    jac = jax.jacfwd(tau_of)
    h0 = jnp.zeros(2, dtype)
    # the torques are linear in h: the Jacobian less the h = 0 torques' dependence (none) is the column pair
    return jax.vmap(lambda w, wd: jac(h0, w, wd))(phi_dot, phi_ddot)


def com_columns(model: str, geometry: Mapping, phi_dot, phi_ddot) -> np.ndarray:
    """Regressor columns (N, 4, 2) of the first moments ``h = [m_pc c_x, m_pc c_y]`` [kg m].

    The rigid model's inverse dynamics is linear in ``h`` (``mecjax.models.rigid``: the off-diagonal
    inertia ``[-h_y, h_x]`` of the yaw acceleration and ``h_x dv_y/dt - h_y dv_x/dt`` in the yaw row, the
    centripetal ``-beta_dot^2 h`` and the moment ``beta_dot (h . v)``), with columns that depend on the
    motion only: the exact forward-mode Jacobian of ``rigid.inverse_dynamics`` with respect to ``h``
    (written out by hand in the tests). They are minimum-norm torques ``J_od^T F_h``, in the range of
    ``J``, so the rigid model's projection ``P`` leaves them unchanged.

    Args:
        model: ``"rigid"`` (the paper's model has no offset: refused).
        geometry: known ``R, r, s_x, s_y`` [m] (and ``lateral_gain``).
        phi_dot: (N, 4) wheel speeds [rad/s].
        phi_ddot: (N, 4) wheel accelerations [rad/s^2].

    Returns:
        (N, 4, 2) float columns [N m per kg m].
    """
    check_model(model)
    if model != "rigid":
        raise ValueError(COM_NEEDS_RIGID)
    g = check_geometry(geometry)
    phi_dot = jnp.asarray(phi_dot)
    phi_ddot = jnp.asarray(phi_ddot, dtype=phi_dot.dtype)
    return np.asarray(_com_regressor(phi_dot, phi_ddot, geometry_items=tuple(sorted(g.items()))))
