"""Timing and memory measurement: medians after warm-up, compile time apart."""

from __future__ import annotations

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
    t = time.perf_counter()
    _block(call())
    warmup = time.perf_counter() - t
    times, cpu = [], []
    while len(times) < min_runs or (sum(times) < budget_s and len(times) < max_runs):
        t, c = time.perf_counter(), time.process_time()
        _block(call())
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return {"median_s": statistics.median(times), "min_s": min(times), "runs": len(times), "warmup_s": warmup,
            "median_cpu_s": statistics.median(cpu)}


def compile_and_time(fn: Callable, *args, **kwargs) -> dict:
    """``jax.jit(fn)`` compiled ahead of time for ``args`` (timed), then :func:`time_calls`.

    Returns:
        the :func:`time_calls` dict plus ``compile_s`` (tracing, lowering and
        XLA compilation, wall clock), ``compile_cpu_s`` (the same in this
        process's CPU time, which other processes' load does not inflate) and ``compiled`` (the executable, for cost analysis).
    """
    t, c = time.perf_counter(), time.process_time()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s, compile_cpu_s = time.perf_counter() - t, time.process_time() - c
    out = time_calls(lambda: compiled(*args), **kwargs)
    out["compile_s"] = compile_s
    out["compile_cpu_s"] = compile_cpu_s
    out["compiled"] = compiled
    return out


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
