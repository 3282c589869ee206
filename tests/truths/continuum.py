"""Independent continuum reference for a cantilever boom on a base spinning about b1.

This module is a *truth computed another way*: it never imports ``wispsim``.  It models the
boom as an Euler-Bernoulli continuum discretised with Hermite-cubic beam finite elements
(consistent mass, no rotatory inertia, no shear deformation).

Geometry and kinematics
=======================
Base B spins with angular velocity ``omega = Omega(t) b1`` about an axis through O.  The beam
is clamped at R, on the b3 axis at distance ``r_hub`` from O, and points along +b3.  A material
point at arc length ``z`` (0..l) from the clamp sits, in B, at

    r = x b1 + y b2 + s b3,        s = r_hub + z,

with x (flapwise, along the spin axis, "out of the rotation plane") and y (lag, "in the
rotation plane") small.  Its acceleration in N is

    a = r'' + 2 omega x r' + omega' x r + omega x (omega x r)        (' = d/dt in B)

With omega = Omega b1 and the cross products b1 x b2 = b3, b1 x b3 = -b2:

    omega x r               = Omega (y b3 - s b2)
    omega x (omega x r)     = -Omega^2 (y b2 + s b3)
    omega' x r              = Omega' (y b3 - s b2)
    2 omega x r'            = 2 Omega (y' b3 - s' b2)

so (s' = rate of axial foreshortening, second order, neglected -- inextensible beam, no
axial/lateral Coriolis coupling):

    a . b1 = x''
    a . b2 = y'' - Omega^2 y - Omega' s
    a . b3 = s'' + 2 Omega y' + Omega' y - Omega^2 s   ~=  -Omega^2 s   (to first order)

Axial equilibrium of an element, dT/ds = rho a.b3 = -rho Omega^2 s, with T(tip) = 0, gives the
centrifugal tension

    T(s) = int_s^{r_hub+l} rho Omega^2 s' ds' = rho Omega^2 [ (r_hub+l)^2 - s^2 ] / 2  >= 0.

Lateral equilibrium (bending + tension acting on the slope) -- rho a = -EI w'''' + (T w')':

    flap (b1):  rho x'' + EI x'''' - (T x')'                    = 0
    lag  (b2):  rho y'' + EI y'''' - (T y')' - rho Omega^2 y    = + rho Omega'(t) s

So the Euler (tangential) load per unit length is **+rho Omega' s along +b2**: when the spin
about +b1 increases, the beam (whose points move along omega x r = -Omega s b2) lags behind,
i.e. deflects towards +b2 (y > 0).  The -rho Omega^2 y term is the in-plane centrifugal
softening (the centrifugal force has a b2 component proportional to y; there is none along
b1 because the b1 offset is parallel to the spin axis).  In the flap plane there is no load at
all, so a spin-up about b1 starting from rest undeformed leaves x == 0 identically.

Finite elements (per plane, element length h, local xi = (s - s_e)/h in [0, 1])
==============================================================================
Hermite cubics for nodal (w, w'):
    N1 = 1 - 3xi^2 + 2xi^3,  N2 = h(xi - 2xi^2 + xi^3),  N3 = 3xi^2 - 2xi^3,  N4 = h(xi^3 - xi^2)

    K_E  = int EI N''^T N'' ds                         (closed form, EI/h^3 [12 6h -12 6h; ...])
    M    = int rho N^T N ds                            (consistent mass, rho h/420 [156 22h ...])
    K_G  = int T(s) N'^T N' ds  = Omega^2 K_G1          (4-point Gauss, exact: degree 6)
    F    = int rho s N^T ds  (times Omega')             (4-point Gauss, exact)

The clamp removes (w, w') at the root node.  The semi-discrete equations are

    flap:  M x'' + C x' + (K_E + Omega^2 K_G1) x            = 0
    lag:   M y'' + C y' + (K_E + Omega^2 K_G1 - Omega^2 M) y = Omega'(t) F

Constant spin: flap frequencies from (K_E + Omega^2 K_G1) phi = w^2 M phi, lag frequencies from
the same pencil minus Omega^2 M, hence w_lag^2 = w_flap^2 - Omega^2 mode by mode (same
eigenvectors) -- exactly in the discrete model as in the continuum.

Damping: modal damping of the NON-rotating beam, C = M Phi diag(2 zeta w_i) Phi^T M with
Phi the mass-normalised non-rotating modes (Phi^T M Phi = I, Phi^T K_E Phi = diag(w_i^2)).

Root bending moment
===================
Two estimates are returned by :func:`spinup_response`, both about b1, sign convention
"M1 > 0 when the beam curves towards +b2 at the root" (a +b2 tip force F gives +F l):

* ``root_moment``: M = EI y''(z=0) from the first element's shape functions,
  y''(0) = 6 w_1/h^2 - 2 w'_1/h  (w_1, w'_1 = deflection/slope of node 1).  Converges O(h^2).
* ``root_moment_equilibrium``: moment balance of the whole beam about R (b1 component of
  int (r - r_R) x rho a ds), which equals EI y''(0) in the undamped continuum (with modal
  damping it equals EI y''(0) plus the moment of the damping forces, see spinup_response):

      M = -int rho z a.b2 ds + int rho y a.b3 ds
        = -int rho z (y'' - Omega^2 y - Omega' s) ds - int rho Omega^2 s y ds
        = -g_z^T u'' + Omega' rho int z s dz - Omega^2 r_hub g_1^T u

  with g_z = int rho z N ds, g_1 = int rho N ds (assembled).  This is the continuum analogue
  of the paper's Eq. (31) for M_1 and converges faster than EI y''(0).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

__all__ = [
    "BETA_L",
    "wisp_EI",
    "wisp_spin",
    "wisp_spin_dot",
    "assemble",
    "cantilever_frequencies",
    "rotating_frequencies",
    "fe_static_deflection",
    "static_tip_deflection",
    "cantilever_deflection",
    "spinup_response",
    "fig4_reference",
]

#: Roots of cos(bl) cosh(bl) = -1 (clamped-free), first three.
BETA_L = (1.8751040687, 4.6940911330, 7.8547574382)

# 4-point Gauss-Legendre on [0, 1]
_GX, _GW = np.polynomial.legendre.leggauss(4)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


# ---------------------------------------------------------------------------------------------
# WISP data and the paper's spin-up profile (Eq. 33)
# ---------------------------------------------------------------------------------------------
WISP_RHO = 0.3644          # kg/m
WISP_E = 1.96491e11        # N/m^2
WISP_D = 0.0635            # m, outer diameter
WISP_WALL = 0.00254        # m
WISP_LENGTH = 150.0        # m


def wisp_EI(E: float = WISP_E, D: float = WISP_D, wall: float = WISP_WALL) -> float:
    """EI = E * pi/64 * (D^4 - (D - 2t)^4) for the WISP tube (N m^2)."""
    return E * math.pi / 64.0 * (D**4 - (D - 2.0 * wall) ** 4)


_SPIN_C = 0.125 / 57.3 / 300.0


def wisp_spin(t):
    """Eq. 33: Omega(t) = (0.125/57.3/300)[t - (150/pi) sin(pi t/150)] for t <= 300 s, then
    0.0021815 rad/s."""
    t = np.asarray(t, dtype=float)
    w = _SPIN_C * (t - 150.0 / math.pi * np.sin(math.pi * t / 150.0))
    out = np.where(t <= 300.0, w, 0.0021815)
    return out if out.ndim else float(out)


def wisp_spin_dot(t):
    """dOmega/dt of Eq. 33: (0.125/57.3/300)[1 - cos(pi t/150)] for t <= 300 s, else 0."""
    t = np.asarray(t, dtype=float)
    out = np.where(t <= 300.0, _SPIN_C * (1.0 - np.cos(math.pi * t / 150.0)), 0.0)
    return out if out.ndim else float(out)


# ---------------------------------------------------------------------------------------------
# Finite-element assembly
# ---------------------------------------------------------------------------------------------
def _shape(xi, h):
    """Hermite shape functions N, dN/ds, d2N/ds2 at local coordinate(s) xi (rows)."""
    xi = np.atleast_1d(xi)
    N = np.stack([1 - 3 * xi**2 + 2 * xi**3,
                  h * (xi - 2 * xi**2 + xi**3),
                  3 * xi**2 - 2 * xi**3,
                  h * (xi**3 - xi**2)], axis=-1)
    dN = np.stack([(-6 * xi + 6 * xi**2) / h,
                   1 - 4 * xi + 3 * xi**2,
                   (6 * xi - 6 * xi**2) / h,
                   3 * xi**2 - 2 * xi], axis=-1)
    d2N = np.stack([(-6 + 12 * xi) / h**2,
                    (-4 + 6 * xi) / h,
                    (6 - 12 * xi) / h**2,
                    (-2 + 6 * xi) / h], axis=-1)
    return N, dN, d2N


def assemble(EI: float, rho: float, length: float, n_elements: int, hub_radius: float = 0.0):
    """Assemble clamped-free matrices for one bending plane.

    Returns a dict with (clamped DOFs removed; ordering w_1, w'_1, ..., w_n, w'_n, node n at
    the tip):
      ``K``   bending stiffness K_E,
      ``M``   consistent mass,
      ``KG1`` geometric stiffness per unit Omega^2 (tension T/Omega^2 = rho[(r+l)^2 - s^2]/2),
      ``F1``  Euler load vector per unit Omega' (int rho s N ds),
      ``gz``  int rho z N ds (z = s - r_hub), ``g1`` int rho N ds,
      ``h``   element length, ``tip`` index of tip deflection DOF.
    """
    ne = int(n_elements)
    if ne < 1:
        raise ValueError("n_elements must be >= 1")
    h = length / ne
    ndof = 2 * (ne + 1)
    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    KG1 = np.zeros((ndof, ndof))
    F1 = np.zeros(ndof)
    gz = np.zeros(ndof)
    g1 = np.zeros(ndof)

    ke = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h],
                               [6 * h, 4 * h**2, -6 * h, 2 * h**2],
                               [-12, -6 * h, 12, -6 * h],
                               [6 * h, 2 * h**2, -6 * h, 4 * h**2]])
    me = rho * h / 420.0 * np.array([[156, 22 * h, 54, -13 * h],
                                     [22 * h, 4 * h**2, 13 * h, -3 * h**2],
                                     [54, 13 * h, 156, -22 * h],
                                     [-13 * h, -3 * h**2, -22 * h, 4 * h**2]])
    N, dN, _ = _shape(_GX, h)
    s_end = hub_radius + length
    for e in range(ne):
        idx = slice(2 * e, 2 * e + 4)
        z = (e + _GX) * h
        s = hub_radius + z
        tension1 = 0.5 * rho * (s_end**2 - s**2)
        w = _GW * h
        K[idx, idx] += ke
        M[idx, idx] += me
        KG1[idx, idx] += (dN.T * (w * tension1)) @ dN
        F1[idx] += N.T @ (w * rho * s)
        gz[idx] += N.T @ (w * rho * z)
        g1[idx] += N.T @ (w * rho)
    keep = slice(2, ndof)
    return {
        "K": K[keep, keep], "M": M[keep, keep], "KG1": KG1[keep, keep],
        "F1": F1[keep], "gz": gz[keep], "g1": g1[keep],
        "h": h, "tip": ndof - 4,
    }


def _lowest_eigs(K, M, count=None, vectors=False):
    """Lowest ``count`` eigenpairs of K phi = lam M phi (K, M symmetric, M > 0).

    FE stiffness matrices are badly conditioned (lam_max/lam_min ~ 1e9 for 60 elements), and a
    direct eigh(K, M) gives the lowest eigenvalues only to ~eps*lam_max/lam_min ~ 1e-8.  When K
    is positive definite the inverse pencil M v = mu K v (mu = 1/lam) is solved instead; its
    largest mu, i.e. the lowest lam, are then accurate to ~eps relative.  Mass-normalised
    vectors: v^T K v = 1 gives v^T M v = mu, so phi = v / sqrt(mu).
    """
    n = K.shape[0]
    count = n if count is None else min(int(count), n)
    try:
        np.linalg.cholesky(K)
        pos_def = True
    except np.linalg.LinAlgError:
        pos_def = False
    if pos_def:
        mu, v = eigh(M, K, subset_by_index=[n - count, n - 1])
        mu, v = mu[::-1], v[:, ::-1]
        lam = 1.0 / mu
        phi = v / np.sqrt(mu)
    else:
        lam, phi = eigh(K, M, subset_by_index=[0, count - 1])
    return (lam, phi) if vectors else lam


def _normal_modes(K, M, count=None):
    """Lowest modes (w^2 ascending, mass-normalised Phi), each mode's sign fixed so that its tip
    deflection (second-to-last DOF) is >= 0."""
    lam, phi = _lowest_eigs(K, M, count, vectors=True)
    sgn = np.where(phi[-2, :] < 0, -1.0, 1.0)
    return lam, phi * sgn


# ---------------------------------------------------------------------------------------------
# Frequencies
# ---------------------------------------------------------------------------------------------
def cantilever_frequencies(EI: float, rho: float, length: float, count: int,
                           n_elements: int = 40) -> np.ndarray:
    """First ``count`` natural frequencies (rad/s) of a non-rotating uniform cantilever (FE).

    Closed form for comparison: w_i = (beta_i l)^2 sqrt(EI/(rho l^4)), beta_i l = 1.87510, ...
    """
    mats = assemble(EI, rho, length, n_elements)
    return np.sqrt(_lowest_eigs(mats["K"], mats["M"], count))


def rotating_frequencies(EI: float, rho: float, length: float, spin: float, count: int,
                         hub_radius: float = 0.0, n_elements: int = 60):
    """(flap, lag) frequencies in rad/s for constant spin ``spin`` (rad/s) about b1.

    flap: (K_E + Omega^2 K_G1) phi = w^2 M phi
    lag:  (K_E + Omega^2 K_G1 - Omega^2 M) phi = w^2 M phi   => w_lag^2 = w_flap^2 - Omega^2.
    A lag value with w^2 < 0 (possible only if Omega exceeds the first flap frequency, not for a
    clamped cantilever with hub >= 0) is returned as a negative number -sqrt(|w^2|).
    """
    mats = assemble(EI, rho, length, n_elements, hub_radius)
    om2 = float(spin) ** 2
    kf = mats["K"] + om2 * mats["KG1"]
    lam_f = _lowest_eigs(kf, mats["M"], count)
    lam_l = _lowest_eigs(kf - om2 * mats["M"], mats["M"], count)
    flap = np.sqrt(lam_f)
    lag = np.sign(lam_l) * np.sqrt(np.abs(lam_l))
    return flap, lag


# ---------------------------------------------------------------------------------------------
# Statics
# ---------------------------------------------------------------------------------------------
def static_tip_deflection(EI: float, length: float, force: float) -> float:
    """Tip deflection of a cantilever under a tip force: F l^3 / (3 EI)."""
    return force * length**3 / (3.0 * EI)


def cantilever_deflection(EI: float, length: float, force: float, a: float) -> float:
    """Deflection at distance ``a`` (0 <= a <= l) from the clamp under a tip force F:
    w(a) = F a^2 (3 l - a) / (6 EI)."""
    if not 0.0 <= a <= length:
        raise ValueError("a must lie in [0, length]")
    return force * a**2 * (3.0 * length - a) / (6.0 * EI)


def fe_static_deflection(EI: float, length: float, force: float, n_elements: int = 10,
                         rho: float = 1.0) -> np.ndarray:
    """FE nodal deflections (nodes 0..n, root first) under a tip force, for checking the FE."""
    mats = assemble(EI, rho, length, n_elements)
    f = np.zeros(mats["K"].shape[0])
    f[mats["tip"]] = force
    u = np.linalg.solve(mats["K"], f)
    return np.concatenate([[0.0], u[0::2]])


# ---------------------------------------------------------------------------------------------
# Spin-up response
# ---------------------------------------------------------------------------------------------
def spinup_response(EI: float, rho: float, length: float,
                    omega_fn: Callable[[float], float],
                    omega_dot_fn: Callable[[float], float],
                    t_eval: Sequence[float], zeta: float = 0.05, hub_radius: float = 0.0,
                    n_elements: int = 40, modes_damped="all", n_modes: int | None = 12,
                    method: str = "DOP853", rtol: float = 1e-9, atol: float = 1e-12,
                    breakpoints: Sequence[float] = ()) -> dict:
    """Response of the clamped boom to a prescribed spin Omega(t) about b1, from rest undeformed.

    Lag-plane equation (FE, see module docstring):
        M y'' + C y' + (K_E + Omega^2 K_G1 - Omega^2 M) y = Omega'(t) F1,
        C = M Phi diag(2 zeta w_i) Phi^T M   (non-rotating, mass-normalised Phi).

    Reduction: y = Phi_m q with the ``n_modes`` lowest non-rotating modes (``None``: all FE
    modes, i.e. the full FE model).  In modal coordinates
        q'' + diag(2 zeta_i w_i) q' + [diag(w_i^2) + Omega^2 (Phi_m^T K_G1 Phi_m - I)] q
            = Omega' Phi_m^T F1.
    ``modes_damped``: "all" (every retained mode gets zeta) or an int k (only the k lowest).
    The flap plane is unforced and starts at rest, so ``tip_x`` is identically zero.

    Returns dict with ``t``, ``tip_y``, ``tip_x`` (m), ``root_moment`` (elastic moment
    EI y''(0) from the first element's shape functions, N m), ``root_moment_equilibrium``
    (moment about b1 at the root from the inertia of the whole beam, N m, same sign; the analogue
    of the paper's Eq. 31 M_1, which treats the modal damping as internal like the springs),
    ``root_moment_damping`` (moment about the root of the modal damping forces C y'),
    ``omega``, ``omega_dot``, ``q`` (modal history, shape (n_modes, nt)), ``frequencies``
    (non-rotating, rad/s, retained modes), ``nfev``.

    The two moments differ by the damping moment: because modal damping C = M Phi ... Phi^T M
    acts in the FE equations as a distributed force (not as a bending stress),
        root_moment_equilibrium = root_moment + root_moment_damping   (up to O(h^2)).
    In free vibration after the spin-up the difference is ~2 zeta (~10 %) of the moment.
    """
    t_eval = np.asarray(t_eval, dtype=float)
    mats = assemble(EI, rho, length, n_elements, hub_radius)
    lam, phi = _normal_modes(mats["K"], mats["M"], n_modes)
    m = phi.shape[1]
    wn = np.sqrt(lam)
    if modes_damped == "all":
        zetas = np.full(m, zeta)
    else:
        k = int(modes_damped)
        zetas = np.where(np.arange(m) < k, zeta, 0.0)
    cdiag = 2.0 * zetas * wn
    G = phi.T @ mats["KG1"] @ phi - np.eye(m)      # Omega^2 multiplier (tension - softening)
    G = 0.5 * (G + G.T)
    fq = phi.T @ mats["F1"]
    Lam = np.diag(lam)

    def qddot(t, q, qd):
        om = float(omega_fn(t))
        return float(omega_dot_fn(t)) * fq - cdiag * qd - (Lam + om * om * G) @ q

    def rhs(t, x):
        q, qd = x[:m], x[m:]
        return np.concatenate([qd, qddot(t, q, qd)])

    def jac(t, x):
        om = float(omega_fn(t))
        J = np.zeros((2 * m, 2 * m))
        J[:m, m:] = np.eye(m)
        J[m:, :m] = -(Lam + om * om * G)
        J[m:, m:] = -np.diag(cdiag)
        return J

    t0 = min(0.0, float(t_eval[0]))
    t1 = float(t_eval[-1])
    cuts = sorted({t0, t1, *[float(b) for b in breakpoints if t0 < b < t1]})
    x = np.zeros(2 * m)
    ts, xs = [], []
    nfev = 0
    kw = {"jac": jac} if method in ("Radau", "BDF", "LSODA") else {}
    for a, b in zip(cuts[:-1], cuts[1:]):
        last = b == cuts[-1]
        mask = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
        want = t_eval[mask]
        seg_eval = np.unique(np.concatenate([want, [b]]))   # always hit b to restart exactly
        sol = solve_ivp(rhs, (a, b), x, method=method, rtol=rtol, atol=atol,
                        t_eval=seg_eval, **kw)
        if not sol.success:
            raise RuntimeError(sol.message)
        nfev += sol.nfev
        x = sol.y[:, -1]
        keep = np.isin(sol.t, want)
        ts.append(sol.t[keep])
        xs.append(sol.y[:, keep])
    t = np.concatenate(ts)
    X = np.concatenate(xs, axis=1)
    q, qd = X[:m], X[m:]
    om = np.array([float(omega_fn(tt)) for tt in t])
    omd = np.array([float(omega_dot_fn(tt)) for tt in t])
    qdd = np.stack([qddot(tt, q[:, i], qd[:, i]) for i, tt in enumerate(t)], axis=1)

    u = phi @ q
    udd = phi @ qdd
    h = mats["h"]
    tip_y = u[mats["tip"]]
    root_curv = 6.0 * u[0] / h**2 - 2.0 * u[1] / h
    r = hub_radius
    int_zs = rho * (length**3 / 3.0 + r * length**2 / 2.0)     # int rho z (r + z) dz
    m_eq = -mats["gz"] @ udd + omd * int_zs - om**2 * r * (mats["g1"] @ u)
    # moment about R of the (consistent) modal damping forces C u' = M Phi diag(c) q'
    m_damp = (mats["gz"] @ phi) @ (cdiag[:, None] * qd)
    return {
        "t": t,
        "tip_y": tip_y,
        "tip_x": np.zeros_like(tip_y),
        "root_moment": EI * root_curv,
        "root_moment_equilibrium": m_eq,
        "root_moment_damping": m_damp,
        "omega": om,
        "omega_dot": omd,
        "q": q,
        "frequencies": wn,
        "nfev": nfev,
    }


def fig4_reference(n_elements: int = 40, n_modes: int | None = 12, dt: float = 1.0,
                   zeta: float = 0.05) -> dict:
    """The paper's Fig. 4 case (WISP 150 m boom, Eq. 33 spin-up, 5 % modal damping, 0..600 s)."""
    t = np.arange(0.0, 600.0 + 0.5 * dt, dt)
    return spinup_response(wisp_EI(), WISP_RHO, WISP_LENGTH, wisp_spin, wisp_spin_dot, t,
                           zeta=zeta, n_elements=n_elements, n_modes=n_modes,
                           breakpoints=(300.0,))
