"""The paper's model against the rigid-body model, turning while translating.

Usage::

    python experiments/turning_comparison.py --out results/turning [--overwrite]
        [--dt 0.01] [--duration 6] [--speed 0.5] [--yaw-rate 1.0]

Two manoeuvres, both with the paper's parameters and friction:

* ``turn``: the centre S drives a circle at body velocity
  ``[v, 0, beta_dot]`` (default 0.5 m/s, 1 rad/s) after a smooth start: both
  speeds follow ``sigmoid(c (t - t_r))``, so their ratio, the radius
  ``v / beta_dot``, is constant from the first instant and the set path is
  exactly a circle through the origin.
* ``straight``: the paper's Section 5 line (``alpha = pi/6``, ``beta = -pi/4``).

For each, the torques that drive the set path come from each model's inverse
dynamics; then

* closed loop: each model with its own torques (follows the set path; checks
  the pipeline);
* open loop: the same torques into both models, each way round (what happens
  when a plan made with one model runs on a robot that obeys the other).

Writes ``paths.png`` (the paths), ``torques.png`` (the torques each model
needs on the turn), ``straight_torques.png`` and ``summary.json`` (the
divergence: max/final position difference [m], heading difference [rad],
torque difference [N m]).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

FIGURES = ("paths.png", "torques.png", "straight_torques.png")
SUMMARY = "summary.json"
MODELS = ("paper", "rigid")


def circle_pose(radius, yaw_rate, c=5.0, t_r=1.0):
    """Set pose ``t -> [x, y, beta]`` of the turn: a circle of ``radius`` [m]
    through the origin (heading 0 there), with yaw rate ``yaw_rate sigmoid(c (t - t_r))``.

    ``beta(t) = yaw_rate / c [softplus(c (t - t_r)) - softplus(-c t_r)]``,
    ``x = radius sin(beta)``, ``y = radius (1 - cos(beta))``: the body
    velocity is ``[radius beta_dot, 0, beta_dot]``.
    """
    import jax
    import jax.numpy as jnp

    def pose(t):
        beta = yaw_rate / c * (jax.nn.softplus(c * (t - t_r)) - jax.nn.softplus(-c * t_r * jnp.ones_like(t)))
        return jnp.stack([radius * jnp.sin(beta), radius * (1.0 - jnp.cos(beta)), beta])

    return pose


def n_steps_for(duration, dt) -> int:
    """``duration / dt`` as an integer >= 2, or ``ValueError``."""
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    n = int(round(duration / dt))
    if n < 2 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
        raise ValueError(f"duration ({duration} s) must be a multiple (>= 2) of dt ({dt} s)")
    return n


def _check(dt, duration, yaw_rate, straight_duration):
    n_steps_for(duration, dt)
    n_steps_for(straight_duration, dt)
    if not (yaw_rate != 0 and math.isfinite(yaw_rate)):
        raise ValueError(f"yaw_rate must be a non-zero finite number [rad/s], got {yaw_rate}")


def _wrap(a):
    import numpy as np

    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def run_manoeuvre(params, pose_fn, duration, dt):
    """Torques of both models along ``pose_fn`` and the four rollouts.

    Torques are sampled at ``k dt`` and held linearly (``hold="linear"``).

    Returns:
        dict with ``t`` (n+1,), ``set_pose`` (n+1, 3), ``tau`` {model: (n+1, 4)},
        ``runs`` {(plant, torques_of): Trajectory}.
    """
    import jax
    import jax.numpy as jnp

    import mecjax
    from mecjax.trajectories import pose_derivatives, set_torques

    n = n_steps_for(duration, dt)
    t = jnp.arange(n + 1) * dt
    tau = {m: jax.jit(jax.vmap(set_torques(params, pose_fn, model=m)))(t) for m in MODELS}
    pose0, pose_dot0, _ = pose_derivatives(pose_fn, t[0])
    s0 = mecjax.State.from_world(params, pose0, pose_dot0)
    runs = {
        (plant, src): mecjax.rollout(params, s0, tau[src], dt, model=plant, hold="linear")
        for plant in MODELS
        for src in MODELS
    }
    return dict(t=t, set_pose=jax.vmap(pose_fn)(t), tau=tau, runs=runs)


def _divergence(a, b):
    """Position and heading differences between two pose histories (n, 3)."""
    import numpy as np

    d = np.linalg.norm(np.asarray(a[:, :2]) - np.asarray(b[:, :2]), axis=1)
    h = np.abs(_wrap(np.asarray(a[:, 2]) - np.asarray(b[:, 2])))
    return dict(
        max_position_difference_m=float(d.max()),
        final_position_difference_m=float(d[-1]),
        max_heading_difference_rad=float(h.max()),
        final_heading_difference_rad=float(h[-1]),
    )


def summarize(result) -> dict:
    """The JSON summary of one manoeuvre (see the module docstring)."""
    import numpy as np

    runs, set_pose = result["runs"], result["set_pose"]
    dtau = np.asarray(result["tau"]["rigid"] - result["tau"]["paper"])
    out = dict(
        torque_difference_max_Nm=float(np.abs(dtau).max()),
        torque_difference_rms_Nm=float(np.sqrt(np.mean(dtau**2))),
        torque_peak_Nm={m: float(np.abs(np.asarray(result["tau"][m])).max()) for m in MODELS},
        closed_loop_tracking={m: _divergence(runs[(m, m)].pose, set_pose) for m in MODELS},
        open_loop={
            "paper_torques": _divergence(runs[("rigid", "paper")].pose, runs[("paper", "paper")].pose),
            "rigid_torques": _divergence(runs[("paper", "rigid")].pose, runs[("rigid", "rigid")].pose),
        },
    )
    return out


def plot(params, results, out_dir) -> list[str]:
    """Write the figures; returns their paths."""
    import numpy as np

    from mecjax import plotting

    out = Path(out_dir)
    fig, axes = plotting.new_figure(1, 2, figsize=(11.0, 5.0), sharex=False)
    styles = {
        ("paper", "paper"): dict(color="tab:blue", lw=2.2, label="paper model, paper torques"),
        ("rigid", "paper"): dict(color="tab:blue", ls="--", lw=1.4, label="rigid model, paper torques"),
        ("rigid", "rigid"): dict(color="tab:orange", lw=2.2, label="rigid model, rigid torques"),
        ("paper", "rigid"): dict(color="tab:orange", ls="--", lw=1.4, label="paper model, rigid torques"),
    }
    for ax, name in zip(axes, ("turn", "straight")):
        res = results[name]
        sp = np.asarray(res["set_pose"])
        ax.plot(sp[:, 0], sp[:, 1], color="k", lw=0.8, ls=":", label="set path")
        for key, style in styles.items():
            pose = np.asarray(res["runs"][key].pose)
            ax.plot(pose[:, 0], pose[:, 1], **style)
        end = np.asarray(res["runs"][("rigid", "paper")].pose[-1])
        plotting.draw_platform(ax, params, end, color="tab:blue", alpha=0.6)
        ax.set_xlabel("x_s [m]")
        ax.set_ylabel("y_s [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{name}: paths under the same torques")
        ax.legend(loc="best", fontsize="x-small")
    paths = [plotting.save(fig, out / FIGURES[0])]
    for name, fname in (("turn", FIGURES[1]), ("straight", FIGURES[2])):
        res = results[name]
        t = np.asarray(res["t"])
        panels = [
            (f"tau_{i + 1} [N m]", {m + " model": np.asarray(res["tau"][m][:, i]) for m in MODELS}) for i in range(4)
        ]
        plotting.time_panels(t, panels, title=f"{name}: torques each model needs for the set path", path=out / fname)
        paths.append(str(out / fname))
    return paths


def compute(dt=0.01, duration=6.0, speed=0.5, yaw_rate=1.0, straight_duration=10.0, params=None):
    """Both manoeuvres; returns ``{name: result}`` (see :func:`run_manoeuvre`)."""
    import mecjax
    from mecjax.trajectories import StraightLine

    _check(dt, duration, yaw_rate, straight_duration)
    params = mecjax.RobotParams.paper() if params is None else params
    line = StraightLine(T=straight_duration)
    return {
        "turn": run_manoeuvre(params, circle_pose(speed / yaw_rate, yaw_rate), duration, dt),
        "straight": run_manoeuvre(params, line.pose, straight_duration, dt),
    }


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # before any array is made
    from mecjax.cli import exit_status
    from mecjax.outputs import Outputs, in_folder

    parser = argparse.ArgumentParser(prog="turning_comparison.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (created if missing; other files in it are kept)")
    parser.add_argument("--overwrite", action="store_true", help="replace this script's own files in --out")
    parser.add_argument("--dt", type=float, default=0.01, help="time step [s] (default 0.01)")
    parser.add_argument("--duration", type=float, default=6.0, help="duration of the turn [s] (default 6)")
    parser.add_argument("--straight-duration", type=float, default=10.0, help="duration of the line [s] (default 10)")
    parser.add_argument("--speed", type=float, default=0.5, help="set speed on the turn [m/s] (default 0.5)")
    parser.add_argument("--yaw-rate", type=float, default=1.0, help="set yaw rate on the turn [rad/s] (default 1)")
    args = parser.parse_args(argv)
    try:
        _check(args.dt, args.duration, args.yaw_rate, args.straight_duration)
        out = Path(args.out)
        with Outputs(in_folder(out, (*FIGURES, SUMMARY)), overwrite=args.overwrite) as outs:
            results = compute(args.dt, args.duration, args.speed, args.yaw_rate, args.straight_duration)
            summary = {
                "dt": args.dt,
                "method": "rk4",
                "hold": "linear",
                "turn": dict(
                    duration=args.duration, speed_m_s=args.speed, yaw_rate_rad_s=args.yaw_rate,
                    **summarize(results["turn"]),
                ),
                "straight": dict(duration=args.straight_duration, **summarize(results["straight"])),
            }
            import mecjax

            plot(mecjax.RobotParams.paper(), results, outs.path(out / SUMMARY).parent)
            with open(outs.path(out / SUMMARY), "w") as fh:
                json.dump(summary, fh, indent=2)
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return exit_status(exc)
    t = summary["turn"]
    print(
        f"turn: paper torques on the rigid model end {t['open_loop']['paper_torques']['final_position_difference_m']:.3f} m "
        f"from the paper model's path; torques differ by up to {t['torque_difference_max_Nm']:.4f} N m; "
        f"straight line: {summary['straight']['open_loop']['paper_torques']['max_position_difference_m']:.2e} m"
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
