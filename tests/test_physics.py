"""The model against independent truths: closed forms, a continuum FE model
(tests/truths/continuum.py), conservation laws and the paper's qualitative findings."""

import math
import re

import numpy as np
import pytest

import wispsim
from wispsim.chain import particle_masses, spring_moduli, stiffness_matrix
from wispsim.modal import build_tables, plane_modes, reprojection
from wispsim import spinning_frequencies
from truths import continuum
from truths import exact_chain as ec

RHO, EI = 0.3644, continuum.wisp_EI()
BETA_L = np.array([1.87510407, 4.69409113, 7.85475744])


# --- 2. static and modal checks -------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 4, 5, 10, 29])
def test_springs_match_cantilever_tip_and_p2_exactly(n):
    L, F = 2.0, 3.0
    x = np.linalg.solve(stiffness_matrix(n, EI, L), np.eye(n)[0] * F)
    ell = (n + 1) * L
    # exact up to round-off (the stiffness' condition number grows like n^4)
    assert x[0] == pytest.approx(continuum.static_tip_deflection(EI, ell, F), rel=1e-10)
    assert x[1] == pytest.approx(continuum.cantilever_deflection(EI, ell, F, ell - L), rel=1e-10)


@pytest.mark.parametrize("n", [1, 3, 8])
def test_particle_masses_are_the_beam_mass(n):
    """m_1..m_{n+2} (Eqs. 1-2): rho L / 2 at both ends, rho L between, total rho (n + 1) L."""
    m = particle_masses(n, RHO, 2.0)
    assert m.shape == (n + 2,)
    assert m[0] == m[-1] == pytest.approx(RHO) and np.allclose(m[1:-1], 2 * RHO)
    assert m.sum() == pytest.approx(RHO * (n + 1) * 2.0, rel=1e-14)


@pytest.mark.parametrize("n", [1, 2])
def test_short_chains_match_cantilever_tip(n):
    L, F = 2.0, 3.0
    x = np.linalg.solve(stiffness_matrix(n, EI, L), np.eye(n)[0] * F)
    assert x[0] == pytest.approx(continuum.static_tip_deflection(EI, (n + 1) * L, F), rel=1e-12)
    assert np.all(spring_moduli(n, EI, L) > 0)


def test_chain_frequencies_converge_to_cantilever():
    ell = 150.0
    exact = BETA_L**2 * math.sqrt(EI / (RHO * ell**4))
    errors = []
    for L in (15.0, 5.0, 1.0, 0.5):
        n = int(round(ell / L)) - 1
        lam, _ = plane_modes(n, RHO, EI, L, 3)
        errors.append(np.abs(np.sqrt(lam) / exact - 1))
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0), errors  # each mode converges monotonically
    assert errors[-1].max() < 3e-4  # measured 9.3e-5 (mode 3, L = 0.5 m)


def test_modes_mass_normalised_and_signed():
    tb = build_tables(RHO, EI, 2 * EI, 5.0, 6, 12)
    for n in (3, 7, 12):
        A, B = tb.A[n - 1, :n], tb.B[n - 1, :n]
        m = np.full(n, RHO * 5.0)
        m[0] /= 2
        gram = A.T @ (m[:, None] * A) + B.T @ (m[:, None] * B)
        assert np.allclose(gram, np.eye(6), atol=1e-12)
        assert np.all(A[0, 0::2] > 0) and np.all(B[0, 1::2] > 0)
        assert np.allclose(tb.omega[n - 1, 1::2], math.sqrt(2) * tb.omega[n - 1, 0::2])  # EJ = 2 EI


# --- 3. centrifugal stiffening ----------------------------------------------------------------
def test_spinning_frequencies_match_rotating_continuum():
    ell, L = 50.0, 0.5
    scale = math.sqrt(EI / (RHO * ell**4))
    spin = 2.0 * scale  # nondimensional spin 2: strong stiffening
    sc = wispsim.Scenario.from_dict({
        "chain": {"link_length_m": L, "modes": 4},
        "spin": {"kind": "constant", "omega_rad_s": [spin, 0.0, 0.0]},
        "deployment": {"operation": "fixed", "initial_length_m": ell, "hold_s": 10.0}})
    chain = spinning_frequencies(sc, ell)["spinning"][:4]
    flap, lag = continuum.rotating_frequencies(EI, RHO, ell, spin, 2, n_elements=60)
    expected = np.sort(np.concatenate([flap, lag]))
    assert np.allclose(chain, expected, rtol=1e-3), (chain, expected)  # measured 3.6e-4 (lag/flap 2)
    nonrot = continuum.cantilever_frequencies(EI, RHO, ell, 2)
    assert flap[0] > 1.1 * nonrot[0]  # the check is not trivial: stiffening is large here
    assert np.allclose(lag**2, flap**2 - spin**2, rtol=1e-8)



def _chain_eigenvalues(n, L, EJ, w, wd, d):
    """Eigenvalues of the exact chain linearised about the straight configuration (the truth's J_u,
    J_udot) under the spin w, its rate wd and the offset d, held."""
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    inputs = ec.Inputs(lambda t: w, lambda t: wd, lambda t: d, lambda t: 0.0, lambda t: 0.0)
    Ju, Jv, _ = ec.linearize(ch, 0.0, inputs)
    return np.linalg.eigvals(np.block([[np.zeros((2 * n, 2 * n)), np.eye(2 * n)], [Ju, Jv]]))


def _table_scenario(L, EJ, w0, wd, r):
    """A fixed chain under a spin table of rows on one line (PCHIP reproduces it: omega(0) = w0,
    omega_dot(0) = wd)."""
    t = [0.0, 10.0, 20.0]
    return wispsim.Scenario.from_dict({
        "boom": {"EI_Nm2": EI, "EJ_Nm2": EJ, "mass_per_length_kg_m": RHO},
        "chain": {"link_length_m": L, "modes": 2, "exit_offset_m": r},
        "spin": {"kind": "table", "table_t_s": t, "table_omega_rad_s": [[float(v) for v in w0 + ti * wd] for ti in t]},
        "deployment": {"operation": "fixed", "initial_length_m": 4 * L, "hold_s": 20.0}})


def test_chain_modes_at_a_length_are_the_exact_chains_linearised_at_t0():
    """The chain's frequencies at a given outside length: the stage of that length, the non-rotating
    frequencies of both planes (the truth's chain), the spinning ones from the truth's linearisation
    under omega and omega_dot at t = 0 of a spin table that changes (all three components), and a
    mode driven unstable by a spin about the boom between the planes' frequencies reported as 0."""
    L, EJ, r = 40.0, 2 * EI, 0.3
    Os = ec.chain_frequencies(ec.ChainParams(3, L, RHO, EI, EJ))[0][0]
    w0, wd = np.array([0.3, -0.2, 0.4]) * Os, np.array([0.2, 0.3, 0.5]) * Os / 100
    sc = _table_scenario(L, EJ, w0, wd, r)
    for n, length in ((1, 1.5 * L), (3, 3.4 * L)):
        f = spinning_frequencies(sc, length)
        Ox, _, Oy, _ = ec.chain_frequencies(ec.ChainParams(n, L, RHO, EI, EJ))
        lam = _chain_eigenvalues(n, L, EJ, w0, wd, r + length - n * L)
        assert f["n"] == n
        assert np.allclose(f["nonrotating"], np.sort(np.concatenate([Ox, Oy])), rtol=1e-13, atol=0)  # 4e-14
        # measured 1.5e-10 (the truth's central differences); omega at 1 s instead of 0 moves them 5e-4
        assert np.allclose(f["spinning"], np.sort(np.abs(lam.imag[lam.imag > 0])), rtol=5e-10, atol=0)
    EJ = 4 * EI
    Ox = ec.chain_frequencies(ec.ChainParams(3, L, RHO, EI, EJ))[0]
    w = np.array([0.0, 0.0, 1.5 * Ox[0]])
    lam = _chain_eigenvalues(3, L, EJ, w, np.zeros(3), r + L)
    stable = np.sort(lam.imag[lam.imag > 1e-9])
    assert len(stable) == 5  # one pair of real eigenvalues: the check is not trivial
    f = spinning_frequencies(_table_scenario(L, EJ, w, np.zeros(3), r), 4 * L)
    assert f["spinning"][0] == 0 and np.allclose(f["spinning"][1:], stable, rtol=2e-10, atol=0)  # 7e-11


def test_chain_modes_are_asked_for_at_lengths_from_one_link_to_2000_m():
    L = 500.0
    sc = _table_scenario(L, EI, np.array([0.01, 0.0, 0.0]), np.zeros(3), 0.0)
    assert spinning_frequencies(sc, L)["n"] == 1 and spinning_frequencies(sc, 2000.0)["n"] == 3
    for length in (450.0, 2000.5, math.nan):
        with pytest.raises(ValueError, match="^" + re.escape(f"--length: value {length!r} m is out of range "
                                                             "(allowed 500 m <= length <= 2000 m)") + "$"):
            spinning_frequencies(sc, length)


def test_chain_modes_of_a_2000_m_boom_analyse_the_frozen_chain_alone(monkeypatch):
    """At 2000 m with 5 m links (n = 399) every stage's tables with all 2n modes would take ~18 GB:
    only the chain of n links is analysed. Its frequencies are still the cantilever's (closed form:
    beta_k^2 sqrt(EI / (rho l^4)) at the chain's length (n + 1) L, within the chain's O(L/l)
    discretisation) and, spun about b1, the rotating continuum's."""
    analysed = []
    clean = wispsim.modal.plane_modes

    def recorded(n, *args):
        analysed.append(n)
        return clean(n, *args)

    monkeypatch.setattr(wispsim.modal, "plane_modes", recorded)
    ell = 2000.0
    spin = 2.0 * math.sqrt(EI / (RHO * ell**4))
    sc = wispsim.Scenario.from_dict({
        "boom": {"EI_Nm2": EI, "EJ_Nm2": EI, "mass_per_length_kg_m": RHO},
        "chain": {"link_length_m": 5.0, "modes": 4},
        "spin": {"kind": "constant", "omega_rad_s": [spin, 0.0, 0.0]},
        "deployment": {"operation": "fixed", "initial_length_m": 150.0, "hold_s": 10.0}})
    f = spinning_frequencies(sc, ell)
    assert f["n"] == 399 and analysed == [399]
    exact = BETA_L**2 * math.sqrt(EI / (RHO * ell**4))
    np.testing.assert_allclose(f["nonrotating"][0:6:2], exact, rtol=2e-3)
    flap, lag = continuum.rotating_frequencies(EI, RHO, ell, spin, 2, n_elements=60)
    np.testing.assert_allclose(f["spinning"][:4], np.sort(np.concatenate([flap, lag])), rtol=3e-3)


def test_tables_from_a_later_stage_hold_the_same_rows():
    full, later = build_tables(RHO, EI, 2 * EI, 5.0, 4, 9), build_tables(RHO, EI, 2 * EI, 5.0, 4, 9, first=6)
    assert later.first == 6 and later.omega.shape == (4, 4)
    for name in ("omega", "A", "B", "R", "S", "T", "U", "E", "E_h", "A_sum", "B_h", "mass_h2"):
        np.testing.assert_array_equal(getattr(later, name), getattr(full, name)[5:], err_msg=name)
    np.testing.assert_array_equal(later.up, full.up[5:])
    np.testing.assert_array_equal(later.down[1:], full.down[6:])
    assert not later.down[0].any() and full.down[5].any()  # the stage below 6 is not in the tables
    np.testing.assert_array_equal(later.phi(7), full.phi(7))


# --- 4. Fig. 4 against the continuum theory ----------------------------------------------------
@pytest.fixture(scope="module")
def fig4_continuum():
    return continuum.fig4_reference()


def _fig4_errors(L, ref):
    sc = wispsim.preset("fig4").with_overrides({"chain.link_length_m": L})
    r = wispsim.simulate(sc)
    y_ref = np.interp(r.t, ref["t"], ref["tip_y"])
    peak = np.abs(y_ref).max()
    return abs(np.abs(r.tip_y).max() - peak) / peak, np.sqrt(np.mean((r.tip_y - y_ref) ** 2)) / peak, r


def test_fig4_agrees_with_continuum_and_improves_with_smaller_links(fig4_continuum):
    """Measured: L = 5 m peak 1.03e-3, rms 4.4e-4; L = 1 m peak 1.03e-4, rms 5.3e-5 (of the peak).
    Halving the damping moves the L = 5 m peak by 4.4e-3, the rms by 1.8e-2: both fail."""
    peak5, rms5, r5 = _fig4_errors(5.0, fig4_continuum)
    peak1, rms1, _ = _fig4_errors(1.0, fig4_continuum)
    assert peak5 < 3e-3 and rms5 < 1.3e-3, (peak5, rms5)
    assert peak1 < 3e-4 and rms1 < 1.5e-4, (peak1, rms1)


# --- 5. the paper's findings ------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_runs():
    return {name: wispsim.simulate(wispsim.preset(name)) for name in ("fig1", "fig2", "fig4", "fig5", "fig6")}


def test_spin_normal_to_boom_gives_no_x_deflection(paper_runs):
    """omega along b1 loads only the b2 plane (Coriolis -2 w1 d' and Euler w1' Z along b2)."""
    for name in ("fig1", "fig2", "fig4"):
        peak_y = np.abs(paper_runs[name].tip_y).max()
        assert peak_y > 0.1
        assert np.abs(paper_runs[name].tip_x).max() < 1e-15 * peak_y  # measured 4e-17: re-projection round-off


def test_coriolis_direction():
    """+2 m w1 d' b2 per particle: y1 > 0 while extruding, < 0 while retracting (w1 > 0)."""
    ext = wispsim.simulate(wispsim.preset("fig1"))
    ret = wispsim.simulate(wispsim.preset("fig2"))
    early = ext.t < 200
    assert np.all(ext.tip_y[early][1:] > 0)
    assert np.all(ret.tip_y[(ret.t > 0) & (ret.t < 200)] < 0)


def test_deflection_scales_with_spin_rate():
    base = wispsim.preset("fig1")
    peaks = []
    for scale in (0.25, 0.5, 1.0):
        w = [scale * c for c in base.spin["omega_rad_s"]]
        peaks.append(np.abs(wispsim.simulate(base.with_overrides({"spin.omega_rad_s": w})).tip_y).max())
    ratios = np.array(peaks) / np.array([0.25, 0.5, 1.0])
    # linear in spin but for centrifugal stiffening (~w^2): measured 1.1 % at the full rate
    assert np.allclose(ratios / ratios[0], 1.0, atol=0.02), ratios


def test_deflection_scales_with_extrusion_speed():
    base = wispsim.preset("fig1").with_overrides({"deployment.profile": "smooth", "deployment.duration_s": 2000.0})
    slow = np.abs(wispsim.simulate(base).tip_y).max()
    fast = np.abs(wispsim.simulate(base.with_overrides({"deployment.duration_s": 1000.0})).tip_y).max()
    assert fast / slow == pytest.approx(2.0, rel=0.02)  # Coriolis load ~ speed: measured 1.989


def test_steady_spin_start_is_the_chains_equilibrium():
    """initial_state = steady_spin under a constant spin: the chain starts deflected and stays there."""
    w = [math.radians(1.0), math.radians(0.3), math.radians(0.2)]  # omega1 omega3 loads across the boom
    r = wispsim.simulate({"initial_state": "steady_spin", "spin": {"kind": "constant", "omega_rad_s": w},
                          "deployment": {"operation": "fixed", "initial_length_m": 20.0, "hold_s": 100.0}})
    peak = np.hypot(r.tip_x, r.tip_y).max()
    assert peak > 1e-4
    assert np.ptp(r.tip_x) < 1e-9 * peak and np.ptp(r.tip_y) < 1e-9 * peak



def test_steady_spin_start_is_the_equilibrium_under_the_spin_at_t0(monkeypatch):
    """Under a spin table that changes from t = 0 on, the chain (all 2n modes) starts at the exact
    chain's linearised static equilibrium under omega(0) (the truth's J_u u + a0 = 0, the spin held);
    a chain with no unique equilibrium (its K made singular: no valid input makes it exactly so) is
    refused with the reason and the way out."""
    from wispsim.inputs import ScenarioInputs
    from wispsim.integrate import SimulationError
    from wispsim.models import chain as chain_model
    from wispsim.models.chain import Prepared

    n, L, EJ, r = 3, 40.0, 2 * EI, 0.3
    w0, wd = np.array([0.02, -0.01, 0.015]), np.array([0.002, 0.001, -0.003])
    raw = _table_scenario(L, EJ, w0, wd, r).to_dict()
    raw["chain"]["modes"] = 2 * n
    raw["initial_state"] = "steady_spin"
    raw["output"] = {"dt_s": 1.0}
    res = wispsim.simulate(raw)
    Ju, _, a0 = ec.linearize(ec.ChainParams(n, L, RHO, EI, EJ), 0.0, ec.Inputs.constant(w0, r + L))
    u = np.linalg.solve(Ju, -a0)
    got = np.concatenate([res.x_particles[0, :n], res.y_particles[0, :n]])
    # measured 1.6e-10 (the truth's central differences); omega at 1 s instead of 0 moves it 0.22
    assert np.max(np.abs(got - u)) < 5e-10 * np.max(np.abs(u)), np.max(np.abs(got - u)) / np.max(np.abs(u))
    prep = Prepared(ScenarioInputs(wispsim.Scenario(raw)))
    clean = chain_model.system_matrices

    def singular(*args):
        Kt, G, f = clean(*args)
        return 0 * Kt, G, f

    monkeypatch.setattr(chain_model, "system_matrices", singular)
    with pytest.raises(SimulationError, match=r"^no steady-spin equilibrium at t = 0 \(the spun chain is singular\); "
                                              r"use initial_state = rest_undeformed$"):
        prep.initial_state()


def test_retraction_deflects_more_than_extrusion(paper_runs):
    assert np.abs(paper_runs["fig2"].tip_y).max() > np.abs(paper_runs["fig1"].tip_y).max()
    assert np.abs(paper_runs["fig6"].tip_y).max() > np.abs(paper_runs["fig5"].tip_y).max()


def test_axial_spin_whirl_persists_after_extrusion(paper_runs):
    r1, r5 = paper_runs["fig1"], paper_runs["fig5"]
    hold = r5.t > r5.deployment_duration + 300
    assert np.abs(r5.tip_x[hold]).max() > 0.3 * np.abs(r5.tip_x).max()
    late_M5 = r5.root_moment[hold].min()
    late_M1 = r1.root_moment[r1.t > r1.deployment_duration + 300].max()
    assert late_M5 > 0.2 * r5.root_moment.max()  # M does not decay to zero with w3 != 0 ...
    assert late_M1 < 0.05 * r1.root_moment.max()  # ... but does without it
    assert r5.root_moment.max() > r1.root_moment.max()


def test_600s_deployment_deflects_far_more():
    base = wispsim.preset("fig1")
    quick = wispsim.simulate(base.with_overrides({"deployment.duration_s": 600.0}))
    assert quick.summary["deployment_duration_s"] == pytest.approx(600.0)
    assert np.abs(quick.tip_y).max() > 2.0 * np.abs(wispsim.simulate(base).tip_y).max()


# --- 6. conservation --------------------------------------------------------------------------
def jacobi_integral_linear_chain(res, n, L, rho, EI, EJ, omega, d):
    """h = T2 - T0 + V of the linearised chain in B (constant omega, fixed d), from the particles'
    energies with the truth's masses and stiffness, independent of the code's G, K, f:
        T2 = 1/2 sum m_k (x_k'^2 + y_k'^2),  V = 1/2 (x^T Kx x + y^T Ky y),
        T0 = 1/2 sum m_k |omega x r_k|^2 to second order, with r_k = (x_k, y_k, Z_k - f_k),
             Z_k = d + (n - k + 1) L, f_k = sum_{l >= k} ((x_l - x_{l+1})^2 + (y_l - y_{l+1})^2)/(2L):
        |omega x r|^2 = (w2^2 + w3^2) x^2 + (w1^2 + w3^2) y^2 - 2 w1 w2 x y - 2 w3 Z (w1 x + w2 y)
                        - 2 (w1^2 + w2^2) Z f + const.
    Particle velocities: x = q A^T holds at every output, so A^T is recovered from the outputs by least
    squares and x' = q' A^T."""
    x, y = np.asarray(res.x_particles)[:, :n], np.asarray(res.y_particles)[:, :n]
    At = np.linalg.lstsq(res.q, x, rcond=None)[0]
    Bt = np.linalg.lstsq(res.q, y, rcond=None)[0]
    assert np.max(np.abs(res.q @ At - x)) < 1e-12 * np.max(np.abs(x))
    xd, yd = res.qdot @ At, res.qdot @ Bt
    m = ec.masses(n, L, rho)
    Kx, Ky = ec.stiffness_matrices(n, L, EI, EJ)
    w1, w2, w3 = omega
    Z = d + (n - np.arange(1, n + 1) + 1) * L
    dx = x - np.concatenate([x[:, 1:], np.zeros((len(x), 1))], axis=1)
    dy = y - np.concatenate([y[:, 1:], np.zeros((len(y), 1))], axis=1)
    f = np.flip(np.cumsum(np.flip(dx**2 + dy**2, axis=1), axis=1), axis=1) / (2 * L)
    cross2 = ((w2**2 + w3**2) * x**2 + (w1**2 + w3**2) * y**2 - 2 * w1 * w2 * x * y
              - 2 * w3 * Z * (w1 * x + w2 * y) - 2 * (w1**2 + w2**2) * Z * f)
    T2 = 0.5 * np.sum(m * (xd**2 + yd**2), axis=1)
    V = 0.5 * (np.einsum("ti,ij,tj->t", x, Kx, x) + np.einsum("ti,ij,tj->t", y, Ky, y))
    return T2 - 0.5 * np.sum(m * cross2, axis=1) + V, T2


# Measured ptp(h) / max(T2): reference 9.7e-12, fast 4.6e-12 (constant coefficients: Magnus-4 is exact).
@pytest.mark.parametrize("method,tol", [("reference", 4e-11), ("fast", 4e-11)])
def test_jacobi_integral_conserved(method, tol):
    """Constant omega (all components), fixed length, zeta = 0: the Jacobi integral is constant."""
    w, L, ell, r = [0.01, -0.006, 0.004], 5.0, 60.0, 0.7
    EJ = 1.5 * EI
    sc = wispsim.Scenario.from_dict({
        "boom": {"EJ_Nm2": EJ},
        "chain": {"link_length_m": L, "modes": 6, "damping_ratio": 0.0, "exit_offset_m": r},
        "spin": {"kind": "constant", "omega_rad_s": w},
        "deployment": {"operation": "fixed", "initial_length_m": ell, "hold_s": 400.0},
        "output": {"dt_s": 2.0}})
    res = wispsim.simulate(sc, method=method)
    n = ec.first_stage("fixed", ell, L)
    H, kinetic = jacobi_integral_linear_chain(res, n, L, RHO, EI, EJ, w, r + ell - n * L)
    assert np.ptp(kinetic) > 0.5 * kinetic.max() > 0  # the beam moves, energy changes form
    assert np.ptp(H) < tol * kinetic.max()


# --- 7. stage switching ------------------------------------------------------------------------
def test_switch_with_all_modes_keeps_particles_continuous():
    rng = np.random.default_rng(1)
    for n in (3, 6):
        small = build_tables(RHO, EI, 1.5 * EI, 5.0, 2 * n, n)
        big = build_tables(RHO, EI, 1.5 * EI, 5.0, 2 * (n + 1), n + 1)
        phi_n, phi_up = small.phi(n), big.phi(n + 1)
        q = rng.normal(size=2 * n)
        x, y = phi_n[:n] @ q, phi_n[n:] @ q
        up = phi_up @ (reprojection(np.pad(phi_n, ((0, 0), (0, 2))), phi_up, n, n + 1) @ np.pad(q, (0, 2)))
        assert np.allclose(up, np.concatenate([x, [0], y, [0]]), atol=1e-12)
        phi_down = build_tables(RHO, EI, 1.5 * EI, 5.0, 2 * (n - 1), n - 1).phi(n - 1)
        down = phi_down @ (reprojection(phi_n[:, : 2 * n], phi_down, n, n - 1)[: 2 * n - 2] @ q)
        assert np.allclose(down, np.concatenate([x[:-1], y[:-1]]), atol=1e-12)


def test_the_tables_switch_matrices_keep_the_particles_at_every_stage():
    """With every mode kept, the stored up[n] / down[n] (Eqs. 21-25) move the particles nowhere:
    the new particle starts on the axis, the one retracted is dropped; from n = 1 up to n_max."""
    n_max, rng = 4, np.random.default_rng(2)
    tb = build_tables(RHO, EI, 1.5 * EI, 5.0, 2 * n_max, n_max)
    for n in range(1, n_max + 1):
        q = rng.normal(size=2 * n_max)
        x, y = tb.phi(n)[:n] @ q, tb.phi(n)[n:] @ q
        if n < n_max:
            assert np.allclose(tb.phi(n + 1) @ (tb.up[n - 1] @ q), np.concatenate([x, [0], y, [0]]), atol=1e-12)
        if n > 1:
            assert np.allclose(tb.phi(n - 1) @ (tb.down[n - 1] @ q), np.concatenate([x[:-1], y[:-1]]), atol=1e-12)


def test_switch_with_few_modes_is_least_squares_fit():
    tb = build_tables(RHO, EI, EI, 5.0, 4, 10)
    rng = np.random.default_rng(2)
    for n in (4, 9):
        q = rng.normal(size=4)
        old = tb.phi(n) @ q
        for n_to, P in ((n + 1, tb.up[n - 1]), (n - 1, tb.down[n - 1])):
            keep = min(n, n_to)
            target = np.concatenate([old[:keep], np.zeros(n_to - keep), old[n : n + keep], np.zeros(n_to - keep)])
            new = tb.phi(n_to) @ (P @ q)
            residual = new - target
            assert np.allclose(tb.phi(n_to).T @ residual, 0, atol=1e-10)  # normal equations of (22)
            alt = tb.phi(n_to) @ (P @ q + 1e-3 * rng.normal(size=4)) - target
            assert residual @ residual <= alt @ alt


def _switch_jumps(L):
    sc = wispsim.preset("fig1").with_overrides({"chain.link_length_m": L, "output.dt_s": 0.05, "deployment.hold_s": 0.0})
    r = wispsim.simulate(sc)
    i = np.searchsorted(r.t, r.switch_times)  # first output after each switch
    return np.abs(r.root_moment[i] - r.root_moment[i - 1]), r


def test_switch_jumps_in_M_are_a_model_property_of_order_L():
    """M jumps at n -> n+1 because the new chain is (n+2)L long while the old was exactly (n+1)L:
    the same shape meets a softer chain (docs/model.md). The jumps shrink in proportion to L."""
    j5, r5 = _switch_jumps(5.0)
    j1, r1 = _switch_jumps(1.0)
    assert len(r5.switch_times) == 26 and len(r1.switch_times) == 134
    assert j1.max() / j5.max() == pytest.approx(0.2, rel=0.1)  # L ratio 1/5; measured 0.205
    assert np.abs(np.diff(r5.tip_y)).max() < 0.02 * np.abs(r5.tip_y).max()  # continuous: measured 4.7e-3


def test_link_rotation_is_the_largest_link_angle_of_the_particles():
    """The linear-validity measure of a chain run: at each output, the largest angle to b3 of the links
    P_k P_k+1 (k = 1..n, P_n+1 on the axis), from the particles' deflections, written again here."""
    deployed = wispsim.preset("fig5").with_overrides({"chain.link_length_m": 2.5, "output.dt_s": 20.0})
    one_link = deployed.with_overrides({"deployment.operation": "fixed", "deployment.initial_length_m": 7.5,
                                        "deployment.final_length_m": 7.5, "deployment.hold_s": 200.0,
                                        "chain.link_length_m": 5.0, "chain.modes": 2,
                                        "output.dt_s": 2.0})  # n = 1: the root link only
    for sc in (deployed, one_link):
        res = wispsim.simulate(sc)
        L = res.link_length
        for i in range(len(res.t)):
            n = int(res.n_links[i])
            p = np.column_stack([np.append(res.x_particles[i, :n], 0.0), np.append(res.y_particles[i, :n], 0.0)])
            expected = max(math.atan(math.hypot(*(p[k] - p[k + 1])) / L) for k in range(n))
            assert res.link_rotation[i] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert res.link_rotation.max() > 1e-7
