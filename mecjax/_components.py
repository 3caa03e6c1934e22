"""Splitting a component-first array into its components, for the rollout's loop.

``x[0], x[1], ...`` is the natural way to write ``v_x, v_y, beta_dot =
v_body``, but reverse mode transposes each index into a ``pad`` of the
whole array followed by an ``add``: one small kernel per component and
stage in the backward loop (50 of the 78 kernels of the paper model's RK4
step at batch 512). :func:`unstack` splits with ``lax.split``, whose
transpose is one ``concatenate`` that XLA fuses with its neighbours.
"""

from __future__ import annotations

import jax


def unstack(x: jax.Array) -> tuple:
    """The components ``(x[0], ..., x[k-1])`` of ``x`` along its leading axis.

    Args:
        x: (k, ...) array.

    Returns:
        tuple of ``k`` arrays of shape ``x.shape[1:]``.
    """
    return tuple(part.reshape(x.shape[1:]) for part in jax.lax.split(x, (1,) * x.shape[0]))
