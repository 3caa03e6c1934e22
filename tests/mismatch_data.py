"""Recordings of physics the estimators' models do not contain, for the estimator tests.

* :func:`mujoco_log`: the project's MuJoCo roller model (experiments/mujoco_validation.py,
  12 passive rollers per wheel, soft contacts) driven open-loop by the rigid model's
  inverse-dynamics torques of an excitation, sampled at 1 kHz (wheel angles and speeds,
  pose). Needs the ``validation`` extra (mujoco).
* :func:`viscous_log`: the rigid model with viscous wheel friction ``b phi_dot`` added
  to the driving torques (a torque the estimators' rolling-friction model lacks).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

import mecjax
from mecjax import excitation
from mecjax.recording import Recording
from experiment_loader import load_experiment

ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def _mv():
    return load_experiment("mujoco_validation")


@functools.lru_cache(maxsize=1)
def _sim():
    return _mv().Sim(mecjax.RobotParams.paper())


def _exc(kind, duration):
    if kind == "multisine":
        return excitation.default_excitation(duration)
    if kind == "straight":
        return excitation.straight_excitation(duration)
    if kind == "turn":
        return excitation.turn_excitation(duration)
    raise ValueError(kind)


def truth(params=None) -> dict:
    p = mecjax.RobotParams.paper() if params is None else params
    return {"m_pc": float(p.m_pc), "I_pc": float(p.I_pc), "I_k": float(p.I_k), "f": float(p.f)}


@functools.lru_cache(maxsize=8)
def mujoco_log(kind="multisine", duration=10.0, rate=1000.0) -> Recording:
    """A MuJoCo roller-model recording (1 kHz: phi, phi_dot, pose; torques held per sample)."""
    sim = _sim()
    p = sim.params
    dt_mj = sim.dt
    every = int(round(1.0 / rate / dt_mj))
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    tau = np.asarray(excitation.excitation_torques(p, _exc(kind, duration), model="rigid", t=t))
    exc = _exc(kind, duration)
    s0 = excitation._initial_state(exc, p)
    pose0 = np.asarray(s0.pose)
    v_world0 = np.asarray(mecjax.kinematics.body_to_world(pose0[2], mecjax.kinematics.J_od(p) @ np.asarray(s0.phi_dot)))
    sim.reset(tuple(pose0), tuple(v_world0))
    phis, poses, wheels = [], [], []
    d = sim.data
    for k in range(n):
        phis.append(d.qpos[sim.q_wheel].copy())
        poses.append(sim.pose())
        wheels.append(sim.phi_dot())
        for _ in range(every):
            sim.step(tau[k])
    geom = {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}
    meta = {"hold": "zoh", "source": f"mujoco roller model, {kind}", "truth": mecjax.simulation.params_truth(p)}
    return Recording(t, tau, phi=np.array(phis), phi_dot=np.array(wheels), pose=np.array(poses), geometry=geom,
                     meta=meta)
