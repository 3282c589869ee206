"""Result of a simulation: named arrays, the summary, shapes for the 3D view, CSV/JSON export."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .scenario import Scenario

CSV_COLUMNS = ("t_s", "length_m", "n_links", "tip_x_m", "tip_y_m", "root_moment_Nm")

# Largest link rotation (rad) up to which linear results are trusted without a flag: the smallest
# rotation at which linear and nonlinear peaks were seen to differ by 5 % (0.365 rad, retraction;
# 1 % from 0.19 rad), generated table in docs/nonlinear.md by benchmarks/nonlinear_calibration.py.
LINEAR_VALIDITY_ROTATION_RAD = 0.36


def _links(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x_k - x_k+1, y_k - y_k+1) of the links P_k P_k+1 at each time, shape (T, n_max), NaN beyond n
    and in the last column: differences along the flattened rows (contiguous, faster than on the
    strided views), the one across a row's end replaced by NaN."""
    out = []
    for a in (np.ascontiguousarray(x, float), np.ascontiguousarray(y, float)):
        flat = a.ravel()
        d = np.empty_like(flat)
        np.subtract(flat[:-1], flat[1:], out=d[:-1])
        d = d.reshape(a.shape)
        d[:, -1:] = np.nan
        out.append(d)
    return out[0], out[1]


def link_rotations(x, y, n_links, link_length: float) -> np.ndarray:
    """Largest link angle to b3 at each time of the particle deflections x, y (T, n_max; NaN beyond n),
    rad: max over the links P_k P_k+1 (k < n) and P_n P_n+1 (P_n+1 on the axis) of atan(length in x-y / L)."""
    dx, dy = _links(x, y)
    inner = np.fmax.reduce(np.hypot(dx, dy), axis=1, initial=0.0)
    last = np.arange(len(x)), np.asarray(n_links) - 1
    root = np.hypot(np.asarray(x)[last], np.asarray(y)[last])
    return np.arctan(np.fmax(inner, root) / link_length)


#: Relative margin on the squared link lengths within which a time is a candidate for the peak link
#: rotation: 1e10 times the error of x^2 + y^2 against hypot (a few ulp).
PEAK_CANDIDATE_MARGIN = 1e-6


def peak_link_rotation(x, y, n_links, link_length: float) -> tuple[float, int]:
    """(max, first index of it) of ``link_rotations(x, y, n_links, L)``, the same floats, computed at
    the times that can hold it only: those with a link whose squared length x^2 + y^2 is within
    PEAK_CANDIDATE_MARGIN of the largest (a sweep needs the peak, not the series; 3x faster). The
    whole series is computed where that selection is not sure to hold every time with the peak
    value: no deflection at all, a non-finite one, or angles near 90 degrees (atan flat)."""
    x, y = np.ascontiguousarray(x, float), np.ascontiguousarray(y, float)
    n_links = np.asarray(n_links)
    T, m = x.shape
    fx, fy = x.ravel(), y.ravel()
    s, sy = np.empty(x.size), np.empty(x.size)  # squared lengths of the links along the flattened rows
    for d, f in ((s, fx), (sy, fy)):
        d[-1] = np.nan  # no link after the last particle: NaN, not the buffer's garbage (which could overflow)
        np.subtract(f[:-1], f[1:], out=d[:-1])
        np.multiply(d, d, out=d)
    s += sy
    s[m - 1 :: m] = np.nan  # across a row's end
    root = np.arange(T) * m + n_links - 1
    rx, ry = fx[root], fy[root]
    s_root = rx * rx + ry * ry
    top = max(np.fmax.reduce(s, initial=0.0), np.fmax.reduce(s_root, initial=0.0))
    # the links are finite exactly where they should be (k < n - 1): no NaN or inf hidden by a NaN
    finite = np.count_nonzero(s == s) == int(np.sum(n_links - 1)) and not np.isnan(s_root).any()
    if finite and 0.0 < top <= (1e3 * link_length) ** 2:
        cut = top * (1.0 - PEAK_CANDIDATE_MARGIN) - 1e-300
        rows = np.union1d(np.flatnonzero(s >= cut) // m, np.flatnonzero(s_root >= cut))
        values = link_rotations(x[rows], y[rows], n_links[rows], link_length)
    else:
        rows = np.arange(T)
        values = link_rotations(x, y, n_links, link_length)
    j = int(np.argmax(values))
    return float(values[j]), int(rows[j])


@dataclass
class Result:
    scenario: Scenario
    t: np.ndarray  # s
    length: np.ndarray  # outside length l, m
    n_links: np.ndarray  # free particles n in the current stage
    d: np.ndarray  # distance O to P_{n+1}, m
    tip_x: np.ndarray  # x_1, m (Eq. 28)
    tip_y: np.ndarray  # y_1, m (Eq. 29)
    root_moment_1: np.ndarray  # M1, N m (Eq. 31)
    root_moment_2: np.ndarray  # M2, N m (Eq. 32)
    q: np.ndarray  # (T, nu) modal coordinates (empty for the nonlinear model)
    qdot: np.ndarray
    x_particles: np.ndarray  # (T, n_max) x_1..x_n, NaN beyond n
    y_particles: np.ndarray
    omega: np.ndarray  # (T, 3) rad/s
    switch_times: np.ndarray
    deployment_duration: float
    link_length: float
    exit_offset: float
    model: str = "linear"
    method: str = "fast"
    compute_time_s: float = 0.0
    notes: list = field(default_factory=list)
    # The continuous beam (model "continuum"): its shape samples are spaced l(t)/n, not L, and its
    # validity measure is the beam's largest slope (docs/model.md, "The continuous beam").
    sample_spacing: np.ndarray | None = None  # (T,) m
    slope: np.ndarray | None = None  # (T,) rad
    summary_extra: dict = field(default_factory=dict)  # added to the summary (a chain's beam comparison)

    @cached_property
    def root_moment(self) -> np.ndarray:
        """M = sqrt(M1^2 + M2^2) (Eq. 30)."""
        return np.hypot(self.root_moment_1, self.root_moment_2)

    @cached_property
    def link_rotation(self) -> np.ndarray:
        """Largest link angle to b3 at each time, rad: max_k atan(|(x_k, y_k) - (x_{k+1}, y_{k+1})| / L);
        for the beam its largest slope atan(|(x', y')|)."""
        if self.slope is not None:
            return self.slope
        return link_rotations(self.x_particles, self.y_particles, self.n_links, self.link_length)

    def _peak_link_rotation(self) -> tuple[float, int]:
        """The largest link rotation and the first output index where ``link_rotation`` takes it."""
        if self.slope is not None or "link_rotation" in self.__dict__:
            a = self.link_rotation
            i = int(np.argmax(a))
            return float(a[i]), i
        return peak_link_rotation(self.x_particles, self.y_particles, self.n_links, self.link_length)

    def shape(self, i: int) -> np.ndarray:
        """Positions (n+2, 3) of P_1..P_{n+2} in b1 b2 b3 at output i; z from the exact link constraint."""
        n = int(self.n_links[i])
        spacing = self.link_length if self.sample_spacing is None else float(self.sample_spacing[i])
        x = np.concatenate([self.x_particles[i, :n], [0.0, 0.0]])
        y = np.concatenate([self.y_particles[i, :n], [0.0, 0.0]])
        z = np.empty(n + 2)
        z[n] = self.d[i]
        z[n + 1] = self.d[i] - spacing
        for k in range(n - 1, -1, -1):
            gap = spacing**2 - (x[k] - x[k + 1]) ** 2 - (y[k] - y[k + 1]) ** 2
            z[k] = z[k + 1] + np.sqrt(max(gap, 0.0))
        return np.column_stack([x, y, z])

    @cached_property
    def summary(self) -> dict:
        allowable = self.scenario.boom["allowable_root_moment_Nm"]

        def peak(a):
            i = int(np.argmax(np.abs(a)))
            return float(abs(a[i])), float(self.t[i])

        px, tx = peak(self.tip_x)
        py, ty = peak(self.tip_y)
        pm, tm = peak(self.root_moment)
        pr, i_rot = self._peak_link_rotation()
        trot = float(self.t[i_rot])
        tip = np.hypot(self.tip_x, self.tip_y)
        ptip, ttip = peak(tip)
        flags = []
        if pm > allowable:
            flags.append(f"peak root moment {pm:.4g} N m exceeds the allowable {allowable:g} N m at t = {tm:.1f} s")
        if pr > LINEAR_VALIDITY_ROTATION_RAD and self.model == "linear":
            flags.append(f"largest link rotation {pr:.3g} rad at t = {trot:.1f} s is beyond the linear model's "
                         f"validity ({LINEAR_VALIDITY_ROTATION_RAD} rad): check with model = nonlinear")
        if pr > LINEAR_VALIDITY_ROTATION_RAD and self.model == "continuum":
            flags.append(f"largest slope of the beam {pr:.3g} rad at t = {trot:.1f} s is beyond the linear "
                         f"theory's validity ({LINEAR_VALIDITY_ROTATION_RAD} rad): check with model = nonlinear")
        if len(self.switch_times) and self.model == "linear" and self.method in ("fast", "reference"):
            near = np.min(np.abs(self.switch_times[:, None] - tm)) if len(self.switch_times) else np.inf
            if near <= 2 * float(self.scenario.data["output"]["dt_s"]):
                flags.append("peak root moment occurs at a stage switch, where the re-projection (Eqs. 21-25) "
                             "makes M jump slightly: a model property, read it with care")
        return {
            "peak_tip_x_m": px, "peak_tip_x_time_s": tx,
            "peak_tip_y_m": py, "peak_tip_y_time_s": ty,
            "peak_tip_deflection_m": ptip, "peak_tip_deflection_time_s": ttip,
            "peak_root_moment_Nm": pm, "peak_root_moment_time_s": tm,
            "allowable_root_moment_Nm": allowable,
            "root_moment_ratio": pm / allowable,
            "peak_link_rotation_rad": pr, "peak_link_rotation_time_s": trot,
            "linear_validity_limit_rad": LINEAR_VALIDITY_ROTATION_RAD,
            "linear_valid": bool(pr <= LINEAR_VALIDITY_ROTATION_RAD or self.model == "nonlinear"),
            "deployment_duration_s": self.deployment_duration,
            "simulated_time_s": float(self.t[-1]),
            "final_length_m": float(self.length[-1]),
            "stage_switches": int(len(self.switch_times)),
            "model": self.model, "method": self.method,
            "compute_time_s": self.compute_time_s,
            "flags": flags + list(self.notes),
            **self.summary_extra,
            **self._discretization_error(ptip, pm),
        }

    def _discretization_error(self, ptip: float, pm: float) -> dict:
        """chain / beam - 1 on the peaks, when the continuous beam's peaks on this scenario are known."""
        beam_tip = self.summary_extra.get("beam_peak_tip_deflection_m")
        beam_m = self.summary_extra.get("beam_peak_root_moment_Nm")
        if beam_tip is None or beam_m is None:
            return {}
        ratio = lambda a, b: a / b - 1 if b > 0 else None  # noqa: E731  (no deflection at all: undefined)
        return {"discretization_error": {"tip_deflection": ratio(ptip, beam_tip), "root_moment": ratio(pm, beam_m)}}

    def table(self) -> dict[str, np.ndarray]:
        return {"t_s": self.t, "length_m": self.length, "n_links": self.n_links, "tip_x_m": self.tip_x,
                "tip_y_m": self.tip_y, "root_moment_Nm": self.root_moment}

    def to_csv(self, path=None) -> str:
        """CSV with columns CSV_COLUMNS; floats written with repr precision (round-trips exactly)."""
        buf = io.StringIO()
        buf.write(",".join(CSV_COLUMNS) + "\n")
        cols = self.table()
        for i in range(len(self.t)):
            buf.write(",".join(str(int(cols[c][i])) if c == "n_links" else repr(float(cols[c][i]))
                               for c in CSV_COLUMNS) + "\n")
        text = buf.getvalue()
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
        return text

    def summary_json(self) -> str:
        return json.dumps(self.summary, indent=2)
