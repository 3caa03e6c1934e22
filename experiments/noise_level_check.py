"""Output error's noise levels from the data (identification/noise_level.py), checked on the project's logs.

Part A, the estimator: on each kind of log the studies use, the level the data give per motion group
against the sensors' true level (the recording's ``meta["noise"]``, which the estimate does not read):

* the identification study's logs (rigid model, 1 kHz, 4096-count encoders, 2 % torque noise);
* the mismatch study's synthetic families (the same sensors) and, with the ``validation`` extra, its
  MuJoCo roller logs;
* the real-robot study's logs (``mecjax simulate``: 40 Hz with +-20 % jitter and 2 % stale rows, and
  1 kHz; odometry pose and twist with Gaussian noise);
* a torque-driven, jittered 40 Hz log with motion-capture pose only (one that output error fits).

Part B, the variance factor: output error at default settings with the motion groups' noise levels
taken out of ``meta`` (so they come from the data; the torque noise level stays), on the model's own
data (seeds of the identification study's setting; the 40 Hz pose log) and on each synthetic mismatch
family: the variance factor, whether the model-error warning fired, and, on the model's own data, the
largest difference from the fit with the sidecar's levels.

Usage::

    python experiments/noise_level_check.py            # about 5 min on 2 busy cores
    python experiments/noise_level_check.py --quick    # shorter logs, fewer seeds

Prints Markdown tables (quoted in docs/identification.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _without_motion_noise(rec):
    """``rec`` with the motion groups' noise levels removed from ``meta["noise"]`` (the torque's kept)."""
    noise = dict((rec.meta or {}).get("noise") or {})
    for key in ("encoder_counts", "phi_sd", "speed_sd", "pose_sd", "twist_sd", "yaw_rate_sd"):
        noise.pop(key, None)
    return rec.replace(meta={**rec.meta, "noise": noise})


def _true_levels(rec) -> dict:
    """The sensors' sd per motion group from ``meta["noise"]`` (``None`` where exact)."""
    noise = (rec.meta or {}).get("noise") or {}
    out = {}
    if noise.get("encoder_counts"):
        out["phi"] = np.full(4, 2 * math.pi / noise["encoder_counts"] / math.sqrt(12))
    for group, key, n in (("phi_dot", "speed_sd", 4), ("pose", "pose_sd", 3), ("twist", "twist_sd", 3),
                          ("yaw_rate", "yaw_rate_sd", 1)):
        v = np.broadcast_to(np.asarray(noise.get(key, 0.0), float), (n,))
        if np.any(v > 0):
            out[group] = v
    return out


def level_rows(name, rec) -> list[str]:
    """One table row per motion group of ``rec``: data level / true level per channel, how it was found."""
    from identification.noise_level import recording_noise

    truth = _true_levels(rec)
    rows = []
    for group, level in recording_noise(rec).items():
        if group not in truth:
            how = "; ".join(sorted(set(n.split(":")[0] for n in level.note if n))) or "found a level"
            rows.append(f"| {name} | `{group}` | exact (no noise) | {'refused: ' + how if not level.ok.any() else how} |")
            continue
        ratio = level.sd / truth[group]
        methods = sorted(set(m for m in level.method if m)) or ["refused"]
        rows.append(f"| {name} | `{group}` | " + ", ".join("n/a" if not math.isfinite(r) else f"{r:.3f}"
                                                         for r in ratio) + f" | {', '.join(methods)} |")
    return rows


def part_a(quick: bool) -> str:
    import mecjax
    from identification_study import simulate_clean
    from mecjax.sensors import SensorNoise, apply_noise

    import mismatch_study as ms

    lines = ["| log | group | data level / true level, per channel | how |", "|---|---|---|---|"]
    duration = 10.0 if quick else 30.0
    clean, _ = simulate_clean("rigid", duration, 1000.0)
    lines += level_rows(f"identification study, rigid, {duration:g} s", apply_noise(clean, SensorNoise.realistic(), 0))
    for fam in ms.FAMILIES[:3] if quick else ms.FAMILIES:
        rec, _ = ms.synthetic_recording(fam, 10.0, 0)
        lines += level_rows(f"mismatch `{fam}`, 10 s", rec)
    try:
        import mujoco  # noqa: F401

        mv = ms._load_module("mujoco_validation")
        sim = mv.Sim(mecjax.RobotParams.paper())
        for name in ("multisine",) if quick else ("multisine", "feedback"):
            clean = ms.mujoco_log(sim, name, 5.0 if quick else 10.0)
            lines += level_rows(f"MuJoCo `{name}`", apply_noise(clean, SensorNoise.realistic(), 1000))
    except ImportError:
        lines.append("| MuJoCo logs | | not run (needs the validation extra) | |")
    import real_robot_study as rs
    from mecjax.recording import load

    caps = rs.capabilities()
    with tempfile.TemporaryDirectory() as tmp:
        for variant in rs.VARIANTS:
            for seed in range(1 if quick else 3):
                path = Path(tmp) / f"{variant}-{seed}.npz"
                rc, err = rs.call(rs.simulate_args(variant, path, seed, 10.0 if quick else 30.0, caps))
                if rc:
                    lines.append(f"| real robot `{variant}` | | simulate failed: {err} | |")
                    continue
                lines += level_rows(f"real robot `{variant}`, seed {seed}", load(path))
    lines += level_rows("torque, 40 Hz +-20 % jitter, pose", jittered_pose_log(10.0, 0))
    return "\n".join(lines)


def jittered_pose_log(duration, seed, viscous=0.0):
    """The model's own log: bundled multisine torques held at 40 Hz sample times jittered by +-20 %,
    mocap pose with 1 mm / 1 mm / 2 mrad of noise, integrated on a 1 ms grid (times rounded to it);
    with ``viscous`` > 0 [N m s/rad] the robot's wheels also have that viscous friction (a mismatch)."""
    import jax.numpy as jnp

    import mecjax
    from mecjax.excitation import default_excitation
    from mecjax.recording import Recording
    from mecjax.sensors import SensorNoise, apply_noise
    from mecjax.simulation import simulate_recording

    from mecjax.losses import Losses

    p = mecjax.RobotParams.paper()
    exc = default_excitation(duration)
    robot = p.replace(losses=Losses(b=viscous)) if viscous else p
    rng = np.random.default_rng(seed)
    steps = np.round(25 * (1 + rng.uniform(-0.2, 0.2, int(duration * 40)))).astype(int)  # [ms]
    idx = np.concatenate([[0], np.cumsum(steps)])[:-1]
    t_fine = np.arange(idx[-1] + 1) * 1e-3
    t = t_fine[idx]
    tau_log = np.asarray(exc.torque_samples(p, jnp.asarray(t), model="rigid"))
    tau_fine = tau_log[np.searchsorted(idx, np.arange(idx[-1] + 1), side="right") - 1]
    fine = simulate_recording(robot, tau_fine, 1e-3, model="rigid", state0=exc.initial_state(p), record=("pose",))
    geometry = {k: float(getattr(p, k)) for k in ("R", "r", "s_x", "s_y", "g")}
    rec = Recording(t, tau_log, pose=np.asarray(fine.pose)[idx], geometry=geometry,
                    meta={"hold": "zoh", "truth": fine.meta.get("truth")})
    return apply_noise(rec, SensorNoise(pose_sd=(1e-3, 1e-3, 2e-3)), seed)


def _fit(rec):
    from identification import fit_output_error

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        est = fit_output_error(rec, model="rigid")
    return est, time.perf_counter() - t0


def _warned(est) -> bool:
    return any("variance factor" in w for w in est.warnings)


def _row(name, est, seconds, base=None) -> str:
    from identification.uncertainty import VARIANCE_FACTOR_WARN

    groups = ", ".join(f"{g} {v['variance_factor']:.3g}" for g, v in est.fit["groups"].items())
    sources = ", ".join(f"{g}: {v['source']}" for g, v in est.fit["noise"].items())
    diff = ""
    if base is not None:
        diff = f"{max(abs(est.parameters[k].value / base.parameters[k].value - 1) for k in ('m_pc', 'I_pc', 'I_k', 'f')):.1e}"
    return (f"| {name} | {sources} | {est.fit['variance_factor']:.3g} | {groups} | "
            f"{'yes' if _warned(est) else 'no'} | {diff} | {seconds:.1f} |"), est.fit["variance_factor"] > VARIANCE_FACTOR_WARN


def part_b(quick: bool, only=None) -> str:
    from identification_study import simulate_clean
    from mecjax.sensors import SensorNoise, apply_noise

    import mismatch_study as ms

    lines = ["| log | noise levels from | variance factor | per group | warned | largest change vs sidecar levels | fit [s] |",
             "|---|---|---|---|---|---|---|"]
    duration = 10.0
    clean, _ = simulate_clean("rigid", duration, 1000.0)
    for seed in range(2 if quick else 5) if only is None else ():
        rec = apply_noise(clean, SensorNoise.realistic(), seed)
        base, _ = _fit(rec)
        est, s = _fit(_without_motion_noise(rec))
        lines.append(_row(f"model's own, seed {seed} ({duration:g} s, 1 kHz, encoders)", est, s, base)[0])
    for b in (0.0, 3e-3):
        est, s = _fit(_without_motion_noise(jittered_pose_log(10.0, 1, viscous=b)))
        name = "model's own" if not b else f"viscous wheel friction {b:g} N m s/rad"
        lines.append(_row(f"{name}, 40 Hz +-20 % jitter, pose only", est, s)[0])
    for fam in (ms.FAMILIES[:3] if quick else ms.FAMILIES) if only is None else ():
        rec, _ = ms.synthetic_recording(fam, duration, 0)
        est, s = _fit(_without_motion_noise(rec))
        lines.append(_row(f"mismatch `{fam}` ({duration:g} s)", est, s)[0])
    return "\n".join(lines)


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", choices=("a", "b", "both"), default="both")
    ap.add_argument("--only-jittered", action="store_true", help="part B: the 40 Hz logs only")
    args = ap.parse_args(argv)
    if args.part in ("a", "both"):
        print("Part A: the data's noise levels against the sensors'\n")
        print(part_a(args.quick), "\n", flush=True)
    if args.part in ("b", "both"):
        print("Part B: output error with the data's noise levels\n")
        print(part_b(args.quick, only='jittered' if args.only_jittered else None), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
