"""The continuous beam's modal equations (Eq. B5, ``beam_modes.system``) and root moment (Eq. B9,
``beam_modes.root_moment``) against a Galerkin projection and the inertia loads integrated along
the beam, with each material point's acceleration differentiated numerically in time from its
position (tests/truths/beam_inertia_moment.py): every term at once, with all three spin components
and their rates, an extruding boom with l_ddot != 0, an exit offset, EI != EJ and damping."""

import numpy as np
import pytest

from truths import beam_inertia_moment as truth
from wispsim.beam_modes import matrices, root_moment

T0 = 1.0
W0, W_DOT = np.array([0.10, -0.05, 0.07]), np.array([0.02, 0.03, -0.01])  # rad/s, rad/s^2
R, RHO = 1.5, 0.3644


def length(t):
    return 20.0 + 0.5 * t + 0.3 * t**2  # m: l_dot 1.1 m/s, l_ddot 0.6 m/s^2 at T0


def omega(t):
    return W0 + W_DOT * t


def omega_dot(t):
    return W_DOT


@pytest.mark.parametrize("modes", [2, 4, 6])
def test_root_moment_is_the_moment_of_the_inertia_loads_along_the_beam(modes):
    m = modes // 2
    rng = np.random.default_rng(modes)
    coef = rng.normal(size=(3, modes)) * np.array([[1e-3], [2e-3], [5e-3]])  # q, q', q'' at T0 (small: linear)

    def amplitudes(sign, plane):
        """X(tau) or Y(tau) (the model's coordinates x1, y1, x2, y2, ... of that plane)."""
        a, b, c = (sign * coef[k, plane::2] for k in range(3))
        return lambda tau: a + b * (tau - T0) + 0.5 * c * (tau - T0) ** 2

    beta = truth.cantilever_betas(m)
    assert np.allclose(beta, matrices(modes).beta, rtol=1e-12, atol=0)

    def truth_moment(sign):
        return np.array(truth.root_moment(beta, amplitudes(sign, 0), amplitudes(sign, 1), length, omega, omega_dot,
                                          R, RHO, T0))

    def model_moment(sign):
        ell, l_dot, l_ddot = np.array([length(T0)]), np.array([0.5 + 0.6 * T0]), np.array([0.6])
        q, qd, qdd = (sign * coef[k][None, :] for k in range(3))
        M1, M2 = root_moment(matrices(modes), omega(T0)[None, :], omega_dot(T0)[None, :], ell, l_dot, l_ddot, R, RHO,
                             q, qd, qdd)
        return np.array([M1[0], M2[0]])

    # the rigid part (no deflection), and the part linear in the deflection (odd in it: the truth's
    # second-order terms cancel)
    rigid = truth_moment(0.0)
    linear = 0.5 * (truth_moment(1.0) - truth_moment(-1.0))
    assert np.abs(rigid).min() > 1.0 and np.abs(linear).min() > 1e-3
    # measured, relative: rigid 5e-13; linear 6e-11 (2, 4 modes), 4e-9 (6 modes: the truth's
    # third-order terms and the time differences' truncation)
    assert np.abs(model_moment(0.0) - rigid).max() < 2e-12 * np.abs(rigid).max()
    linear_model = 0.5 * (model_moment(1.0) - model_moment(-1.0))
    assert np.abs(linear_model - linear).max() < 2e-8 * np.abs(linear).max()


@pytest.mark.parametrize("modes, zeta", [(2, 0.0), (4, 0.05), (6, 0.02)])
def test_the_modal_equations_make_the_generalized_forces_vanish(modes, zeta):
    """Eq. B5's q'' (``beam_modes.system``), with q and q' drawn at random and every term active,
    makes the generalized forces of the truth's Galerkin projection zero."""
    from wispsim.beam_modes import system

    m = modes // 2
    EI, EJ = 8.0e4, 6.0e4  # N m^2: EI != EJ
    rng = np.random.default_rng(10 + modes)
    q0, qd0 = rng.normal(size=modes) * 1e-3, rng.normal(size=modes) * 2e-3
    ell, l_dot, l_ddot = np.array([length(T0)]), np.array([0.5 + 0.6 * T0]), np.array([0.6])
    z = np.full(modes, zeta)
    K, D, f = system(matrices(modes), omega(T0)[None, :], omega_dot(T0)[None, :], ell, l_dot, l_ddot, R, EI, EJ,
                     RHO, z)
    beta = truth.cantilever_betas(m)

    def residual(sign):
        q, qd = sign * q0, sign * qd0
        qdd = f[0] - K[0] @ q - D[0] @ qd

        def amplitudes(plane):
            a, b, c = q[plane::2], qd[plane::2], qdd[plane::2]
            return lambda tau: a + b * (tau - T0) + 0.5 * c * (tau - T0) ** 2

        Fx, Fy = truth.generalized_forces(beta, amplitudes(0), amplitudes(1), length, omega, omega_dot, R, RHO, EI, EJ,
                                          (z[0::2], z[1::2]), T0)
        return np.concatenate([Fx, Fy]), np.abs(qdd).max()

    rigid, scale0 = residual(0.0)  # the forcing f alone
    (plus, scale), (minus, _) = residual(1.0), residual(-1.0)
    assert scale0 > 1e-3 and scale > 1e-3
    # the odd part is the equations' part linear in the deflection (the truth's second-order terms
    # cancel); measured, of the largest q'': 3.6e-13 (forcing alone), 4.7e-13 / 5.0e-12 / 2.9e-12
    # (linear part, 2 / 4 / 6 modes)
    assert np.abs(rigid).max() < 2e-12 * scale0, rigid
    assert np.abs(0.5 * (plus - minus)).max() < 2e-11 * scale, plus - minus
