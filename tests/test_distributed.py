"""Two processes joined by jax.distributed on localhost (CPU, gloo collectives): a sharded Monte Carlo
rollout and an identification loss summed across both equal the single-process run.

Two worker processes (tests/distributed_worker.py, two CPU devices each: 4 devices for 5 robots,
so padding crosses a process boundary) connect to a coordinator on a free local port chosen at run
time. The same workload runs meanwhile in this process on its one device, which is the reference.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import distributed_worker as worker

# The module's fixtures are built once: its tests run on one worker (pytest -n 2 --dist loadgroup).
pytestmark = pytest.mark.xdist_group("distributed")

HERE = Path(__file__).resolve().parent
TIMEOUT_S = 240
"""The workers' wall-clock limit (they take ~10 s on an idle 2-core machine; slack for a loaded one)."""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_two_processes():
    """Start both workers, compute the single-process reference while they run, and collect them."""
    address = f"127.0.0.1:{_free_port()}"
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_NUM_CPU_DEVICES="2",
               PYTHONPATH=os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")]))
    # no forced device count (JAX_NUM_CPU_DEVICES says it); the other flags (tests/conftest.py) stay
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if not f.startswith("--xla_force_host_platform_device_count"))
    for key in [k for k in env if k.lower().endswith("_proxy")]:
        del env[key]  # gRPC would send the workers' connection to 127.0.0.1 through a proxy (JAX warns of hangs)
    procs = [subprocess.Popen([sys.executable, str(HERE / "distributed_worker.py"), address, "2", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for i in range(2)]
    try:
        reference = worker.compute()
        deadline = time.monotonic() + TIMEOUT_S
        outputs = []
        for i, proc in enumerate(procs):
            try:
                out, err = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                for p in procs:
                    p.kill()
                out, err = proc.communicate()
                pytest.fail(f"process {i} of 2 did not finish within {TIMEOUT_S} s (coordinator {address});"
                            f" its stderr:\n{err[-4000:]}")
            outputs.append((proc.returncode, out, err))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for i, (rc, out, err) in enumerate(outputs):
        assert rc == 0, f"process {i} of 2 exited with status {rc} (coordinator {address}); its stderr:\n{err[-4000:]}"
    lines = [line for line in outputs[0][1].splitlines() if line.startswith("RESULT ")]
    assert lines, f"process 0 printed no RESULT line; its stdout:\n{outputs[0][1][-2000:]}"
    return json.loads(lines[-1][len("RESULT "):]), reference


@pytest.fixture(scope="module")
def runs():
    return _run_two_processes()


def test_two_processes_span_four_devices(runs):
    two, one = runs
    assert two["info"] == dict(process_id=0, process_count=2, local_devices=2, global_devices=4)
    assert (two["processes"], two["devices"]) == (2, 4)
    assert one["processes"] == 1


def test_monte_carlo_rollout_equals_single_process(runs):
    two, one = runs
    assert np.shape(two["final_pose"]) == (worker.B, 3)  # the 3 padded lanes are dropped
    np.testing.assert_allclose(two["final_pose"], one["final_pose"], rtol=1e-12, atol=1e-15)
    # The mean summed over the devices of both processes (padding masked) equals the plain mean.
    np.testing.assert_allclose(two["mean_final_pose"], np.mean(one["final_pose"], axis=0), rtol=1e-12)
    np.testing.assert_allclose(one["mean_final_pose"], np.mean(one["final_pose"], axis=0), rtol=1e-12)


def test_identification_loss_summed_across_processes_equals_single_process(runs):
    two, one = runs
    assert two["loss"] == pytest.approx(one["loss"], rel=1e-12)
    np.testing.assert_allclose(two["grad"], one["grad"], rtol=1e-10)
    assert one["loss"] > 0 and np.all(np.abs(one["grad"]) > 0)  # theta is off the truth: a loss to compare
    # At the truth the recordings are reproduced exactly: zero loss and gradient, in both runs.
    assert two["loss_at_truth"] == one["loss_at_truth"] == 0.0
    assert two["grad_at_truth"] == one["grad_at_truth"] == [0.0, 0.0]


@pytest.mark.parametrize("kwargs, match", [
    (dict(coordinator_address="localhost", num_processes=2, process_id=0), "'host:port'"),
    (dict(coordinator_address="localhost:0", num_processes=2, process_id=0), "port in 1..65535"),
    (dict(coordinator_address="127.0.0.1:1234", num_processes=2, process_id=2), r"process_id must be in 0 \.\. 1"),
    (dict(coordinator_address="127.0.0.1:1234", num_processes=0, process_id=0), "at least 1"),
    (dict(coordinator_address="127.0.0.1:1234", num_processes=2.5, process_id=0), "num_processes must be an integer"),
])
def test_initialize_distributed_refuses_bad_arguments_before_connecting(kwargs, match):
    from mecjax import sharding

    with pytest.raises(ValueError, match=match):
        sharding.initialize_distributed(**kwargs)
