"""Independent deployment truth: an Euler-Bernoulli finite-element beam whose domain grows
(extrusion) or shrinks (retraction) at the exit R, on a base spinning with omega(t).

A *truth computed another way*: it imports nothing from ``wispsim`` and computes its own inputs
(spin history Eq. 33, deployment profiles Eqs. 34/35 with the paper's timing, smooth profile,
EI from the tube geometry).  It is neither the paper's particle chain nor an assumed-modes beam in
xi = s/l: it is a Lagrangian (material) mesh of Hermite-cubic elements.

Kinematics
==========
B spins with omega = w1 b1 + w2 b2 + w3 b3 about O (fixed in N).  The exit R is on the b3 axis,
OR = r.  All the material outside R moves along b3 at l_dot(t).  Label each material point by its
distance sigma from the tip (a material coordinate: it never changes); the outside material is
0 <= sigma <= l(t), the exit is at sigma = l(t), and the point sigma sits at

    p = x b1 + y b2 + Z b3,      Z = r + l(t) - sigma,   z = l - sigma (distance from R).

With ' = d/dt in B following the material (x' = Dx/Dt at fixed sigma, Z' = l_dot), the
acceleration in N, a = p'' + 2 w x p' + w' x p + w x (w x p), is, to first order in x, y
(omega x (omega x p) = omega (omega . p) - |omega|^2 p):

    a1 = x'' - 2 w3 y' + 2 w2 l_dot - w3' y + w2' Z + w1 w2 y - (w2^2 + w3^2) x + w1 w3 Z
    a2 = y'' + 2 w3 x' - 2 w1 l_dot + w3' x - w1' Z + w1 w2 x - (w1^2 + w3^2) y + w2 w3 Z
    a3 = l_ddot - (w1^2 + w2^2) Z                                       (zeroth order)

a3 only matters through the axial force: dN/dz = rho a3 with N(tip) = 0, so

    N(sigma) = rho [ (w1^2 + w2^2) ((r + l) sigma - sigma^2 / 2) - l_ddot sigma ]

(centrifugal tension and the inertial force of an accelerating extrusion).  Lateral balance of
a material element (inextensible, no rotatory inertia, no shear):

    rho a_lat = -EI w'''' + (N w_sigma)_sigma - f_damping,

clamped at the exit (w = w_sigma = 0 at sigma = l(t)), free at the tip (w'' = 0, EI w''' = N w' = 0).

Formulation: option (a), a Lagrangian mesh
==========================================
Nodes are material points sigma_j = j h (j = 0 at the tip ... m), elements of length h, plus one
root element [sigma_m, l(t)] of varying length h_r = l - m h in [h, 2h] whose far node is the
exit (clamped: its dofs are zero).  Why this and not a moving mesh in xi = s/l: in material
coordinates the inertia is the plain partial d^2 w / dt^2 at every regular node, the Coriolis
driver 2 w x (l_dot b3) is a plain load, and the only transport terms live in one element, so
the discretisation shares nothing with an assumed-modes model in xi (the model under test).

Root element, exactly: w = H1(xi) w_m + h_r H2(xi) theta_m, xi = (sigma - sigma_m)/h_r, with
H1 = 1 - 3 xi^2 + 2 xi^3, H2 = xi - 2 xi^2 + xi^3.  At fixed sigma, h_r_dot = l_dot and

    xi_dot = -xi l_dot / h_r,    xi_ddot = 2 xi l_dot^2 / h_r^2 - xi l_ddot / h_r,

so the shape functions phi(sigma, t) have time derivatives phi_dot, phi_ddot (chain rule) and the
material velocity and acceleration of the field are

    Dw/Dt = phi . u_dot + phi_dot . u,   D2w/Dt2 = phi . u_ddot + 2 phi_dot . u_dot + phi_ddot . u.

Galerkin (= Kane's equations with the nodal values as generalised coordinates; partial velocity
of w is phi): M u_ddot + 2 B u_dot + D u + ..., with B = int rho phi phi_dot^T and
D = int rho phi phi_ddot^T (non-zero only on the root node's two dofs).  All element integrals
are exact Gauss quadrature (integrands are polynomials of degree <= 6).

Extrusion: when h_r reaches 2h the root element is split at its midpoint into a regular element
and a root element of length h.  The new node's displacement, slope, velocity and slope rate are
evaluated from the root element's cubic (its material velocity includes phi_dot . u): the split
space contains the old one, so the split is EXACT.  Retraction: when h_r falls to h, node m is
dropped and the root element becomes [sigma_{m-1}, l] of length 2h; node m-1 keeps its own
(material) state.  This is the only approximation beyond the mesh itself (an interpolation error
O(h^4) per merge), and it converges with the mesh (tests/test_truths_growing_beam.py).

Damping
=======
Modal damping in the instantaneous non-rotating cantilever modes of the current mesh:
K_E Phi = M Phi diag(w_k^2), Phi^T M Phi = I.  The modal velocities are the mass-weighted
projections of the material velocity field, p_dot = Phi^T (M u_dot + B u), and the damping
force is  f_d = M Phi diag(2 zeta_k w_k) p_dot = M E (M u_dot + B u),  E = Phi diag(2 zeta w) Phi^T.
``damped_modes=None`` damps every FE mode at zeta (a physical beam with modal damping);
``damped_modes=k`` damps only the k lowest modes per plane (the models' meaning: they keep nu/2
modes per plane and damp those at zeta).  The damping matrices depend on h_r only; they are
computed by eigh at 16 Chebyshev points of [h, 2h] and interpolated (barycentric).  The points
matter: the matrices' size is set by the stiffest FE modes, and an interpolation error of 1e-6
of that (8 points) is a large error in the damping of the lowest modes -- at h = 1.25 m it made
the run unstable.  With 16 points the error is ~1e-12 (tested).

Root bending moment
===================
``M1, M2`` are the moment about R of the inertia loads of the outside material (the continuum
form of Eq. 52 and of Eqs. 31-32 of the paper: M = int (p - r_R) x rho a),

    M1 = int rho (y a3 - z a2) dsigma,    M2 = int rho (z a1 - x a3) dsigma.

Integrating the lateral balance against z gives M1 = EI y_zz(0) + int z f_d,y and
M2 = -EI x_zz(0) - int z f_d,x: ``M1_elastic`` (EI y'' at the exit from the root element,
converges O(h^2)) plus ``M1_damping`` must equal ``M1`` on a fine mesh (tested).

Time integration: generalised-alpha (Chung & Hulbert 1993; second order, unconditionally
stable for constant coefficients) with high-frequency spectral radius rho_inf = 0 by default,
steps ending on every remeshing event, found from the closed-form length l(t), and on every jump
of the inputs, where the acceleration is re-solved from the equations of motion; outputs use the
acceleration re-solved from the equations at the output time.  Why rho_inf = 0: the stiff
root-element modes change frequency 4x within a segment (h_r from h to 2h), and with weaker
numerical dissipation the time-varying scheme let them grow: rho_inf = 0.5 gave a burst of
+-1.2 N m in the inertia moment at t ~ 350 s of Fig. 1 at h = 2.5 m and an unbounded growth from
t ~ 700 s at h = 1.25 m; rho_inf = 0 shows neither, and changes the peaks by < 0.02 %.  Also
tried and rejected: scipy's Radau (on the short stiff beam of the first seconds its error control
needed ~300 000 right-hand sides for Fig. 1 at h = 5 m) and the trapezoidal rule (rho_inf = 1:
the stiff modes excited by the abrupt start never decay and, at h = 1.25 m, doubled the inertia
moment's peak).  Reference resolution: h = 2.5 m, dt = 0.1 s, shown converged against h = 5 m
and dt = 0.2 s (tests/test_truths_growing_beam.py; h = 1.25 m agrees too).
"""

from __future__ import annotations

import ctypes
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig, eigh, lu_factor, lu_solve
from scipy.optimize import brentq

__all__ = [
    "WISP_RHO", "WISP_E", "WISP_D", "WISP_WALL", "DEG", "wisp_EI", "Spin", "Deployment",
    "paper_deployment", "smooth_deployment", "fixed_length", "simulate", "peaks",
    "spinning_frequencies", "paper_case",
]

WISP_RHO = 0.3644        # kg/m
WISP_E = 1.96491e11      # N/m^2
WISP_D = 0.0635          # m, outer diameter
WISP_WALL = 0.00254      # m
DEG = math.pi / 180.0

_GX, _GW = np.polynomial.legendre.leggauss(6)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


@contextmanager
def _one_blas_thread():
    """Run with OpenBLAS on one thread, then restore: on a loaded machine, threaded BLAS on
    these ~100x100 matrices spins (a 122x122 solve measured 0.2 s threaded, 2 ms single)."""
    libs = []
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line and ".so" in line}
    except OSError:
        paths = set()
    for path in sorted(paths):
        lib = ctypes.CDLL(path)
        for suffix in ("64_", ""):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                libs.append((put, get()))
                put(1)
                break
    try:
        yield
    finally:
        for put, n in libs:
            put(n)


def wisp_EI(E: float = WISP_E, D: float = WISP_D, wall: float = WISP_WALL) -> float:
    """EI = E pi/64 (D^4 - (D - 2 t)^4) of the thin-walled tube (N m^2)."""
    return E * math.pi / 64.0 * (D**4 - (D - 2.0 * wall) ** 4)


# ---------------------------------------------------------------------------------------------
# inputs, written from their definitions
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Spin:
    """omega(t) along a fixed direction: constant ``omega`` (rise_time 0) or the Eq. 33 spin-up
    omega(t) = omega/T_r [t - T_r/(2 pi) sin(2 pi t/T_r)] for t <= T_r, then omega."""

    omega: tuple
    rise_time: float = 0.0

    def __call__(self, t: float):
        w = np.asarray(self.omega, float)
        Tr = self.rise_time
        if Tr <= 0.0 or t >= Tr:
            return w, np.zeros(3)
        return (w / Tr * (t - Tr / (2 * math.pi) * math.sin(2 * math.pi * t / Tr)),
                w / Tr * (1.0 - math.cos(2 * math.pi * t / Tr)))

    @property
    def only_b1(self) -> bool:
        """omega along b1: the b1 plane is unloaded and uncoupled, so x == 0 from a straight start."""
        return self.omega[1] == 0.0 and self.omega[2] == 0.0


@dataclass(frozen=True)
class Deployment:
    """Outside length l(t): l0 + sign * distance(t) up to t_end, then held."""

    l0: float
    lf: float
    t_end: float
    profile: str       # "paper", "smooth" or "fixed"
    v: float = 0.0     # v_max (paper) or peak speed (smooth)
    t_max: float = 1500.0
    offset: float = 0.0

    @property
    def sign(self) -> float:
        return float(np.sign(self.lf - self.l0))

    def distance(self, t: float) -> float:
        t = min(max(t, 0.0), self.t_end)
        if self.profile == "fixed":
            return 0.0
        if self.profile == "smooth":
            D = self.t_end
            return self.v * (t / 2 - D / (4 * math.pi) * math.sin(2 * math.pi * t / D))
        return _paper_distance(t, self.v, self.t_max, self.offset, self.sign < 0)

    def __call__(self, t: float, left: bool = False):
        """(l, l_dot, l_ddot) at time t (``left``: the limit from before t, at a jump)."""
        length = self.l0 + self.sign * self.distance(t)
        inside = 0.0 < t <= self.t_end if left else 0.0 <= t < self.t_end
        if self.profile == "fixed" or not inside:
            return length, 0.0, 0.0
        if self.profile == "smooth":
            w = math.pi / self.t_end
            s, a = self.v * math.sin(w * t) ** 2, self.v * w * math.sin(2 * w * t)
        else:
            tau, T = t + self.offset, self.t_max
            if self.sign < 0:      # Eq. 35
                s, a = self.v * (1 - ((T - tau) / T) ** 3), 3 * self.v * (T - tau) ** 2 / T**3
            else:                  # Eq. 34
                s, a = self.v * (1 - (tau / T) ** 3), -3 * self.v * tau**2 / T**3
        return length, self.sign * s, self.sign * a

    def time_at_length(self, target: float) -> float:
        return brentq(lambda t: self.l0 + self.sign * self.distance(t) - target, 0.0, self.t_end,
                      xtol=1e-12, rtol=1e-15)


def _paper_distance(t, v, T, offset, retract):
    """Integral of Eq. 35 (retract) or Eq. 34 over profile time [offset, offset + t]."""
    tau0, tau = offset, offset + t
    if retract:
        return v * (t - ((T - tau0) ** 4 - (T - tau) ** 4) / (4 * T**3))
    return v * (t - (tau**4 - tau0**4) / (4 * T**3))


def paper_deployment(l0: float, lf: float, v_max: float = 0.133, t_max: float = 1500.0) -> Deployment:
    """The paper's timing: a retraction runs Eq. 35 from profile time 0 (zero speed, abrupt stop);
    an extrusion is its time reverse, Eq. 34 over [T_max - D, T_max] (abrupt start, zero end
    speed), so both cover |lf - l0| in the same D (135 m in ~1390 s)."""
    dist = abs(lf - l0)
    D = brentq(lambda t: _paper_distance(t, v_max, t_max, 0.0, True) - dist, 0.0, t_max, xtol=1e-12)
    offset = 0.0 if lf < l0 else t_max - D
    return Deployment(l0, lf, D, "paper", v_max, t_max, offset)


def smooth_deployment(l0: float, lf: float, duration: float) -> Deployment:
    """speed v sin^2(pi t/D), v = 2 |lf - l0| / D (zero speed and acceleration at both ends)."""
    return Deployment(l0, lf, duration, "smooth", 2 * abs(lf - l0) / duration)


def fixed_length(length: float) -> Deployment:
    return Deployment(length, length, 0.0, "fixed")


# ---------------------------------------------------------------------------------------------
# elements
# ---------------------------------------------------------------------------------------------
def _hermite(xi):
    """Standard cubics in local xi (rows: points): H, dH/dxi, d2H/dxi2 for the dof order
    (w_left, h theta_left, w_right, h theta_right) -- the h factors applied by the caller."""
    xi = np.atleast_1d(xi)
    H = np.stack([1 - 3 * xi**2 + 2 * xi**3, xi - 2 * xi**2 + xi**3,
                  3 * xi**2 - 2 * xi**3, xi**3 - xi**2], axis=-1)
    dH = np.stack([-6 * xi + 6 * xi**2, 1 - 4 * xi + 3 * xi**2,
                   6 * xi - 6 * xi**2, 3 * xi**2 - 2 * xi], axis=-1)
    d2H = np.stack([-6 + 12 * xi, -4 + 6 * xi, 6 - 12 * xi, -2 + 6 * xi], axis=-1)
    return H, dH, d2H


def _regular_element(h, s0, rho, EI):
    """Element [s0, s0 + h], dofs (w, theta) at both ends: mass, bending stiffness,
    int rho sigma N'N'^T, int rho sigma^2 N'N'^T, int rho N, int rho sigma N."""
    H, dH, d2H = _hermite(_GX)
    sc = np.array([1.0, h, 1.0, h])
    N, dN, d2N = H * sc, dH * sc / h, d2H * sc / h**2
    s = s0 + h * _GX
    w = _GW * h
    return {"M": (N.T * (w * rho)) @ N, "K": (d2N.T * (w * EI)) @ d2N,
            "Ks": (dN.T * (w * rho * s)) @ dN, "Kss": (dN.T * (w * rho * s**2)) @ dN,
            "g1": N.T @ (w * rho), "gs": N.T @ (w * rho * s)}


def _root_element(s0, hr, ldot, lddot, rho, EI, length):
    """Root element [s0, l], the exit node clamped, so only node m's dofs (w, theta) remain.
    phi = (H1(xi), h_r H2(xi)), xi = (sigma - s0)/h_r, h_r = l - s0 moving with l_dot; returns
    the element integrals and phi, phi_dot, phi_sigma, phi_sigma_dot at any xi (for a split)."""
    def fields(xi):
        H, dH, d2H = _hermite(xi)
        H, dH, d2H = H[:, :2], dH[:, :2], d2H[:, :2]
        xd = -xi * ldot / hr
        xdd = 2 * xi * ldot**2 / hr**2 - xi * lddot / hr
        xd, xdd = xd[:, None], xdd[:, None]
        phi = np.column_stack([H[:, 0], hr * H[:, 1]])
        phid = np.column_stack([dH[:, 0] * xd[:, 0], ldot * H[:, 1] + hr * dH[:, 1] * xd[:, 0]])
        phidd = np.column_stack([
            d2H[:, 0] * xd[:, 0] ** 2 + dH[:, 0] * xdd[:, 0],
            lddot * H[:, 1] + 2 * ldot * dH[:, 1] * xd[:, 0]
            + hr * (d2H[:, 1] * xd[:, 0] ** 2 + dH[:, 1] * xdd[:, 0])])
        dphi = np.column_stack([dH[:, 0] / hr, dH[:, 1]])
        dphid = np.column_stack([d2H[:, 0] * xd[:, 0] / hr - dH[:, 0] * ldot / hr**2,
                                 d2H[:, 1] * xd[:, 0]])
        d2phi = np.column_stack([d2H[:, 0] / hr**2, d2H[:, 1] / hr])
        return phi, phid, phidd, dphi, dphid, d2phi

    phi, phid, phidd, dphi, _, d2phi = fields(_GX)
    s = s0 + hr * _GX
    z = length - s
    w = _GW * hr
    out = {"M": (phi.T * (w * rho)) @ phi, "K": (d2phi.T * (w * EI)) @ d2phi,
           "Ks": (dphi.T * (w * rho * s)) @ dphi, "Kss": (dphi.T * (w * rho * s**2)) @ dphi,
           "g1": phi.T @ (w * rho), "gs": phi.T @ (w * rho * s),
           "B": (phi.T * (w * rho)) @ phid, "D": (phi.T * (w * rho)) @ phidd,
           "bz": phid.T @ (w * rho * z), "dz": phidd.T @ (w * rho * z),
           "curv": np.array([6.0 / hr**2, 2.0 / hr])}     # w_sigma_sigma at the exit
    out["fields"] = fields
    return out


class _Mesh:
    """Regular part of the mesh: m elements of length h from the tip, nodes 0..m (2(m+1) dofs)."""

    def __init__(self, m, h, rho, EI):
        self.m, self.h = m, h
        n = 2 * (m + 1)
        self.n = n
        acc = {k: np.zeros((n, n)) for k in ("M", "K", "Ks", "Kss")}
        acc.update(g1=np.zeros(n), gs=np.zeros(n))
        for e in range(m):
            el = _regular_element(h, e * h, rho, EI)
            i = slice(2 * e, 2 * e + 4)
            for k in ("M", "K", "Ks", "Kss"):
                acc[k][i, i] += el[k]
            acc["g1"][i] += el["g1"]
            acc["gs"][i] += el["gs"]
        self.parts = acc


class _Damping:
    """Modal damping of the non-rotating mesh as a function of h_r: C = M Phi diag(2 zeta_k w_k)
    Phi^T M and P = C M^-1 restricted to the root node's two columns (the damping of the
    transport part B u of the material velocity).  Chebyshev-interpolated in h_r over [lo, hi]
    (exact when lo == hi)."""

    def __init__(self, mesh, lo, hi, zeta, damped_modes, rho, EI, points):
        self.mesh, self.zeta, self.damped, self.rho, self.EI = mesh, zeta, damped_modes, rho, EI
        if hi - lo < 1e-12 * max(hi, 1.0):
            self.nodes = np.array([lo])
        else:
            k = np.arange(points)
            self.nodes = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos(math.pi * (k + 0.5) / points)
            self.weights = (-1.0) ** k * np.sin(math.pi * (k + 0.5) / points)
        pairs = [self.exact(hr) for hr in self.nodes]
        self.C = np.stack([c for c, _ in pairs])
        self.P = np.stack([q for _, q in pairs])

    def exact(self, hr):
        mesh = self.mesh
        root = _root_element(mesh.m * mesh.h, hr, 0.0, 0.0, self.rho, self.EI, mesh.m * mesh.h + hr)
        M, K = mesh.parts["M"].copy(), mesh.parts["K"].copy()
        M[-2:, -2:] += root["M"]
        K[-2:, -2:] += root["K"]
        lam, phi = eigh(K, M)
        c = 2.0 * self.zeta * np.sqrt(np.abs(lam))
        if self.damped is not None:
            c[int(self.damped):] = 0.0
        mphi = M @ phi
        return (mphi * c) @ mphi.T, (mphi * c) @ phi[-2:, :].T

    def __call__(self, hr):
        if len(self.nodes) == 1:
            return self.C[0], self.P[0]
        d = hr - self.nodes
        j = np.flatnonzero(np.abs(d) < 1e-14 * hr)
        if j.size:
            return self.C[j[0]], self.P[j[0]]
        c = self.weights / d
        c = c / c.sum()
        return np.tensordot(c, self.C, axes=1), np.tensordot(c, self.P, axes=1)


# ---------------------------------------------------------------------------------------------
# the system at one instant
# ---------------------------------------------------------------------------------------------
class _System:
    """Mass, damping/gyroscopic and stiffness matrices and the load of the active planes at
    time t on one mesh:  MM a + CC v + KK u = FF  (module docstring; u = nodal values)."""

    def __init__(self, mesh, damping, spin, dep, r, rho, EI, planes):
        self.mesh, self.damping, self.spin, self.dep = mesh, damping, spin, dep
        self.r, self.rho, self.EI, self.planes = r, rho, EI, planes

    def at(self, t, left=False):
        mesh, p = self.mesh, self.mesh.parts
        length, ld, ldd = self.dep(t, left)
        w, wd = self.spin(t)
        s0 = mesh.m * mesh.h
        hr = length - s0
        root = _root_element(s0, hr, ld, ldd, self.rho, self.EI, length)
        n = mesh.n
        b = slice(n - 2, n)
        M, K, Ks, Kss = (p[k].copy() for k in ("M", "K", "Ks", "Kss"))
        g1, gs = p["g1"].copy(), p["gs"].copy()
        for A, k in ((M, "M"), (K, "K"), (Ks, "Ks"), (Kss, "Kss")):
            A[b, b] += root[k]
        g1[b] += root["g1"]
        gs[b] += root["gs"]
        B = np.zeros((n, n))
        B[b, b] = root["B"]
        wp2 = w[0] ** 2 + w[1] ** 2
        Kb = K + (wp2 * (self.r + length) - ldd) * Ks - 0.5 * wp2 * Kss    # + int N phi' phi'^T
        Kb[b, b] += root["D"]
        gZ = (self.r + length) * g1 - gs
        C, P = self.damping(hr)
        CB = np.zeros((n, n))
        CB[:, b] = P @ root["B"]               # damping of the transport velocity B u
        bz, dz = np.zeros(n), np.zeros(n)
        bz[b], dz[b] = root["bz"], root["dz"]
        return dict(
            t=t, l=length, ld=ld, ldd=ldd, w=w, wd=wd, hr=hr, M=M, B=B, C=C, CB=CB, g1=g1, gZ=gZ,
            gz=length * g1 - gs, bz=bz, dz=dz, curv=root["curv"],
            Dx=Kb - (w[1] ** 2 + w[2] ** 2) * M, Dy=Kb - (w[0] ** 2 + w[2] ** 2) * M,
            Fx=-2 * w[1] * ld * g1 - (wd[1] + w[0] * w[2]) * gZ,
            Fy=2 * w[0] * ld * g1 + (wd[0] - w[1] * w[2]) * gZ,
            cxy=w[0] * w[1] - wd[2],           # a1 contains (w1 w2 - w3') y
            cyx=w[0] * w[1] + wd[2])           # a2 contains (w1 w2 + w3') x

    def matrices(self, S):
        M, B = S["M"], S["B"]
        Cd = 2 * B + S["C"]
        if self.planes == ("y",):
            return M, Cd, S["Dy"] + S["CB"], S["Fy"]
        w3 = S["w"][2]
        Z = np.zeros_like(M)
        MM = np.block([[M, Z], [Z, M]])
        CC = np.block([[Cd, -2 * w3 * M], [2 * w3 * M, Cd]])
        KK = np.block([[S["Dx"] + S["CB"], S["cxy"] * M - 2 * w3 * B],
                       [S["cyx"] * M + 2 * w3 * B, S["Dy"] + S["CB"]]])
        return MM, CC, KK, np.concatenate([S["Fx"], S["Fy"]])

    def accel(self, S, u, v):
        MM, CC, KK, FF = self.matrices(S)
        return lu_solve(lu_factor(MM), FF - CC @ v - KK @ u)

    def planes_of(self, x):
        """(x-plane, y-plane) parts of a nodal vector (x == 0 when only the y plane is active)."""
        n = self.mesh.n
        if self.planes == ("y",):
            return np.zeros(n), x
        return x[:n], x[n:]

    def outputs(self, S, u, v, a):
        """Tip deflections and root moments (inertia, elastic and damping parts)."""
        (ux, uy), (vx, vy), (ax, ay) = self.planes_of(u), self.planes_of(v), self.planes_of(a)
        w, wd, rho, length = S["w"], S["wd"], self.rho, S["l"]
        gz, bz, dz, g1, gZ = S["gz"], S["bz"], S["dz"], S["g1"], S["gZ"]
        wp2 = w[0] ** 2 + w[1] ** 2
        i_z = rho * length**2 / 2                                   # int rho z
        i_zZ = rho * (self.r * length**2 / 2 + length**3 / 3)      # int rho z Z
        za1 = (gz @ ax + 2 * bz @ vx + dz @ ux - 2 * w[2] * (gz @ vy + bz @ uy)
               + S["cxy"] * (gz @ uy) - (w[1] ** 2 + w[2] ** 2) * (gz @ ux)
               + 2 * w[1] * S["ld"] * i_z + (wd[1] + w[0] * w[2]) * i_zZ)
        za2 = (gz @ ay + 2 * bz @ vy + dz @ uy + 2 * w[2] * (gz @ vx + bz @ ux)
               + S["cyx"] * (gz @ ux) - (w[0] ** 2 + w[2] ** 2) * (gz @ uy)
               - 2 * w[0] * S["ld"] * i_z - (wd[0] - w[1] * w[2]) * i_zZ)
        xa3 = S["ldd"] * (g1 @ ux) - wp2 * (gZ @ ux)
        ya3 = S["ldd"] * (g1 @ uy) - wp2 * (gZ @ uy)
        mg = lu_solve(lu_factor(S["M"]), gz)                  # f_d moment: gz^T M^-1 f_d
        return {"length": length, "x1": ux[0], "y1": uy[0],
                "M1": ya3 - za2, "M2": za1 - xa3,
                "M1_elastic": self.EI * S["curv"] @ uy[-2:],
                "M2_elastic": -self.EI * S["curv"] @ ux[-2:],
                "M1_damping": mg @ (S["C"] @ vy + S["CB"] @ uy),
                "M2_damping": -(mg @ (S["C"] @ vx + S["CB"] @ ux))}


# ---------------------------------------------------------------------------------------------
# remeshing
# ---------------------------------------------------------------------------------------------
def _split(sysm, t, u, v):
    """Extrusion: node m+1 inserted at the root element's midpoint, its displacement, slope,
    material velocity and slope rate taken from the root element's cubic (exact)."""
    mesh = sysm.mesh
    length, ld, ldd = sysm.dep(t, True)
    s0 = mesh.m * mesh.h
    hr = length - s0
    root = _root_element(s0, hr, ld, ldd, sysm.rho, sysm.EI, length)
    phi, phid, _, dphi, dphid, _ = root["fields"](np.array([mesh.h / hr]))
    nu, nv = [], []
    for uu, vv in zip(sysm.planes_of(u), sysm.planes_of(v)):
        um, vm = uu[-2:], vv[-2:]
        nu.append(np.concatenate([uu, [phi[0] @ um, dphi[0] @ um]]))
        nv.append(np.concatenate([vv, [phi[0] @ vm + phid[0] @ um, dphi[0] @ vm + dphid[0] @ um]]))
    k = 1 if sysm.planes == ("y",) else 0
    return np.concatenate(nu[k:]), np.concatenate(nv[k:])


def _merge(sysm, u, v):
    """Retraction: node m dropped; node m-1 keeps its own (material) state."""
    k = 1 if sysm.planes == ("y",) else 0
    return (np.concatenate([p[:-2] for p in sysm.planes_of(u)][k:]),
            np.concatenate([p[:-2] for p in sysm.planes_of(v)][k:]))


# ---------------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------------
def _alpha_step(sysm, ta, tb, u, v, acc, rho_inf, left):
    """One generalised-alpha step (Chung & Hulbert 1993) of MM a + CC v + KK u = FF, the
    equation enforced at t_{n+1-alpha_f} with the matrices evaluated there: second order,
    unconditionally stable, spectral radius rho_inf at high frequency (1: the trapezoidal rule).
    Its ``acc`` is the method's own acceleration; outputs re-solve the equation of motion."""
    am = (2 * rho_inf - 1) / (rho_inf + 1)
    af = rho_inf / (rho_inf + 1)
    gamma = 0.5 - am + af
    beta = 0.25 * (1 - am + af) ** 2
    dt = tb - ta
    tf = tb - af * dt
    S = sysm.at(tf, left=left and af == 0.0)
    MM, CC, KK, FF = sysm.matrices(S)
    u_hat = u + dt * v + dt**2 * (0.5 - beta) * acc
    v_hat = v + dt * (1 - gamma) * acc
    lhs = (1 - am) * MM + (1 - af) * gamma * dt * CC + (1 - af) * beta * dt**2 * KK
    rhs = FF - am * MM @ acc - CC @ ((1 - af) * v_hat + af * v) - KK @ ((1 - af) * u_hat + af * u)
    a_new = lu_solve(lu_factor(lhs), rhs)
    return u_hat + beta * dt**2 * a_new, v_hat + gamma * dt * a_new, a_new


def _initial_mesh_elements(length, h, growing):
    """Full elements m so that the root element h_r = l - m h lies in [h, 2h) (extrusion,
    fixed) or (h, 2h] (retraction)."""
    m = int(math.floor(length / h + 1e-9)) - 1 if growing else int(math.ceil(length / h - 1e-9)) - 2
    if m < 0:
        raise ValueError(f"element length h = {h} m is too long for the length {length} m "
                         f"(needs l >= 2 h)")
    return m


def _remesh_times(dep, h, m, growing):
    """Times at which h_r reaches 2h (extrusion: split) or h (retraction: merge), strictly inside
    the deployment."""
    out = []
    if dep.profile == "fixed":
        return out
    while True:
        target = m * h + (2 * h if growing else h)
        if (growing and target >= dep.lf - 1e-9) or (not growing and (target <= dep.lf + 1e-9 or m < 1)):
            return out
        out.append(dep.time_at_length(target))
        m += 1 if growing else -1


def simulate(spin: Spin, dep: Deployment, t_end: float, h: float = 2.5, zeta: float = 0.05,
             damped_modes: int | None = None, initial: str = "rest", r: float = 0.0,
             rho: float = WISP_RHO, EI: float | None = None, dt: float = 0.1, dt_out: float = 1.0,
             rho_inf: float = 0.0, cheb_points: int = 16) -> dict:
    """Response of the growing/shrinking beam from t = 0 to ``t_end``, sampled every ``dt_out``.

    ``h``: regular element length (the root element's length stays in [h, 2h]).
    ``dt``: time step of the generalised-alpha scheme (``rho_inf``: its high-frequency spectral
    radius); steps also end on every remeshing event and on every discontinuity of the inputs
    (end of deployment, end of spin-up), where the acceleration is re-solved from the equations
    of motion.
    ``initial``: "rest" (undeformed) or "steady" (steady-spin equilibrium of the initial length).
    ``damped_modes``: None (every FE mode damped at zeta) or k (the k lowest per plane).
    Returns arrays t, length, x1, y1, M1, M2, M (= hypot), M1/M2 _elastic and _damping, and
    ``n_remesh``, ``steps``, ``elapsed_s``.
    """
    if initial not in ("steady", "rest"):
        raise ValueError(f"initial must be 'rest' or 'steady', not {initial!r}")
    t0 = time.perf_counter()
    with _one_blas_thread():
        out = _run(spin, dep, t_end, h, zeta, damped_modes, initial, r, rho,
                   wisp_EI() if EI is None else EI, dt, dt_out, rho_inf, cheb_points)
    out["elapsed_s"] = time.perf_counter() - t0
    return out


def _run(spin, dep, t_end, h, zeta, damped_modes, initial, r, rho, EI, dt, dt_out, rho_inf,
         cheb_points):
    planes = ("y",) if spin.only_b1 else ("x", "y")
    growing = dep.lf > dep.l0 or dep.profile == "fixed"
    m = _initial_mesh_elements(dep.l0, h, growing)
    events = [e for e in _remesh_times(dep, h, m, growing) if e < t_end]
    bounds = sorted({0.0, t_end, *events,
                     *[c for c in (dep.t_end, spin.rise_time) if 0 < c < t_end]})
    t_out = np.arange(0.0, t_end + 0.5 * dt_out, dt_out)
    t_out = t_out[t_out <= t_end + 1e-9]
    meshes, damp = {}, {}

    def system(mm, t_mid):
        if mm not in meshes:
            meshes[mm] = _Mesh(mm, h, rho, EI)
        if dep.profile != "fixed" and t_mid < dep.t_end:
            lo, hi = h, 2 * h
        else:
            lo = hi = dep(t_mid)[0] - mm * h
        if (mm, lo, hi) not in damp:
            damp[mm, lo, hi] = _Damping(meshes[mm], lo, hi, zeta, damped_modes, rho, EI, cheb_points)
        return _System(meshes[mm], damp[mm, lo, hi], spin, dep, r, rho, EI, planes)

    sysm = system(m, 0.5 * bounds[1])
    size = sysm.mesh.n * len(planes)
    if initial == "steady":
        held = Spin(tuple(spin(0.0)[0]))
        still = _System(sysm.mesh, sysm.damping, held, fixed_length(dep.l0), r, rho, EI, planes)
        _, _, KK, FF = still.matrices(still.at(0.0))
        u = lu_solve(lu_factor(KK), FF)
    else:
        u = np.zeros(size)
    v = np.zeros(size)
    rows, steps = [], 0
    for a_, b_ in zip(bounds[:-1], bounds[1:]):
        sysm = system(m, 0.5 * (a_ + b_))
        last = b_ == bounds[-1]
        k = max(1, int(math.ceil((b_ - a_) / dt - 1e-9)))
        grid = np.unique(np.concatenate([a_ + (b_ - a_) * np.arange(k + 1) / k,
                                         t_out[(t_out > a_) & (t_out < b_)]]))
        grid = grid[(grid - a_ > 1e-9) & (b_ - grid > 1e-9)]
        grid = np.concatenate([[a_], grid, [b_]])
        S = sysm.at(a_)
        acc = sysm.accel(S, u, v)
        for j, tn in enumerate(grid):
            if j:
                u, v, acc = _alpha_step(sysm, grid[j - 1], tn, u, v, acc, rho_inf, left=tn == b_)
                steps += 1
            if (tn < b_ or last) and np.any(np.abs(t_out - tn) < 1e-9):
                S = sysm.at(tn, left=tn == b_)
                rows.append((tn, sysm.outputs(S, u, v, sysm.accel(S, u, v))))
        if b_ in events:
            u, v = _split(sysm, b_, u, v) if growing else _merge(sysm, u, v)
            m += 1 if growing else -1
    out = {key: np.array([row[key] for _, row in rows]) for key in rows[0][1]}
    out["t"] = np.array([tn for tn, _ in rows])
    out["M"] = np.hypot(out["M1"], out["M2"])
    out.update(n_remesh=len(events), steps=steps)
    return out


def peaks(res: dict) -> dict:
    """Peaks of |x1|, |y1| and M on the output grid."""
    return {k: float(np.max(np.abs(res[k]))) for k in ("x1", "y1", "M")}


def spinning_frequencies(length: float, omega, h: float = 2.5, count: int = 4, r: float = 0.0,
                         rho: float = WISP_RHO, EI: float | None = None) -> np.ndarray:
    """Lowest ``count`` undamped frequencies (rad/s) of the fixed-length beam spinning at constant
    omega (both planes): eigenvalues i w of M u'' + G u' + K u = 0 in first-order form."""
    EI = wisp_EI() if EI is None else EI
    m = _initial_mesh_elements(length, h, True)
    mesh = _Mesh(m, h, rho, EI)
    hr = length - m * h
    sysm = _System(mesh, _Damping(mesh, hr, hr, 0.0, None, rho, EI, 1), Spin(tuple(omega)),
                   fixed_length(length), r, rho, EI, ("x", "y"))
    MM, CC, KK, _ = sysm.matrices(sysm.at(0.0))
    n = MM.shape[0]
    with _one_blas_thread():
        lu = lu_factor(MM)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-lu_solve(lu, KK), -lu_solve(lu, CC)]])
        lam = eig(A, right=False)
    return np.sort(np.abs(lam.imag[lam.imag > 0]))[:count]


def paper_case(name: str, zeta: float = 0.05, h: float = 2.5, **kw) -> dict:
    """The paper's Figs. 1, 2, 5, 6: 15 <-> 150 m with the paper's timing, 600 s of hold,
    omega = 1 deg/s b1 (Figs. 1, 2) or omega1 = (1/1.01)^0.5 deg/s, omega3 = 0.1 omega1 (Eq. 36,
    Figs. 5, 6); extrusions start at rest undeformed, retractions in the steady-spin equilibrium."""
    w5 = math.sqrt(1 / 1.01) * DEG
    spin = {"fig1": (DEG, 0.0, 0.0), "fig2": (DEG, 0.0, 0.0), "fig5": (w5, 0.0, 0.1 * w5),
            "fig6": (w5, 0.0, 0.1 * w5)}[name]
    extrude = name in ("fig1", "fig5")
    dep = paper_deployment(15.0, 150.0) if extrude else paper_deployment(150.0, 15.0)
    return simulate(Spin(spin), dep, dep.t_end + 600.0, h=h, zeta=zeta,
                    initial="rest" if extrude else "steady", **kw)
