"""A linear model's equations q'' = -K q - D q' + f with their coefficients frozen at one time: the
static equilibrium (the steady-spin initial state) and the natural frequencies (``wispsim modes``)."""

from __future__ import annotations

import numpy as np

from ..integrate import SimulationError


def initial_state(nu: int, choice: str, steady_system, model: str) -> np.ndarray:
    """The augmented state [q, q', 1] at t = 0 for the scenario's ``initial_state`` ``choice``: at
    rest undeformed, or for "steady_spin" at rest in the static equilibrium K q = f of
    ``steady_system()`` -> (K, f), the equations under the spin at t = 0 held steady."""
    s0 = np.zeros(2 * nu + 1)
    s0[-1] = 1.0
    if choice == "steady_spin":
        K, f = steady_system()
        try:
            s0[:nu] = np.linalg.solve(K, f)
        except np.linalg.LinAlgError:
            raise SimulationError(f"no steady-spin equilibrium at t = 0 (the spun {model} is singular); "
                                  "use initial_state = rest_undeformed") from None
    return s0


def oscillation_frequencies(K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The frequencies (rad/s, ascending) of q'' + D q' + K q = 0, K and D (nu, nu): the imaginary
    parts of the eigenvalues of [[0, I], [-K, -D]], one per mode; a mode driven unstable (real
    eigenvalues: no oscillation) counts as 0."""
    nu = len(K)
    A = np.zeros((2 * nu, 2 * nu))
    A[:nu, nu:] = np.eye(nu)
    A[nu:, :nu] = -K
    A[nu:, nu:] = -D
    lam = np.linalg.eigvals(A)
    spinning = np.sort(np.abs(lam.imag[lam.imag > 1e-12]))
    return np.concatenate([np.zeros(nu - spinning.size), spinning]) if spinning.size < nu else spinning
