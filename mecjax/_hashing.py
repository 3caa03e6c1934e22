"""Value keys for pytrees of concrete numbers.

``mecjax.rollout`` compiles once per torque *function* (it is a static
argument); callables that carry parameters compare and hash by these keys,
so rebuilding the same torque history reuses the compilation.
"""

from __future__ import annotations

import jax
import numpy as np


def value_key(tree):
    """A hashable value of a pytree of concrete numbers, or ``None`` if any leaf is traced.

    Args:
        tree: any pytree (e.g. ``RobotParams``, arrays, floats).

    Returns:
        ``(treedef, bytes of each leaf with its dtype)``, equal for equal values.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    return treedef, tuple(np.asarray(x).tobytes() + str(np.asarray(x).dtype).encode() for x in leaves)
