"""The continuous beam (model "continuum", docs/model.md "The continuous beam") against truths
computed another way: closed forms of the cantilever eigenfunctions, the rotating finite-element
beam of tests/truths/continuum.py, the chain's own L -> 0 limit (Richardson extrapolation of the
paper's chain), the structure of the equations (no x1 for omega along b1), Coriolis scaling."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

import wispsim
from truths import continuum as cm
from truths import exact_chain as ec
from wispsim.beam_modes import cantilever_betas, eigenfunctions, integrals
from wispsim.models import beam
from wispsim.result import CSV_COLUMNS
from wispsim.simulate import spinning_frequencies

DEG = math.pi / 180


def beam_of(name: str, **overrides) -> wispsim.Scenario:
    return wispsim.preset(name).with_overrides({"model": "continuum", **overrides})


def peaks(result) -> np.ndarray:
    s = result.summary
    return np.array([s["peak_tip_x_m"], s["peak_tip_y_m"], s["peak_root_moment_Nm"]])


# --- the shape functions: closed forms --------------------------------------------------------
def test_eigenfunctions_are_the_clamped_free_modes():
    beta = cantilever_betas(8)
    np.testing.assert_allclose(np.cos(beta) + 1 / np.cosh(beta), 0.0, atol=1e-14)  # cos b cosh b = -1
    np.testing.assert_allclose(beta[:3], cm.BETA_L, rtol=1e-9)
    u, w = np.polynomial.legendre.leggauss(200)
    xi, w = 0.5 * (u + 1), 0.5 * w
    phi, d1, d2 = eigenfunctions(beta, xi)
    np.testing.assert_allclose(phi.T @ (w[:, None] * phi), np.eye(8), atol=1e-12)  # normalised, orthogonal
    np.testing.assert_allclose((d2.T @ (w[:, None] * d2)) / np.outer(beta**2, beta**2), np.eye(8), atol=1e-12)
    root, _, _ = eigenfunctions(beta, np.zeros(1))
    tip, tip1, tip2 = eigenfunctions(beta, np.ones(1))
    _, droot, _ = eigenfunctions(beta, np.zeros(1))
    np.testing.assert_allclose(root, 0.0, atol=1e-13)  # clamped
    np.testing.assert_allclose(droot, 0.0, atol=1e-12)
    np.testing.assert_allclose(tip, 2.0, rtol=1e-12)  # phi_k(1) = 2 with this normalisation and sign
    np.testing.assert_allclose(tip2 / beta**2, 0.0, atol=1e-11)  # free end: no moment


def test_integrals_closed_forms():
    bi = integrals(4)
    beta = bi.beta
    sigma = (np.cosh(beta) + np.cos(beta)) / (np.sinh(beta) + np.sin(beta))
    tip_up = (-1.0) ** np.arange(4)  # the textbook phi_k has phi_k(1) = 2 (-1)^(k+1); ours has +2
    np.testing.assert_allclose(bi.m0, tip_up * 2 * sigma / beta, rtol=1e-12)  # int phi = 2 sigma / beta
    np.testing.assert_allclose(np.diag(bi.I1), 0.5, rtol=1e-12)  # int phi g phi' = 1/2 int phi^2
    np.testing.assert_allclose(bi.S1, bi.S1.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(bi.S2) > 0)  # tension stiffens


# --- fixed length against the rotating finite-element beam ------------------------------------
@pytest.fixture(scope="module")
def fig4_fe():
    return cm.fig4_reference()


def test_fig4_spinup_matches_the_fe_continuum(fig4_fe):
    r = wispsim.simulate(beam_of("fig4"))
    y = np.interp(r.t, fig4_fe["t"], fig4_fe["tip_y"])
    peak = np.abs(y).max()
    # measured at nu = 4: peak -1.5e-4, rms 6.6e-5 of the peak (the FE model keeps 12 modes)
    assert abs(np.abs(r.tip_y).max() / peak - 1) < 5e-4
    assert np.sqrt(np.mean((r.tip_y - y) ** 2)) / peak < 2e-4
    # the inertia-load moment against the FE beam's moment balance (measured 7e-7 of the peak)
    m = np.interp(r.t, fig4_fe["t"], fig4_fe["root_moment_equilibrium"])
    assert np.abs(r.root_moment_1 - m).max() / np.abs(m).max() < 1e-5
    assert np.all(r.tip_x == 0)


@pytest.mark.parametrize("length,nondim", [(50.0, 1.0), (50.0, 3.0), (150.0, 2.0)])
def test_spinning_frequencies_match_the_rotating_fe_beam(length, nondim):
    EI, rho = cm.wisp_EI(), cm.WISP_RHO
    spin = nondim * math.sqrt(EI / (rho * length**4))
    flap, lag = cm.rotating_frequencies(EI, rho, length, spin, 3, n_elements=60)
    fe = np.sort(np.concatenate([flap, lag]))
    sc = wispsim.Scenario.from_dict({"model": "continuum", "chain": {"modes": 8},
                                     "spin": {"kind": "constant", "omega_rad_s": [spin, 0.0, 0.0]},
                                     "deployment": {"operation": "fixed", "initial_length_m": length, "hold_s": 10.0}})
    w = spinning_frequencies(sc, length)
    assert w["n"] == 0
    np.testing.assert_allclose(w["spinning"][:6], fe, rtol=2e-4)  # measured <= 2.6e-5 (bar: 0.5 %)


def test_spinning_frequencies_take_the_spin_at_t0_of_a_changing_table():
    """A spin table whose rate doubles after t = 0: the beam's frequencies are those of the rotating
    FE beam under the rate at t = 0, with no trace of the later one."""
    EI, rho, length = cm.wisp_EI(), cm.WISP_RHO, 70.0
    spin = 2.0 * math.sqrt(EI / (rho * length**4))
    flap, lag = cm.rotating_frequencies(EI, rho, length, spin, 3, n_elements=60)
    sc = wispsim.Scenario.from_dict({
        "model": "continuum", "chain": {"modes": 8},
        "spin": {"kind": "table", "table_t_s": [0.0, 1.0, 2.0],
                 "table_omega_rad_s": [[spin, 0.0, 0.0], [2 * spin, 0.0, 0.0], [2 * spin, 0.0, 0.0]]},
        "deployment": {"operation": "fixed", "initial_length_m": length, "hold_s": 10.0}})
    w = spinning_frequencies(sc, length)
    np.testing.assert_allclose(w["spinning"][:6], np.sort(np.concatenate([flap, lag])), rtol=2e-4)


def test_a_whirl_between_the_planes_frequencies_is_reported_as_a_zero_frequency():
    """EI != EJ spun about the boom's own axis between the two planes' first frequencies: the first
    pair whirls unstably (the asymmetric rotor's band w_x^2 < w3^2 < w_y^2), reported as one 0 ahead
    of the other, positive frequencies; outside the band none is 0."""
    length, rho, EI, EJ = 150.0, cm.WISP_RHO, 3.0e4, 6.0e4
    w_x, w_y = (1.875104**2 * math.sqrt(k / (rho * length**4)) for k in (EI, EJ))
    for w3, zeros in ((math.sqrt((w_x**2 + w_y**2) / 2), 1), (0.5 * w_x, 0), (1.5 * w_y, 0)):
        sc = wispsim.Scenario.from_dict({
            "model": "continuum", "boom": {"EI_Nm2": EI, "EJ_Nm2": EJ}, "chain": {"modes": 4},
            "spin": {"kind": "constant", "omega_rad_s": [0.0, 0.0, w3]},
            "deployment": {"operation": "fixed", "initial_length_m": length, "hold_s": 10.0}})
        w = spinning_frequencies(sc, length)["spinning"]
        assert len(w) == 4 and np.count_nonzero(w == 0) == zeros, (w3, w)
        assert np.all(w[zeros:] > 0) and np.all(np.diff(w) >= 0)


def test_spinning_frequencies_are_asked_for_at_lengths_up_to_2000_m():
    sc = wispsim.Scenario.from_dict({"model": "continuum", "deployment": {"operation": "fixed",
                                                                          "initial_length_m": 50.0}})
    assert spinning_frequencies(sc, 2000.0)["spinning"].size == 4
    # below 1 m too: the cantilever's beta_k^2 sqrt(EI / (rho l^4)) of both planes (textbook roots)
    beta = _textbook_modes(2, np.zeros(1))[0]
    EI, EJ, rho = 4.4e4, 6.0e4, 0.3644
    short = sc.with_overrides({"boom.EI_Nm2": EI, "boom.EJ_Nm2": EJ, "boom.mass_per_length_kg_m": rho})
    closed = np.sort(np.concatenate([beta**2 * math.sqrt(k / (rho * 0.5**4)) for k in (EI, EJ)]))
    np.testing.assert_allclose(spinning_frequencies(short, 0.5)["nonrotating"], closed, rtol=3e-15)  # 7.8e-16
    for length in (0.0, -1.0, 2000.5, math.nan, math.inf):
        with pytest.raises(ValueError, match="^" + re.escape(f"--length: value {length!r} m is out of range "
                                                             "(allowed 0 m < length <= 2000 m)") + "$"):
            spinning_frequencies(sc, length)


# --- deployment against the chain's own limit L -> 0 ------------------------------------------
LINKS = (1.0, 0.5, 0.25)


def chain_limit(scenario: wispsim.Scenario):
    """Richardson on the chain's O(L) error: P0 = 2 P(L/2) - P(L) from L = 0.5, 0.25 m; its own
    uncertainty is the difference to the same extrapolation from L = 1, 0.5 m."""
    p = {L: peaks(wispsim.simulate(scenario.with_overrides({"chain.link_length_m": L}))) for L in LINKS}
    limit = 2 * p[0.25] - p[0.5]
    return limit, np.abs(2 * p[0.5] - p[1.0] - limit)


def assert_near_chain_limit(scenario, label):
    limit, unc = chain_limit(scenario)
    b = peaks(wispsim.simulate(scenario.with_overrides({"model": "continuum"})))
    for i, name in enumerate(("|x1|", "|y1|", "M")):
        if limit[i] < 1e-6 * max(limit):  # x1 ~ 0 (spin normal to the boom)
            continue
        err = abs(b[i] / limit[i] - 1)
        # bar: 1 %, or the limit's own uncertainty where that is larger (fig6 at zeta = 0.01, M)
        assert err < max(0.01, unc[i] / limit[i]), f"{label} {name}: beam {b[i]:.5g}, chain limit {limit[i]:.5g} +- {unc[i]:.2g}"


def test_short_extrusion_matches_the_chain_limit():
    sc = wispsim.Scenario.from_dict({
        "spin": {"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.1 * DEG]},
        "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 40.0, "profile": "smooth",
                       "duration_s": 300.0, "hold_s": 100.0}})
    assert_near_chain_limit(sc, "short extrusion")


@pytest.mark.slow
@pytest.mark.parametrize("zeta", [0.05, 0.01])
@pytest.mark.parametrize("name", ["fig1", "fig2", "fig5", "fig6"])
def test_paper_deployments_match_the_chain_limit(name, zeta):
    assert_near_chain_limit(wispsim.preset(name).with_overrides({"chain.damping_ratio": zeta}), f"{name} zeta={zeta}")


# --- structure of the equations -----------------------------------------------------------------
def _short(spin, **deployment):
    dep = {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 30.0, "profile": "smooth",
           "duration_s": 150.0, "hold_s": 20.0, **deployment}
    return wispsim.Scenario.from_dict({"model": "continuum", "spin": {"kind": "constant", "omega_rad_s": spin},
                                       "deployment": dep, "boom": {"EI_Nm2": 4.4e4, "EJ_Nm2": 6.0e4},
                                       "chain": {"exit_offset_m": 1.0}})


def test_spin_normal_to_the_boom_gives_no_x1_and_omega3_does():
    # the reference path integrates all nu coordinates (no plane is left out), so x1 = 0 is the equations'
    two = {"chain.modes": 2}  # one mode per plane keeps the reference integration short
    normal = wispsim.simulate(_short([DEG, 0.0, 0.0]).with_overrides(two), method="reference")
    assert normal.model == "continuum" and normal.method == "reference"
    assert np.all(normal.tip_x == 0.0) and np.abs(normal.tip_y).max() > 1e-3
    tilted = wispsim.simulate(_short([DEG, 0.0, 0.1 * DEG]).with_overrides(two), method="reference")
    assert np.abs(tilted.tip_x).max() > 1e-4


def test_fast_path_matches_reference_with_everything_coupled():
    sc = _short([0.6 * DEG, -0.4 * DEG, 0.2 * DEG]).with_overrides({"initial_state": "steady_spin"})
    fast, ref = wispsim.simulate(sc), wispsim.simulate(sc, method="reference")
    for name in ("tip_x", "tip_y", "root_moment_1", "root_moment_2"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.abs(a - b).max() < 1e-4 * np.abs(b).max(), name  # measured 2e-5 (4 rad per step)


def test_coriolis_deflection_scales_with_spin_times_speed_and_its_sign():
    def peak_y(spin, duration, operation="extrude"):
        lengths = {"initial_length_m": 15.0, "final_length_m": 40.0} if operation == "extrude" else \
            {"initial_length_m": 40.0, "final_length_m": 15.0}
        r = wispsim.simulate(_short([spin, 0.0, 0.0], duration_s=duration, operation=operation, **lengths))
        i = np.argmax(np.abs(r.tip_y))
        return r.tip_y[i]

    base = peak_y(1e-4, 2000.0)
    assert base > 0  # omega_1 > 0 and extrusion: the Coriolis load -2 w1 l_dot b2 on the material pushes y1 > 0
    assert peak_y(2e-4, 1000.0) / base == pytest.approx(4.0, rel=0.01)  # twice the spin, twice the speed
    assert peak_y(1e-4, 2000.0, "retract") < 0


def test_steady_spin_starts_in_equilibrium():
    sc = wispsim.Scenario.from_dict({"model": "continuum", "initial_state": "steady_spin",
                                     "spin": {"kind": "constant", "omega_rad_s": [DEG, 0.3 * DEG, 0.2 * DEG]},
                                     "deployment": {"operation": "fixed", "initial_length_m": 60.0, "hold_s": 200.0}})
    r = wispsim.simulate(sc)
    assert np.abs(r.tip_x[0]) > 1e-4
    assert np.ptp(r.tip_x) < 1e-9 * np.abs(r.tip_x).max() + 1e-12 and np.ptp(r.root_moment) < 1e-8 * r.root_moment.max()


def test_root_moment_from_inertia_converges_faster_than_the_modal_sum():
    sc = wispsim.Scenario.from_dict({"model": "continuum", "spin": {"kind": "constant", "omega_rad_s": [DEG, 0, 0]},
                                     "deployment": {"operation": "extrude", "initial_length_m": 15.0,
                                                    "final_length_m": 60.0, "profile": "smooth", "duration_s": 600.0,
                                                    "hold_s": 50.0}})
    runs = {nu: wispsim.simulate(sc.with_overrides({"chain.modes": nu})) for nu in (4, 12)}
    best = runs[12].root_moment_1
    inertia = np.abs(runs[4].root_moment_1 - best).max()
    elastic = np.abs(beam.elastic_moment(runs[4])[0] - best).max()
    assert inertia < 0.1 * elastic  # the modal sum EJ y''(0) is a few % off at two modes per plane
    assert elastic > 0.005 * np.abs(best).max()


# --- outputs, streaming, the chain's comparison, bad input -------------------------------------
def test_outputs_like_the_chain():
    sc = beam_of("fig5", **{"output.dt_s": 5.0})
    r = wispsim.simulate(sc)
    text = r.to_csv()
    assert text.splitlines()[0] == ",".join(CSV_COLUMNS)
    assert set(int(row.split(",")[2]) for row in text.splitlines()[1:]) == {beam.SHAPE_SAMPLES}
    i = len(r.t) // 2
    p = r.shape(i)
    assert p.shape == (beam.SHAPE_SAMPLES + 2, 3)
    assert p[0, 0] == r.tip_x[i] and p[0, 1] == r.tip_y[i]
    assert p[-2, 2] == pytest.approx(r.exit_offset) and r.length[i] * 0.999 < p[0, 2] - r.exit_offset <= r.length[i]
    s = r.summary
    assert s["model"] == "continuum" and s["linear_valid"] and 0 < s["peak_link_rotation_rad"] < 0.05
    assert any("chain.link_length_m" in f and "not used" in f for f in s["flags"])
    parts = [part for _, part in wispsim.simulate_stream(sc, chunk_points=40)]
    joined = wispsim.concat_results(parts)
    assert len(parts) > 3 and np.array_equal(joined.t, r.t)
    np.testing.assert_allclose(joined.root_moment, r.root_moment, rtol=1e-12, atol=1e-12)


def test_large_slope_is_flagged():
    r = wispsim.simulate(beam_of("fig1", **{"boom.EI_Nm2": 300.0, "output.dt_s": 5.0}))
    assert not r.summary["linear_valid"]
    assert any("largest slope of the beam" in f for f in r.summary["flags"])


def test_chain_results_carry_the_beam_and_their_discretization_error():
    s = wispsim.simulate(wispsim.preset("fig1")).summary
    b = wispsim.simulate(beam_of("fig1")).summary
    assert s["beam_peak_root_moment_Nm"] == b["peak_root_moment_Nm"]
    assert s["beam_peak_tip_deflection_m"] == b["peak_tip_deflection_m"]
    err = s["discretization_error"]
    assert err["root_moment"] == pytest.approx(s["peak_root_moment_Nm"] / b["peak_root_moment_Nm"] - 1)
    assert 0.10 < err["tip_deflection"] < 0.25 and 0.10 < err["root_moment"] < 0.25  # L = 5 m: ~+16 %


def test_link_length_is_not_a_constraint_for_the_beam():
    sc = wispsim.Scenario.from_dict({"model": "continuum", "chain": {"link_length_m": 100.0, "modes": 12},
                                     "deployment": {"initial_length_m": 15.0, "final_length_m": 20.0, "hold_s": 1.0,
                                                    "duration_s": 10.0, "profile": "smooth"}})
    assert sc.chain["modes"] == 12
    assert beam.unused_fields(sc) == ["chain.link_length_m = 100 m is not used by the continuous beam "
                                      "(no links: docs/model.md, 'The continuous beam')"]
    with pytest.raises(wispsim.ScenarioError) as exc:
        wispsim.Scenario.from_dict({"chain": {"link_length_m": 100.0}})
    assert exc.value.field == "chain.link_length_m"


@pytest.mark.parametrize("raw,field,words", [
    ({"model": "beam"}, "model", ["'beam'", "linear, nonlinear, continuum"]),
    ({"model": "continuum", "chain": {"modes": 5}}, "chain.modes", ["5", "even"]),
    ({"model": "continuum", "chain": {"modes": 18}}, "chain.modes", ["18", "<= 16"]),
    ({"model": "continuum", "chain": {"modes": 0}}, "chain.modes", ["0", ">= 2"]),
])
def test_bad_input_is_refused_with_field_value_and_range(raw, field, words):
    with pytest.raises(wispsim.ScenarioError) as exc:
        wispsim.Scenario.from_dict(raw)
    assert exc.value.field == field
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize("name", sorted(wispsim.PRESETS))
def test_cli_runs_every_preset_as_the_beam(name, tmp_path, capsys):
    from wispsim.cli import main

    assert main(["run", name, "--set", "model=continuum", "--out", str(tmp_path / "out.csv")]) == 0
    assert (tmp_path / "out.csv").read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    assert "not used by the continuous beam" in capsys.readouterr().err


def test_cli_modes_of_the_beam(capsys):
    from wispsim.cli import main

    assert main(["modes", "fig1", "--set", "model=continuum", "--length", "150"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("continuous beam at outside length 150 m, 4 modes")
    first = float(out.splitlines()[2].split()[1])
    assert first == pytest.approx(1.8751040687**2 * math.sqrt(cm.wisp_EI() / (cm.WISP_RHO * 150.0**4)), rel=1e-5)  # printed to 6 digits


def test_spin_about_b2_mirrors_spin_about_b1():
    # a quarter turn of omega about b3 turns the deflection with it (EI = EJ): x1(omega b2) = -y1(omega b1)
    def run(spin):
        sc = _short(spin).with_overrides({"boom.EJ_Nm2": None, "initial_state": "steady_spin"})
        return wispsim.simulate(sc)

    about1, about2 = run([DEG, 0.0, 0.1 * DEG]), run([0.0, DEG, 0.1 * DEG])
    scale = np.abs(about1.tip_y).max()
    assert np.abs(about2.tip_x + about1.tip_y).max() < 1e-9 * scale
    assert np.abs(about2.tip_y - about1.tip_x).max() < 1e-9 * scale
    np.testing.assert_allclose(about2.root_moment, about1.root_moment, rtol=1e-9, atol=1e-9 * about1.root_moment.max())


def test_spin_table_and_spinup_inputs():
    const = _short([DEG, 0.0, 0.1 * DEG])
    table = const.with_overrides({"spin.kind": "table", "spin.table_t_s": [0.0, 500.0],
                                  "spin.table_omega_rad_s": [[DEG, 0.0, 0.1 * DEG]] * 2})
    a, b = wispsim.simulate(const), wispsim.simulate(table)
    np.testing.assert_allclose(b.root_moment, a.root_moment, rtol=1e-12)
    spin = const.with_overrides({"spin.kind": "spinup", "spin.rise_time_s": 60.0, "chain.modes": 2})
    fast, ref = wispsim.simulate(spin), wispsim.simulate(spin, method="reference")
    assert np.abs(fast.root_moment - ref.root_moment).max() < 1e-4 * ref.root_moment.max()


@pytest.mark.parametrize("name", ["fig1", "fig5"])
def test_slope_is_the_shapes_largest_slope(name):
    """The beam's validity measure against finite differences of its own deflected shape (samples
    l/32 apart, the exit at 0): the largest slope of the samples, within the differences' error."""
    r = wispsim.simulate(beam_of(name, **{"output.dt_s": 10.0}))
    x = np.column_stack([r.x_particles, np.zeros(len(r.t))])
    y = np.column_stack([r.y_particles, np.zeros(len(r.t))])
    differences = np.hypot(np.diff(x, axis=1), np.diff(y, axis=1)).max(axis=1) / r.sample_spacing
    moving = r.slope > 0.01 * r.slope.max()
    assert moving.sum() > 100
    np.testing.assert_allclose(np.arctan(differences[moving]), r.slope[moving], rtol=5e-5)  # measured 1.1e-5


def _textbook_modes(m: int, xi: np.ndarray):
    """The clamped-free modes written from the textbook (roots of cos b cosh b = -1 by brentq),
    signed so that phi_k(1) = +2: (beta, phi, phi') at xi."""
    from scipy.optimize import brentq

    beta = np.array([brentq(lambda b: math.cos(b) * math.cosh(b) + 1, (k - 0.5) * math.pi - 0.35,
                            (k - 0.5) * math.pi + 0.35, xtol=1e-15) for k in range(1, m + 1)])
    b, x = beta[None, :], xi[:, None]
    sigma = (np.cosh(beta) + np.cos(beta)) / (np.sinh(beta) + np.sin(beta))
    sign = (-1.0) ** np.arange(m)
    phi = sign * (np.cosh(b * x) - np.cos(b * x) - sigma * (np.sinh(b * x) - np.sin(b * x)))
    d1 = sign * b * (np.sinh(b * x) + np.sin(b * x) - sigma * (np.cosh(b * x) - np.cos(b * x)))
    return beta, sign, phi, d1


def test_elastic_root_moment_is_the_root_curvature_and_the_modal_damping_moment():
    """The modal-sum root moment (Eq. B10) against the textbook modes: (EJ y''(0), -EI x''(0)) with
    phi_k''(0) = 2 beta_k^2 (phi_k(1) = 2), plus the moment int s (damping force) ds of the modal
    damping 2 zeta Omega_k on the material velocity qdot + (l'/l) I1 q, I1 = int phi_k (1 - xi) phi_j'."""
    from wispsim.beam_modes import elastic_root_moment, matrices

    m, EI, EJ, rho, zeta = 3, 500.0, 800.0, 0.36, 0.04
    u, w = np.polynomial.legendre.leggauss(200)
    xi, w = 0.5 * (u + 1), 0.5 * w
    beta, sign, phi, d1 = _textbook_modes(m, xi)
    I1 = phi.T @ (w[:, None] * (1 - xi)[:, None] * d1)
    m1 = (w * xi) @ phi
    rng = np.random.default_rng(4)
    length, l_dot = np.array([12.0, 40.0]), np.array([0.05, -0.02])
    q, qd = rng.normal(size=(2, 2 * m)), rng.normal(size=(2, 2 * m)) * 0.1
    M1, M2 = elastic_root_moment(matrices(2 * m), length, EI, EJ, rho, zeta, q, qd, l_dot)
    for i in range(2):
        want = []
        for plane, stiff in ((1, EJ), (0, EI)):  # M1 from the y plane, M2 from the x plane
            Q, Qd = q[i, plane::2], qd[i, plane::2]
            curvature = (sign * 2 * beta**2 / length[i] ** 2) @ Q
            velocity = Qd + l_dot[i] / length[i] * I1 @ Q
            omega = beta**2 * math.sqrt(stiff / (rho * length[i] ** 4))
            damping = rho * length[i] ** 2 * (m1 * 2 * zeta * omega) @ velocity
            want.append(stiff * curvature + damping)
        np.testing.assert_allclose([M1[i], M2[i]], [want[0], -want[1]], rtol=1e-10)


def test_geometric_stiffness_is_the_axial_load_integrated_from_the_tip():
    """Eq. B4: the tension N(s) = rho int_s^l [(w1^2 + w2^2)(r + s') - l''] ds' (centrifugal load less the
    axial acceleration, summed from the free tip, here by quadrature) gives the geometric stiffness
    c1 S1 + c2 S2 with the textbook modes; an exit offset and an axial acceleration."""
    from wispsim.beam_modes import axial_load

    m, rho, r, ell, l_ddot = 3, 0.36, 0.8, 30.0, 0.02
    omega = np.array([[0.04, -0.03, 0.1]])
    u, w = np.polynomial.legendre.leggauss(200)
    xi, w = 0.5 * (u + 1), 0.5 * w
    perp2 = omega[0, 0] ** 2 + omega[0, 1] ** 2
    load = lambda s: rho * (perp2 * (r + s) - l_ddot)  # noqa: E731  per unit length, along b3
    N = np.array([(ell - s) * w @ load(s + (ell - s) * xi) for s in ell * xi])
    _, _, phi, d1 = _textbook_modes(m, xi)
    # per unit modal mass rho l: (1/(rho l)) int N (dphi/ds)^2 ds = (1/(rho l^2)) int N (dphi/dxi)^2 dxi
    want = (d1.T @ (w[:, None] * N[:, None] * d1)) / (rho * ell**2)
    c1, c2 = axial_load(omega, np.array([ell]), np.array([l_ddot]), r)
    bi = integrals(m)
    np.testing.assert_allclose(c1[0] * bi.S1 + c2[0] * bi.S2, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_spin_about_the_beam_axis_splits_each_frequency_by_the_spin():
    """A round boom spinning about its own axis b3 at w3: seen from B each bending frequency splits
    into |Omega_k - w3| and Omega_k + w3 (the whirl; gyroscopic 2 w3 and centrifugal -w3^2 terms of
    Eq. B5), Omega_k = beta_k^2 sqrt(EI/(rho l^4)) with the textbook roots."""
    length = 50.0
    sc = wispsim.Scenario.from_dict({"model": "continuum", "chain": {"modes": 6},
                                     "deployment": {"operation": "fixed", "initial_length_m": length, "hold_s": 10.0}})
    EI, EJ = sc.bending_stiffness
    rho = sc.boom["mass_per_length_kg_m"]
    beta = _textbook_modes(3, np.zeros(1))[0]
    Om = beta**2 * math.sqrt(EI / (rho * length**4))
    w3 = 0.6 * Om[0]
    f = spinning_frequencies(sc.with_overrides({"spin.omega_rad_s": [0.0, 0.0, w3]}), length)
    assert EI == EJ
    np.testing.assert_allclose(f["spinning"], np.sort(np.concatenate([Om - w3, Om + w3])), rtol=1e-9)


@pytest.mark.parametrize("modes", [4, 2])
def test_the_beams_steps_are_the_phase_rule_at_the_shorter_end_of_each_output_gap(modes):
    """The fast path's step nodes: each output gap split into the fewest equal steps within
    min(1 s, l^2 min(4 rad / Omega_hat, 1 rad / Omega_1)) while the length changes (l the shorter of
    the gap's two lengths; Omega_hat, Omega_1 the fastest and the first kept mode at 1 m, beta^2
    sqrt(EJ / rho) and beta_1^2 sqrt(EI / rho) from the textbook roots; the fastest mode's term binds
    with two modes per plane, the first mode's with one), into 1 s steps in the hold. A slow extrusion
    (the profile written again in the truth), where the length timescale never binds. Made afresh,
    the grid divides by l_dot = 0 (at rest, in the hold) without a warning."""
    sc = _short([DEG, 0.0, 0.1 * DEG]).with_overrides({"chain.modes": modes})
    beam.SHARED_STEPS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nodes = beam.Prepared(wispsim.inputs.ScenarioInputs(sc)).step_nodes()
    EI, EJ, rho = sc.boom["EI_Nm2"], sc.boom["EJ_Nm2"], sc.boom["mass_per_length_kg_m"]
    beta = _textbook_modes(modes // 2, np.zeros(1))[0]
    omega_hat, omega_1 = beta[-1] ** 2 * math.sqrt(EJ / rho), beta[0] ** 2 * math.sqrt(EI / rho)
    length = ec.smooth_profile(15.0, 30.0, 150.0)
    t_out = np.arange(0.0, 171.0)
    assert np.all(np.isin(t_out, nodes))
    for a, b in zip(t_out[:-1], t_out[1:]):
        shorter = min(length(a)[0], length(b)[0])
        cap = min(1.0, shorter**2 * min(4.0 / omega_hat, 1.0 / omega_1)) if a < 150.0 else 1.0
        inside = nodes[(nodes >= a) & (nodes <= b)]
        assert len(inside) - 1 == math.ceil((b - a) / cap - 1e-9), (a, cap)
        assert np.allclose(np.diff(inside), (b - a) / (len(inside) - 1), rtol=0, atol=1e-12)


def test_the_beams_reference_path_hands_its_method_to_scipy_and_names_a_failure():
    """An unknown method reaches scipy's refusal, and the beam's own refusal names the two it has
    (whole message); inputs that turn NaN after 5 s make scipy give up in the first segment (0 to
    the deployment's end, 150 s): the segment and scipy's reason, whole."""
    sc = _short([DEG, 0.0, 0.1 * DEG]).with_overrides({"chain.modes": 2})
    prep = beam.Prepared(wispsim.inputs.ScenarioInputs(sc))
    with pytest.raises(ValueError, match="^`method` must be one of"):
        beam.reference(prep, method="no such method")
    with pytest.raises(ValueError, match=r"^method must be 'fast' or 'reference', not 'magnus'$"):
        beam.simulate(prep.base, method="magnus")
    clean = prep.system
    prep.system = lambda t, steady=False: tuple(x * (np.nan if t[0] > 5.0 else 1.0) for x in clean(t, steady))
    message = "reference integration failed (0..150 s): Required step size is less than spacing between numbers."
    with pytest.raises(beam.DivergenceError, match="^" + re.escape(message) + "$"):
        beam.reference(prep)


def test_the_beams_steady_spin_start_is_the_equilibrium_under_the_spin_at_t0(monkeypatch):
    """Under a spin table that changes in all three components from t = 0 on (omega_dot(0) != 0), the
    beam starts where the truth's generalized forces vanish for the deflection held still under
    omega(0) held steady (tests/truths/beam_inertia_moment.py); a beam with no unique equilibrium
    (its K made singular: no valid input makes it exactly so) is refused with the reason and the way
    out."""
    from truths import beam_inertia_moment as truth

    EI, EJ, rho, r, ell, modes = 4.4e4, 6.0e4, 0.3644, 1.0, 40.0, 4
    w0, wd = np.array([0.02, -0.01, 0.015]), np.array([0.002, 0.001, -0.003])
    t = [0.0, 10.0, 20.0]
    sc = wispsim.Scenario.from_dict({
        "model": "continuum", "initial_state": "steady_spin",
        "boom": {"EI_Nm2": EI, "EJ_Nm2": EJ, "mass_per_length_kg_m": rho},
        "chain": {"modes": modes, "exit_offset_m": r},
        "spin": {"kind": "table", "table_t_s": t, "table_omega_rad_s": [[float(v) for v in w0 + ti * wd] for ti in t]},
        "deployment": {"operation": "fixed", "initial_length_m": ell, "hold_s": 20.0}})
    prep = beam.Prepared(wispsim.inputs.ScenarioInputs(sc))
    q = prep.initial_state()[:modes]
    beta = truth.cantilever_betas(modes // 2)

    def forces(q):
        held = [lambda tau, a=q[plane::2]: a for plane in (0, 1)]
        F = truth.generalized_forces(beta, *held, lambda tau: ell, lambda tau: w0, lambda tau: np.zeros(3), r, rho,
                                     EI, EJ, (np.zeros(modes // 2),) * 2, 0.0)
        return np.concatenate(F)

    # the load at rest and the part linear in the deflection (odd in it: the truth's second-order
    # terms, 4e-7 of the load here, cancel)
    load = forces(np.zeros(modes))
    residual = load + 0.5 * (forces(q) - forces(-q))
    assert np.abs(load).max() > 0 and np.abs(q).max() > 0
    # measured 4.1e-11 of the load; the spin's rate at t = 0 taken in (not held) moves it 6.6
    assert np.abs(residual).max() < 1.5e-10 * np.abs(load).max(), np.abs(residual).max() / np.abs(load).max()
    clean = beam.system

    def singular(*args):
        K, D, f = clean(*args)
        return 0 * K, D, f

    monkeypatch.setattr(beam, "system", singular)
    with pytest.raises(wispsim.SimulationError, match=r"^no steady-spin equilibrium at t = 0 \(the spun beam is singular\); "
                                                   r"use initial_state = rest_undeformed$"):
        prep.initial_state()


# --- the fast path's parts, each against its own definition ----------------------------------
def test_the_beams_interpolated_step_propagators_are_each_steps_own():
    """Along its smooth pieces the beam's fast path interpolates the step propagators from steps
    that start between two of the run's steps: with 0.5 s and shorter steps, a spin about two axes
    and a smooth extrusion, each distinct step's propagator is its own Magnus-4 exponential of
    Eq. B5 at the step's Gauss points (times from the step grid, not from the interpolation's
    fractional positions), and the pieces are interpolated: nodes at wrong times fail every
    piece's check, and each step is then exponentiated alone (exact, and several times slower)."""
    from wispsim.inputs import ScenarioInputs
    from wispsim.integrate import GAUSS, exponentials, magnus_exponents
    from wispsim.propagators import SmoothPropagators

    sc = wispsim.Scenario.from_dict({
        "model": "continuum", "chain": {"modes": 4},
        "spin": {"kind": "spinup", "omega_rad_s": [0.02, 0.01, 0.0], "rise_time_s": 200.0},
        "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 30.0, "profile": "smooth",
                       "duration_s": 300.0, "hold_s": 0.0},
        "output": {"dt_s": 0.5}})
    prep = beam.Prepared(ScenarioInputs(sc))
    grid = prep.steps()
    propagators = SmoothPropagators(beam.step_exponents([prep], grid), grid.t0, grid.h, pieces=grid.pieces)
    assert len(propagators.starts) > 5 and len(np.unique(grid.h)) > 1  # interpolated, steps of several lengths
    gauss = np.concatenate([grid.t0 + GAUSS[0] * grid.h, grid.t0 + GAUSS[1] * grid.h])
    A = prep.augmented(prep.scalars(prep.time_functions(gauss)))
    own = exponentials(magnus_exponents(A[: len(grid.h)], A[len(grid.h) :], grid.h))
    off = np.abs(propagators(0, len(grid.h))[:, 0] - own) / np.abs(own).max(axis=0).clip(1e-300)
    # measured 5.9e-12 of each entry's largest size (the pieces' checks allow 1e-11)
    assert off.max() < 2e-11, off.max()


def test_the_beams_slope_is_the_same_under_the_mirrored_spin():
    """Spin about b1 only: omega_1 -> -omega_1 flips the y-plane's forcing (Eq. B5's f_y ~ omega_1)
    and keeps its stiffness (~ omega_1^2), so the deflection changes sign and the slope's size
    (the validity measure) does not: at every output, the fast path's largest slope of the run
    deflected to -y equals the one deflected to +y."""
    up = wispsim.simulate(beam_of("fig1"))
    down = wispsim.simulate(beam_of("fig1", **{"spin.omega_rad_s": [-DEG, 0.0, 0.0]}))
    assert up.tip_y.max() > 0.5 and down.tip_y.min() < -0.5
    np.testing.assert_allclose(down.tip_y, -up.tip_y, rtol=0, atol=1e-12 * np.abs(up.tip_y).max())
    np.testing.assert_allclose(down.link_rotation, up.link_rotation, rtol=1e-12, atol=1e-15)
    assert down.summary["peak_link_rotation_rad"] == pytest.approx(up.summary["peak_link_rotation_rad"], rel=1e-12)


def test_a_beam_result_says_what_it_is():
    """The fast path's Result names its model and method, has no links (link length 0, the shape's
    SHAPE_SAMPLES points spaced l / n) and no stage switches; the reference path's says so too."""
    sc = beam_of("fig1", **{"deployment.hold_s": 10.0})
    for method in ("fast", "reference"):
        r = wispsim.simulate(sc, method=method) if method == "reference" else wispsim.simulate(sc)
        assert (r.model, r.method) == ("continuum", method)
        assert r.link_length == 0.0 and r.switch_times.shape == (0,)
        assert np.all(r.n_links == beam.SHAPE_SAMPLES)
        np.testing.assert_allclose(r.sample_spacing, r.length / beam.SHAPE_SAMPLES, rtol=1e-15)
