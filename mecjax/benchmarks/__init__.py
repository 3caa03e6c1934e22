"""The benchmark suite behind ``mecjax bench`` (and ``experiments/benchmark.py``).

Every figure is the median of several runs after a warm-up run, with the
compile time reported separately and the device named. Modules:

* :mod:`~mecjax.benchmarks.workload`: the standard workload (a batch of
  robots with perturbed parameters, a smooth torque history, 1 ms steps).
* :mod:`~mecjax.benchmarks.timing`: the timing and memory helpers.
* :mod:`~mecjax.benchmarks.numpy_baseline`: the NumPy implementation
  vectorised over the batch that users would otherwise write.
* :mod:`~mecjax.benchmarks.external`: SciPy ``solve_ivp`` and diffrax baselines.
* :mod:`~mecjax.benchmarks.ceiling`: this machine's arithmetic rates and the
  ceiling they set for one robot-step.
* :mod:`~mecjax.benchmarks.cli_bench`: end-to-end wall time of the
  ``mecjax`` commands (``identify`` cold and with a warm compilation cache,
  ``import mecjax``), each in a fresh process.
* :mod:`~mecjax.benchmarks.suite`: the sections, the table and the JSON.

Nothing here changes JAX's configuration at import; :func:`suite.run`
expects the caller (the CLI) to have enabled float64.
"""

SECTIONS = ("rates", "forward", "baselines", "accuracy", "equal_accuracy", "gradient", "memory", "identification",
            "ceiling", "cli")
"""The sections of :func:`suite.run`, in the order they run (here, so that ``mecjax bench --help`` needs no JAX)."""

__all__ = ["SECTIONS", "run"]


def __getattr__(name):
    if name == "run":  # imported on use: the suite imports JAX
        from .suite import run

        return run
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
