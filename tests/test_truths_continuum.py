"""Self-checks of the independent continuum reference ``tests/truths/continuum.py``.

The reference is only useful if it is itself right, so it is checked here against closed forms
(cantilever beta*l roots, static deflections, linearly-varying-load deflection), against an
independent shooting solution of the rotating-beam ODE (no finite elements), against a
classic table value, and for FE/modal convergence.  Nothing here imports ``wispsim``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import continuum as cm
except ImportError:  # tests is a package
    from tests.truths import continuum as cm


# ---------------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------------
def test_beta_l_roots_are_roots():
    for k, bl in enumerate(cm.BETA_L):
        guess = (k + 0.5) * math.pi
        root = brentq(lambda x: math.cos(x) * math.cosh(x) + 1.0, guess - 0.5, guess + 0.5,
                      xtol=1e-14)
        assert bl == pytest.approx(root, rel=1e-9)


@pytest.mark.parametrize("EI,rho,length", [(1.0, 1.0, 1.0), (cm.wisp_EI(), cm.WISP_RHO, 150.0)])
def test_nonrotating_frequencies_match_beta_l(EI, rho, length):
    w = cm.cantilever_frequencies(EI, rho, length, 3, n_elements=40)
    bl = np.sqrt(w / math.sqrt(EI / (rho * length**4)))
    np.testing.assert_allclose(bl, [1.87510, 4.69409, 7.85476], rtol=1e-4)
    np.testing.assert_allclose(bl, cm.BETA_L, rtol=1e-6)


def test_fe_frequency_convergence_from_above():
    exact = np.array(cm.BETA_L) ** 2
    errs = []
    for ne in (4, 8, 16):
        w = cm.cantilever_frequencies(1.0, 1.0, 1.0, 3, n_elements=ne)
        assert np.all(w >= exact * (1 - 1e-12))       # consistent-mass FE is an upper bound
        errs.append(w - exact)
    errs = np.array(errs)
    # eigenvalue error of Hermite cubics is O(h^4): halving h cuts it by ~16
    assert np.all(errs[1] < errs[0] / 10)
    assert np.all(errs[2][:2] < errs[1][:2] / 10)


def test_static_closed_forms():
    EI, L, F = 2.5e4, 12.0, 3.0
    assert cm.static_tip_deflection(EI, L, F) == pytest.approx(F * L**3 / (3 * EI), rel=1e-15)
    assert cm.cantilever_deflection(EI, L, F, L) == pytest.approx(cm.static_tip_deflection(EI, L, F))
    assert cm.cantilever_deflection(EI, L, F, 0.0) == 0.0
    with pytest.raises(ValueError):
        cm.cantilever_deflection(EI, L, F, 1.1 * L)


def test_fe_static_tip_force_is_nodally_exact():
    EI, L, F, ne = 4.4e4, 150.0, 1.0, 7
    w = cm.fe_static_deflection(EI, L, F, n_elements=ne)
    a = np.linspace(0.0, L, ne + 1)
    exact = np.array([cm.cantilever_deflection(EI, L, F, ai) for ai in a])
    np.testing.assert_allclose(w, exact, rtol=1e-10, atol=1e-14)
    assert w[-1] == pytest.approx(cm.static_tip_deflection(EI, L, F), rel=1e-10)


# ---------------------------------------------------------------------------------------------
# rotating frequencies
# ---------------------------------------------------------------------------------------------
def _shooting_flap(omega_bar, guess, hub=0.0):
    """Independent continuum solution (no FE) of the nondimensional rotating-beam problem
        y'''' - (T y')' = lam^2 y,  T = omega_bar^2 [(hub+1)^2 - (hub+xi)^2]/2,
        y(0)=y'(0)=0, y''(1)=0, y'''(1) - T(1) y'(1) = 0,
    by shooting from the clamp; returns lam = w / sqrt(EI/(rho l^4))."""
    def tension(xi):
        return 0.5 * omega_bar**2 * ((hub + 1.0) ** 2 - (hub + xi) ** 2)

    def rhs(xi, u, lam):
        y, y1, y2, y3 = u
        return [y1, y2, y3, tension(xi) * y2 - omega_bar**2 * (hub + xi) * y1 + lam**2 * y]

    def det(lam):
        cols = []
        for init in ([0, 0, 1, 0], [0, 0, 0, 1]):
            s = solve_ivp(rhs, (0, 1), init, args=(lam,), rtol=1e-12, atol=1e-14, method="DOP853")
            y, y1, y2, y3 = s.y[:, -1]
            cols.append((y2, y3 - tension(1.0) * y1))
        return cols[0][0] * cols[1][1] - cols[1][0] * cols[0][1]

    return brentq(det, 0.97 * guess, 1.03 * guess, xtol=1e-13)


@pytest.mark.parametrize("omega_bar,hub", [(1.0, 0.0), (3.0, 0.0), (2.0, 0.5)])
def test_rotating_flap_matches_independent_shooting(omega_bar, hub):
    flap, _ = cm.rotating_frequencies(1.0, 1.0, 1.0, omega_bar, 2, hub_radius=hub, n_elements=60)
    for k in range(2):
        lam = _shooting_flap(omega_bar, flap[k], hub)
        assert flap[k] == pytest.approx(lam, rel=1e-7)


def test_rotating_flap_classic_table():
    # uniform rotating cantilever, zero hub, Omega_bar = 1: lam1 = 3.6816, lam2 = 22.1810
    # (Wright et al. 1982 / Hodges & Rutkowski 1981 tables)
    flap, _ = cm.rotating_frequencies(1.0, 1.0, 1.0, 1.0, 2)
    np.testing.assert_allclose(flap, [3.6816, 22.1810], atol=1.5e-4)


def test_rotating_dimensional_scaling():
    EI, rho, L = cm.wisp_EI(), cm.WISP_RHO, 150.0
    w0 = math.sqrt(EI / (rho * L**4))
    f_dim, l_dim = cm.rotating_frequencies(EI, rho, L, 1.3 * w0, 3)
    f_nd, l_nd = cm.rotating_frequencies(1.0, 1.0, 1.0, 1.3, 3)
    np.testing.assert_allclose(f_dim / w0, f_nd, rtol=1e-9)
    np.testing.assert_allclose(l_dim / w0, l_nd, rtol=1e-9)


@pytest.mark.parametrize("hub", [0.0, 0.4])
def test_lag_squared_is_flap_squared_minus_spin_squared(hub):
    for spin in (0.3, 1.0, 2.5):
        flap, lag = cm.rotating_frequencies(1.0, 1.0, 1.0, spin, 4, hub_radius=hub)
        # exact in exact arithmetic (same eigenvectors); roundoff of the ill-conditioned FE
        # pencil is ~1e-9 relative
        np.testing.assert_allclose(lag**2, flap**2 - spin**2, rtol=1e-7)


def test_zero_spin_limit_and_monotone_stiffening():
    w0 = cm.cantilever_frequencies(1.0, 1.0, 1.0, 3, n_elements=60)
    flap0, lag0 = cm.rotating_frequencies(1.0, 1.0, 1.0, 0.0, 3)
    np.testing.assert_allclose(flap0, w0, rtol=1e-12)
    np.testing.assert_allclose(lag0, w0, rtol=1e-12)
    flap_s, lag_s = cm.rotating_frequencies(1.0, 1.0, 1.0, 1e-4, 3)
    np.testing.assert_allclose(flap_s, w0, rtol=1e-8)
    for hub in (0.0, 0.5):
        prev_f, prev_l = cm.rotating_frequencies(1.0, 1.0, 1.0, 0.0, 3, hub_radius=hub)
        for spin in np.linspace(0.25, 6.0, 12):
            f, l = cm.rotating_frequencies(1.0, 1.0, 1.0, spin, 3, hub_radius=hub)
            assert np.all(f > prev_f) and np.all(l > prev_l)
            prev_f, prev_l = f, l
    # Southwell coefficient of mode 1 (zero hub) ~ 1.193
    f, _ = cm.rotating_frequencies(1.0, 1.0, 1.0, 0.05, 1)
    assert (f[0] ** 2 - w0[0] ** 2) / 0.05**2 == pytest.approx(1.193, abs=2e-3)


# ---------------------------------------------------------------------------------------------
# spin-up response
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("hub", [0.0, 0.5])
def test_quasistatic_euler_load_sign_and_size(hub):
    """Constant Omega' = alpha (tiny, so Omega^2 terms vanish), heavy damping -> static beam
    under the load q(z) = rho alpha (hub + z) along +b2:
        tip = rho alpha [hub l^4/8 + 11 l^4/120]/EI,  M_root = rho alpha [hub l^2/2 + l^3/3]."""
    alpha = 1e-6
    t = np.linspace(0.0, 30.0, 7)
    # atol for states of ~1e-7 m: the equilibrium moment is built from the accelerations, and the
    # default 1e-12 left integration noise of 1.7e-4 in it on one machine (2e-10 with 1e-15)
    r = cm.spinup_response(1.0, 1.0, 1.0, lambda s: alpha * s, lambda s: alpha, t,
                           zeta=0.6, hub_radius=hub, n_elements=20, n_modes=8, atol=1e-15)
    tip = alpha * (hub / 8.0 + 11.0 / 120.0)
    moment = alpha * (hub / 2.0 + 1.0 / 3.0)
    assert r["tip_y"][-1] > 0
    assert r["tip_y"][-1] == pytest.approx(tip, rel=2e-6)  # measured -8.0e-8 (hub 0), -6.6e-7 (hub 0.5)
    assert r["root_moment_equilibrium"][-1] == pytest.approx(moment, rel=1e-9)  # measured 3.5e-10, 2.4e-10
    assert r["root_moment"][-1] == pytest.approx(moment, rel=2e-3)  # EI y''(0), O(h^2): measured 8.4e-5, 9.2e-4


def test_moment_identity_and_modal_convergence_dynamic():
    """Fast spin-up of a unit beam with hub: equilibrium moment = elastic + damping moment,
    and the result is converged in modes and elements."""
    def om(t):
        return 2.0 * (1 - math.cos(math.pi * t / 4)) / 2 if t < 4 else 2.0

    def omd(t):
        return 2.0 * math.pi / 8 * math.sin(math.pi * t / 4) if t < 4 else 0.0

    t = np.linspace(0.0, 10.0, 201)
    kw = dict(zeta=0.05, hub_radius=0.3, breakpoints=(4.0,))
    a = cm.spinup_response(1.0, 1.0, 1.0, om, omd, t, n_elements=40, n_modes=12, **kw)
    b = cm.spinup_response(1.0, 1.0, 1.0, om, omd, t, n_elements=20, n_modes=None,
                           method="Radau", **kw)
    scale = np.max(np.abs(a["root_moment_equilibrium"]))
    np.testing.assert_allclose(a["root_moment"] + a["root_moment_damping"],
                               a["root_moment_equilibrium"], atol=2e-3 * scale)
    np.testing.assert_allclose(a["tip_y"], b["tip_y"], atol=1e-5 * np.max(np.abs(a["tip_y"])))
    np.testing.assert_allclose(a["root_moment_equilibrium"], b["root_moment_equilibrium"],
                               atol=1e-3 * scale)


def test_fig4_case_runs_fast_and_is_converged():
    t0 = time.perf_counter()
    r = cm.fig4_reference(n_elements=40, n_modes=12, dt=2.0)
    elapsed = time.perf_counter() - t0
    assert elapsed < 20.0
    r6 = cm.fig4_reference(n_elements=20, n_modes=6, dt=2.0)
    np.testing.assert_allclose(r["tip_y"], r6["tip_y"], atol=1e-5)
    i = int(np.argmax(r["tip_y"]))
    assert 0.85 < r["tip_y"][i] < 0.95 and 120.0 <= r["t"][i] <= 160.0   # lags behind, +b2
    # spin profile of Eq. 33 is continuous at 300 s
    assert cm.wisp_spin(300.0) == pytest.approx(0.0021815, rel=1e-4)
    assert cm.wisp_spin_dot(300.0) == pytest.approx(0.0, abs=1e-18)
