"""The growing/shrinking finite-element beam (tests/truths/growing_beam.py): checks of the truth
itself (exact root-element kinematics, exact split, damping interpolation, the paper's timing,
a quasi-static Coriolis closed form, agreement at fixed length with the independent spinning-beam
FE of tests/truths/continuum.py, mesh and step convergence), then the deployment cases against
the models: the paper's chain extrapolated to L -> 0 and the continuous-beam model."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.linalg import eigh

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import continuum as cm
    from truths import growing_beam as gb
except ImportError:  # tests is a package
    from tests.truths import continuum as cm
    from tests.truths import growing_beam as gb

EI, RHO = gb.wisp_EI(), gb.WISP_RHO
# Reference resolution of the truth for the model comparisons (converged: see
# test_deployment_converges_in_mesh_and_step).
REF = {"h": 2.5, "dt": 0.1}


@pytest.fixture(scope="module")
def truth():
    cache = {}

    def get(case, zeta=0.05, **kw):
        key = (case, zeta, tuple(sorted({**REF, **kw}.items())))
        if key not in cache:
            cache[key] = gb.paper_case(case, zeta=zeta, **{**REF, **kw})
        return cache[key]
    return get


# ---------------------------------------------------------------- inputs from their definitions
def test_paper_timing_and_profiles():
    ret = gb.paper_deployment(150.0, 15.0)
    ext = gb.paper_deployment(15.0, 150.0)
    assert 1385.0 < ret.t_end < 1395.0 and ext.t_end == pytest.approx(ret.t_end, rel=1e-12)
    # the paper's reading: 134.6 m retracted in 1387 s
    assert 150.0 - ret(1387.0)[0] == pytest.approx(134.6, abs=0.05)
    assert ret(0.0)[1] == 0.0 and ret(ret.t_end, left=True)[1] < -0.12    # smooth start, abrupt stop
    for t in (0.0, 300.0, 1000.0):                                         # extrusion = time reverse
        assert ext(t)[1] == pytest.approx(-ret(ret.t_end - t, left=True)[1], rel=1e-9)
    # l_dot and l_ddot are the derivatives of l
    for dep in (ret, ext, gb.smooth_deployment(15.0, 150.0, 1387.0)):
        for t in (10.0, 700.0, 1300.0):
            e = 1e-3
            assert dep(t)[1] == pytest.approx((dep(t + e)[0] - dep(t - e)[0]) / (2 * e), rel=1e-7)
            assert dep(t)[2] == pytest.approx((dep(t + e)[1] - dep(t - e)[1]) / (2 * e), rel=1e-6)
        assert dep(dep.t_end + 5.0)[1:] == (0.0, 0.0)
        assert dep(dep.t_end + 5.0)[0] == pytest.approx(dep.lf, abs=1e-9)
    spin = gb.Spin((0.125 / 57.3, 0.0, 0.0), 300.0)
    assert spin(150.0)[0][0] == pytest.approx(0.125 / 57.3 / 2, rel=1e-12)     # Eq. 33
    assert spin(300.0)[0][0] == pytest.approx(0.0021815, rel=1e-4)
    assert EI == pytest.approx(1.96491e11 * math.pi / 64 * (0.0635**4 - 0.05842**4), rel=1e-12)


# ---------------------------------------------------------------- the root element, exactly
def test_root_element_time_derivatives_are_the_material_ones():
    """phi_dot, phi_ddot and d(phi_sigma)/dt at a fixed material point, against finite
    differences of the shape functions as the exit moves."""
    dep = gb.smooth_deployment(10.0, 20.0, 50.0)
    s0, t, e = 6.0, 17.0, 1e-3
    length, ld, ldd = dep(t)
    sigma = s0 + 0.37 * (length - s0)

    def at(tt):
        lt = dep(tt)[0]
        f = gb._root_element(s0, lt - s0, 0.0, 0.0, 1.0, 1.0, lt)["fields"](
            np.array([(sigma - s0) / (lt - s0)]))
        return f[0][0], f[3][0]

    f = gb._root_element(s0, length - s0, ld, ldd, 1.0, 1.0, length)["fields"](
        np.array([(sigma - s0) / (length - s0)]))
    (p0, _), (pp, dp), (pm, dm) = at(t), at(t + e), at(t - e)
    np.testing.assert_allclose(f[1][0], (pp - pm) / (2 * e), rtol=1e-6)
    np.testing.assert_allclose(f[2][0], (pp - 2 * p0 + pm) / e**2, rtol=1e-4)
    np.testing.assert_allclose(f[4][0], (dp - dm) / (2 * e), rtol=1e-6)


def _field(mesh_m, h, length, ld, u, v, sigma):
    """Displacement and material velocity at material points sigma from nodal (u, v)."""
    s0 = mesh_m * h
    w, wv = [], []
    for s in sigma:
        if s >= s0:
            f = gb._root_element(s0, length - s0, ld, 0.0, 1.0, 1.0, length)["fields"](
                np.array([(s - s0) / (length - s0)]))
            um, vm = u[-2:], v[-2:]
            w.append(f[0][0] @ um)
            wv.append(f[0][0] @ vm + f[1][0] @ um)
        else:
            e = int(s // h)
            H = gb._hermite(np.array([(s - e * h) / h]))[0][0] * np.array([1, h, 1, h])
            w.append(H @ u[2 * e:2 * e + 4])
            wv.append(H @ v[2 * e:2 * e + 4])
    return np.array(w), np.array(wv)


def test_extrusion_split_is_exact():
    h, m = 2.0, 3
    dep = gb.Deployment(6.0, 30.0, 100.0, "smooth", 0.48)
    t = dep.time_at_length(m * h + 2 * h)
    length, ld, _ = dep(t)
    rng = np.random.default_rng(1)
    u, v = rng.normal(size=2 * (m + 1)), rng.normal(size=2 * (m + 1))
    mesh = gb._Mesh(m, h, RHO, EI)
    sysm = gb._System(mesh, None, gb.Spin((0.01, 0, 0)), dep, 0.0, RHO, EI, ("y",))
    u2, v2 = gb._split(sysm, t, u, v)
    sigma = np.linspace(0.0, length * 0.999, 41)
    w1, wv1 = _field(m, h, length, ld, u, v, sigma)
    w2, wv2 = _field(m + 1, h, length, ld, u2, v2, sigma)
    np.testing.assert_allclose(w2, w1, atol=1e-12)
    np.testing.assert_allclose(wv2, wv1, atol=1e-12)


def test_damping_interpolation_and_modal_meaning():
    h, m = 2.5, 10
    mesh = gb._Mesh(m, h, RHO, EI)
    d = gb._Damping(mesh, h, 2 * h, 0.05, None, RHO, EI, 16)
    for hr in (2.61, 3.3, 4.97):
        C, P = d(hr)
        Ce, Pe = d.exact(hr)
        assert np.max(np.abs(C - Ce)) < 1e-10 * np.max(np.abs(Ce))
        assert np.max(np.abs(P - Pe)) < 1e-10 * np.max(np.abs(Pe))
    # C damps each non-rotating mode at zeta: Phi^T C Phi = diag(2 zeta w)
    root = gb._root_element(m * h, 3.3, 0.0, 0.0, RHO, EI, m * h + 3.3)
    M, K = mesh.parts["M"].copy(), mesh.parts["K"].copy()
    M[-2:, -2:] += root["M"]
    K[-2:, -2:] += root["K"]
    lam, phi = eigh(K, M)
    modal = phi.T @ d.exact(3.3)[0] @ phi
    np.testing.assert_allclose(np.diag(modal)[:6], 0.1 * np.sqrt(lam[:6]), rtol=1e-8)
    low = gb._Damping(mesh, 3.3, 3.3, 0.05, 2, RHO, EI, 1).exact(3.3)[0]
    np.testing.assert_allclose(np.diag(phi.T @ low @ phi)[:3], [*(0.1 * np.sqrt(lam[:2])), 0.0],
                               rtol=1e-8, atol=1e-10)


# ---------------------------------------------------------------- closed forms and fixed length
def test_quasistatic_coriolis_deflection():
    """Slow extrusion, tiny spin about b1, heavy damping: the beam follows the static cantilever
    under the uniform Coriolis load q = 2 rho w1 l_dot along +b2, y_tip = q l^4/(8 EI).  The
    closed form misses the damping of the material's lateral velocity l_dot y_z, of relative
    size ~ zeta w_1 rho l_dot l^3/EI = 1e-3 here (tip measured -0.08 %).  The inertia moment is
    q l^2/2 up to the material acceleration (measured 2e-6); EI y''(0) converges as h^2."""
    w1 = 1e-4
    dep = gb.smooth_deployment(20.0, 40.0, 8000.0)
    r = gb.simulate(gb.Spin((w1, 0, 0)), dep, 4000.0, h=2.0, zeta=0.7, dt=1.0, dt_out=500.0)
    length, ld, _ = dep(4000.0)
    q = 2 * RHO * w1 * ld
    assert r["y1"][-1] > 0 and np.all(r["x1"] == 0)
    assert r["y1"][-1] == pytest.approx(q * length**4 / (8 * EI), rel=2e-3)
    assert r["M1"][-1] == pytest.approx(q * length**2 / 2, rel=1e-4)
    assert r["M1_elastic"][-1] == pytest.approx(q * length**2 / 2, rel=6e-3)


def test_fixed_length_spinup_matches_the_spinning_beam_fe():
    """Fig. 4 (Eq. 33 spin-up of the 150 m boom, 5 % damping) against tests/truths/continuum.py."""
    r = gb.simulate(gb.Spin((0.125 / 57.3, 0.0, 0.0), 300.0), gb.fixed_length(150.0), 600.0,
                    h=3.75, dt=0.1)
    ref = cm.fig4_reference(n_elements=40, n_modes=12, dt=1.0)
    peak = np.max(np.abs(ref["tip_y"]))
    assert np.max(np.abs(r["y1"] - ref["tip_y"])) < 3e-5 * peak
    mpeak = np.max(np.abs(ref["root_moment_equilibrium"]))
    assert np.max(np.abs(r["M1"] - ref["root_moment_equilibrium"])) < 1e-4 * mpeak
    assert np.max(np.abs(r["M1"] - r["M1_elastic"] - r["M1_damping"])) < 1e-4 * mpeak
    assert np.all(r["x1"] == 0.0)


@pytest.mark.parametrize("spin", [0.05, 0.3])
def test_fixed_length_frequencies_match_the_spinning_beam_fe(spin):
    f = gb.spinning_frequencies(150.0, (spin, 0.0, 0.0), h=3.75, count=4)
    flap, lag = cm.rotating_frequencies(EI, RHO, 150.0, spin, 2, n_elements=40)
    np.testing.assert_allclose(f, np.sort(np.concatenate([flap, lag])), rtol=1e-7)


def test_frequencies_with_spin_along_the_boom_split_by_gyroscopic_coupling():
    """omega = w3 b3 only (no tension): with z = x + i y each mode obeys
    -lam^2 - 2 w3 lam + w0^2 - w3^2 = 0, so seen from B the pair is w0 - w3, w0 + w3 exactly."""
    w3 = 0.02
    f = gb.spinning_frequencies(60.0, (0.0, 0.0, w3), h=2.5, count=2)
    w0 = cm.cantilever_frequencies(EI, RHO, 60.0, 1, n_elements=24)[0]
    np.testing.assert_allclose(f, [w0 - w3, w0 + w3], rtol=1e-7)


# ---------------------------------------------------------------- deployment: the truth converged
@pytest.mark.slow
@pytest.mark.parametrize("case", ["fig1", "fig2"])
def test_deployment_converges_in_mesh_and_step(case, truth):
    """Peaks at the reference (h = 2.5 m, dt = 0.1 s) against twice the element length, twice
    the step, and damping in the 2 lowest modes only (the models' meaning) instead of all FE
    modes: < 0.1 %; the inertia moment equals EI y''(0) plus the damping forces' moment."""
    ref = truth(case)
    p = gb.peaks(ref)
    for coarse in (gb.peaks(truth(case, h=5.0)), gb.peaks(truth(case, dt=0.2)),
                   gb.peaks(truth(case, damped_modes=2))):
        for k in ("y1", "M"):
            assert coarse[k] == pytest.approx(p[k], rel=1e-3)
    np.testing.assert_allclose(ref["M1"], ref["M1_elastic"] + ref["M1_damping"], atol=1e-3 * p["M"])
    assert np.all(ref["x1"] == 0.0)
    # Coriolis sign: extrusion deflects towards +b2, retraction towards -b2 (omega along +b1)
    during = ref["t"] < gb.paper_deployment(150.0, 15.0).t_end
    sign = 1.0 if case == "fig1" else -1.0
    assert sign * ref["y1"][during][np.argmax(np.abs(ref["y1"][during]))] > 0


def _chain_peaks(case, link, zeta):
    import wispsim
    from wispsim.presets import PRESETS

    d = copy.deepcopy(PRESETS[case])
    d["chain"]["link_length_m"] = link
    d["chain"]["damping_ratio"] = zeta
    r = wispsim.simulate(d)
    return float(np.max(np.abs(r.tip_y))), float(np.max(r.root_moment))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["fig1", "fig2"])
def test_paper_chain_extrapolated_to_zero_link_length_meets_the_truth(case, truth):
    """The paper's chain (nu = 4) at L = 1, 0.5, 0.25 m, extrapolated to L -> 0: Richardson on
    its O(L) error from the two finest links, 2 P(0.25) - P(0.5); its uncertainty is taken as the
    distance to the three-point (quadratic in L) extrapolation.  The limit must meet the truth
    within 0.5 % plus that uncertainty (the chain keeps 2 modes per plane, the truth all)."""
    links = np.array([1.0, 0.5, 0.25])
    pk = np.array([_chain_peaks(case, L, 0.05) for L in links])
    p = gb.peaks(truth(case))
    for j, key in enumerate(("y1", "M")):
        lin = 2 * pk[2, j] - pk[1, j]
        quad = np.polyval(np.polyfit(links, pk[:, j], 2), 0.0)
        unc = abs(lin - quad)
        assert abs(lin / p[key] - 1) < 5e-3 + unc / p[key], (key, pk[:, j], lin, quad, p[key])


@pytest.mark.slow
@pytest.mark.parametrize("case", ["fig1", "fig2"])
def test_continuous_beam_model_meets_the_truth(case, truth):
    """The continuum model (nu = 4) within 1 % of the truth on the peaks |y1| and M, zeta = 0.05."""
    import wispsim
    from wispsim.presets import PRESETS

    d = copy.deepcopy(PRESETS[case])
    d["model"] = "continuum"
    r = wispsim.simulate(wispsim.Scenario.from_dict(d))
    p = gb.peaks(truth(case))
    assert float(np.max(np.abs(r.tip_y))) == pytest.approx(p["y1"], rel=0.01)
    assert float(np.max(r.root_moment)) == pytest.approx(p["M"], rel=0.01)


def test_continuous_beam_under_fast_axial_acceleration_meets_the_truth():
    """A fast smooth extrusion of a long boom (60 -> 100 m in 40 s, l_ddot up to 0.16 m/s^2): the
    l_ddot part of the axial force is then as large as the bending stiffness EI/l^2, so its sign and
    size show in the peaks (the paper's slow profiles hide them). Measured: |y1| 4.1e-4, M 2.7e-4
    of the truth; that term's sign flipped moves them by ~20 %."""
    import wispsim

    deg = math.pi / 180
    p = gb.peaks(gb.simulate(gb.Spin((deg, 0.0, 0.0)), gb.smooth_deployment(60.0, 100.0, 40.0), 100.0, zeta=0.05,
                             **REF))
    r = wispsim.simulate({"model": "continuum", "spin": {"kind": "constant", "omega_rad_s": [deg, 0.0, 0.0]},
                          "deployment": {"operation": "extrude", "initial_length_m": 60.0, "final_length_m": 100.0,
                                         "profile": "smooth", "duration_s": 40.0, "hold_s": 60.0},
                          "chain": {"damping_ratio": 0.05}})
    assert float(np.max(np.abs(r.tip_y))) == pytest.approx(p["y1"], rel=2e-3)
    assert float(np.max(r.root_moment)) == pytest.approx(p["M"], rel=2e-3)
