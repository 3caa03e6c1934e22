"""Actuators between the control's output and the wheel torque: torque, current, DC motor.

An actuator maps its input ``u`` (4,) and the wheel speeds ``phi_dot`` (4,)
[rad/s] to the wheel torques (4,) [N m]; :func:`drive` puts one behind any
control of :mod:`mecjax.controls`, and the result is a feedback control
(the DC motor's back-EMF closes a loop through ``phi_dot``), evaluated at
the integrator's stage times by :func:`mecjax.rollout`, differentiable with
respect to every constant.

* :class:`Torque`: ``tau = u`` (today's input).
* :class:`Current`: ``tau = G k_t i eta`` (gear ratio ``G``, torque constant
  ``k_t`` [N m/A], efficiency ``eta``).
* :class:`DCMotor`: duty ``u`` in ``[-1, 1]`` times the supply ``V`` [V]:
  ``tau = G k_t (u V - G k_e phi_dot) / R_a``; at zero duty the driver either
  shorts the windings (``zero_power="brake"``: back-EMF braking, the same
  formula) or opens them (``"coast"``: no torque).

Examples:
    >>> import jax.numpy as jnp, mecjax
    >>> from mecjax import actuators, controls
    >>> motor = actuators.DCMotor(G=19.2, k_t=0.0111, k_e=0.0111, R_a=2.3, V=12.0)
    >>> u = actuators.drive(motor, lambda t: jnp.full(4, 0.2))  # 20 % duty
    >>> mecjax.rollout(mecjax.RobotParams.paper(), mecjax.State.zeros(), u, 1e-3, n_steps=10).pose.shape
    (11, 3)
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax.numpy as jnp

from . import controls

ZERO_POWER = ("brake", "coast")

__all__ = ["AbstractActuator", "Current", "DCMotor", "Driven", "Torque", "ZERO_POWER", "drive"]


class AbstractActuator(eqx.Module):
    """Input ``u`` (4,) and wheel speeds ``phi_dot`` (4,) [rad/s] to wheel torques (4,) [N m]."""

    @abc.abstractmethod
    def torque(self, u, phi_dot):
        """Wheel torques (4,) [N m]."""


class Torque(AbstractActuator):
    """``tau = u`` [N m]."""

    def torque(self, u, phi_dot):
        """``u`` itself."""
        return u


class Current(AbstractActuator):
    """``tau = G k_t i eta`` for motor currents ``i`` [A].

    Attributes:
        G: gear ratio (motor turns per wheel turn).
        k_t: torque constant [N m/A].
        efficiency: gearbox efficiency ``eta`` in ``(0, 1]`` (default 1).
    """

    G: Any
    k_t: Any
    efficiency: Any = 1.0

    def torque(self, u, phi_dot):
        """``G k_t eta i``."""
        return self.G * self.k_t * self.efficiency * u


class DCMotor(AbstractActuator):
    """A DC motor behind a PWM driver: duty ``u`` in ``[-1, 1]``, supply ``V`` [V].

    ``tau = G k_t (u V - G k_e phi_dot) / R_a`` (armature inductance neglected);
    with ``zero_power="coast"`` the torque is 0 where the duty is exactly 0.
    Duties outside ``[-1, 1]`` are the caller's to avoid (they are not clipped).

    Attributes:
        G: gear ratio; k_t: torque constant [N m/A]; k_e: back-EMF constant [V s/rad];
        R_a: armature resistance [Ohm]; V: supply voltage [V];
        zero_power: ``"brake"`` (windings shorted at zero duty) or ``"coast"`` (open).
    """

    G: Any
    k_t: Any
    k_e: Any
    R_a: Any
    V: Any = 12.0
    zero_power: str = eqx.field(static=True, default="brake")

    def __check_init__(self):
        if self.zero_power not in ZERO_POWER:
            raise ValueError(f"DCMotor.zero_power must be one of {ZERO_POWER}, got {self.zero_power!r}")

    def torque(self, u, phi_dot):
        """``G k_t (u V - G k_e phi_dot) / R_a``, or 0 at zero duty when coasting."""
        tau = self.G * self.k_t * (u * self.V - self.G * self.k_e * phi_dot) / self.R_a
        if self.zero_power == "coast":
            tau = jnp.where(u == 0, 0.0, tau)
        return tau


class Driven(controls.AbstractFeedback):
    """A control whose output drives an actuator: a feedback control on the wheel speeds.

    Attributes:
        actuator: the :class:`AbstractActuator`.
        control: a function of time ``u(t)``, a feedback control ``u(t, state)`` (its output
            is the actuator's input), or :class:`~mecjax.controls.Samples` of the input, one row per
            integration step, held over the step by :func:`mecjax.rollout` (the actuator still
            at the stage times).
    """

    actuator: AbstractActuator
    control: Any

    def __call__(self, t, state):
        """The actuator's torque for the control's output at ``(t, state)``."""
        if isinstance(self.control, controls.Samples):
            raise TypeError(
                "an actuator driven by controls.Samples is held per integration step by mecjax.rollout "
                "(pass it to rollout directly); it has no value at a time alone"
            )
        if isinstance(self.control, controls.AbstractFeedback):
            u = self.control(t, state)
        elif callable(self.control):
            u = self.control(t)
        else:
            u = self.control
        return self.actuator.torque(jnp.asarray(u, jnp.result_type(state.phi_dot)), state.phi_dot)


def drive(actuator: AbstractActuator, control) -> Driven:
    """``control`` behind ``actuator``: pass the result to :func:`mecjax.rollout` (with ``n_steps``).

    Args:
        actuator: :class:`Torque`, :class:`Current`, :class:`DCMotor` or your own.
        control: a function of time, a feedback control, a constant (4,) input, or
            :class:`~mecjax.controls.Samples` (one input row per integration step, held over it).

    Returns:
        A :class:`Driven` feedback control, evaluated at the integrator's stage times.
    """
    return Driven(actuator, control)
