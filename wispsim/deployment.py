"""Outside length l(t), its rate and acceleration; stage switch times.

Profiles (speed s(t) >= 0 along the direction of the operation, tau = t + offset):
- paper extrusion, Eq. 34:  s = v [1 - (tau/T)^3]
- paper retraction, Eq. 35: s = v [1 - ((T - tau)/T)^3]
- smooth: s = v sin^2(pi t / D), v = 2 (l_f - l_0) / D (zero speed and acceleration at both ends)

With the paper's timing (``paper_offset_s = null``) the retraction starts at tau = 0 (zero speed)
and the extrusion is its time reverse (offset T - D, so it ends at zero speed): both cover
135 m in ~1390 s, matching the paper's "1387 s" (docs/model.md; the printed Eq. 34 started at t = 0
would take ~1140 s). After the deployment ends the length is held (ds = dds = 0).

Stages (docs/model.md): with exit offset r and outside length l = d - r + nL, stage n has
d in [r, r + L]. Extrusion switches n -> n+1 when l crosses (n+1)L; retraction switches n -> n-1
when l crosses nL. Only crossings strictly inside (0, t_end) switch, so a deployment that ends on
a multiple of L ends with d = r + L (extrusion) or d = r (retraction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .scenario import SMOOTH_DEFAULT_DURATION_S


class DeploymentError(ValueError):
    def __init__(self, field_name: str, message: str):
        self.field = field_name
        super().__init__(message)


# Integer powers of arrays as products: numpy's ``x ** 3`` and ``x ** 4`` call pow() per element
# (7x the time of the products; the paper profile is evaluated at every step and output).
# The profile time enters as a fraction of T (u below): T^3 itself underflows for T_max < 1e-103 s.
def _paper_distance(t, v, T, offset, retract):
    """Distance covered by time t: closed-form integral of Eq. 34 / Eq. 35."""
    if retract:
        u0, u = (T - offset) / T, (T - (offset + t)) / T
        return v * (t - T * ((u0 * u0) ** 2 - (u * u) ** 2) / 4)
    u0, u = offset / T, (offset + t) / T
    return v * (t - T * ((u * u) ** 2 - (u0 * u0) ** 2) / 4)


def _paper_speed(t, v, T, offset, retract):
    u = ((T - (offset + t)) if retract else (offset + t)) / T
    return v * (1 - u * u * u)


def _paper_accel(t, v, T, offset, retract):
    u = ((T - (offset + t)) if retract else (offset + t)) / T
    return (3 * v / T) * u * u if retract else (-3 * v / T) * u * u


@dataclass
class DeploymentPlan:
    operation: str
    initial_length: float
    final_length: float
    link_length: float | None  # None: the plan of a model without stages (no switch times, n = 0)
    t_end: float  # end of the deployment (0 for fixed)
    profile: str
    v: float  # v_max (paper) or peak speed (smooth)
    t_max: float
    offset: float
    switch_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_initial: int = 1

    @property
    def sign(self) -> float:
        return {"extrude": 1.0, "retract": -1.0, "fixed": 0.0}[self.operation]

    @property
    def n_final(self) -> int:
        step = 1 if self.operation == "extrude" else -1
        return self.n_initial + step * len(self.switch_times)

    @property
    def n_min(self) -> int:
        return min(self.n_initial, self.n_final)

    @property
    def n_max(self) -> int:
        return max(self.n_initial, self.n_final)

    @property
    def min_length(self) -> float:
        return min(self.initial_length, self.final_length)

    @property
    def max_length(self) -> float:
        return max(self.initial_length, self.final_length)

    def distance(self, t):
        return self._distance(np.clip(np.asarray(t, float), 0.0, self.t_end))

    def _distance(self, t: np.ndarray) -> np.ndarray:
        """``distance`` at times already in [0, t_end] (callers that clipped them, the bisection)."""
        if self.operation == "fixed":
            return np.zeros_like(t)
        if self.profile == "paper":
            return _paper_distance(t, self.v, self.t_max, self.offset, self.operation == "retract")
        D = self.t_end
        return self.v * (t / 2 - D / (4 * math.pi) * np.sin(2 * math.pi * t / D))

    def kinematics(self, t):
        """(l, l_dot, l_ddot) at times t (arrays). l is the outside length."""
        t = np.asarray(t, float)
        inside = (t >= 0) & (t < self.t_end)
        tc = np.clip(t, 0.0, self.t_end)
        length = self.initial_length + self.sign * self._distance(tc)
        if self.operation == "fixed":
            zero = np.zeros_like(t)
            return length, zero, zero
        if self.profile == "paper":
            retract = self.operation == "retract"
            speed = _paper_speed(tc, self.v, self.t_max, self.offset, retract)
            accel = _paper_accel(tc, self.v, self.t_max, self.offset, retract)
        else:
            w = math.pi / self.t_end
            speed = self.v * np.sin(w * tc) ** 2
            accel = self.v * w * np.sin(2 * w * tc)
        return length, np.where(inside, self.sign * speed, 0.0), np.where(inside, self.sign * accel, 0.0)

    def stage(self, t):
        """Number of free particles n at times t (after any switch at exactly t)."""
        t = np.asarray(t, float)
        passed = np.searchsorted(self.switch_times, t, side="right")
        step = 1 if self.operation == "extrude" else -1
        return self.n_initial + step * passed


def plan(dep: dict, link_length: float | None = None) -> DeploymentPlan:
    """Check a deployment block and work out its timing; with a chain's link length, also its stages.

    Cached: the validator and the solver ask for the same plan (treat the result as read-only).
    """
    return _plan(tuple(sorted(dep.items())), None if link_length is None else float(link_length))


@lru_cache(maxsize=256)
def _plan(dep_items: tuple, link_length: float | None) -> DeploymentPlan:
    return _build_plan(dict(dep_items), link_length)


def _build_plan(dep: dict, link_length: float | None) -> DeploymentPlan:
    """The plan itself, undecorated (so that mutation testing reaches it; the cache is ``_plan``)."""
    op = dep["operation"]
    l0 = dep["initial_length_m"]
    lf = l0 if op == "fixed" else dep["final_length_m"]
    L = link_length
    if L is not None and L > min(l0, lf) + 1e-12:
        name = "deployment.initial_length_m" if l0 <= lf else "deployment.final_length_m"
        raise DeploymentError("chain.link_length_m", f"value {L:g} m is longer than the shortest outside "
                              f"length {min(l0, lf):g} m ({name}); allowed 0 < L <= {min(l0, lf):g} m")
    if op == "extrude" and not lf > l0:
        raise DeploymentError("deployment.final_length_m", f"value {lf:g} m must be greater than "
                              f"initial_length_m = {l0:g} m for an extrusion")
    if op == "retract" and not lf < l0:
        raise DeploymentError("deployment.final_length_m", f"value {lf:g} m must be less than "
                              f"initial_length_m = {l0:g} m for a retraction")
    if L is None:
        n0 = 0
    elif op == "extrude":
        n0 = int(math.floor(l0 / L + 1e-9))
    else:
        n0 = max(int(math.ceil(l0 / L - 1e-9)) - 1, 1)
    distance = abs(lf - l0)
    base = dict(operation=op, initial_length=l0, final_length=lf, link_length=L, n_initial=n0,
                profile=dep["profile"], t_max=dep["t_max_s"], offset=0.0)
    if op == "fixed":
        return DeploymentPlan(t_end=0.0, v=0.0, **base)
    retract = op == "retract"
    T = dep["t_max_s"]
    if dep["profile"] == "smooth":
        D = dep["duration_s"] if dep["duration_s"] is not None else SMOOTH_DEFAULT_DURATION_S
        p = DeploymentPlan(t_end=D, v=2 * distance / D, **base)
    else:
        duration = dep["duration_s"]
        offset = dep["paper_offset_s"]
        reverse_end = None  # the paper's extrusion: the end of the retraction it is the time reverse of
        if duration is not None and duration > T:
            raise DeploymentError("deployment.duration_s", f"value {duration:g} s is longer than the paper "
                                  f"profile lasts (t_max_s = {T:g} s); raise t_max_s or use the smooth profile")
        if offset is None:
            # Paper timing: retraction from tau = 0; extrusion is its time reverse (offset T - D_ret).
            if retract:
                offset = 0.0
            else:
                reverse_end = duration if duration is not None else _solve_end(distance, dep["v_max_m_s"], T, 0.0, True)
                offset = T - reverse_end
        if offset >= T:
            raise DeploymentError("deployment.paper_offset_s", f"value {offset:g} s must be less than "
                                  f"t_max_s = {T:g} s (the profile speed is zero from T_max on)")
        if duration is not None:
            if duration > T - offset + 1e-9:
                raise DeploymentError("deployment.duration_s", f"value {duration:g} s is longer than the paper "
                                      f"profile lasts (t_max_s - offset = {T - offset:g} s)")
            v = _fit_v(distance, duration, T, offset, retract)
            t_end = duration
        else:
            v = dep["v_max_m_s"]
            reach = _paper_distance(T - offset, v, T, offset, retract)
            if reach < distance * (1 - 1e-12):
                raise DeploymentError("deployment.v_max_m_s", f"the paper profile with v_max = {v:g} m/s and "
                                      f"t_max_s = {T:g} s covers only {reach:.4g} m, never reaching the "
                                      f"{distance:.4g} m from {l0:g} m to {lf:g} m; raise v_max_m_s or t_max_s")
            # the reverse ends at rest at tau = T, where the distance is flat: a root found there again
            # is off by up to 1e-5 s (the distance's round-off spans that long)
            t_end = reverse_end if reverse_end is not None else _solve_end(distance, v, T, offset, retract)
        base["offset"] = offset
        p = DeploymentPlan(t_end=t_end, v=v, **base)
    if L is not None:
        p.switch_times = _switch_times(p, 1e-9 * L)
    return p



def _fit_v(distance, duration, T, offset, retract):
    unit = _paper_distance(duration, 1.0, T, offset, retract)
    return distance / unit


def _solve_end(distance, v, T, offset, retract):
    if _paper_distance(T - offset, v, T, offset, retract) <= distance:  # reached only at T_max (rounding)
        return T - offset
    return float(_times_at(lambda t: _paper_distance(t, v, T, offset, retract), np.array([distance]), T - offset)[0])


def _times_at(covered, distances: np.ndarray, t_last: float) -> np.ndarray:
    """Times in [0, t_last] at which the monotone distance ``covered(t)`` reaches each of ``distances``:
    a vectorised bisection, 56 halvings (below double precision of t_last)."""
    lo, hi = np.zeros_like(distances), np.full_like(distances, t_last)
    for _ in range(56):
        mid = 0.5 * (lo + hi)
        below = covered(mid) < distances
        np.copyto(lo, mid, where=below)
        np.copyto(hi, mid, where=~below)
    return 0.5 * (lo + hi)


def _switch_times(p: DeploymentPlan, eps: float) -> np.ndarray:
    L, l0, lf = p.link_length, p.initial_length, p.final_length
    if p.operation == "extrude":
        n_last = int(math.ceil(lf / L - 1e-9)) - 1  # ends with d = r + L if lf is a multiple of L
        targets = np.arange(p.n_initial + 1, n_last + 1) * L  # l at which n -> n+1
        distances = targets - l0
    else:
        n_last = int(math.floor(lf / L + 1e-9))
        targets = np.arange(p.n_initial, n_last, -1) * L  # l at which n -> n-1
        distances = l0 - targets
    distances = distances[(distances > eps) & (distances < abs(lf - l0) - eps)]
    if distances.size == 0:
        return np.zeros(0)
    return _times_at(p._distance, distances, p.t_end)  # bisection points stay in [0, t_end]: no clipping
