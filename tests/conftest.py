"""Test configuration: float64 for verification (mecjax itself never changes
JAX's configuration; tests that check float32 ask for it explicitly), and no
persistent compilation cache for the commands the tests run (they must not
write into the user's cache folder; tests of the cache set their own)."""

import os

import jax
import pytest

os.environ.setdefault("MECJAX_NO_CACHE", "1")

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def params():
    import mecjax

    return mecjax.RobotParams.paper()
