"""This machine's arithmetic rates and the ceiling they set for one robot-step.

The rates are measured with the same JAX/XLA that runs the rollouts: large
jitted loops over a cache-resident array of ``size`` elements doing nothing
but the operation (``sin``, ``cos``, ``tanh``) or chains of fused
multiply-adds. The ceiling of a step that needs ``n_op`` evaluations of
each operation and ``flops`` other floating-point operations is

    steps/s = 1 / (sum_op n_op / rate_op + flops / rate_flop),

the rate it would reach if nothing but arithmetic cost time (no loop
overhead, no memory traffic, no dependency stalls).
"""

from __future__ import annotations

import math

import jax
import jax.extend.core
import jax.numpy as jnp

from .timing import compile_and_time

TRANSCENDENTALS = ("sin", "cos", "tanh", "exp", "log", "logistic", "sqrt", "rsqrt")
_FMA_CHAIN = 16
_FMA_LANES = 4


def _loop(body, size, iters, dtype):
    x0 = jnp.linspace(0.1, 0.9, size, dtype=dtype)

    def run(x):
        return jax.lax.fori_loop(0, iters, lambda i, x: body(x), x)

    return run, x0


def rates(dtype=jnp.float64, size: int = 4096, iters: int = 400, budget_s: float = 0.5) -> dict:
    """Measured evaluations per second of ``sin``, ``cos``, ``tanh`` and flops per second.

    Each transcendental kernel is ``x <- op(x) + 1`` (the ``+ 1`` keeps the
    argument in a typical range; its cost is included, so the rate is
    slightly conservative). The flop kernel runs four independent chains of
    16 multiply-adds (2 flops each, as XLA counts them) per element.

    Returns:
        ``{"sin": ..., "cos": ..., "tanh": ..., "flop": ...}`` [1/s] by the wall
        clock, and the same per second of this process's CPU time under
        ``"sin_cpu"`` etc.
    """
    one = jnp.asarray(1.0, dtype)
    kernels = {
        "sin": (lambda x: jnp.sin(x) + one, 1),
        "cos": (lambda x: jnp.cos(x) + one, 1),
        "tanh": (lambda x: jnp.tanh(x) + one, 1),
    }

    def fma(x):
        a, b, c, d = x, x * 0.5, x * 0.25, x * 0.125
        for _ in range(_FMA_CHAIN):
            a, b, c, d = (v * jnp.asarray(0.999, dtype) + jnp.asarray(1e-3, dtype) for v in (a, b, c, d))
        return (a + b) + (c + d)

    kernels["flop"] = (fma, 2 * _FMA_CHAIN * _FMA_LANES + 3 + 3)
    out = {}
    for name, (body, per_element) in kernels.items():
        run, x0 = _loop(body, size, iters, dtype)
        timing = compile_and_time(run, x0, budget_s=budget_s)
        out[name] = size * iters * per_element / timing["median_s"]
        out[name + "_cpu"] = size * iters * per_element / timing["median_cpu_s"]
    return out


def count_ops(fn, *args) -> dict:
    """Elementwise evaluations of each transcendental in ``fn(*args)``'s jaxpr (scan lengths included).

    Returns:
        primitive name -> number of element evaluations in one call.
    """
    counts: dict = {}

    def visit(jaxpr, mult):
        for eqn in jaxpr.eqns:
            name = eqn.primitive.name
            if name in TRANSCENDENTALS:
                n = sum(math.prod(v.aval.shape) for v in eqn.outvars)
                counts[name] = counts.get(name, 0) + mult * n
            inner_mult = mult * (eqn.params["length"] if name == "scan" else 1)
            for value in eqn.params.values():
                for sub in value if isinstance(value, (tuple, list)) else (value,):
                    if isinstance(sub, jax.extend.core.ClosedJaxpr):
                        visit(sub.jaxpr, inner_mult)
                    elif isinstance(sub, jax.extend.core.Jaxpr):
                        visit(sub, inner_mult)

    visit(jax.make_jaxpr(fn)(*args).jaxpr, 1)
    return counts


def ceiling(op_counts: dict, flops: float, rate: dict, clock: str = "") -> dict:
    """The arithmetic ceiling [robot-steps/s] of a step and where its time goes.

    Args:
        op_counts: evaluations per robot-step of ``sin``, ``cos``, ``tanh``.
        flops: other floating-point operations per robot-step (XLA's count).
        rate: :func:`rates`.
        clock: ``""`` (wall-clock rates) or ``"_cpu"`` (CPU-time rates).

    Returns:
        ``{"steps_per_s", "seconds_per_step": {op: s}}``; an operation without
        a measured rate is costed like ``sin``.
    """
    seconds = {op: n / rate.get(op + clock, rate["sin" + clock]) for op, n in op_counts.items()}
    seconds["flop"] = flops / rate["flop" + clock]
    return {"steps_per_s": 1.0 / sum(seconds.values()), "seconds_per_step": seconds}
