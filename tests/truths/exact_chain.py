"""Independent physical-coordinate reference of the Banerjee & Kane particle chain.

This module is a *truth computed another way* for the modal solver in ``wispsim``.  It imports
nothing from wispsim, and computes its own inputs: the spin-up of Eq. 33, the deployment profiles
of Eqs. 34/35 and the smooth profile, the stage and switch times, the tube's bending stiffness
(see "Prescribed inputs" below).  It works in the minimal physical coordinates of the chain, with the EXACT
(nonlinear) link constraints, and only linearises numerically, by central finite differences of
the exact right-hand side.  No modal sum, no G/K/f matrix of the paper appears here.

System
======
Rigid body B turns with angular velocity omega = w1 b1 + w2 b2 + w3 b3 (components in B) about
the point O fixed in N.  Particles P_1 (tip) ... P_{n+2}, massless rigid links of length L.
P_{n+1} is on the b3 axis at distance d(t) from O, P_{n+2} at d - L (both prescribed, inside
the "clamp").  Free particles k = 1..n have B-frame coordinates (x_k, y_k, z_k) with the exact
constraint

    z_k = z_{k+1} + s_k,    s_k = sqrt(L^2 - (x_k - x_{k+1})^2 - (y_k - y_{k+1})^2),
    x_{n+1} = y_{n+1} = 0,  z_{n+1} = d,

so z_k = d + sum_{l=k}^{n} s_l.  Generalised coordinates u = (x_1..x_n, y_1..y_n).

Masses (Eqs. 1-2, corrected): m_1 = rho L / 2, m_k = rho L (k = 2..n).  P_{n+1}, P_{n+2} move
as prescribed and do not depend on u, so they do not enter the equations of motion (they do not
enter the root moment of Eq. 52 either, whose sum runs k = 1..n).

Springs (Eqs. 3-5) -- the exact choice made here
------------------------------------------------
Link unit vectors e_i = (r_i - r_{i+1}) / L (i = 1..n, pointing towards the tip) and
e_{n+1} = b3.  Joint i (at P_{i+1}) carries the finite relative rotation of E_i against E_{i+1},
as a rotation vector

    phi_i = theta_i * (e_{i+1} x e_i) / |e_{i+1} x e_i|,   theta_i = angle(e_{i+1}, e_i) in [0, pi/2),

written as phi_i = g(w) (e_{i+1} x e_i) / (e_{i+1}.e_i), g(w) = arctan(sqrt w)/sqrt w,
w = |e_{i+1} x e_i|^2 / (e_{i+1}.e_i)^2 (g is analytic; a series is used for small w).  Its B-frame
components give the two bending senses: thetax_i = phi_i . b2 (bending that moves the chain
along b1, modulus KX_i) and thetay_i = -phi_i . b1 (along b2, KY_i).  Energy

    V = 1/2 sum_i (KX_i thetax_i^2 + KY_i thetay_i^2).

For small deflections phi_i = b3 x (e_i - e_{i+1}) + O(u^2), so thetax_i = (x_i - 2x_{i+1} +
x_{i+2})/L with x_{n+1} = x_{n+2} = 0, and likewise y (the paper's joint rotations).  Only this
small-deflection limit matters for the linear check; the finite form is only used by the
nonlinear Jacobi-integral test.

Moduli: KX_i = EI/L (i = 1..n-2), KX_{n-1} = 6(n-1)EI/((3n-8)L), KX_n = 3nEI/(2(3n+1)L) for
n >= 3; n = 2: KX = (EI/L, EI/(2L)) (exact tip deflection); n = 1: KX_1 = 3EI/(8L).  KY with EJ.

Equations of motion (Kane / Lagrange, exact)
============================================
Velocity of P_k in N expressed in B: v_k = rdot_k + omega x r_k; acceleration (transport theorem)

    a_k = rddot_k + 2 omega x rdot_k + omega_dot x r_k + omega x (omega x r_k),

with rdot_k = J_k udot + d_dot b3 and rddot_k = J_k uddot + (Jdot_k udot) + d_ddot b3, J_k = dr_k/du.
The only nonlinear part of J_k is its b3 row, dz_k/du = sum_{l>=k} ds_l/du, and
s_l sdot_l = -(dx_l dxdot_l + dy_l dydot_l) gives the convective part of sddot_l:
-(dxdot_l^2 + dydot_l^2 + sdot_l^2)/s_l.  Kane's equations (the link forces and the prescribed
particles do no work in the u-variations):

    sum_k m_k J_k^T a_k + dV/du = 0
    =>  M(u) uddot = -sum_k m_k J_k^T a_k|_{uddot=0} - dV/du,   M(u) = sum_k m_k J_k^T J_k,

solved with a dense solve.  dV/du is computed by complex-step differentiation (exact to rounding).

Linearisation and linear simulation
===================================
``linearize`` differentiates the exact right-hand side at the straight configuration (u = udot = 0)
by central differences: uddot ~ a0 + J_u u + J_udot udot.  Because the exact right-hand side at
fixed (u, udot) is a polynomial in the prescribed inputs -- terms 1, d_ddot, w_i, w_i d_dot,
wd_i, wd_i d, w_i w_j, w_i w_j d (26 functions, see ``_basis``) -- the linearisation is linear in
those functions; ``LinearModel`` identifies the 26 coefficient sets once (least squares over
random inputs, then checked against fresh direct linearisations) so that the time integration
costs a matrix sum per step.  ``method="direct"`` re-linearises at every right-hand-side call
(slow; used by the self-tests to check the identification).

Optional damping is modal damping of the NON-rotating chain in physical coordinates:
C = M Phi diag(2 zeta_i Omega_i) Phi^T M, Phi the 2n mass-normalised modes of the small-deflection
stiffness (per plane, from scipy.linalg.eigh).  zeta: one value, or 2n values in the order
x1, y1, x2, y2, ... (x_j = j-th mode of the x-plane in ascending frequency).

Root moment (Eq. 52)
====================
M = sum_{k=1}^n r^{RP_k} x m_k a_k, r^{RP_k} = r_k - r b3 (r = OR), with a_k from the exact
kinematics; ``root_moment_eq52`` linearises this about the straight configuration by central
differences in (u, udot, uddot) at each output time and evaluates it on a linear trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigh
from scipy.optimize import brentq

__all__ = [
    "ChainParams", "Inputs", "spring_moduli", "masses", "stiffness_matrices", "stiffness_matrix",
    "accelerations", "linearize", "LinearModel", "simulate_linear", "LinearSolution",
    "root_moment_eq52", "root_moment_exact", "static_deflection", "jacobi_integral",
    "simulate_nonlinear", "chain_frequencies", "damping_matrix", "tube_bending_stiffness", "spinup",
    "smooth_profile", "paper_profile", "first_stage", "switch_times",
]


# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------
def spring_moduli(n: int, L: float, EI: float) -> np.ndarray:
    """Joint moduli KX_1..KX_n (pass EJ for KY), written independently from Eqs. 3-5."""
    if n < 1:
        raise ValueError("n >= 1")
    if n == 1:
        return np.array([3.0 * EI / (8.0 * L)])
    if n == 2:
        return np.array([EI / L, EI / (2.0 * L)])
    k = np.full(n, EI / L)
    k[n - 2] = 6.0 * (n - 1) * EI / ((3.0 * n - 8.0) * L)
    k[n - 1] = 3.0 * n * EI / (2.0 * (3.0 * n + 1.0) * L)
    return k


def masses(n: int, L: float, rho: float) -> np.ndarray:
    """m_1..m_n of the free particles: rho L / 2 at the tip, rho L elsewhere."""
    m = np.full(n, rho * L)
    m[0] = 0.5 * rho * L
    return m


@dataclass(frozen=True)
class ChainParams:
    n: int
    L: float
    rho: float
    EI: float
    EJ: float
    r: float = 0.0  # exit offset OR (only the root moment uses it)

    @cached_property
    def m(self) -> np.ndarray:
        return masses(self.n, self.L, self.rho)

    @cached_property
    def KX(self) -> np.ndarray:
        return spring_moduli(self.n, self.L, self.EI)

    @cached_property
    def KY(self) -> np.ndarray:
        return spring_moduli(self.n, self.L, self.EJ)

    @cached_property
    def mass_matrix0(self) -> np.ndarray:
        return np.diag(np.concatenate([self.m, self.m]))

    @property
    def omega_ref(self) -> float:
        """A frequency scale sqrt(EI/(rho l^4)), l = (n+1)L (only used to scale step sizes)."""
        ell = (self.n + 1) * self.L
        return math.sqrt(max(self.EI, self.EJ) / (self.rho * ell**4))


@dataclass
class Inputs:
    """Prescribed motion: omega(t), omega_dot(t) (3-vectors in B), d(t), d_dot(t), d_ddot(t).

    ``breakpoints``: times where an input's derivative is not smooth (integration restarts there).
    """

    omega: Callable[[float], Sequence[float]]
    omega_dot: Callable[[float], Sequence[float]]
    d: Callable[[float], float]
    d_dot: Callable[[float], float]
    d_ddot: Callable[[float], float]
    breakpoints: Sequence[float] = field(default_factory=tuple)
    all_at_once: Callable | None = None  # optional t -> (w, wd, d, dd, ddd) (one call instead of five)

    def at(self, t: float):
        if self.all_at_once is not None:
            w, wd, d, dd, ddd = self.all_at_once(t)
            return np.asarray(w, float).reshape(3), np.asarray(wd, float).reshape(3), float(d), float(dd), float(ddd)
        return (np.asarray(self.omega(t), float).reshape(3), np.asarray(self.omega_dot(t), float).reshape(3),
                float(self.d(t)), float(self.d_dot(t)), float(self.d_ddot(t)))

    @classmethod
    def constant(cls, omega, d, d_dot=0.0):
        """Constant omega; d = d0 + d_dot t (constant speed)."""
        w = np.asarray(omega, float)
        return cls(lambda t: w, lambda t: np.zeros(3), lambda t: d + d_dot * t, lambda t: d_dot, lambda t: 0.0)

    @classmethod
    def stage(cls, omega, omega_dot, length, n: int, L: float, r: float, breakpoints=()):
        """One stage of n free particles: omega, omega_dot callables; ``length(t)`` returns the
        outside length and its rates (l, l_dot, l_ddot); d = r + l - n L."""
        def _all(t):
            ell, ell_d, ell_dd = length(t)
            return omega(t), omega_dot(t), r + ell - n * L, ell_d, ell_dd

        return cls(lambda t: _all(t)[0], lambda t: _all(t)[1], lambda t: _all(t)[2], lambda t: _all(t)[3],
                   lambda t: _all(t)[4], breakpoints=tuple(breakpoints), all_at_once=_all)


# ----------------------------------------------------------------------------------------------
# Prescribed inputs written again from their definitions (the paper's Eqs. 33-35, the tube)
# ----------------------------------------------------------------------------------------------
def tube_bending_stiffness(E: float, D: float, wall: float) -> float:
    """E I of a circular tube, I = pi (D^4 - (D - 2 wall)^4) / 64."""
    return E * math.pi * (D**4 - (D - 2.0 * wall) ** 4) / 64.0


def spinup(omega_final, rise_time: float):
    """Eq. 33 for a final vector w over Tr: omega = w [t/Tr - sin(2 pi t/Tr)/(2 pi)] up to Tr, then w.
    Returns (omega(t), omega_dot(t))."""
    w = np.asarray(omega_final, float)
    Tr = float(rise_time)

    def omega(t):
        if t >= Tr:
            return w.copy()
        return w * (t / Tr - math.sin(2.0 * math.pi * t / Tr) / (2.0 * math.pi))

    def omega_dot(t):
        if t >= Tr or t < 0:
            return np.zeros(3)
        return w * (1.0 - math.cos(2.0 * math.pi * t / Tr)) / Tr

    return omega, omega_dot


def smooth_profile(l0: float, lf: float, duration: float):
    """Speed (lf - l0)(2/D) sin^2(pi t/D) over 0 <= t <= D, then held: length(t) -> (l, l_dot, l_ddot)."""
    D = float(duration)
    delta = lf - l0

    def length(t):
        if t >= D:
            return lf, 0.0, 0.0
        a = math.pi * t / D
        return (l0 + delta * (t / D - math.sin(2.0 * a) / (2.0 * math.pi)),
                2.0 * delta / D * math.sin(a) ** 2, 2.0 * math.pi * delta / D**2 * math.sin(2.0 * a))

    return length


def paper_profile(operation: str, l0: float, lf: float, t_max: float, duration: float | None = None,
                  v_max: float | None = None):
    """Eqs. 34/35 with the paper's timing: the retraction runs Eq. 35, s = v [1 - ((T - t)/T)^3],
    from t = 0; the extrusion is its time reverse, Eq. 34 s = v [1 - (tau/T)^3] with tau = t + T - D,
    so that it ends at zero speed.  Either ``duration`` D (v fitted) or ``v_max`` (D solved) is given.
    Returns (length(t), D, v)."""
    T = float(t_max)
    sign = 1.0 if operation == "extrude" else -1.0
    dist = abs(lf - l0)

    def covered_retraction(t, v):  # integral of Eq. 35 from 0 to t, written out
        return v * (t - (T**4 - (T - t) ** 4) / (4.0 * T**3))

    if duration is None:
        D = brentq(lambda t: covered_retraction(t, v_max) - dist, 0.0, T, xtol=1e-13, rtol=1e-15)
        v = float(v_max)
    else:
        D = float(duration)
        v = dist / covered_retraction(D, 1.0)

    def length(t):
        if t >= D:
            return lf, 0.0, 0.0
        if sign < 0:  # Eq. 35 at tau = t
            return l0 - covered_retraction(t, v), -v * (1.0 - ((T - t) / T) ** 3), -3.0 * v * (T - t) ** 2 / T**3
        tau = t + T - D  # Eq. 34
        covered = v * (t - (tau**4 - (T - D) ** 4) / (4.0 * T**3))
        return l0 + covered, v * (1.0 - (tau / T) ** 3), -3.0 * v * tau**2 / T**3

    return length, D, v


def first_stage(operation: str, l0: float, L: float) -> int:
    """Free particles at t = 0 (l = d - r + n L): an extrusion starts with d in [r, r + L), a
    retraction or a fixed length with d in (r, r + L], so that one starting on a multiple of L
    starts with d = r + L (at least one particle)."""
    if operation == "extrude":
        return int(math.floor(l0 / L + 1e-9))
    return max(int(math.ceil(l0 / L - 1e-9)) - 1, 1)


def switch_times(operation: str, length, l0: float, lf: float, duration: float, L: float) -> np.ndarray:
    """Times in (0, D) at which the outside length crosses a multiple of L (a stage switch), by
    root finding on length(t)."""
    lo, hi = sorted((l0, lf))
    multiples = np.arange(math.floor(lo / L) + 1, math.ceil(hi / L)) * L
    multiples = multiples[(multiples > lo + 1e-9 * L) & (multiples < hi - 1e-9 * L)]
    grid = np.linspace(0.0, duration, 2001)
    ls = np.array([length(t)[0] for t in grid])
    out = []
    for m in multiples:
        j = int(np.nonzero(np.sign(ls - m) != np.sign(ls[0] - m))[0][0])
        out.append(brentq(lambda t: length(t)[0] - m, grid[j - 1], grid[j], xtol=1e-12, rtol=1e-15))
    return np.sort(np.array(out))


# ----------------------------------------------------------------------------------------------
# Exact kinematics (batched: leading axis B)
# ----------------------------------------------------------------------------------------------
def _revcumsum(a, axis=1):
    """out[k] = sum_{l >= k} a[l] along axis."""
    return np.flip(np.cumsum(np.flip(a, axis=axis), axis=axis), axis=axis)


def _link_diffs(n, U):
    X, Y = U[..., :n], U[..., n:]
    zero = np.zeros(X.shape[:-1] + (1,), dtype=X.dtype)
    Xe = np.concatenate([X, zero], axis=-1)
    Ye = np.concatenate([Y, zero], axis=-1)
    return Xe[..., :-1] - Xe[..., 1:], Ye[..., :-1] - Ye[..., 1:]  # dx_l = x_l - x_{l+1}, l = 1..n


def _kinematics(ch: ChainParams, U, Ud, d, dd):
    """Positions r, relative velocities rdot (B, n, 3) in B, Jz = dz/du (B, n, 2n),
    zconv = convective part of zddot (B, n)."""
    n, L = ch.n, ch.L
    DX, DY = _link_diffs(n, U)
    DXd, DYd = _link_diffs(n, Ud)
    s = np.sqrt(L * L - DX * DX - DY * DY)
    B = U.shape[0]
    ds = np.zeros((B, n, 2 * n))
    idx = np.arange(n)
    ds[:, idx, idx] = -DX / s
    ds[:, idx, n + idx] = -DY / s
    if n > 1:
        ds[:, idx[:-1], idx[:-1] + 1] = (DX / s)[:, :-1]
        ds[:, idx[:-1], n + idx[:-1] + 1] = (DY / s)[:, :-1]
    Jz = _revcumsum(ds, axis=1)
    sd = -(DX * DXd + DY * DYd) / s
    conv = -(DXd * DXd + DYd * DYd + sd * sd) / s
    z = d[:, None] + _revcumsum(s)
    zd = dd[:, None] + _revcumsum(sd)
    zconv = _revcumsum(conv)
    r = np.stack([U[:, :n], U[:, n:], z], axis=-1)
    rd = np.stack([Ud[:, :n], Ud[:, n:], zd], axis=-1)
    return r, rd, Jz, zconv


def _g(w):
    """arctan(sqrt w)/sqrt w, analytic in w (complex-step safe)."""
    small = np.abs(w) < 1e-3
    ws = np.where(small, 0.0, w) + np.where(small, 1.0, 0.0)  # safe argument for the closed form
    sq = np.sqrt(ws)
    closed = np.arctan(sq) / sq
    series = np.zeros_like(w)
    for k in range(8, -1, -1):
        series = series * (-w) + 1.0 / (2 * k + 1)
    return np.where(small, series, closed)


def _joint_angles(ch: ChainParams, U):
    """(thetax, thetay), each (..., n), exact finite-rotation components (see module doc)."""
    n, L = ch.n, ch.L
    DX, DY = _link_diffs(n, U)
    s = np.sqrt(L * L - DX * DX - DY * DY)
    e = np.stack([DX / L, DY / L, s / L], axis=-1)  # (..., n, 3): e_1..e_n
    axis = np.zeros(e.shape[:-2] + (1, 3), dtype=e.dtype)
    axis[..., 2] = 1.0
    enext = np.concatenate([e[..., 1:, :], axis], axis=-2)  # e_2..e_{n+1}
    a, b = enext, e
    c = np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                  a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                  a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)
    C = np.sum(a * b, axis=-1)
    w = np.sum(c * c, axis=-1) / (C * C)
    phi = (_g(w) / C)[..., None] * c
    return phi[..., 1], -phi[..., 0]


def potential(ch: ChainParams, U):
    tx, ty = _joint_angles(ch, U)
    return 0.5 * (np.sum(ch.KX * tx * tx, axis=-1) + np.sum(ch.KY * ty * ty, axis=-1))


def potential_gradient(ch: ChainParams, U):
    """dV/du (B, 2n) by complex-step differentiation."""
    N = 2 * ch.n
    hc = 1e-30 * ch.L
    Uc = U[:, None, :].astype(complex) + 1j * hc * np.eye(N)[None]
    return potential(ch, Uc).imag / hc


def _cross(a, b):
    """Cross product over the last axis (broadcasting), cheaper than np.cross for tiny arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack(np.broadcast_arrays(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _rhs_batch(ch: ChainParams, U, Ud, w, wd, d, dd, ddd):
    """Exact uddot for a batch. U, Ud (B, 2n); w, wd (B, 3); d, dd, ddd (B,)."""
    m = ch.m
    r, rd, Jz, zconv = _kinematics(ch, U, Ud, d, dd)
    W = w[:, None, :]
    Wd = wd[:, None, :]
    a = 2.0 * _cross(W, rd) + _cross(Wd, r) + _cross(W, _cross(W, r))
    a[..., 2] += ddd[:, None] + zconv
    gen = np.concatenate([m * a[..., 0], m * a[..., 1]], axis=-1) + np.einsum("bk,bkj->bj", m * a[..., 2], Jz)
    Q = -gen - potential_gradient(ch, U)
    M = np.einsum("k,bki,bkj->bij", m, Jz, Jz)
    M = M + np.diag(np.concatenate([m, m]))[None]
    return np.linalg.solve(M, Q[..., None])[..., 0]


def _p_batch(B, w, wd, d, dd, ddd):
    return (np.broadcast_to(np.asarray(w, float), (B, 3)), np.broadcast_to(np.asarray(wd, float), (B, 3)),
            np.broadcast_to(np.asarray(d, float), (B,)), np.broadcast_to(np.asarray(dd, float), (B,)),
            np.broadcast_to(np.asarray(ddd, float), (B,)))


def accelerations(ch: ChainParams, u, udot, t, inputs: Inputs) -> np.ndarray:
    """Exact uddot (2n,) of the nonlinear chain at (u, udot, t)."""
    p = inputs.at(t)
    U = np.asarray(u, float)[None]
    Ud = np.asarray(udot, float)[None]
    return _rhs_batch(ch, U, Ud, *_p_batch(1, *p))[0]


# ----------------------------------------------------------------------------------------------
# Linearisation
# ----------------------------------------------------------------------------------------------
def _linearize_p(ch: ChainParams, p, h=1e-6):
    """(J_u, J_udot, a0) at inputs p = (w, wd, d, dd, ddd), central differences of step
    h*L in u and h*L*omega_ref in udot."""
    N = 2 * ch.n
    hu = h * ch.L
    hv = h * ch.L * ch.omega_ref
    E = np.eye(N)
    Z = np.zeros((1, N))
    U = np.concatenate([Z, hu * E, -hu * E, np.zeros((2 * N, N))])
    Ud = np.concatenate([Z, np.zeros((2 * N, N)), hv * E, -hv * E])
    F = _rhs_batch(ch, U, Ud, *_p_batch(U.shape[0], *p))
    a0 = F[0]
    Ju = (F[1:1 + N] - F[1 + N:1 + 2 * N]).T / (2 * hu)
    Jv = (F[1 + 2 * N:1 + 3 * N] - F[1 + 3 * N:1 + 4 * N]).T / (2 * hv)
    return Ju, Jv, a0


def linearize(ch: ChainParams, t, inputs: Inputs, h=1e-6):
    """(J_u, J_udot, a0) with uddot ~ a0 + J_u u + J_udot udot about the straight chain at t."""
    return _linearize_p(ch, inputs.at(t), h)


def _basis(w, wd, d, dd, ddd):
    """The 26 input functions the exact right-hand side is linear in (see module doc)."""
    w = np.asarray(w, float)
    wd = np.asarray(wd, float)
    ww = [w[i] * w[j] for i in range(3) for j in range(i, 3)]
    return np.array([1.0, ddd, *w, *(w * dd), *wd, *(wd * d), *ww, *(np.array(ww) * d)])


class LinearModel:
    """Linearised physical equations uddot = a0 + J_u u + J_udot udot - M^-1 C udot, with the
    input dependence identified once through ``_basis`` (exact up to finite-difference noise)."""

    def __init__(self, ch: ChainParams, zeta=None, h=1e-6, seed=1, d_range=None):
        self.ch = ch
        self.h = h
        N = 2 * ch.n
        Os = ch.omega_ref
        L = ch.L
        rng = np.random.default_rng(seed)
        lo, hi = d_range if d_range is not None else (0.0, 2.0 * L)

        def sample():
            return (rng.normal(size=3) * Os, rng.normal(size=3) * Os**2, rng.uniform(lo, hi),
                    rng.normal() * L * Os, rng.normal() * L * Os**2)

        samples = [sample() for _ in range(80)]
        Phi = np.array([_basis(*p) for p in samples])  # (S, 26)
        Y = np.array([np.concatenate([a.ravel(), b.ravel(), c]) for a, b, c in
                      (_linearize_p(ch, p, h) for p in samples)])  # (S, 2N^2 + N)
        scale = np.sqrt(np.mean(Phi**2, axis=0))
        coef, *_ = np.linalg.lstsq(Phi / scale, Y, rcond=None)
        coef = coef / scale[:, None]
        self._Ju = coef[:, :N * N].reshape(-1, N, N)
        self._Jv = coef[:, N * N:2 * N * N].reshape(-1, N, N)
        self._a0 = coef[:, 2 * N * N:]
        # check the identification on fresh inputs against direct linearisations
        worst = 0.0
        for _ in range(4):
            p = sample()
            Ju, Jv, a0 = _linearize_p(ch, p, h)
            Ju2, Jv2, a02 = self.matrices(*p)
            for x, y in ((Ju, Ju2), (Jv, Jv2), (a0, a02)):
                worst = max(worst, np.max(np.abs(x - y)) / max(np.max(np.abs(x)), 1e-300))
        self.identification_error = worst
        if worst > 1e-7:
            raise RuntimeError(f"basis identification failed: relative error {worst:.3g}")
        self.Minv_C = np.linalg.solve(ch.mass_matrix0, damping_matrix(ch, zeta)) if zeta is not None \
            else np.zeros((N, N))

    def matrices(self, w, wd, d, dd, ddd):
        phi = _basis(w, wd, d, dd, ddd)
        N = self._Ju.shape[1]
        return ((phi @ self._Ju.reshape(phi.size, -1)).reshape(N, N),
                (phi @ self._Jv.reshape(phi.size, -1)).reshape(N, N), phi @ self._a0)

    def uddot(self, u, ud, p):
        Ju, Jv, a0 = self.matrices(*p)
        return a0 + Ju @ u + Jv @ ud - self.Minv_C @ ud


# ----------------------------------------------------------------------------------------------
# Small-deflection stiffness, modes, damping, static deflection
# ----------------------------------------------------------------------------------------------
def _curvature_operator(n, L):
    """Cmat (n, n): theta_i = (x_i - 2 x_{i+1} + x_{i+2})/L, x_{n+1} = x_{n+2} = 0."""
    C = np.zeros((n, n))
    for i in range(n):
        C[i, i] = 1.0
        if i + 1 < n:
            C[i, i + 1] = -2.0
        if i + 2 < n:
            C[i, i + 2] = 1.0
    return C / L


def stiffness_matrices(n, L, EI, EJ=None):
    C = _curvature_operator(n, L)
    Kx = C.T @ np.diag(spring_moduli(n, L, EI)) @ C
    Ky = C.T @ np.diag(spring_moduli(n, L, EJ if EJ is not None else EI)) @ C
    return Kx, Ky


def stiffness_matrix(ch: ChainParams):
    Kx, Ky = stiffness_matrices(ch.n, ch.L, ch.EI, ch.EJ)
    N = 2 * ch.n
    K = np.zeros((N, N))
    K[:ch.n, :ch.n] = Kx
    K[ch.n:, ch.n:] = Ky
    return K


def chain_frequencies(ch: ChainParams):
    """(Omega_x, Phi_x, Omega_y, Phi_y): non-rotating modes per plane, mass-normalised."""
    Kx, Ky = stiffness_matrices(ch.n, ch.L, ch.EI, ch.EJ)
    Mm = np.diag(ch.m)
    lx, Px = eigh(Kx, Mm)
    ly, Py = eigh(Ky, Mm)
    return np.sqrt(lx), Px, np.sqrt(ly), Py


def damping_matrix(ch: ChainParams, zeta):
    """C = M Phi diag(2 zeta Omega) Phi^T M over all 2n modes. zeta: scalar or 2n values in the
    order x1, y1, x2, y2, ... (per-plane modes in ascending frequency)."""
    n = ch.n
    Ox, Px, Oy, Py = chain_frequencies(ch)
    z = np.asarray(zeta, float)
    if z.ndim == 0:
        zx = zy = np.full(n, float(z))
    else:
        if z.size != 2 * n:
            raise ValueError(f"need one zeta or 2n = {2 * n} values")
        zx, zy = z[0::2], z[1::2]
    Mm = np.diag(ch.m)
    Cx = Mm @ Px @ np.diag(2 * zx * Ox) @ Px.T @ Mm
    Cy = Mm @ Py @ np.diag(2 * zy * Oy) @ Py.T @ Mm
    C = np.zeros((2 * n, 2 * n))
    C[:n, :n] = Cx
    C[n:, n:] = Cy
    return C


def static_deflection(n, L, EI, force):
    """x_1..x_n of the chain under a tip force (along b1) with small deflections."""
    Kx, _ = stiffness_matrices(n, L, EI)
    f = np.zeros(n)
    f[0] = force
    return np.linalg.solve(Kx, f)


# ----------------------------------------------------------------------------------------------
# Linear simulation
# ----------------------------------------------------------------------------------------------
@dataclass
class LinearSolution:
    chain: ChainParams
    model: LinearModel | None
    zeta: object
    t: np.ndarray
    u: np.ndarray  # (T, 2n)
    udot: np.ndarray
    uddot: np.ndarray

    @property
    def x(self):
        return self.u[:, :self.chain.n]

    @property
    def y(self):
        return self.u[:, self.chain.n:]


def _segments(t0, t1, bps):
    pts = sorted({t0, t1, *[b for b in bps if t0 < b < t1]})
    return list(zip(pts[:-1], pts[1:]))


def simulate_linear(n, L, rho, EI, EJ, inputs: Inputs, t_eval, zeta=None, r=0.0, method="basis",
                    rtol=1e-11, atol=1e-15, d_range=None) -> LinearSolution:
    """Integrate the linearised physical equations from rest, undeformed (DOP853), restarting at
    ``inputs.breakpoints``.  method "basis" (fast) or "direct" (re-linearise every call)."""
    ch = ChainParams(n, L, rho, EI, EJ, r)
    N = 2 * n
    t_eval = np.asarray(t_eval, float)
    model = LinearModel(ch, zeta, d_range=d_range) if method == "basis" else None
    MinvC = np.linalg.solve(ch.mass_matrix0, damping_matrix(ch, zeta)) if zeta is not None else np.zeros((N, N))

    def acc(t, u, ud):
        p = inputs.at(t)
        if model is not None:
            return model.uddot(u, ud, p)
        Ju, Jv, a0 = _linearize_p(ch, p)
        return a0 + Ju @ u + Jv @ ud - MinvC @ ud

    def rhs(t, y):
        return np.concatenate([y[N:], acc(t, y[:N], y[N:])])

    y = np.zeros(2 * N)
    out = np.full((t_eval.size, 2 * N), np.nan)
    t0 = float(t_eval[0])
    if t_eval[0] == t0:
        out[0] = y
    for a, b in _segments(t0, float(t_eval[-1]), inputs.breakpoints):
        sel = np.nonzero((t_eval > a) & (t_eval <= b))[0]
        te = np.append(t_eval[sel], b) if (sel.size == 0 or t_eval[sel[-1]] != b) else t_eval[sel]
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, t_eval=te)
        if not sol.success:
            raise RuntimeError(sol.message)
        out[sel] = sol.y[:, :sel.size].T
        y = sol.y[:, -1]
    u, ud = out[:, :N], out[:, N:]
    udd = np.array([acc(t, u[i], ud[i]) for i, t in enumerate(t_eval)])
    return LinearSolution(ch, model, zeta, t_eval, u, ud, udd)


# ----------------------------------------------------------------------------------------------
# Nonlinear simulation and Jacobi integral
# ----------------------------------------------------------------------------------------------
def simulate_nonlinear(ch: ChainParams, inputs: Inputs, u0, ud0, t_eval, rtol=1e-11, atol=1e-14):
    N = 2 * ch.n

    def rhs(t, y):
        return np.concatenate([y[N:], accelerations(ch, y[:N], y[N:], t, inputs)])

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), np.concatenate([u0, ud0]), method="DOP853",
                    rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:N].T, sol.y[N:].T


def jacobi_integral(ch: ChainParams, U, Ud, omega, d):
    """h = 1/2 sum m |rdot|^2 - 1/2 sum m |omega x r|^2 + V (rotating frame, d fixed)."""
    U = np.atleast_2d(U)
    Ud = np.atleast_2d(Ud)
    B = U.shape[0]
    r, rd, _, _ = _kinematics(ch, U, Ud, np.full(B, float(d)), np.zeros(B))
    W = np.broadcast_to(np.asarray(omega, float), r.shape)
    wr = np.cross(W, r)
    m = ch.m
    return 0.5 * np.sum(m * np.sum(rd * rd, -1), -1) - 0.5 * np.sum(m * np.sum(wr * wr, -1), -1) + potential(ch, U)


# ----------------------------------------------------------------------------------------------
# Root moment (Eq. 52)
# ----------------------------------------------------------------------------------------------
def _particle_accelerations(ch: ChainParams, U, Ud, Udd, w, wd, d, dd, ddd):
    """(r, a): positions and inertial accelerations in B (B, n, 3), exact kinematics."""
    n = ch.n
    r, rd, Jz, zconv = _kinematics(ch, U, Ud, d, dd)
    W = np.broadcast_to(w[:, None, :], r.shape)
    Wd = np.broadcast_to(wd[:, None, :], r.shape)
    rdd = np.stack([Udd[:, :n], Udd[:, n:], np.einsum("bkj,bj->bk", Jz, Udd) + zconv + ddd[:, None]], -1)
    a = rdd + 2.0 * _cross(W, rd) + _cross(Wd, r) + _cross(W, _cross(W, r))
    return r, a


def _moment_batch(ch: ChainParams, U, Ud, Udd, w, wd, d, dd, ddd):
    r, a = _particle_accelerations(ch, U, Ud, Udd, w, wd, d, dd, ddd)
    rR = r.copy()
    rR[..., 2] -= ch.r
    return np.sum(_cross(rR, ch.m[None, :, None] * a), axis=1)  # (B, 3)


def root_moment_exact(ch: ChainParams, t, U, Ud, Udd, inputs: Inputs):
    """Exact Eq. 52 vector (T, 3) along a trajectory (no linearisation)."""
    P = [inputs.at(ti) for ti in np.atleast_1d(t)]
    w, wd, d, dd, ddd = (np.array([p[i] for p in P]) for i in range(5))
    return _moment_batch(ch, np.atleast_2d(U), np.atleast_2d(Ud), np.atleast_2d(Udd), w, wd, d, dd, ddd)


def root_moment_eq52(ch: ChainParams, t, U, Ud, Udd, inputs: Inputs, h=1e-6):
    """Eq. 52 linearised about the straight chain by central differences in (u, udot, uddot) at
    each time, evaluated on the (linear) trajectory. Returns (M1, M2) = (M.b1, M.b2), (T,) each."""
    t = np.atleast_1d(np.asarray(t, float))
    U, Ud, Udd = (np.atleast_2d(np.asarray(a, float)) for a in (U, Ud, Udd))
    N = 2 * ch.n
    T = t.size
    hu = h * ch.L
    hv = hu * ch.omega_ref
    ha = hv * ch.omega_ref
    E = np.eye(N)
    steps = [hu, hv, ha]
    # perturbation set: base + (+/-) along each of u, udot, uddot
    P0 = np.zeros((1 + 6 * N, 3, N))
    for j, hj in enumerate(steps):
        P0[1 + 2 * j * N:1 + (2 * j + 1) * N, j] = hj * E
        P0[1 + (2 * j + 1) * N:1 + (2 * j + 2) * N, j] = -hj * E
    S = P0.shape[0]
    P = [inputs.at(ti) for ti in t]
    w, wd, d, dd, ddd = (np.repeat(np.array([p[i] for p in P]), S, axis=0) for i in range(5))
    Pt = np.tile(P0, (T, 1, 1))
    Mb = _moment_batch(ch, Pt[:, 0], Pt[:, 1], Pt[:, 2], w, wd, d, dd, ddd).reshape(T, S, 3)
    M = Mb[:, 0].copy()
    for j, (hj, X) in enumerate(zip(steps, (U, Ud, Udd))):
        plus = Mb[:, 1 + 2 * j * N:1 + (2 * j + 1) * N]
        minus = Mb[:, 1 + (2 * j + 1) * N:1 + (2 * j + 2) * N]
        D = (plus - minus) / (2 * hj)  # (T, N, 3)
        M += np.einsum("tnc,tn->tc", D, X)
    return M[:, 0], M[:, 1]


def root_moment_of(sol: LinearSolution, inputs: Inputs):
    return root_moment_eq52(sol.chain, sol.t, sol.u, sol.udot, sol.uddot, inputs)
