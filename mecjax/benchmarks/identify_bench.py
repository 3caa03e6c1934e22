"""Wall time of the identification estimators on the standard recording.

The standard recording: :func:`mecjax.simulation.simulate_excitation` of the
paper's robot (rigid model) under the default 30 s excitation, sampled at
1 kHz. Each estimator is timed twice: the first call (what a user waits
for, compilation included) and a second, warm call. An estimator that
cannot be imported, or fails, is reported as not available (with the reason).
"""

from __future__ import annotations

import importlib
import time

ESTIMATORS = (
    ("least_squares", "identification.least_squares", "fit_least_squares", {}),
    ("output_error", "identification.output_error", "fit_output_error", {}),
)


def standard_recording():
    """The 30 s, 1 kHz recording of the paper's robot (rigid model, default excitation)."""
    from ..params import RobotParams
    from ..simulation import simulate_excitation

    return simulate_excitation(RobotParams.paper(), dt=1e-3)


def run(settings=None) -> list:
    """Time each estimator; with ``settings.identification_repeat`` false only the first call."""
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
            t = time.perf_counter()
            fn(recording, **kwargs)
            first = time.perf_counter() - t
            wall = first
            if repeat:
                t = time.perf_counter()
                fn(recording, **kwargs)
                wall = time.perf_counter() - t
        except Exception as exc:  # an estimator being developed must not sink the whole benchmark
            rows.append(dict(estimator=name, available=False, reason=f"failed: {type(exc).__name__}: {exc}"))
            continue
        rows.append(dict(estimator=name, available=True, first_s=first, wall_s=wall, warm=repeat,
                         n_samples=int(len(recording.t)), duration_s=float(recording.t[-1] - recording.t[0])))
    return rows
