"""Coefficients of the equations of motion (Eqs. 18-20, 26) and the root moment (Eqs. 30-32).

All functions are vectorised over time: ``n`` is an int array of stage indices (one per time),
omega / omega_dot are (N, 3), d, d_dot, d_ddot are (N,). The modal sums come from
``ModalTables`` gathered at their rows n - first. Z_k = d + (n - k + 1) L is the distance of P_k from O along b3;
sums like sum_k m_k Z_k A_ki are split as d * A_sum + A_h (see ``modal``).

Derivation (docs/model.md): the linearised acceleration of P_k (Eq. 45) in b1, b2, b3 is
  a1 = x'' - 2 w3 y' + 2 w2 d' - w3' y + w2' Z + w1 w2 y - (w2^2 + w3^2) x + w1 w3 Z
  a2 = y'' + 2 w3 x' - 2 w1 d' + w3' x - w1' Z + w1 w2 x - (w1^2 + w3^2) y + w2 w3 Z
  a3 = d'' - (w1^2 + w2^2) Z        (zeroth order suffices: it multiplies the first-order b3
                                     part -sum_j C_kij q_j of the partial velocity, Eq. 43)
Projecting on the partial velocities (Eq. 46) gives (18)-(20) exactly as printed.
"""

from __future__ import annotations

import numpy as np

from .modal import ModalTables


def _g(tb: ModalTables, name: str, n) -> np.ndarray:
    """Table rows for stages n: an int array (one stage per time) or a single int (a view, no copy)."""
    if isinstance(n, int):
        return getattr(tb, name)[n - tb.first : n - tb.first + 1]
    return getattr(tb, name)[n - tb.first]


def coefficients(tb: ModalTables, n, omega, omega_dot, d, d_dot, d_ddot):
    """G (Eq. 18), K (Eq. 19) and f (Eq. 20). Shapes (N, nu, nu), (N, nu, nu), (N, nu)."""
    w1, w2, w3 = omega[:, 0, None, None], omega[:, 1, None, None], omega[:, 2, None, None]
    w3d = omega_dot[:, 2, None, None]
    dd, ddd = d[:, None, None], d_ddot[:, None, None]
    T = _g(tb, "T", n)
    G = 2 * w3 * T
    K = (w3d * T + w1 * w2 * _g(tb, "U", n) - (w2**2 + w3**2) * _g(tb, "R", n) - (w3**2 + w1**2) * _g(tb, "S", n)
         + (w1**2 + w2**2) * (dd * _g(tb, "E", n) + _g(tb, "E_h", n)) - ddd * _g(tb, "E", n))
    a1, a2, a3 = omega[:, 0, None], omega[:, 1, None], omega[:, 2, None]
    ad1, ad2 = omega_dot[:, 0, None], omega_dot[:, 1, None]
    A_sum, B_sum = _g(tb, "A_sum", n), _g(tb, "B_sum", n)
    AZ = d[:, None] * A_sum + _g(tb, "A_h", n)  # sum_k m_k A_ki Z_k
    BZ = d[:, None] * B_sum + _g(tb, "B_h", n)
    f = -((ad2 + a3 * a1) * AZ - (ad1 - a2 * a3) * BZ + 2 * d_dot[:, None] * (a2 * A_sum - a1 * B_sum))
    return G, K, f


def system_matrices(tb: ModalTables, n, omega, omega_dot, d, d_dot, d_ddot, zeta):
    """Eq. 26 as q'' = -Kt q - Dt q' + f with Kt = K + diag(Omega^2), Dt = G + diag(2 zeta Omega)."""
    G, K, f = coefficients(tb, n, omega, omega_dot, d, d_dot, d_ddot)
    Om = _g(tb, "omega", n)
    idx = np.arange(Om.shape[1])
    K[:, idx, idx] += Om**2
    G[:, idx, idx] += 2 * zeta * Om
    return K, G, f


def modal_acceleration(tb, n, omega, omega_dot, d, d_dot, d_ddot, zeta, q, qd):
    """q'' from Eq. 26 (needed by Eqs. 31-32)."""
    Kt, Dt, f = system_matrices(tb, n, omega, omega_dot, d, d_dot, d_ddot, zeta)
    return f - np.einsum("nij,nj->ni", Kt, q) - np.einsum("nij,nj->ni", Dt, qd)


def root_moment(tb, n, omega, omega_dot, d, d_dot, d_ddot, r, q, qd, qdd):
    """(M1, M2) at the exit point R, Eqs. 31 and 32 (sums over k = 1..n, P_{n+1} left out as in Eq. 52).

    Eq. 32 as printed has (-w3' - w1 w2) as the coefficient of sum_j B_kj q_j; the b2 component of
    r x a (Eq. 52) gives (-w3' + w1 w2): a1 contains + w1 w2 y (from w x (w x r)) and - w3' y. We use
    the corrected sign (docs/model.md; tested against Eq. 52 with particle accelerations).
    """
    w1, w2, w3 = omega.T
    wd1, wd2, wd3 = omega_dot.T
    A_sum, B_sum = _g(tb, "A_sum", n), _g(tb, "B_sum", n)
    A_h, B_h = _g(tb, "A_h", n), _g(tb, "B_h", n)
    mass, mass_h, mass_h2 = _g(tb, "mass", n), _g(tb, "mass_h", n), _g(tb, "mass_h2", n)
    aW = (d - r)[:, None] * A_sum + A_h  # sum m_k W_k A_kj, W_k = Z_k - r = d - r + (n-k+1)L
    bW = (d - r)[:, None] * B_sum + B_h
    aZ = d[:, None] * A_sum + A_h
    bZ = d[:, None] * B_sum + B_h
    mW = (d - r) * mass + mass_h
    mZ = d * mass + mass_h
    mWZ = d**2 * mass + 2 * d * mass_h + mass_h2 - r * mZ

    def dot(a, b):
        return np.einsum("ni,ni->n", a, b)

    perp2 = w1**2 + w2**2
    M1 = -((wd3 + w1 * w2) * dot(aW, q) - (w1**2 + w3**2) * dot(bW, q) + 2 * w3 * dot(aW, qd) + dot(bW, qdd)
           - 2 * w1 * d_dot * mW - (wd1 - w2 * w3) * mWZ) - (perp2 * dot(bZ, q) - d_ddot * dot(B_sum, q))
    M2 = ((-wd3 + w1 * w2) * dot(bW, q) - (w2**2 + w3**2) * dot(aW, q) - 2 * w3 * dot(bW, qd) + dot(aW, qdd)
          + 2 * w2 * d_dot * mW + (wd2 + w1 * w3) * mWZ) + (perp2 * dot(aZ, q) - d_ddot * dot(A_sum, q))
    return M1, M2
