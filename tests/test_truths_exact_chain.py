"""Self-checks of the independent physical-coordinate chain (tests/truths/exact_chain.py)
against facts that do not come from the module itself: cantilever closed forms, cantilever
frequencies, an inertial-frame finite-difference of particle positions, the Jacobi integral,
Euler's law for the outer chain, the Coriolis sign."""

from __future__ import annotations

import math

import numpy as np
import pytest

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import exact_chain as ec
except ImportError:  # tests is a package
    from tests.truths import exact_chain as ec

ChainParams, Inputs = ec.ChainParams, ec.Inputs

RHO, EI, EJ = 0.3644, 500.0, 800.0
BETA = (1.87510407, 4.69409113)


# ---------------------------------------------------------------- moduli and statics
def test_moduli_small_n_and_printed_formula():
    L = 2.0
    assert np.allclose(ec.spring_moduli(1, L, EI), [3 * EI / (8 * L)])
    assert np.allclose(ec.spring_moduli(2, L, EI), [EI / L, EI / (2 * L)])
    k = ec.spring_moduli(6, L, EI)
    assert np.allclose(k[:4], EI / L)
    assert math.isclose(k[4], 6 * 5 * EI / (10 * L)) and math.isclose(k[5], 18 * EI / (2 * 19 * L))


@pytest.mark.parametrize("n", [3, 5, 10])
def test_static_tip_and_p2_match_cantilever(n):
    L, F = 1.7, 3.0
    x = ec.static_deflection(n, L, EI, F)
    ell = (n + 1) * L
    a = ell - L
    assert x[0] == pytest.approx(F * ell**3 / (3 * EI), rel=1e-12)
    assert x[1] == pytest.approx(F * a * a * (3 * ell - a) / (6 * EI), rel=1e-12)


@pytest.mark.parametrize("n", [1, 2])
def test_static_tip_small_n(n):
    L, F = 1.7, 3.0
    x = ec.static_deflection(n, L, EI, F)
    assert x[0] == pytest.approx(F * ((n + 1) * L) ** 3 / (3 * EI), rel=1e-12)


def test_exact_model_small_deflection_limit_is_the_paper_stiffness():
    """Linearising the exact nonlinear EOM at omega = 0 gives M0^-1 K with K = C^T diag(KX) C."""
    ch = ChainParams(5, 1.3, RHO, EI, EJ)
    Ju, Jv, a0 = ec.linearize(ch, 0.0, Inputs.constant([0, 0, 0], 0.4))
    K = ec.stiffness_matrix(ch)
    assert np.max(np.abs(-ch.mass_matrix0 @ Ju - K)) < 1e-9 * np.max(np.abs(K))
    assert np.max(np.abs(Jv)) == 0 and np.max(np.abs(a0)) == 0


def test_linearisation_step_size_independent():
    ch = ChainParams(4, 2.0, RHO, EI, EJ, r=0.5)
    Os = ch.omega_ref
    p = (np.array([0.3, -0.2, 0.25]) * Os, np.array([0.1, 0.05, -0.2]) * Os**2, 1.1, 0.3 * Os, -0.1 * Os**2)
    A = ec._linearize_p(ch, p, 1e-6)
    B = ec._linearize_p(ch, p, 3e-6)
    for a, b in zip(A, B):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(a))


# ---------------------------------------------------------------- frequencies
def test_frequencies_approach_cantilever():
    ell = 20.0
    errs = []
    for n in (10, 20, 40, 80):
        ch = ChainParams(n, ell / (n + 1), RHO, EI, EI)
        Ox, _, Oy, _ = ec.chain_frequencies(ch)
        assert np.allclose(Ox, Oy)
        bl = np.sqrt(Ox[:2] / math.sqrt(EI / (RHO * ell**4)))
        errs.append(np.abs(bl / BETA - 1))
    errs = np.array(errs)
    assert np.all(np.diff(errs[:, 0]) < 0) and np.all(np.diff(errs[1:, 1]) < 0)
    assert errs[-1, 0] < 1e-4 and errs[-1, 1] < 5e-4


# ---------------------------------------------------------------- kinematics vs inertial frame
def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _drot(axis, a):
    c, s = np.cos(a), np.sin(a)
    if axis == 0:
        return np.array([[0, 0, 0], [0, -s, -c], [0, c, -s]])
    if axis == 1:
        return np.array([[-s, 0, c], [0, 0, 0], [-c, 0, -s]])
    return np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0]])


def _angles(t):
    return (0.4 * np.sin(0.7 * t) + 0.2 * t, 0.3 * np.cos(0.5 * t), 0.25 * np.sin(1.1 * t + 0.3))


def _angle_rates(t):
    return (0.28 * np.cos(0.7 * t) + 0.2, -0.15 * np.sin(0.5 * t), 0.275 * np.cos(1.1 * t + 0.3))


def _R(t):
    a, b, c = _angles(t)
    return _rot(2, a) @ _rot(1, b) @ _rot(0, c)


def _omega_B(t):
    """omega in B from R^T Rdot (R maps B components to N components)."""
    a, b, c = _angles(t)
    ad, bd, cd = _angle_rates(t)
    Rd = (_drot(2, a) * ad) @ _rot(1, b) @ _rot(0, c) + _rot(2, a) @ (_drot(1, b) * bd) @ _rot(0, c) \
        + _rot(2, a) @ _rot(1, b) @ (_drot(0, c) * cd)
    S = _R(t).T @ Rd
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _fd2(f, t, h):
    """8th-order central second derivative."""
    c = [-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560]
    return sum(ci * f(t + (i - 4) * h) for i, ci in enumerate(c)) / h**2


def _fd1(f, t, h):
    c = [1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280]
    return sum(ci * f(t + (i - 4) * h) for i, ci in enumerate(c)) / h


def test_particle_accelerations_match_inertial_finite_differences():
    """a_k from the transport theorem == second time derivative of R(t) r_k in N, mapped to B."""
    n, L = 3, 1.0
    ch = ChainParams(n, L, RHO, EI, EJ)
    amp = np.array([0.3, 0.2, 0.1, -0.25, 0.15, 0.05])
    fr = np.array([0.9, 1.3, 0.7, 1.1, 0.6, 1.7])

    def u(t):
        return amp * np.sin(fr * t + 0.2)

    def ud(t):
        return amp * fr * np.cos(fr * t + 0.2)

    def udd(t):
        return -amp * fr**2 * np.sin(fr * t + 0.2)

    def d(t):
        return 2.0 + 0.3 * np.sin(0.4 * t)

    def dd(t):
        return 0.12 * np.cos(0.4 * t)

    def ddd(t):
        return -0.048 * np.sin(0.4 * t)

    def pos_N(t):
        r, _, _, _ = ec._kinematics(ch, u(t)[None], ud(t)[None], np.array([d(t)]), np.array([dd(t)]))
        return r[0] @ _R(t).T  # rows: R r_k

    h = 0.02
    for t in (0.3, 1.7, 4.0):
        wd = _fd1(_omega_B, t, 1e-3)
        _, a = ec._particle_accelerations(ch, u(t)[None], ud(t)[None], udd(t)[None], _omega_B(t)[None],
                                          wd[None], np.array([d(t)]), np.array([dd(t)]), np.array([ddd(t)]))
        a_ref = _fd2(pos_N, t, h) @ _R(t)  # rows: R^T a_N
        assert np.max(np.abs(a[0] - a_ref)) < 1e-8 * np.max(np.abs(a_ref))


# ---------------------------------------------------------------- Jacobi integral (exact, nonlinear)
def test_jacobi_integral_conserved_exact_chain():
    n, L = 3, 2.0
    ch = ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = np.array([0.35, -0.25, 0.3]) * Os
    d = 0.7
    inp = Inputs.constant(omega, d)
    u0 = np.array([0.5, 0.25, 0.08, -0.3, -0.15, -0.05]) * L  # tip rotation ~ 0.3 rad: nonlinear
    ud0 = np.array([0.1, -0.05, 0.02, 0.2, 0.0, -0.03]) * L * Os
    T = 2 * math.pi / Os
    t = np.linspace(0.0, 1.0 * T, 21)
    U, Ud = ec.simulate_nonlinear(ch, inp, u0, ud0, t, rtol=1e-11, atol=1e-14)
    H = ec.jacobi_integral(ch, U, Ud, omega, d)
    kin = 0.5 * np.sum(np.concatenate([ch.m, ch.m]) * Ud**2, axis=1)
    scale = np.max(kin)
    assert np.max(np.abs(H - H[0])) < 1e-9 * scale
    assert np.ptp(kin) > 0.3 * scale  # the motion really exchanges energy
    # the motion is genuinely nonlinear: the linear response from the same state differs
    N = 2 * n
    Ju, Jv, a0 = ec.linearize(ch, 0.0, inp)
    from scipy.integrate import solve_ivp
    lin = solve_ivp(lambda tt, y: np.concatenate([y[N:], a0 + Ju @ y[:N] + Jv @ y[N:]]), (0, t[-1]),
                    np.concatenate([u0, ud0]), t_eval=t, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(lin.y[0] - U[:, 0])) > 1e-3 * L


def test_energy_conserved_without_rotation():
    """At omega = 0 the Jacobi integral is the mechanical energy."""
    ch = ChainParams(2, 3.0, RHO, EI, EJ)
    inp = Inputs.constant([0, 0, 0], 0.2)
    u0 = np.array([0.4, 0.1, -0.3, -0.1]) * 3.0
    t = np.linspace(0, 2 * math.pi / ec.chain_frequencies(ch)[0][0], 11)
    U, Ud = ec.simulate_nonlinear(ch, inp, u0, np.zeros(4), t, rtol=1e-11, atol=1e-14)
    H = ec.jacobi_integral(ch, U, Ud, [0, 0, 0], 0.2)
    assert np.max(np.abs(H - H[0])) < 1e-9 * abs(H[0])


# ---------------------------------------------------------------- Euler's law for the outer chain
def _spin_inputs(d0, Os):
    w = lambda t: Os * np.array([0.2 + 0.05 * np.sin(0.3 * Os * t), -0.1 * np.cos(0.2 * Os * t), 0.15 + 0.03 * t * Os / 10])
    wd = lambda t: Os * np.array([0.015 * Os * np.cos(0.3 * Os * t), 0.02 * Os * np.sin(0.2 * Os * t), 0.003 * Os])
    return Inputs(w, wd, lambda t: d0, lambda t: 0.0, lambda t: 0.0)


def test_eq52_moment_about_p_n_plus_1_equals_root_spring_torque():
    """Moment of the inertia forces of P_1..P_n about P_{n+1} (r = d) is the torque of joint n:
    M1 = KY_n y_n / L, M2 = -KX_n x_n / L (linear). Checks EOM, linearisation and Eq. 52 together."""
    n, L, d = 4, 2.0, 1.3
    ch = ChainParams(n, L, RHO, EI, EJ, r=d)
    Os = ec.chain_frequencies(ch)[0][0]
    inp = _spin_inputs(d, Os)
    t = np.linspace(0, 6 * 2 * math.pi / Os, 40)
    sol = ec.simulate_linear(n, L, RHO, EI, EJ, inp, t, r=d, d_range=(d, d))  # no damping: modal
    # damping forces are not joint torques, they would add their own moment
    M1, M2 = ec.root_moment_of(sol, inp)
    KX, KY = ch.KX[-1], ch.KY[-1]
    m1 = KY * sol.y[:, -1] / L
    m2 = -KX * sol.x[:, -1] / L
    assert np.max(np.abs(m1)) > 0 and np.max(np.abs(m2)) > 0
    assert np.max(np.abs(M1 - m1)) < 1e-7 * np.max(np.abs(m1))
    assert np.max(np.abs(M2 - m2)) < 1e-7 * np.max(np.abs(m2))


def test_basis_identification_matches_direct_linearisation_in_time():
    n, L = 3, 2.0
    ch = ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    base = _spin_inputs(0.9, Os)
    inp = Inputs(base.omega, base.omega_dot, lambda t: 0.9 + 0.05 * L * Os * t, lambda t: 0.05 * L * Os,
                 lambda t: 0.0)
    t = np.linspace(0, 0.6 * 2 * math.pi / Os, 5)
    a = ec.simulate_linear(n, L, RHO, EI, EJ, inp, t, method="basis")
    b = ec.simulate_linear(n, L, RHO, EI, EJ, inp, t, method="direct")
    assert np.max(np.abs(a.u - b.u)) < 1e-8 * np.max(np.abs(b.u))


# ---------------------------------------------------------------- Coriolis sign
def test_coriolis_sign_extrusion_gives_positive_y():
    n, L = 4, 2.0
    ch = ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    w1 = 0.2 * Os
    v = 0.01 * L * Os
    inp = Inputs.constant([w1, 0.0, 0.0], 0.5, d_dot=v)
    t = np.linspace(0, 10 * 2 * math.pi / Os, 101)
    sol = ec.simulate_linear(n, L, RHO, EI, EJ, inp, t, zeta=0.3)
    y1, x1 = sol.y[:, 0], sol.x[:, 0]
    assert np.all(y1[1:] > 0)
    assert np.max(np.abs(x1)) <= 1e-9 * np.max(y1)  # finite-difference noise only
    # the load is the Coriolis acceleration 2 w1 v along +b2 on every particle ...
    Ju, _, a0 = ec.linearize(ch, t[-1], inp)
    assert np.allclose(a0[n:], 2 * w1 * v, rtol=1e-12, atol=0) and np.all(a0[:n] == 0)
    # ... and the damped response settles on the static deflection under it
    u_static = -np.linalg.solve(Ju, a0)
    assert y1[-1] == pytest.approx(u_static[n], rel=2e-2)
    # and retraction flips it
    inp_r = Inputs.constant([w1, 0.0, 0.0], 1.5, d_dot=-v)
    sol_r = ec.simulate_linear(n, L, RHO, EI, EJ, inp_r, t, zeta=0.3)
    assert np.all(sol_r.y[1:, 0] < 0)
