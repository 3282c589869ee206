"""The continuous beam's modal equations and root bending moment computed another way than
Eqs. B5 and B9: the absolute acceleration of each material point, differentiated numerically in
time from its position, integrated along the beam by Gauss-Legendre quadrature (the tension from
the axial accelerations by a nested quadrature).

Kinematics (written here from their definitions, not taken from the code under test): the base B
turns at omega(t) about O fixed in N; the exit R is at r b3 from O; the outside material moves out
along the beam at l_dot, so the point at distance s from the exit at time t is at
s + l(tau) - l(t) at time tau. Its position in B is P = (x, y, r + s) with the lateral deflections
x = sum_k X_k phi_k(s / l), y = sum_k Y_k phi_k(s / l) in clamped-free cantilever eigenfunctions
(each scaled so that phi_k(1) = +2). Its acceleration in N, in B's components, is
a = P'' + 2 omega x P' + omega' x P + omega x (omega x P) (' the time derivative in B), and the
moment of the inertia loads about R is M = int_0^l (P - R) x rho a ds (the root moment, its b1 and
b2 components). Newton on a material element gives rho a.b1 = -EI x_ssss + (N x_s)_s + damping,
N(s) = -int_s^l rho a.b3 ds' the tension; projected on the k-th mode (Galerkin, by parts with the
clamp and the free end): the generalized force
F_k = -int rho (a.b1) psi_k ds - int N x_s psi_k' ds - int EI x_ss psi_k'' ds
      - rho l 2 zeta_k Omega_k int_0^1 phi_k (dx/dt of the material) dxi,
psi_k(s) = phi_k(s / l), Omega_k = beta_k^2 sqrt(EI / (rho l^4)), which the motion makes zero.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


def cantilever_betas(per_plane: int) -> np.ndarray:
    """Roots of cos(b) cosh(b) = -1: beta_k of the first modes of a clamped-free beam."""
    return np.array([brentq(lambda b: np.cos(b) * np.cosh(b) + 1.0, (k - 1) * np.pi, k * np.pi, xtol=1e-15)
                     for k in range(1, per_plane + 1)])


def mode_shapes(beta: np.ndarray, xi: np.ndarray, derivative: int = 0) -> np.ndarray:
    """phi_k(xi) or its first or second xi-derivative, shape (len(xi), len(beta)), phi_k(1) = +2."""
    b, x = beta[None, :], np.asarray(xi, float)[:, None]
    sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    tip = np.cosh(b) - np.cos(b) - sigma * (np.sinh(b) - np.sin(b))
    if derivative == 0:
        phi = np.cosh(b * x) - np.cos(b * x) - sigma * (np.sinh(b * x) - np.sin(b * x))
    elif derivative == 1:
        phi = b * (np.sinh(b * x) + np.sin(b * x) - sigma * (np.cosh(b * x) - np.cos(b * x)))
    else:
        phi = b**2 * (np.cosh(b * x) + np.cos(b * x) - sigma * (np.sinh(b * x) + np.sin(b * x)))
    return 2.0 * phi / tip


def _material(beta, X, Y, length, omega, omega_dot, r, t, s, dt=1e-3):
    """Positions P (in B), velocities in B and absolute accelerations a (B's components) at time t
    of the material points at exit distances s, by fourth-order central differences in time."""
    ell = length(t)

    def position(tau):
        s_tau = s + length(tau) - ell
        shapes = mode_shapes(beta, s_tau / length(tau))
        return np.column_stack([shapes @ X(tau), shapes @ Y(tau), r + s_tau])

    p = [position(t + k * dt) for k in (-2, -1, 0, 1, 2)]
    vel = (p[0] - 8 * p[1] + 8 * p[3] - p[4]) / (12 * dt)
    acc = (-p[0] + 16 * p[1] - 30 * p[2] + 16 * p[3] - p[4]) / (12 * dt**2)
    P = p[2]
    om, om_dot = np.broadcast_to(omega(t), P.shape), np.broadcast_to(omega_dot(t), P.shape)
    return P, vel, acc + 2 * np.cross(om, vel) + np.cross(om_dot, P) + np.cross(om, np.cross(om, P))


def _gauss(a, b, points):
    u, w = np.polynomial.legendre.leggauss(points)
    return a + 0.5 * (b - a) * (u + 1), 0.5 * (b - a) * w


def root_moment(beta, X, Y, length, omega, omega_dot, r, rho, t, points=48):
    """(M1, M2) at time t. X(tau), Y(tau): modal amplitudes per plane (arrays of len(beta));
    length(tau), omega(tau) (3,), omega_dot(tau) (3,): functions of time."""
    s, w = _gauss(0.0, length(t), points)
    P, _, a = _material(beta, X, Y, length, omega, omega_dot, r, t, s)
    moment = rho * (w[:, None] * np.cross(P - np.array([0.0, 0.0, r]), a)).sum(axis=0)
    return moment[0], moment[1]


def generalized_forces(beta, X, Y, length, omega, omega_dot, r, rho, EI, EJ, zeta, t, points=48):
    """(F_x, F_y) / (rho l): the generalized forces of the x- and the y-modes at time t (zero along
    a motion of the beam); zeta: (zeta_x, zeta_y) per mode of each plane."""
    ell = length(t)
    s, w = _gauss(0.0, ell, points)
    xi = s / ell
    P, vel, a = _material(beta, X, Y, length, omega, omega_dot, r, t, s)
    tension = np.empty(points)  # N(s) = -int_s^l rho a.b3 ds'
    for i, si in enumerate(s):
        s_out, w_out = _gauss(si, ell, points)
        tension[i] = -rho * w_out @ _material(beta, X, Y, length, omega, omega_dot, r, t, s_out)[2][:, 2]
    psi, dpsi, ddpsi = (mode_shapes(beta, xi, d) / ell**d for d in (0, 1, 2))
    forces = []
    for plane, (amplitudes, stiffness, z) in enumerate(((X, EI, zeta[0]), (Y, EJ, zeta[1]))):
        slope, curvature = dpsi @ amplitudes(t), ddpsi @ amplitudes(t)
        omega_k = beta**2 * np.sqrt(stiffness / (rho * ell**4))
        F = (-rho * (w * a[:, plane]) @ psi - (w * tension * slope) @ dpsi - stiffness * (w * curvature) @ ddpsi
             - 2 * rho * np.asarray(z) * omega_k * ((w * vel[:, plane]) @ psi))
        forces.append(F / (rho * ell))
    return forces[0], forces[1]
