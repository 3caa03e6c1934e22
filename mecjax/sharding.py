"""Shard the batch axis of rollouts, Monte Carlo studies and identification across devices.

Everything here is JAX's own machinery (``jax.sharding.Mesh`` over one
``"batch"`` axis, ``NamedSharding``, ``jax.shard_map``, ``jax.distributed``);
nothing is home-made. The batch is padded to the device count and placed
split along the batch axis; each device then computes its slice with no
communication (a reduction, as in :func:`sharded_sum`, adds one all-reduce
at the end). :func:`rollout_batch` runs ``jax.shard_map`` over the mesh, so
each device calls the natively batched :func:`mecjax.rollout` on its local
batch (batch contiguous in memory, tiled on CPU: several times faster than
``jax.vmap`` of one-robot rollouts). :func:`sharded_vmap` and, by default,
:func:`prepare_sum` take a function of one item, ``jax.vmap``-ed and
compiled with its batched inputs and outputs split along the batch axis;
``prepare_sum(..., batched=True)`` takes a function of the local batch
instead, evaluated under ``jax.shard_map``.

* :func:`batch_mesh`, :func:`batch_sharding`: the mesh and the sharding.
* :func:`pad_batch`, :func:`unpad_batch`: make a batch divisible by the
  device count (padding repeats the last element, so padded lanes hold
  valid robots and produce no NaNs) and drop the padding again.
* :func:`shard_batch`: pad and place a batched pytree on the mesh.
* :func:`sharded_vmap`: ``vmap`` a function over the batch, sharded.
* :func:`rollout_batch`: :func:`mecjax.rollout` of a batch of robots, sharded.
* :func:`sharded_sum`, :func:`prepare_sum`: ``sum_i fn(shared, item_i)`` over
  a sharded batch with the padding masked out, e.g. the loss of an
  identification over many recordings; differentiable with ``jax.grad``.
* :func:`initialize_distributed`: ``jax.distributed.initialize`` for clusters;
  after it the same code spans the devices of every host.

The results equal the single-device run: each robot is computed by the
same operations, only on another device (``tests/test_sharding.py``
checks it on 4 forced host devices against ``jax.vmap`` and against one
batched :func:`mecjax.rollout`; ``tests/test_distributed.py`` on two
processes joined by :func:`initialize_distributed` on localhost).

On CPU, test with several host devices by setting, before JAX is imported,
``XLA_FLAGS=--xla_force_host_platform_device_count=4``.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .fixed_step import rollout

AXIS = "batch"
"""Name of the mesh axis the batch is split along."""


def batch_mesh(devices=None, axis_name: str = AXIS) -> Mesh:
    """A one-dimensional :class:`~jax.sharding.Mesh` over ``devices`` (default: all, of every host).

    Args:
        devices: a sequence of devices (default ``jax.devices()``).
        axis_name: the mesh axis name.
    """
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    return Mesh(np.asarray(devices), (axis_name,))


def batch_sharding(mesh: Mesh | None = None) -> NamedSharding:
    """A :class:`~jax.sharding.NamedSharding` splitting the leading axis over the mesh's batch axis.

    Args:
        mesh: a one-dimensional :class:`~jax.sharding.Mesh` (default
            :func:`batch_mesh` over all devices); its first axis is the batch axis.

    Returns:
        ``NamedSharding(mesh, PartitionSpec(mesh.axis_names[0]))``: the leading
        axis of an array is split over the devices, other axes are replicated.
    """
    mesh = batch_mesh() if mesh is None else mesh
    return NamedSharding(mesh, PartitionSpec(mesh.axis_names[0]))


def _batch_size(tree) -> int:
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree_util.tree_leaves(tree)}
    if None in sizes or len(sizes) != 1:
        raise ValueError(f"every leaf of a batch needs the same leading (batch) axis, got sizes {sorted(map(str, sizes))}")
    return sizes.pop()


def pad_batch(tree, multiple: int):
    """Pad the leading axis of every leaf to a multiple of ``multiple`` by repeating the last element.

    Args:
        tree: a pytree of arrays with a common leading batch axis of size ``n >= 1``.
        multiple: e.g. the device count.

    Returns:
        ``(padded_tree, n)``; :func:`unpad_batch` undoes it.
    """
    if int(multiple) != multiple or multiple < 1:
        raise ValueError(f"multiple must be a positive integer, got {multiple!r}")
    n = _batch_size(tree)
    if n < 1:
        raise ValueError("cannot pad an empty batch (batch size 0)")
    extra = -n % int(multiple)
    if extra == 0:
        return tree, n

    def pad(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])

    return jax.tree_util.tree_map(pad, tree), n


def unpad_batch(tree, n: int):
    """The first ``n`` elements along the leading axis of every leaf (undoes :func:`pad_batch`).

    Args:
        tree: a pytree of arrays with a common leading batch axis of size ``>= n``.
        n: the batch size before padding (as returned by :func:`pad_batch` or
            :func:`shard_batch`).

    Returns:
        The pytree of ``x[:n]`` for every leaf ``x`` (other axes unchanged).
    """
    return jax.tree_util.tree_map(lambda x: x[:n], tree)


def shard_batch(tree, mesh: Mesh | None = None):
    """Pad a batched pytree to the device count and place it split along the batch axis.

    Every process passes the whole batch (e.g. made from the same seed);
    each device receives only its slice, also across hosts.

    Args:
        tree: a pytree of arrays (host or device) with a common leading batch
            axis of size ``n >= 1``.
        mesh: the one-dimensional mesh (default :func:`batch_mesh`); the batch
            is padded to a multiple of ``mesh.size`` by repeating the last element.

    Returns:
        ``(sharded_tree, n)`` with ``n`` the batch size before padding; every
        leaf of ``sharded_tree`` is a global :class:`jax.Array` with the
        :func:`batch_sharding` of ``mesh``.
    """
    mesh = batch_mesh() if mesh is None else mesh
    padded, n = pad_batch(tree, mesh.size)
    sharding = batch_sharding(mesh)

    def place(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree_util.tree_map(place, padded), n


def _gather(tree):
    """Fully addressable copies of global arrays (a no-op on one host)."""
    if jax.process_count() == 1:
        return tree
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _split_args(args, in_axes):
    if isinstance(in_axes, int) or in_axes is None:
        in_axes = (in_axes,) * len(args)
    if len(in_axes) != len(args):
        raise ValueError(f"in_axes has {len(in_axes)} entries for {len(args)} arguments")
    for a in in_axes:
        if a not in (0, None):
            raise ValueError(f"in_axes entries must be 0 (batched) or None (shared), got {a!r}")
    return tuple(in_axes)


def sharded_vmap(fn: Callable, in_axes=0, mesh: Mesh | None = None) -> Callable:
    """``jax.vmap(fn, in_axes)`` with the batch split across the devices of ``mesh``.

    Args:
        fn: a function of one item (one robot, one sample, one recording).
        in_axes: ``0`` (batched along the leading axis) or ``None`` (shared,
            replicated) for each positional argument, or one value for all.
        mesh: default :func:`batch_mesh` of all devices.

    Returns:
        A function of the batched arguments returning ``fn``'s outputs with a
        leading batch axis, equal to ``jax.vmap(fn, in_axes)(*args)``.
        Batches that do not divide the device count are padded and unpadded.

    Examples:
        >>> import jax.numpy as jnp
        >>> f = sharded_vmap(lambda x, a: a * x**2, in_axes=(0, None))
        >>> f(jnp.arange(5.0), 2.0).tolist()
        [0.0, 2.0, 8.0, 18.0, 32.0]
    """
    mesh = batch_mesh() if mesh is None else mesh

    def run(*args):
        axes = _split_args(args, in_axes)
        batched = [a for a, ax in zip(args, axes) if ax == 0]
        if not batched:
            raise ValueError("sharded_vmap needs at least one batched argument (in_axes 0)")
        sharded, n = shard_batch(tuple(batched), mesh)
        it = iter(sharded)
        full = [next(it) if ax == 0 else a for a, ax in zip(args, axes)]
        out = _compiled(fn, axes, mesh)(*full)
        return unpad_batch(_gather(out), n)

    return run


@functools.lru_cache(maxsize=64)
def _compiled(fn, axes, mesh):
    out_sharding = batch_sharding(mesh)
    return jax.jit(jax.vmap(fn, in_axes=axes), out_shardings=out_sharding)


def rollout_batch(params, state0, torques, dt, *, mesh: Mesh | None = None, torques_batched: bool | None = None,
                  **kwargs):
    """:func:`mecjax.rollout` of a batch of robots, the batch split across devices.

    The batch is padded to a multiple of the device count and placed split
    along the mesh's batch axis; under ``jax.shard_map`` each device runs one
    natively batched :func:`mecjax.rollout` of its local robots (no
    ``jax.vmap``, no communication), and the padding is dropped again.

    Args:
        params: :class:`~mecjax.RobotParams` with a leading batch axis ``(B,)``
            on every field.
        state0: :class:`~mecjax.State` with a leading batch axis (``pose``
            ``(B, 3)``, ``phi`` and ``phi_dot`` ``(B, 4)``).
        torques: ``(N, 4)`` samples shared by all robots, ``(B, N, 4)`` per
            robot [N m], or a function ``tau(t) -> (4,)`` shared by all (with
            ``n_steps=``).
        dt: step [s] (shared).
        mesh: the one-dimensional mesh (default :func:`batch_mesh` of all devices).
        torques_batched: whether ``torques`` has a batch axis (default: an
            array with 3 dimensions has one).
        **kwargs: the keywords of :func:`mecjax.rollout` (``model``, ``method``,
            ``n_steps``, ``save_every``, ...); they are static (hashable values).

    Returns:
        The batched :class:`~mecjax.Trajectory` (leading batch axis ``B``),
        equal to :func:`mecjax.rollout` of the whole batch on one device (and
        to ``jax.vmap`` of the one-robot call).
    """
    mesh = batch_mesh() if mesh is None else mesh
    if not isinstance(dt, (int, float)):
        dt = float(dt)  # shared and static: one compiled function per (dt, keywords)
    items = tuple(sorted(kwargs.items()))
    if callable(torques):
        batched, shared = (params, state0), ()
        fn = _local_rollout(torques, dt, items)
    else:
        if torques_batched is None:
            torques_batched = np.ndim(torques) == 3
        batched, shared = ((params, state0, torques), ()) if torques_batched else ((params, state0), (torques,))
        fn = _local_rollout(None, dt, items)
    sharded, n = shard_batch(batched, mesh)
    out = _shard_mapped(fn, len(batched), len(shared), mesh)(*sharded, *map(jnp.asarray, shared))
    return unpad_batch(_gather(out), n)


@functools.lru_cache(maxsize=64)
def _local_rollout(torque_fn, dt, items):
    """One batched rollout of a device's local robots (cached, so repeated calls reuse the compilation)."""
    if torque_fn is not None:
        return lambda params, state0: rollout(params, state0, torque_fn, dt, **dict(items))
    return lambda params, state0, torques: rollout(params, state0, torques, dt, **dict(items))


@functools.lru_cache(maxsize=64)
def _shard_mapped(fn, n_batched, n_shared, mesh):
    """``jit(shard_map(fn))``: the first ``n_batched`` arguments split along the batch axis, the rest
    replicated; every output split along the batch axis.

    ``check_vma=False``: every output is split along the batch axis, none is
    claimed replicated, so JAX's varying-axes check has nothing to verify (and
    it would reject a scan whose carry starts equal on every device).
    """
    axis = mesh.axis_names[0]
    specs = (PartitionSpec(axis),) * n_batched + (PartitionSpec(),) * n_shared
    return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec(axis), check_vma=False))


def sharded_sum(fn: Callable, mesh: Mesh | None = None, *, batched: bool = False) -> Callable:
    """``(shared, batch) -> sum_i fn(shared, batch_i)`` with the batch split across devices.

    The padding added to make the batch divide the device count is masked
    out (weight 0), so the result is the sum over the real items only. Use it
    for losses over many recordings (identification) or Monte Carlo means;
    it is differentiable in ``shared`` (``jax.grad`` gives the all-reduced
    gradient).

    Args:
        fn: ``fn(shared, item) -> scalar or pytree of arrays``, or with
            ``batched=True`` a function of a local batch (see :func:`prepare_sum`).
        mesh: default all devices.
        batched: see :func:`prepare_sum`.

    Returns:
        ``total(shared, batch)``. The batch is padded and placed on every call;
        to differentiate, pre-shard once with :func:`prepare_sum` and
        differentiate the function it returns.
    """
    mesh = batch_mesh() if mesh is None else mesh

    def total(shared, batch):
        return prepare_sum(fn, batch, mesh, batched=batched)(shared)

    return total


def prepare_sum(fn: Callable, batch, mesh: Mesh | None = None, *, batched: bool = False) -> Callable:
    """Shard ``batch`` once; return the jitted ``shared -> sum_i fn(shared, batch_i)`` (padding masked).

    The returned function can be passed to ``jax.grad``/``jax.value_and_grad``
    and to optimisers; the batch stays on its devices between calls.

    Args:
        fn: ``fn(shared, item) -> pytree`` for one batch element ``item``
            (a slice of ``batch`` without its leading axis); it is ``vmap``-ed
            over the batch with ``shared`` broadcast. With ``batched=True``
            instead ``fn(shared, local_batch) -> pytree of per-item values``:
            it receives a device's whole slice of ``batch`` (leading axis
            ``m``, the padded batch size over the device count) and returns
            arrays with the leading axis ``m`` (e.g. one batched
            :func:`mecjax.rollout` of all its recordings); it runs under
            ``jax.shard_map``, and the weighted local sums are all-reduced.
        batch: a pytree of arrays with a common leading batch axis of size ``n``.
        mesh: the one-dimensional mesh (default :func:`batch_mesh`).
        batched: whether ``fn`` takes a local batch (see ``fn``).

    Returns:
        A function ``shared -> sum_{i<n} fn(shared, batch_i)`` (a pytree like
        ``fn``'s output, without the batch axis), compiled once; the padded
        elements are weighted by 0. It passes the sharded batch to its compiled
        function as arguments. With several processes, call it (or
        ``jax.grad`` of it) outside any ``jax.jit`` of your own: a jitted
        function cannot close over an array that spans other processes'
        devices (JAX refuses it), and the batch would be one.
    """
    mesh = batch_mesh() if mesh is None else mesh
    sharded, n = shard_batch(batch, mesh)
    size = _batch_size(sharded)
    weights = shard_batch(jnp.asarray(np.arange(size) < n, dtype=float), mesh)[0]

    def weighted_sum(weights, values):
        return jax.tree_util.tree_map(lambda v: jnp.tensordot(weights.astype(v.dtype), v, axes=(0, 0)), values)

    if not batched:

        @jax.jit
        def total(shared, items, weights):
            return weighted_sum(weights, jax.vmap(fn, in_axes=(None, 0))(shared, items))

        return functools.partial(_with_batch, total, sharded, weights)

    axis = mesh.axis_names[0]
    local_size = size // mesh.size

    def local_sum(shared, items, local_weights):
        values = fn(shared, items)
        for v in jax.tree_util.tree_leaves(values):
            if np.shape(v)[:1] != (local_size,):
                raise ValueError(
                    f"with batched=True, fn(shared, local_batch) must return per-item values with the leading axis "
                    f"of the local batch ({local_size} items), got an output of shape {np.shape(v)}"
                )
        return jax.lax.psum(weighted_sum(local_weights, values), axis)

    # check_vma=False: fn may start a scan from values shared by every device
    # (e.g. State.zeros()) that become per-device ones, which JAX's
    # varying-axes check would reject; the output is all-reduced by psum.
    summed = jax.shard_map(local_sum, mesh=mesh, in_specs=(PartitionSpec(), PartitionSpec(axis), PartitionSpec(axis)),
                           out_specs=PartitionSpec(), check_vma=False)
    return functools.partial(_with_batch, jax.jit(summed), sharded, weights)


def _with_batch(total, items, weights, shared):
    """``total(shared, items, weights)``: the sharded batch goes in as arguments, never closed over
    (a jitted function may not close over an array that spans other processes' devices)."""
    return total(shared, items, weights)


def initialize_distributed(coordinator_address: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None, *, cpu_collectives: str | None = "gloo",
                           **kwargs) -> dict:
    """Join a multi-process JAX cluster: :func:`jax.distributed.initialize`, then report where we are.

    Call it once per process, before any other JAX computation. On SLURM, Open
    MPI and Cloud TPU the arguments are detected automatically (call it without
    arguments); elsewhere give the coordinator's ``host:port``, the number of
    processes and this process's index (or set ``JAX_COORDINATOR_ADDRESS``).
    Afterwards :func:`batch_mesh` spans the devices of all processes, and
    :func:`sharded_vmap` / :func:`rollout_batch` / :func:`prepare_sum` run
    unchanged across them: every process passes the whole batch (made the same
    way, e.g. from one seed) and gets the whole result back; each device
    computes its slice. ``docs/performance.md`` ("More than one process") shows
    a cluster run.

    On CPU the processes exchange data through a CPU collectives library;
    ``cpu_collectives`` chooses it where JAX has none configured (older JAX
    versions had none by default, and collectives across processes then fail).

    Args:
        coordinator_address: ``"host:port"`` of process 0, reachable by every
            process (default: detected, or ``JAX_COORDINATOR_ADDRESS``).
        num_processes: total number of processes.
        process_id: this process's index in ``0 .. num_processes - 1``.
        cpu_collectives: ``"gloo"`` (TCP, no install needed), ``"mpi"``, or
            ``None`` to leave JAX's setting (``jax_cpu_collectives_implementation``)
            alone; set only where that setting is unset.
        **kwargs: passed on to :func:`jax.distributed.initialize` (e.g.
            ``local_device_ids``, ``initialization_timeout`` [s],
            ``heartbeat_timeout_seconds``).

    Returns:
        ``{"process_id", "process_count", "local_devices", "global_devices"}``.

    Raises:
        ValueError: ``coordinator_address`` is not ``"host:port"``, or
            ``num_processes``/``process_id`` are not integers with
            ``0 <= process_id < num_processes``.
        RuntimeError: the runtime is already initialized, or JAX has already
            computed something in this process (JAX's own message).
    """
    if coordinator_address is not None:
        host, _, port = str(coordinator_address).rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"coordinator_address must be 'host:port' with a port in 1..65535, "
                             f"got {coordinator_address!r}")
    for name, value in (("num_processes", num_processes), ("process_id", process_id)):
        if value is not None and (isinstance(value, bool) or int(value) != value):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    if num_processes is not None and num_processes < 1:
        raise ValueError(f"num_processes must be at least 1, got {num_processes}")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(f"process_id must be in 0 .. {num_processes - 1} (num_processes={num_processes}), "
                         f"got {process_id}")
    if cpu_collectives is not None and jax.config.jax_cpu_collectives_implementation is None:
        jax.config.update("jax_cpu_collectives_implementation", cpu_collectives)
    jax.distributed.initialize(coordinator_address=coordinator_address,
                               num_processes=None if num_processes is None else int(num_processes),
                               process_id=None if process_id is None else int(process_id), **kwargs)
    return dict(process_id=jax.process_index(), process_count=jax.process_count(),
                local_devices=jax.local_device_count(), global_devices=jax.device_count())
