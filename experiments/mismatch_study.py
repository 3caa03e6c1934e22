"""Mismatch study (issue 12): identification on data from physics the estimators' model lacks.

Both estimators, at default settings and with the rigid model
(``identification.fit_least_squares(rec, model="rigid")`` and
``identification.fit_output_error(rec, model="rigid")``), are run on:

1. **MuJoCo** logs of the project's roller model (``experiments/mujoco_validation.py``:
   12 passive ellipsoidal rollers per wheel, soft contacts, sprung wheels, damped
   roller bearings, 0.5 ms steps), 1 kHz, torques held over each sample, five excitations
   (:data:`MUJOCO_EXCITATIONS`), each one 60 s log cut into windows of 30 s
   and 10 s;
2. the **rigid model plus one unmodelled effect** (:data:`FAMILIES`), 30 s of the
   bundled multisine excitation, several noise seeds each; made with
   ``mecjax.simulation.simulate_recording`` (torque delay, correlated torque
   noise, and the unchanged model ``none`` as a control) or with the small
   body-frame model of ``experiments/mismatch_dynamics.py`` (the others).

Every log gets realistic sensors (``SensorNoise.realistic()``: torque noise 2 %
of the RMS torque, 4096-count encoders; only the wheel angles are recorded).
For each fit: the relative error of ``m_pc, I_pc, I_k, f``, whether each
``ParameterEstimate.ci95`` contains the truth, the interval's relative
half-width, and whether the estimator warned (``Estimate.warnings``).

Usage::

    python experiments/mismatch_study.py --out DIR [--quick] [--overwrite]
        [--recordings OLD/recordings] [--estimators ls oe] [--only NAME ...]
        [--windows 30 10] [--seeds 4] [--render-only] [--friction rolling|coulomb|coulomb-viscous]

    # after an estimator change: the same data, fits only (about 17 min on 2 busy cores)
    python experiments/mismatch_study.py --out new --recordings old/recordings
    # a faster look (30 s windows, 2 seeds: about a third of the fits), with a table of the changes
    python experiments/mismatch_study.py --out new --recordings old/recordings --windows 30 --seeds 2 \
        --baseline old/mismatch_study.json

Writes ``DIR/mismatch_study.json`` (every fit), ``DIR/mismatch_study.md`` (the
tables), ``DIR/mismatch_errors.png``, ``DIR/mismatch_coverage.png`` and
``DIR/recordings/mujoco_*.npz`` (the noisy MuJoCo logs, with sidecars), by the
project's output policy (:mod:`mecjax.outputs`): it refuses to replace any of
these unless ``--overwrite`` (which replaces only them; exit status 2), never
touches other files, and writes them all only when the run has succeeded. ``--recordings`` reuses the MuJoCo logs of an earlier run (the slow
part), so a rerun after an estimator change costs the fits only.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import importlib.util
import json
import math
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PARAMS = ("m_pc", "I_pc", "I_k", "f")
ESTIMATORS = ("ls", "oe")
MUJOCO_EXCITATIONS = ("multisine", "translate_turn", "straight", "feedback", "d_optimal")
FAMILIES = ("none", "viscous", "delay", "lateral_gain", "ripple", "friction_per_wheel", "com_offset",
            "correlated_noise")
RATE = 1000.0  # log rate [Hz]
OUTPUTS = ("mismatch_study.json", "mismatch_study.md", "mismatch_errors.png", "mismatch_coverage.png")
RECORDINGS = "recordings"

# The unmodelled effects, one per family (see FAMILY_TEXT).
VISCOUS_B = 3.0e-3  # [N m s/rad] per wheel: at the log's RMS wheel speed (~5 rad/s) about 0.85 N f
DELAY_S = 5e-3
LATERAL_GAIN = 0.99
RIPPLE_LEVER = 3.0e-4  # [m]: the roller model's largest contact lever; ripple amplitude = N * lever
RIPPLE_ROLLERS = 12
FRICTION_SCALE = (1.3, 0.8, 1.1, 0.8)  # mean 1: the truth f is their mean times f
COM_OFFSET = (0.01, 0.0)  # [m], forward
NOISE_TAU_C = 0.02  # [s] time constant of the correlated (AR(1)) torque noise
FEEDBACK_KP, FEEDBACK_KI = 0.08, 0.5  # [N m s/rad], [N m/rad]: wheel-speed PI, about 5 Hz bandwidth

FAMILY_TEXT = {
    "none": "the rigid model itself (control)",
    "viscous": f"viscous wheel friction b phi_dot, b = {VISCOUS_B:g} N m s/rad per wheel",
    "delay": f"the torques act {1e3 * DELAY_S:g} ms after they are logged",
    "lateral_gain": (f"lateral kinematic gain {LATERAL_GAIN:g} (finite rollers: sideways, and the s_x share of the yaw "
                     "lever; the log has a motion-capture pose, read only by --lateral-gain auto)"),
    "ripple": (f"roller ripple acting on the wheels, N * {1e3 * RIPPLE_LEVER:g} mm sin({RIPPLE_ROLLERS} phi_i + theta_i), "
               "random phases"),
    "friction_per_wheel": f"per-wheel rolling resistance f_i = f x {FRICTION_SCALE} (truth: their mean)",
    "com_offset": f"centre of mass {100 * COM_OFFSET[0]:g} cm ahead of S (loads shifted by statics)",
    "correlated_noise": f"torque noise AR(1), time constant {1e3 * NOISE_TAU_C:g} ms, same 2 % RMS",
}
MUJOCO_TEXT = {
    "multisine": "the bundled multisine (turning while translating), open loop",
    "translate_turn": "forward speed and yaw rate with mild multisine variation, no sideways motion, open loop",
    "straight": "back and forth along one straight line (never turning), open loop",
    "feedback": "wheel-speed PI controller tracking a random multisine's wheel speeds (torques from feedback only)",
    "d_optimal": ("the multisine's form (six harmonics, 10 s period, at rest at both ends, the same bounds) with "
                  "D-optimal coefficients for the rigid model (identification.design, seed 0), open loop"),
    "d_optimal_wide": ("as d_optimal, designed for and scaled to WIDE_BOUNDS (1.5 times the default speeds, twice "
                       "its accelerations), open loop; run only when named by --only"),
}
# MuJoCo excitations run only when named (--only): not part of the default run nor of its quick test.
MUJOCO_OPTIONAL = ("d_optimal_wide",)
# Bounds of d_optimal_wide: 0.75 m/s, 2.25 rad/s, 2 m/s^2, 6 rad/s^2 (the MuJoCo robot, mu = 1, follows them
# without more slip than at the default bounds: docs/identification_study.md, "A designed rich excitation").
WIDE_BOUNDS = {"v_max": 0.75, "beta_dot_max": 2.25, "a_max": 2.0, "beta_ddot_max": 6.0}
# The D-optimal excitations (:func:`design_d_optimal`): one period each, designed once, saved beside this file.
D_OPTIMAL_DESIGNS = {
    "d_optimal": {"n_harmonics": 6, "period": 10.0, "seed": 0, "steps": 400, "criterion": "logdet",
                  "bounds": {"v_max": 0.5, "beta_dot_max": 1.5, "a_max": 1.0, "beta_ddot_max": 3.0}},
    "d_optimal_wide": {"n_harmonics": 6, "period": 10.0, "seed": 0, "steps": 400, "criterion": "logdet",
                       "bounds": WIDE_BOUNDS},
}
D_OPTIMAL_FILE = HERE / "d_optimal_excitation.json"


@dataclasses.dataclass(frozen=True)
class Setting:
    """What one run covers."""

    mujoco_duration: float = 60.0  # [s] per excitation
    windows: tuple = (30.0, 10.0)  # [s]
    synthetic_duration: float = 30.0  # [s]
    seeds: int = 4  # noise seeds per synthetic family

    @classmethod
    def quick(cls):
        return cls(mujoco_duration=2.0, windows=(2.0,), synthetic_duration=2.0, seeds=1)


def _load_module(name):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


# ----------------------------------------------------------------------------
# Data: MuJoCo


def mujoco_truth(sim) -> dict:
    """``m_pc, I_pc, I_k, f`` of the MuJoCo model from its own parameters: the total
    mass, the joint-space mass matrix at the yaw joint and at the wheel joints
    (rollers included: they carry mass and turn with the wheel), and each wheel's
    Coulomb joint friction over its share of the weight, ``f = frictionloss / (m g / 4)``."""
    import mujoco

    m = sim.model
    data = mujoco.MjData(m)
    data.qpos[:] = sim._rest_qpos
    mujoco.mj_forward(m, data)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, M)
    m_pc = float(np.sum(m.body_mass))
    g = float(-m.opt.gravity[2])
    wheels = list(sim.v_wheel)
    I_k = [float(M[i, i]) for i in wheels]
    f = [float(m.dof_frictionloss[i]) / (m_pc * g / 4.0) for i in wheels]
    return {"m_pc": m_pc, "I_pc": float(M[sim.v_pose[2], sim.v_pose[2]]), "I_k": float(np.mean(I_k)),
            "f": float(np.mean(f))}


def design_d_optimal(name="d_optimal"):
    """Design a D-optimal excitation's Fourier coefficients (deterministic, about 4 s).

    :func:`identification.design.design_excitation` (D-optimal: ``log det`` of the rigid model's
    Fisher information of its base parameters, for the paper's robot) over one period of
    ``D_OPTIMAL_DESIGNS[name]`` (six harmonics, 10 s, periodic), started from
    ``fourier_body_velocity(seed=0)``, within its bounds (``d_optimal``: the default bounds,
    :data:`mecjax.excitation.DEFAULT_BOUNDS`; ``d_optimal_wide``: :data:`WIDE_BOUNDS`).

    Args:
        name: a key of :data:`D_OPTIMAL_DESIGNS`.

    Returns:
        dict with ``design`` (``D_OPTIMAL_DESIGNS[name]``), ``a``, ``b`` ((3, 6) lists), ``offset``
        ((3,) list; rows and entries ``v_x`` [m/s], ``v_y`` [m/s], ``beta_dot`` [rad/s]),
        ``logdet`` and ``logdet_initial`` (the criterion of the design and of its start) and
        ``peaks`` (speed, yaw rate, accelerations of the designed period).
    """
    import mecjax
    import mecjax.excitation as ex
    from identification import design

    d = D_OPTIMAL_DESIGNS[name]
    init = ex.fourier_body_velocity(d["n_harmonics"], d["period"], duration=d["period"], boundary="periodic",
                                    seed=d["seed"], **d["bounds"])
    res = design.design_excitation(mecjax.RobotParams.paper(), model="rigid", init=init, criterion=d["criterion"],
                                   steps=d["steps"], bounds=d["bounds"])
    e = res.excitation
    return {"design": d, "a": np.asarray(e.a, float).tolist(), "b": np.asarray(e.b, float).tolist(),
            "offset": np.asarray(e.offset, float).tolist(), "logdet": res.logdet, "logdet_initial": res.logdet_initial,
            "peaks": {k: float(v) for k, v in res.peaks.items()}}


@functools.lru_cache(maxsize=None)
def d_optimal_coefficients(name="d_optimal"):
    """A D-optimal excitation's coefficients: from :data:`D_OPTIMAL_FILE` when it holds the design of
    ``D_OPTIMAL_DESIGNS[name]`` (written by ``experiments/excitation_diagnosis.py --write-design``), else
    designed now (:func:`design_d_optimal`); cached for the process.

    Args:
        name: a key of :data:`D_OPTIMAL_DESIGNS`.

    Returns:
        ``(a, b, offset)``: (3, 6), (3, 6), (3,) float64 arrays, to be used as
        :func:`mecjax.excitation.fourier_body_velocity`'s ``coefficients`` (scaled onto the bounds there).
    """
    saved = json.loads(D_OPTIMAL_FILE.read_text()).get(name) if D_OPTIMAL_FILE.exists() else None
    d = saved if saved is not None and saved.get("design") == D_OPTIMAL_DESIGNS[name] else design_d_optimal(name)
    return np.asarray(d["a"], float), np.asarray(d["b"], float), np.asarray(d["offset"], float)


def _excitation(name, duration):
    import mecjax.excitation as ex

    if name in D_OPTIMAL_DESIGNS:  # as default_excitation, with the designed coefficients (and bounds)
        d = D_OPTIMAL_DESIGNS[name]
        return ex.fourier_body_velocity(d["n_harmonics"], min(d["period"], duration), duration=duration,
                                        boundary="rest", coefficients=d_optimal_coefficients(name), **d["bounds"])
    if name == "multisine":
        return ex.default_excitation(duration)
    if name == "straight":
        return ex.straight_excitation(duration)
    if name == "translate_turn":
        a = np.zeros((3, 6))
        b = np.zeros((3, 6))
        a[0], b[0] = 0.3 * ex._DEFAULT_A[0], 0.3 * ex._DEFAULT_B[0]
        a[2], b[2] = 0.3 * ex._DEFAULT_A[2], 0.3 * ex._DEFAULT_B[2]
        return ex.fourier_body_velocity(6, min(10.0, duration), duration=duration, boundary="rest",
                                        coefficients=(a, b, np.array([0.6, 0.0, 1.2])), **ex.DEFAULT_BOUNDS)
    if name == "feedback":
        return ex.fourier_body_velocity(6, min(10.0, duration), duration=duration, boundary="rest", seed=1,
                                        **ex.DEFAULT_BOUNDS)
    raise ValueError(f"unknown excitation {name!r}; choose from {MUJOCO_EXCITATIONS + MUJOCO_OPTIONAL}")


def mujoco_log(sim, name, duration):
    """Drive the MuJoCo robot with one excitation.

    Args:
        sim: a ``mujoco_validation.Sim`` whose step divides the sample interval 1 / :data:`RATE`.
        name: one of :data:`MUJOCO_EXCITATIONS` or :data:`MUJOCO_OPTIONAL`.
        duration: length [s].

    Returns:
        The clean :class:`mecjax.recording.Recording`: ``t`` (N,) [s], ``tau`` (N, 4) [N m] held
        over each sample, ``phi`` (N, 4) [rad] and ``pose`` (N, 3) [m, m, rad] at the sample times
        (before the sample's torque acts), N = ``duration`` x :data:`RATE`; ``geometry`` with the
        roller count ``n_rollers``; ``meta["truth_identification"]`` holds :func:`mujoco_truth`.
        The fits read ``phi`` only (:func:`fit_one`); the pose serves ``--lateral-gain auto``.
    """
    import jax
    import jax.numpy as jnp
    import mujoco

    from mecjax import kinematics
    from mecjax.recording import Recording

    p = sim.params
    steps = int(round(1.0 / (RATE * sim.dt)))
    if steps < 1 or abs(steps * sim.dt * RATE - 1.0) > 1e-9:
        raise ValueError(f"MuJoCo step {sim.dt} s does not divide the sample interval {1 / RATE} s")
    exc = _excitation(name, duration)
    n = int(round(duration * RATE))
    t = np.arange(n) / RATE
    sim.reset()
    if name == "feedback":
        v = jax.vmap(lambda s: exc.velocity_and_rate(s)[0])(jnp.asarray(t))
        ref = np.asarray(jax.vmap(lambda vb: kinematics.inverse(p, vb))(v))
        tau = np.zeros((n, 4))
    else:
        tau = np.asarray(exc.torque_samples(p, jnp.asarray(t), model="rigid"))
    phi = np.zeros((n, 4))
    pose = np.zeros((n, 3))
    integral = np.zeros(4)
    d = sim.data
    for k in range(n):
        phi[k] = d.qpos[sim.q_wheel]
        pose[k] = d.qpos[sim.q_pose]
        if name == "feedback":
            e = ref[k] - d.qvel[sim.v_wheel]
            integral += e / RATE
            tau[k] = FEEDBACK_KP * e + FEEDBACK_KI * integral
        d.ctrl[:] = tau[k]
        mujoco.mj_step(sim.model, d, steps)
    # The roller count is the robot's geometry (its user knows it): the fits take the lateral gain from it.
    geometry = {**{k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}, "n_rollers": sim.n_rollers}
    meta = {"source": "MuJoCo roller model (experiments/mujoco_validation.py)", "excitation_name": name,
            "hold": "zoh", "sample_rate_hz": RATE, "truth_identification": mujoco_truth(sim),
            "mismatch_study": {"kind": "mujoco", "name": name, "duration": duration}}
    return Recording(t, tau, phi=phi, pose=pose, geometry=geometry, meta=meta)


def recording_files(names=MUJOCO_EXCITATIONS) -> list[str]:
    """The files of the saved MuJoCo logs (data and sidecar), relative to ``recordings/``."""
    return [f"mujoco_{n}{ext}" for n in names for ext in (".npz", ".json")]


def mujoco_recordings(setting, save=None, reuse=None, names=MUJOCO_EXCITATIONS, progress=True, noise_free=False):
    """The noisy MuJoCo logs, simulated or loaded.

    Args:
        setting: the :class:`Setting` (its ``mujoco_duration``).
        save: ``file name -> path`` to write a simulated log to (e.g. a staged
            output), or ``None`` not to save it.
        reuse: a folder of an earlier run's logs (``recordings/``) to load instead.
        names: the excitations (:data:`MUJOCO_EXCITATIONS`).
        progress: report each simulation on stderr.
        noise_free: no sensor noise (the clean simulation).

    Returns:
        dict name -> :class:`mecjax.recording.Recording`.
    """
    from mecjax import recording as rec_io
    from mecjax.sensors import SensorNoise, apply_noise

    out = {}
    for i, name in enumerate(names):
        fname = f"mujoco_{name}.npz"
        if reuse is not None:
            path = Path(reuse) / fname
            if not path.exists():
                raise FileNotFoundError(f"--recordings: {str(path)!r} does not exist")
            rec = rec_io.load(path)
            got = (rec.meta or {}).get("mismatch_study", {}).get("duration")
            if got != setting.mujoco_duration:
                raise ValueError(f"--recordings: {str(path)!r} is {got} s long; this run needs {setting.mujoco_duration} s")
            clean = (rec.meta or {}).get("noise") is None
            if clean != noise_free:
                raise ValueError(f"--recordings: {str(path)!r} is {'noise-free' if clean else 'noisy'}; this run "
                                 f"needs {'noise-free' if noise_free else 'noisy'} logs")
            out[name] = rec
            continue
        mv = _load_module("mujoco_validation")
        import mecjax

        t0 = time.perf_counter()
        sim = mv.Sim(mecjax.RobotParams.paper())
        clean = mujoco_log(sim, name, setting.mujoco_duration)
        # the noise seed is the excitation's, so that a run with --only makes the full run's logs
        rec = clean if noise_free else apply_noise(clean, SensorNoise.realistic(),
                                                             1000 + (MUJOCO_EXCITATIONS + MUJOCO_OPTIONAL).index(name))
        if progress:
            print(f"[mismatch] MuJoCo {name}: {setting.mujoco_duration:g} s simulated in {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr, flush=True)
        if save is not None:
            rec_io.save(rec, save(fname))  # its sidecar goes beside it, as the other named file
        out[name] = rec
    return out


def windows(rec, lengths):
    """``(length, start_s, window)`` for consecutive, non-overlapping windows of each length."""
    out = []
    for T in lengths:
        n = int(round(T * RATE))
        for k in range(rec.n // n):
            out.append((T, k * T, rec.slice(k * n, (k + 1) * n)))
    return out


# ----------------------------------------------------------------------------
# Data: the rigid model plus one effect


def synthetic_recording(family, duration, seed, noise_free=False):
    """The noisy recording of one synthetic family and its truth.

    Args:
        family: one of :data:`FAMILIES` (see :data:`FAMILY_TEXT`).
        duration: length [s] of the bundled multisine (``default_excitation(duration)``).
        seed: the sensor noise's seed (``int``).
        noise_free: no sensor noise.

    Returns:
        ``(recording, truth)``: a :class:`mecjax.recording.Recording` (``t, tau, phi`` at
        :data:`RATE`, zero-order hold, realistic sensors) and ``{m_pc [kg], I_pc [kg m^2],
        I_k [kg m^2], f [m]}``.
    """
    import jax.numpy as jnp
    import scipy.signal

    import mecjax
    from mecjax.excitation import default_excitation
    from mecjax.recording import Recording
    from mecjax.sensors import SensorNoise, apply_noise
    from mecjax.simulation import simulate_recording

    md = _load_module("mismatch_dynamics")
    p = mecjax.RobotParams.paper()
    exc = default_excitation(duration)
    n = int(round(duration * RATE))
    t = np.arange(n) / RATE
    tau = np.asarray(exc.torque_samples(p, jnp.asarray(t), model="rigid"))
    state0 = exc.initial_state(p)
    truth = {"m_pc": float(p.m_pc), "I_pc": float(p.I_pc), "I_k": float(p.I_k), "f": float(p.f)}
    geometry = {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}
    meta = {"source": f"mismatch study: rigid model + {family}", "hold": "zoh", "sample_rate_hz": RATE,
            "mismatch_study": {"kind": "synthetic", "name": family, "duration": duration}}
    rng = np.random.default_rng(10_000 + FAMILIES.index(family))
    if family in ("none", "correlated_noise"):
        clean = simulate_recording(p, tau, 1 / RATE, model="rigid", state0=state0, record=("phi",), meta=meta)
    elif family == "delay":
        d = int(round(DELAY_S * RATE))
        acting = np.concatenate([np.repeat(tau[:1], d, axis=0), tau[:-d]])
        sim = simulate_recording(p, acting, 1 / RATE, model="rigid", state0=state0, record=("phi",), meta=meta)
        clean = sim.replace(tau=tau)  # the log holds the commanded torques
    else:
        effects = {
            "viscous": md.Effects(viscous=VISCOUS_B),
            "lateral_gain": md.Effects(lateral_gain=LATERAL_GAIN),
            "ripple": md.Effects(ripple=float(p.N) * RIPPLE_LEVER, n_rollers=RIPPLE_ROLLERS,
                                 ripple_phase=tuple(rng.uniform(0, 2 * math.pi, 4))),
            "friction_per_wheel": md.Effects(friction_scale=FRICTION_SCALE),
            "com_offset": md.Effects(com_offset=COM_OFFSET),
        }[family]
        phi, _, pose = md.simulate(p, tau, 1 / RATE, effects, phi0=np.asarray(state0.phi), with_pose=True)
        # the pose (motion capture) only where the family needs it: for --lateral-gain auto (fit_one reads phi)
        clean = Recording(t, tau, phi=phi, pose=pose if family == "lateral_gain" else None, geometry=geometry,
                          meta=meta)
        if family == "friction_per_wheel":
            truth["f"] = float(p.f) * float(np.mean(FRICTION_SCALE))
    # tau and phi only, no roller count: the simulation's lateral_gain (1, or the delay family's) is not the log's
    clean = clean.replace(geometry=geometry)
    if family == "correlated_noise":
        rec = apply_noise(clean, SensorNoise(encoder_counts=4096), seed)
        sd = SensorNoise.realistic().torque_sd_for(clean.tau)
        a = math.exp(-1.0 / (NOISE_TAU_C * RATE))
        w = np.random.default_rng([seed, 7]).normal(0.0, sd * math.sqrt(1 - a * a), (n, 4))
        w[0] = np.random.default_rng([seed, 8]).normal(0.0, sd, 4)  # stationary start
        e = scipy.signal.lfilter([1.0], [1.0, -a], w, axis=0)  # e_k = a e_k-1 + w_k
        m = dict(rec.meta)
        m["noise"] = dict(m["noise"], torque_sd_rel=0.02, torque_sd_total=sd, torque_noise_time_constant_s=NOISE_TAU_C)
        rec = rec.replace(tau=rec.tau + e, meta=m)
    elif noise_free:
        rec = clean
    else:
        rec = apply_noise(clean, SensorNoise.realistic(), seed)
    return rec, truth


# ----------------------------------------------------------------------------
# Fits


def lateral_gain_for(rec, choice):
    """The recording the fits see, and the lateral gain they assume.

    Args:
        rec: the recording (``phi``, perhaps ``pose``).
        choice: ``None`` (the recording's geometry: its ``lateral_gain``, else its ``n_rollers``' formula,
            else 1), a number, or ``"auto"`` (measured by :func:`identification.kinematic_gain.estimate`
            where the recording has a pose and determines it; else as ``None``).

    Returns:
        ``(recording, info)``: the recording without its pose (the fits read ``phi`` and ``tau``, as
        without a pose) and with ``geometry["lateral_gain"]`` when ``choice`` set one; ``info``
        ``{value, source, measured}`` (``measured``: the estimate's value and interval, or ``None``).
    """
    from identification import kinematic_gain
    from mecjax.recording import lateral_gain_of

    est = kinematic_gain.estimate(rec) if rec.pose is not None else None
    measured = None if est is None else {"value": est["value"], "interval": est["interval"],
                                          "determined": est["determined"]}
    value, source = lateral_gain_of(rec.geometry)
    if choice == "auto" and est is not None and est["determined"]:
        value, source = est["value"], "measured"
    elif choice not in (None, "auto"):
        value, source = float(choice), "given"
    # a gain nothing gave stays unsaid (the estimators then include its uncertainty: identification.assumed_constants)
    geometry = dict(rec.geometry) if source.startswith("default") else {**rec.geometry, "lateral_gain": value}
    fit_rec = rec.replace(pose=None, geometry=geometry) if rec.pose is not None else rec.replace(geometry=geometry)
    return fit_rec, {"value": value, "source": source, "measured": measured}


def fit_one(estimator, rec, truth, friction="rolling", com_offset=False):
    """One fit at default settings (but for the friction law), rigid model.

    Args:
        estimator: ``"ls"`` (``fit_least_squares``) or ``"oe"`` (``fit_output_error``).
        rec: the recording (its geometry's lateral gain is the fits': :func:`lateral_gain_for`).
        truth: ``{m_pc, I_pc, I_k, f}`` (SI).
        com_offset: least squares also fits the centre-of-mass offset (``com_offset=True``; output
            error refuses it: its rows then hold the refusal as their error); the row's ``com`` then has
            ``c_x, c_y`` [m] with ``truth`` (``truth["c_x"]``, ``truth["c_y"]``), ``value``, ``stderr``,
            ``ci95``, ``identifiable``, ``covered``.
        friction: the fits' friction law (:data:`mecjax.friction.FRICTION_FAMILIES`; default
            ``"rolling"``, the estimators' default). With ``"coulomb"`` or ``"coulomb-viscous"`` the
            estimators report ``f`` as the equivalent rolling coefficient ``mean(tau_c) / N``, which is
            the truth's ``f`` of every family (the mean of the per-wheel ones, and the loads of
            ``com_offset`` sum to ``m g``).

    Returns:
        A JSON-ready dict: ``params[k]`` with ``truth, value, stderr, ci95, identifiable,
        rel_error, covered, half_width_rel, statistical_only`` (``None`` for non-finite numbers; the last: the
        interval without an assumed lateral gain's part, ``covered``, ``half_width_rel``, ``gain_variance_share``,
        or ``None`` when nothing was assumed), ``warned``,
        ``warnings``, ``error`` (a raised exception's text, else ``None``), ``seconds``,
        ``variance_factor``, ``iterations``, ``python_warnings``, ``friction`` (the law) and
        ``friction_coefficients`` (``{name: {value, stderr}}`` of ``tau_c_1..4`` [N m] and ``b_1..4``
        [N m s/rad], or the shared ``tau_c``, ``b``; empty with ``"rolling"``).
    """
    from identification import fit_least_squares, fit_output_error, regressor

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if estimator == "ls":
                est = fit_least_squares(rec, model="rigid", friction=friction, com_offset=com_offset)
            else:
                est = fit_output_error(rec, model="rigid", friction=friction, com_offset=com_offset)
            error = None
        except Exception as exc:  # a failure is a result of the study, not a crash of it
            est, error = None, f"{type(exc).__name__}: {exc}"
    row = {"estimator": estimator, "friction": friction, "com_offset": bool(com_offset),
           "seconds": time.perf_counter() - t0, "error": error,
           "python_warnings": [str(w.message) for w in caught]}
    if est is None:
        row.update(warned=True, warnings=[error], params={})
        return row
    params = {}
    assumed = (est.extra.get("assumed_constants") or {}).get("lateral_gain")
    for k in PARAMS:
        pe = est.parameters[k]
        v, lo, hi = float(pe.value), float(pe.ci95[0]), float(pe.ci95[1])
        tr = float(truth[k])
        stat = None
        if assumed is not None and np.isfinite(hi - lo) and pe.stderr > 0:  # the interval without the assumed gain
            half = 0.5 * (hi - lo) * assumed["stderr_statistical"][k] / float(pe.stderr)
            stat = {"covered": bool(v - half <= tr <= v + half), "half_width_rel": half / abs(tr),
                    "gain_variance_share": assumed["variance_share"][k]}
        params[k] = {
            "truth": tr, "value": v if np.isfinite(v) else None, "stderr": float(pe.stderr) if np.isfinite(pe.stderr) else None,
            "ci95": [lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None],
            "identifiable": bool(pe.identifiable),
            "rel_error": (v / tr - 1.0) if np.isfinite(v) else None,
            "covered": bool(lo <= tr <= hi),  # False for a nan interval
            "half_width_rel": (0.5 * (hi - lo) / abs(tr)) if np.isfinite(hi - lo) else None,
            "statistical_only": stat,  # the same without the assumed gain's part (None: nothing assumed)
        }
    from identification.assumed_constants import NOTE_PREFIX

    # warned: a warning about the fit (model error, conditioning, bounds); the note of an assumed constant is not one
    warned = any(not w.startswith(NOTE_PREFIX) for w in est.warnings)
    row.update(warned=warned, warnings=list(est.warnings), params=params,
               variance_factor=_num(est.extra.get("variance_factor")), iterations=est.extra.get("iterations"),
               noise_sd_estimate=_num(est.fit.get("noise_sd_estimate")),
               # the friction family's coefficients (none with "rolling"): tau_c [N m], b [N m s/rad], shared or per wheel
               friction_coefficients={k: {"value": _num(est.parameters[k].value),
                                          "stderr": _num(est.parameters[k].stderr)}
                                      for k in regressor.friction_names(friction) if k in est.parameters})
    if com_offset:
        row["com"] = {}
        for k in ("c_x", "c_y"):
            pe, tr = est.parameters[k], truth.get(k)
            lo, hi = float(pe.ci95[0]), float(pe.ci95[1])
            row["com"][k] = {"truth": tr, "value": _num(pe.value), "stderr": _num(pe.stderr), "ci95": [_num(lo), _num(hi)],
                             "identifiable": bool(pe.identifiable),
                             "covered": None if tr is None else bool(lo <= tr <= hi)}
    return row


def _num(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def run(setting, save=None, estimators=ESTIMATORS, reuse=None, only=None, progress=True, lateral_gain=None,
        noise_free=False, friction="rolling", com_offset=False):
    """All fits of the study.

    Args:
        setting: the :class:`Setting`.
        save, reuse: as in :func:`mujoco_recordings`.
        estimators: some of :data:`ESTIMATORS`.
        only: names of :data:`MUJOCO_EXCITATIONS` and :data:`FAMILIES` to run (``None``: all).
        progress: one line per fit on stderr.
        lateral_gain: the fits' lateral gain, :func:`lateral_gain_for`'s ``choice``.
        noise_free: logs without sensor noise.
        friction: the fits' friction law (:func:`fit_one`).
        com_offset: least squares also fits the centre-of-mass offset (:func:`fit_one`).

    Returns:
        The list of :func:`fit_one` rows (one per window and estimator) with ``source, case,
        window_s, start_s, seed`` added.
    """
    rows = []
    mj_names = [n for n in MUJOCO_EXCITATIONS if only is None or n in only] + [
        n for n in MUJOCO_OPTIONAL if only is not None and n in only]
    fam_names = [n for n in FAMILIES if only is None or n in only]

    def log(row, case):
        if progress:
            errs = " ".join(f"{k} {100 * row['params'][k]['rel_error']:+.2f}%" if row["params"].get(k, {}).get("rel_error")
                            is not None else f"{k} n/a" for k in PARAMS)
            cov = sum(bool(row["params"].get(k, {}).get("covered")) for k in PARAMS)
            com = "".join(f" {k} {100 * c['value']:.2f} cm" + ("" if c["covered"] else "!")
                          for k, c in (row.get("com") or {}).items() if c["value"] is not None)
            print(f"[mismatch] {case} {row['estimator']}: {errs}{com} cover {cov}/4 warned {row['warned']} "
                  f"{row['seconds']:.1f} s", file=sys.stderr, flush=True)

    if mj_names:
        recs = mujoco_recordings(setting, save, reuse, mj_names, progress, noise_free)
        for name in mj_names:
            truth = recs[name].meta["truth_identification"]
            for T, start, win in windows(recs[name], setting.windows):
                win, gain = lateral_gain_for(win, lateral_gain)
                for est in estimators:
                    row = fit_one(est, win, truth, friction, com_offset)
                    row.update(source="mujoco", case=name, window_s=T, start_s=start, seed=None, lateral_gain=gain)
                    rows.append(row)
                    log(row, f"mujoco/{name} {T:g}s@{start:g}")
    for fam in fam_names:
        for seed in range(setting.seeds):
            rec, truth = synthetic_recording(fam, setting.synthetic_duration, seed, noise_free)
            rec, gain = lateral_gain_for(rec, lateral_gain)
            if com_offset:  # the centre of mass's offset from S [m]: the com_offset family's, else at S
                truth = dict(truth, **dict(zip(("c_x", "c_y"), COM_OFFSET if fam == "com_offset" else (0.0, 0.0))))
            for est in estimators:
                row = fit_one(est, rec, truth, friction, com_offset)
                row.update(source="synthetic", case=fam, window_s=setting.synthetic_duration, start_s=0.0, seed=seed,
                           lateral_gain=gain)
                rows.append(row)
                log(row, f"rigid+{fam} seed {seed}")
    return rows


# ----------------------------------------------------------------------------
# Summary, table, figures


def impossible(row) -> bool:
    """Whether a fit returned a physically impossible value (``m_pc, I_pc <= 0`` or ``I_k, f < 0``)."""
    v = {k: row["params"].get(k, {}).get("value") for k in PARAMS}
    return any(v[k] is not None and v[k] <= 0 for k in ("m_pc", "I_pc")) or any(
        v[k] is not None and v[k] < 0 for k in ("I_k", "f"))


def summarise(rows):
    """One dict per (source, case, window, estimator), in the order of first appearance."""
    groups = {}
    for r in rows:
        groups.setdefault((r["source"], r["case"], r["window_s"], r["estimator"]), []).append(r)
    out = []
    for (source, case, T, est), rs in groups.items():
        s = {"source": source, "case": case, "window_s": T, "estimator": est, "windows": len(rs),
             "warned": sum(bool(r["warned"]) for r in rs), "failed": sum(r["error"] is not None for r in rs),
             "impossible": sum(impossible(r) for r in rs),
             "median_variance_factor": _median([r.get("variance_factor") for r in rs])}
        for k in PARAMS:
            ps = [r["params"].get(k, {}) for r in rs]
            errs = [p.get("rel_error") for p in ps]
            finite = [e for e in errs if e is not None]
            s[k] = {
                "median_rel_error": _median(errs),
                "max_abs_rel_error": max((abs(e) for e in finite), default=None),
                "covered": sum(bool(p.get("covered")) for p in ps),
                "identifiable": sum(bool(p.get("identifiable")) for p in ps),
                "median_half_width_rel": _median([p.get("half_width_rel") for p in ps]),
            }
        s["covered"] = sum(s[k]["covered"] for k in PARAMS)
        out.append(s)
    return out


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def _pct(x, digits=2, sign=True):
    if x is None:
        return "n/a"
    if abs(x) >= 100:  # 10 000 % and more: powers of ten
        return f"{100 * x:+.1e}" if sign else f"{100 * x:.1e}"
    return f"{100 * x:+.{digits}f}" if sign else f"{100 * x:.{digits}f}"


def totals(summary):
    """Coverage of the truth over (parameter, window) pairs: per source and estimator."""
    out = {}
    for s in summary:
        key = f"{s['source']}/{s['estimator']}"
        t = out.setdefault(key, {"pairs": 0, "covered": 0, "warned": 0, "windows": 0, "impossible": 0})
        t["impossible"] += s["impossible"]
        t["pairs"] += 4 * s["windows"]
        t["covered"] += s["covered"]
        t["warned"] += s["warned"]
        t["windows"] += s["windows"]
    return out


def markdown(summary, info) -> str:
    name = lambda s: f"MuJoCo {s['case']}" if s["source"] == "mujoco" else f"rigid + {s['case']}"
    lines = [
        f"Generated by `experiments/mismatch_study.py` ({info['mode']} run, {info['date']}, commit `{info['commit']}`, "
        f"{info['runtime_s'] / 60:.1f} min{_friction_note(info)}). Errors: median relative error over the windows [%] and, in brackets, the "
        "largest absolute one; `n/a`: no value (not identifiable). Coverage: windows whose 95 % interval contains the "
        "truth. Half-width: median over the windows of the 95 % interval's half-width relative to the truth [%]. "
        "`warned`: windows with a non-empty `Estimate.warnings` (a fit that raised counts as warned and failed); "
        "`impossible`: windows with m_pc or I_pc <= 0, or I_k or f < 0; `VF`: median variance factor (output "
        "error: its weighted residuals; least squares: its residuals against the sensors' noise, "
        "identification.ls_adequacy).",
        "",
        "| data | T [s] | windows | est | m_pc | I_pc | I_k | f | covered m_pc / I_pc / I_k / f | half-width m_pc / I_pc / I_k / f [%] | warned | impossible | VF |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        err = [f"{_pct(s[k]['median_rel_error'])} ({_pct(s[k]['max_abs_rel_error'], sign=False)})" for k in PARAMS]
        cov = " / ".join(f"{s[k]['covered']}" for k in PARAMS) + f" of {s['windows']}"
        hw = " / ".join(_pct(s[k]["median_half_width_rel"], 2, sign=False) for k in PARAMS)
        vf = "" if s["median_variance_factor"] is None else f"{s['median_variance_factor']:.3g}"
        warned = f"{s['warned']}/{s['windows']}" + (f" ({s['failed']} failed)" if s["failed"] else "")
        lines.append(f"| {name(s)} | {s['window_s']:g} | {s['windows']} | {s['estimator']} | " + " | ".join(err)
                     + f" | {cov} | {hw} | {warned} | {s['impossible']} | {vf} |")
    lines += ["", "Coverage over all (parameter, window) pairs:", ""]
    for key, t in totals(summary).items():
        lines.append(f"- {key}: {t['covered']}/{t['pairs']} ({100 * t['covered'] / max(t['pairs'], 1):.0f} %), "
                     f"warned in {t['warned']}/{t['windows']} windows, a physically impossible value in {t['impossible']}")
    return "\n".join(lines) + "\n"


def _friction_note(info) -> str:
    law = info.get("friction", "rolling")
    note = "" if law == "rolling" else f", fits with `friction={law!r}`"
    return note + (", least squares with `com_offset=True`" if info.get("com_offset") else "")


def comparison(summary, baseline_summary) -> str:
    """A markdown table of the change against an earlier run's summary: per case and
    estimator, coverage (of 4 x windows pairs), median |relative error| over the four
    parameters, warned windows and impossible values, ``old -> new``."""
    key = lambda s: (s["source"], s["case"], s["window_s"], s["estimator"])
    old = {key(s): s for s in baseline_summary}
    name = lambda s: f"MuJoCo {s['case']}" if s["source"] == "mujoco" else f"rigid + {s['case']}"

    def med_err(s):
        e = [abs(s[k]["median_rel_error"]) for k in PARAMS if s[k]["median_rel_error"] is not None]
        return _pct(float(np.median(e)), sign=False) if e else "n/a"

    lines = ["| data | T [s] | est | covered (old -> new) | median abs error [%] (old -> new) | warned (old -> new) | impossible (old -> new) |",
             "|---|---|---|---|---|---|---|"]
    for s in summary:
        o = old.get(key(s))
        if o is None:
            continue
        lines.append(f"| {name(s)} | {s['window_s']:g} | {s['estimator']} | {o['covered']}/{4 * o['windows']} -> "
                     f"{s['covered']}/{4 * s['windows']} | {med_err(o)} -> {med_err(s)} | {o['warned']} -> {s['warned']} | "
                     f"{o.get('impossible', 'n/a')} -> {s['impossible']} |")
    return "\n".join(lines) + "\n"


def plot(rows, summary, out_dir, outs=None):
    from mecjax import plotting

    cases = []
    for s in summary:
        key = (s["source"], s["case"], s["window_s"])
        if key not in cases:
            cases.append(key)
    label = lambda c: (f"MuJoCo {c[1]} {c[2]:g}s" if c[0] == "mujoco" else f"rigid+{c[1]}")
    files = []
    fig, axes = plotting.new_figure(1, 4, figsize=(16, 0.32 * len(cases) + 2), sharex=False)
    colours = {"ls": "tab:blue", "oe": "tab:orange"}
    for ax, k in zip(axes, PARAMS):
        for i, c in enumerate(cases):
            for j, est in enumerate(ESTIMATORS):
                for r in rows:
                    if (r["source"], r["case"], r["window_s"], r["estimator"]) != (*c, est):
                        continue
                    p = r["params"].get(k, {})
                    if p.get("rel_error") is None:
                        continue
                    y = i + (j - 0.5) * 0.3
                    lo, hi = p["ci95"]
                    tr = p["truth"]
                    if lo is not None and hi is not None:
                        ax.plot([100 * (lo / tr - 1), 100 * (hi / tr - 1)], [y, y], color=colours[est], lw=0.8, alpha=0.6)
                    ax.plot(100 * p["rel_error"], y, "o", ms=3, color=colours[est], mfc="none" if not p["covered"] else colours[est])
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_yticks(range(len(cases)))
        ax.set_yticklabels([label(c) for c in cases] if k == PARAMS[0] else [""] * len(cases), fontsize="x-small")
        ax.set_xlabel(f"{k}: relative error [%] (95 % interval)")
        ax.set_xlim(-25, 25)
        ax.grid(True, alpha=0.3)
    axes[0].plot([], [], "o", color=colours["ls"], label="ls")
    axes[0].plot([], [], "o", color=colours["oe"], label="oe")
    axes[0].legend(fontsize="x-small", loc="lower left")
    where = lambda name: Path(out_dir) / name if outs is None else outs.path(Path(out_dir) / name)
    files.append(plotting.save(fig, where(OUTPUTS[2])))

    fig, axes = plotting.new_figure(1, 1, figsize=(10, 0.3 * len(cases) + 2))
    ax = axes[0]
    for j, est in enumerate(ESTIMATORS):
        vals = []
        for c in cases:
            s = next((s for s in summary if (s["source"], s["case"], s["window_s"], s["estimator"]) == (*c, est)), None)
            vals.append(np.nan if s is None else 100 * s["covered"] / (4 * s["windows"]))
        ax.barh(np.arange(len(cases)) + (j - 0.5) * 0.4, vals, height=0.4, color=colours[est], label=est)
    ax.axvline(80, color="k", ls="--", lw=0.8, label="80 %")
    ax.axvline(95, color="k", ls=":", lw=0.8, label="95 %")
    ax.set_yticks(range(len(cases)))
    ax.set_yticklabels([label(c) for c in cases], fontsize="x-small")
    ax.set_xlabel("coverage of the truth by the 95 % intervals [% of (parameter, window) pairs]")
    ax.set_xlim(0, 100)
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    files.append(plotting.save(fig, where(OUTPUTS[3])))
    return files


def _commit():
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:
        return "unknown"


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # before any array is made
    parser = argparse.ArgumentParser(prog="mismatch_study.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--quick", action="store_true", help="a tiny subset: 2 s logs, one seed (for the tests)")
    parser.add_argument("--overwrite", action="store_true", help="replace this study's own outputs in --out")
    parser.add_argument("--recordings", default=None, help="reuse the MuJoCo logs in this folder (an earlier run's recordings/)")
    parser.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=ESTIMATORS)
    parser.add_argument("--windows", nargs="+", type=float, default=None,
                        help="window lengths [s] cut from the MuJoCo logs (default 30 10; quick: 2)")
    parser.add_argument("--seeds", type=int, default=None, help="noise seeds per synthetic family (default 4; quick: 1)")
    parser.add_argument("--baseline", default=None,
                        help="an earlier run's mismatch_study.json: add a table of the changes against it")
    parser.add_argument("--render-only", action="store_true",
                        help="rewrite the table and figures from --out's mismatch_study.json (with --overwrite to replace them)")
    parser.add_argument("--only", nargs="+", default=None, choices=MUJOCO_EXCITATIONS + MUJOCO_OPTIONAL + FAMILIES,
                        help="run only these MuJoCo excitations / synthetic families")
    parser.add_argument("--lateral-gain", default=None, metavar="auto|VALUE",
                        help="the fits' lateral kinematic gain g_y: a number (1: the ideal wheel), or auto: measured "
                             "from each log's wheel and platform motion where it determines it (default: each log's "
                             "geometry: the MuJoCo logs' n_rollers, else 1)")
    parser.add_argument("--noise-free", action="store_true", help="logs without sensor noise")
    parser.add_argument("--friction", default="rolling", choices=("rolling", "coulomb", "coulomb-viscous"),
                        help="the fits' friction law (default rolling, the estimators' default): coulomb models "
                             "per-wheel friction (the friction_per_wheel family, com_offset's shifted loads), "
                             "coulomb-viscous also the viscous family")
    parser.add_argument("--com-offset", action="store_true",
                        help="least squares also fits the centre of mass's offset from S (identify --com-offset; "
                             "output error refuses it)")
    args = parser.parse_args(argv)
    from mecjax.cli import exit_status
    from mecjax.outputs import Outputs, in_folder

    out = Path(args.out)
    try:
        if args.render_only:
            data = json.loads((out / OUTPUTS[0]).read_text())
            with Outputs(in_folder(out, OUTPUTS[1:]), overwrite=args.overwrite, inputs=[out / OUTPUTS[0]]) as outs:
                summary = summarise(data["fits"])
                text = markdown(summary, data["info"]) + _changes(summary, args.baseline)
                outs.path(out / OUTPUTS[1]).write_text(text)
                plot(data["fits"], summary, out, outs)
            print(text)
            return 0
        setting = Setting.quick() if args.quick else Setting()
        if args.windows is not None:
            if any(not (w > 0) or w > setting.mujoco_duration for w in args.windows):
                raise ValueError(f"--windows must be in (0, {setting.mujoco_duration:g}] s, got {args.windows}")
            setting = dataclasses.replace(setting, windows=tuple(args.windows))
        if args.seeds is not None:
            if args.seeds < 1:
                raise ValueError(f"--seeds must be a positive integer, got {args.seeds}")
            setting = dataclasses.replace(setting, seeds=args.seeds)
        if args.baseline is not None and not Path(args.baseline).is_file():
            raise FileNotFoundError(f"--baseline {args.baseline!r} is not a file")
        if args.recordings is not None and not Path(args.recordings).is_dir():
            raise FileNotFoundError(f"--recordings {args.recordings!r} is not a folder")
        mj_names = [n for n in MUJOCO_EXCITATIONS if args.only is None or n in args.only] + [
            n for n in MUJOCO_OPTIONAL if args.only is not None and n in args.only]
        if mj_names and importlib.util.find_spec("mujoco") is None and args.recordings is None:
            raise ValueError("mujoco is not installed (pip install 'mecjax[validation]'); "
                             f"use --only with some of {FAMILIES}, or --recordings")
        targets = in_folder(out, OUTPUTS)
        inputs = [args.baseline]
        if args.recordings is None:
            targets += in_folder(out / RECORDINGS, recording_files(mj_names))
        else:
            inputs += in_folder(args.recordings, recording_files(mj_names))
        with Outputs(targets, overwrite=args.overwrite, inputs=inputs) as outs:
            save = None if args.recordings is not None else (lambda name: outs.path(out / RECORDINGS / name))
            t0 = time.perf_counter()
            gain = args.lateral_gain
            if gain is not None and gain != "auto":
                gain = float(gain)
                if not 0.5 <= gain <= 1.5:
                    raise ValueError(f"--lateral-gain must be 'auto' or a number in [0.5, 1.5], got {gain}")
            rows = run(setting, save, tuple(args.estimators), args.recordings, args.only, lateral_gain=gain,
                       noise_free=args.noise_free, friction=args.friction, com_offset=args.com_offset)
            runtime = time.perf_counter() - t0
            summary = summarise(rows)
            info = {"mode": "quick" if args.quick else "full", "date": datetime.date.today().isoformat(),
                    "commit": _commit(), "runtime_s": runtime, "setting": dataclasses.asdict(setting),
                    "families": FAMILY_TEXT, "mujoco_excitations": MUJOCO_TEXT,
                    "lateral_gain": args.lateral_gain or "geometry", "noise_free": args.noise_free, "friction": args.friction,
                    "com_offset": args.com_offset, "recordings": args.recordings or str(out / RECORDINGS)}
            text = markdown(summary, info) + _changes(summary, args.baseline)
            outs.path(out / OUTPUTS[1]).write_text(text)
            plot(rows, summary, out, outs)
            with open(outs.path(out / OUTPUTS[0]), "w") as fh:
                json.dump({"info": info, "summary": summary, "totals": totals(summary), "fits": rows}, fh, indent=1)
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return exit_status(exc)
    print(text)
    print(f"wrote {out} in {runtime:.0f} s")
    return 0


def _changes(summary, baseline) -> str:
    if not baseline:
        return ""
    old = summarise(json.loads(Path(baseline).read_text())["fits"])
    return f"\nChange against {baseline}:\n\n" + comparison(summary, old)


if __name__ == "__main__":
    sys.exit(main())
