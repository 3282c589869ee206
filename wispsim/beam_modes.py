"""Kernels of the continuous beam (docs/model.md, "The continuous beam", Eqs. B1-B9).

The deflections are x(s, t) = sum_k phi_k(xi) X_k(t), y = sum_k phi_k(xi) Y_k(t), xi = s / l(t),
with phi_k the clamped-free eigenfunctions normalised to int_0^1 phi_k^2 dxi = 1. Modal
coordinates are ordered x1, y1, x2, y2, ... (as the chain's). Every xi-integral the equations need
is computed once per number of modes (``integrals``); the system matrices at many times are
linear combinations of those constant matrices with scalar functions of time (``system``).
All functions are vectorised over time: omega, omega_dot (N, 3); l, l_dot, l_ddot (N,).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .integrate import small_matmul_t

_GAUSS_POINTS = 160  # exact to round-off for 8 modes per plane (beta ~ 23.6): products oscillate < 8 periods


def cantilever_betas(m: int) -> np.ndarray:
    """Roots beta_k of cos(beta) cosh(beta) = -1 (Eq. B2), k = 1..m, by Newton on cos b + 1/cosh b."""
    b = (np.arange(1, m + 1) - 0.5) * np.pi
    for _ in range(30):
        g = np.cos(b) + 1.0 / np.cosh(b)
        dg = -np.sin(b) - np.tanh(b) / np.cosh(b)
        b = b - g / dg
    return b


def eigenfunctions(beta: np.ndarray, xi: np.ndarray):
    """phi_k(xi) and its first two xi-derivatives (Eq. B2), shapes (len(xi), m).

    phi = cosh(b xi) - cos(b xi) - sigma (sinh(b xi) - sin(b xi)), sigma = (cosh b + cos b)/(sinh b + sin b),
    evaluated without the cancellation of cosh - sigma sinh: that pair is
    [(1 - sigma) e^{b xi} + (1 + sigma) e^{-b xi}] / 2 with (1 - sigma) e^{b} = c below.
    """
    b = beta[None, :]
    x = np.asarray(xi, float)[:, None]
    em = np.exp(-beta)
    sigma = (1 + em**2 + 2 * np.cos(beta) * em) / (1 - em**2 + 2 * np.sin(beta) * em)
    c = 2 * (np.sin(beta) - np.cos(beta) - em) / (1 - em**2 + 2 * np.sin(beta) * em)
    grow, decay = c * np.exp(b * (x - 1)), (1 + sigma) * np.exp(-b * x)
    cos, sin = np.cos(b * x), np.sin(b * x)
    tip_up = np.where(np.arange(beta.size) % 2, -1.0, 1.0)  # phi_k(1) = (-1)^(k+1) 2 before: make it +2
    phi = tip_up * (0.5 * (grow + decay) - cos + sigma * sin)
    d1 = tip_up * b * (0.5 * (grow - decay) + sin + sigma * cos)
    d2 = tip_up * b**2 * (0.5 * (grow + decay) + cos - sigma * sin)
    return phi, d1, d2


@dataclass(frozen=True)
class BeamIntegrals:
    """xi-integrals over 0..1 of the cantilever eigenfunctions, m per plane (Eqs. B4-B8), g = 1 - xi.

    beta4: beta_k^4 = int phi_k''^2; I1 = int phi_k g phi_l'; I2 = int phi_k g (g phi_l')';
    S1 = int g phi_k' phi_l'; S2 = int (1 - xi^2)/2 phi_k' phi_l'; m0 = int phi_k; m1 = int xi phi_k;
    J1 = int xi g phi_l'; J2 = int xi g (g phi_l')'; curv0 = phi_k''(0) = +-2 beta_k^2 (phi_k(1) = 2).
    """

    m: int
    beta: np.ndarray
    beta4: np.ndarray
    I1: np.ndarray
    I2: np.ndarray
    S1: np.ndarray
    S2: np.ndarray
    m0: np.ndarray
    m1: np.ndarray
    J1: np.ndarray
    J2: np.ndarray
    curv0: np.ndarray


@lru_cache(maxsize=16)
def integrals(m: int) -> BeamIntegrals:
    """All ``BeamIntegrals`` for m modes per plane, by Gauss-Legendre quadrature (computed once)."""
    beta = cantilever_betas(m)
    u, w = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    xi, w = 0.5 * (u + 1), 0.5 * w
    phi, d1, d2 = eigenfunctions(beta, xi)
    g = (1 - xi)[:, None]
    transport = g * d1  # g phi'
    transport2 = g * (g * d2 - d1)  # g (g phi')'
    wx = w[:, None]
    return BeamIntegrals(
        m=m, beta=beta, beta4=beta**4,
        I1=phi.T @ (wx * transport), I2=phi.T @ (wx * transport2),
        S1=d1.T @ (wx * g * d1), S2=d1.T @ (wx * 0.5 * (1 - xi[:, None] ** 2) * d1),
        m0=w @ phi, m1=(w * xi) @ phi,
        J1=(w * xi) @ transport, J2=(w * xi) @ transport2,
        curv0=eigenfunctions(beta, np.zeros(1))[2][0])


def _both_planes(block: np.ndarray, pattern) -> np.ndarray:
    """An (m, m) plane matrix placed in the x1, y1, x2, ... ordering by a 2x2 plane pattern."""
    return np.kron(block, np.asarray(pattern, float))


@dataclass(frozen=True)
class BeamMatrices:
    """Constant nu x nu matrices and nu-vectors of Eq. B5 in the combined ordering."""

    nu: int
    beta: np.ndarray  # per plane (nu/2)
    same: dict  # same-plane couplings: name -> kron(block, I2)
    gyro: np.ndarray  # kron(I, [[0, -1], [1, 0]]): x-equation gets -Y, y-equation +X
    gyro_I1: np.ndarray  # kron(I1, [[0, -1], [1, 0]])
    sym_xy: np.ndarray  # kron(I, [[0, 1], [1, 0]])
    ex: np.ndarray  # 1 on x rows
    ey: np.ndarray
    beta4: np.ndarray  # per coordinate
    m0: np.ndarray  # per coordinate
    m1: np.ndarray
    J1: np.ndarray
    J2: np.ndarray
    curv0: np.ndarray


@lru_cache(maxsize=16)
def matrices(nu: int) -> BeamMatrices:
    """The constant matrices for nu modes (nu/2 per plane)."""
    bi = integrals(nu // 2)
    eye = np.eye(bi.m)
    rep = lambda v: np.repeat(v, 2)  # noqa: E731  (per plane -> x1, y1, x2, y2, ...)
    return BeamMatrices(
        nu=nu, beta=bi.beta,
        same={k: _both_planes(getattr(bi, k), np.eye(2)) for k in ("I1", "I2", "S1", "S2")},
        gyro=_both_planes(eye, [[0, -1], [1, 0]]), gyro_I1=_both_planes(bi.I1, [[0, -1], [1, 0]]),
        sym_xy=_both_planes(eye, [[0, 1], [1, 0]]),
        ex=np.tile([1.0, 0.0], bi.m), ey=np.tile([0.0, 1.0], bi.m),
        beta4=rep(bi.beta4), m0=rep(bi.m0), m1=rep(bi.m1), J1=rep(bi.J1), J2=rep(bi.J2), curv0=rep(bi.curv0))


def modal_frequencies(mats: BeamMatrices, EI, EJ, rho, length) -> np.ndarray:
    """Omega_j(t) of the non-rotating cantilever of length l(t) (Eq. B3): beta^2 sqrt(EI/(rho l^4)), (N, nu)."""
    stiff = mats.ex * EI + mats.ey * EJ
    return np.sqrt(mats.beta4 * stiff / rho) / np.asarray(length, float)[:, None] ** 2


def axial_load(omega, length, l_ddot, r):
    """Per unit mass of the beam, the zeroth-order axial acceleration a3 integrated (Eq. B4):
    returns (c1, c2) with N(xi)/(rho l) = perp2 (r g + l (1 - xi^2)/2) - l_ddot g, i.e. the
    geometric stiffness (1/(rho l^2)) int N phi' phi' = c1 S1 + c2 S2 with c1 = perp2 r/l - l_ddot/l,
    c2 = perp2; perp2 = omega_1^2 + omega_2^2."""
    perp2 = omega[:, 0] ** 2 + omega[:, 1] ** 2
    return perp2 * r / length - l_ddot / length, perp2


def system_terms(mats: BeamMatrices, r, EI, EJ, rho, zeta) -> np.ndarray:
    """The rows [-K, -D, f] of Eq. B5 as constant matrices R_c, one per scalar of ``term_scalars``:
    R(t) = sum_c s_c(t) R_c, shape (20, nu, 2 nu + 1). Order of the terms (Eq. B5, B8):

    K: theta_dot I1, theta^2 I2, 2 w3 theta Gy I1, w3' Gy, w1 w2 Sxy, -(w2^2 + w3^2) Ex, -(w1^2 + w3^2) Ey,
       c1 S1, c2 S2, l^-4 diag(beta^4 EI/rho) = diag(Omega^2), theta l^-2 C_hat I1 = C theta I1;
    D: 2 theta I1, 2 w3 Gy, l^-2 C_hat = diag(2 zeta Omega);
    f: w2 l' (-2 m0 Ex), (w2' + w1 w3)(-r m0 Ex), (w2' + w1 w3) l (-m1 Ex),
       w1 l' (2 m0 Ey), (w1' - w2 w3)(r m0 Ey), (w1' - w2 w3) l (m1 Ey).
    """
    nu = mats.nu
    same = mats.same
    stiff = mats.ex * EI + mats.ey * EJ
    c_hat = np.diag(2 * np.asarray(zeta, float) * np.broadcast_to(np.sqrt(mats.beta4 * stiff / rho), (nu,)))
    Ks = [same["I1"], same["I2"], mats.gyro_I1, mats.gyro, mats.sym_xy, np.diag(mats.ex), np.diag(mats.ey),
          same["S1"], same["S2"], np.diag(mats.beta4 * stiff / rho), c_hat @ same["I1"]]
    Ds = [same["I1"], mats.gyro, c_hat]
    fs = [-2 * mats.m0 * mats.ex, -r * mats.m0 * mats.ex, -mats.m1 * mats.ex,
          2 * mats.m0 * mats.ey, r * mats.m0 * mats.ey, mats.m1 * mats.ey]
    R = np.zeros((len(Ks) + len(Ds) + len(fs), nu, 2 * nu + 1))
    for i, k in enumerate(Ks):
        R[i, :, :nu] = -k
    for i, d in enumerate(Ds, len(Ks)):
        R[i, :, nu : 2 * nu] = -d
    for i, f in enumerate(fs, len(Ks) + len(Ds)):
        R[i, :, 2 * nu] = f
    return R


def term_scalars(omega, omega_dot, length, l_dot, l_ddot, r) -> np.ndarray:
    """The scalar functions of time s_c(t) of ``system_terms``, shape (N, 20); theta = l'/l (Eq. B1),
    (c1, c2) the axial-load coefficients (Eq. B4)."""
    w1, w2, w3 = omega.T
    wd1, wd2, wd3 = omega_dot.T
    theta = l_dot / length
    c1, c2 = axial_load(omega, length, l_ddot, r)
    inv2 = 1.0 / length**2
    ex_drive, ey_drive = wd2 + w1 * w3, wd1 - w2 * w3
    columns = (l_ddot / length - theta**2, theta**2, 2 * w3 * theta, wd3, w1 * w2, -(w2**2 + w3**2),
               -(w1**2 + w3**2), c1, c2, inv2**2, theta * inv2,
               2 * theta, 2 * w3, inv2,
               w2 * l_dot, ex_drive, ex_drive * length, w1 * l_dot, ey_drive, ey_drive * length)
    S = np.empty((len(columns), len(length)))  # written a contiguous row at a time, returned transposed
    for c, column in enumerate(columns):
        S[c] = column
    return S.T


def system(mats: BeamMatrices, omega, omega_dot, length, l_dot, l_ddot, r, EI, EJ, rho, zeta):
    """Eq. B5 as q'' = -K q - D q' + f: K (N, nu, nu), D (N, nu, nu), f (N, nu).

    D = 2 theta I1 + 2 w3 Gy + C,  C = diag(2 zeta Omega);
    K = (theta_dot I1 + theta^2 I2) + 2 w3 theta Gy I1 + w3' Gy + w1 w2 Sxy - (w2^2 + w3^2) Ex - (w1^2 + w3^2) Ey
        + c1 S1 + c2 S2 + diag(Omega^2) + C theta I1;
    f_x = -[2 w2 l' m0 + (w2' + w1 w3)(r m0 + l m1)],  f_y = 2 w1 l' m0 + (w1' - w2 w3)(r m0 + l m1),
    with theta = l'/l (the material moves axially at l', Eq. B1). Assembled from ``system_terms``.
    """
    nu = mats.nu
    R = np.tensordot(term_scalars(omega, omega_dot, length, l_dot, l_ddot, r),
                     system_terms(mats, r, EI, EJ, rho, zeta), axes=1)
    return -R[:, :, :nu], -R[:, :, nu : 2 * nu], R[:, :, 2 * nu]


def root_moment(mats: BeamMatrices, omega, omega_dot, length, l_dot, l_ddot, r, rho, q, qd, qdd):
    """(M1, M2) about the exit R from the inertia loads along the beam (Eq. B9):
    M = int_0^l (p - R) x rho a ds, to first order
    M1 = rho l [l_ddot m0 - perp2 (r m0 + l m1)] . Y - rho l^2 int xi a2 dxi,
    M2 = rho l^2 int xi a1 dxi - rho l [l_ddot m0 - perp2 (r m0 + l m1)] . X,
    with, per plane p (rows e_p; the other plane o, s_x = -1, s_y = +1),
    int xi a_p dxi = m1.Qdd + 2 theta J1.Qd + theta_dot J1.Q + theta^2 J2.Q + s_p 2 w3 (m1.Od + theta J1.O)
                     + (the rigid-body and spin terms below), Q = e_p q, O = e_o q.
    The modal projections (m0.Y, m1.Y, ...) are the rows of q P_q + qd P_qd + qdd P_qdd, transposed."""
    w1, w2, w3 = omega.T
    wd1, wd2, wd3 = omega_dot.T
    theta = l_dot / length
    theta_dot = l_ddot / length - theta**2
    P = _moment_projections(mats.nu)
    nu = mats.nu
    projections = small_matmul_t(q, P[:nu])
    projections += small_matmul_t(qd, P[nu : 2 * nu])
    projections += small_matmul_t(qdd, P[2 * nu :])
    (m0y, m1y, J1y, J2y, m1x, J1x, m0x, J2x, J1y_d, m1x_d, J1x_d, m1y_d, m1y_dd, m1x_dd) = projections
    perp2 = w1**2 + w2**2
    lever = r / 2 + length / 3
    int_a1 = m1x_dd + 2 * theta * J1x_d + theta_dot * J1x + theta**2 * J2x - 2 * w3 * (m1y_d + theta * J1y) \
        + (w1 * w2 - wd3) * m1y - (w2**2 + w3**2) * m1x + w2 * l_dot + (wd2 + w1 * w3) * lever
    int_a2 = m1y_dd + 2 * theta * J1y_d + theta_dot * J1y + theta**2 * J2y + 2 * w3 * (m1x_d + theta * J1x) \
        + (wd3 + w1 * w2) * m1x - (w1**2 + w3**2) * m1y - w1 * l_dot + (w2 * w3 - wd1) * lever
    M1 = rho * length * (l_ddot * m0y - perp2 * (r * m0y + length * m1y)) - rho * length**2 * int_a2
    M2 = rho * length**2 * int_a1 - rho * length * (l_ddot * m0x - perp2 * (r * m0x + length * m1x))
    return M1, M2


@lru_cache(maxsize=16)
def _moment_projections(nu: int) -> np.ndarray:
    """Columns of ``root_moment``'s projections of [q, qd, qdd] (3 nu rows), in its unpacking order."""
    mats = matrices(nu)
    ex, ey, z = mats.ex, mats.ey, np.zeros(nu)
    cols = [(mats.m0 * ey, 0), (mats.m1 * ey, 0), (mats.J1 * ey, 0), (mats.J2 * ey, 0), (mats.m1 * ex, 0),
            (mats.J1 * ex, 0), (mats.m0 * ex, 0), (mats.J2 * ex, 0), (mats.J1 * ey, 1), (mats.m1 * ex, 1),
            (mats.J1 * ex, 1), (mats.m1 * ey, 1), (mats.m1 * ey, 2), (mats.m1 * ex, 2)]
    return np.column_stack([np.concatenate([v if k == part else z for k in range(3)]) for v, part in cols])


def elastic_root_moment(mats: BeamMatrices, length, EI, EJ, rho, zeta, q, qd, l_dot):
    """The same moment from the modal sum (Eq. B10): (EJ y''(0), -EI x''(0)) plus the moment of the
    modal damping forces, which the inertia-load moment contains. Converges slowly in nu; for
    docs/model.md's convergence table only."""
    Om = modal_frequencies(mats, EI, EJ, rho, length)
    c = 2 * np.asarray(zeta, float) * Om
    u = qd + (l_dot / length)[:, None] * np.einsum("ij,nj->ni", mats.same["I1"], q)  # modal material velocity
    damp = rho * length[:, None] ** 2 * mats.m1 * c * u
    curv = mats.curv0 / length[:, None] ** 2 * q
    M1 = EJ * (curv * mats.ey).sum(1) + (damp * mats.ey).sum(1)
    M2 = -EI * (curv * mats.ex).sum(1) - (damp * mats.ex).sum(1)
    return M1, M2
