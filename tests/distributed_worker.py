"""The workload of tests/test_distributed.py: a sharded Monte Carlo rollout and an identification loss.

``compute()`` runs in whatever JAX runtime it finds: in the test's own process
(one process, one device: the reference) or, run as a script, in each of
several processes joined by :func:`mecjax.sharding.initialize_distributed`
(``python tests/distributed_worker.py COORDINATOR NUM_PROCESSES PROCESS_ID``).
Every process passes the whole batch; each device computes its slice. The
script prints ``RESULT <json>`` on process 0.
"""

from __future__ import annotations

import json
import sys

B = 5
"""Robots (and recordings): 5 on 4 devices leaves 3 padded lanes, which must not count."""
N = 40
"""Steps of every rollout."""
DT = 1e-3
"""Step [s]."""
METHOD = "semi_implicit_euler"
"""The integrator: a one-stage method compiles in half the time of RK4 (the test is about the processes)."""
THETA = (1.1, 0.9)
"""Where the loss is evaluated: scales of the platform mass ``m_p`` and of the friction ``f`` (truth: 1, 1)."""


def compute() -> dict:
    """The Monte Carlo final poses, and an output-error loss over ``B`` recordings with its gradient.

    Returns:
        ``{"devices", "processes", "final_pose" (B, 3) [m, m, rad], "mean_final_pose" (3,),
        "loss" [rad^2/s^2], "grad" (2,), "loss_at_truth", "grad_at_truth" (2,)}`` as plain
        lists and floats.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    import mecjax
    from mecjax import sharding
    from mecjax.benchmarks import workload

    params = workload.batch_params(B)  # B robots, the paper's parameters perturbed by up to 10 %
    state0 = workload.batch_state(B)
    tau = jnp.asarray(np.stack([workload.torque(k * DT, np) for k in range(N)]))  # (N, 4) shared [N m]

    # Monte Carlo: B robots, each under its own torques (B, N, 4), in one rollout split over every device of
    # every process. Their wheel speeds are also the identification's recordings below.
    tau_b = tau[None] * jnp.linspace(0.5, 1.5, B)[:, None, None]
    traj = sharding.rollout_batch(params, state0, tau_b, DT, model="rigid", method=METHOD)
    y = jnp.asarray(traj.phi_dot)  # (B, N + 1, 4) [rad/s]
    # ... and the batch mean of the final pose, vmapped over each device's robots and summed (all-reduce).
    def final_pose(_, item):
        p, s0, u = item
        return mecjax.rollout(p, s0, u, DT, model="rigid", method=METHOD, save_every=N).pose[-1] / B

    mean_final = sharding.prepare_sum(final_pose, (params, state0, tau_b))(0.0)

    # Identification: the output-error loss sum_i ||phi_dot_i(theta) - y_i||^2 over the B recordings,
    # one batched rollout of each device's recordings; its value and gradient at THETA and at the truth.
    def local_loss(theta, item):
        p, u, y_obs = item
        p = p.replace(m_p=theta[0] * p.m_p, f=theta[1] * p.f)
        pred = mecjax.rollout(p, mecjax.State.zeros(), u, DT, model="rigid", method=METHOD).phi_dot
        return jnp.sum((pred - y_obs) ** 2, axis=(-2, -1))

    loss = jax.value_and_grad(sharding.prepare_sum(local_loss, (params, tau_b, y), batched=True))
    value, grad = loss(jnp.asarray(THETA))
    at_truth, grad_at_truth = loss(jnp.ones(2))
    return dict(devices=jax.device_count(), processes=jax.process_count(),
                final_pose=np.asarray(traj.pose)[:, -1].tolist(), mean_final_pose=np.asarray(mean_final).tolist(),
                loss=float(value), grad=np.asarray(grad).tolist(),
                loss_at_truth=float(at_truth), grad_at_truth=np.asarray(grad_at_truth).tolist())


def main(argv) -> int:
    coordinator, num_processes, process_id = argv[0], int(argv[1]), int(argv[2])
    import jax

    jax.config.update("jax_enable_x64", True)
    from mecjax import sharding

    # The coordinator binds to the loopback address only (JAX's default, all interfaces "[::]", needs IPv6).
    info = sharding.initialize_distributed(coordinator, num_processes, process_id, coordinator_bind_address=coordinator,
                                           initialization_timeout=60, heartbeat_timeout_seconds=20)
    out = dict(compute(), info=info)
    if process_id == 0:
        print("RESULT " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
