"""Test configuration: float64 for verification (mecjax itself never changes
JAX's configuration; tests that check float32 ask for it explicitly)."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def params():
    import mecjax

    return mecjax.RobotParams.paper()
