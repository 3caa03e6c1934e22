r"""The fitted system: an :class:`~identification.result.Estimate` as the robot, motor and delay it describes.

Every validation path (the torque and motion residuals of
:func:`identification.validation.validate`, the k-step prediction of
:func:`identification.prediction.predict_estimate`, the figures drawn from
them) builds the system it simulates with :func:`fitted_system`, so that no
path can drop a fitted term:

* the robot, :class:`mecjax.RobotParams`: ``m_pc, I_pc, I_k, f`` from the
  base parameters (the fixed values included), with ``losses``
  (:class:`mecjax.losses.Losses`) holding the fitted wheel friction
  ``tau_c_1..4`` (or the shared ``tau_c``) [N m], ``b_1..4`` (or ``b``)
  [N m s/rad] and the body damping ``d_x, d_y`` [N s/m], ``d_beta``
  [N m s/rad]. With Coulomb friction the per-wheel moments replace the
  rolling law (the reported ``f`` is only its equivalent ``mean(tau_c) / N``),
  so the simulated robot has ``f = 0``.
* the actuator: the recording's sidecar ``motor`` overlaid by every motor
  quantity the fit reports (the combinations least squares identifies,
  ``k_i = G k_t eta`` [N m/A], ``k_v = G k_t / R_a`` [N m/V], ``b_emf = G^2
  k_t k_e / R_a`` [N m s/rad] (:mod:`identification.actuation`); any of
  ``gear_ratio, k_t, k_e, resistance, efficiency, k_i, k_v, b_emf,
  zero_power`` in ``Estimate.extra["motor"]`` or ``Estimate.parameters``,
  whichever estimator put them there), and the zero-power mode (the sidecar's,
  else the one the fit chose, else ``"brake"``, reported as assumed). It is
  written as a complete sidecar ``motor`` (:attr:`FittedSystem.motor`): the
  sidecar's own constants where the fit changed none, else the equivalent
  motor ``G = 1, R_a = 1`` (current: ``k_t = k_i``; duty: ``k_t = k_v``,
  ``k_e = b_emf / k_v``), which gives the same torques.
* the input delay [s] (``extra["delay"]``, a number or ``{"value": ...}``;
  else ``parameters["delay"]``; else 0).
* the friction sign law and slope, the filter (``fit["filter"]``), the model.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

import mecjax
from mecjax.friction import DEFAULT_SLOPE
from mecjax.losses import Losses

from .differentiation import FilterSpec

MOTOR_QUANTITIES = ("gear_ratio", "k_t", "k_e", "resistance", "efficiency", "k_i", "k_v", "b_emf")
"""Motor quantities a fit may report (``Estimate.extra["motor"]`` or ``Estimate.parameters``)."""

WHEELS = (1, 2, 3, 4)
BODY = ("d_x", "d_y", "d_beta")


@dataclasses.dataclass(frozen=True)
class FittedSystem:
    """What a fit says the robot is (see the module docstring).

    Attributes:
        model: ``"rigid"`` or ``"paper"``.
        params: the robot, :class:`mecjax.RobotParams` with its ``losses`` (``None`` without fitted losses).
        motor: the complete sidecar ``motor`` of the fitted actuator (``gear_ratio``, ``k_t`` [N m/A],
            ``k_e`` [V s/rad], ``resistance`` [Ohm], ``zero_power`` for a duty input; a gearbox efficiency
            is folded into ``k_t``), or ``None`` for a torque input.
        motor_fitted: the motor quantities taken from the fit (name -> value), e.g. ``{"k_v": ..., "b_emf": ...}``.
        zero_power_source: ``"sidecar"``, ``"fit"`` or ``"assumed"`` (``None`` for a torque or current input).
        delay: input delay [s] (the input logged at ``t - delay`` acts at ``t``).
        sign, slope: the friction's sign law (``"smooth"`` or ``"exact"``) and slope [s/rad].
        spec: the fit's zero-phase filter.
        friction: ``"rolling"``, ``"coulomb"`` or ``"coulomb-viscous"``, as the fit's parameters show.
        shared_friction: one Coulomb (viscous) coefficient for all wheels.
        damping: ``"none"`` or ``"body"``.
        com_offset: whether the fit has the centre-of-mass offset (least squares' ``com_offset=True``): then
            ``params`` carries ``c_x``, ``c_y`` and ``theta`` ends with the first moments ``m_pc_c_x, m_pc_c_y``.
        theta: the regression coefficients ``[base parameters; friction family; body damping]`` (p,) for
            :func:`identification.least_squares.prepare`'s ``W`` with the same ``friction``,
            ``shared_friction``, ``damping`` (the rolling column's coefficient 0 with Coulomb friction).
    """

    model: str
    params: mecjax.RobotParams
    motor: dict | None
    motor_fitted: dict
    zero_power_source: str | None
    delay: float
    sign: str
    slope: float
    spec: FilterSpec
    friction: str
    shared_friction: bool
    damping: str
    theta: np.ndarray
    com_offset: bool = False

    def recording(self, recording):
        """``recording`` with its sidecar ``motor`` replaced by the fitted one (a torque input: unchanged)."""
        if recording.input_kind == "tau" or self.motor is None:
            return recording
        return recording.replace(motor=dict(self.motor))

    def actuator(self, recording):
        """``(kind, actuator, u, description)`` of :func:`identification.prediction.actuator_of` with the
        fitted motor."""
        from .prediction import actuator_of

        return actuator_of(recording, self.motor)

    def to_json(self) -> dict:
        """What the validation used, JSON-ready: model, losses, motor, delay, sign law."""
        losses = self.params.losses
        return {
            "model": self.model,
            "friction": self.friction, "shared_friction": self.shared_friction, "damping": self.damping,
            "f": float(self.params.f),
            **({"c_x": float(self.params.c_x), "c_y": float(self.params.c_y)} if self.com_offset else {}),
            "losses": None if losses is None else {k: np.asarray(getattr(losses, k), float).tolist()
                                                   for k in ("tau_c", "b", "d")},
            "motor": self.motor, "motor_fitted": dict(self.motor_fitted), "zero_power_source": self.zero_power_source,
            "delay_s": self.delay, "sign": self.sign, "slope": self.slope,
        }


def _value(x):
    """A number from a number, a :class:`~identification.result.ParameterEstimate` or ``{"value": ...}``."""
    if isinstance(x, dict):
        x = x.get("value")
    x = getattr(x, "value", x)
    if x is None or isinstance(x, (bool, str)):
        return None
    return float(x)


def _param(estimate, name):
    pe = estimate.parameters.get(name)
    return None if pe is None else _value(pe)


def _determined(name, v):
    if v is None or not math.isfinite(v):
        raise ValueError(f"cannot simulate the held-out recording: {name} is not determined by the fit")
    return v


def loss_family(estimate) -> tuple[str, bool, str]:
    """``(friction, shared_friction, damping)`` of the loss coefficients in ``estimate.parameters``."""
    names = set(estimate.parameters)
    shared = "tau_c" in names
    coulomb = shared or any(f"tau_c_{i}" in names for i in WHEELS)
    viscous = "b" in names or any(f"b_{i}" in names for i in WHEELS)
    friction = "coulomb-viscous" if viscous else "coulomb" if coulomb else "rolling"
    if viscous and not coulomb:
        raise ValueError("the fit has viscous wheel friction (b) without Coulomb friction (tau_c): "
                         "no friction family has that")
    damping = "body" if any(n in names for n in BODY) else "none"
    return friction, shared, damping


def _per_wheel(estimate, kind, shared):
    if shared:
        return np.full(4, _determined(kind, _param(estimate, kind)))
    return np.array([_determined(f"{kind}_{i}", _param(estimate, f"{kind}_{i}")) for i in WHEELS])


def fitted_losses(estimate) -> tuple[Losses | None, tuple]:
    """The fitted :class:`mecjax.losses.Losses` (``None`` without loss coefficients) and the coefficients
    in the regressor's order (:func:`identification.regressor.friction_names` then ``damping_names``)."""
    friction, shared, damping = loss_family(estimate)
    if friction == "rolling" and damping == "none":
        return None, ()
    zeros4 = np.zeros(4)
    tau_c = _per_wheel(estimate, "tau_c", shared) if friction != "rolling" else zeros4
    b = _per_wheel(estimate, "b", shared) if friction == "coulomb-viscous" else zeros4
    d = (np.array([_determined(n, _param(estimate, n) if n in estimate.parameters else 0.0) for n in BODY])
         if damping == "body" else np.zeros(3))
    coef = []
    if friction != "rolling":
        coef += [tau_c[0]] if shared else list(tau_c)
    if friction == "coulomb-viscous":
        coef += [b[0]] if shared else list(b)
    if damping == "body":
        coef += list(d)
    return Losses(tau_c=tau_c, b=b, d=d), tuple(float(c) for c in coef)


def _fit_zero_power(estimate):
    for rep in (estimate.fit or {}).get("recordings", []) or []:
        zp = rep.get("zero_power") if isinstance(rep, dict) else None
        v = zp.get("value") if isinstance(zp, dict) else zp
        if v in ("brake", "coast"):
            return v
    v = ((estimate.extra or {}).get("motor") or {}).get("zero_power")
    v = v.get("value") if isinstance(v, dict) else v
    return v if v in ("brake", "coast") else None


def fitted_motor(estimate, recording) -> tuple[dict | None, dict, str | None]:
    """The fitted actuator of ``recording``'s input as a complete sidecar ``motor``.

    Args:
        estimate: the fit.
        recording: the recording whose input drives the robot (its input kind and sidecar ``motor``).

    Returns:
        ``(motor, fitted, zero_power_source)``: the complete ``motor`` (``None`` for a torque input), the
        quantities taken from the fit, and where the zero-power mode came from (see :class:`FittedSystem`).

    Raises:
        ValueError: the input's motor is not determined (named), e.g. ``k_v`` missing or 0.
    """
    from . import actuation

    kind = recording.input_kind
    if kind == "tau":
        return None, {}, None
    side = dict(recording.motor or {})
    extra_motor = (estimate.extra or {}).get("motor") or {}
    fitted = {}
    for name in MOTOR_QUANTITIES:
        v = _value(extra_motor.get(name)) if name in extra_motor else _param(estimate, name)
        if v is not None and math.isfinite(v):
            fitted[name] = v
    consts = {k: side.get(k) for k in actuation.MOTOR_CONSTANTS}
    consts.update({k: fitted[k] for k in actuation.MOTOR_CONSTANTS if k in fitted})
    eff = fitted.get("efficiency")
    if eff is None:  # the gearbox efficiency a least-squares fit of currents used
        eff = next((rep["input"]["efficiency"] for rep in (estimate.fit or {}).get("recordings", []) or []
                    if isinstance(rep, dict) and isinstance(rep.get("input"), dict)
                    and rep["input"].get("kind") == "current" and rep["input"].get("efficiency") is not None), 1.0)
    eff = float(eff)
    act = actuation.actuation(kind, consts, eff)
    combos = dict(act.known)
    combos.update({k: fitted[k] for k in ("k_i", "k_v", "b_emf") if k in fitted})
    if act.ratio is not None and "k_v" in combos and "b_emf" not in combos:
        combos["b_emf"] = act.ratio * combos["k_v"]
    needs = ("k_i",) if kind == "current" else ("k_v", "b_emf")
    missing = [n for n in needs if n not in combos]
    if missing:
        raise ValueError(f"a {kind} input needs {', '.join(missing)}, which neither the sidecar 'motor' nor the fit "
                         "determines")
    zp_side = side.get("zero_power")
    zp_fit = _fit_zero_power(estimate)
    zp, zp_source = ((zp_side, "sidecar") if zp_side else (zp_fit, "fit") if zp_fit else ("brake", "assumed"))
    changed = any(k in fitted for k in ("k_i", "k_v", "b_emf", "efficiency", *actuation.MOTOR_CONSTANTS))
    if not changed and not act.names and (kind == "duty" or eff == 1.0):
        motor = {k: float(consts[k]) if consts[k] is not None else None for k in actuation.MOTOR_CONSTANTS}
    elif kind == "current":  # k_i = G k_t eta
        motor = {"gear_ratio": 1.0, "k_t": combos["k_i"], "k_e": None, "resistance": None}
    else:
        if not combos["k_v"] > 0:
            raise ValueError(f"cannot simulate the held-out recording: the fit's k_v = {combos['k_v']:.3g} N m/V "
                             "drives nothing")
        motor = {"gear_ratio": 1.0, "k_t": combos["k_v"], "k_e": combos["b_emf"] / combos["k_v"], "resistance": 1.0}
    if kind == "duty":
        motor["zero_power"] = zp
    return motor, {k: fitted[k] for k in fitted}, (zp_source if kind == "duty" else None)


def fitted_delay(estimate) -> float:
    """The fit's input delay [s] (``extra["delay"]``, else ``parameters["delay"]``, else 0)."""
    extra = estimate.extra or {}
    d = _value(extra.get("delay")) if extra.get("delay") is not None else _param(estimate, "delay")
    d = 0.0 if d is None else d
    if not math.isfinite(d):
        raise ValueError("cannot simulate the held-out recording: the delay is not determined by the fit")
    return d


PHYSICAL = ("m_pc", "I_pc", "I_k", "f")


def _at_values(estimate, values, g):
    """``estimate`` with its parameters moved to ``values`` (name -> value): ``m_pc, I_pc, I_k, f`` (the
    base parameters recomputed from them for geometry ``g``) and every loss coefficient and motor
    quantity the fit reports. Delay, sign law, filter and zero-power mode stay the fit's."""
    from .base_parameters import base_parameters, params_from_physical

    missing = [n for n in PHYSICAL if values.get(n) is None or not math.isfinite(float(values[n]))]
    names = set(estimate.parameters)
    coefficients = [n for n in names if n in ("tau_c", "b", *BODY) or n.startswith(("tau_c_", "b_"))
                    or n in MOTOR_QUANTITIES]
    missing += sorted(n for n in coefficients if n not in values and not estimate.parameters[n].fixed)
    if missing:
        raise ValueError(f"values: no value for {', '.join(missing)} (the fit's parameters are "
                         f"{', '.join(sorted(names))})")
    phys = {n: float(values[n]) for n in PHYSICAL}
    theta = np.asarray(base_parameters(estimate.model).base_from_physical(params_from_physical(phys, g)), np.float64)
    parameters = dict(estimate.parameters)
    for n in (*PHYSICAL, *coefficients):
        if n in values and n in parameters:
            parameters[n] = dataclasses.replace(parameters[n], value=float(values[n]))
    extra = dict(estimate.extra or {})
    if extra.get("motor"):
        extra["motor"] = {k: (values[k] if k in values else v) for k, v in extra["motor"].items()}
    return dataclasses.replace(estimate, parameters=parameters, base_values=theta, extra=extra)


def fitted_system(estimate, recording, *, geometry=None, values=None) -> FittedSystem:
    """The system the fit ``estimate`` describes, for ``recording``'s geometry and input.

    Args:
        estimate: an :class:`~identification.result.Estimate` of either estimator.
        recording: the :class:`mecjax.recording.Recording` to simulate (its geometry, input kind and
            sidecar ``motor``).
        geometry: overrides of the recording's geometry.
        values: optional name -> value at which to take the system instead of the estimate's values:
            ``m_pc`` [kg], ``I_pc`` [kg m^2], ``I_k`` [kg m^2], ``f`` [m] and each loss coefficient and
            motor quantity the fit reports (e.g. output error's start, ``extra["init"]``); the delay, sign
            law, filter and zero-power mode stay the fit's.

    Returns:
        :class:`FittedSystem`.

    Raises:
        ValueError: a quantity the simulation needs is not determined by the fit, or missing from
            ``values`` (named).
    """
    from . import regression_data
    from .base_parameters import base_parameters
    from .validation import _params

    g = regression_data.geometry_of(recording, geometry)
    if values is not None:
        estimate = _at_values(estimate, values, g)
    extra = estimate.extra or {}
    params = _params(estimate, g)
    friction, shared, damping = loss_family(estimate)
    losses, coef = fitted_losses(estimate)
    theta = np.asarray(estimate.base_values, dtype=np.float64).copy()
    if losses is not None:
        params = params.replace(losses=losses)
    if friction != "rolling":  # the Coulomb moments replace N f
        params = params.replace(f=0.0)
        theta[list(base_parameters(estimate.model).names).index("m_pc_f")] = 0.0
    com = "m_pc_c_x" in estimate.parameters  # the centre-of-mass offset (least squares' com_offset=True)
    if com:
        c = [float(estimate.parameters[k].value) for k in ("c_x", "c_y")]
        if not all(np.isfinite(c)):
            raise ValueError("cannot simulate: the centre-of-mass offset c_x, c_y is not determined by the fit")
        params = params.replace(c_x=c[0], c_y=c[1])
        coef = list(coef) + [float(estimate.parameters[k].value) for k in ("m_pc_c_x", "m_pc_c_y")]
    motor, fitted, zp_source = fitted_motor(estimate, recording)
    f = (estimate.fit or {}).get("filter")
    spec = FilterSpec(**f) if isinstance(f, dict) else FilterSpec()
    return FittedSystem(
        model=estimate.model, params=params, motor=motor, motor_fitted=fitted, zero_power_source=zp_source,
        delay=fitted_delay(estimate), sign=str(extra.get("sign", "smooth")),
        slope=float(extra.get("slope", DEFAULT_SLOPE)), spec=spec, friction=friction, shared_friction=shared,
        damping=damping, theta=np.concatenate([theta, np.asarray(coef, dtype=np.float64)]), com_offset=com)


def torque_recording(system: FittedSystem, recording, *, spec: FilterSpec | None = None, source: str = "auto"):
    """``recording`` as the torque recording the fitted actuator makes of it (for an open-loop replay).

    The inputs, held and delayed by ``system.delay``, through the fitted actuator
    (:mod:`mecjax.actuators`, the back-EMF from the differentiated wheel speeds), on the uniform grid of
    :func:`~identification.differentiation.wheel_motion` (motion groups interpolated there through the
    fresh rows). A torque recording without delay is returned as it is. Replaying these torques open loop
    loses the motor's back-EMF feedback; the k-step prediction keeps the motor in the loop instead.

    Args:
        system: the :class:`FittedSystem`.
        recording: a :class:`mecjax.recording.Recording`.
        spec, source: the differentiation (default: the fit's filter).

    Returns:
        A :class:`mecjax.recording.Recording` with ``tau`` (N', 4) [N m] (zero-order hold).
    """
    from mecjax.recording import Recording

    from . import differentiation

    if recording.input_kind == "tau" and system.delay == 0.0:
        return recording
    spec = system.spec if spec is None else spec
    motion = differentiation.wheel_motion(recording, spec, source)
    s = np.clip(np.searchsorted(recording.t, motion.t - system.delay, side="right") - 1, 0, recording.n - 1)
    kind, act, u, _ = system.actuator(recording)
    tau = np.asarray(act.torque(np.asarray(u[s], np.float64), np.asarray(motion.phi_dot, np.float64)),
                     dtype=np.float64)
    groups, _ = differentiation.resample_motion(recording, motion.t, motion.stale) if motion.resampled else (
        {g: getattr(recording, g) for g in ("phi", "phi_dot", "pose", "twist") if getattr(recording, g) is not None},
        None)
    return Recording(motion.t, tau=tau, **groups, geometry=recording.geometry,
                     meta={**(recording.meta or {}), "hold": "zoh"}, source=recording.source)
