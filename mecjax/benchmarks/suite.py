"""The benchmark suite: sections, the printed table and the JSON report.

:func:`run` measures, in one process and one run:

* ``rates``: this machine's ``sin``/``cos``/``tanh``/flop rates (:mod:`.ceiling`);
* ``forward``: batched forward rollouts of the workload (robot-steps/s),
  both models, RK4 and semi-implicit Euler, float64 and float32;
* ``baselines``: NumPy (vectorised), diffrax (RK4, jitted and vmapped) and
  SciPy ``solve_ivp`` (DOP853, rtol 1e-8, one trajectory at a time), each
  with its ratio to mecjax on the same configuration and batch;
* ``accuracy``: the final-state error of mecjax's RK4 at 1 ms and of SciPy
  against a tight DOP853 reference (the ``baselines`` SciPy ratios compare
  with RK4 at a fixed 1 ms step, whatever the errors);
* ``equal_accuracy``: SciPy against mecjax at equal accuracy, one 10 s
  trajectory: for each SciPy tolerance, its error against the reference,
  the coarsest RK4 step of a grid reaching at least that accuracy
  (:func:`scan_dt`, :func:`choose_dt`), and the ratio of the times per
  trajectory at those settings;
* ``gradient``: reverse- and forward-mode gradients with respect to all
  physical parameters through a rollout, as a ratio to the forward rollout;
* ``memory``: XLA's buffer assignment for that gradient at 1e4-1e6 steps,
  with and without checkpointing (and the time trade-off where run);
* ``identification``: wall time of each estimator on the standard
  30 s, 1 kHz recording (where the estimators are importable);
* ``ceiling``: flops and transcendentals per robot-step and the fraction
  of this machine's arithmetic ceiling the rollouts reach;
* ``cli``: end-to-end wall time of ``mecjax identify`` on a 30 s, 1 kHz
  recording (least squares and output error, each with a cold and then a
  warm persistent compilation cache) and of ``import mecjax``, each in a
  fresh process (:mod:`.cli_bench`).

Each figure is the median after a warm-up run; compile times are separate.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..params import FIELDS
from ..fixed_step import rollout
from . import ceiling as ceiling_mod
from . import SECTIONS  # defined in the package, so that ``mecjax bench --help`` needs no JAX
from . import external, numpy_baseline, workload
from .timing import (compile_and_time, compile_and_time_interleaved, compile_timed, cost, machine, memory, time_calls,
                     time_interleaved)

MODELS = ("paper", "rigid")
METHODS = ("rk4", "semi_implicit_euler")
DTYPES = ("float64", "float32")
HEADLINE = ("paper", "rk4")
SCIPY_RTOLS = (1e-8, 1e-6)  # as the issue asks, and looser: the accuracy section shows which matches mecjax
EQUAL_ACCURACY_RTOLS = (1e-10, 1e-8, 1e-6)  # SciPy tolerances of the equal-accuracy comparison
DT_GRID = tuple(x * 1e-3 for x in (0.25, 0.3125, 0.4, 0.5, 0.625, 0.8, 1, 1.25, 1.6, 2, 2.5, 3.125, 4, 5, 6.25, 8,
                                    10, 12.5))
"""RK4 steps [s] of the equal-accuracy scan: ratios of about 1.25, each dividing 10 s (and 1 s) exactly."""
DT_GRID_QUICK = tuple(x * 1e-3 for x in (0.25, 0.5, 1, 2, 2.5, 4, 5, 8, 10, 12.5))
"""The ``--quick`` form's coarser grid (fewer compilations; the chosen step can only be coarser-grained)."""
REFERENCE_TOL = 1e-13  # rtol = atol of the DOP853 reference solution


@dataclasses.dataclass(frozen=True)
class Settings:
    """What to measure. :meth:`quick` finishes in under 3 minutes on 2 cores."""

    n_steps: int = workload.N_STEPS
    batches: tuple = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)
    other_batches: tuple = (1, 16, 256, 4096)  # for the configurations other than HEADLINE
    vmap_batches: tuple = (1, 16, 256, 4096)  # the headline through jax.vmap of one-robot rollouts
    numpy_batches: tuple = (1, 16, 256, 4096, 65536)
    numpy_work: float = 2e6  # robot-steps per NumPy run (fewer steps at large batch)
    diffrax_batches: tuple = (1, 256, 4096)
    diffrax_work: float = 4e6
    scipy_trajectories: int = 2
    scipy_t1: float = workload.N_STEPS * workload.DT
    gradient_steps: int = workload.N_STEPS
    memory_steps: tuple = (10_000, 100_000, 1_000_000)
    memory_time_max_steps: int = 100_000
    identification_repeat: bool = True  # time a second, warm call of each estimator
    equal_accuracy_t1: float = workload.N_STEPS * workload.DT  # the trajectory of the equal-accuracy comparison [s]
    equal_accuracy_rtols: tuple = EQUAL_ACCURACY_RTOLS
    equal_accuracy_runs: int = 3  # timed SciPy runs (after a warm-up) per tolerance
    equal_accuracy_batch: int = 256  # also time the chosen step on this many trajectories at once (per trajectory)
    dt_grid: tuple = DT_GRID
    dt_halvings: int = 3  # finer steps than the grid's finest, where that is not accurate enough
    budget_s: float = 2.0
    huge_work: float = 1e7  # above this many robot-steps per run: one timed run after the warm-up
    max_work: float = 2e7  # robot-steps per mecjax run: larger batches run fewer steps
    gradient_batch: int = 64  # the batched gradient (one loss summed over robots)
    gradient_batch_steps: int = 1000
    sections: tuple = SECTIONS
    dtypes: tuple = DTYPES
    cli_duration_s: float = 30.0  # the recording ``identify`` fits end to end [s] (at 1 kHz)
    cli_import_runs: int = 5  # fresh interpreters timing ``import mecjax``
    cli_no_figures: bool = True  # also a warm ``identify --no-figures`` per method (what the figures cost)
    cli_timeout_s: float = 900.0  # per command

    @classmethod
    def quick(cls, **changes) -> "Settings":
        """The ``--quick`` settings: fewer steps and batch sizes (under 3 minutes); ``changes`` override fields."""
        values = dict(
            n_steps=1000,
            batches=(1, 16, 256, 4096),
            other_batches=(256,),
            vmap_batches=(256,),
            numpy_batches=(1, 16, 4096),
            numpy_work=2e6,
            diffrax_batches=(256,),
            diffrax_work=1e6,
            scipy_trajectories=1,
            scipy_t1=1.0,
            gradient_steps=1000,
            memory_steps=(10_000, 1_000_000),
            memory_time_max_steps=10_000,
            identification_repeat=False,
            equal_accuracy_runs=1,
            dt_grid=DT_GRID_QUICK,
            gradient_batch=16,
            gradient_batch_steps=200,
            budget_s=0.5,
            cli_import_runs=3,
            cli_no_figures=False,
        )
        values.update(changes)
        return cls(**values)


def _dtype(name):
    return {"float64": jnp.float64, "float32": jnp.float32}[name]


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------- mecjax
def mecjax_final_state(model: str, method: str, n_steps: int, dt: float = workload.DT, vmap: bool = False):
    """``(params_batch, state_batch) -> final State batch``: the workload through :func:`mecjax.rollout`.

    The batch goes to :func:`mecjax.rollout` as a batched pytree (the fast,
    recommended way); ``vmap=True`` runs ``jax.vmap`` of the one-robot call
    instead (same results, shown for comparison).
    """

    def final(params, state0):
        traj = rollout(params, state0, workload.torque, dt, n_steps=n_steps, model=model, method=method,
                       save_every=n_steps)
        return jax.tree_util.tree_map(lambda x: x[..., -1, :], traj.state)

    return jax.vmap(final) if vmap else final


def _runs_for(work, settings):
    return dict(min_runs=1, max_runs=1) if work > settings.huge_work else dict(budget_s=settings.budget_s)


def _forward(model, method, dtype_name, batch, n_steps, settings, dt=workload.DT, vmap=False):
    """:func:`forward_row`, also returning the compiled executable and its arguments."""
    dtype = _dtype(dtype_name)
    fn = mecjax_final_state(model, method, n_steps, dt, vmap=vmap)
    args = (workload.batch_params(batch, dtype), workload.batch_state(batch, dtype))
    t = compile_and_time(fn, *args, **_runs_for(batch * n_steps, settings))
    row = dict(impl="mecjax (vmap)" if vmap else "mecjax", model=model, method=method, dtype=dtype_name, batch=batch,
               n_steps=n_steps, dt=dt, compile_s=t["compile_s"], compile_cpu_s=t["compile_cpu_s"],
               median_s=t["median_s"], median_cpu_s=t["median_cpu_s"], runs=t["runs"],
               robot_steps_per_s=batch * n_steps / t["median_s"],
               robot_steps_per_cpu_s=batch * n_steps / t["median_cpu_s"])
    return row, t["compiled"], args


def forward_row(model, method, dtype_name, batch, n_steps, settings, dt=workload.DT, vmap=False) -> dict:
    """One forward-rollout measurement (compile time, median wall time, robot-steps/s) of mecjax for a model,
    method, dtype, batch size and step ``dt`` [s]; ``vmap=True``: through ``jax.vmap`` of one-robot calls."""
    return _forward(model, method, dtype_name, batch, n_steps, settings, dt, vmap)[0]


def _steps_for(batch, settings):
    """10,000 steps, fewer where ``batch * n_steps`` would exceed ``settings.max_work`` (same per-step cost)."""
    return int(min(settings.n_steps, max(100, settings.max_work // batch)))


def section_forward(settings) -> list:
    """Forward-rollout rows for every dtype, model, method and batch size of ``settings``."""
    rows = []
    for dtype_name in settings.dtypes:
        for model in MODELS:
            for method in METHODS:
                batches = settings.batches if (model, method) == HEADLINE else settings.other_batches
                for batch in batches:
                    row = forward_row(model, method, dtype_name, batch, _steps_for(batch, settings), settings)
                    _log(f"forward {model} {method} {dtype_name} B={batch}: "
                         f"{row['robot_steps_per_s']:.3g} robot-steps/s (compile {row['compile_s']:.2f} s)")
                    rows.append(row)
    # The same headline rollouts through jax.vmap of one-robot calls, for comparison.
    for batch in settings.vmap_batches if "float64" in settings.dtypes else ():
        row = forward_row(*HEADLINE, "float64", batch, _steps_for(batch, settings), settings, vmap=True)
        _log(f"forward (vmap) {HEADLINE[0]} {HEADLINE[1]} float64 B={batch}: {row['robot_steps_per_s']:.3g} robot-steps/s")
        rows.append(row)
    return rows


def _lookup(rows, **key):
    for r in rows:
        if all(r.get(k) == v for k, v in key.items()):
            return r
    return None


# -------------------------------------------------------------- baselines
def section_baselines(settings, forward_rows) -> list:
    """The baselines (NumPy, SciPy ``solve_ivp``, diffrax) on the same work, each with its ratio to the matching mecjax row."""
    rows = []

    def ratio(row):
        ref = _lookup(forward_rows, impl="mecjax", model=row["model"], method=row["method"], dtype=row["dtype"],
                      batch=row["batch"])
        if ref is not None:
            row["mecjax_speedup"] = ref["robot_steps_per_s"] / row["robot_steps_per_s"]
            if "median_cpu_s" in row:
                row["mecjax_speedup_cpu"] = ref["robot_steps_per_cpu_s"] * row["median_cpu_s"] / (row["batch"] * row["n_steps"])
        return row

    # NumPy, vectorised over the batch.
    for dtype_name in settings.dtypes:
        np_dtype = np.float64 if dtype_name == "float64" else np.float32
        for model in MODELS:
            for method in METHODS:
                if (model, method) != HEADLINE and (dtype_name != "float64" or method != "rk4"):
                    continue  # NumPy: RK4 of both models in float64, the headline also in float32
                for batch in settings.numpy_batches:
                    n = int(min(settings.n_steps, max(50, settings.numpy_work // batch)))
                    robots = numpy_baseline.NumpyRobots(workload.params_values(batch), model, dtype=np_dtype)
                    y0 = numpy_baseline.initial_state(batch, np_dtype)
                    t = time_calls(lambda: robots.rollout(y0, workload.DT, n, method), min_runs=3, max_runs=3)
                    row = ratio(dict(impl="numpy", model=model, method=method, dtype=dtype_name, batch=batch,
                                     n_steps=n, median_s=t["median_s"], median_cpu_s=t["median_cpu_s"],
                                     runs=t["runs"], robot_steps_per_s=batch * n / t["median_s"]))
                    _log(f"numpy {model} {method} {dtype_name} B={batch}: {row['robot_steps_per_s']:.3g} "
                         f"(mecjax x{row.get('mecjax_speedup', float('nan')):.1f})")
                    rows.append(row)

    # diffrax RK4, jitted and vmapped.
    if external.available("diffrax"):
        for model in MODELS:
            for batch in settings.diffrax_batches:
                n = int(min(settings.n_steps, max(100, settings.diffrax_work // batch)))
                fn = external.diffrax_final_states(model, n)
                args = (workload.batch_params(batch), jnp.zeros((batch, 11)))
                # mecjax on exactly the same number of steps, timed in turn with diffrax (same load)
                mj_fn = mecjax_final_state(model, "rk4", n, workload.DT)
                mj_args = (workload.batch_params(batch), workload.batch_state(batch))
                dfx = compile_timed(fn, *args)
                dfx_run, mj_run = dfx["compiled"], compile_timed(mj_fn, *mj_args)["compiled"]
                timed = time_interleaved({"diffrax": lambda: dfx_run(*args), "mecjax": lambda: mj_run(*mj_args)},
                                         budget_s=settings.budget_s)
                t, ref = timed["diffrax"], timed["mecjax"]
                row = dict(impl="diffrax", model=model, method="rk4", dtype="float64", batch=batch, n_steps=n,
                           compile_s=dfx["compile_s"], median_s=t["median_s"], runs=t["runs"],
                           robot_steps_per_s=batch * n / t["median_s"])
                row["mecjax_robot_steps_per_s"] = batch * n / ref["median_s"]
                row["mecjax_speedup"] = t["median_s"] / ref["median_s"]
                row["median_cpu_s"] = t["median_cpu_s"]
                row["mecjax_speedup_cpu"] = t["median_cpu_s"] / ref["median_cpu_s"]
                _log(f"diffrax {model} B={batch}: {row['robot_steps_per_s']:.3g} (mecjax x{row['mecjax_speedup']:.1f})")
                rows.append(row)
    else:
        rows.append(dict(impl="diffrax", available=False))

    # SciPy solve_ivp DOP853, looped over trajectories.
    if external.available("scipy"):
        values = workload.params_values(max(settings.scipy_trajectories, 1))
        n = int(round(settings.scipy_t1 / workload.DT))
        for model, rtol in ((m, r) for m in MODELS for r in SCIPY_RTOLS):
            times, cpu, nfev = [], [], []
            for i in range(settings.scipy_trajectories + 1):  # the first one warms up
                t0, c0 = time.perf_counter(), time.process_time()
                _, nf = external.scipy_final_state(values, i % settings.scipy_trajectories, settings.scipy_t1, model,
                                                   rtol=rtol, atol=rtol * 1e-2)
                if i:
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                    nfev.append(nf)
            median = float(np.median(times))
            ref = forward_row(model, "rk4", "float64", 1, n, settings)
            row = dict(impl="scipy", model=model, method=f"DOP853 rtol={rtol:g}", dtype="float64", batch=1, n_steps=n,
                       median_s=median, runs=len(times), nfev=int(np.median(nfev)),
                       robot_steps_per_s=n / median, mecjax_robot_steps_per_s=ref["robot_steps_per_s"],
                       mecjax_speedup=ref["robot_steps_per_s"] * median / n,
                       median_cpu_s=float(np.median(cpu)),
                       mecjax_speedup_cpu=float(np.median(cpu)) / ref["median_cpu_s"],
                       mecjax_dt=workload.DT, comparison=FIXED_STEP_NOTE)
            _log(f"scipy {model} rtol={rtol:g}: {median:.3f} s per trajectory (mecjax x{row['mecjax_speedup']:.0f})")
            rows.append(row)
    else:
        rows.append(dict(impl="scipy", available=False))
    return rows


FIXED_STEP_NOTE = "mecjax RK4 at a fixed 1 ms step, not at equal accuracy (see equal_accuracy)"


# --------------------------------------------------------------- accuracy
def section_accuracy(settings) -> list:
    """Final-state errors of mecjax RK4 (1 ms) and SciPy DOP853 (rtol 1e-8) against DOP853 at rtol 1e-13."""
    if not external.available("scipy"):
        return [dict(available=False)]
    rows = []
    values = workload.params_values(1)
    t1 = settings.scipy_t1
    n = int(round(t1 / workload.DT))
    for model in MODELS:
        ref, _ = external.scipy_final_state(values, 0, t1, model, rtol=1e-13, atol=1e-13)
        sp = {rtol: external.scipy_final_state(values, 0, t1, model, rtol=rtol, atol=rtol * 1e-2)[0]
              for rtol in SCIPY_RTOLS}
        fn = jax.jit(mecjax_final_state(model, "rk4", n))
        s = fn(workload.batch_params(1), workload.batch_state(1))
        mj = np.concatenate([np.asarray(s.pose[0]), np.asarray(s.phi[0]), np.asarray(s.phi_dot[0])])
        scale = np.abs(ref).max()
        rows.append(dict(model=model, t1=t1, max_abs_state=float(scale),
                         mecjax_rk4_1ms_error=float(np.abs(mj - ref).max()),
                         scipy_dop853_error={f"{r:g}": float(np.abs(y - ref).max()) for r, y in sp.items()}))
        _log(f"accuracy {model}: mecjax {rows[-1]['mecjax_rk4_1ms_error']:.2e}, scipy {rows[-1]['scipy_dop853_error']}")
    return rows


# ---------------------------------------------------------- equal accuracy
def steps_for_dt(dt: float, t1: float):
    """The number of steps of ``dt`` [s] in ``t1`` [s] where ``dt`` divides ``t1`` (to 1e-9 relative), else ``None``."""
    n = int(round(t1 / dt))
    return n if n >= 1 and abs(n * dt - t1) <= 1e-9 * t1 else None


def _stable(error, diverged):
    return math.isfinite(error) and error <= diverged


def scan_dt(error_of, grid, t1, *, target, stop_above=math.inf, halvings=3, diverged=math.inf) -> list:
    """Final-state errors of a fixed-step method over a grid of steps, the finest first.

    Tries the steps of ``grid`` that divide ``t1`` from the finest up and
    stops after the first one that is unstable (error not finite or above
    ``diverged``) or less accurate than ``stop_above``: no coarser step is
    tried (:func:`choose_dt` could not pick one for a target up to
    ``stop_above``, since it needs every finer step accurate). Then, while the finest step
    tried is not accurate enough (error above ``target``), halves it, at
    most ``halvings`` times, stopping early once halving no longer reduces
    the error at least twofold (a round-off or reference-solution floor).

    Args:
        error_of: ``dt -> error``, the method's error at step ``dt`` [s] (a
            float, not finite where the method blew up).
        grid: steps [s] to try (any order; those not dividing ``t1`` are skipped).
        target: the smallest error :func:`choose_dt` will be asked for.
        stop_above: the largest error it will be asked for.
        t1: duration of the trajectory [s]; a step must divide it.
        halvings: how many times the finest step may be halved.
        diverged: an error above this counts as unstable (e.g. the state's scale).

    Returns:
        ``[(dt, error), ...]`` by increasing ``dt``, each step tried once.

    Raises:
        ValueError: no step of ``grid`` divides ``t1``.
    """
    steps = sorted(dt for dt in set(grid) if steps_for_dt(dt, t1))
    if not steps:
        raise ValueError(f"no step of the grid {tuple(grid)} divides t1 = {t1} s")
    out = []
    for dt in steps:
        out.append((dt, float(error_of(dt))))
        if not (_stable(out[-1][1], diverged) and out[-1][1] <= stop_above):
            break
    for _ in range(halvings):
        dt0, e0 = out[0]
        if _stable(e0, diverged) and e0 <= target:
            break
        dt = dt0 / 2
        if not steps_for_dt(dt, t1):
            break
        out.insert(0, (dt, float(error_of(dt))))
        if _stable(e0, diverged) and not out[0][1] < e0 / 2:
            break
    return out


def choose_dt(scan, target, diverged=math.inf):
    """The coarsest step whose error, and that of every finer step scanned, is at most ``target``.

    Requiring every finer step to be accurate too keeps an accidental
    cancellation of errors at one coarse step from being picked.

    Args:
        scan: ``[(dt, error), ...]`` as returned by :func:`scan_dt` (any order).
        target: the error to reach (at most).
        diverged: an error above this counts as unstable (never chosen).

    Returns:
        the step [s], or ``None`` where even the finest scanned step misses ``target``.
    """
    best = None
    for dt, err in sorted(scan):
        if not (_stable(err, diverged) and err <= target):
            break
        best = dt
    return best


def _state_vector(s, i=0):
    return np.concatenate([np.asarray(s.pose[i]), np.asarray(s.phi[i]), np.asarray(s.phi_dot[i])])


def section_equal_accuracy(settings) -> list:
    """SciPy ``solve_ivp`` (DOP853) against mecjax RK4, and mecjax's adaptive solver, at equal accuracy, one trajectory.

    For each model, on robot 0 of the workload over ``settings.equal_accuracy_t1``
    (10 s): the reference is DOP853 at rtol = atol = :data:`REFERENCE_TOL`;
    each error is the largest absolute difference of the 11 state components
    at the end. For each tolerance of ``settings.equal_accuracy_rtols``
    (atol = rtol / 100, as in ``baselines``), SciPy's error and its median
    time per trajectory (after a warm-up run) are measured; mecjax's RK4
    (:func:`scan_dt` over ``settings.dt_grid``, batch 1, float64, each step
    compiled apart and timed as in ``forward``, from the finest step up to
    the first one less accurate than every tolerance) is run at the
    coarsest step reaching at least SciPy's accuracy (:func:`choose_dt`), and the speed-up
    at equal accuracy is SciPy's time per trajectory over mecjax's.

    Returns:
        one row per model and tolerance: ``scipy_error``, ``scipy_s``,
        ``mecjax_dt``, ``mecjax_error``, ``mecjax_s``,
        ``speedup_equal_accuracy`` (``None`` where no step reaches SciPy's
        accuracy, ``reached`` false), ``speedup_fixed_1ms`` (RK4 at 1 ms,
        whatever its error) and ``mecjax_dt_scan``, the whole
        work-precision scan of the model (``dt``, ``error``, ``median_s``).
    """
    if not external.available("scipy"):
        return [dict(available=False)]
    rows = []
    t1 = settings.equal_accuracy_t1
    values = workload.params_values(1)
    for model in MODELS:
        ref, ref_nfev = external.scipy_final_state(values, 0, t1, model, rtol=REFERENCE_TOL, atol=REFERENCE_TOL)
        scale = float(np.abs(ref).max())
        scipy = {}
        for rtol in settings.equal_accuracy_rtols:
            last = []

            def call(rtol=rtol, last=last):
                last[:] = external.scipy_final_state(values, 0, t1, model, rtol=rtol, atol=rtol * 1e-2)

            t = time_calls(call, min_runs=settings.equal_accuracy_runs, max_runs=settings.equal_accuracy_runs)
            scipy[rtol] = dict(error=float(np.abs(last[0] - ref).max()), nfev=int(last[1]), **t)
        measured = {}

        def error_of(dt):
            n = steps_for_dt(dt, t1)
            row, compiled, args = _forward(model, "rk4", "float64", 1, n, settings, dt=t1 / n)
            row["error"] = float(np.abs(_state_vector(compiled(*args)) - ref).max())
            measured[dt] = row
            _log(f"equal accuracy {model}: RK4 dt={dt * 1e3:g} ms error {row['error']:.2e}, "
                 f"{row['median_s'] * 1e3:.2f} ms per trajectory")
            return row["error"]

        errors = [v["error"] for v in scipy.values()]
        scan = scan_dt(error_of, settings.dt_grid, t1, target=min(errors), stop_above=max(errors),
                       halvings=settings.dt_halvings, diverged=scale)
        scan_rows = [dict(dt=dt, n_steps=measured[dt]["n_steps"], error=err, stable=_stable(err, scale),
                          median_s=measured[dt]["median_s"], median_cpu_s=measured[dt]["median_cpu_s"],
                          compile_s=measured[dt]["compile_s"], runs=measured[dt]["runs"]) for dt, err in scan]
        at_1ms = measured.get(workload.DT)
        batched = {}
        adaptive = _adaptive_compiled(model, t1)
        for rtol, sp in scipy.items():
            dt = choose_dt(scan, sp["error"], diverged=scale)
            row = dict(model=model, t1=t1, rtol=rtol, method=f"DOP853 rtol={rtol:g}", reference_tol=REFERENCE_TOL,
                       reference_nfev=int(ref_nfev), max_abs_state=scale, scipy_error=sp["error"],
                       scipy_s=sp["median_s"], scipy_cpu_s=sp["median_cpu_s"], scipy_nfev=sp["nfev"],
                       scipy_runs=sp["runs"], reached=dt is not None, mecjax_dt=dt, speedup_equal_accuracy=None,
                       mecjax_dt_scan=scan_rows)
            if dt is not None:
                m = measured[dt]
                row.update(mecjax_n_steps=m["n_steps"], mecjax_error=m["error"], mecjax_s=m["median_s"],
                           mecjax_cpu_s=m["median_cpu_s"], mecjax_compile_s=m["compile_s"], mecjax_runs=m["runs"],
                           speedup_equal_accuracy=sp["median_s"] / m["median_s"],
                           speedup_equal_accuracy_cpu=sp["median_cpu_s"] / m["median_cpu_s"])
                if settings.equal_accuracy_batch > 1:  # the same step, many trajectories at once
                    if dt not in batched:
                        b = settings.equal_accuracy_batch
                        batched[dt] = forward_row(model, "rk4", "float64", b, m["n_steps"], settings, dt=m["dt"])
                    mb = batched[dt]
                    per = mb["median_s"] / mb["batch"]
                    row.update(batch=mb["batch"], mecjax_batch_s_per_trajectory=per,
                               speedup_equal_accuracy_batch=sp["median_s"] / per)
            if at_1ms is not None:
                row.update(mecjax_1ms_error=at_1ms["error"], mecjax_1ms_s=at_1ms["median_s"],
                           speedup_fixed_1ms=sp["median_s"] / at_1ms["median_s"])
            row.update(_adaptive_at_equal_accuracy(model, rtol, t1, ref, sp, settings, adaptive))
            _log(f"equal accuracy {model} rtol={rtol:g}: SciPy error {sp['error']:.2e} in {sp['median_s']:.3f} s; "
                 + (f"RK4 dt={dt * 1e3:g} ms error {row['mecjax_error']:.2e}: x{row['speedup_equal_accuracy']:.1f}"
                    if dt is not None else "no RK4 step reaches it")
                 + (f"; adaptive rtol={row['adaptive_rtol']:.3g} error {row['adaptive_error']:.2e} in "
                    f"{row['adaptive_s'] * 1e3:.2f} ms: x{row['speedup_equal_accuracy_adaptive']:.1f}"
                    if row.get("adaptive_reached") else "; adaptive: not reached"))
            rows.append(row)
    return rows


ADAPTIVE_RTOL_FACTORS = (1.0, 1 / 3, 1 / 10, 1 / 30, 1 / 100)
"""The tolerances :func:`_adaptive_at_equal_accuracy` tries, as fractions of SciPy's ``rtol``."""


def _adaptive_compiled(model, t1) -> dict:
    """mecjax's adaptive Dormand-Prince 5(4) (:func:`mecjax.adaptive.solve`) on robot 0 over ``t1``, compiled
    once with the tolerance as data (``fn(params, tol)``, atol = tol / 100): :func:`compile_timed`'s dict."""
    from ..adaptive import solve
    from ..state import State

    s0 = State.zeros(jnp.float64)

    def fn(p, tol):
        sol = solve(p, s0, workload.torque, t1, model=model, rtol=tol, atol=tol * 1e-2)
        return sol.state, sol.n_steps, sol.n_rejected, sol.success

    return compile_timed(fn, _robot0(), jnp.asarray(1e-6, jnp.float64))


def _adaptive_at_equal_accuracy(model, rtol, t1, ref, scipy_row, settings, compiled=None) -> dict:
    """mecjax's adaptive Dormand-Prince 5(4) (:func:`mecjax.adaptive.solve`) on the same trajectory:
    the loosest tolerance of ``rtol * ADAPTIVE_RTOL_FACTORS`` (atol = tolerance / 100, as SciPy's)
    that is at least as accurate as SciPy, timed like the RK4 rows (batch 1, float64).

    ``compiled`` is :func:`_adaptive_compiled`'s dict for this model and ``t1`` (compiled here when
    ``None``): the tolerance is data, so every tolerance runs the one executable, and
    ``adaptive_compile_s`` is that one compilation."""
    if compiled is None:
        compiled = _adaptive_compiled(model, t1)
    p = _robot0()
    out = dict(adaptive_reached=False)
    for factor in ADAPTIVE_RTOL_FACTORS:
        tol = jnp.asarray(rtol * factor, jnp.float64)
        call = functools.partial(compiled["compiled"], p, tol)
        r = time_calls(call, budget_s=settings.budget_s)
        state, n_steps, n_rejected, success = call()
        error = float(np.abs(_state_vector(jax.tree_util.tree_map(lambda x: x[None], state)) - ref).max())
        out.update(adaptive_rtol=rtol * factor, adaptive_error=error, adaptive_s=r["median_s"],
                   adaptive_cpu_s=r["median_cpu_s"], adaptive_compile_s=compiled["compile_s"],
                   adaptive_steps=int(n_steps), adaptive_rejected=int(n_rejected), adaptive_success=bool(success))
        if bool(success) and error <= scipy_row["error"]:
            out.update(adaptive_reached=True, speedup_equal_accuracy_adaptive=scipy_row["median_s"] / r["median_s"],
                       speedup_equal_accuracy_adaptive_cpu=scipy_row["median_cpu_s"] / r["median_cpu_s"])
            break
    return out


# --------------------------------------------------------------- gradient
def _loss_fn(n_steps, checkpoint_every=None, model="paper"):
    """Mean squared pose error of a rollout against the nominal robot's: a function of all parameters."""
    from ..params import RobotParams

    nominal = RobotParams.paper()
    state0 = workload.batch_state(1)
    state0 = jax.tree_util.tree_map(lambda x: x[0], state0)
    ref = rollout(nominal, state0, workload.torque, workload.DT, n_steps=n_steps, model=model).pose

    def loss(params):
        traj = rollout(params, state0, workload.torque, workload.DT, n_steps=n_steps, model=model,
                       checkpoint_every=checkpoint_every)
        return jnp.mean((traj.pose - ref) ** 2)

    return loss


def _robot0():
    return jax.tree_util.tree_map(lambda x: x[0], workload.batch_params(1))


def section_gradient(settings) -> list:
    """The cost of the gradient with respect to all physical parameters through a rollout, as a ratio to the forward rollout."""
    rows = []
    n = settings.gradient_steps
    p = _robot0()
    for model in MODELS:
        loss = _loss_fn(n, model=model)
        fwd, rev, remat, jf = _gradient_timings(
            p, settings, loss, jax.grad(loss), jax.grad(_loss_fn(n, checkpoint_every=1, model=model)),
            jax.jacfwd(loss))
        g_rev = rev["compiled"](p)
        g_fwd = jf["compiled"](p)
        diff = max(float(jnp.abs(a - b) / (jnp.abs(a) + 1e-300)) for a, b in
                   zip(jax.tree_util.tree_leaves(g_rev), jax.tree_util.tree_leaves(g_fwd)))
        row = dict(model=model, n_steps=n, n_params=len(jax.tree_util.tree_leaves(p)),
                   **_remat_fields(remat, fwd),
                   forward_s=fwd["median_s"], reverse_s=rev["median_s"], jacfwd_s=jf["median_s"],
                   forward_compile_s=fwd["compile_s"], reverse_compile_s=rev["compile_s"],
                   jacfwd_compile_s=jf["compile_s"],
                   reverse_ratio=rev["median_s"] / fwd["median_s"], jacfwd_ratio=jf["median_s"] / fwd["median_s"],
                   reverse_ratio_cpu=rev["median_cpu_s"] / fwd["median_cpu_s"],
                   jacfwd_ratio_cpu=jf["median_cpu_s"] / fwd["median_cpu_s"],
                   max_relative_difference=diff)
        row["best"] = _best_mode(row)
        row["batch"] = 1
        _log(f"gradient {model}: reverse x{row['reverse_ratio']:.2f} (remat x{row['reverse_remat_ratio']:.2f}), "
             f"jacfwd x{row['jacfwd_ratio']:.2f} (agree to {diff:.1e})")
        rows.append(row)
    # A batch of robots, each with its own parameters: per-robot losses from one batched rollout.
    b, n = settings.gradient_batch, settings.gradient_batch_steps
    pb = workload.batch_params(b)
    for model in MODELS:
        losses = _batch_loss_fn(n, b, model=model)

        def loss(pb):
            return jnp.sum(losses(pb))

        def jac_forward(pb):
            # forward mode, one tangent per parameter field shared by all robots: the robots are
            # independent, so each jvp gives that field's derivative for every robot at once
            basis = [jax.tree_util.tree_map(jnp.zeros_like, pb).replace(**{name: jnp.ones_like(getattr(pb, name))})
                     for name in FIELDS]
            stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *basis)
            return jax.vmap(lambda t: jax.jvp(losses, (pb,), (t,))[1])(stacked)  # (fields, batch)

        remat_losses = _batch_loss_fn(n, b, model=model, checkpoint_every=1)
        fwd, rev, remat, jf = _gradient_timings(pb, settings, loss, jax.grad(loss),
                                                jax.grad(lambda pb: jnp.sum(remat_losses(pb))), jac_forward)
        g_rev = jnp.stack([getattr(rev["compiled"](pb), name) for name in FIELDS])
        g_fwd = jf["compiled"](pb)
        diff = float(jnp.max(jnp.abs(g_rev - g_fwd) / (jnp.abs(g_rev) + 1e-300)))
        row = dict(model=model, batch=b, n_steps=n, n_params=len(FIELDS),
                   forward_s=fwd["median_s"], reverse_s=rev["median_s"], jacfwd_s=jf["median_s"],
                   forward_compile_s=fwd["compile_s"], reverse_compile_s=rev["compile_s"],
                   jacfwd_compile_s=jf["compile_s"],
                   reverse_ratio=rev["median_s"] / fwd["median_s"], jacfwd_ratio=jf["median_s"] / fwd["median_s"],
                   reverse_ratio_cpu=rev["median_cpu_s"] / fwd["median_cpu_s"],
                   jacfwd_ratio_cpu=jf["median_cpu_s"] / fwd["median_cpu_s"], max_relative_difference=diff,
                   **_remat_fields(remat, fwd))
        row["best"] = _best_mode(row)
        _log(f"gradient {model} B={b}: reverse x{row['reverse_ratio']:.2f} (remat x{row['reverse_remat_ratio']:.2f}), "
             f"jacfwd x{row['jacfwd_ratio']:.2f} (agree to {diff:.1e})")
        rows.append(row)
    return rows


def _gradient_timings(params, settings, forward, reverse, reverse_remat, jacfwd):
    """The forward rollout and the three gradient modes compiled, then timed in turn (their ratios
    under the same load)."""
    fns = dict(forward=forward, reverse=reverse, reverse_remat=reverse_remat, jacfwd=jacfwd)
    out = compile_and_time_interleaved(fns, params, budget_s=settings.budget_s)
    return tuple(out[name] for name in fns)


def _remat_fields(remat, fwd):
    return dict(reverse_remat_s=remat["median_s"], reverse_remat_compile_s=remat["compile_s"],
                reverse_remat_ratio=remat["median_s"] / fwd["median_s"],
                reverse_remat_ratio_cpu=remat["median_cpu_s"] / fwd["median_cpu_s"])


GRADIENT_MODES = (("reverse", "reverse_ratio"), ("reverse_remat", "reverse_remat_ratio"), ("jacfwd", "jacfwd_ratio"))
"""The gradient modes measured: reverse (``jax.grad``) storing every intermediate
(``checkpoint_every=None``), reverse with every step rematerialised (``checkpoint_every=1``,
``rollout``'s default) and forward mode; the key of each one's cost ratio."""


def _best_mode(row, suffix=""):
    return min((m for m, key in GRADIENT_MODES if key + suffix in row), key=lambda m: row[dict(GRADIENT_MODES)[m] + suffix])


def _batch_loss_fn(n_steps, batch, model="paper", checkpoint_every=None):
    """Per-robot losses (batch,) of :func:`_loss_fn`'s kind, from one batched rollout of the robots."""
    from ..params import RobotParams

    state0 = jax.tree_util.tree_map(lambda x: x[0], workload.batch_state(1))
    ref = rollout(RobotParams.paper(), state0, workload.torque, workload.DT, n_steps=n_steps, model=model).pose

    def losses(pb):
        traj = rollout(pb, state0, workload.torque, workload.DT, n_steps=n_steps, model=model,
                       checkpoint_every=checkpoint_every)
        return jnp.mean((traj.pose - ref) ** 2, axis=(-2, -1))

    return losses


def section_memory(settings) -> list:
    """Peak memory of the gradient for long rollouts, with and without checkpointing."""
    rows = []
    p = _robot0()
    for n in settings.memory_steps:
        for k in (None, 1, int(round(math.sqrt(n)))):
            for mode in ("reverse", "jacfwd"):
                if mode == "jacfwd" and k is not None:
                    continue  # forward mode stores nothing per step: checkpointing changes nothing
                loss = _loss_fn(n, checkpoint_every=k)
                grad = jax.grad(loss) if mode == "reverse" else jax.jacfwd(loss)
                c = compile_timed(grad, p)
                compiled = c["compiled"]
                row = dict(mode=mode, n_steps=n, checkpoint_every=k, compile_s=c["compile_s"], **memory(compiled))
                if n <= settings.memory_time_max_steps:
                    row["median_s"] = time_calls(lambda: compiled(p), budget_s=settings.budget_s)["median_s"]
                _log(f"memory {mode} n={n} checkpoint={k}: {row['peak_bytes'] / 2**20:.1f} MiB")
                rows.append(row)
    return rows


# --------------------------------------------------------- identification
def section_identification(settings) -> list:
    """Wall time of each estimator on the standard 30 s, 1 kHz recording (see :mod:`.identify_bench`)."""
    from . import identify_bench

    return identify_bench.run(settings)


# -------------------------------------------------------------------- cli
def section_cli(settings) -> dict:
    """End-to-end wall time of ``mecjax identify`` (cold and warm compilation cache) and ``import mecjax``,
    each in a fresh process (see :mod:`.cli_bench`)."""
    from . import cli_bench

    return cli_bench.run(settings, log=_log)


# ---------------------------------------------------------------- ceiling
def section_ceiling(settings, rates, forward_rows) -> list:
    """The fraction of the measured arithmetic ceiling that each forward configuration reaches."""
    rows = []
    for dtype_name in DTYPES:
        if dtype_name not in rates:
            continue
        dtype = _dtype(dtype_name)
        for model, method in ((m, me) for m in MODELS for me in METHODS):
            b, n = 256, 10
            args = (workload.batch_params(b, dtype), workload.batch_state(b, dtype))
            fn = mecjax_final_state(model, method, n)
            ops = {k: v / (b * n) for k, v in ceiling_mod.count_ops(fn, *args).items()}
            xla = {k: v / b for k, v in cost(jax.jit(fn).lower(*args).compile()).items()}
            c = ceiling_mod.ceiling(ops, xla["flops"], rates[dtype_name])
            c_cpu = ceiling_mod.ceiling(ops, xla["flops"], rates[dtype_name], clock="_cpu")
            measured = [r for r in forward_rows if r["impl"] == "mecjax" and r["model"] == model
                        and r["method"] == method and r["dtype"] == dtype_name and r["batch"] >= 256]
            row = dict(model=model, method=method, dtype=dtype_name, ops_per_robot_step=ops,
                       xla_flops_per_robot_step=xla["flops"], xla_transcendentals_per_robot_step=xla["transcendentals"],
                       ceiling_robot_steps_per_s=c["steps_per_s"], seconds_per_step=c["seconds_per_step"],
                       ceiling_robot_steps_per_cpu_s=c_cpu["steps_per_s"])
            if measured:
                best = max(measured, key=lambda r: r["robot_steps_per_s"])
                worst = min(measured, key=lambda r: r["robot_steps_per_s"])
                row.update(best_batch=best["batch"], best_robot_steps_per_s=best["robot_steps_per_s"],
                           fraction_best=best["robot_steps_per_s"] / c["steps_per_s"],
                           fraction_min_from_256=worst["robot_steps_per_s"] / c["steps_per_s"],
                           fraction_best_cpu=max(r["robot_steps_per_cpu_s"] for r in measured) / c_cpu["steps_per_s"],
                           fraction_min_from_256_cpu=min(r["robot_steps_per_cpu_s"] for r in measured)
                           / c_cpu["steps_per_s"],
                           achieved_gflops=best["robot_steps_per_s"] * xla["flops"] / 1e9)
            rows.append(row)
            _log(f"ceiling {model} {method} {dtype_name}: {c['steps_per_s']:.3g} robot-steps/s, "
                 f"fraction {row.get('fraction_best', float('nan')):.2f}")
    return rows


# ------------------------------------------------------------------ report
def goals(report) -> dict:
    """The issue's goals, each as the ratio measured in this run."""
    fwd = report.get("forward", [])
    base = report.get("baselines", [])
    out = {}

    def speedup(impl, batch, dtype="float64"):
        r = _lookup(base, impl=impl, model="paper", method="rk4", dtype=dtype, batch=batch)
        return None if r is None else r.get("mecjax_speedup")

    for b, goal in ((4096, 3), (16, 20), (1, 100)):
        s = speedup("numpy", b)
        if s is not None:
            out[f"numpy_speedup_batch_{b}"] = dict(value=s, goal=goal, met=s >= goal)
    dx = [r["mecjax_speedup"] for r in base if r.get("impl") == "diffrax" and "mecjax_speedup" in r]
    if dx:
        out["diffrax_speedup_min"] = dict(value=min(dx), goal=5, met=min(dx) >= 5)
    for rtol in SCIPY_RTOLS:
        sp = [r["mecjax_speedup"] for r in base if r.get("impl") == "scipy" and "mecjax_speedup" in r
              and r["method"] == f"DOP853 rtol={rtol:g}"]
        if sp:
            out[f"scipy_speedup_min_rtol_{rtol:g}"] = dict(value=min(sp), goal=50, met=min(sp) >= 50,
                                                           note=FIXED_STEP_NOTE)
    eq = [r for r in report.get("equal_accuracy", []) if r.get("available", True)]
    for rtol in sorted({r["rtol"] for r in eq}):
        rs = [r for r in eq if r["rtol"] == rtol]
        missed = [r["model"] for r in rs if not r["reached"]]
        value = float("nan") if missed else min(r["speedup_equal_accuracy"] for r in rs)
        g = dict(value=value, goal=50, met=not missed and value >= 50,
                 note=f"min over models, {rs[0]['t1']:g} s trajectory, mecjax RK4 at the coarsest step as accurate as SciPy")
        if missed:
            g["note"] = f"no RK4 step of the grid reaches SciPy's accuracy for {', '.join(missed)}"
        out[f"scipy_speedup_equal_accuracy_min_rtol_{rtol:g}"] = g
        if all(r.get("adaptive_reached") for r in rs):
            v = min(r["speedup_equal_accuracy_adaptive"] for r in rs)
            out[f"scipy_speedup_equal_accuracy_adaptive_min_rtol_{rtol:g}"] = dict(
                value=v, goal=50, met=v >= 50,
                note="min over models, one trajectory, mecjax.adaptive.solve at the loosest tolerance as accurate as SciPy")
            best = min(max(r["speedup_equal_accuracy_adaptive"], r["speedup_equal_accuracy"] or 0.0) for r in rs)
            out[f"scipy_speedup_equal_accuracy_best_min_rtol_{rtol:g}"] = dict(
                value=best, goal=50, met=best >= 50,
                note="min over models of mecjax's faster way (fixed-step RK4 or adaptive) to SciPy's accuracy, one trajectory")
        if not missed and all("speedup_equal_accuracy_batch" in r for r in rs):
            v = min(r["speedup_equal_accuracy_batch"] for r in rs)
            out[f"scipy_speedup_equal_accuracy_per_trajectory_in_batch_min_rtol_{rtol:g}"] = dict(
                value=v, goal=50, met=v >= 50,
                note=f"the same RK4 step on a batch of {rs[0]['batch']} trajectories, time per trajectory")
    for b in sorted({r["batch"] for r in report.get("gradient", [])}):
        for suffix in ("", "_cpu"):
            best = max(min(r[key + suffix] for _, key in GRADIENT_MODES if key + suffix in r)
                       for r in report["gradient"] if r["batch"] == b)
            out[f"gradient_cost_ratio{suffix}_batch_{b}"] = dict(value=best, goal=4, met=best <= 4)
    mem = [r for r in report.get("memory", []) if r["n_steps"] == 1_000_000]
    if mem:
        best = min(r["peak_bytes"] for r in mem) / 1e9
        out["gradient_memory_1e6_GB"] = dict(value=best, goal=1, met=best <= 1)
    comp = [r["compile_s"] for r in fwd]
    if comp:
        out["rollout_compile_s_max"] = dict(value=max(comp), goal=2, met=max(comp) <= 2)
        cpu = [r["compile_cpu_s"] for r in fwd]
        out["rollout_compile_cpu_s_max"] = dict(value=max(cpu), goal=2, met=max(cpu) <= 2)
    ident = [r for r in report.get("identification", []) if r.get("available") and "compile_s" in r]
    if ident:
        worst = max(ident, key=lambda r: r["compile_s"])
        out["identification_compile_s_max"] = dict(value=worst["compile_s"], goal=5, met=worst["compile_s"] <= 5,
                                                   estimator=worst["estimator"], first_s=worst["first_s"],
                                                   note="compile time inside the first call (jax.monitoring events)")
    for name, g in report.get("cli", {}).get("goals", {}).items():
        out[f"cli_{name}"] = dict(g, note="end to end in a fresh process, 30 s recording at 1 kHz"
                                  if name.startswith("identify") else "in a fresh interpreter, JAX not yet imported")
    for r in report.get("ceiling", []):
        if (r["model"], r["method"]) == HEADLINE and "fraction_min_from_256" in r:
            v = r["fraction_min_from_256"]
            out[f"ceiling_fraction_{r['dtype']}"] = dict(value=v, best=r["fraction_best"], goal=0.6, met=v >= 0.6)
            v = r["fraction_min_from_256_cpu"]
            out[f"ceiling_fraction_cpu_{r['dtype']}"] = dict(value=v, best=r["fraction_best_cpu"], goal=0.6,
                                                            met=v >= 0.6)
    return out


def _fmt(x, unit=""):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3g}{unit}"
    return f"{x}{unit}"


def _fmt1(x):
    return "-" if x is None else f"{x:.1f}"


def table(report) -> str:
    """The report as one plain-text table: section | case | value."""
    lines = []
    m = report["machine"]
    lines.append(f"device: {m['device']} ({m['backend']}, {m.get('cpu_model', m['processor'])}, "
                 f"{m['cpu_count']} cores), jax {m['jax']}, load {m.get('load_average')}")
    rows = []
    for dtype_name, r in report.get("rates", {}).items():
        rows.append(("rates", dtype_name, ", ".join(f"{k} {v:.3g}/s" for k, v in r.items() if "_cpu" not in k)))
    for r in report.get("forward", []):
        rows.append(("forward", f"{r['impl']} {r['model']} {r['method']} {r['dtype']} B={r['batch']} n={r['n_steps']}",
                     f"{r['robot_steps_per_s']:.3g} robot-steps/s  ({r['robot_steps_per_cpu_s']:.3g} per CPU-s; "
                     f"compile {r['compile_s']:.2f} s, CPU {r['compile_cpu_s']:.2f} s; {r['runs']} runs)"))
    for r in report.get("baselines", []):
        if r.get("available") is False:
            rows.append(("baseline", r["impl"], "not available"))
            continue
        rows.append(("baseline", f"{r['impl']} {r['model']} {r['method']} {r['dtype']} B={r['batch']} n={r['n_steps']}",
                     f"{r['robot_steps_per_s']:.3g} robot-steps/s  mecjax x{_fmt(r.get('mecjax_speedup'))} "
                     f"(CPU time x{_fmt(r.get('mecjax_speedup_cpu'))})"
                     + (" [RK4 at fixed 1 ms, not equal accuracy]" if r.get("comparison") else "")))
    for r in report.get("accuracy", []):
        if r.get("available") is False:
            continue
        rows.append(("accuracy", f"{r['model']} t1={r['t1']} s",
                     f"mecjax RK4 1 ms {r['mecjax_rk4_1ms_error']:.2e}, SciPy DOP853 "
                     + ", ".join(f"rtol {k}: {v:.2e}" for k, v in r["scipy_dop853_error"].items())))
    eq = [r for r in report.get("equal_accuracy", []) if r.get("available", True)]
    for r in eq:
        if r["reached"]:
            mj = (f"mecjax RK4 dt={r['mecjax_dt'] * 1e3:g} ms error {r['mecjax_error']:.2e}, "
                  f"{r['mecjax_s'] * 1e3:.2f} ms -> x{r['speedup_equal_accuracy']:.1f} at equal accuracy")
        else:
            mj = "no RK4 step of the grid reaches it"
        if r.get("adaptive_reached"):
            mj += (f"; adaptive rtol {r['adaptive_rtol']:.3g} error {r['adaptive_error']:.2e}, "
                   f"{r['adaptive_s'] * 1e3:.2f} ms -> x{r['speedup_equal_accuracy_adaptive']:.1f}")
        fixed = f" (x{r['speedup_fixed_1ms']:.1f} at fixed 1 ms)" if "speedup_fixed_1ms" in r else ""
        rows.append(("equal accuracy", f"{r['model']} {r['method']} t1={r['t1']:g} s",
                     f"SciPy error {r['scipy_error']:.2e}, {r['scipy_s'] * 1e3:.1f} ms/trajectory; {mj}{fixed}"))
    for model in dict.fromkeys(r["model"] for r in eq):
        r = next(r for r in eq if r["model"] == model)
        rows.append(("work-precision", f"{model} RK4 B=1 t1={r['t1']:g} s",
                     ", ".join(f"{s['dt'] * 1e3:g} ms: {s['error']:.1e} in {s['median_s'] * 1e3:.2f} ms"
                               for s in r["mecjax_dt_scan"])))
    for r in report.get("gradient", []):
        rows.append(("gradient", f"{r['model']} B={r['batch']} n={r['n_steps']} ({r['n_params']} params)",
                     f"reverse x{r['reverse_ratio']:.2f}, reverse remat x{_fmt(r.get('reverse_remat_ratio'))}, "
                     f"jacfwd x{r['jacfwd_ratio']:.2f} of forward "
                     f"{r['forward_s'] * 1e3:.1f} ms (CPU time: x{r['reverse_ratio_cpu']:.2f}, "
                     f"x{r['jacfwd_ratio_cpu']:.2f})"))
    for r in report.get("memory", []):
        t = f", {r['median_s']:.2f} s" if "median_s" in r else ""
        rows.append(("memory", f"{r['mode']} n={r['n_steps']} checkpoint={r['checkpoint_every']}",
                     f"{r['peak_bytes'] / 2**20:.1f} MiB{t}"))
    for r in report.get("identification", []):
        rows.append(("identification", r["estimator"],
                     f"not available ({r.get('reason', '')[:80]})" if not r.get("available") else
                     f"{r['wall_s']:.2f} s {'warm' if r.get('warm') else '(first call)'}; first call "
                     f"{r.get('first_s', float('nan')):.2f} s = compile {r.get('compile_s', float('nan')):.2f} s "
                     f"+ fit {r.get('fit_s', float('nan')):.2f} s ({r.get('n_compilations', '-')} XLA compilations)"))
    for r in report.get("ceiling", []):
        ops = ", ".join(f"{k} {v:.3g}" for k, v in r["ops_per_robot_step"].items())
        frac = (f"; best {r['best_robot_steps_per_s']:.3g} at B={r['best_batch']} = {r['fraction_best']:.0%}, "
                f"min from B=256 {r['fraction_min_from_256']:.0%}") if "fraction_best" in r else ""
        rows.append(("ceiling", f"{r['model']} {r['method']} {r['dtype']}",
                     f"{r['xla_flops_per_robot_step']:.0f} flops + {ops} per robot-step -> "
                     f"{r['ceiling_robot_steps_per_s']:.3g} robot-steps/s{frac}"))
    cli = report.get("cli", {})
    imp = cli.get("imports", {})
    if imp.get("ok"):
        rows.append(("cli", "import mecjax", f"{imp['import_s']:.3f} s (max {imp['import_max_s']:.3f} s of "
                     f"{imp['runs']}); with the first use of a name (imports JAX) {imp['first_use_s']:.2f} s; "
                     f"whole process {imp['process_s']:.2f} s, python -c pass {imp['python_s']:.2f} s"))
    elif imp:
        rows.append(("cli", "import mecjax", f"failed: {imp.get('reason', '')[-80:]}"))
    if cli.get("recording"):
        r = cli["recording"]
        rows.append(("cli", f"simulate {r['duration_s']:g} s at {r['rate_hz']} Hz (no cache)",
                     f"{r['wall_s']:.1f} s" + ("" if r["ok"] else f" failed: {r.get('reason', '')[-80:]}")))
    for r in cli.get("identify", []):
        stages = (f"; start-up and imports {r['startup_s']:.1f} s, "
                  + ", ".join(f"{k} {v:.1f} s" for k, v in r["stages_s"].items())) if "stages_s" in r else ""
        rows.append(("cli", f"identify --method {r['method']}{'' if r.get('figures', True) else ' --no-figures'} "
                            f"({r['cache']} cache)",
                     (f"{r['wall_s']:.1f} s (CPU {_fmt1(r.get('cpu_s'))} s)" if r["ok"]
                      else f"failed: {r.get('reason', '')[-80:]}")
                     + f"; cache {r['cache_files']} files, {r['cache_bytes'] / 2**20:.1f} MiB{stages}"))
    for name, g in report.get("goals", {}).items():
        note = f" [{g['note']}]" if g.get("note") else ""
        rows.append(("goal", name, f"{g['value']:.3g} (goal {g['goal']}) {'met' if g['met'] else 'NOT met'}{note}"))
    w0 = max((len(r[0]) for r in rows), default=8)
    w1 = max((len(r[1]) for r in rows), default=8)
    lines.append(f"{'section':<{w0}}  {'case':<{w1}}  value")
    lines.append("-" * (w0 + w1 + 40))
    lines += [f"{a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items() if k != "compiled"}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def run(quick: bool = False, out: str | Path | None = None, overwrite: bool = False,
        settings: Settings | None = None, sections=None, progress=None) -> dict:
    """Run the suite, print the table and write the JSON report to ``out``.

    Args:
        quick: the short form (:meth:`Settings.quick`), under 3 minutes.
        out: path of the JSON report (``None``: do not write; ``mecjax bench``
            writes it itself, through :mod:`mecjax.outputs`).
        overwrite: replace an existing ``out``.
        settings: explicit :class:`Settings` (overrides ``quick``).
        sections: names from :data:`SECTIONS` to run (default all).
        progress: an object whose ``stage(name)`` is a context manager around
            each section (:class:`mecjax.cli.progress.Stages`); ``None``: none.

    Returns:
        the report (a dict, as written).
    """
    if not jax.config.jax_enable_x64:
        raise ValueError("the benchmark needs float64: call jax.config.update('jax_enable_x64', True) first")
    settings = settings or (Settings.quick() if quick else Settings())
    sections = tuple(sections or settings.sections)
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown section(s) {sorted(unknown)}; expected some of {SECTIONS}")
    if out is not None:
        out = Path(out)
        if out.exists() and not overwrite:
            raise FileExistsError(f"{out} exists (pass --overwrite to replace it)")
    start = time.perf_counter()
    report = dict(machine=machine(), settings=dataclasses.asdict(settings), quick=quick,
                  started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                  compilation_cache_dir=jax.config.jax_compilation_cache_dir)
    if report["compilation_cache_dir"]:
        _log(f"note: JAX's persistent compilation cache is on ({report['compilation_cache_dir']}): "
             "compile times in this process may be cache loads")
    stage = progress.stage if progress is not None else (lambda name: contextlib.nullcontext())
    if "rates" in sections or "ceiling" in sections:
        with stage("rates (the arithmetic ceiling's inputs)"):
            report["rates"] = {d: ceiling_mod.rates(_dtype(d)) for d in settings.dtypes}
        _log(f"rates: {report['rates']}")
    runs = {
        "forward": lambda: section_forward(settings),
        "baselines": lambda: section_baselines(settings, report.get("forward", [])),
        "accuracy": lambda: section_accuracy(settings),
        "equal_accuracy": lambda: section_equal_accuracy(settings),
        "gradient": lambda: section_gradient(settings),
        "memory": lambda: section_memory(settings),
        "identification": lambda: section_identification(settings),
        "ceiling": lambda: section_ceiling(settings, report["rates"], report.get("forward", [])),
        "cli": lambda: section_cli(settings),
    }
    for name, section in runs.items():
        if name in sections:
            with stage(f"section {name}"):
                report[name] = section()
    report["goals"] = goals(report)
    report["machine"]["load_average_end"] = machine().get("load_average")
    report["wall_s"] = time.perf_counter() - start
    report = _jsonable(report)
    print(table(report))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1))
    return report


def markdown(report) -> str:
    """The report's tables in Markdown (as pasted into ``docs/performance.md``)."""
    out = []
    m = report["machine"]
    out.append(f"Device: **{m['device']}** ({m['backend']}), {m.get('cpu_model', m['processor'])}, "
               f"{m['cpu_count']} cores; jax {m['jax']}; load average at start "
               f"{', '.join(f'{x:.1f}' for x in m.get('load_average', []))}, at end "
               f"{', '.join(f'{x:.1f}' for x in m.get('load_average_end') or [])}; run started {report['started']}, "
               f"took {report['wall_s'] / 60:.1f} min{' (quick form)' if report.get('quick') else ''}.\n")
    if report.get("rates"):
        out.append("| rate | " + " | ".join(f"{d} (wall) | {d} (CPU time)" for d in report["rates"]) + " |")
        out.append("|---|" + "---:|" * (2 * len(report["rates"])))
        for op in ("sin", "cos", "tanh", "flop"):
            out.append(f"| {op} [1/s] | " + " | ".join(f"{r[op]:.3g} | {r.get(op + '_cpu', float('nan')):.3g}"
                                                      for r in report["rates"].values()) + " |")
        out.append("")
    fwd = report.get("forward", [])
    if fwd:
        out.append("| implementation | model | method | dtype | batch | steps | robot-steps/s | per CPU-second "
                   "| compile [s] (CPU) |")
        out.append("|---|---|---|---|---:|---:|---:|---:|---:|")
        for r in fwd:
            out.append(f"| {r.get('impl', 'mecjax')} | {r['model']} | {r['method']} | {r['dtype']} | {r['batch']} | "
                       f"{r['n_steps']} | "
                       f"{r['robot_steps_per_s']:.3g} | {r['robot_steps_per_cpu_s']:.3g} | "
                       f"{r['compile_s']:.2f} ({r['compile_cpu_s']:.2f}) |")
        out.append("")
    base = [r for r in report.get("baselines", []) if r.get("available", True)]
    if base:
        out.append("| baseline | model | method | dtype | batch | steps | robot-steps/s | mecjax speed-up (wall) | (CPU time) |")
        out.append("|---|---|---|---|---:|---:|---:|---:|---:|")
        for r in base:
            method = r["method"] + (" (vs RK4 at fixed 1 ms)" if r.get("comparison") else "")
            out.append(f"| {r['impl']} | {r['model']} | {method} | {r['dtype']} | {r['batch']} | {r['n_steps']} | "
                       f"{r['robot_steps_per_s']:.3g} | {_fmt(r.get('mecjax_speedup'))} | "
                       f"{_fmt(r.get('mecjax_speedup_cpu'))} |")
        out.append("")
    for r in report.get("baselines", []):
        if r.get("available") is False:
            out.append(f"{r['impl']}: not available (install the `bench` extra).\n")
    acc = [r for r in report.get("accuracy", []) if r.get("available", True)]
    if acc:
        out.append("| model | simulated [s] | mecjax RK4, 1 ms | " +
                   " | ".join(f"SciPy DOP853 rtol {k}" for k in acc[0]["scipy_dop853_error"]) + " |")
        out.append("|---|---:|---:|" + "---:|" * len(acc[0]["scipy_dop853_error"]))
        for r in acc:
            out.append(f"| {r['model']} | {r['t1']:g} | {r['mecjax_rk4_1ms_error']:.2e} | " +
                       " | ".join(f"{v:.2e}" for v in r["scipy_dop853_error"].values()) + " |")
        out.append("")
    eq = [r for r in report.get("equal_accuracy", []) if r.get("available", True)]
    if eq:
        out.append("| model | simulated [s] | SciPy DOP853 rtol | SciPy error | SciPy [ms/trajectory] | mecjax RK4 dt [ms] "
                   "| mecjax error | mecjax [ms/trajectory] | speed-up at equal accuracy (CPU time) | at fixed 1 ms "
                   "| same step, per trajectory of a batch |")
        out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in eq:
            mj = (f"{r['mecjax_dt'] * 1e3:g} | {r['mecjax_error']:.2e} | {r['mecjax_s'] * 1e3:.2f} | "
                  f"x{r['speedup_equal_accuracy']:.1f} (x{r['speedup_equal_accuracy_cpu']:.1f})") if r["reached"] \
                else "not reached | - | - | -"
            out.append(f"| {r['model']} | {r['t1']:g} | {r['rtol']:g} | {r['scipy_error']:.2e} | "
                       f"{r['scipy_s'] * 1e3:.1f} | {mj} | "
                       + (f"x{r['speedup_fixed_1ms']:.1f} |" if "speedup_fixed_1ms" in r else "- |")
                       + (f" x{r['speedup_equal_accuracy_batch']:.0f} (batch {r['batch']}) |"
                          if "speedup_equal_accuracy_batch" in r else " - |"))
        out.append("")
        out.append("| model | SciPy DOP853 rtol | SciPy error | mecjax adaptive (Dormand-Prince 5(4)) rtol | steps "
                   "(rejected) | mecjax error | mecjax [ms/trajectory] | speed-up at equal accuracy (CPU time) |")
        out.append("|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in eq:
            if "adaptive_rtol" not in r:
                continue
            speed = (f"x{r['speedup_equal_accuracy_adaptive']:.1f} (x{r['speedup_equal_accuracy_adaptive_cpu']:.1f})"
                     if r["adaptive_reached"] else "not reached")
            out.append(f"| {r['model']} | {r['rtol']:g} | {r['scipy_error']:.2e} | {r['adaptive_rtol']:.3g} | "
                       f"{r['adaptive_steps']} ({r['adaptive_rejected']}) | {r['adaptive_error']:.2e} | "
                       f"{r['adaptive_s'] * 1e3:.2f} | {speed} |")
        out.append("")
        out.append("| model | mecjax RK4 dt [ms] | steps | final-state error | time per trajectory [ms] | compile [s] |")
        out.append("|---|---:|---:|---:|---:|---:|")
        for model in dict.fromkeys(r["model"] for r in eq):
            for s in next(r for r in eq if r["model"] == model)["mecjax_dt_scan"]:
                out.append(f"| {model} | {s['dt'] * 1e3:g} | {s['n_steps']} | {s['error']:.2e} | "
                           f"{s['median_s'] * 1e3:.2f} | {s['compile_s']:.2f} |")
        out.append("")
    grad = report.get("gradient", [])
    if grad:
        out.append("| model | batch | steps | forward [ms] | reverse, all stored (`checkpoint_every=None`) | "
                   "reverse, every step rematerialised (`checkpoint_every=1`, the default) | forward mode "
                   "(`jax.jvp` per field) | same in CPU time: "
                   "reverse, remat, forward | compile fwd / rev / remat / forward mode [s] |")
        out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in grad:
            out.append(f"| {r['model']} | {r['batch']} | {r['n_steps']} | {r['forward_s'] * 1e3:.2f} | "
                       f"x{r['reverse_ratio']:.2f} | x{_fmt(r.get('reverse_remat_ratio'))} | x{r['jacfwd_ratio']:.2f} | "
                       f"x{r['reverse_ratio_cpu']:.2f}, x{_fmt(r.get('reverse_remat_ratio_cpu'))}, "
                       f"x{r['jacfwd_ratio_cpu']:.2f} | {r['forward_compile_s']:.1f} / {r['reverse_compile_s']:.1f} / "
                       f"{_fmt(r.get('reverse_remat_compile_s'))} / {r['jacfwd_compile_s']:.1f} |")
        out.append("")
    mem = report.get("memory", [])
    if mem:
        out.append("| gradient | steps | checkpoint_every | peak memory [MiB] | time [s] |")
        out.append("|---|---:|---:|---:|---:|")
        for r in mem:
            t = f"{r['median_s']:.3f}" if "median_s" in r else "-"
            out.append(f"| {r['mode']} | {r['n_steps']:,} | {r['checkpoint_every'] or '-'} | "
                       f"{r['peak_bytes'] / 2**20:.1f} | {t} |")
        out.append("")
    ident = report.get("identification", [])
    if ident:
        out.append("| estimator | first call [s] | compile in the first call [s] | rest of the first call [s] "
                   "| XLA compilations | warm call [s] |")
        out.append("|---|---:|---:|---:|---:|---:|")
        for r in ident:
            if r.get("available"):
                warm = f"{r['wall_s']:.2f}" if r.get("warm", True) else "-"
                out.append(f"| {r['estimator']} | {r['first_s']:.2f} | {r.get('compile_s', float('nan')):.2f} | "
                           f"{r.get('fit_s', float('nan')):.2f} | {_fmt(r.get('n_compilations'))} | {warm} |")
            else:
                out.append(f"| {r['estimator']} | not available: {r.get('reason', '')[:120]} | | | | |")
        out.append("")
    cli = report.get("cli", {})
    if cli.get("identify"):
        out.append("| command (30 s recording at 1 kHz) | compilation cache | wall time [s] | CPU time [s] "
                   "| of which start-up and imports [s] | stages [s] | cache after the run |")
        out.append("|---|---|---:|---:|---:|---|---:|")
        for r in cli["identify"]:
            t = f"{r['wall_s']:.1f} | {_fmt1(r.get('cpu_s'))}" if r["ok"] else "failed | -"
            st = (f"{r['startup_s']:.1f} | " + ", ".join(f"{k} {v:.1f}" for k, v in r["stages_s"].items())
                  if "stages_s" in r else "- | -")
            flag = "" if r.get("figures", True) else " --no-figures"
            out.append(f"| `mecjax identify --method {r['method']}{flag}` | {r['cache']} | {t} | {st} | "
                       f"{r['cache_files']} files, {r['cache_bytes'] / 2**20:.1f} MiB |")
        out.append("")
    imp = cli.get("imports", {})
    if imp.get("ok"):
        out.append("| fresh interpreter (median of {0}) | time [s] |".format(imp["runs"]))
        out.append("|---|---:|")
        out.append(f"| `import mecjax` | {imp['import_s']:.3f} |")
        out.append(f"| `import mecjax` and the first use of a name (imports JAX) | {imp['first_use_s']:.2f} |")
        out.append(f"| the whole `python -c` process | {imp['process_s']:.2f} |")
        out.append(f"| `python -c pass` | {imp['python_s']:.2f} |")
        out.append("")
    ceil = report.get("ceiling", [])
    if ceil:
        out.append("| model | method | dtype | XLA flops / robot-step | sin, cos, tanh / robot-step | ceiling [robot-steps/s] | best measured (batch) | fraction: best, min over batch >= 256 | same in CPU time |")
        out.append("|---|---|---|---:|---|---:|---:|---:|---:|")
        for r in ceil:
            ops = ", ".join(f"{r['ops_per_robot_step'].get(k, 0):.2f}" for k in ("sin", "cos", "tanh"))
            best = (f"{r['best_robot_steps_per_s']:.3g} ({r['best_batch']}) | {r['fraction_best']:.0%}, "
                    f"{r['fraction_min_from_256']:.0%} | {r['fraction_best_cpu']:.0%}, "
                    f"{r['fraction_min_from_256_cpu']:.0%}") if "fraction_best" in r else "- | - | -"
            out.append(f"| {r['model']} | {r['method']} | {r['dtype']} | {r['xla_flops_per_robot_step']:.0f} | {ops} | "
                       f"{r['ceiling_robot_steps_per_s']:.3g} | {best} |")
        out.append("")
    g = report.get("goals", {})
    if g:
        out.append("| goal | measured | target | met | note |")
        out.append("|---|---:|---:|---|---|")
        for name, v in g.items():
            out.append(f"| {name} | {v['value']:.3g} | {v['goal']} | {'yes' if v['met'] else '**no**'} | "
                       f"{v.get('note', '')} |")
        out.append("")
    return "\n".join(out)
