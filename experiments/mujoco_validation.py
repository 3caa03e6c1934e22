"""An independent check of both models against MuJoCo (optional ``validation`` extra).

Usage::

    python experiments/mujoco_validation.py --out results/mujoco [--overwrite]
        [--duration 4] [--rollers 12] [--timestep 0.0005] [--write-xml robot.xml]

The MJCF model is generated from :class:`mecjax.RobotParams` (:func:`mjcf`):

* the platform on planar joints (slides x, y, z and a yaw hinge: it cannot tip,
  and gravity is carried by the wheel contacts), mass ``m_p`` and ``I_pzp``;
* four wheels (1 front-left, 2 front-right, 3 rear-left, 4 rear-right), each
  on a stiff vertical spring (so that each carries about ``G_r/4``) and a
  hinge about the platform's y axis, each with a torque motor and the
  rolling resistance as Coulomb joint friction, ``frictionloss = N f``;
  wheel mass ``m_k`` and spin inertia ``I_k`` (rollers included), its own
  vertical inertia ``I_kzp - m_k (s_x^2 + s_y^2)`` (the parallel-axis term
  comes from the wheel's position);
* on each wheel ``N`` passive rollers, ellipsoids (semi-axes ``r, r, a``,
  ``a`` chosen by :func:`roller_semi_axis` so the wheel is round to ~40 um
  at ``N = 12``; straight capsules would make a polygon that needs a large
  torque to roll) centred at radius ``R`` with their axes at 45 degrees (at the contact: along
  ``(1, -1)`` for wheels 1 and 4, ``(1, 1)`` for 2 and 3, which is what the
  constraints (2.1)-(2.4) imply), envelope radius ``R + r``; only rollers
  touch the floor. Each roller turns on a hinge with a little bearing damping
  (:data:`ROLLER_DAMPING`: a roller off the floor stops, as real ones do).
  Finite rollers make the robot move sideways per wheel turn
  :func:`roller_tilt_gain` (0.9885 at ``N = 12``) times as far as the ideal
  wheel: geometry the paper's and the rigid model lack.

First issue 3's example, coasting at 0.5 m/s while turning at 1 rad/s
without torque or friction. Then the same torque histories drive MuJoCo, the
paper's model and the rigid-body model: the paper's straight line (Section 5)
and a turn while translating
(the circle of ``experiments/turning_comparison.py``, torques from the
rigid model's inverse dynamics and, separately, from the paper's). Writes
``summary.json`` (distances of each model's path from MuJoCo's) and
``paths.png``. MuJoCo's contacts are soft and its rollers have a little mass,
so even the right model is not exact: the numbers are what they are.
"""

from __future__ import annotations

import argparse
import json
import inspect
import math
import sys
from pathlib import Path

SUMMARY = "summary.json"
FIGURES = ("paths.png",)
MODELS = ("paper", "rigid")
CASES = (
    "coasting turn, no torque, no friction",
    "straight line, paper torques",
    "turn from rest, rigid-model torques",
    "turn from rest, paper-model torques",
    "turn in motion, rigid-model torques",
    "turn in motion, paper-model torques",
)
# At the contact (bottom of the wheel) the roller axis, in the platform's x-y
# plane, for wheels 1..4: no slip along it gives rho phi_dot = w_x -+ w_y.
ROLLER_DIRECTIONS = ((1.0, -1.0), (1.0, 1.0), (1.0, 1.0), (1.0, -1.0))
WHEEL_SIGNS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
# Viscous friction of each roller's bearing [N m s]. Real roller bearings stop a
# roller that leaves the floor; a frictionless one keeps the spin it had for
# seconds (the 48 rollers then hold about 0.13 % of the kinetic energy, 10 times
# more than with this damping) and meets the floor again with an arbitrary spin.
# With it a free roller (5.5e-8 kg m^2 with its armature) stops in I / c = 55 ms,
# well within the time it is off the floor, while in contact it resists with
# about 1.4e-5 N m (1e-3 N at the contact, 0.3 % of the wheel's rolling
# resistance N f / rho). Without it the logs are chaotic: a 1e-9 N m change of
# the torques moves least squares' estimates on a 30 s log by 0.5 % (m_pc) to
# 2 % (I_k) standard deviation (docs/identification_study.md, "Where the MuJoCo
# bias comes from").
ROLLER_DAMPING = 1e-6
# The roller-floor contacts' solref (time constant [s], damping ratio): a fixed
# time constant (before: twice the step, the same at the default 0.5 ms step),
# so that a smaller --timestep is a convergence check of the same contact
# model, not a stiffer one.
CONTACT_SOLREF = (1e-3, 1.0)


def _fmt(v):
    return " ".join(f"{float(x):.10g}" for x in v)


def _roller_frames(R, n_rollers, direction):
    """Centres (N, 3) and axes (N, 3) of the rollers in the wheel frame (wheel axis = y)."""
    import numpy as np

    d0 = np.array([direction[0], direction[1], 0.0]) / math.hypot(*direction)
    centres, axes = [], []
    for k in range(n_rollers):
        th = 2 * math.pi * k / n_rollers
        c, s = math.cos(th), math.sin(th)
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about y
        centres.append(rot @ np.array([0.0, 0.0, -R]))
        axes.append(rot @ d0)
    return np.array(centres), np.array(axes)


def envelope(R, r, n_rollers, a, n_theta=801):
    """The wheel's envelope with ellipsoidal rollers (semi-axes ``r, r, a``,
    centres at radius ``R``, axes at 45 degrees) over one roller spacing.

    Returns ``(theta, depth, lever)``: the wheel angle [rad], the depth of the
    lowest roller point below the wheel axis [m] (ideally ``R + r``) and its
    horizontal offset from below the axis [m] (ideally 0; the normal force
    times it is a torque on the wheel).
    """
    import numpy as np

    th = np.linspace(-math.pi / n_rollers, math.pi / n_rollers, n_theta)
    depth = np.full(th.shape, -np.inf)
    lever = np.zeros_like(th)
    ez = np.array([0.0, 0.0, 1.0])
    for k in (-1, 0, 1):
        phi = 2 * math.pi * k / n_rollers + th
        c = np.stack([-R * np.sin(phi), 0 * phi, -R * np.cos(phi)], 1)
        ax = np.stack([np.cos(phi), np.ones_like(phi), -np.sin(phi)], 1) / math.sqrt(2.0)
        nz = ax[:, 2]
        sup = np.sqrt(r**2 + (a**2 - r**2) * nz**2)  # support function along -z
        dk = -c[:, 2] + sup
        px = c[:, 0] - (a**2 - r**2) * nz * ax[:, 0] / sup
        lower = dk > depth
        depth = np.where(lower, dk, depth)
        lever = np.where(lower, px, lever)
    return th, depth, lever


def roller_semi_axis(R, r, n_rollers):
    """The ellipsoidal roller's semi-axis along its own axis [m] that makes the
    wheel roundest (smallest contact lever, see :func:`envelope`). Its
    curvature matches the ideal barrel's at the roller centre when
    ``a = sqrt(2 r (R + r))``; a 1-D search around that value."""
    import numpy as np

    a0 = math.sqrt(2 * r * (R + r))
    cands = a0 * np.linspace(0.8, 1.1, 61)
    levers = [np.abs(envelope(R, r, n_rollers, a, 201)[2]).max() for a in cands]
    return float(cands[int(np.argmin(levers))])


def roller_tilt_gain(n_rollers):
    """The lateral kinematic gain g_y [-] of a wheel with ``n_rollers`` discrete 45-degree rollers, as a float.

    :func:`mecjax.kinematics.roller_tilt_gain` (its derivation is there; 0.98851 at N = 12, 0.99714 at
    N = 24): the rigid model carries it as ``RobotParams.lateral_gain``, and a recording whose sidecar gives
    ``n_rollers`` is fitted with it.
    """
    from mecjax import kinematics

    return float(kinematics.roller_tilt_gain(n_rollers))


def mjcf(
    params,
    n_rollers=12,
    timestep=5e-4,
    roller_mass=5e-4,
    mu=1.0,
    noslip=0,
    roller_damping=ROLLER_DAMPING,
    roller_armature=1e-8,
    suspension_deflection=1e-3,
    contact_solref=CONTACT_SOLREF,
    contact_solimp=(0.99, 0.999, 0.001),
    integrator="implicitfast",
    cone="elliptic",
    impratio=10.0,
    iterations=100,
    tolerance=1e-8,
    friction_solref=None,
) -> str:
    """The MJCF text of the robot for ``params`` (see the module docstring).

    Args:
        params: :class:`mecjax.RobotParams` (one robot, concrete values).
        n_rollers: rollers per wheel.
        timestep: MuJoCo's step [s].
        roller_mass: mass of one roller [kg] (taken out of ``m_k``).
        mu: roller-floor friction coefficient.
        noslip: MuJoCo's ``noslip_iterations``.
        roller_damping, roller_armature: of the roller joints [N m s, kg m^2]
            (see :data:`ROLLER_DAMPING`).
        suspension_deflection: static deflection of each wheel's vertical spring [m].
        contact_solref, contact_solimp: MuJoCo's ``solref`` ``(time constant [s],
            damping ratio)`` and ``solimp`` of the roller-floor contacts (see
            :data:`CONTACT_SOLREF`); the time constant must be at least twice ``timestep``.
        integrator, cone, impratio, iterations, tolerance: MuJoCo's options of those names.
        friction_solref: ``solreffriction`` of the joints (the wheels' ``frictionloss``;
            ``None``: MuJoCo's default).

    Raises:
        ValueError: for fewer than 6 rollers, too heavy rollers, or a contact time
            constant under ``2 timestep`` (MuJoCo's stability limit).
    """
    import numpy as np

    R, r, s_x, s_y = (float(getattr(params, k)) for k in ("R", "r", "s_x", "s_y"))
    m_p, m_k, I_k, I_pzp, I_kzp = (float(getattr(params, k)) for k in ("m_p", "m_k", "I_k", "I_pzp", "I_kzp"))
    g = float(params.g)
    if n_rollers < 6:
        raise ValueError(f"n_rollers must be at least 6 for a closed envelope, got {n_rollers}")
    rho = R + r
    if not contact_solref[0] >= 2 * timestep:
        raise ValueError(f"contact_solref time constant {contact_solref[0]} s is under 2 x timestep ({2 * timestep} s)")
    joint_default = "" if friction_solref is None else f'<joint solreffriction="{_fmt(friction_solref)}"/>'
    N_load = (m_p + 4 * m_k) * g / 4  # (3.47)
    N_f = N_load * float(params.f)
    # A stiff vertical suspension per wheel (1 mm static deflection, about 20 Hz,
    # damped): the platform cannot roll or pitch, so without it a rigid frame on
    # four stiff contacts rests on whichever wheels are highest at the moment and
    # the others lose grip. With it each wheel carries about G_r / 4, as (3.47) assumes.
    k_susp = N_load / suspension_deflection
    c_susp = 0.5 * 2.0 * math.sqrt(k_susp * m_k)
    a_roll = roller_semi_axis(R, r, n_rollers)
    # Roller inertia (solid ellipsoid, semi-axes r, r, a) in its frame (z = axis).
    I_ra = 0.4 * roller_mass * r**2
    I_rt = 0.2 * roller_mass * (r**2 + a_roll**2)
    I_wz_own = I_kzp - m_k * (s_x**2 + s_y**2)  # the wheel's own vertical inertia (ERRATA on (3.4))
    wheel_xml = []
    for i, ((sx, sy), direction) in enumerate(zip(WHEEL_SIGNS, ROLLER_DIRECTIONS), start=1):
        centres, axes = _roller_frames(R, n_rollers, direction)
        # Inertia of the rollers about the wheel centre, to subtract from the wheel's.
        I_rollers = np.zeros((3, 3))
        for c, a in zip(centres, axes):
            I_local = I_rt * np.eye(3) + (I_ra - I_rt) * np.outer(a, a)
            I_rollers += I_local + roller_mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        hub_mass = m_k - n_rollers * roller_mass
        hub = np.array([I_wz_own, I_k, I_wz_own]) - np.diag(I_rollers)
        if hub_mass <= 0 or np.any(hub <= 0) or hub[0] + hub[2] < hub[1]:
            raise ValueError(f"rollers too heavy for the wheel inertia (hub inertia {hub}, mass {hub_mass})")
        rollers = []
        for k, (c, a) in enumerate(zip(centres, axes)):
            rollers.append(
                f'<body name="w{i}r{k}" pos="{_fmt(c)}" zaxis="{_fmt(a)}">'
                f'<joint name="w{i}r{k}" type="hinge" axis="0 0 1" damping="{roller_damping}" armature="{roller_armature}"/>'
                f'<inertial pos="0 0 0" mass="{roller_mass}" diaginertia="{I_rt} {I_rt} {I_ra}"/>'
                f'<geom type="ellipsoid" size="{r} {r} {a_roll}" contype="1" conaffinity="0" '
                f'condim="3" friction="{mu} 0.005 0.0001"/></body>'
            )
        wheel_xml.append(
            f'<body name="wheel{i}" pos="{_fmt([sx * s_x, sy * s_y, 0.0])}">'
            f'<joint name="susp{i}" type="slide" axis="0 0 1" stiffness="{k_susp}" springref="{-N_load / k_susp}" '
            f'damping="{c_susp}"/>'
            f'<joint name="wheel{i}" type="hinge" axis="0 1 0" frictionloss="{N_f}"/>'
            f'<inertial pos="0 0 0" mass="{hub_mass}" diaginertia="{_fmt(hub)}"/>'
            f'<geom type="cylinder" size="{R} 0.01" zaxis="0 1 0" contype="0" conaffinity="0" rgba=".3 .3 .3 1"/>'
            + "".join(rollers)
            + "</body>"
        )
    motors = "".join(f'<motor name="tau{i}" joint="wheel{i}" gear="1"/>' for i in range(1, 5))
    return f"""<mujoco model="mecanum (mecjax)">
  <option timestep="{timestep}" integrator="{integrator}" cone="{cone}" impratio="{impratio}" noslip_iterations="{noslip}" iterations="{iterations}" tolerance="{tolerance}" gravity="0 0 {-g}"/>
  <default><geom solref="{_fmt(contact_solref)}" solimp="{_fmt(contact_solimp)}"/>{joint_default}</default>
  <worldbody>
    <geom name="floor" type="plane" size="20 20 0.1" contype="0" conaffinity="1" condim="3" friction="{mu} 0.005 0.0001"/>
    <body name="platform" pos="0 0 {rho}">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{m_p}" diaginertia="{0.6 * I_pzp} {0.6 * I_pzp} {I_pzp}"/>
      <geom type="box" size="{s_x} {s_y - 0.02} 0.01" contype="0" conaffinity="0" rgba=".2 .4 .8 .5"/>
      {"".join(wheel_xml)}
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""


class Sim:
    """A compiled MuJoCo robot: ``reset``, ``step(tau)`` and readouts in our conventions."""

    def __init__(self, params, **kwargs):
        import mujoco

        self.mujoco = mujoco
        self.params = params
        self.n_rollers = int(kwargs.get("n_rollers", inspect.signature(mjcf).parameters["n_rollers"].default))
        self.model = mujoco.MjModel.from_xml_string(mjcf(params, **kwargs))
        self.data = mujoco.MjData(self.model)
        jid = lambda name: self.model.joint(name).id
        self.q_pose = [self.model.jnt_qposadr[jid(n)] for n in ("x", "y", "yaw")]
        self.v_pose = [self.model.jnt_dofadr[jid(n)] for n in ("x", "y", "yaw")]
        self.q_wheel = [self.model.jnt_qposadr[jid(f"wheel{i}")] for i in range(1, 5)]
        self.v_wheel = [self.model.jnt_dofadr[jid(f"wheel{i}")] for i in range(1, 5)]
        self.dt = float(self.model.opt.timestep)
        self._settle()

    def _settle(self, seconds=0.3):
        """Let the robot sink into its contacts at rest, then zero the planar pose."""
        mj = self.mujoco
        mj.mj_resetData(self.model, self.data)
        self.data.ctrl[:] = 0.0
        for _ in range(int(seconds / self.dt)):
            mj.mj_step(self.model, self.data)
        self._rest_qpos = self.data.qpos.copy()
        self._rest_qpos[self.q_pose] = 0.0
        self._rest_qpos[self.q_wheel] = 0.0

    def reset(self, pose=(0.0, 0.0, 0.0), v_world=(0.0, 0.0, 0.0)):
        """Put the settled robot at ``pose`` with world velocity ``v_world`` (wheels
        spinning at the no-slip speeds, rollers still)."""
        import numpy as np

        from mecjax import kinematics

        d = self.data
        d.qpos[:] = self._rest_qpos
        d.qvel[:] = 0.0
        d.qpos[self.q_pose] = pose
        d.qvel[self.v_pose] = v_world
        v_body = kinematics.world_to_body(pose[2], np.asarray(v_world, float))
        d.qvel[self.v_wheel] = np.asarray(kinematics.inverse(self.params, v_body))
        d.time = 0.0
        self.mujoco.mj_forward(self.model, d)

    def step(self, tau):
        self.data.ctrl[:] = tau
        self.mujoco.mj_step(self.model, self.data)

    def pose(self):
        return self.data.qpos[self.q_pose].copy()

    def v_world(self):
        return self.data.qvel[self.v_pose].copy()

    def phi_dot(self):
        return self.data.qvel[self.v_wheel].copy()

    def run(self, tau, pose0=(0.0, 0.0, 0.0), v_world0=(0.0, 0.0, 0.0), every=1):
        """Drive with torque samples ``tau`` (n, 4) [N m], one per MuJoCo step.

        Returns (poses, phi_dots) at steps ``0, every, 2 every, ..., n`` (n/every + 1 rows).
        """
        import numpy as np

        self.reset(pose0, v_world0)
        poses, wheels = [self.pose()], [self.phi_dot()]
        for k, u in enumerate(np.asarray(tau)):
            self.step(u)
            if (k + 1) % every == 0:
                poses.append(self.pose())
                wheels.append(self.phi_dot())
        return np.array(poses), np.array(wheels)


def direction_check(sim, torque=0.05, seconds=0.5):
    """Apply the torque pattern of a pure forward, sideways and rotation command
    (``kinematics.inverse`` of the unit body velocities, scaled) and return the
    resulting body-frame displacement ``[dx, dy, dbeta]`` for each."""
    import numpy as np

    from mecjax import kinematics

    out = {}
    for name, v in (("forward", [1.0, 0, 0]), ("sideways", [0, 1.0, 0]), ("rotation", [0, 0, 1.0])):
        pattern = np.asarray(kinematics.inverse(sim.params, np.asarray(v)))
        tau = torque * pattern / np.abs(pattern).max()
        poses, _ = sim.run(np.tile(tau, (int(seconds / sim.dt), 1)))
        out[name] = (poses[-1] - poses[0]).tolist()
    return out


def _divergence(a, b):
    import numpy as np

    d = np.linalg.norm(a[:, :2] - b[:, :2], axis=1)
    h = np.abs((a[:, 2] - b[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return dict(max_position_m=float(d.max()), final_position_m=float(d[-1]), max_heading_rad=float(h.max()))


def compare(sim, pose_fn, duration, torques_of="rigid", every=10):
    """Drive MuJoCo and both models with the set torques of ``torques_of`` along
    ``pose_fn`` for ``duration`` s; returns a dict of paths and distances."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import mecjax
    from mecjax.trajectories import pose_derivatives, set_torques

    n = int(round(duration / sim.dt))
    n -= n % every
    t = jnp.arange(n + 1) * sim.dt
    tau = np.asarray(jax.jit(jax.vmap(set_torques(sim.params, pose_fn, model=torques_of)))(t))
    pose0, pose_dot0, _ = pose_derivatives(pose_fn, t[0])
    mj_pose, mj_phi_dot = sim.run(tau[:-1], np.asarray(pose0), np.asarray(pose_dot0), every=every)
    s0 = mecjax.State.from_world(sim.params, pose0, pose_dot0)
    # Our models at every-th MuJoCo step, torques held linearly between samples.
    dt = sim.dt * every
    ours = {m: mecjax.rollout(sim.params, s0, jnp.asarray(tau[::every]), dt, model=m, hold="linear") for m in MODELS}
    set_pose = np.asarray(jax.vmap(pose_fn)(t[::every]))
    res = dict(
        t=np.asarray(t[::every]),
        set_pose=set_pose,
        mujoco=mj_pose,
        mujoco_phi_dot=mj_phi_dot,
        models={m: np.asarray(ours[m].pose) for m in MODELS},
    )
    res["distance_from_mujoco"] = {m: _divergence(res["models"][m], mj_pose) for m in MODELS}
    res["mujoco_from_set_path"] = _divergence(mj_pose, set_pose)
    # How well MuJoCo's wheels obey no slip: slip residual relative to the wheel speeds.
    from mecjax import kinematics

    v_body = np.array([np.asarray(kinematics.world_to_body(p[2], jnp.asarray(v))) for p, v in zip(mj_pose, np.gradient(mj_pose, dt, axis=0))])
    res["mujoco_kinematic_residual_rad_s"] = float(
        np.abs(mj_phi_dot[5:-5] - np.asarray(jax.vmap(lambda v: kinematics.inverse(sim.params, v))(v_body))[5:-5]).max()
    )
    return res


def coast(sim, v_world, duration, every=10):
    """Issue 3's example: start at world velocity ``v_world`` (3,) and coast
    (no torque) for ``duration`` s in MuJoCo and both models."""
    import jax.numpy as jnp
    import numpy as np

    import mecjax

    n = int(round(duration / sim.dt))
    n -= n % every
    mj_pose, mj_phi_dot = sim.run(np.zeros((n, 4)), (0.0, 0.0, 0.0), v_world, every=every)
    s0 = mecjax.State.from_world(sim.params, jnp.zeros(3), jnp.asarray(v_world, float))
    zeros = jnp.zeros((n // every + 1, 4))  # the shapes and hold of `compare`: one compilation
    ours = {m: mecjax.rollout(sim.params, s0, zeros, sim.dt * every, model=m, hold="linear") for m in MODELS}
    res = dict(
        t=np.arange(n // every + 1) * sim.dt * every,
        set_pose=np.full((n // every + 1, 3), np.nan),
        mujoco=mj_pose,
        mujoco_phi_dot=mj_phi_dot,
        models={m: np.asarray(ours[m].pose) for m in MODELS},
    )
    res["distance_from_mujoco"] = {m: _divergence(res["models"][m], mj_pose) for m in MODELS}
    return res


def plot(results, out_dir) -> list[str]:
    from mecjax import plotting

    names = list(results)
    fig, axes = plotting.new_figure(1, len(names), figsize=(4.2 * len(names), 4.8), sharex=False)
    for ax, name in zip(axes, names):
        res = results[name]
        ax.plot(res["set_pose"][:, 0], res["set_pose"][:, 1], "k:", lw=0.8, label="set path")
        ax.plot(res["mujoco"][:, 0], res["mujoco"][:, 1], color="tab:green", lw=2.4, label="MuJoCo")
        ax.plot(res["models"]["paper"][:, 0], res["models"]["paper"][:, 1], color="tab:blue", ls="--", label="paper model")
        ax.plot(res["models"]["rigid"][:, 0], res["models"]["rigid"][:, 1], color="tab:orange", ls="-.", label="rigid model")
        ax.set_xlabel("x_s [m]")
        ax.set_ylabel("y_s [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(name, fontsize="small")
        ax.legend(loc="best", fontsize="x-small")
    return [plotting.save(fig, Path(out_dir) / FIGURES[0])]


def compute(params=None, duration=4.0, n_rollers=12, timestep=5e-4, radius=0.5, yaw_rate=1.0, every=10, cases=CASES):
    """The direction check and the comparisons named in ``cases`` (see :data:`CASES`);
    returns ``(summary, results)``."""
    import importlib.util

    import mecjax
    from mecjax.trajectories import StraightLine

    here = Path(__file__).resolve().parent
    spec = importlib.util.spec_from_file_location("turning_comparison", here / "turning_comparison.py")
    turning = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(turning)

    params = mecjax.RobotParams.paper() if params is None else params
    sim = Sim(params, n_rollers=n_rollers, timestep=timestep)
    summary = dict(duration_s=duration, n_rollers=n_rollers, timestep_s=timestep, directions=direction_check(sim))
    circle = turning.circle_pose(radius, yaw_rate)
    # The same circle, already at speed at t = 0 (yaw rate 99.99% of its set
    # value): no stiction phase, every wheel turns forward all the time.
    moving = turning.circle_pose(radius, yaw_rate, t_r=-2.0)
    # The paper's line, but starting its acceleration early so that it fits `duration`.
    line = StraightLine(t_r=min(2.0, duration / 4), t_h=max(8.0, duration))
    unknown = set(cases) - set(CASES)
    if unknown:
        raise ValueError(f"unknown case(s) {sorted(unknown)}; choose from {CASES}")
    table = {
        "straight line, paper torques": (line.pose, "paper"),
        "turn from rest, rigid-model torques": (circle, "rigid"),
        "turn from rest, paper-model torques": (circle, "paper"),
        "turn in motion, rigid-model torques": (moving, "rigid"),
        "turn in motion, paper-model torques": (moving, "paper"),
    }
    results = {}
    for name in cases:
        if name.startswith("coasting"):
            frictionless = Sim(params.replace(f=0.0), n_rollers=n_rollers, timestep=timestep)
            results[name] = coast(frictionless, (radius * yaw_rate, 0.0, yaw_rate), duration, every)
            summary[name] = dict(distance_from_mujoco=results[name]["distance_from_mujoco"])
            continue
        pose_fn, src = table[name]
        results[name] = compare(sim, pose_fn, duration, torques_of=src, every=every)
        r = results[name]
        summary[name] = dict(
            distance_from_mujoco=r["distance_from_mujoco"],
            mujoco_from_set_path=r["mujoco_from_set_path"],
            mujoco_kinematic_residual_rad_s=r["mujoco_kinematic_residual_rad_s"],
        )
    return summary, results


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # before any array is made
    parser = argparse.ArgumentParser(prog="mujoco_validation.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (created if missing; other files in it are kept)")
    parser.add_argument("--overwrite", action="store_true", help="replace this script's own files (in --out, --write-xml)")
    parser.add_argument("--duration", type=float, default=4.0, help="simulated time per case [s] (default 4)")
    parser.add_argument("--rollers", type=int, default=12, help="rollers per wheel (default 12)")
    parser.add_argument("--timestep", type=float, default=5e-4, help="MuJoCo time step [s] (default 5e-4)")
    parser.add_argument("--write-xml", default=None, help="also write the MJCF model to this (new) file")
    args = parser.parse_args(argv)
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print(f"{parser.prog}: error: mujoco is not installed (pip install 'mecjax[validation]')", file=sys.stderr)
        return 1
    try:
        from mecjax.cli import exit_status
        from mecjax.outputs import Outputs, in_folder

        if not (args.duration > 0 and args.timestep > 0):
            raise ValueError("--duration and --timestep must be positive")
        out = Path(args.out)
        targets = in_folder(out, (*FIGURES, SUMMARY)) + ([Path(args.write_xml)] if args.write_xml else [])
        with Outputs(targets, overwrite=args.overwrite) as outs:
            import mecjax

            if args.write_xml:
                outs.path(args.write_xml).write_text(mjcf(mecjax.RobotParams.paper(), args.rollers, args.timestep))
            summary, results = compute(duration=args.duration, n_rollers=args.rollers, timestep=args.timestep)
            plot(results, outs.path(out / SUMMARY).parent)
            with open(outs.path(out / SUMMARY), "w") as fh:
                json.dump(summary, fh, indent=2)
    except (ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return exit_status(exc)
    for name in results:
        d = summary[name]["distance_from_mujoco"]
        print(f"{name}: final distance from MuJoCo: paper {d['paper']['final_position_m']:.4f} m, "
              f"rigid {d['rigid']['final_position_m']:.4f} m")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
