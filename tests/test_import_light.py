"""``import mecjax`` and ``mecjax --help`` stay light: no matplotlib, SciPy or estimators (nor JAX for the import).

Each check runs in a fresh interpreter and reads its ``sys.modules``; the
public names are checked to be the objects their submodules define.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("matplotlib", "scipy", "identification")


def _run(code, tmp_path):
    env = dict(os.environ, MECJAX_NO_CACHE="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


_LOADED = "sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'matplotlib', 'scipy', 'identification'})"


def test_import_mecjax_imports_no_heavy_package(tmp_path):
    out = _run(f"""
        import json, sys
        import mecjax
        print(json.dumps(dict(loaded={_LOADED}, version=mecjax.__version__)))
    """, tmp_path)
    assert out["loaded"] == []  # not even JAX until a name is used
    assert out["version"]


def test_public_names_and_submodules_resolve_on_use(tmp_path):
    out = _run(f"""
        import json, sys, types
        import mecjax
        import mecjax.simulation  # imports the submodule mecjax.fixed_step, which defines mecjax.rollout
        from mecjax import rollout, RobotParams, State
        import mecjax.params, mecjax.fixed_step as fs, mecjax.state
        ok = dict(
            rollout=mecjax.rollout is sys.modules["mecjax.fixed_step"].rollout is rollout is fs.rollout,
            rollout_is_function=callable(mecjax.rollout) and not isinstance(mecjax.rollout, types.ModuleType),
            no_clash=not any(n in mecjax._SUBMODULES for n in mecjax._NAMES),
            names=all(getattr(mecjax, n) is getattr(sys.modules["mecjax." + m], n) for n, m in mecjax._NAMES.items()),
            modules=all(getattr(mecjax, m) is sys.modules["mecjax." + m] for m in mecjax._SUBMODULES),
            all_listed=set(mecjax.__all__) <= set(dir(mecjax)),
            other_submodule=isinstance(mecjax.sharding, types.ModuleType),
            params=RobotParams is mecjax.params.RobotParams and State is mecjax.state.State,
        )
        try:
            mecjax.no_such_name
        except AttributeError as exc:
            ok["missing"] = str(exc)
        print(json.dumps(dict(ok=ok, loaded={_LOADED})))
    """, tmp_path)
    assert out["ok"] == dict(rollout=True, rollout_is_function=True, no_clash=True, names=True, modules=True, all_listed=True, other_submodule=True,
                             params=True, missing="module 'mecjax' has no attribute 'no_such_name'")
    assert out["loaded"] == ["jax"]


def test_help_of_every_command_imports_no_heavy_package(tmp_path):
    out = _run(f"""
        import contextlib, io, json, sys
        from mecjax.cli import COMMANDS, build_parser, main
        names = [""] + sorted(build_parser()._subparsers._group_actions[0].choices)
        texts = {{}}
        for name in names:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                try:
                    main([name, "--help"] if name else ["--help"])
                except SystemExit:
                    pass
            texts[name or "mecjax"] = buf.getvalue()
        print(json.dumps(dict(loaded={_LOADED}, texts=texts)))
    """, tmp_path)
    assert not set(out["loaded"]) & set(HEAVY), out["loaded"]
    assert set(out["texts"]) >= {"mecjax", "identify", "simulate", "bench", "demo"}
    assert all("usage: mecjax" in t for t in out["texts"].values())
    assert "``" not in out["texts"]["bench"]  # argparse prints help text as written: no reST markup
