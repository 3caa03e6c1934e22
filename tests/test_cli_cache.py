"""The persistent compilation cache of the command line (mecjax.cli._cache).

Checked against what JAX itself reports: its configuration, and its
``jax.monitoring`` events for cache hits and misses in fresh processes.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest

from mecjax.cli import _cache

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes")


@pytest.fixture
def restore_config(monkeypatch):
    """Restore JAX's cache settings after a test that calls _cache.enable() in this process."""
    monkeypatch.delenv(_cache.ENV_OFF, raising=False)
    monkeypatch.delenv(_cache.ENV_DIR, raising=False)
    before = {k: jax.config.values[k] for k in KEYS}
    yield before
    for k, v in before.items():
        jax.config.update(k, v)
    from jax.experimental.compilation_cache import compilation_cache

    compilation_cache.reset_cache()


def _env(**changes):
    env = {k: v for k, v in os.environ.items() if k not in (_cache.ENV_DIR, _cache.ENV_OFF)}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.update(changes)
    return env


def _python(code, env, cwd):
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------ where it lives
@pytest.mark.parametrize("platform, env, expected", [
    ("linux", {}, "/home/u/.cache/mecjax"),
    ("linux", {"XDG_CACHE_HOME": "/var/xdg"}, "/var/xdg/mecjax"),
    ("linux", {"XDG_CACHE_HOME": "relative/xdg"}, "/home/u/.cache/mecjax"),  # XDG: relative paths are ignored
    ("freebsd14", {"XDG_CACHE_HOME": "/x"}, "/x/mecjax"),
    ("darwin", {"XDG_CACHE_HOME": "/ignored"}, "/home/u/Library/Caches/mecjax"),
    ("win32", {"LOCALAPPDATA": "C:/Users/u/AppData/Local"}, "C:/Users/u/AppData/Local/mecjax/Cache"),
    ("win32", {}, "/home/u/AppData/Local/mecjax/Cache"),
    ("linux", {"MECJAX_CACHE_DIR": "/elsewhere/c", "XDG_CACHE_HOME": "/var/xdg"}, "/elsewhere/c"),
    ("win32", {"MECJAX_CACHE_DIR": "/elsewhere/c"}, "/elsewhere/c"),
])
def test_default_dir_follows_the_platform_conventions(platform, env, expected):
    assert _cache.default_dir(platform, env, home=Path("/home/u")) == Path(expected)


@pytest.mark.parametrize("value, off", [("1", True), ("yes", True), ("TRUE", True), ("", False), ("0", False),
                                        ("false", False), ("off", False), (" no ", False)])
def test_mecjax_no_cache_values(value, off):
    assert _cache.disabled({"MECJAX_NO_CACHE": value}) is off
    assert _cache.disabled({}) is False


# ------------------------------------------------------- enable in-process
def test_enable_sets_the_folder_and_no_cache_leaves_jax_alone(tmp_path, monkeypatch, restore_config):
    before = restore_config
    monkeypatch.setenv("MECJAX_CACHE_DIR", str(tmp_path / "c"))
    assert _cache.enable(no_cache=True) is None
    assert {k: jax.config.values[k] for k in KEYS} == before
    monkeypatch.setenv("MECJAX_NO_CACHE", "1")
    assert _cache.enable() is None
    assert {k: jax.config.values[k] for k in KEYS} == before
    assert not (tmp_path / "c").exists()
    monkeypatch.delenv("MECJAX_NO_CACHE")
    assert _cache.enable() == tmp_path / "c"
    assert (tmp_path / "c").is_dir()
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "c")
    assert jax.config.jax_persistent_cache_min_compile_time_secs == _cache.MIN_COMPILE_TIME_S
    assert _cache.active()
    _cache.disable()
    assert jax.config.jax_compilation_cache_dir is None and not _cache.active()


def test_a_folder_that_cannot_be_made_is_a_note_not_a_failure(tmp_path, monkeypatch, capsys, restore_config):
    (tmp_path / "afile").write_text("x")
    monkeypatch.setenv("MECJAX_CACHE_DIR", str(tmp_path / "afile" / "sub"))
    assert _cache.enable() is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "without the compilation cache" in err and "afile" in err
    assert {k: jax.config.values[k] for k in KEYS} == restore_config


# ------------------------------------------------------- fresh processes
def test_importing_mecjax_and_its_cli_changes_no_jax_setting(tmp_path):
    out = _python("""
        import json, jax
        before = dict(jax.config.values)
        import mecjax, mecjax.cli, mecjax.cli._cache, mecjax.simulation
        from mecjax.cli import build_parser
        build_parser().format_help()
        mecjax.rollout, mecjax.RobotParams, mecjax.State
        after = dict(jax.config.values)
        print(json.dumps(dict(changed=sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k)),
                              cache_dir=after["jax_compilation_cache_dir"])))
    """, _env(), tmp_path)
    assert out == {"changed": [], "cache_dir": None}


def test_main_enables_the_cache_unless_told_not_to(tmp_path):
    cache = tmp_path / "c"
    out = _python("""
        import contextlib, io, json, os, jax
        from mecjax.cli import main
        seen = {}
        with contextlib.redirect_stdout(io.StringIO()):  # no command: main prints its help
            main(["--no-cache"])
            seen["flag"] = jax.config.jax_compilation_cache_dir
            os.environ["MECJAX_NO_CACHE"] = "1"
            main([])
            seen["env"] = jax.config.jax_compilation_cache_dir
            del os.environ["MECJAX_NO_CACHE"]
            main([])
            seen["default"] = jax.config.jax_compilation_cache_dir
        print(json.dumps(seen))
    """, _env(MECJAX_CACHE_DIR=str(cache)), tmp_path)
    assert out == {"flag": None, "env": None, "default": str(cache)}


_COUNTING_MAIN = """
    import json, sys
    import jax.monitoring
    counts = {}
    jax.monitoring.register_event_listener(lambda event, **kw: counts.__setitem__(event, counts.get(event, 0) + 1))
    from mecjax.cli import main
    rc = main(sys.argv[1:])
    print(json.dumps(dict(rc=rc, hits=counts.get("/jax/compilation_cache/cache_hits", 0),
                          misses=counts.get("/jax/compilation_cache/cache_misses", 0))))
"""


def _counting_main(args, env, cwd):
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(_COUNTING_MAIN), *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_second_run_in_a_fresh_process_loads_what_the_first_compiled(tmp_path):
    cache = tmp_path / "cache"
    env = _env(MECJAX_CACHE_DIR=str(cache))
    args = ["simulate", "--duration", "0.2", "--out", "a.npz", "--overwrite"]
    first = _counting_main(args, env, tmp_path)
    entries = sorted(p.name for p in cache.iterdir())
    assert first["rc"] == 0 and first["misses"] > 0 and first["hits"] == 0
    assert len(entries) >= first["misses"] > 0  # every compilation written (no 1 s floor)
    second = _counting_main(args, env, tmp_path)
    assert second["rc"] == 0 and second["hits"] == first["misses"] and second["misses"] == 0
    assert sorted(p.name for p in cache.iterdir()) == entries
    off = _counting_main(["--no-cache", *args], env, tmp_path)
    assert off == {"rc": 0, "hits": 0, "misses": 0}
