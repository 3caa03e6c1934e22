"""Do least squares' low-speed rows remove the friction law's share of the bias on MuJoCo roller data?

MuJoCo's wheel joint friction (``frictionloss``) is Coulomb friction with a tiny regularisation: a
wheel that slows or reverses sticks, while the estimator's law (4.2), ``N f tanh(5 phi_dot)``, does not
(``identification/low_speed.py``). This script simulates 30 s logs of the project's MuJoCo roller model
(``experiments/mujoco_validation.py``, 12 and 24 rollers per wheel, the ``multisine`` and
``translate_turn`` excitations of ``experiments/mismatch_study.py``), noise-free and with
``SensorNoise.realistic()``, and fits them by least squares (rigid model, default settings otherwise)
with the low-speed rows kept (``low_speed=0``, the default), left out at 0.5 rad/s,
left out with a margin of 0.15 s (the 5 Hz filter's support holding 90 % of its impulse response,
:func:`identification.low_speed.filter_support`), and at 1 rad/s; and, with the rollers' lateral
kinematic gain known (the geometry's ``n_rollers``, :func:`mecjax.recording.lateral_gain_of`), kept and
left out at 0.5 rad/s. Its last rows refit the noise-free logs
with MuJoCo's friction torque (read from its constraint forces at every step) replaced in the logged
torques by the estimator's own law: what differs from the first rows is the friction law's share.

    python experiments/low_speed_on_roller_data.py [--duration 30] [--save DIR | --load DIR]

Prints a Markdown table for ``docs/identification_study.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SETTINGS = (("kept (default)", dict(low_speed=0.0), False), ("< 0.5 rad/s", dict(low_speed=0.5), False),
            ("< 0.5 rad/s, +-0.15 s", dict(low_speed=0.5, low_speed_margin=0.15), False),
            ("< 1 rad/s", dict(low_speed=1.0), False),
            ("kept, lateral gain", dict(low_speed=0.0), True), ("< 0.5 rad/s, lateral gain", dict(low_speed=0.5), True))
NAMES = ("m_pc", "I_pc", "I_k", "f")


def mujoco_log_with_friction(sim, name, duration, rate):
    """A clean MuJoCo log of ``mismatch_study``'s excitation ``name`` and the same with the friction as the estimator's.

    Returns:
        ``(recording, recording_eq)``: the logged torques ``tau`` (N, 4) [N m], and
        ``tau + tau_mj + N f tanh(5 phi_dot)`` with ``tau_mj`` MuJoCo's joint friction torque
        (negative against the motion) and ``phi_dot`` the wheel speeds, both averaged over the
        sample's steps.
    """
    import jax.numpy as jnp
    import mujoco

    import mismatch_study as ms
    from mecjax.recording import Recording

    p = sim.params
    steps = int(round(1.0 / (rate * sim.dt)))
    exc = ms._excitation(name, duration)
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    sim.reset()
    tau = np.asarray(exc.torque_samples(p, jnp.asarray(t), model="rigid"))
    phi, fric, law = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    m, d = sim.model, sim.data
    wheels = np.array(sim.v_wheel)
    Nf = np.array([m.dof_frictionloss[i] for i in wheels])
    for k in range(n):
        phi[k] = d.qpos[sim.q_wheel]
        d.ctrl[:] = tau[k]
        for _ in range(steps):
            law[k] += np.tanh(5.0 * d.qvel[wheels]) / steps
            mujoco.mj_step(m, d)
            nefc = d.nefc
            sel = d.efc_type[:nefc] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
            fr = np.zeros(m.nv)
            fr[d.efc_id[:nefc][sel]] = d.efc_force[:nefc][sel]
            fric[k] += fr[wheels] / steps
    geometry = {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}
    meta = {"source": "MuJoCo roller model (experiments/mujoco_validation.py)", "excitation_name": name,
            "hold": "zoh", "sample_rate_hz": rate, "truth_identification": ms.mujoco_truth(sim)}
    rec = Recording(t, tau, phi=phi, geometry=geometry, meta=meta)
    rec_eq = Recording(t, tau + fric + Nf * law, phi=phi, geometry=geometry, meta=dict(meta, friction="as the estimator's"))
    return rec, rec_eq


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="length of each log [s]")
    parser.add_argument("--save", default=None, help="write the logs into this folder")
    parser.add_argument("--load", default=None, help="fit the logs of an earlier --save instead of simulating")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(HERE))
    import mismatch_study as ms
    import mujoco_validation as mv

    import mecjax
    from identification import least_squares as ls
    from mecjax import recording as rec_io
    from mecjax.sensors import SensorNoise, apply_noise

    logs = {}
    for n_rollers in (12, 24):
        sim = None
        for i, name in enumerate(("multisine", "translate_turn")):
            files = {kind: f"mujoco{n_rollers}_{name}_{kind}.npz" for kind in ("clean", "eq")}
            if args.load:
                clean, eq = (rec_io.load(Path(args.load) / files[k]) for k in ("clean", "eq"))
            else:
                sim = sim or mv.Sim(mecjax.RobotParams.paper(), n_rollers=n_rollers)
                t0 = time.perf_counter()
                clean, eq = mujoco_log_with_friction(sim, name, args.duration, ms.RATE)
                print(f"MuJoCo {n_rollers} rollers, {name}: {args.duration:g} s in {time.perf_counter() - t0:.0f} s",
                      file=sys.stderr, flush=True)
                if args.save:
                    Path(args.save).mkdir(parents=True, exist_ok=True)
                    rec_io.save(clean, Path(args.save) / files["clean"])
                    rec_io.save(eq, Path(args.save) / files["eq"])
            noisy = apply_noise(clean, SensorNoise.realistic(), 1000 + i)
            logs[(n_rollers, name, "noise-free")] = clean
            logs[(n_rollers, name, "realistic noise")] = noisy
            logs[(n_rollers, name, "noise-free, friction as the estimator's")] = eq

    print("| rollers | excitation | data | low-speed rows | left out | m_pc [%] | I_pc [%] | I_k [%] | f [%] "
          "| covered |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (n_rollers, name, kind), rec in logs.items():
        truth = rec.meta["truth_identification"]
        for label, kw, gain in SETTINGS:
            est = ls.fit_least_squares(rec, model="rigid", geometry={"n_rollers": n_rollers} if gain else None, **kw)
            slow = est.fit["low_speed"]
            share = slow["rows_dropped"] / (slow["rows_dropped"] + slow["rows_kept"])
            errs = " | ".join(f"{100 * (est.parameters[k].value / truth[k] - 1):+.2f}" for k in NAMES)
            cov = sum(est.parameters[k].ci95[0] <= truth[k] <= est.parameters[k].ci95[1] for k in NAMES)
            print(f"| {n_rollers} | {name} | {kind} | {label} | {100 * share:.0f} % | {errs} | {cov}/4 |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
