"""The substitute system: particle masses (Eqs. 1-2), torsion-spring moduli (Eqs. 3-5) and the
chain's small-deflection stiffness matrix for one principal plane.

Indices count from the tip: P_1 is the tip, joint i sits at P_{i+1} (distance iL from the tip).
"""

from __future__ import annotations

import numpy as np


def particle_masses(n: int, rho: float, L: float) -> np.ndarray:
    """Masses m_1..m_{n+2} (Eqs. 1-2 as corrected in docs/model.md): rho L/2 at both ends, rho L between.

    The OCR's "rho L / (2 (n+1) L)" is garbled; with these values the total is rho (n+1) L, the mass of
    the (n+1)L beam the chain stands for.
    """
    m = np.full(n + 2, rho * L)
    m[0] = m[-1] = rho * L / 2
    return m


def spring_moduli(n: int, EI: float, L: float) -> np.ndarray:
    """Moduli K_1..K_n (Eqs. 3-5; the OCR's "EI/I" is EI/L).

    For n >= 3 these are the printed values: K_i = EI/L (i <= n-2), K_{n-1} = 6(n-1)EI/((3n-8)L),
    K_n = 3nEI/(2(3n+1)L), the unique choice that makes the tip and P_2 deflections under a tip force
    those of a continuous cantilever of length (n+1)L. Eq. 4 fails for n < 3 (n = 2 gives a negative
    modulus), so we use the exact tip match instead (docs/model.md): n = 1: K_1 = 3EI/(8L) (Eq. 5);
    n = 2: K_1 = EI/L, K_2 = EI/(2L).
    """
    if n == 1:
        return np.array([3 * EI / (8 * L)])
    if n == 2:
        return np.array([EI / L, EI / (2 * L)])
    K = np.full(n, EI / L)
    K[n - 2] = 6 * (n - 1) * EI / ((3 * n - 8) * L)
    K[n - 1] = 3 * n * EI / (2 * (3 * n + 1) * L)
    return K


def curvature_operator(n: int, L: float) -> np.ndarray:
    """C (n x n): joint rotations theta = C x, theta_i = (x_i - 2 x_{i+1} + x_{i+2}) / L, x_{n+1} = x_{n+2} = 0."""
    C = np.zeros((n, n))
    i = np.arange(n)
    C[i, i] = 1.0
    C[i[:-1], i[:-1] + 1] = -2.0
    C[i[:-2], i[:-2] + 2] = 1.0
    return C / L


def stiffness_matrix(n: int, EI: float, L: float) -> np.ndarray:
    """Small-deflection stiffness of one plane, C^T diag(K) C (from V = 1/2 sum K_i theta_i^2)."""
    C = curvature_operator(n, L)
    return C.T @ (spring_moduli(n, EI, L)[:, None] * C)
