"""Angular velocity of the base B in N (Eq. 7), omega(t) and its derivative, in b1 b2 b3.

- constant: omega(t) = w.
- spinup (Eq. 33, generalised to any final vector w and rise time Tr):
  omega(t) = w/Tr [t - Tr/(2 pi) sin(2 pi t/Tr)] for t <= Tr, then w;
  omega_dot = w/Tr [1 - cos(2 pi t/Tr)]. Eq. 33 is w = 0.125 deg/s b1 (0.0021815 rad/s), Tr = 300 s.
- table: piecewise-cubic (PCHIP: no overshoot, continuous omega_dot) through the rows, held constant
  outside the table (omega_dot = 0 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .shared import SharedStore


@dataclass(frozen=True)
class SpinHistory:
    kind: str
    omega_final: np.ndarray
    rise_time: float
    table_t: np.ndarray
    table_omega: np.ndarray

    @classmethod
    def from_spin(cls, spin: dict) -> "SpinHistory":
        return cls(spin["kind"], np.asarray(spin["omega_rad_s"], float), float(spin["rise_time_s"]),
                   np.asarray(spin["table_t_s"], float), np.asarray(spin["table_omega_rad_s"], float).reshape(-1, 3))

    @property
    def breakpoints(self) -> np.ndarray:
        """Times where omega_dot is not smooth: integration steps end there."""
        if self.kind == "spinup":
            return np.array([self.rise_time])
        if self.kind == "table":
            return self.table_t
        return np.zeros(0)

    def ramp(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r(t), r'(t)) with omega = r w and omega_dot = r' w (Eq. 33 for a spin-up), for the constant
        and spin-up kinds: the same for every final vector w of one kind and rise time."""
        if self.kind == "constant":
            return np.ones(t.shape), np.zeros(t.shape)
        Tr = self.rise_time
        tc = np.clip(t, 0.0, Tr)
        ramp = (tc - Tr / (2 * math.pi) * np.sin(2 * math.pi * tc / Tr)) / Tr
        ramp_rate = np.where((t >= 0) & (t < Tr), (1 - np.cos(2 * math.pi * tc / Tr)) / Tr, 0.0)
        return ramp, ramp_rate

    @property
    def settled_time(self) -> float:
        """Time after which omega is constant and omega_dot = 0 (the end of the ramp or the table)."""
        if self.kind == "spinup":
            return self.rise_time
        if self.kind == "table":
            return float(self.table_t[-1])
        return 0.0

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(omega, omega_dot), each of shape t.shape + (3,)."""
        t = np.asarray(t, float)
        if self.kind != "table":
            ramp, ramp_rate = self.ramp(t)
            return ramp[..., None] * self.omega_final, ramp_rate[..., None] * self.omega_final
        interp = _pchip(self.table_t.tobytes(), self.table_omega.tobytes())
        tc = np.clip(t, self.table_t[0], self.table_t[-1])
        inside = (t >= self.table_t[0]) & (t <= self.table_t[-1])
        return interp(tc), np.where(inside[..., None], interp.derivative()(tc), 0.0)


_PCHIP = SharedStore(64)  # interpolants by table


def _pchip(t_bytes: bytes, w_bytes: bytes):
    def make():
        # imported on first use: scipy.interpolate loads scipy.optimize, which doubled the time of
        # ``import wispsim`` (docs/performance.md); only spin tables need it
        from scipy.interpolate import PchipInterpolator

        t = np.frombuffer(t_bytes)
        return PchipInterpolator(t, np.frombuffer(w_bytes).reshape(t.size, 3), axis=0)

    return _PCHIP.get((t_bytes, w_bytes), make)
