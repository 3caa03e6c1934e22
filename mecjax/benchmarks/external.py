"""Baselines from other libraries: SciPy ``solve_ivp`` and diffrax.

Both solve the same workload (:mod:`~mecjax.benchmarks.workload`) as
mecjax. SciPy integrates one trajectory at a time (its right-hand side is
the NumPy implementation of :mod:`~mecjax.benchmarks.numpy_baseline` at
batch 1, the fastest way to write it in NumPy); diffrax runs the classical
RK4 tableau at a constant step (diffrax ships no RK4, so it is declared
here from diffrax's own ``ButcherTableau``), jitted and vmapped, on
:func:`mecjax.core.vector_field`, so only the integration machinery differs
from mecjax. Both are optional (the
``bench`` extra): :func:`available` says which can be imported.
"""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np

from .. import core
from ..state import State
from . import workload
from .numpy_baseline import NumpyRobots


def available(name: str) -> bool:
    """Whether the optional package ``name`` (``"scipy"``, ``"diffrax"``) is importable."""
    return importlib.util.find_spec(name) is not None


# ----------------------------------------------------------------- SciPy
def scipy_final_state(values: dict, index: int, t1: float, model: str = "paper", rtol=1e-8, atol=1e-10,
                      method: str = "DOP853"):
    """Integrate robot ``index`` of the batch ``values`` from rest to ``t1`` with ``solve_ivp``.

    Returns:
        ``(y, nfev)``: the state (11,) at ``t1`` and the number of right-hand-side calls.
    """
    from scipy.integrate import solve_ivp

    robot = NumpyRobots({k: v[index : index + 1] for k, v in values.items()}, model)

    def rhs(t, y):
        return robot.derivative(t, y.reshape(11, 1)).ravel()

    sol = solve_ivp(rhs, (0.0, t1), np.zeros(11), method=method, rtol=rtol, atol=atol, t_eval=[t1])
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y[:, -1], sol.nfev


# --------------------------------------------------------------- diffrax
def _diffrax_rk4():
    import diffrax

    class RK4(diffrax.AbstractERK):
        """The classical fourth-order Runge-Kutta method (constant step only)."""

        tableau = diffrax.ButcherTableau(
            a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
            b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
            b_error=np.zeros(4),
            c=np.array([0.5, 0.5, 1.0]),
        )
        interpolation_cls = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

        def order(self, terms):
            return 4

    return RK4()


def diffrax_final_states(model: str = "paper", n_steps: int = workload.N_STEPS, dt: float = workload.DT):
    """A function ``(params_batch, y0_batch (B, 11)) -> (B, 11)`` solving the workload with diffrax RK4.

    The returned function is ``jax.vmap``-ed (jit it yourself, as the suite does).
    """
    import diffrax

    solver = _diffrax_rk4()

    term = diffrax.ODETerm(core.vector_field)

    def one(params, y0):
        sol = diffrax.diffeqsolve(
            term,
            solver,
            t0=0.0,
            t1=n_steps * dt,
            dt0=dt,
            y0=State(y0[0:3], y0[3:7], y0[7:11]),
            args=core.Args(params, workload.torque, model=model),
            stepsize_controller=diffrax.ConstantStepSize(),
            saveat=diffrax.SaveAt(t1=True),
            max_steps=n_steps + 1,
        )
        return jnp.concatenate([x[-1] for x in sol.ys])

    return jax.vmap(one)
