"""The baseline users would otherwise write: both models in NumPy, vectorised over the batch.

A deliberately independent implementation (straight from the paper's
equations (2.15), (3.27)-(3.29), (3.31)-(3.32) and the rigid model of
:mod:`mecjax.models.rigid`), written the efficient way: batch-last arrays so
every operation is one vectorised call over all robots, the constant
matrices (``M^-1``, the kinematic coefficients) computed once per rollout,
and the whole 11-component state advanced with a handful of array
operations per stage. The tests check it against :func:`mecjax.rollout`,
which makes it a cross-check as well as a baseline.
"""

from __future__ import annotations

import numpy as np

from . import workload


class NumpyRobots:
    """A batch of robots in NumPy.

    Args:
        values: field name -> (B,) parameter values (see :mod:`mecjax.params`).
        model: ``"paper"`` or ``"rigid"``.
        slope: slope of the smooth sign (4.2) [s/rad].
        dtype: NumPy float dtype of the computation.
    """

    def __init__(self, values: dict, model: str = "paper", slope: float = 10.0, dtype=np.float64):
        v = {k: np.asarray(x, dtype) for k, x in values.items()}
        self.model = model
        self.dtype = dtype
        rho = v["R"] + v["r"]
        L = v["s_x"] + v["s_y"]
        m_pc = v["m_p"] + 4 * v["m_k"]
        I_pc = v["I_pzp"] + 4 * v["I_kzp"]
        self.k = rho / 4  # J_od rows (2.16)-(2.18)
        self.k_L = rho / (4 * L)
        self.Nf = m_pc * v["g"] / 4 * v["f"]  # N f (3.47)
        self.half_slope = dtype(slope / 2)  # tanh(slope x / 2) = (4.2)
        if model == "paper":
            A = m_pc * rho**2 / 8
            B = I_pc * rho**2 / (16 * L**2)
            C = v["I_k"]
            d, e = A + B + C, A - B
            M = np.stack(
                [np.stack(row, -1) for row in ([d, -B, B, e], [-B, d, e, B], [B, e, d, -B], [e, B, -B, d])], -2
            )  # (B, 4, 4), (3.27)
            self.Minv = np.ascontiguousarray(np.linalg.inv(M).transpose(1, 2, 0))  # (4, 4, B)
        elif model == "rigid":
            self.inv_me = 1 / (m_pc + 4 * v["I_k"] / rho**2)
            self.inv_Ie = 1 / (I_pc + 4 * v["I_k"] * L**2 / rho**2)
            self.m_pc = m_pc
            self.inv_rho = 1 / rho
            self.L_rho = L / rho
        else:
            raise ValueError(f"model must be 'paper' or 'rigid', got {model!r}")

    def body_velocity(self, w):
        """``J_od phi_dot``: (3, B) from wheel speeds (4, B)."""
        p1, p2, p3, p4 = w
        return self.k * (p1 + p2 + p3 + p4), self.k * (-p1 + p2 + p3 - p4), self.k_L * (-p1 + p2 - p3 + p4)

    def wheel_acceleration(self, w, tau):
        """``phi_ddot`` (4, B) from wheel speeds (4, B) and torques (4,)."""
        Q = tau[:, None] - self.Nf * np.tanh(self.half_slope * w)
        if self.model == "paper":
            Mi = self.Minv
            return Mi[:, 0] * Q[0] + Mi[:, 1] * Q[1] + Mi[:, 2] * Q[2] + Mi[:, 3] * Q[3]
        q1, q2, q3, q4 = Q
        vx, vy, bd = self.body_velocity(w)
        ax = ((q1 + q2 + q3 + q4) * self.inv_rho + self.m_pc * bd * vy) * self.inv_me
        ay = ((-q1 + q2 + q3 - q4) * self.inv_rho - self.m_pc * bd * vx) * self.inv_me
        lb = self.L_rho * (self.L_rho * (-q1 + q2 - q3 + q4)) * self.inv_Ie  # L * beta_ddot / rho
        ax, ay = ax * self.inv_rho, ay * self.inv_rho
        return np.stack([ax - ay - lb, ax + ay + lb, ax + ay - lb, ax - ay + lb])

    def derivative(self, t, y):
        """``dy/dt`` (11, B) of the state ``y = [pose, phi, phi_dot]`` (11, B)."""
        w = y[7:11]
        vx, vy, bd = self.body_velocity(w)
        c, s = np.cos(y[2]), np.sin(y[2])
        dy = np.empty_like(y)
        dy[0] = c * vx - s * vy
        dy[1] = s * vx + c * vy
        dy[2] = bd
        dy[3:7] = w
        dy[7:11] = self.wheel_acceleration(w, workload.torque(t, np).astype(self.dtype))
        return dy

    def rollout(self, y0, dt: float, n_steps: int, method: str = "rk4", t0: float = 0.0):
        """The state (11, B) after ``n_steps`` steps of ``method`` from ``y0`` (11, B)."""
        y = np.array(y0, dtype=self.dtype)
        dt = self.dtype(dt)
        if method == "rk4":
            h2, h6 = dt / 2, dt / 6
            for k in range(n_steps):
                t = t0 + k * dt
                k1 = self.derivative(t, y)
                k2 = self.derivative(t + h2, y + h2 * k1)
                k3 = self.derivative(t + h2, y + h2 * k2)
                k4 = self.derivative(t + dt, y + dt * k3)
                y += h6 * (k1 + 2 * (k2 + k3) + k4)
        elif method == "semi_implicit_euler":
            for k in range(n_steps):
                t = t0 + k * dt
                w = y[7:11]
                w += dt * self.wheel_acceleration(w, workload.torque(t, np).astype(self.dtype))
                vx, vy, bd = self.body_velocity(w)
                c, s = np.cos(y[2]), np.sin(y[2])
                y[0] += dt * (c * vx - s * vy)
                y[1] += dt * (s * vx + c * vy)
                y[2] += dt * bd
                y[3:7] += dt * w
        else:
            raise ValueError(f"method must be 'rk4' or 'semi_implicit_euler', got {method!r}")
        return y


def initial_state(batch: int, dtype=np.float64):
    """``batch`` robots at rest at the origin: (11, B) zeros."""
    return np.zeros((11, batch), dtype)
