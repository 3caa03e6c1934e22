"""Timing and memory measurement: medians after warm-up, compile time apart."""

from __future__ import annotations

import functools
import math
import os
import platform
import statistics
import time
from typing import Callable

import jax


def _block(x):
    return jax.block_until_ready(x)


def time_calls(call: Callable[[], object], *, min_runs: int = 3, max_runs: int = 15, budget_s: float = 2.0) -> dict:
    """Call ``call()`` once to warm up, then repeatedly; the median of the timed runs.

    Runs until at least ``min_runs`` timed runs and either ``budget_s``
    seconds spent or ``max_runs`` runs.

    Returns:
        ``{"median_s", "min_s", "runs", "warmup_s", "median_cpu_s"}`` (wall
        clock, and this process's CPU time of the median run).
    """
    return time_interleaved({"call": call}, min_runs=min_runs, max_runs=max_runs, budget_s=budget_s)["call"]


def time_interleaved(calls: dict, *, min_runs: int = 3, max_runs: int = 15, budget_s: float = 2.0) -> dict:
    """:func:`time_calls` for several calls at once, timed in turn (``a, b, c, a, b, c, ...``).

    Ratios between the calls are then measured under the same machine
    state: on a shared machine, timing one call after the other lets the
    load change between them.

    Args:
        calls: name -> ``call()``.
        budget_s: the time budget of each call.

    Returns:
        name -> the :func:`time_calls` dict.
    """
    warmup = {}
    for name, call in calls.items():
        t = time.perf_counter()
        _block(call())
        warmup[name] = time.perf_counter() - t
    times = {name: [] for name in calls}
    cpu = {name: [] for name in calls}

    def more():
        n = len(next(iter(times.values())))
        return n < min_runs or (n < max_runs and all(sum(v) < budget_s for v in times.values()))

    while more():
        for name, call in calls.items():
            t, c = time.perf_counter(), time.process_time()
            _block(call())
            times[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - c)
    return {name: {"median_s": statistics.median(times[name]), "min_s": min(times[name]), "runs": len(times[name]),
                   "warmup_s": warmup[name], "median_cpu_s": statistics.median(cpu[name])} for name in calls}


def compile_timed(fn: Callable, *args) -> dict:
    """``jax.jit(fn)`` compiled ahead of time for ``args``: ``{"compiled", "compile_s", "compile_cpu_s"}``
    (tracing, lowering and XLA compilation, by the wall clock and in this process's CPU time, which
    other processes' load does not inflate)."""
    t, c = time.perf_counter(), time.process_time()
    compiled = jax.jit(fn).lower(*args).compile()
    return {"compiled": compiled, "compile_s": time.perf_counter() - t, "compile_cpu_s": time.process_time() - c}


def compile_and_time_interleaved(fns: dict, *args, **kwargs) -> dict:
    """:func:`compile_and_time` for several functions of the same ``args``, timed with :func:`time_interleaved`."""
    out = {name: compile_timed(fn, *args) for name, fn in fns.items()}
    timed = time_interleaved({name: functools.partial(o["compiled"], *args) for name, o in out.items()}, **kwargs)
    return {name: {**timed[name], **out[name]} for name in fns}


def compile_and_time(fn: Callable, *args, **kwargs) -> dict:
    """``jax.jit(fn)`` compiled ahead of time for ``args`` (timed), then :func:`time_calls`.

    Returns:
        the :func:`time_calls` dict plus :func:`compile_timed`'s ``compile_s``,
        ``compile_cpu_s`` and ``compiled`` (the executable, for cost analysis).
    """
    return compile_and_time_interleaved({"fn": fn}, *args, **kwargs)["fn"]


COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
"""The ``jax.monitoring`` events whose time spans :class:`compile_time` counts.

JAX (``jax._src.dispatch``) records them around each top-level trace of a
jitted function to a jaxpr, each lowering of a jaxpr to an MLIR module and
each XLA backend compilation (with the persistent compilation cache, a
cache read happens inside the last one), for ``jax.jit`` calls, AOT
``.lower().compile()`` and the small jits that run eager operations.
"""


class compile_time:
    """A context manager measuring the time JAX spends compiling while it is active.

    While active, a ``jax.monitoring`` time-span listener collects every
    event of :data:`COMPILE_EVENTS` (tracing to a jaxpr, lowering to MLIR,
    XLA compilation). On exit the listener is unregistered with JAX's public
    ``jax.monitoring.unregister_event_time_span_listener``, so nothing stays
    registered afterwards.

    Attributes (valid after exit, or while active for what happened so far):
        seconds: the compile time [s]: the length of the union of the events'
            time spans (equal to their sum when, as JAX records them, they do
            not overlap; the union also stays right if they ever nested).
        by_event: ``{event: {"s": summed duration [s], "count": n}}``.
        n_compilations: the number of XLA backend compilations.

    Example:
        >>> with compile_time() as ct:
        ...     jax.jit(jnp.sin)(1.0)
        >>> ct.seconds > 0
        True
    """

    def __init__(self, events=COMPILE_EVENTS):
        self.events = tuple(events)
        self.spans = []  # (event, start [s], end [s]) in time.time()
        self._callback = self._listen  # one bound-method object, to unregister exactly it

    def _listen(self, event, start_time, end_time, **kwargs):
        if event in self.events:
            self.spans.append((event, float(start_time), float(end_time)))

    def __enter__(self):
        jax.monitoring.register_event_time_span_listener(self._callback)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_time_span_listener(self._callback)
        return False

    @property
    def seconds(self) -> float:
        """Compile time [s] spent inside the context: the length of the union of the recorded spans."""
        return union_length([(a, b) for _, a, b in self.spans])

    @property
    def by_event(self) -> dict:
        """Per event name: ``{"s": total seconds, "count": number of spans}``."""
        out = {e: {"s": 0.0, "count": 0} for e in self.events}
        for e, a, b in self.spans:
            out[e]["s"] += b - a
            out[e]["count"] += 1
        return out

    @property
    def n_compilations(self) -> int:
        """How many XLA (backend) compilations ran inside the context."""
        return sum(1 for e, _, _ in self.spans if e.endswith("backend_compile_duration"))


def union_length(spans) -> float:
    """The total length of the union of intervals ``[(start, end), ...]`` (overlaps counted once)."""
    total, end = 0.0, -math.inf
    for a, b in sorted(spans):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def cost(compiled) -> dict:
    """XLA's cost analysis of a compiled executable (``flops``, ``transcendentals``, ``bytes accessed``)."""
    analysis = compiled.cost_analysis()
    if isinstance(analysis, (list, tuple)):  # older jax: one dict per computation
        analysis = analysis[0] if analysis else {}
    return {k: float(analysis.get(k, 0.0)) for k in ("flops", "transcendentals", "bytes accessed")}


def memory(compiled) -> dict:
    """XLA's static buffer assignment of a compiled executable, in bytes.

    ``peak_bytes`` is arguments + outputs + temporaries (minus aliased), the
    device memory the call needs.
    """
    m = compiled.memory_analysis()
    if m is None:
        return {"peak_bytes": float("nan")}
    out = {
        "argument_bytes": int(m.argument_size_in_bytes),
        "output_bytes": int(m.output_size_in_bytes),
        "temp_bytes": int(m.temp_size_in_bytes),
        "alias_bytes": int(m.alias_size_in_bytes),
    }
    out["peak_bytes"] = out["argument_bytes"] + out["output_bytes"] + out["temp_bytes"] - out["alias_bytes"]
    return out


def machine() -> dict:
    """The device and host the benchmark runs on, and the load at the time."""
    dev = jax.devices()[0]
    info = {
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
        "n_devices": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "jax": jax.__version__,
    }
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        info["load_average"] = list(os.getloadavg())
    except OSError:
        pass
    return info
