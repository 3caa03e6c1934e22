"""Test configuration: float64 for verification (mecjax itself never changes
JAX's configuration; tests that check float32 ask for it explicitly), and no
persistent compilation cache for the commands the tests run (they must not
write into the user's cache folder; tests of the cache set their own).

XLA compiles the tests' programs with its cheaper CPU back-end passes
(``TEST_XLA_FLAGS``, added to any ``XLA_FLAGS`` the caller set, which win):
the suite is dominated by compiling many small programs that run for
milliseconds, and these flags cut its CPU time by about a fifth. They change
how fast the compiled code runs, not what it computes (float64 results agree
with the fully optimised build to rounding). Set ``MECJAX_TEST_FULL_XLA=1`` to
test the default optimisation instead. The flags reach the commands and
notebooks the tests start, through the environment."""

import os

TEST_XLA_FLAGS = ("--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true")

if os.environ.get("MECJAX_TEST_FULL_XLA") != "1":
    _given = os.environ.get("XLA_FLAGS", "")
    _added = [f for f in TEST_XLA_FLAGS if f.split("=")[0] not in _given]
    os.environ["XLA_FLAGS"] = " ".join([*_added, _given]).strip()

import jax  # noqa: E402  (after XLA_FLAGS: XLA reads them when JAX first starts a backend)
import pytest  # noqa: E402

os.environ.setdefault("MECJAX_NO_CACHE", "1")

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def params():
    import mecjax

    return mecjax.RobotParams.paper()
