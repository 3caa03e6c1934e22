"""Wall time and compile time of the identification estimators on the standard recording.

The standard recording: :func:`mecjax.simulation.simulate_excitation` of the
paper's robot (rigid model) under the default 30 s excitation, sampled at
1 kHz. Each estimator is called twice: the first call (what a user waits
for, compilation included) and a second, warm call. During each call
:class:`~mecjax.benchmarks.timing.compile_time` collects JAX's own
compile events (``jax.monitoring``: tracing to a jaxpr, lowering to MLIR
and XLA compilation, :data:`~mecjax.benchmarks.timing.COMPILE_EVENTS`), so
the first call splits into its compile time and the fit itself.

Before each estimator's first call JAX's in-memory caches are cleared
(``jax.clear_caches()``), so that call compiles as it would in a fresh
process: nothing it needs was compiled for the simulated recording or for
an estimator timed before it. An estimator that cannot be imported, or
fails, is reported as not available (with the reason).
"""

from __future__ import annotations

import importlib
import time

import jax

from .timing import compile_time

ESTIMATORS = (
    ("least_squares", "identification.least_squares", "fit_least_squares", {}),
    ("output_error", "identification.output_error", "fit_output_error", {}),
)


def standard_recording():
    """The 30 s, 1 kHz recording of the paper's robot (rigid model, default excitation)."""
    from ..params import RobotParams
    from ..simulation import simulate_excitation

    return simulate_excitation(RobotParams.paper(), dt=1e-3)


def timed_call(fn, *args, **kwargs) -> dict:
    """Call ``fn(*args, **kwargs)`` once; its wall time and the compile time JAX reports during it.

    Returns:
        ``{"wall_s", "compile_s", "n_compilations", "compile_events"}``:
        wall clock of the call [s]; the compile time inside it [s] (the union
        of the spans of the :data:`~mecjax.benchmarks.timing.COMPILE_EVENTS`,
        i.e. tracing + lowering + XLA compilation); the number of XLA
        compilations; and each event's summed seconds.
    """
    with compile_time() as ct:
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        jax.block_until_ready(out)
        wall = time.perf_counter() - t
    return dict(wall_s=wall, compile_s=ct.seconds, n_compilations=ct.n_compilations,
                compile_events={e.rsplit("/", 1)[-1]: v["s"] for e, v in ct.by_event.items()})


def run(settings=None, cold: bool = True) -> list:
    """Time each estimator; with ``settings.identification_repeat`` false only the first call.

    Args:
        settings: the suite's :class:`~mecjax.benchmarks.suite.Settings` (or ``None``).
        cold: clear JAX's caches before each estimator's first call (a fresh process's compile).

    Returns:
        one dict per estimator: ``first_s`` (first call, wall clock [s]),
        ``compile_s`` (compile time inside the first call [s]),
        ``fit_s = first_s - compile_s``, ``wall_s`` (the warm call, or the
        first where not repeated), ``warm_compile_s`` (compile time inside
        the warm call: ~0 unless the estimator recompiles every call),
        ``n_compilations``, ``compile_events`` and the recording's size.
    """
    repeat = getattr(settings, "identification_repeat", True)
    rows = []
    recording = None
    for name, module_name, fn_name, kwargs in ESTIMATORS:
        try:
            fn = getattr(importlib.import_module(module_name), fn_name)
        except (ImportError, AttributeError) as exc:
            rows.append(dict(estimator=name, available=False, reason=str(exc)))
            continue
        if recording is None:
            recording = standard_recording()
        try:
            if cold:
                jax.clear_caches()
            first = timed_call(fn, recording, **kwargs)
            warm = timed_call(fn, recording, **kwargs) if repeat else None
        except Exception as exc:  # an estimator being developed must not sink the whole benchmark
            rows.append(dict(estimator=name, available=False, reason=f"failed: {type(exc).__name__}: {exc}"))
            continue
        row = dict(estimator=name, available=True, first_s=first["wall_s"], compile_s=first["compile_s"],
                   fit_s=first["wall_s"] - first["compile_s"], n_compilations=first["n_compilations"],
                   compile_events=first["compile_events"], cold=cold,
                   wall_s=(warm or first)["wall_s"], warm=repeat,
                   n_samples=int(len(recording.t)), duration_s=float(recording.t[-1] - recording.t[0]))
        if warm is not None:
            row["warm_compile_s"] = warm["compile_s"]
        rows.append(row)
    return rows
