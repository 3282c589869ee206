"""The model against independent truths (issue 2, tests 2-7): closed forms, a continuum FE model
(tests/truths/continuum.py), conservation laws and the paper's qualitative findings."""

import math

import numpy as np
import pytest

import wispsim
from wispsim.chain import spring_moduli, stiffness_matrix
from wispsim.equations import coefficients
from wispsim.modal import build_tables, plane_modes, reprojection
from wispsim import spinning_frequencies
from truths import continuum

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
    assert errors[-1].max() < 2e-3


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
    assert np.allclose(chain, expected, rtol=0.01), (chain, expected)
    nonrot = continuum.cantilever_frequencies(EI, RHO, ell, 2)
    assert flap[0] > 1.1 * nonrot[0]  # the check is not trivial: stiffening is large here
    assert np.allclose(lag**2, flap**2 - spin**2, rtol=1e-8)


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
    peak5, rms5, r5 = _fig4_errors(5.0, fig4_continuum)
    peak1, rms1, _ = _fig4_errors(1.0, fig4_continuum)
    assert peak5 < 0.01 and rms5 < 0.02, (peak5, rms5)
    assert rms1 < rms5
    assert np.abs(r5.tip_x).max() == 0.0


# --- 5. the paper's findings ------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_runs():
    return {name: wispsim.simulate(wispsim.preset(name)) for name in ("fig1", "fig2", "fig5", "fig6")}


def test_spin_normal_to_boom_gives_no_x_deflection(paper_runs):
    for name in ("fig1", "fig2"):
        assert np.abs(paper_runs[name].tip_x).max() < 1e-12  # round-off of the re-projection only
        assert np.abs(paper_runs[name].tip_y).max() > 0.1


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
    assert np.allclose(ratios / ratios[0], 1.0, atol=0.02), ratios  # linear in spin within 2 %


def test_deflection_scales_with_extrusion_speed():
    base = wispsim.preset("fig1").with_overrides({"deployment.profile": "smooth", "deployment.duration_s": 2000.0})
    slow = np.abs(wispsim.simulate(base).tip_y).max()
    fast = np.abs(wispsim.simulate(base.with_overrides({"deployment.duration_s": 1000.0})).tip_y).max()
    assert fast / slow == pytest.approx(2.0, rel=0.15)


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
@pytest.mark.parametrize("method,tol", [("reference", 1e-8), ("fast", 1e-7)])
def test_jacobi_integral_conserved(method, tol):
    """Constant w (all components), fixed length, zeta = 0: 1/2 q'q' + 1/2 q(W^2 + K)q - f q is constant."""
    w = [0.01, -0.006, 0.004]
    sc = wispsim.Scenario.from_dict({
        "chain": {"link_length_m": 5.0, "modes": 6, "damping_ratio": 0.0},
        "spin": {"kind": "constant", "omega_rad_s": w},
        "deployment": {"operation": "fixed", "initial_length_m": 60.0, "hold_s": 400.0},
        "output": {"dt_s": 2.0}})
    r = wispsim.simulate(sc, method=method)
    from wispsim.inputs import ScenarioInputs
    from wispsim.models.chain import Prepared

    prep = Prepared(ScenarioInputs(sc))
    n = np.array([prep.plan.n_initial])
    d = np.array([prep.r + 60.0 - n[0] * prep.L])
    G, K, f = coefficients(prep.tb, n, np.array([w]), np.zeros((1, 3)), d, np.zeros(1), np.zeros(1))
    G, K, f = G[0], K[0] + np.diag(prep.tb.omega[n[0] - 1] ** 2), f[0]
    assert np.allclose(G, -G.T) and np.allclose(K, K.T)
    H = 0.5 * np.einsum("ti,ti->t", r.qdot, r.qdot) + 0.5 * np.einsum("ti,ij,tj->t", r.q, K, r.q) - r.q @ f
    kinetic = 0.5 * np.einsum("ti,ti->t", r.qdot, r.qdot)
    assert kinetic.max() > 1e-6  # the beam does move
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
    the same shape meets a softer chain (PHYSICS.md). The jumps shrink in proportion to L."""
    j5, r5 = _switch_jumps(5.0)
    j1, r1 = _switch_jumps(1.0)
    assert len(r5.switch_times) == 26 and len(r1.switch_times) == 134
    assert j1.max() < 0.3 * j5.max()
    assert np.abs(np.diff(r5.tip_y)).max() < 0.02 * np.abs(r5.tip_y).max()  # positions stay continuous
