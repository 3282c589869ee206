"""The fully nonlinear particle chain: exact kinematics, O(n) equations of motion.

Same substitute system as the linear model (docs/model.md): particles P_1 (tip) ...
P_{n+2}, massless rigid links of length L, P_{n+1} on the b3 axis at distance d(t) from O,
P_{n+2} inside B. Nothing is linearised here. Full statement: ``docs/nonlinear.md``.

Coordinates and state
---------------------
The state is the lateral position and velocity of the free particles relative to B,
``y = [x_1..x_n, y_1..y_n, xdot_1..xdot_n, ydot_1..ydot_n]`` (minimal coordinates). The axial
positions come from the exact link constraint, z_k = d + sum_{l>=k} s_l with
s_l = sqrt(L^2 - (x_l - x_{l+1})^2 - (y_l - y_{l+1})^2) (x_{n+1} = y_{n+1} = 0), so the state is
always on the constraint manifold (no drift, no projection).

Equations of motion: link tensions (Lagrange multipliers), a tridiagonal solve
-----------------------------------------------------------------------------
Newton's law for each particle in the rotating frame B, with the link forces as unknowns:

    m_k rddot_k = F_k - m_k c_k + lam_k l_k - lam_{k-1} l_{k-1},     l_k = r_k - r_{k+1},
    c_k = 2 w x rdot_k + wdot x r_k + w x (w x r_k)          (Coriolis, Euler, centrifugal: exact)

(lam_0 = 0; P_{n+1} moves as prescribed, rddot_{n+1} = d_ddot b3). The second time derivative of
each link constraint |l_k|^2 = L^2, l_k . (rddot_k - rddot_{k+1}) = -|ldot_k|^2, gives n equations
for the n multipliers whose matrix is G M^-1 G^T: symmetric positive definite and TRIDIAGONAL
(diagonal L^2 (1/m_k + 1/m_{k+1}) with 1/m_{n+1} = 0, off-diagonal -l_k.l_{k+1}/m_{k+1}). One
LAPACK ``ptsv`` call solves it in O(n); the lateral components of rddot_k are the state
derivative. This is the exact minimal-coordinate dynamics (the Lagrange equations of the
constrained chain), written without ever forming the dense mass matrix
M(u) = diag(m) + Jz^T diag(m) Jz of the minimal-coordinate form (tests/truths/exact_chain.py).

Springs: finite relative rotation of consecutive links
------------------------------------------------------
Link unit vectors e_i = l_i / L (towards the tip), e_{n+1} = b3. Joint i (at P_{i+1}) measures the
rotation of E_i relative to E_{i+1} by the rotation vector that turns e_{i+1} into e_i:

    phi_i = theta_i (e_{i+1} x e_i)/|e_{i+1} x e_i|,   theta_i = angle(e_{i+1}, e_i) in [0, pi/2),

computed as phi_i = g(w) c / C with c = e_{i+1} x e_i, C = e_{i+1}.e_i, w = |c|^2/C^2,
g(w) = arctan(sqrt w)/sqrt w (analytic; a series for small w). Its components in B are the two
bending senses: thetax_i = phi_i.b2 (bending that moves the chain along b1, modulus KX_i = the
EI moduli of ``chain.spring_moduli``), thetay_i = -phi_i.b1 (along b2, KY_i from EJ), and

    V = 1/2 sum_i (KX_i thetax_i^2 + KY_i thetay_i^2).

Small deflections: phi_i = b3 x (e_i - e_{i+1}) + O(u^3) so thetax_i -> (x_i - 2x_{i+1} + x_{i+2})/L,
the paper's joint rotations. With EI = EJ, V = 1/2 sum K_i theta_i^2 is frame-indifferent. The
particle forces F_k = -dV/dr_k come from the analytic gradient of V with respect to e_k and
e_{k-1} (``_spring_gradients``).

Damping (modal-equivalent)
--------------------------
Lateral forces -C udot with C = M Phi diag(2 zeta_i Omega_i) Phi^T M per principal plane, built
from ALL n mass-normalised modes of each plane of the non-rotating, small-deflection chain of the
current stage (so every mode of the linearised, non-rotating chain has exactly the damping ratio
zeta_i). zeta: the scenario's value, or its list x1, y1, x2, y2, ...; modes beyond the list take
the last value given for their plane. A lateral force on P_k does exactly the generalised force
-C udot in the minimal coordinates (the lateral rows of dr_k/du are the identity).

Stages
------
Extrusion: when d reaches r + L the particle on the axis becomes free P_{n+1} with zero lateral
displacement and velocity; every other particle keeps its state, and the physical state is
continuous (z and zdot included). Retraction: when d reaches r, P_n goes onto the axis and its
lateral state is dropped; the others keep theirs. No least-squares fit.

Root moment (Eq. 52, exact): M = sum_{k=1}^n (r_k - r b3) x m_k a_k with the exact inertial
accelerations a_k = rddot_k + c_k; M1 = M.b1, M2 = M.b2.

Initial state ``steady_spin``: the nonlinear static equilibrium in B under the spin at t = 0 held
steady (wdot = d_dot = d_ddot = 0), by Newton's method from the linear solution.

Time integration
----------------
Default: an exponential Runge-Kutta method (Hochbruck & Ostermann 2005, stiff order four) for
y' = J y + N, N = f - J y, J = the stage's linear non-rotating Jacobian [[0, I], [-M^-1 K, -M^-1 C]]
(eigen-decomposition in closed form, ``modal_eigensystem``), with step control on an embedded
second-order solution (``tol``) and a continuous extension for the outputs. The stiff chain modes
(~58 rad/s for L = 5 m) are propagated exactly; steps follow the forcing, the frame terms, the
nonlinearity and the ringing after each stage switch. scipy's solve_ivp methods are available
(``method="Radau"``, ``"DOP853"``, ...) but resolve every oscillation (Fig. 1 with Radau at rtol
1e-8: 907k right-hand-side evaluations, ~840 s; the default: ~14k). ``Model(linearised=True)``
integrates the exact linearisation of the same chain (the linear theory with all 2n modes) with
the same integrator, for calibration. See docs/nonlinear.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.linalg.lapack import dptsv

from ..chain import particle_masses, spring_moduli, stiffness_matrix
from ..inputs import ScenarioInputs
from ..integrate import SimulationError
from ..result import Result
from ..scenario import Scenario
from ..stages import ChainStages
from . import chain as linear_chain

RTOL = 1e-8  # for the scipy (reference) methods
METHOD = "exponential"  # default: the exponential RK4 below; or any solve_ivp method ("Radau", "DOP853", ...)
H_MAX_S = 10.0  # exponential integrator: largest step (outputs come from the dense formula)
TOL = 1e-4  # exponential integrator: local error per step relative to the chain's largest deflection (rate)
GROW, SAFETY = 2.0, 0.7  # step-size controller: largest growth per step, safety factor
H_FIRST_S = 0.01  # first step of each segment (a stage switch sets off fast transients)


class NonlinearError(SimulationError):
    """The nonlinear integration failed (a link folded past 90 degrees, or the solver gave up): a
    ``SimulationError`` like the linear models', which the CLI and the dashboard report as such."""


# ------------------------------------------------------------------------------------------------
# One stage: n free particles
# ------------------------------------------------------------------------------------------------
def _g_and_p(w):
    """g(w) = arctan(sqrt w)/sqrt w and p(w) = (1 - g)/w for w >= 0 (series below 1e-3)."""
    if w.max() < 1e-3:
        p = 1.0 / 3.0 - w * (1.0 / 5.0 - w * (1.0 / 7.0 - w * (1.0 / 9.0 - w * (1.0 / 11.0))))
        return 1.0 - w * p, p
    ws = np.maximum(w, 1e-3)
    sq = np.sqrt(ws)
    g = np.arctan(sq) / sq
    p = (1.0 - g) / ws
    small = w < 1e-3
    if small.any():
        ps = 1.0 / 3.0 - w * (1.0 / 5.0 - w * (1.0 / 7.0 - w * (1.0 / 9.0 - w * (1.0 / 11.0))))
        p = np.where(small, ps, p)
        g = np.where(small, 1.0 - w * ps, g)
    return g, p


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@dataclass
class Stage:
    """The chain with n free particles: masses, moduli, damping; exact dynamics of one stage."""

    n: int
    L: float
    m: np.ndarray  # (n,) m_1..m_n
    KX: np.ndarray  # (n,)
    KY: np.ndarray
    Cx: np.ndarray  # (n, n) modal-equivalent damping, x plane
    Cy: np.ndarray
    Kx_lin: np.ndarray  # (n, n) small-deflection stiffness C^T diag(KX) C
    Ky_lin: np.ndarray
    modes: tuple = ()  # ((Omega, Phi, zeta) of the x plane, same for y): non-rotating chain, mass-normalised

    @classmethod
    def build(cls, n: int, rho: float, EI: float, EJ: float, L: float, zeta) -> "Stage":
        m = particle_masses(n, rho, L)[:n]
        Kx, Ky = stiffness_matrix(n, EI, L), stiffness_matrix(n, EJ, L)
        zx, zy = _plane_zetas(zeta, n)
        (Cx, Ox, Px), (Cy, Oy, Py) = _modal_damping(Kx, m, zx), _modal_damping(Ky, m, zy)
        return cls(n, L, m, spring_moduli(n, EI, L), spring_moduli(n, EJ, L), Cx, Cy, Kx, Ky,
                   ((Ox, Px, zx), (Oy, Py, zy)))

    # --- geometry -------------------------------------------------------------------------------
    def links(self, x, y, xd, yd):
        """Link vectors l_k = r_k - r_{k+1} and their rates, (n, 3) each (exact constraint)."""
        dx = x - np.append(x[1:], 0.0)
        dy = y - np.append(y[1:], 0.0)
        dxd = xd - np.append(xd[1:], 0.0)
        dyd = yd - np.append(yd[1:], 0.0)
        s2 = self.L * self.L - dx * dx - dy * dy
        if np.any(s2 <= 0.0):
            raise NonlinearError("a link turned 90 degrees to the b3 axis: the chain folded (far outside "
                                 "the range of any beam model)")
        s = np.sqrt(s2)
        sd = -(dx * dxd + dy * dyd) / s
        return np.stack([dx, dy, s], -1), np.stack([dxd, dyd, sd], -1)

    def positions(self, u, ud, d, d_dot):
        n = self.n
        x, y, xd, yd = u[:n], u[n:], ud[:n], ud[n:]
        lk, lkd = self.links(x, y, xd, yd)
        z = d + np.cumsum(lk[::-1, 2])[::-1]
        zd = d_dot + np.cumsum(lkd[::-1, 2])[::-1]
        return np.stack([x, y, z], -1), np.stack([xd, yd, zd], -1), lk, lkd

    # --- springs --------------------------------------------------------------------------------
    def joint_rotations(self, lk):
        """(thetax, thetay), each (n,): B components of the finite rotation vectors phi_i."""
        e = lk / self.L
        a = np.vstack([e[1:], [0.0, 0.0, 1.0]])
        c = _cross(a, e)
        C = np.sum(a * e, -1)
        g, _ = _g_and_p(np.sum(c * c, -1) / (C * C))
        phi = (g / C)[:, None] * c
        return phi[:, 1], -phi[:, 0]

    def potential(self, u):
        lk, _ = self.links(u[: self.n], u[self.n :], np.zeros(self.n), np.zeros(self.n))
        tx, ty = self.joint_rotations(lk)
        return 0.5 * float(np.sum(self.KX * tx * tx) + np.sum(self.KY * ty * ty))

    # --- dynamics -------------------------------------------------------------------------------
    def _prepare(self):
        """Per-stage constants of the fast right-hand side."""
        n, m, L = self.n, self.m, self.L
        self._im = 1.0 / m
        self._tdiag = L * L * (1.0 / m + np.append(1.0 / m[1:], 0.0))  # tension matrix diagonal
        self._mim_next = -1.0 / m[1:]
        C = np.zeros((2 * n, 2 * n))
        C[:n, :n], C[n:, n:] = self.Cx, self.Cy
        self._C = C
        self._zero_damping = not np.any(C)

    def frame_matrix(self, w, wd):
        """[A | B] (3 x 6) with c = A r + B rdot: A = skew(wdot) + skew(w)^2, B = 2 skew(w)."""
        key = (w[0], w[1], w[2], wd[0], wd[1], wd[2])
        if key != getattr(self, "_frame_key", None):
            w1, w2, w3 = key[:3]
            v1, v2, v3 = key[3:]
            self._frame = np.array([
                [-(w2 * w2 + w3 * w3), w1 * w2 - v3, w1 * w3 + v2, 0.0, -2.0 * w3, 2.0 * w2],
                [w1 * w2 + v3, -(w1 * w1 + w3 * w3), w2 * w3 - v1, 2.0 * w3, 0.0, -2.0 * w1],
                [w1 * w3 - v2, w2 * w3 + v1, -(w1 * w1 + w2 * w2), -2.0 * w2, 2.0 * w1, 0.0]])
            self._frame_key = key
        return self._frame

    def core(self, y, w, wd, d, d_dot, d_ddot, damping=True):
        """Exact relative accelerations in B for the state y = [x, y, xdot, ydot].

        Returns (rdd (3, n), RR (6, n), c (3, n)): rddot_k; r_k (rows 0-2) and rdot_k (rows 3-5);
        the frame terms c_k = 2 w x rdot_k + wdot x r_k + w x (w x r_k) (inertial acceleration
        a_k = rdd_k + c_k).
        """
        if not hasattr(self, "_im"):
            self._prepare()
        n, L = self.n, self.L
        Y4 = y.reshape(4, n)
        LL = np.empty((6, n))  # link vectors l_k = r_k - r_{k+1} (rows 0-2) and their rates (rows 3-5)
        LL[0:2] = Y4[0:2]
        LL[3:5] = Y4[2:4]
        LL[0:2, :-1] -= Y4[0:2, 1:]
        LL[3:5, :-1] -= Y4[2:4, 1:]
        s2 = L * L - LL[0] * LL[0] - LL[1] * LL[1]
        if not s2.min() > 0.0:
            raise NonlinearError("a link turned 90 degrees to the b3 axis: the chain folded (far outside "
                                 "the range of any beam model)")
        sk = np.sqrt(s2)
        LL[2] = sk
        LL[5] = -(LL[0] * LL[3] + LL[1] * LL[4]) / sk
        l, ld = LL[:3], LL[3:]
        RR = np.empty((6, n))  # positions and velocities in B
        RR[0:2] = Y4[0:2]
        RR[3:5] = Y4[2:4]
        RR[2, ::-1] = np.cumsum(sk[::-1])
        RR[2] += d
        RR[5, ::-1] = np.cumsum(LL[5, ::-1])
        RR[5] += d_dot
        c = self.frame_matrix(w, wd) @ RR
        # springs: rotation vectors phi_i = h c_i, c_i = a_i x e_i, a_i = e_{i+1} (e_{n+1} = b3)
        E = l * (1.0 / L)
        A3 = np.empty((3, n))
        A3[:, :-1] = E[:, 1:]
        A3[:, -1] = (0.0, 0.0, 1.0)
        cr = np.empty((3, n))
        np.subtract(A3[1] * E[2], A3[2] * E[1], out=cr[0])
        np.subtract(A3[2] * E[0], A3[0] * E[2], out=cr[1])
        np.subtract(A3[0] * E[1], A3[1] * E[0], out=cr[2])
        Cd = np.vecdot(A3, E, axis=0)
        C2 = Cd * Cd
        g, p = _g_and_p(np.vecdot(cr, cr, axis=0) / C2)
        h = g / Cd
        px = self.KY * cr[0]  # P c with P = diag(KY, KX, 0): thetax = phi.b2 (KX), thetay = -phi.b1 (KY)
        py = self.KX * cr[1]
        q = (-h * p / C2) * (px * cr[0] + py * cr[1])
        hh = h * h
        px *= hh
        py *= hh
        # dV_i/de_i = h^2 Pc x a + q a and dV_i/de_{i+1} = h^2 e_i x Pc + q e_i (each modulo its own
        # argument: a component along e_k only changes the tension of link k; docs/nonlinear.md)
        G = q * A3
        G[0] += py * A3[2]
        G[1] -= px * A3[2]
        G[2] += px * A3[1] - py * A3[0]
        Va = q * E
        Va[0] -= E[2] * py
        Va[1] += E[2] * px
        Va[2] += E[0] * py - E[1] * px
        G[:, 1:] += Va[:, :-1]
        G *= 1.0 / L
        F = -G  # F_k = -(G_k - G_{k-1})/L
        F[:, 1:] += G[:, :-1]
        if damping and not self._zero_damping:
            F[:2] -= (self._C @ y[2 * n :]).reshape(2, n)
        bk = F * self._im
        bk -= c
        diff = bk.copy()
        diff[:, :-1] -= bk[:, 1:]
        diff[2, -1] -= d_ddot
        rhs = -np.vecdot(ld, ld, axis=0) - np.vecdot(l, diff, axis=0)
        if n == 1:
            lam, info = rhs / self._tdiag, 0
        else:
            off = np.vecdot(l[:, :-1], l[:, 1:], axis=0) * self._mim_next
            _, _, lam, info = dptsv(self._tdiag, off, rhs)
        if info != 0:
            raise NonlinearError(f"link-tension system singular (LAPACK ptsv info {info})")
        force = lam * l
        force[:, 1:] -= force[:, :-1].copy()
        bk += force * self._im
        return bk, RR, c

    def rhs(self, y, w, wd, d, d_dot, d_ddot, damping=True):
        rdd = self.core(y, w, wd, d, d_dot, d_ddot, damping)[0]
        return np.concatenate((y[2 * self.n :], rdd[0], rdd[1]))

    def root_moment(self, y, w, wd, d, d_dot, d_ddot, exit_offset):
        """Eq. 52 exact: sum_k (r_k - r b3) x m_k a_k, a_k = rddot_k + c_k. Returns the 3-vector (B)."""
        rdd, RR, c = self.core(y, np.asarray(w, float), np.asarray(wd, float), d, d_dot, d_ddot)
        rR = RR[:3].copy()
        rR[2] -= exit_offset
        f = self.m * (rdd + c)
        return np.array([np.dot(rR[1], f[2]) - np.dot(rR[2], f[1]), np.dot(rR[2], f[0]) - np.dot(rR[0], f[2]),
                         np.dot(rR[0], f[1]) - np.dot(rR[1], f[0])])

    def jacobi_integral(self, u, ud, w, d):
        """T2 - T0 + V in B (fixed d, constant w): 1/2 sum m |rdot|^2 - 1/2 sum m |w x r|^2 + V."""
        r, rd, _, _ = self.positions(u, ud, d, 0.0)
        wr = _cross(np.asarray(w, float), r)
        return (0.5 * float(np.sum(self.m * np.sum(rd * rd, -1))) - 0.5 * float(np.sum(self.m * np.sum(wr * wr, -1)))
                + self.potential(u))

    def linear_jacobian(self):
        """Jacobian of the state derivative for small deflections without spin: [[0, I], [-M^-1 K, -M^-1 C]]."""
        n = self.n
        N = 2 * n
        J = np.zeros((2 * N, 2 * N))
        J[:N, N:] = np.eye(N)
        im = 1.0 / self.m[:, None]
        J[N : N + n, :n] = -im * self.Kx_lin
        J[N + n :, n:N] = -im * self.Ky_lin
        J[N : N + n, N : N + n] = -im * self.Cx
        J[N + n :, N + n :] = -im * self.Cy
        return J


def modal_eigensystem(st: "Stage"):
    """Eigenvalues and eigenvectors (lam, V, Vi) of ``st.linear_jacobian()`` in closed form.

    Each mode (Omega, phi, zeta) of a plane is the damped oscillator q'' + 2 zeta Omega q' + Omega^2 q = 0
    with eigenvalues lam = -zeta Omega +/- i Omega sqrt(1 - zeta^2) and eigenvectors [phi; lam phi];
    the inverse uses phi^T M (mass-normalised modes). No general eigensolver is needed.
    """
    n = st.n
    N4 = 4 * n
    V = np.zeros((N4, N4), complex)
    Vi = np.zeros((N4, N4), complex)
    lam = np.zeros(N4, complex)
    col = 0
    for plane, (Om, Phi, zeta) in enumerate(st.modes):
        PhiTM = Phi.T * st.m[None, :]
        pos = slice(plane * n, (plane + 1) * n)
        vel = slice(2 * n + plane * n, 2 * n + (plane + 1) * n)
        root = np.sqrt((1.0 - zeta * zeta).astype(complex))
        lp = -zeta * Om + 1j * Om * root
        lm = -zeta * Om - 1j * Om * root
        den = lm - lp
        for j in range(n):
            for lv, sgn in ((lp[j], 0), (lm[j], 1)):
                c = col + 2 * j + sgn
                lam[c] = lv
                V[pos, c] = Phi[:, j]
                V[vel, c] = lv * Phi[:, j]
            Vi[col + 2 * j, pos] = lm[j] / den[j] * PhiTM[j]
            Vi[col + 2 * j, vel] = -1.0 / den[j] * PhiTM[j]
            Vi[col + 2 * j + 1, pos] = -lp[j] / den[j] * PhiTM[j]
            Vi[col + 2 * j + 1, vel] = 1.0 / den[j] * PhiTM[j]
        col += 2 * n
    return lam, V, Vi


def _plane_zetas(zeta, n):
    z = np.atleast_1d(np.asarray(zeta, float))
    if z.size == 1:
        return np.full(n, z[0]), np.full(n, z[0])
    zx, zy = list(z[0::2]), list(z[1::2])
    zx += [zx[-1]] * max(0, n - len(zx))
    zy += [zy[-1]] * max(0, n - len(zy))
    return np.asarray(zx[:n]), np.asarray(zy[:n])


def _modal_damping(K, m, zeta_plane):
    """M Phi diag(2 zeta Omega) Phi^T M over all n modes of one plane (Phi mass-normalised)."""
    lam, phi = eigh(K, np.diag(m))
    Om = np.sqrt(np.maximum(lam, 0.0))
    Mphi = m[:, None] * phi
    return (Mphi * (2.0 * zeta_plane * Om)) @ Mphi.T, Om, phi


# ------------------------------------------------------------------------------------------------
# Exponential Runge-Kutta integrator (Hochbruck & Ostermann 2005, stiff order 4)
# ------------------------------------------------------------------------------------------------
def _phi123(z):
    """phi_0..phi_3 of complex z (elementwise): exp(z), (e^z - 1)/z, (e^z - 1 - z)/z^2, ...

    Closed forms for |z| >= 0.1, Taylor series (12 terms, truncation < 1e-16) below."""
    z = np.asarray(z, complex)
    small = np.abs(z) < 0.1
    zs = np.where(small, 1.0, z)
    e = np.exp(z)
    p1 = (np.exp(zs) - 1.0) / zs
    p2 = (p1 - 1.0) / zs
    p3 = (p2 - 0.5) / zs
    if small.any():
        zz = z[small]
        s1 = np.ones_like(zz)
        s2 = np.ones_like(zz)
        s3 = np.ones_like(zz)
        for j in range(11, -1, -1):  # k! phi_k(z) = 1 + z/(k+1) (1 + z/(k+2) (1 + ...))
            s1 = s1 * zz / (j + 2) + 1.0
            s2 = s2 * zz / (j + 3) + 1.0
            s3 = s3 * zz / (j + 4) + 1.0
        p1[small], p2[small], p3[small] = s1, s2 / 2.0, s3 / 6.0
    return e, p1, p2, p3


def _quantise(h, h_max):
    """The largest h_max 2^(-k/4) <= h (step sizes from a fixed ladder reuse their coefficients)."""
    k = math.ceil(-4.0 * math.log2(h / h_max) - 1e-9)
    return h_max * 2.0 ** (-max(k, 0) / 4.0)


class _Exponential:
    """Fixed-step exponential RK4 for y' = J y + N(t, y), N = f - J y, in the eigenbasis of J.

    J is the Jacobian of the exact right-hand side at the start of a segment (finite differences),
    so the stiff, oscillatory linear part (all 2n chain modes, damping, frame terms at that time)
    is propagated exactly whatever the step; the step only has to follow how N varies (the
    forcing, the slow change of the inputs within the segment, the geometric nonlinearity).
    Scheme: Hochbruck & Ostermann (2005), five stages, stiff order four.
    """

    def __init__(self, J=None, eigensystem=None):
        if eigensystem is None:
            lam, V = np.linalg.eig(J)
            Vi = np.linalg.inv(V)
        else:
            lam, V, Vi = eigensystem
        self.lam = lam
        self.cond = float(np.abs(V).sum(0).max() * np.abs(Vi).sum(0).max())  # 1-norm condition number
        # Real stacked forms (no complex or mixed-type BLAS calls, which are slow for small sizes):
        # y = Re(V eta) = W @ eta.view(float); eta = Vi y  <=>  eta.view(float) = U @ y.
        m = lam.size
        self.W = np.empty((m, 2 * m))
        self.W[:, 0::2], self.W[:, 1::2] = V.real, -V.imag
        self.U = np.empty((2 * m, m))
        self.U[0::2], self.U[1::2] = Vi.real, Vi.imag
        self._coef: dict = {}

    def to_modal(self, y):
        return (self.U @ y).view(complex)

    def to_physical(self, eta):
        return self.W @ eta.view(float)

    def coefficients(self, h):
        key = round(h, 12)
        c = self._coef.get(key)
        if c is None:
            e1, p1, p2, p3 = _phi123(h * self.lam)
            eh, q1, q2, q3 = _phi123(0.5 * h * self.lam)
            a52 = 0.5 * q2 - p3 + 0.25 * p2 - 0.5 * q3
            a54 = 0.25 * q2 - a52
            c = dict(e1=e1, eh=eh, a21=0.5 * q1, a31=0.5 * q1 - q2, a32=q2, a41=p1 - 2 * p2, a42=p2,
                     a51=0.5 * q1 - 2 * a52 - a54, a52=a52, a54=a54,
                     b1=p1 - 3 * p2 + 4 * p3, b4=-p2 + 4 * p3, b5=4 * p2 - 8 * p3)
            if len(self._coef) > 256:
                self._coef.clear()
            self._coef[key] = c
        return c

    def step(self, f, t, eta, h):
        """One step from modal state eta (complex) at t; f(t, y_real) is the full right-hand side.

        In modal coordinates N = f - J y becomes V^-1 f(V eta) - lam * eta (no product with J)."""
        c = self.coefficients(h)
        W, U, lam = self.W, self.U, self.lam

        def nu(tt, e):
            return (U @ f(tt, W @ e.view(float))).view(complex) - lam * e

        n1 = nu(t, eta)
        e2 = c["eh"] * eta
        u2 = e2 + h * c["a21"] * n1
        n2 = nu(t + 0.5 * h, u2)
        u3 = e2 + h * (c["a31"] * n1 + c["a32"] * n2)
        n3 = nu(t + 0.5 * h, u3)
        u4 = c["e1"] * eta + h * (c["a41"] * n1 + c["a42"] * (n2 + n3))
        n4 = nu(t + h, u4)
        u5 = e2 + h * (c["a51"] * n1 + c["a52"] * (n2 + n3) + c["a54"] * n4)
        n5 = nu(t + 0.5 * h, u5)
        new = c["e1"] * eta + h * (c["b1"] * n1 + c["b4"] * n4 + c["b5"] * n5)
        # u4 is a second-order approximation at t + h: new - u4 estimates the local error.
        return new, new - u4, (eta, n1, n5, n4)

    def dense(self, saved, h, theta):
        """Solution at t + theta h inside an accepted step (continuous extension of order three).

        N is replaced by its quadratic interpolant through (0, n1), (1/2, n5), (1, n4) and the
        variation-of-constants integral is done exactly:
        u(theta) = e^{theta Z} u + theta h [phi1 a0 + theta phi2 a1 + 2 theta^2 phi3 a2](theta Z).
        At theta = 1 these are exactly the scheme's weights b1, b4, b5.
        """
        eta, n1, n5, n4 = saved
        e, p1, p2, p3 = _phi123(theta * h * self.lam)
        a1 = -3.0 * n1 + 4.0 * n5 - n4
        a2 = 2.0 * n1 - 4.0 * n5 + 2.0 * n4
        return self.to_physical(e * eta + theta * h * (p1 * n1 + theta * p2 * a1 + 2.0 * theta * theta * p3 * a2))


# ------------------------------------------------------------------------------------------------
# Scenario driver
# ------------------------------------------------------------------------------------------------
class _Inputs:
    """Scalar omega, omega_dot, d, d_dot, d_ddot at time t for stage n, with a small cache (the
    implicit integrator evaluates the same times repeatedly)."""

    def __init__(self, prep):
        self.prep = prep
        self._cache: dict = {}

    def prefetch(self, times, n: int):
        """Evaluate the inputs at several times in one vectorised call (the stage times of a step)."""
        ts = np.asarray(times, float)
        omega, omega_dot = self.prep.spin(ts)
        length, l_dot, l_ddot = self.prep.plan.kinematics(ts)
        if len(self._cache) > 64:
            self._cache.clear()
        for i, t in enumerate(times):
            self._cache[(t, n)] = (omega[i].copy(), omega_dot[i].copy(), float(self.prep.r + length[i] - n * self.prep.L),
                                   float(l_dot[i]), float(l_ddot[i]))

    def __call__(self, t: float, n: int):
        key = (t, n)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        omega, omega_dot = self.prep.spin(np.array([t]))
        length, l_dot, l_ddot = self.prep.plan.kinematics(np.array([t]))
        out = (omega[0].copy(), omega_dot[0].copy(), float(self.prep.r + length[0] - n * self.prep.L),
               float(l_dot[0]), float(l_ddot[0]))
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = out
        return out


def _segments(prep):
    """(t_a, t_b, n, switch_at_end) pieces between stage switches and input breakpoints."""
    plan = prep.plan
    cuts = np.concatenate([[0.0, prep.total], plan.switch_times, [plan.t_end], prep.spin.breakpoints])
    cuts = np.unique(cuts[(cuts >= 0.0) & (cuts <= prep.total)])
    sw = set(float(s) for s in plan.switch_times)
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b - a <= 1e-12 * max(prep.total, 1.0):
            continue
        n = int(plan.stage(np.array([0.5 * (a + b)]))[0])
        out.append((float(a), float(b), n, float(b) in sw))
    return out


def switch_state(y: np.ndarray, n_from: int, n_to: int) -> np.ndarray:
    """Carry the state across a stage switch exactly (extrusion: a new free particle with zero
    lateral state relative to the axis; retraction: P_n goes onto the axis, its lateral state dropped)."""
    parts = y.reshape(4, n_from)
    if n_to == n_from + 1:
        return np.concatenate([parts, np.zeros((4, 1))], axis=1).ravel()
    if n_to == n_from - 1:
        return parts[:, :-1].copy().ravel()
    raise ValueError(f"a switch changes n by one, not {n_from} -> {n_to}")


class Model:
    """A scenario prepared for the nonlinear chain: stages, inputs, integrator settings."""

    def __init__(self, scenario, rtol: float = RTOL, method: str = METHOD, h_max: float = H_MAX_S,
                 tol: float = TOL, h_first: float = H_FIRST_S, linearisation: str = "modal",
                 linearised: bool = False):
        self.scenario = scenario
        self.prep = ChainStages(ScenarioInputs(scenario))
        self.rtol = rtol
        self.method = method
        self.h_max = h_max
        self.tol = tol
        self.h_first = h_first
        self.linearisation = linearisation
        self.linearised = linearised  # True: integrate the exact linearisation instead (calibration, tests)
        self._f0: dict = {}
        self._modal_cache: dict = {}
        self.n_steps = 0
        self.n_rejected = 0
        self.rho = scenario.boom["mass_per_length_kg_m"]
        self.EI, self.EJ = scenario.bending_stiffness
        self.zeta = scenario.damping
        self.inputs = _Inputs(self.prep)
        self._stages: dict[int, Stage] = {}
        self.n_rhs = 0

    @property
    def L(self):
        return self.prep.L

    def stage(self, n: int) -> Stage:
        st = self._stages.get(n)
        if st is None:
            st = self._stages[n] = Stage.build(n, self.rho, self.EI, self.EJ, self.L, self.zeta)
        return st

    def deriv(self, t, y, n):
        st = self.stage(n)
        inp = self.inputs(t, n)
        if self.linearised:
            return self._linear_deriv(st, t, y, n, inp)
        self.n_rhs += 1
        return st.rhs(y, *inp)

    def _linear_deriv(self, st, t, y, n, inp):
        """The exact linearisation of the chain about the straight configuration (the paper's linear
        theory with all 2n modes): f(t, 0) + central directional difference of f at 0 along y."""
        key = (t, n)
        f0 = self._f0.get(key)
        if f0 is None:
            if len(self._f0) > 64:
                self._f0.clear()
            f0 = self._f0[key] = st.rhs(np.zeros_like(y), *inp)
            self.n_rhs += 1
        size = np.abs(y).max()  # the whole state: a deflection-free state may still move
        if size == 0.0:
            return f0
        eps = 1e-5 * self.L / size
        self.n_rhs += 2
        return f0 + (st.rhs(eps * y, *inp) - st.rhs(-eps * y, *inp)) / (2.0 * eps)

    def steady_state(self, t: float, n: int, tol: float = 1e-13, max_iter: int = 30) -> np.ndarray:
        """Nonlinear static equilibrium in B under omega(t) held steady (wdot = d_dot = d_ddot = 0):
        Newton's method (finite-difference Jacobian) from the linear solution."""
        st = self.stage(n)
        w, _, d, _, _ = self.inputs(t, n)
        N = 2 * n
        zero3, zv = np.zeros(3), np.zeros(N)

        def f(u):
            return st.core(np.concatenate([u, zv]), w, zero3, d, 0.0, 0.0, damping=False)[0][:2].ravel()

        def jac(u):
            hstep = 1e-7 * self.L
            J = np.empty((N, N))
            for j in range(N):
                e = np.zeros(N)
                e[j] = hstep
                J[:, j] = (f(u + e) - f(u - e)) / (2 * hstep)
            return J

        u = np.zeros(N)
        J0 = jac(u)
        try:
            u = np.linalg.solve(J0, -f(u))  # the linear solution (f is affine in u to first order)
            for _ in range(0 if self.linearised else max_iter):
                r = f(u)
                step = np.linalg.solve(jac(u), -r)
                u = u + step
                if np.max(np.abs(step)) <= tol * max(self.L, np.max(np.abs(u))):
                    break
            else:
                if not self.linearised:
                    raise NonlinearError("steady-spin equilibrium: Newton did not converge")
        except np.linalg.LinAlgError:
            raise NonlinearError("no steady-spin equilibrium at t = 0 (the spun chain is singular); "
                                 "use initial_state = rest_undeformed") from None
        return u

    def initial_state(self) -> np.ndarray:
        n0 = self.prep.plan.n_initial
        y = np.zeros(4 * n0)
        if self.scenario.data["initial_state"] == "steady_spin":
            y[: 2 * n0] = self.steady_state(0.0, n0)
        return y

    def _atol(self, n):
        st = self.stage(n)
        lam = np.linalg.eigvalsh(st.Kx_lin / np.sqrt(np.outer(st.m, st.m)))
        om1 = math.sqrt(max(lam[0], 1e-30))
        pos = self.rtol * 1e-3 * self.L
        return np.concatenate([np.full(2 * n, pos), np.full(2 * n, pos * om1)])

    def integrate(self, t_out: np.ndarray | None = None):
        """States at the output times: (t (T,), n (T,), list of state vectors)."""
        prep = self.prep
        t_out = prep.t_out if t_out is None else np.asarray(t_out, float)
        t_stop = float(t_out[-1])
        segs = [(a, min(b, t_stop), n, switch and b <= t_stop) for a, b, n, switch in _segments(prep) if a < t_stop]
        y = self.initial_state()
        states: list = [None] * len(t_out)
        n_out = np.zeros(len(t_out), int)
        for i, (a, b, n, switch) in enumerate(segs):
            last = i == len(segs) - 1
            sel = np.nonzero((t_out >= a) & ((t_out < b) | (last & (t_out <= b))))[0]
            at_a = sel[t_out[sel] == a]
            for j in at_a:
                states[j] = y.copy()
            inner = sel[t_out[sel] > a]
            if self.method == "exponential":
                y = self._exponential_segment(a, b, n, y, t_out, inner, states)
            else:
                y = self._scipy_segment(a, b, n, y, t_out, inner, states)
            n_out[sel] = n
            if switch:
                y = switch_state(y, n, n + (1 if prep.plan.operation == "extrude" else -1))
        return t_out, n_out, states

    def jacobian(self, t, y, n):
        """Central-difference Jacobian of the state derivative at (t, y) for stage n."""
        N = 4 * n
        scale = self._atol(n) / (self.rtol * 1e-3) * 1e-5  # 1e-5 L for positions, 1e-5 L omega_1 for rates
        J = np.empty((N, N))
        for j in range(N):
            yp, ym = y.copy(), y.copy()
            yp[j] += scale[j]
            ym[j] -= scale[j]
            J[:, j] = (self.deriv(t, yp, n) - self.deriv(t, ym, n)) / (2 * scale[j])
        return J

    def _exponential_segment(self, a, b, n, y, t_out, inner, states):
        if self.linearisation == "modal":  # J = the stage's linear non-rotating Jacobian, closed-form modes
            ex = self._modal_cache.get(n)
            if ex is None:
                ex = self._modal_cache[n] = _Exponential(eigensystem=modal_eigensystem(self.stage(n)))
        else:  # "fd": J = finite-difference Jacobian of the exact right-hand side at the segment start
            ex = _Exponential(self.jacobian(a, y, n))
        if not ex.cond < 1e10:
            raise NonlinearError(f"stage n = {n}: the linearised chain has an ill-conditioned eigenbasis "
                                 f"(cond {ex.cond:.3g}); use method = 'Radau'")

        def f(t, yy):
            return self.deriv(t, yy, n)

        outs = t_out[inner]
        k = 0  # next output
        eta = ex.to_modal(y)
        N2 = 2 * n
        atol = self._atol(n)
        h = min(self.h_max, self.h_first)
        t = a
        while t < b - 1e-12 * max(1.0, abs(b)):
            step = min(h, b - t)
            self.inputs.prefetch((t, t + 0.5 * step, t + step), n)  # the times ex.step evaluates N at
            try:
                new, est, saved = ex.step(f, t, eta, step)
            except NonlinearError:  # a trial stage left the chain's range: retry with a smaller step
                if step < 1e-9 * max(1.0, b - a):
                    raise
                self.n_rejected += 1
                h = step * 0.25
                continue
            yy = ex.to_physical(new)
            err = ex.to_physical(est)
            sp = atol[0] + self.tol * np.abs(yy[:N2]).max()
            sv = atol[-1] + self.tol * np.abs(yy[N2:]).max()
            ratio = max(np.abs(err[:N2]).max() / sp, np.abs(err[N2:]).max() / sv)
            if not np.isfinite(ratio):
                raise NonlinearError(f"nonlinear integration diverged in stage n = {n} at t = {t:.6g} s")
            factor = min(GROW, max(0.2, SAFETY * ratio ** (-1.0 / 3.0))) if ratio > 0 else GROW
            if ratio > 1.0:
                self.n_rejected += 1
                h = _quantise(step * factor, self.h_max)
                continue
            self.n_steps += 1
            t_new = b if step == b - t else t + step
            while k < len(outs) and outs[k] <= t_new:
                theta = (outs[k] - t) / step
                states[inner[k]] = yy.copy() if theta >= 1.0 else ex.dense(saved, step, theta)
                k += 1
            t, eta = t_new, new
            if step == h or factor < 1.0:
                h = _quantise(min(self.h_max, step * factor), self.h_max)
        y = ex.to_physical(eta)
        if not np.all(np.isfinite(y)):
            raise NonlinearError(f"nonlinear integration diverged in stage n = {n} (t = {a:.6g} .. {b:.6g} s)")
        return y

    def _scipy_segment(self, a, b, n, y, t_out, inner, states):
        from scipy.integrate import solve_ivp  # on first use, as in ``wispsim.motion``

        st = self.stage(n)
        kw = {"jac": st.linear_jacobian()} if self.method in ("Radau", "BDF") else {}
        ev = t_out[inner]
        if ev.size == 0 or ev[-1] < b:
            ev = np.append(ev, b)
        sol = solve_ivp(self.deriv, (a, b), y, method=self.method, t_eval=ev, args=(n,), rtol=self.rtol,
                        atol=self._atol(n), **kw)
        if not sol.success:  # sol.t holds only the output times reached (none, if it gave up before the first)
            raise NonlinearError(f"nonlinear integration failed in stage n = {n} ({a:.6g}..{b:.6g} s): {sol.message}")
        for k, j in enumerate(inner):
            states[j] = sol.y[:, k]
        return sol.y[:, -1]

    def propagate(self, y0, n: int, t_eval) -> np.ndarray:
        """States (len(t_eval), 4n) of stage n from y0 at t_eval[0] (no stage switch; inputs from the
        scenario at those times). For tests and studies: e.g. the Jacobi integral from a deflected state."""
        t_eval = np.asarray(t_eval, float)
        states: list = [None] * len(t_eval)
        states[0] = np.asarray(y0, float).copy()
        inner = np.arange(1, len(t_eval))
        seg = self._exponential_segment if self.method == "exponential" else self._scipy_segment
        seg(float(t_eval[0]), float(t_eval[-1]), n, states[0], t_eval, inner, states)
        return np.array(states)

    def outputs(self, t_out, n_out, states) -> Result:
        prep = self.prep
        T = len(t_out)
        n_max = prep.plan.n_max
        X = np.full((T, n_max), np.nan)
        Y = np.full((T, n_max), np.nan)
        M = np.zeros((T, 3))
        omega = np.zeros((T, 3))
        dd = np.zeros(T)
        for i, (t, n, y) in enumerate(zip(t_out, n_out, states)):
            st = self.stage(int(n))
            inp = self.inputs(float(t), int(n))
            X[i, :n], Y[i, :n] = y[:n], y[n : 2 * n]
            if self.linearised:  # the linearised Eq. 52 (directional central difference about 0)
                size = np.abs(y).max()
                M[i] = st.root_moment(np.zeros_like(y), *inp, prep.r)
                if size > 0:
                    eps = 1e-5 * self.L / size
                    M[i] += (st.root_moment(eps * y, *inp, prep.r) - st.root_moment(-eps * y, *inp, prep.r)) / (2 * eps)
            else:
                M[i] = st.root_moment(y, *inp, prep.r)
            omega[i], dd[i] = inp[0], inp[2]
        length = prep.plan.kinematics(t_out)[0]
        empty = np.zeros((T, 0))
        return Result(scenario=self.scenario, t=t_out, length=length, n_links=n_out, d=dd, tip_x=X[:, 0],
                      tip_y=Y[:, 0], root_moment_1=M[:, 0], root_moment_2=M[:, 1], q=empty, qdot=empty.copy(),
                      x_particles=X, y_particles=Y, omega=omega, switch_times=prep.plan.switch_times,
                      deployment_duration=prep.plan.t_end, link_length=prep.L, exit_offset=prep.r,
                      model="nonlinear", method="linearised" if self.linearised else "nonlinear")


def simulate_nonlinear(scenario, rtol: float = RTOL, method: str = METHOD, h_max: float = H_MAX_S,
                       tol: float = TOL) -> Result:
    """Simulate ``scenario`` with the exact chain. Same Result fields as the linear model
    (q, qdot are empty (T, 0): there are no modal coordinates)."""
    if not isinstance(scenario, Scenario):
        scenario = Scenario.from_dict(scenario)
    start = time.perf_counter()
    model = Model(scenario, rtol=rtol, method=method, h_max=h_max, tol=tol)
    result = model.outputs(*model.integrate())
    result.compute_time_s = time.perf_counter() - start
    # Solver statistics as an extra attribute (not in Result.notes: notes are shown as flags).
    result.solver_stats = {"method": method, "rhs_evaluations": model.n_rhs, "steps": model.n_steps,
                           "rejected_steps": model.n_rejected, "tol": tol if method == "exponential" else rtol}
    return result


def simulate(inputs: ScenarioInputs, method: str = "fast") -> Result:
    """The model entry point for ``wispsim.simulate``: the exact chain with its default integrator."""
    if method != "fast":
        raise ValueError(f"method {method!r}: the nonlinear model has one entry method, 'fast' (its exponential "
                         "integrator); use simulate_nonlinear for its solver options")
    return simulate_nonlinear(inputs.scenario)


def stream(inputs: ScenarioInputs, chunk_points: int):
    """The nonlinear chain does not stream: one window with the whole run."""
    yield 1.0, simulate(inputs)


def spinning_frequencies(scenario: Scenario, length: float) -> dict:
    """About the straight configuration the exact chain linearises to the paper's chain."""
    return linear_chain.spinning_frequencies(scenario, length)
