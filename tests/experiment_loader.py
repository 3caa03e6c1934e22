"""Load a script of experiments/ as a module for its tests (experiments/ is not a package).

The module is registered in ``sys.modules`` under its name (unless one is there already), so an
experiment that imports another by name (``import mismatch_study``) gets the same module.
"""

import importlib.util
import sys
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def load_experiment(name: str):
    """The module ``experiments/<name>.py``."""
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod
