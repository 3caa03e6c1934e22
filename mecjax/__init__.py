"""mecjax: a differentiable JAX model of a four-wheeled mecanum robot.

The kinematics and the two dynamic models (the paper's, and the rigid-body
model) are pure functions of (parameters, state, input) that ``jax.jit``,
``jax.vmap`` and ``jax.grad`` go through. Importing mecjax does not change
JAX's configuration; for float64 call
``jax.config.update("jax_enable_x64", True)`` before creating arrays.

``import mecjax`` is light: the submodules (and JAX with them) are imported
on first use of a name (``mecjax.rollout``, ``mecjax.RobotParams``,
``mecjax.sensors``...), so ``mecjax --help`` and tools that only need the
version start fast. ``from mecjax import rollout`` and
``import mecjax.sensors`` work as usual. The function ``mecjax.rollout``
is defined in :mod:`mecjax.fixed_step` (fixed-step integration over
``jax.lax.scan``, with ``stable_dt`` and ``StepSizeWarning``), so no
submodule shares a public name of the package.
"""

from __future__ import annotations

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING

__version__ = "0.1.0"

_SUBMODULES = (
    "actuators",
    "adaptive",
    "controls",
    "core",
    "dynamics",
    "excitation",
    "fixed_step",
    "friction",
    "integrators",
    "kinematics",
    "losses",
    "models",
    "params",
    "recording",
    "sensors",
    "simulation",
    "trajectories",
)
"""The public submodules (``__all__``); any other submodule is also reachable as an attribute."""

_NAMES = {
    "Losses": "losses",
    "MODELS": "params",
    "RobotParams": "params",
    "Recording": "recording",
    "rollout": "fixed_step",
    "State": "state",
    "Trajectory": "state",
    "step": "core",
    "vector_field": "core",
}
"""Each public name of the package and the submodule it comes from."""

__all__ = [
    "Losses",
    "MODELS",
    "RobotParams",
    "Recording",
    "State",
    "Trajectory",
    "rollout",
    "step",
    "vector_field",
    *_SUBMODULES,
]

if _TYPE_CHECKING:  # for type checkers and static documentation tools
    from . import (actuators, adaptive, controls, core, dynamics, excitation, fixed_step, friction, integrators,
                   kinematics, losses, models, params, recording, sensors, simulation, trajectories)
    from .core import step, vector_field
    from .losses import Losses
    from .params import MODELS, RobotParams
    from .recording import Recording
    from .fixed_step import rollout
    from .state import State, Trajectory


def __getattr__(name: str):
    """Import a public name or any submodule (``mecjax.state``, ``mecjax.sharding``...) on first use (PEP 562)."""
    if name in _NAMES:
        value = getattr(_importlib.import_module(f"{__name__}.{_NAMES[name]}"), name)
        globals()[name] = value  # later look-ups skip __getattr__
        return value
    if not name.startswith("__"):
        try:
            return _importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
