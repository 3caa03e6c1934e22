"""Simulated logs like a real robot's: actuator inputs, a log rate apart from the
integration rate, timing jitter, stale rows and an input delay (issue 13).

:func:`simulate_log` integrates the robot on a fine uniform grid (step
``h = 1 / integration_rate``) and logs it at the *sample times* ``t_k``,
which lie on that grid:

- timing: without jitter ``t_k = k P`` with the period ``P = 1 / rate`` (a
  whole number of steps); with jitter ``x`` each interval is ``P (1 + x U_k)``,
  ``U_k`` uniform in ``[-1, 1]``, rounded to the nearest step (the log's
  timestamps have the integration step's resolution, e.g. 1 ms), so the
  timestamps increase strictly and the recorded motion is the simulated
  state at the recorded time, exactly (:func:`log_times`);
- inputs: the controller commands, at each sample time, the input it logs
  on that row (``tau`` [N m], ``current`` [A], or ``duty`` with the supply
  ``voltage`` [V]); the driver holds it until the next row (``hold="zoh"``)
  or ramps to it (``"linear"``), and the actuator sees it ``delay`` seconds
  late: ``u(t) = u_k`` for ``t_k + delay <= t < t_k+1 + delay``, and the first
  row's input before that. The actuator (:mod:`mecjax.actuators`) turns it
  into the wheel torque at the integrator's stage times, with the DC motor's
  back-EMF in the loop;
- the commanded inputs follow the scenario's design: the design torques
  ``tau_d(t_k)``, the currents ``tau_d / (G k_t)``, or the duties ``(tau_d R_a
  / (G k_t) + G k_e phi_dot_ref) / V``, with ``phi_dot_ref`` the wheel speeds of
  the design torques' own rollout (:func:`design_inputs`). A duty outside
  ``[-1, 1]`` is refused, not clipped;
- stale rows: a fraction of the rows (never the first) repeat the previous
  row's motion, bit for bit, while their time and inputs are fresh
  (:func:`mark_stale`), after the sensor noise.

Sensor noise is :func:`mecjax.sensors.apply_noise`'s. Random streams: the
noise uses ``make_rng(seed)`` as before; the jitter and the stale rows draw
from their own children of ``numpy.random.SeedSequence(seed)`` (spawn keys
16 and 17), so changing one never changes another.

The held input switches exactly at ``t_k + delay``: with ``hold="zoh"`` the
delay must be a whole number of integration steps (checked), so every switch
lies on a step boundary, and the input is given to the rollout one value per
step (:func:`step_inputs`, ``actuators.drive(actuator, controls.Samples(...))``),
held over the step as the rollout holds torque samples, while the actuator's
torque (the back-EMF through ``phi_dot``) is evaluated at RK4's stage times.
(Evaluating a step function of time at the stage times instead, as
:class:`HeldInput` would, lets the last stage of the step that ends at a
switch see the new value: the input then acts ``h / 6`` early.) A linear
hold and a design function (``"linear"``, ``"function"``) are continuous and
are evaluated at the stage times, with any delay.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from . import actuators, controls
from .params import MotorParams, RobotParams
from .recording import Recording
from .fixed_step import rollout
from .sensors import SensorNoise, apply_noise
from .simulation import _check_finite_trajectory, _check_record, losses_truth, motion_groups, params_truth
from .state import State

INPUTS = ("tau", "current", "duty")
LOG_HOLDS = ("zoh", "linear", "function")
# Spawn keys of the jitter's and the stale rows' streams (children of SeedSequence(seed); the sensor
# noise's channels are its first children, 0..7).
STREAMS = {"jitter": 16, "stale": 17}

__all__ = ["INPUTS", "LOG_HOLDS", "STREAMS", "random_stream", "HeldInput", "DelayedInput", "log_times", "step_inputs",
           "design_inputs", "actuator_for", "mark_stale", "simulate_log"]


def random_stream(seed: int, what: str) -> np.random.Generator:
    """The random generator of the log's ``what`` (``"jitter"`` or ``"stale"``) for ``seed``.

    Args:
        seed: non-negative int.
        what: a key of :data:`STREAMS`.

    Returns:
        A :class:`numpy.random.Generator` on ``SeedSequence(seed, spawn_key=(STREAMS[what],))``,
        independent of the sensor noise's streams of the same seed.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS[what],)))


def _steps_per(interval, step, what) -> int:
    k = round(interval / step)
    if k < 1 or not math.isclose(k * step, interval, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"{what} ({interval:g} s) must be a whole number of integration steps of {step:g} s")
    return int(k)


def log_times(n_steps: int, rate: float, step: float, jitter: float = 0.0, rng=None) -> np.ndarray:
    """The sample times' indices on the integration grid ``t = j step``, ``j = 0..n_steps``.

    Args:
        n_steps: number of integration steps of the run (the grid has ``n_steps + 1`` points).
        rate: nominal log rate [Hz]; the period ``P = 1 / rate`` must be a
            whole number of steps when ``jitter`` is 0.
        step: integration step ``h`` [s].
        jitter: ``x`` in ``[0, 1)``: each interval is ``P (1 + x U)``, ``U``
            uniform in ``[-1, 1]``, rounded to a whole number of steps (at least one).
        rng: a :class:`numpy.random.Generator` (needed when ``jitter > 0``).

    Returns:
        (N,) int grid indices, strictly increasing, the first 0, the last at most ``n_steps``.

    Raises:
        ValueError: a rate, step or jitter out of range, naming it.
    """
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"the log rate must be a positive number of Hz, got {rate!r}")
    if not (math.isfinite(jitter) and 0 <= jitter < 1):
        raise ValueError(f"the timing jitter must be a fraction of the period in [0, 1), got {jitter!r}")
    period = 1.0 / rate
    if jitter == 0:
        every = _steps_per(period, step, f"the log period 1 / {rate:g} Hz")
        return np.arange(0, n_steps + 1, every)
    steps = period / step
    if steps * jitter < 0.5:
        raise ValueError(
            f"the timing jitter +-{jitter:g} of the log period {period:g} s is less than half an integration step "
            f"of {step:g} s, so the timestamps (on the integration grid) could not jitter; raise the integration rate"
        )
    if round(steps * (1 - jitter)) < 1:
        raise ValueError(
            f"the timing jitter {jitter:g} lets log intervals of {period:g} s shrink below one integration step of "
            f"{step:g} s; raise the integration rate or lower the jitter"
        )
    count = int(math.ceil(n_steps / max(steps * (1 - jitter), 0.5))) + 2
    intervals = np.maximum(np.rint(steps * (1.0 + jitter * rng.uniform(-1.0, 1.0, count))), 1).astype(int)
    idx = np.concatenate([[0], np.cumsum(intervals)])
    return idx[idx <= n_steps]


class HeldInput(controls.AbstractTimeControl):
    """Logged input samples ``values[k]`` at the times ``times[k]``, held, seen ``delay`` late.

    ``u(t) = values[k]`` for ``times[k] + delay <= t < times[k+1] + delay`` (``hold="zoh"``),
    or interpolated linearly between the samples (``"linear"``); before the first
    sample (plus delay) the first sample's value, after the last the last's.
    A pure function of time: at RK4's stage times a zero-order hold switches
    ``h / 6`` early at a step boundary (the step's last stage sees the next
    value), so :func:`simulate_log` holds a ``"zoh"`` input per step instead
    (:func:`step_inputs`) and uses this class for ``"linear"``.

    Attributes:
        times: (N,) increasing sample times [s].
        values: (N, k) samples (the input's units).
        delay: input delay [s], ``>= 0``.
        hold: ``"zoh"`` or ``"linear"``.
    """

    times: jnp.ndarray
    values: jnp.ndarray
    delay: jnp.ndarray
    hold: str = eqx.field(static=True, default="zoh")

    def __call__(self, t):
        """The input (k,) at time ``t`` [s]."""
        s = t - self.delay
        if self.hold == "zoh":
            i = jnp.clip(jnp.searchsorted(self.times, s, side="right") - 1, 0, self.times.shape[0] - 1)
            return self.values[i]
        return jnp.stack([jnp.interp(s, self.times, self.values[:, j]) for j in range(self.values.shape[1])])


class DelayedInput(controls.AbstractTimeControl):
    """``scale * control(max(t - delay, t0))``: a design function of time, seen ``delay`` late.

    Attributes:
        control: a function of time (e.g. :class:`~mecjax.excitation.ExcitationTorques`).
        delay: input delay [s]; t0: start time [s] (the value there is held before it);
        scale: a factor (e.g. ``1 / (G k_t)`` to turn a torque [N m] into a current [A]).
    """

    control: controls.AbstractTimeControl
    delay: jnp.ndarray
    t0: jnp.ndarray
    scale: jnp.ndarray

    def __call__(self, t):
        """The delayed, scaled input (4,) at time ``t`` [s]."""
        return self.scale * self.control(jnp.maximum(t - self.delay, self.t0))


def step_inputs(times, values, delay: float, n_steps: int, step: float) -> np.ndarray:
    """The held, delayed input of each integration step ``[j h, (j + 1) h)``, ``j = 0..n_steps-1``.

    Step ``j`` gets the row ``k`` whose interval ``[t_k + delay, t_k+1 + delay)``
    holds the step's midpoint ``(j + 1/2) h`` (the first row's before
    ``t_0 + delay``, the last row's after its time). When the sample times and
    the delay are whole numbers of steps (as :func:`simulate_log` makes and
    checks them) the rows' intervals are unions of whole steps, so the input
    switches exactly at ``t_k + delay``; the midpoint keeps half a step from
    either end, so no rounding of the times can move a switch.

    Args:
        times: (N,) increasing sample times [s].
        values: (N, k) the rows' inputs.
        delay: input delay [s], ``>= 0``.
        n_steps: number of integration steps.
        step: integration step ``h`` [s].

    Returns:
        (n_steps, k) inputs, one row per step (for ``controls.Samples``, hold ``"zoh"``).
    """
    times = np.asarray(times, dtype=np.float64)
    mid = (np.arange(n_steps) + 0.5) * step - delay
    row = np.clip(np.searchsorted(times, mid, side="right") - 1, 0, times.size - 1)
    return np.asarray(values)[row]


def _check_motor(motor):
    if not isinstance(motor, MotorParams):
        raise ValueError(f"motor must be a mecjax.params.MotorParams, got {type(motor).__name__}")
    for name in ("gear_ratio", "k_t", "k_e", "resistance"):
        value = getattr(motor, name)
        if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
            raise ValueError(f"motor.{name} must be a positive finite number, got {value!r}")


def actuator_for(kind: str, motor: MotorParams | None = None, voltage: float = 12.0, zero_power: str = "brake"):
    """The :mod:`mecjax.actuators` actuator of an input kind.

    Args:
        kind: ``"tau"`` (:class:`~mecjax.actuators.Torque`), ``"current"``
            (:class:`~mecjax.actuators.Current`, ``tau = G k_t i``) or ``"duty"``
            (:class:`~mecjax.actuators.DCMotor` at the supply ``voltage``).
        motor: the motor constants (needed for current and duty).
        voltage: supply voltage [V] (duty).
        zero_power: ``"brake"`` or ``"coast"``: the driver at zero duty.

    Returns:
        The actuator (an equinox module).
    """
    if kind == "tau":
        return actuators.Torque()
    _check_motor(motor)
    if kind == "current":
        return actuators.Current(G=motor.gear_ratio, k_t=motor.k_t)
    if kind == "duty":
        return actuators.DCMotor(G=motor.gear_ratio, k_t=motor.k_t, k_e=motor.k_e, R_a=motor.resistance, V=voltage,
                                 zero_power=zero_power)
    raise ValueError(f"input kind must be one of {INPUTS}, got {kind!r}")


def design_inputs(kind: str, tau, phi_dot=None, motor: MotorParams | None = None, voltage: float = 12.0) -> np.ndarray:
    """The actuator inputs that give the torques ``tau`` at the wheel speeds ``phi_dot``.

    Args:
        kind: ``"tau"``, ``"current"`` or ``"duty"``.
        tau: (N, 4) wheel torques [N m].
        phi_dot: (N, 4) wheel speeds [rad/s] (duty only: the back-EMF).
        motor: the motor constants (current and duty).
        voltage: supply voltage [V] (duty).

    Returns:
        (N, 4): ``tau`` [N m]; ``tau / (G k_t)`` [A]; or ``(tau R_a / (G k_t) + G k_e phi_dot) / V`` [-]
        (the DC motor's equation solved for the duty).
    """
    tau = np.asarray(tau, dtype=np.float64)
    if kind == "tau":
        return tau
    _check_motor(motor)
    G, k_t = motor.gear_ratio, motor.k_t
    if kind == "current":
        return tau / (G * k_t)
    if kind == "duty":
        return (tau * motor.resistance / (G * k_t) + G * motor.k_e * np.asarray(phi_dot, dtype=np.float64)) / voltage
    raise ValueError(f"input kind must be one of {INPUTS}, got {kind!r}")


def mark_stale(rec: Recording, fraction: float, rng) -> tuple[Recording, np.ndarray]:
    """Make ``round(fraction (N - 1))`` rows, drawn at random among rows 2..N, stale.

    A stale row keeps its time and its inputs but repeats the previous row's
    motion groups exactly (a run of stale rows repeats the last fresh row).

    Args:
        rec: the recording (N rows).
        fraction: in ``[0, 1)``.
        rng: a :class:`numpy.random.Generator`.

    Returns:
        ``(recording, rows)``: the new recording (``meta["stale_rows"]`` lists
        the 0-based rows) and the (K,) increasing 0-based row indices.
    """
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction) and 0 <= fraction < 1):
        raise ValueError(f"the stale fraction must be in [0, 1), got {fraction!r}")
    k = int(round(fraction * (rec.n - 1)))
    rows = np.sort(rng.choice(np.arange(1, rec.n), size=k, replace=False)) if k else np.zeros(0, int)
    changes = {}
    for g in rec.motion_groups:
        arr = np.array(getattr(rec, g))
        for r in rows:  # increasing: a run repeats the last fresh row
            arr[r] = arr[r - 1]
        changes[g] = arr
    meta = dict(rec.meta, stale_rows=[int(r) for r in rows], stale_fraction=float(fraction))
    return rec.replace(meta=meta, **changes), rows


def simulate_log(
    params: RobotParams,
    design,
    state0: State,
    duration: float,
    *,
    input_kind: str = "tau",
    motor: MotorParams | None = None,
    voltage: float = 12.0,
    zero_power: str = "brake",
    rate: float = 40.0,
    integration_rate: float = 1000.0,
    jitter: float = 0.0,
    stale: float = 0.0,
    stops=(),
    delay: float = 0.0,
    hold: str = "zoh",
    record=("pose", "twist"),
    noise: SensorNoise | None = None,
    seed: int = 0,
    model: str = "rigid",
    method: str = "rk4",
    meta: dict | None = None,
) -> Recording:
    """Simulate one robot and log it as a real robot's logger would (see the module docstring).

    Args:
        params: the true :class:`~mecjax.RobotParams`.
        design: the scenario's design torques, a function of time ``tau_d(t) -> (4,)`` [N m]
            (e.g. ``FourierExcitation.torques(params)``).
        state0: the initial :class:`~mecjax.State` (at ``t = 0``).
        duration: length [s], a whole number of integration steps.
        input_kind: ``"tau"``, ``"current"`` or ``"duty"`` (with ``voltage``).
        motor: the motor constants (current, duty); written to the sidecar's ``motor``.
        voltage: supply voltage [V] (duty).
        zero_power: ``"brake"`` or ``"coast"`` at zero duty.
        rate: nominal log rate [Hz].
        integration_rate: the integrator's rate ``1 / h`` [Hz].
        jitter: timing jitter, a fraction of the period in ``[0, 1)``.
        stale: fraction of stale rows in ``[0, 1)``.
        stops: ``(start, end)`` intervals [s] in which the commanded input is
            exactly zero (rows with ``start <= t_k < end``): the motors brake or
            coast (``zero_power``) instead of following the design. Held inputs only.
        delay: input delay [s], ``>= 0``; with ``hold="zoh"`` a whole number of integration steps.
        hold: ``"zoh"`` (default), ``"linear"``, or ``"function"`` (the design
            function itself, delayed: torque and current only).
        record: motion groups, some of ``phi, phi_dot, pose, twist, yaw_rate``.
        noise: :class:`~mecjax.sensors.SensorNoise`, or ``None`` for perfect sensors.
        seed: non-negative int seed of the noise, the jitter and the stale rows.
        model, method: the simulated model and the integrator.
        meta: extra metadata.

    Returns:
        The :class:`~mecjax.recording.Recording`: ``t`` (N,) [s], the input
        kind's arrays, the motion groups, ``geometry``, ``motor`` (with
        ``zero_power`` for duty), and ``meta`` with ``truth``, ``losses`` (the true losses, or ``None``), ``input_kind``,
        ``delay`` [s], ``jitter``, ``rate_hz``, ``integration_dt`` [s], ``hold``
        (``"zoh"``/``"linear"``, ``None`` for a function), ``stops`` [s], ``stale_rows``.
    """
    truth = params_truth(params)
    record = _check_record(record)
    if input_kind not in INPUTS:
        raise ValueError(f"input kind must be one of {INPUTS}, got {input_kind!r}")
    if hold not in LOG_HOLDS:
        raise ValueError(f"hold must be one of {LOG_HOLDS}, got {hold!r}")
    if hold == "function" and input_kind == "duty":
        raise ValueError("a duty log is held by its driver: use hold 'zoh' or 'linear' with duty inputs")
    if zero_power not in actuators.ZERO_POWER:
        raise ValueError(f"zero_power must be one of {actuators.ZERO_POWER}, got {zero_power!r}")
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"the input delay must be a non-negative number of seconds, got {delay!r}")
    if input_kind == "duty" and not (math.isfinite(voltage) and voltage > 0):
        raise ValueError(f"the supply voltage must be a positive number of volts, got {voltage!r}")
    if not (math.isfinite(integration_rate) and integration_rate > 0):
        raise ValueError(f"the integration rate must be a positive number of Hz, got {integration_rate!r}")
    if noise is not None and not isinstance(noise, SensorNoise):
        raise ValueError(f"noise must be a SensorNoise or None, got {type(noise).__name__}")
    h = 1.0 / integration_rate
    n = _steps_per(duration, h, f"the duration {duration:g} s")
    if hold == "zoh" and delay:
        _steps_per(delay, h, "the input delay of a zero-order-held input (hold 'zoh')")
    idx = log_times(n, rate, h, jitter, random_stream(seed, "jitter"))
    if idx.size < 2:
        raise ValueError(f"the log has {idx.size} sample in {duration:g} s at {rate:g} Hz; it needs at least 2")
    t_log = idx / float(integration_rate)  # [s], the grid time j h (written as j / rate: clean decimals)
    dtype = jnp.result_type(state0.pose)
    tau_design = np.asarray(controls.evaluate(design, jnp.asarray(t_log, dtype)), dtype=np.float64)
    phi_dot_ref = None
    if input_kind == "duty":
        ref = rollout(params, state0, design, h, n_steps=n, model=model, method=method)
        _check_finite_trajectory(ref, h)
        phi_dot_ref = np.asarray(ref.phi_dot, dtype=np.float64)[idx]
    u = design_inputs(input_kind, tau_design, phi_dot_ref, motor, voltage)
    stops = [(float(a), float(b)) for a, b in stops]
    if stops and hold == "function":
        raise ValueError("stops (a zero input on some rows) need a held input: hold 'zoh' or 'linear'")
    for a, b in stops:
        if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b <= duration):
            raise ValueError(f"a stop must be an interval 0 <= start < end <= {duration:g} s, got ({a:g}, {b:g})")
        u[(t_log >= a) & (t_log < b)] = 0.0
    if input_kind == "duty" and np.abs(u).max() > 1:
        k, j = np.unravel_index(int(np.argmax(np.abs(u))), u.shape)
        raise ValueError(
            f"the scenario needs a duty of {u[k, j]:.3g} on wheel {j + 1} at t = {t_log[k]:.3g} s (row {k + 1}) at "
            f"{voltage:g} V, outside [-1, 1]: raise the supply voltage or choose a gentler scenario"
        )
    if hold == "function":
        scale = 1.0 if input_kind == "tau" else 1.0 / (motor.gear_ratio * motor.k_t)
        command = DelayedInput(design, jnp.asarray(delay, dtype), jnp.asarray(0.0, dtype), jnp.asarray(scale, dtype))
    elif hold == "zoh":
        command = controls.Samples(jnp.asarray(step_inputs(t_log, u, delay, n, h), dtype))
    else:
        command = HeldInput(jnp.asarray(t_log, dtype), jnp.asarray(u, dtype), jnp.asarray(delay, dtype), hold)
    actuator = actuator_for(input_kind, motor, voltage, zero_power)
    traj = rollout(params, state0, actuators.drive(actuator, command), h, n_steps=n, model=model, method=method)
    _check_finite_trajectory(traj, h)
    groups = motion_groups(params, traj, record, idx)
    inputs = {"tau": {"tau": u}, "current": {"current": u},
              "duty": {"duty": u, "voltage": np.full(idx.size, float(voltage))}}[input_kind]
    motor_entry = {}
    if input_kind != "tau":
        motor_entry = motor.to_sidecar()
        if input_kind == "duty":
            motor_entry["zero_power"] = zero_power
    info = {
        "source": "mecjax.robot_logs.simulate_log",
        "truth": truth,
        "model": model,
        "method": method,
        "input_kind": input_kind,
        "delay": float(delay),
        "jitter": float(jitter),
        "rate_hz": float(rate),
        "integration_dt": h,
        "dt": h,
        "hold": None if hold == "function" else hold,
        "units": {"t": "s", "tau": "N m", "current": "A", "duty": "-", "voltage": "V", "phi": "rad",
                  "phi_dot": "rad/s", "pose": "m, m, rad", "twist": "m/s, m/s, rad/s", "yaw_rate": "rad/s",
                  "delay": "s"},
        "noise": None,
        "noise_seed": None,
        "seed": int(seed),
        "losses": losses_truth(params),
        "stops": [list(ab) for ab in stops],
    }
    if input_kind == "duty":
        info["voltage"] = float(voltage)
    info.update(meta or {})
    geometry = {k: truth[k] for k in ("R", "r", "s_x", "s_y", "g")}
    # the kinematics the log was made with (as mecjax.simulation.simulate_recording: no assumed gain)
    geometry["lateral_gain"] = float(params.lateral_gain)
    rec = Recording(t_log, geometry=geometry, meta=info, motor=motor_entry, **inputs, **groups)
    if noise is not None and not noise.is_zero:
        rec = apply_noise(rec, noise, int(seed))
    rec, _ = mark_stale(rec, stale, random_stream(seed, "stale"))
    return rec
