"""mecjax: a differentiable JAX model of a four-wheeled mecanum robot.

The kinematics and the two dynamic models (the paper's, and the rigid-body
model) are pure functions of (parameters, state, input) that ``jax.jit``,
``jax.vmap`` and ``jax.grad`` go through. Importing mecjax does not change
JAX's configuration; for float64 call
``jax.config.update("jax_enable_x64", True)`` before creating arrays.
"""

from . import (
    adaptive,
    dynamics,
    excitation,
    friction,
    integrators,
    kinematics,
    models,
    params,
    recording,
    sensors,
    simulation,
    trajectories,
)
from .params import MODELS, RobotParams
from .recording import Recording
from .rollout import rollout
from .state import State, Trajectory

__version__ = "0.1.0"

__all__ = [
    "MODELS",
    "RobotParams",
    "Recording",
    "State",
    "Trajectory",
    "rollout",
    "adaptive",
    "dynamics",
    "excitation",
    "friction",
    "integrators",
    "kinematics",
    "models",
    "params",
    "recording",
    "sensors",
    "simulation",
    "trajectories",
]
