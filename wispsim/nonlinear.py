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
        self._im_next = 1.0 / m[1:]
        C = np.zeros((2 * n, 2 * n))
        C[:n, :n], C[n:, n:] = self.Cx, self.Cy
        self._C = C
        self._zero_damping = not np.any(C)

    def core(self, u, ud, w, wd, d, d_dot, d_ddot, damping=True):
        """Exact relative accelerations in B.

        Returns (rdd, R, Rd, c), each (3, n): rddot_k, r_k, rdot_k and the frame terms
        c_k = 2 w x rdot_k + wdot x r_k + w x (w x r_k) (so the inertial acceleration is rdd + c).
        """
        if not hasattr(self, "_im"):
            self._prepare()
        n, L = self.n, self.L
        U = u.reshape(2, n)
        Ud = ud.reshape(2, n)
        l = np.empty((3, n))  # link vectors l_k = r_k - r_{k+1}
        ld = np.empty((3, n))
        l[:2] = U
        l[:2, :-1] -= U[:, 1:]
        ld[:2] = Ud
        ld[:2, :-1] -= Ud[:, 1:]
        s2 = L * L - l[0] * l[0] - l[1] * l[1]
        if s2.min() <= 0.0:
            raise NonlinearError("a link turned 90 degrees to the b3 axis: the chain folded (far outside "
                                 "the range of any beam model)")
        s = np.sqrt(s2)
        l[2] = s
        ld[2] = -(l[0] * ld[0] + l[1] * ld[1]) / s
        R = np.empty((3, n))
        Rd = np.empty((3, n))
        R[:2] = U
        Rd[:2] = Ud
        R[2] = np.cumsum(s[::-1])[::-1] + d
        Rd[2] = np.cumsum(ld[2, ::-1])[::-1] + d_dot
        # frame terms: c = 2 W rd + (Wd + W W) r with W = skew(w)
        w1, w2, w3 = w
        v1, v2, v3 = wd
        A = np.array([[-(w2 * w2 + w3 * w3), w1 * w2 - v3, w1 * w3 + v2],
                      [w1 * w2 + v3, -(w1 * w1 + w3 * w3), w2 * w3 - v1],
                      [w1 * w3 - v2, w2 * w3 + v1, -(w1 * w1 + w2 * w2)]])
        B = np.array([[0.0, -2.0 * w3, 2.0 * w2], [2.0 * w3, 0.0, -2.0 * w1], [-2.0 * w2, 2.0 * w1, 0.0]])
        c = A @ R
        c += B @ Rd
        # springs: rotation vectors phi_i = h c_i, c_i = a_i x b_i, a_i = e_{i+1} (e_{n+1} = b3), b_i = e_i
        e = l / L
        a = np.empty((3, n))
        a[:, :-1] = e[:, 1:]
        a[:, -1] = (0.0, 0.0, 1.0)
        cx = a[1] * e[2] - a[2] * e[1]
        cy = a[2] * e[0] - a[0] * e[2]
        cz = a[0] * e[1] - a[1] * e[0]
        Cdot = np.einsum("ij,ij->j", a, e)
        C2 = Cdot * Cdot
        wv = (cx * cx + cy * cy + cz * cz) / C2
        g, p = _g_and_p(wv)
        h = g / Cdot
        px = self.KY * cx  # P c, P = diag(KY, KX, 0): thetax = phi.b2 (KX), thetay = -phi.b1 (KY)
        py = self.KX * cy
        q = -(h * p / C2) * (px * cx + py * cy)
        hh = h * h
        px *= hh
        py *= hh
        # dV/db = h^2 Pc x a + q a, dV/da = h^2 b x Pc + q b (modulo components along a, resp. b,
        # which only change the link tensions; see docs/nonlinear.md)
        G = q * a  # dV_i/db_i
        G[0] += py * a[2]
        G[1] -= px * a[2]
        G[2] += px * a[1] - py * a[0]
        dVa = q[:-1] * e[:, :-1]  # dV_{i-1}/da_{i-1}, a_{i-1} = e_i, for i = 2..n
        eb = e[:, :-1]
        dVa[0] -= eb[2] * py[:-1]
        dVa[1] += eb[2] * px[:-1]
        dVa[2] += eb[0] * py[:-1] - eb[1] * px[:-1]
        G[:, 1:] += dVa
        F = G * (-1.0 / L)  # F_k = -(G_k - G_{k-1})/L
        F[:, 1:] += G[:, :-1] * (1.0 / L)
        if damping and not self._zero_damping:
            F[:2] -= (self._C @ ud).reshape(2, n)
        bk = F * self._im
        bk -= c
        diff = bk.copy()
        diff[:, :-1] -= bk[:, 1:]
        diff[2, -1] -= d_ddot
        rhs = -np.einsum("ij,ij->j", ld, ld) - np.einsum("ij,ij->j", l, diff)
        if n == 1:
            lam, info = rhs / self._tdiag, 0
        else:
            off = -np.einsum("ij,ij->j", l[:, :-1], l[:, 1:]) * self._im_next
            _, _, lam, info = dptsv(self._tdiag, off, rhs)
        if info != 0:
            raise NonlinearError(f"link-tension system singular (LAPACK ptsv info {info})")
        force = lam * l
        force[:, 1:] -= force[:, :-1].copy()
        bk += force * self._im
        return bk, R, Rd, c

    def accelerations(self, u, ud, w, wd, d, d_dot, d_ddot, damping=True):
        """(rddot, r, rdot, c), each (n, 3) (see ``core``)."""
        return tuple(a.T for a in self.core(u, ud, np.asarray(w, float), np.asarray(wd, float), d, d_dot,
                                             d_ddot, damping))

    def rhs(self, y, w, wd, d, d_dot, d_ddot, damping=True):
        N = 2 * self.n
        rdd = self.core(y[:N], y[N:], w, wd, d, d_dot, d_ddot, damping)[0]
        return np.concatenate((y[N:], rdd[:2].ravel()))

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


# ------------------------------------------------------------------------------------------------
# Scenario driver
# ------------------------------------------------------------------------------------------------
class _Inputs:
    """Scalar omega, omega_dot, d, d_dot, d_ddot at time t for stage n, with a small cache (the
    implicit integrator evaluates the same times repeatedly)."""

    def __init__(self, prep):
        self.prep = prep
        self._cache: dict = {}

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

    def __init__(self, scenario, rtol: float = RTOL, method: str = METHOD):
        from .simulate import Prepared

        self.scenario = scenario
        self.prep = Prepared(scenario)
        self.rtol = rtol
        self.method = method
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
        self.n_rhs += 1
        return st.rhs(y, *self.inputs(t, n))

    def steady_state(self, t: float, n: int, tol: float = 1e-13, max_iter: int = 30) -> np.ndarray:
        """Nonlinear static equilibrium in B under omega(t) held steady (wdot = d_dot = d_ddot = 0):
        Newton's method (finite-difference Jacobian) from the linear solution."""
        st = self.stage(n)
        w, _, d, _, _ = self.inputs(t, n)
        N = 2 * n
        zero3, zv = np.zeros(3), np.zeros(N)

        def f(u):
            return st.core(u, zv, w, zero3, d, 0.0, 0.0, damping=False)[0][:2].ravel()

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
            for _ in range(max_iter):
                r = f(u)
                step = np.linalg.solve(jac(u), -r)
                u = u + step
                if np.max(np.abs(step)) <= tol * max(self.L, np.max(np.abs(u))):
                    break
            else:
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
        segs = _segments(prep)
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
            st = self.stage(n)
            kw = {}
            if self.method in ("Radau", "BDF"):
                kw["jac"] = st.linear_jacobian()
            ev = t_out[inner]
            if ev.size == 0 or ev[-1] < b:
                ev = np.append(ev, b)
            sol = solve_ivp(self.deriv, (a, b), y, method=self.method, t_eval=ev,
                            args=(n,), rtol=self.rtol, atol=self._atol(n), **kw)
            if not sol.success:
                raise NonlinearError(f"nonlinear integration failed at t = {sol.t[-1]:.6g} s: {sol.message}")
            for k, j in enumerate(inner):
                states[j] = sol.y[:, k]
            n_out[sel] = n
            y = sol.y[:, -1]
            if switch:
                y = switch_state(y, n, n + (1 if prep.plan.operation == "extrude" else -1))
        return t_out, n_out, states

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
            N = 2 * n
            X[i, :n], Y[i, :n] = y[:n], y[n:N]
            rdd, R, _, c = st.core(y[:N], y[N:], *inp)
            rR = R.copy()
            rR[2] -= prep.r
            acc = st.m * (rdd + c)
            M[i] = (rR[1] * acc[2] - rR[2] * acc[1]).sum(), (rR[2] * acc[0] - rR[0] * acc[2]).sum(), \
                (rR[0] * acc[1] - rR[1] * acc[0]).sum()
            omega[i], dd[i] = inp[0], inp[2]
        length = prep.plan.kinematics(t_out)[0]
        empty = np.zeros((T, 0))
        return Result(scenario=self.scenario, t=t_out, length=length, n_links=n_out, d=dd, tip_x=X[:, 0],
                      tip_y=Y[:, 0], root_moment_1=M[:, 0], root_moment_2=M[:, 1], q=empty, qdot=empty.copy(),
                      x_particles=X, y_particles=Y, omega=omega, switch_times=prep.plan.switch_times,
                      deployment_duration=prep.plan.t_end, link_length=prep.L, exit_offset=prep.r,
                      model="nonlinear", method="nonlinear")


def simulate_nonlinear(scenario, rtol: float = RTOL, method: str = METHOD) -> Result:
    """Simulate ``scenario`` with the exact chain. Same Result fields as the linear model
    (q, qdot are empty (T, 0): there are no modal coordinates)."""
    from .scenario import Scenario

    if not isinstance(scenario, Scenario):
        scenario = Scenario.from_dict(scenario)
    start = time.perf_counter()
    model = Model(scenario, rtol=rtol, method=method)
    result = model.outputs(*model.integrate())
    result.compute_time_s = time.perf_counter() - start
    result.notes.append(f"nonlinear chain: {model.n_rhs} right-hand-side evaluations ({method}, rtol {rtol:g})")
    return result
