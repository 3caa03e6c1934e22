"""Batch sharding (mecjax.sharding): padding, and results equal to the single-device run.

The multi-device check runs in a subprocess with 4 forced host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=4``), since the device
count is fixed when JAX starts.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax import sharding

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("sharding")

SCRIPT = textwrap.dedent(
    """
    import json
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import mecjax
    from mecjax import sharding
    from mecjax.benchmarks import workload

    B, n, dt = 10, 30, 1e-3  # 10 robots on 4 devices: 2 padded lanes
    params = workload.batch_params(B)
    state0 = workload.batch_state(B)
    tau = jnp.asarray(np.stack([workload.torque(k * dt, np) for k in range(n)]))
    out = {"devices": jax.device_count()}

    def maxdiff(a, b):
        return max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                                     jax.tree_util.tree_leaves(b)))

    # Rollouts with shared torque samples (rigid model) and a torque function (final state only).
    single = jax.jit(jax.vmap(lambda p, s: mecjax.rollout(p, s, tau, dt, model="rigid")))(params, state0)
    sharded = sharding.rollout_batch(params, state0, tau, dt, model="rigid")
    out["rollout_shape"] = list(sharded.pose.shape)
    out["rollout_diff"] = maxdiff(single, sharded)
    # ... and equal to one natively batched rollout of the whole batch on one device.
    out["native_shared_torque_diff"] = maxdiff(mecjax.rollout(params, state0, tau, dt, model="rigid"), sharded)
    single = jax.jit(jax.vmap(lambda p, s: mecjax.rollout(p, s, workload.torque, dt, n_steps=n, save_every=n)))(
        params, state0)
    sharded = sharding.rollout_batch(params, state0, workload.torque, dt, n_steps=n, save_every=n)
    out["function_diff"] = maxdiff(single, sharded)

    # Per-robot torques (B, N, 4).
    tau_b = tau[None] * jnp.linspace(0.5, 1.5, B)[:, None, None]
    kw = dict(method="semi_implicit_euler")
    single = jax.jit(jax.vmap(lambda p, s, u: mecjax.rollout(p, s, u, dt, **kw)))(params, state0, tau_b)
    sharded = sharding.rollout_batch(params, state0, tau_b, dt, **kw)
    out["batched_torque_diff"] = maxdiff(single, sharded)
    out["native_batched_torque_diff"] = maxdiff(mecjax.rollout(params, state0, tau_b, dt, **kw), sharded)

    # A loss summed over a sharded batch (multi-recording identification): value and gradient.
    def loss(theta, item):
        p, s = item
        p = p.replace(m_p=theta * p.m_p)
        return jnp.sum(mecjax.rollout(p, s, tau, dt, method="semi_implicit_euler").pose[-1] ** 2)

    total = sharding.prepare_sum(loss, (params, state0))
    ref = lambda th: jnp.sum(jax.vmap(loss, in_axes=(None, 0))(th, (params, state0)))
    out["sum"] = [float(total(1.1)), float(ref(1.1))]
    out["grad"] = [float(jax.grad(total)(1.1)), float(jax.grad(ref)(1.1))]

    # The same loss with batched=True: one batched rollout of each device's recordings, all starting
    # from one shared State.zeros() (equal to state0 here), so the scan's carry starts equal on all devices.
    def local_loss(theta, p):
        p = p.replace(m_p=theta * p.m_p)
        return jnp.sum(mecjax.rollout(p, mecjax.State.zeros(), tau, dt, method="semi_implicit_euler").pose[:, -1] ** 2,
                       axis=-1)

    total_b = sharding.prepare_sum(local_loss, params, batched=True)
    out["sum_batched"] = float(total_b(1.1))
    out["grad_batched"] = float(jax.grad(total_b)(1.1))
    print("RESULT" + json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def four_devices():
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT")][-1]
    return json.loads(line[len("RESULT"):])


def test_four_devices_are_used(four_devices):
    assert four_devices["devices"] == 4
    assert four_devices["rollout_shape"] == [10, 31, 3]  # padding removed


@pytest.mark.parametrize("key", ["rollout_diff", "function_diff", "batched_torque_diff", "native_batched_torque_diff",
                                 "native_shared_torque_diff"])
def test_sharded_rollouts_equal_single_device(four_devices, key):
    assert four_devices[key] <= 1e-12


def test_sharded_sum_masks_padding_and_differentiates(four_devices):
    (s, s_ref), (g, g_ref) = four_devices["sum"], four_devices["grad"]
    # 2 padded copies of the last robot would change the sum by far more than this.
    assert s == pytest.approx(s_ref, rel=1e-12)
    assert g == pytest.approx(g_ref, rel=1e-10)
    assert g != 0.0


def test_batched_sharded_sum_equals_per_item_sum(four_devices):
    s_ref, g_ref = four_devices["sum"][1], four_devices["grad"][1]
    assert four_devices["sum_batched"] == pytest.approx(s_ref, rel=1e-12)
    assert four_devices["grad_batched"] == pytest.approx(g_ref, rel=1e-10)


def test_pad_and_unpad_batch():
    tree = {"a": jnp.arange(5.0), "b": jnp.arange(10.0).reshape(5, 2)}
    padded, n = sharding.pad_batch(tree, 4)
    assert n == 5
    assert padded["a"].tolist() == [0, 1, 2, 3, 4, 4, 4, 4]  # the last element repeated: valid values
    assert padded["b"].shape == (8, 2) and padded["b"][-1].tolist() == [8.0, 9.0]
    back = sharding.unpad_batch(padded, n)
    assert back["a"].tolist() == tree["a"].tolist() and back["b"].tolist() == tree["b"].tolist()
    same, n = sharding.pad_batch(tree, 5)
    assert same is tree and n == 5


def test_pad_batch_rejects_bad_input():
    with pytest.raises(ValueError, match="same leading"):
        sharding.pad_batch({"a": jnp.zeros(3), "b": jnp.zeros(4)}, 2)
    with pytest.raises(ValueError, match="multiple"):
        sharding.pad_batch(jnp.zeros(3), 0)
    with pytest.raises(ValueError, match="in_axes"):
        sharding.sharded_vmap(lambda x: x, in_axes=(1,))(jnp.zeros(3))


def test_sharded_vmap_one_device_matches_vmap():
    f = lambda x, a: a * jnp.sin(x)
    x = jnp.linspace(0.0, 1.0, 7)
    got = sharding.sharded_vmap(f, in_axes=(0, None), mesh=sharding.batch_mesh(jax.devices()[:1]))(x, 2.0)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.vmap(f, in_axes=(0, None))(x, 2.0)))


def test_batched_prepare_sum_one_device():
    mesh = sharding.batch_mesh(jax.devices()[:1])
    x = jnp.linspace(0.0, 1.0, 5)
    per_item = sharding.prepare_sum(lambda a, xi: a * jnp.sin(xi), x, mesh=mesh)
    local = sharding.prepare_sum(lambda a, xs: a * jnp.sin(xs), x, mesh=mesh, batched=True)
    assert float(local(2.0)) == pytest.approx(float(per_item(2.0)), rel=1e-6)
    assert float(local(2.0)) == pytest.approx(2.0 * float(np.sum(np.sin(np.asarray(x)))), rel=1e-6)
    assert float(jax.grad(local)(2.0)) == pytest.approx(float(np.sum(np.sin(np.asarray(x)))), rel=1e-6)
    with pytest.raises(ValueError, match="per-item values"):
        sharding.prepare_sum(lambda a, xs: a * jnp.sum(xs), x, mesh=mesh, batched=True)(2.0)
