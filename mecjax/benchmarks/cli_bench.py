"""End-to-end wall time of the ``mecjax`` command line, each command in a fresh process.

What a user waits for, from typing the command to the prompt: Python's
start-up, the imports, tracing and compilation (or loading the compiled
programs from the persistent compilation cache, :mod:`mecjax.cli._cache`),
the fit, validation, the figures and writing the outputs.

:func:`run` first writes the standard recording with ``mecjax simulate``
(30 s at 1 kHz, the default excitation; no compilation cache) into a
temporary folder, then, for each method of :data:`METHODS`, runs
``mecjax identify`` twice with ``MECJAX_CACHE_DIR`` set to a fresh, empty
folder: the first run compiles everything and fills the cache (``cold``),
the second loads it (``warm``). With ``settings.cli_no_figures`` a third,
warm run with ``--no-figures`` shows what the figures cost. It also times
``import mecjax`` (and the first use of a name, which imports JAX) in fresh
interpreters (after the commands, which have warmed the OS's file cache
and Python's bytecode cache). The goals (:data:`GOALS`) are those of the issue on
start-up time.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import resource
except ImportError:  # not on Windows: no CPU time of the child processes
    resource = None

METHODS = ("ls", "output-error")
GOALS = {"identify_ls_warm_s": 3.0, "identify_output_error_warm_s": 6.0, "import_mecjax_s": 1.0}
"""Goals [s]: warm-cache ``mecjax identify`` on the 30 s, 1 kHz recording, least squares and output
error, end to end; ``import mecjax`` in a fresh interpreter."""

_IMPORT_PROBE = (
    "import time; t0 = time.perf_counter(); import mecjax; t1 = time.perf_counter(); "
    "mecjax.RobotParams; t2 = time.perf_counter(); import json, sys; "
    "print(json.dumps(dict(import_s=t1 - t0, first_use_s=t2 - t0, "
    "heavy=sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'matplotlib', 'scipy', 'identification'}))))"
)
"""Run by ``python -c``: the time of ``import mecjax`` and of that plus ``mecjax.RobotParams`` (which imports JAX)."""


def _default_runner(cmd, env, cwd, timeout):
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _env(**changes) -> dict:
    """This process's environment, with this mecjax first on ``PYTHONPATH`` and ``changes`` applied (``None``: unset)."""
    import mecjax

    env = dict(os.environ)
    root = str(Path(mecjax.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    for key in ("MECJAX_CACHE_DIR", "MECJAX_NO_CACHE"):
        env.pop(key, None)
    for key, value in changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def folder_size(path: Path) -> dict:
    """``{"files", "bytes"}``: the number of files under ``path`` and their total size (0, 0 where it is absent)."""
    files = [p for p in Path(path).rglob("*") if p.is_file()] if Path(path).exists() else []
    return dict(files=len(files), bytes=sum(p.stat().st_size for p in files))


def _children_cpu_s():
    if resource is None:
        return None
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd, env, cwd, runner=None, timeout: float = 900.0) -> dict:
    """Run ``cmd`` once in a fresh process; its wall and CPU time [s], exit status and the end of its stderr.

    Args:
        cmd: the argument list (``[sys.executable, "-m", "mecjax", ...]``).
        env: its environment.
        cwd: its working folder.
        runner: ``(cmd, env, cwd, timeout) -> CompletedProcess``-like object
            with ``returncode``, ``stdout`` and ``stderr`` (default:
            ``subprocess.run``, output captured).
        timeout: seconds before the process is killed (counted as failed).

    Returns:
        ``{"wall_s", "cpu_s", "ok", "returncode", "stdout", "stderr_tail"}``;
        ``cpu_s`` is the user + system time of the process (and its
        children), less sensitive than wall time to other load on the
        machine (``None`` where the platform does not report it).
    """
    runner = runner or _default_runner
    cpu0 = _children_cpu_s()
    start = time.perf_counter()
    try:
        proc = runner(cmd, env, cwd, timeout)
    except subprocess.TimeoutExpired:
        return dict(wall_s=time.perf_counter() - start, cpu_s=None, ok=False, returncode=None, stdout="",
                    stderr_tail=f"timed out after {timeout:g} s")
    wall = time.perf_counter() - start
    cpu1 = _children_cpu_s()
    return dict(wall_s=wall, cpu_s=None if cpu0 is None else cpu1 - cpu0, ok=proc.returncode == 0,
                returncode=proc.returncode, stdout=proc.stdout or "", stderr_tail=(proc.stderr or "")[-400:])


def stage_times(result_json: Path, wall_s: float) -> dict:
    """The stage times ``identify`` wrote into ``result.json`` (``provenance``), and the rest of ``wall_s``.

    Returns:
        ``{"stages_s": {stage: s}, "command_s": s, "startup_s": s}``:
        ``command_s`` is the command's own wall time (from its first stage to
        writing ``result.json``); ``startup_s = wall_s - command_s`` is
        Python's start-up, the imports and parsing the arguments; ``{}``
        where ``result.json`` has no such record.
    """
    try:
        prov = json.loads(Path(result_json).read_text()).get("provenance") or {}
    except (OSError, ValueError):
        return {}
    if not isinstance(prov.get("wall_s"), (int, float)) or not isinstance(prov.get("stages_s"), dict):
        return {}
    return dict(stages_s=dict(prov["stages_s"]), command_s=float(prov["wall_s"]), startup_s=wall_s - prov["wall_s"])


def mecjax_command(*args) -> list:
    """``python -m mecjax ARGS`` with this interpreter."""
    return [sys.executable, "-m", "mecjax", *map(str, args)]


def time_imports(runs: int, runner=None, warm_up: bool = True) -> dict:
    """``import mecjax`` in ``runs`` fresh interpreters (after one unrecorded warm-up run, if ``warm_up``).

    Returns:
        ``import_s`` (median of ``import mecjax`` inside the interpreter [s]),
        ``import_max_s``, ``first_use_s`` (median of ``import mecjax`` plus
        the first use of ``mecjax.RobotParams``, which imports JAX [s]),
        ``process_s`` (median wall time of the whole ``python -c``
        process, start-up included [s]), ``python_s`` (median of
        ``python -c pass`` [s]), ``heavy`` (which of JAX, matplotlib, SciPy
        and ``identification`` the probe had imported: JAX only, after the
        first use), ``runs``.
    """
    env = _env()
    cwd = tempfile.gettempdir()
    if warm_up:  # the OS file cache, .pyc files
        timed([sys.executable, "-c", _IMPORT_PROBE], env, cwd, runner)
    probes, walls, bare = [], [], []
    for _ in range(runs):
        r = timed([sys.executable, "-c", _IMPORT_PROBE], env, cwd, runner)
        if not r["ok"]:
            return dict(ok=False, reason=r["stderr_tail"])
        probes.append(json.loads(r["stdout"].strip().splitlines()[-1]))
        walls.append(r["wall_s"])
        bare.append(timed([sys.executable, "-c", "pass"], env, cwd, runner)["wall_s"])
    return dict(ok=True, runs=runs, import_s=statistics.median(p["import_s"] for p in probes),
                import_max_s=max(p["import_s"] for p in probes),
                first_use_s=statistics.median(p["first_use_s"] for p in probes),
                process_s=statistics.median(walls), python_s=statistics.median(bare), heavy=probes[-1]["heavy"])


def run(settings=None, runner=None, workdir: str | Path | None = None, log=None) -> dict:
    """The ``cli`` section: ``mecjax identify`` end to end, cold and warm cache, and ``import mecjax``.

    Args:
        settings: the suite's :class:`~mecjax.benchmarks.suite.Settings`
            (``cli_duration_s``, ``cli_import_runs``, ``cli_no_figures``,
            ``cli_timeout_s``); ``None``: their defaults.
        runner: how to run a process (see :func:`timed`); tests pass a fake.
        workdir: the folder for the recording, outputs and caches (default:
            a temporary folder, removed afterwards).
        log: ``str -> None`` for progress lines (default: none).

    Returns:
        ``{"recording", "identify", "imports", "goals"}``: the ``simulate``
        run that wrote the recording (``wall_s``, ``duration_s``,
        ``rate_hz``); one row per ``identify`` run (``method``, ``cache``:
        ``"cold"`` or ``"warm"``, ``figures`` (false for the ``--no-figures`` run), ``wall_s``,
        ``cpu_s``, ``ok``, ``cache_files``/``cache_bytes`` after the run,
        and where ``result.json`` records them, :func:`stage_times`); the
        :func:`time_imports` figures; and each goal of :data:`GOALS` as
        ``{"value", "goal", "met"}`` (``value`` NaN where the run failed).
    """
    duration = float(getattr(settings, "cli_duration_s", 30.0))
    import_runs = int(getattr(settings, "cli_import_runs", 5))
    no_figures = bool(getattr(settings, "cli_no_figures", True))
    timeout = float(getattr(settings, "cli_timeout_s", 900.0))
    log = log or (lambda msg: None)
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="mecjax-bench-cli-") as tmp:
            return run(settings, runner, tmp, log)
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    out = {}
    sim = timed(mecjax_command("--no-cache", "simulate", "--out", "run.npz", "--duration", f"{duration:g}", "--rate", 1000),
                _env(), work, runner, timeout)
    out["recording"] = dict(duration_s=duration, rate_hz=1000, wall_s=sim["wall_s"], cpu_s=sim["cpu_s"], ok=sim["ok"],
                            **({} if sim["ok"] else dict(reason=sim["stderr_tail"])))
    log(f"cli: simulate {duration:g} s at 1 kHz: {sim['wall_s']:.1f} s" + ("" if sim["ok"] else " (failed)"))
    rows = []
    for method in METHODS if sim["ok"] else ():
        cache = work / f"cache-{method}"
        env = _env(MECJAX_CACHE_DIR=str(cache))
        runs = [("cold", ()), ("warm", ())] + ([("warm", ("--no-figures",))] if no_figures else [])
        for i, (kind, extra) in enumerate(runs):
            r = timed(mecjax_command("identify", "run.npz", "--method", method, "--out", f"out-{method}-{i}", *extra),
                      env, work, runner, timeout)
            row = dict(method=method, cache=kind, figures=not extra, wall_s=r["wall_s"], cpu_s=r["cpu_s"], ok=r["ok"], **{
                f"cache_{k}": v for k, v in folder_size(cache).items()})
            if r["ok"]:
                row.update(stage_times(work / f"out-{method}-{i}" / "result.json", r["wall_s"]))
            else:
                row["reason"] = r["stderr_tail"]
            rows.append(row)
            log(f"cli: identify --method {method}{' --no-figures' if extra else ''} ({kind} cache): "
                f"{r['wall_s']:.1f} s (CPU {_fmt(r['cpu_s'])} s)"
                f"{'' if r['ok'] else ' (failed: ' + r['stderr_tail'][-120:] + ')'}; "
                f"cache {row['cache_files']} files")
    out["identify"] = rows
    # last: the commands above have warmed the OS file cache and written the .pyc files
    out["imports"] = time_imports(import_runs, runner, warm_up=not rows)
    if out["imports"].get("ok"):
        log(f"cli: import mecjax {out['imports']['import_s']:.3f} s, with the first use (JAX) "
            f"{out['imports']['first_use_s']:.2f} s")
    out["goals"] = goals(out)
    return out


def goals(section) -> dict:
    """Each goal of :data:`GOALS` as ``{"value", "goal", "met"}`` from a :func:`run` result."""
    out = {}
    for method, key in (("ls", "identify_ls_warm_s"), ("output-error", "identify_output_error_warm_s")):
        warm = [r for r in section.get("identify", []) if r["method"] == method and r["cache"] == "warm"
                and r.get("figures", True)]
        value = warm[0]["wall_s"] if warm and warm[0]["ok"] else math.nan
        out[key] = dict(value=value, goal=GOALS[key], met=value <= GOALS[key])
    imp = section.get("imports", {})
    value = imp["import_s"] if imp.get("ok") else math.nan
    out["import_mecjax_s"] = dict(value=value, goal=GOALS["import_mecjax_s"], met=value <= GOALS["import_mecjax_s"])
    return out


def _fmt(x):
    return "-" if x is None else f"{x:.1f}"
