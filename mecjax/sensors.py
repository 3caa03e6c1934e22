"""Sensor models: what a real robot's logs add to the true signals.

:class:`SensorNoise` describes the sensors; :func:`apply_noise` turns a
noise-free :class:`~mecjax.recording.Recording` into a measured one:

- torques: Gaussian noise with standard deviation
  ``sqrt(torque_sd^2 + (torque_sd_rel * rms(tau))^2)`` [N m], where
  ``rms(tau)`` is the root mean square of all the clean torque samples (all
  wheels together);
- wheel angles: quantised by an encoder with ``encoder_counts`` counts per
  revolution, ``phi_q = 2 pi / counts * round(phi / (2 pi / counts))``
  (the nearest count: an error uniform in ``+-pi / counts``);
- wheel speeds: Gaussian noise ``speed_sd`` [rad/s];
- pose: Gaussian noise ``pose_sd = (sd_x [m], sd_y [m], sd_beta [rad])``;
- odometry twist: Gaussian noise ``twist_sd = (sd_v_x [m/s], sd_v_y [m/s],
  sd_beta_dot [rad/s])``; gyro yaw rate: Gaussian noise ``yaw_rate_sd`` [rad/s];
- motor currents: Gaussian noise ``current_sd`` [A]; supply voltage
  reading: Gaussian noise ``voltage_sd`` [V] (the duty cycles, being
  commanded, are logged exactly);
- roller ripple: a mecanum wheel with ``n_rollers`` rollers adds a torque
  ripple ``roller_ripple sin(n_rollers phi_i + theta_i)`` [N m] to wheel
  ``i``'s torque reading, at the roller-passing frequency
  ``n_rollers |phi_dot| / (2 pi)``, with a random phase ``theta_i`` (needs
  the true wheel angles ``phi`` in the recording). The motion does not
  feel it: it is what an identification's filter must remove without bias.

Each channel draws from its own stream of a ``numpy`` ``SeedSequence``,
so the same seed gives the same noise, and changing one channel's level
does not change another channel's realisation.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .recording import Recording

__all__ = ["SensorNoise", "apply_noise", "quantize_angle", "make_rng"]

# One random stream per channel, in this order (new channels are appended, so that an old
# channel's realisation for a given seed never changes).
_CHANNELS = ("tau", "phi_dot", "pose", "ripple", "twist", "yaw_rate", "current", "voltage")


def _is_real(x) -> bool:
    """A real number (not a bool, not text), finite or not, within float range."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        return False
    try:
        float(x)
    except OverflowError:
        return False
    return True


def _is_count(x) -> bool:
    """A positive integer (an integer-valued float such as 4096.0 counts)."""
    return _is_real(x) and math.isfinite(x) and x >= 1 and float(x).is_integer()


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """Noise levels of the robot's sensors (all zero: perfect sensors).

    Attributes:
        torque_sd: absolute torque noise standard deviation [N m].
        torque_sd_rel: torque noise standard deviation as a fraction of the
            RMS of the clean torques (e.g. 0.02 for 2 %); combined with
            ``torque_sd`` as independent variances.
        encoder_counts: encoder resolution [counts/rev] (quantises ``phi``
            to steps of ``2 pi / encoder_counts``), or ``None`` for none.
        speed_sd: wheel speed noise standard deviation [rad/s].
        pose_sd: pose noise standard deviations ``(x [m], y [m], beta [rad])``
            (a single number applies to all three).
        roller_ripple: amplitude of the roller-passing torque ripple [N m].
        n_rollers: rollers per wheel (the ripple's order in ``phi``).
        twist_sd: odometry twist noise standard deviations ``(v_x [m/s],
            v_y [m/s], beta_dot [rad/s])`` (a single number applies to all three).
        yaw_rate_sd: gyro yaw-rate noise standard deviation [rad/s].
        current_sd: motor current noise standard deviation [A].
        voltage_sd: supply voltage reading noise standard deviation [V].
    """

    torque_sd: float = 0.0
    torque_sd_rel: float = 0.0
    encoder_counts: int | None = None
    speed_sd: float = 0.0
    pose_sd: tuple = (0.0, 0.0, 0.0)
    roller_ripple: float = 0.0
    n_rollers: int = 8
    twist_sd: tuple = (0.0, 0.0, 0.0)
    yaw_rate_sd: float = 0.0
    current_sd: float = 0.0
    voltage_sd: float = 0.0

    def __post_init__(self):
        if not _is_count(self.n_rollers):
            raise ValueError(f"SensorNoise.n_rollers must be a positive integer, got {self.n_rollers!r}")
        object.__setattr__(self, "n_rollers", int(self.n_rollers))
        for name in ("torque_sd", "torque_sd_rel", "speed_sd", "roller_ripple", "yaw_rate_sd", "current_sd",
                     "voltage_sd"):
            value = getattr(self, name)
            if not _is_real(value) or not math.isfinite(value):
                raise ValueError(f"SensorNoise.{name} must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"SensorNoise.{name} must be non-negative, got {value!r}")
            object.__setattr__(self, name, float(value))
        counts = self.encoder_counts
        if counts is not None:
            if not _is_count(counts):
                raise ValueError(f"SensorNoise.encoder_counts must be a positive integer [counts/rev] or None, got {counts!r}")
            object.__setattr__(self, "encoder_counts", int(counts))
        for name, columns in (("pose_sd", "(x [m], y [m], beta [rad])"),
                              ("twist_sd", "(v_x [m/s], v_y [m/s], beta_dot [rad/s])")):
            given = getattr(self, name)
            sd = (given, given, given) if np.ndim(given) == 0 else tuple(given)
            if len(sd) != 3:
                raise ValueError(f"SensorNoise.{name} must be one number or {columns}, got {given!r}")
            for i, v in enumerate(sd):
                if not (_is_real(v) and math.isfinite(v) and v >= 0):
                    raise ValueError(f"SensorNoise.{name}[{i}] must be finite and non-negative, got {v!r}")
            object.__setattr__(self, name, tuple(float(v) for v in sd))

    @classmethod
    def realistic(cls) -> "SensorNoise":
        """The issue's reference sensors: torque noise 2 % of the RMS torque,
        4096-count encoders, exact speeds and pose."""
        return cls(torque_sd_rel=0.02, encoder_counts=4096)

    @property
    def is_zero(self) -> bool:
        """Whether these sensors are perfect (no noise, no quantisation)."""
        return (
            self.torque_sd == 0
            and self.torque_sd_rel == 0
            and self.encoder_counts is None
            and self.speed_sd == 0
            and not any(self.pose_sd)
            and self.roller_ripple == 0
            and not any(self.twist_sd)
            and self.yaw_rate_sd == 0
            and self.current_sd == 0
            and self.voltage_sd == 0
        )

    def to_dict(self) -> dict:
        """Field name -> value (JSON-friendly)."""
        d = dataclasses.asdict(self)
        d["pose_sd"] = list(self.pose_sd)
        d["twist_sd"] = list(self.twist_sd)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SensorNoise":
        """Inverse of :meth:`to_dict`."""
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"SensorNoise: unknown field(s) {sorted(unknown)}")
        return cls(**d)

    def torque_sd_for(self, tau) -> float:
        """The total torque noise standard deviation [N m] for clean torques ``tau``."""
        rms = float(np.sqrt(np.mean(np.square(np.asarray(tau, dtype=np.float64)))))
        return math.hypot(self.torque_sd, self.torque_sd_rel * rms)


def quantize_angle(phi, counts: int) -> np.ndarray:
    """Wheel angles [rad] as read by an encoder of ``counts`` counts/rev:
    the nearest multiple of ``2 pi / counts``.

    Args:
        phi: wheel angles [rad], any shape (e.g. (N, 4)).
        counts: encoder counts per wheel revolution.

    Returns:
        float64 array of the shape of ``phi`` [rad]: ``round(phi / q) q`` with
        ``q = 2 pi / counts``.
    """
    step = 2.0 * math.pi / counts
    return np.round(np.asarray(phi, dtype=np.float64) / step) * step


def make_rng(key_or_seed, n_streams: int = len(_CHANNELS)) -> list[np.random.Generator]:
    """Independent generators from an ``int`` seed, a ``numpy`` Generator or
    SeedSequence, or a ``jax.random`` key.

    Args:
        key_or_seed: an ``int`` seed, a :class:`numpy.random.Generator` (its
            children are spawned), a :class:`numpy.random.SeedSequence`, or a
            ``jax.random`` key (typed, or raw ``uint32`` key data).
        n_streams: how many generators (default one per noise channel:
            torque, wheel speed, pose, ripple, twist, yaw rate, current,
            voltage; the first ``k`` of ``n`` streams do not depend on ``n``).

    Returns:
        list of ``n_streams`` independent :class:`numpy.random.Generator`.

    Raises:
        ValueError: if ``key_or_seed`` is none of the above (e.g. a ``bool``).
    """
    if isinstance(key_or_seed, np.random.Generator):
        return list(key_or_seed.spawn(n_streams))
    if isinstance(key_or_seed, np.random.SeedSequence):
        seq = key_or_seed
    elif isinstance(key_or_seed, (int, np.integer)) and not isinstance(key_or_seed, bool):
        if key_or_seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {int(key_or_seed)}")
        seq = np.random.SeedSequence(int(key_or_seed))
    elif hasattr(key_or_seed, "dtype") and hasattr(key_or_seed, "shape"):
        import jax

        key = key_or_seed
        if not jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.wrap_key_data(np.asarray(key, dtype=np.uint32))
        seq = np.random.SeedSequence(np.asarray(jax.random.key_data(key), dtype=np.uint32).ravel().tolist())
    else:
        raise ValueError(f"seed must be an int, a numpy Generator/SeedSequence or a jax.random key, got {key_or_seed!r}")
    return [np.random.default_rng(s) for s in seq.spawn(n_streams)]


def apply_noise(rec: Recording, noise: SensorNoise, key_or_seed=0) -> Recording:
    """The recording as the given sensors would measure it.

    ``t``, the geometry and the duty cycles are unchanged; ``tau``, ``phi``,
    ``phi_dot``, ``pose``, ``twist``, ``yaw_rate``, ``current`` and
    ``voltage`` get the noise described by ``noise`` (fields the recording
    lacks are skipped); ``meta["noise"]`` and ``meta["noise_seed"]`` record
    the settings. Zero noise returns the data unchanged.

    Args:
        rec: the clean recording.
        noise: the sensors.
        key_or_seed: ``int`` seed, ``numpy`` Generator/SeedSequence, or
            ``jax.random`` key.

    Returns:
        A new :class:`~mecjax.recording.Recording`.

    Examples:
        >>> import numpy as np
        >>> from mecjax.recording import Recording
        >>> rec = Recording(np.arange(3.0), np.ones((3, 4)), phi=np.full((3, 4), 0.1))
        >>> noisy = apply_noise(rec, SensorNoise(encoder_counts=4), 0)
        >>> float(noisy.phi[0, 0])
        0.0
    """
    if not isinstance(noise, SensorNoise):
        raise ValueError(f"noise must be a SensorNoise, got {type(noise).__name__}")
    rngs = dict(zip(_CHANNELS, make_rng(key_or_seed)))
    with np.errstate(over="ignore"):  # an overflow is reported below, naming the setting
        changes = _noisy(rec, noise, rngs)
    for name, value in changes.items():
        if not np.all(np.isfinite(value)):
            field = {"tau": "torque_sd, torque_sd_rel or roller_ripple", "phi_dot": "speed_sd", "pose": "pose_sd",
                     "twist": "twist_sd", "yaw_rate": "yaw_rate_sd", "current": "current_sd",
                     "voltage": "voltage_sd"}.get(name)
            raise ValueError(
                f"SensorNoise: the noise on {name} is not finite: {field} is too large for float64 "
                f"(got {noise.to_dict()})"
            )
    meta = dict(rec.meta)
    meta["noise"] = noise.to_dict()
    if rec.tau is not None:
        meta["noise"]["torque_sd_total"] = noise.torque_sd_for(rec.tau)
    seed = key_or_seed if isinstance(key_or_seed, (int, np.integer)) and not isinstance(key_or_seed, bool) else None
    meta["noise_seed"] = None if seed is None else int(seed)
    return rec.replace(meta=meta, **changes)


def _noisy(rec, noise, rngs) -> dict:
    """The measured arrays that differ from ``rec``'s (field -> array)."""
    changes = {}
    if rec.tau is not None:
        sd_tau = noise.torque_sd_for(rec.tau)
        tau = rec.tau
        if sd_tau > 0:
            tau = tau + rngs["tau"].normal(0.0, sd_tau, rec.tau.shape)
        if noise.roller_ripple > 0:
            if rec.phi is None:
                raise ValueError("SensorNoise.roller_ripple needs the wheel angles phi in the recording (record 'phi')")
            theta = rngs["ripple"].uniform(0.0, 2.0 * math.pi, 4)
            tau = tau + noise.roller_ripple * np.sin(noise.n_rollers * rec.phi + theta)
        if tau is not rec.tau:
            changes["tau"] = tau
    elif noise.torque_sd > 0 or noise.torque_sd_rel > 0 or noise.roller_ripple > 0:
        raise ValueError(
            f"SensorNoise: torque_sd, torque_sd_rel and roller_ripple apply to torque readings, but this recording's "
            f"input is {rec.input_kind} (use current_sd for currents, voltage_sd for the supply voltage)"
        )
    if rec.phi is not None and noise.encoder_counts is not None:
        changes["phi"] = quantize_angle(rec.phi, noise.encoder_counts)
    if rec.phi_dot is not None and noise.speed_sd > 0:
        changes["phi_dot"] = rec.phi_dot + rngs["phi_dot"].normal(0.0, noise.speed_sd, rec.phi_dot.shape)
    if rec.pose is not None and any(noise.pose_sd):
        changes["pose"] = rec.pose + rngs["pose"].normal(0.0, 1.0, rec.pose.shape) * np.asarray(noise.pose_sd)
    if rec.twist is not None and any(noise.twist_sd):
        changes["twist"] = rec.twist + rngs["twist"].normal(0.0, 1.0, rec.twist.shape) * np.asarray(noise.twist_sd)
    if rec.yaw_rate is not None and noise.yaw_rate_sd > 0:
        changes["yaw_rate"] = rec.yaw_rate + rngs["yaw_rate"].normal(0.0, noise.yaw_rate_sd, rec.yaw_rate.shape)
    if rec.current is not None and noise.current_sd > 0:
        changes["current"] = rec.current + rngs["current"].normal(0.0, noise.current_sd, rec.current.shape)
    if rec.voltage is not None and noise.voltage_sd > 0:
        changes["voltage"] = rec.voltage + rngs["voltage"].normal(0.0, noise.voltage_sd, rec.voltage.shape)
    return changes
