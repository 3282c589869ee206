"""The fully nonlinear particle chain (issue 8): exact kinematics, O(n) equations of motion.

Same substitute system as the linear model (PHYSICS.md, docs/model.md): particles P_1 (tip) ...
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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigh
from scipy.linalg.lapack import dptsv

from .chain import particle_masses, spring_moduli, stiffness_matrix
from .result import Result

RTOL = 1e-8
METHOD = "Radau"


class NonlinearError(RuntimeError):
    """The nonlinear integration failed (a link folded past 90 degrees, or the solver gave up)."""


# ------------------------------------------------------------------------------------------------
# One stage: n free particles
# ------------------------------------------------------------------------------------------------
def _g_and_dg(w):
    """g(w) = arctan(sqrt w)/sqrt w and g'(w), w >= 0 (series below 1e-2)."""
    w = np.asarray(w, float)
    small = w < 1e-2
    ws = np.where(small, 1.0, w)
    sq = np.sqrt(ws)
    g_closed = np.arctan(sq) / sq
    dg_closed = (1.0 / (1.0 + ws) - g_closed) / (2.0 * ws)
    g_ser = np.zeros_like(w)
    dg_ser = np.zeros_like(w)
    for k in range(9, -1, -1):  # g = sum (-w)^k/(2k+1); g' = sum_{k>=1} k (-1)^k w^(k-1)/(2k+1)
        g_ser = g_ser * (-w) + 1.0 / (2 * k + 1)
        if k >= 1:
            dg_ser = dg_ser * w + k * (-1) ** k / (2 * k + 1)
    return np.where(small, g_ser, g_closed), np.where(small, dg_ser, dg_closed)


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

    @classmethod
    def build(cls, n: int, rho: float, EI: float, EJ: float, L: float, zeta) -> "Stage":
        m = particle_masses(n, rho, L)[:n]
        Kx, Ky = stiffness_matrix(n, EI, L), stiffness_matrix(n, EJ, L)
        zx, zy = _plane_zetas(zeta, n)
        return cls(n, L, m, spring_moduli(n, EI, L), spring_moduli(n, EJ, L),
                   _modal_damping(Kx, m, zx), _modal_damping(Ky, m, zy), Kx, Ky)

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
        g, _ = _g_and_dg(np.sum(c * c, -1) / (C * C))
        phi = (g / C)[:, None] * c
        return phi[:, 1], -phi[:, 0]

    def potential(self, u):
        lk, _ = self.links(u[: self.n], u[self.n :], np.zeros(self.n), np.zeros(self.n))
        tx, ty = self.joint_rotations(lk)
        return 0.5 * float(np.sum(self.KX * tx * tx) + np.sum(self.KY * ty * ty))

    def _spring_gradients(self, lk):
        """dV/de_i (n, 3) for the unit link vectors e_1..e_n (e_{n+1} = b3 fixed)."""
        e = lk / self.L
        a = np.vstack([e[1:], [0.0, 0.0, 1.0]])  # V_i depends on (a, b) = (e_{i+1}, e_i)
        b = e
        c = _cross(a, b)
        C = np.sum(a * b, -1)
        cc = np.sum(c * c, -1)
        w = cc / (C * C)
        g, dg = _g_and_dg(w)
        h = g / C
        Pc = np.stack([self.KY * c[:, 0], self.KX * c[:, 1], np.zeros(self.n)], -1)
        S = np.sum(c * Pc, -1)
        # V_i = 1/2 h^2 c^T P c; dV_i = h^2 Pc.dc + S h dh, dc = da x b + a x db,
        # dh = g'(w) dw / C - g dC / C^2, dw = 2 c.dc / C^2 - 2 |c|^2 dC / C^3, dC = b.da + a.db
        q1 = (S * h * dg / C * 2.0 / (C * C))[:, None]
        q2 = (S * h * (-dg / C * 2.0 * cc / C**3 - g / (C * C)))[:, None]
        dVa = (h * h)[:, None] * _cross(b, Pc) + q1 * _cross(b, c) + q2 * b
        dVb = (h * h)[:, None] * _cross(Pc, a) + q1 * _cross(c, a) + q2 * a
        grad = dVb.copy()
        grad[1:] += dVa[:-1]
        return grad

    def spring_forces(self, lk):
        """F_k = -dV/dr_k (n, 3): e_k = (r_k - r_{k+1})/L, e_{k-1} = (r_{k-1} - r_k)/L."""
        G = self._spring_gradients(lk)
        F = -G / self.L
        F[1:] += G[:-1] / self.L
        return F

    # --- dynamics -------------------------------------------------------------------------------
    def accelerations(self, u, ud, w, wd, d, d_dot, d_ddot, damping=True):
        """(rddot (n, 3), r (n, 3), rdot, c (n, 3)): exact relative accelerations in B."""
        n, m, L = self.n, self.m, self.L
        r, rd, lk, lkd = self.positions(u, ud, d, d_dot)
        c = 2.0 * _cross(w, rd) + _cross(wd, r) + _cross(w, _cross(w, r))
        F = self.spring_forces(lk)
        if damping:
            F[:, 0] -= self.Cx @ ud[:n]
            F[:, 1] -= self.Cy @ ud[n:]
        bk = F / m[:, None] - c
        b_next = np.vstack([bk[1:], [0.0, 0.0, d_ddot]])
        inv_next = np.append(1.0 / m[1:], 0.0)
        diag = L * L * (1.0 / m + inv_next)
        off = -np.sum(lk[:-1] * lk[1:], -1) / m[1:]
        rhs = -np.sum(lkd * lkd, -1) - np.sum(lk * (bk - b_next), -1)
        if n == 1:
            lam, info = rhs / diag, 0
        else:
            _, _, lam, info = dptsv(diag, off, rhs)
        if info != 0:
            raise NonlinearError(f"link-tension system singular (LAPACK ptsv info {info})")
        force = lam[:, None] * lk
        force[1:] -= force[:-1]  # lam_k l_k - lam_{k-1} l_{k-1}
        rdd = bk + force / m[:, None]
        return rdd, r, rd, c

    def rhs(self, y, w, wd, d, d_dot, d_ddot, damping=True):
        N = 2 * self.n
        rdd, _, _, _ = self.accelerations(y[:N], y[N:], w, wd, d, d_dot, d_ddot, damping)
        return np.concatenate([y[N:], rdd[:, 0], rdd[:, 1]])

    def root_moment(self, u, ud, w, wd, d, d_dot, d_ddot, exit_offset, damping=True):
        """Eq. 52 exact: sum_k (r_k - r b3) x m_k a_k, a_k = rddot_k + c_k. Returns the 3-vector."""
        rdd, r, _, c = self.accelerations(u, ud, w, wd, d, d_dot, d_ddot, damping)
        rR = r.copy()
        rR[:, 2] -= exit_offset
        return np.sum(_cross(rR, self.m[:, None] * (rdd + c)), axis=0)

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


def _plane_zetas(zeta, n):
    z = np.atleast_1d(np.asarray(zeta, float))
    if z.size == 1:
        return np.full(n, z[0]), np.full(n, z[0])
    zx, zy = list(z[0::2]), list(z[1::2])
    zx += [zx[-1]] * max(0, n - len(zx))
    zy += [zy[-1] if zy else zx[-1]] * max(0, n - len(zy))
    return np.asarray(zx[:n]), np.asarray(zy[:n])


def _modal_damping(K, m, zeta_plane):
    """M Phi diag(2 zeta Omega) Phi^T M over all n modes of one plane (Phi mass-normalised)."""
    lam, phi = eigh(K, np.diag(m))
    Om = np.sqrt(np.maximum(lam, 0.0))
    Mphi = m[:, None] * phi
    return (Mphi * (2.0 * zeta_plane * Om)) @ Mphi.T
