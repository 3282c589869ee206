"""Root bending moment of the continuous beam about the exit R from its inertia loads, computed
another way than Eq. B9: the absolute acceleration of each material point, differentiated
numerically in time from its position, integrated along the beam by Gauss-Legendre quadrature.

Kinematics (written here from their definitions, not taken from the code under test): the base B
turns at omega(t) about O fixed in N; the exit R is at r b3 from O; the outside material moves out
along the beam at l_dot, so the point at distance s from the exit at time t is at
s + l(tau) - l(t) at time tau. Its position in B is P = (x, y, r + s) with the lateral deflections
x = sum_k X_k phi_k(s / l), y = sum_k Y_k phi_k(s / l) in clamped-free cantilever eigenfunctions
(each scaled so that phi_k(1) = +2). Its acceleration in N, in B's components, is
a = P'' + 2 omega x P' + omega' x P + omega x (omega x P) (' the time derivative in B), and the
moment of the inertia loads about R is M = int_0^l (P - R) x rho a ds (the root moment, its b1 and
b2 components).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


def cantilever_betas(per_plane: int) -> np.ndarray:
    """Roots of cos(b) cosh(b) = -1: beta_k of the first modes of a clamped-free beam."""
    return np.array([brentq(lambda b: np.cos(b) * np.cosh(b) + 1.0, (k - 1) * np.pi, k * np.pi, xtol=1e-15)
                     for k in range(1, per_plane + 1)])


def mode_shapes(beta: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """phi_k(xi), shape (len(xi), len(beta)), each with phi_k(1) = +2."""
    b, x = beta[None, :], np.asarray(xi, float)[:, None]
    sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    phi = np.cosh(b * x) - np.cos(b * x) - sigma * (np.sinh(b * x) - np.sin(b * x))
    tip = np.cosh(b) - np.cos(b) - sigma * (np.sinh(b) - np.sin(b))
    return 2.0 * phi / tip


def root_moment(beta, X, Y, length, omega, omega_dot, r, rho, t, points=48, dt=1e-3):
    """(M1, M2) at time t. X(tau), Y(tau): modal amplitudes per plane (arrays of len(beta));
    length(tau), omega(tau) (3,), omega_dot(tau) (3,): functions of time."""
    u, w = np.polynomial.legendre.leggauss(points)
    ell = length(t)
    s = 0.5 * ell * (u + 1)

    def position(tau):
        s_tau = s + length(tau) - ell
        shapes = mode_shapes(beta, s_tau / length(tau))
        return np.column_stack([shapes @ X(tau), shapes @ Y(tau), r + s_tau])

    # fourth-order central differences in tau
    p = [position(t + k * dt) for k in (-2, -1, 0, 1, 2)]
    vel = (p[0] - 8 * p[1] + 8 * p[3] - p[4]) / (12 * dt)
    acc = (-p[0] + 16 * p[1] - 30 * p[2] + 16 * p[3] - p[4]) / (12 * dt**2)
    P = p[2]
    om, om_dot = np.broadcast_to(omega(t), P.shape), np.broadcast_to(omega_dot(t), P.shape)
    a = acc + 2 * np.cross(om, vel) + np.cross(om_dot, P) + np.cross(om, np.cross(om, P))
    arm = P - np.array([0.0, 0.0, r])
    moment = rho * 0.5 * ell * (w[:, None] * np.cross(arm, a)).sum(axis=0)
    return moment[0], moment[1]
