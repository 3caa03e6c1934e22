r"""The lumped parameters the models depend on, and the one mapping to and from :class:`~mecjax.RobotParams`.

With the geometry ``R, r, s_x, s_y, g`` known, both models depend on the
eight inertia and friction fields of :class:`~mecjax.RobotParams` only
through the linear coordinates

    q = [m_pc, I_pc, I_k, m_pc f],   m_pc = m_p + 4 m_k (3.7),  I_pc = I_pzp + 4 I_kzp (3.8),

(:mod:`identification.base_parameters`). Going back to a ``RobotParams``
needs a split of ``m_pc`` and ``I_pc`` into their parts, which neither model
sees: the parts given (e.g. a weighed ``m_p``), else the nominal split
:data:`NOMINAL_SPLIT` (``m_p = m_pc/2, m_k = m_pc/8``, ``I_pzp = I_pc/2,
I_kzp = I_pc/8``). Every estimator goes through :class:`LumpedParams` for
this, traced (inside ``jit``, ``jacfwd``) or not.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import jax.numpy as jnp

from mecjax.params import RobotParams

GEOMETRY = ("R", "r", "s_x", "s_y", "g", "lateral_gain")
# The split of the lumped mass and inertia used when their parts are not known:
# fractions (platform, one wheel) with platform + 4 wheel = 1.
NOMINAL_SPLIT = (0.5, 0.125)


@dataclasses.dataclass(frozen=True)
class LumpedParams:
    """The parameters the models depend on (SI units; floats or JAX scalars).

    Attributes:
        m_pc: total mass ``m_p + 4 m_k`` [kg].
        I_pc: total yaw inertia ``I_pzp + 4 I_kzp`` [kg m^2].
        I_k: wheel spin inertia [kg m^2].
        m_pc_f: ``m_pc f`` [kg m] (``N f = m_pc_f g / 4``).
        geometry: ``R, r, s_x, s_y`` [m], ``g`` [m/s^2] and optionally ``lateral_gain`` [-]
            (default 1; values may be traced).
        parts: known parts of the totals (``m_p`` or ``m_k``, ``I_pzp`` or ``I_kzp``);
            the others follow from the totals, unknown pairs get :data:`NOMINAL_SPLIT`.
        first_moments: ``None`` (the centre of mass at S), or ``(m_pc c_x, m_pc c_y)`` [kg m], the first
            moments of mass about S of the rigid model's centre-of-mass offset (``RobotParams.c_x, c_y``);
            linear in the models like ``q`` (least squares' ``com_offset``).
    """

    m_pc: Any
    I_pc: Any
    I_k: Any
    m_pc_f: Any
    geometry: Mapping
    parts: Mapping = dataclasses.field(default_factory=dict)
    first_moments: Any = None

    @property
    def f(self):
        """Rolling-friction coefficient ``f = m_pc_f / m_pc`` [m]."""
        return self.m_pc_f / self.m_pc

    def linear(self):
        """``q = [m_pc, I_pc, I_k, m_pc f]`` (4,) (a JAX array)."""
        return jnp.stack([jnp.asarray(self.m_pc), jnp.asarray(self.I_pc), jnp.asarray(self.I_k),
                          jnp.asarray(self.m_pc_f)])

    @classmethod
    def from_linear(cls, q, geometry: Mapping, parts: Mapping | None = None) -> "LumpedParams":
        """From ``q = [m_pc, I_pc, I_k, m_pc f]`` (4,) and the geometry (JAX-traceable).

        Args:
            q: (4,) linear coordinates [kg, kg m^2, kg m^2, kg m].
            geometry: mapping with ``R, r, s_x, s_y, g`` (and optionally ``lateral_gain``), or a (5,) or
                (6,) array in the order of :data:`GEOMETRY`.
            parts: known parts, see :attr:`parts`.

        Returns:
            :class:`LumpedParams`.
        """
        if not isinstance(geometry, Mapping):
            geometry = {k: geometry[i] for i, k in enumerate(GEOMETRY[:len(geometry)])}
        return cls(q[0], q[1], q[2], q[3], dict(geometry), dict(parts or {}))

    @classmethod
    def from_robot(cls, params: RobotParams) -> "LumpedParams":
        """The lumped parameters of a :class:`~mecjax.RobotParams` (its parts kept).

        Args:
            params: the robot.

        Returns:
            :class:`LumpedParams` with ``m_pc = m_p + 4 m_k``, ``I_pc = I_pzp + 4 I_kzp``, ``m_pc_f = m_pc f``.
        """
        from mecjax.params import com_offset, has_com_offset

        geometry = {k: getattr(params, k) for k in GEOMETRY}
        parts = {"m_p": params.m_p, "m_k": params.m_k, "I_pzp": params.I_pzp, "I_kzp": params.I_kzp}
        h = tuple(params.m_pc * c for c in com_offset(params)) if has_com_offset(params) else None
        return cls(params.m_pc, params.I_pc, params.I_k, params.m_pc * params.f, geometry, parts, h)

    def _split(self, total, a, b):
        if a in self.parts and b in self.parts:
            return self.parts[a], self.parts[b]
        if a in self.parts:
            return self.parts[a], (total - self.parts[a]) / 4.0
        if b in self.parts:
            return total - 4.0 * self.parts[b], self.parts[b]
        return NOMINAL_SPLIT[0] * total, NOMINAL_SPLIT[1] * total

    def to_robot(self) -> RobotParams:
        """A :class:`~mecjax.RobotParams` with these lumped parameters (JAX-traceable).

        Returns:
            ``RobotParams`` with the geometry, ``I_k``, ``f = m_pc_f / m_pc`` and the
            parts of ``m_pc``, ``I_pc`` (known ones, else :data:`NOMINAL_SPLIT`), and ``c_x, c_y =
            first_moments / m_pc`` when :attr:`first_moments` is given.
        """
        m_p, m_k = self._split(self.m_pc, "m_p", "m_k")
        I_pzp, I_kzp = self._split(self.I_pc, "I_pzp", "I_kzp")
        g = self.geometry
        return RobotParams(R=g["R"], r=g["r"], s_x=g["s_x"], s_y=g["s_y"], g=g["g"], m_p=m_p, m_k=m_k, I_k=self.I_k,
                           I_pzp=I_pzp, I_kzp=I_kzp, f=self.f, lateral_gain=g.get("lateral_gain", 1.0),
                           **({} if self.first_moments is None else
                              {"c_x": self.first_moments[0] / self.m_pc, "c_y": self.first_moments[1] / self.m_pc}))
