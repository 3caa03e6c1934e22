"""Every public function and class of mecjax and identification is documented.

Public means: defined in a module whose dotted path has no component starting
with ``_``, with a name not starting with ``_``; for classes, also their own
public methods and properties. The API reference (mkdocstrings) and
``help()`` show these docstrings, so a missing one is a hole in the docs.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

PACKAGES = ("mecjax", "identification")


def _public_modules():
    for name in PACKAGES:
        pkg = importlib.import_module(name)
        yield pkg
        for info in pkgutil.walk_packages(pkg.__path__, prefix=name + "."):
            if any(part.startswith("_") for part in info.name.split(".")):
                continue
            yield importlib.import_module(info.name)


def _undocumented():
    missing = []
    for module in _public_modules():
        if not inspect.getdoc(module):
            missing.append(module.__name__ + " (module)")
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not (obj.__doc__ or "").strip():
                missing.append(f"{module.__name__}.{name}")
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    func = member.fget if isinstance(member, property) else member
                    if isinstance(func, (staticmethod, classmethod)):
                        func = func.__func__
                    if inspect.isfunction(func) and not (func.__doc__ or "").strip():
                        missing.append(f"{module.__name__}.{name}.{attr}")
    return missing


def test_every_public_function_and_class_has_a_docstring():
    missing = _undocumented()
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def test_help_of_rollout_reads_well():
    import pydoc

    import mecjax

    text = pydoc.render_doc(mecjax.rollout, renderer=pydoc.plaintext)
    for word in ("Args:", "Returns:", "params", "state0", "torques", "dt", "model", "hold", "Trajectory"):
        assert word in text, word


@pytest.mark.parametrize(
    "name",
    [
        "mecjax.kinematics.inverse",
        "mecjax.kinematics.forward",
        "mecjax.dynamics.inverse_dynamics",
        "mecjax.dynamics.forward_dynamics",
        "mecjax.rollout",
    ],
)
def test_core_docstrings_give_shapes_and_units(name):
    module, _, attr = name.rpartition(".")
    obj = getattr(importlib.import_module(module), attr)
    doc = inspect.getdoc(obj)
    assert "Args:" in doc and "Returns:" in doc, name
    assert "(4,)" in doc or "(N, 4)" in doc, f"{name}: no array shape"
    assert "[" in doc and "]" in doc, f"{name}: no units in brackets"
