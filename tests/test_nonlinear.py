"""The fully nonlinear chain (wispsim.models.nonlinear).

What is checked, and against what:
- accelerations at random, strongly deflected states against the independent dense minimal-
  coordinate Lagrangian of tests/truths/exact_chain.py (complex-step spring gradient, dense mass
  matrix): a different formulation from the link-tension (tridiagonal) one under test;
- small-deflection limits: joint rotations -> (x_i - 2x_{i+1} + x_{i+2})/L, the Jacobian at the
  straight chain -> [[0, I], [-M^-1 K, -M^-1 C]], damping -> 2 zeta Omega on every mode;
- the Jacobi integral T2 - T0 + V (fixed length, constant spin, no damping) from a deflected start;
- exact state transfer at stage switches; the steady-spin equilibrium;
- the time integrator against scipy's DOP853;
- agreement with the linear model with all 2n modes (the project's linear core, Eqs. 18-32), and
  a difference that shrinks quadratically with the spin rate;
- Result fields as for the linear model.
"""

from __future__ import annotations

import math
import re
import time
import warnings
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import wispsim
from wispsim.deployment import plan
from wispsim.inputs import ScenarioInputs
from wispsim.models import chain as linear_chain
from wispsim.models.nonlinear import (Model, NonlinearError, Stage, _Exponential, _g_and_p, _phi123, _quantise,
                                      modal_eigensystem, simulate_nonlinear, switch_state)
from wispsim.scenario import Scenario

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import exact_chain as ec
except ImportError:  # tests is a package
    from tests.truths import exact_chain as ec

RHO, EI, EJ = 0.3644, 500.0, 800.0


def fixed_scenario(n, L, omega, zeta=0.0, hold=10.0, dt=0.5, EIx=EI, EJy=EJ, initial="rest_undeformed"):
    """A fixed-length chain with n free particles (d = r + L) under a constant spin."""
    return Scenario.from_dict({
        "initial_state": initial,
        "boom": {"EI_Nm2": EIx, "EJ_Nm2": EJy, "mass_per_length_kg_m": RHO},
        "chain": {"link_length_m": L, "modes": 2, "damping_ratio": zeta},
        "spin": {"kind": "constant", "omega_rad_s": list(omega)},
        "deployment": {"operation": "fixed", "initial_length_m": (n + 1) * L, "hold_s": hold},
        "output": {"dt_s": dt},
    })


def all_modes(sc: Scenario) -> Scenario:
    """The same scenario for the linear core with all 2n modes at every stage.

    The validator caps chain.modes (<= 16 and <= 2 n at the shortest stage); the modal tables
    themselves accept nu up to 2 n_max, leaving zero columns where a stage has fewer modes, which
    is the linear model with all 2n modes of each stage. Built without the validator on purpose.
    """
    d = sc.to_dict()
    d["chain"]["modes"] = 2 * plan(d["deployment"], d["chain"]["link_length_m"]).n_max
    return Scenario(d)


def linear_all_modes(sc: Scenario, method: str = "fast"):
    """The linear chain model itself on ``all_modes(sc)`` (wispsim.simulate would re-validate the
    scenario for the continuous beam's peaks, and the validator caps chain.modes)."""
    return linear_chain.simulate(ScenarioInputs(all_modes(sc)), method)


def peak_rel(a, b):
    return abs(np.max(np.abs(a)) - np.max(np.abs(b))) / np.max(np.abs(b))


def series_rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


# ------------------------------------------------------------------------------------ exact EOM
@pytest.mark.parametrize("n", [1, 2, 3, 8])
def test_accelerations_match_dense_lagrangian(n):
    """Tridiagonal link-tension accelerations == dense minimal-coordinate Lagrange equations."""
    rng = np.random.default_rng(n)
    L = 1.7
    st = Stage.build(n, RHO, EI, EJ, L, 0.05)  # damped, its damping switched off: the truth has none
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ch.omega_ref
    worst = 0.0
    for _ in range(5):
        u = rng.normal(size=2 * n) * 0.12 * L  # link rotations up to ~0.3 rad
        ud = rng.normal(size=2 * n) * 0.3 * L * Os
        w = rng.normal(size=3) * Os
        wd = rng.normal(size=3) * Os**2
        d, dd, ddd = 0.6, 0.2 * L * Os, -0.3 * L * Os**2
        inp = ec.Inputs(lambda t: w, lambda t: wd, lambda t: d, lambda t: dd, lambda t: ddd)
        ref = ec.accelerations(ch, u, ud, 0.0, inp)
        got = st.rhs(np.concatenate([u, ud]), w, wd, d, dd, ddd, damping=False)[2 * n:]
        worst = max(worst, np.max(np.abs(got - ref)) / np.max(np.abs(ref)))
        assert st.potential(u) == pytest.approx(float(ec.potential(ch, u[None])[0]), rel=1e-13)
        r, rd, _, _ = st.positions(u, ud, d, dd)  # the exact kinematics (axial rates from the links)
        r_ref, rd_ref, _, _ = ec._kinematics(ch, u[None], ud[None], np.array([d]), np.array([dd]))
        assert np.allclose(r, r_ref[0], rtol=0, atol=1e-14 * L)
        assert np.allclose(rd, rd_ref[0], rtol=0, atol=1e-14 * L * Os)
    assert worst < 6e-15  # measured 1.5e-15 (n = 8): the two formulations agree to round-off


def test_a_folded_link_is_refused():
    """A link at 90 degrees to the b3 axis (or beyond) is no chain: the kinematics and the equations of
    motion raise a NonlinearError that says so; a short link just short of it is still a chain."""
    for n, L in ((1, 0.5), (3, 2.0)):
        st = Stage.build(n, RHO, EI, EJ, L, 0.0)
        for reach in (1.0, 1.2):
            u = np.zeros(2 * n)
            u[n - 1] = reach * L  # the root link P_n P_(n+1) lies along b1
            message = (r"^a link turned 90 degrees to the b3 axis: the chain folded "
                       r"\(far outside the range of any beam model\)$")
            with pytest.raises(NonlinearError, match=message):
                st.potential(u)
            with pytest.raises(NonlinearError, match=message):
                st.rhs(np.concatenate([u, np.zeros(2 * n)]), np.zeros(3), np.zeros(3), 1.0, 0.0, 0.0)
        u = np.zeros(2 * n)
        u[n - 1] = 0.9 * L
        assert np.isfinite(st.potential(u))
        y = np.concatenate([u, np.zeros(2 * n)])
        assert np.all(np.isfinite(st.rhs(y, np.zeros(3), np.zeros(3), 1.0, 0.0, 0.0)))


def test_a_folding_run_is_reported_as_a_failed_simulation_not_a_crash(tmp_path, capsys):
    """Fig. 2 extruded in 28 s folds the exact chain: the CLI says so in one line (exit status 1),
    as for any failed run, with no traceback and no output file."""
    from wispsim.cli import main

    out = tmp_path / "run.csv"
    assert main(["run", "fig2", "--set", "model=nonlinear", "--set", "deployment.duration_s=28",
                 "--out", str(out)]) == 1
    assert capsys.readouterr().err == ("wispsim: simulation failed: a link turned 90 degrees to the b3 axis: the "
                                       "chain folded (far outside the range of any beam model)\n")
    assert not out.exists()


def test_damping_is_modal_on_every_mode_and_matches_reference():
    n, L = 6, 1.3
    zeta = list(np.linspace(0.02, 0.13, 2 * n))  # x1, y1, x2, y2, ...
    st = Stage.build(n, RHO, EI, EJ, L, zeta)
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    C = ec.damping_matrix(ch, zeta)
    assert np.allclose(st.Cx, C[:n, :n], rtol=0, atol=1e-12 * np.abs(C).max())
    assert np.allclose(st.Cy, C[n:, n:], rtol=0, atol=1e-12 * np.abs(C).max())
    for plane, (Om, Phi, z) in enumerate(st.modes):
        Cp = st.Cx if plane == 0 else st.Cy
        assert np.allclose(Phi.T @ Cp @ Phi, np.diag(2 * z * Om), atol=1e-10 * Om.max())
    assert np.allclose(st.modes[0][2], zeta[0::2]) and np.allclose(st.modes[1][2], zeta[1::2])
    for given, zx, zy in (([0.02, 0.07], [0.02] * n, [0.07] * n),  # x1, y1: every mode of each plane
                          ([0.02, 0.07, 0.03], [0.02] + [0.03] * (n - 1), [0.07] * n)):  # beyond: the plane's last
        st = Stage.build(n, RHO, EI, EJ, L, given)
        assert np.array_equal(st.modes[0][2], zx) and np.array_equal(st.modes[1][2], zy)


def test_small_deflection_limits():
    """Joint rotations -> (x_i - 2x_{i+1} + x_{i+2})/L; Jacobian at rest -> [[0, I], [-M^-1 K, -M^-1 C]]."""
    n, L = 5, 2.0
    st = Stage.build(n, RHO, EI, EJ, L, 0.05)
    rng = np.random.default_rng(3)
    u = rng.normal(size=2 * n) * 1e-5 * L
    lk, _ = st.links(u[:n], u[n:], np.zeros(n), np.zeros(n))
    tx, ty = st.joint_rotations(lk)
    Cop = np.eye(n) - 2 * np.eye(n, k=1) + np.eye(n, k=2)
    assert np.allclose(tx, Cop @ u[:n] / L, rtol=1e-8, atol=0)
    assert np.allclose(ty, Cop @ u[n:] / L, rtol=1e-8, atol=0)
    # Jacobian of the exact right-hand side at the straight chain, no spin, fixed d
    N = 4 * n
    J = np.empty((N, N))
    h = 1e-7 * L
    args = (np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0)
    for j in range(N):
        e = np.zeros(N)
        e[j] = h
        J[:, j] = (st.rhs(e, *args) - st.rhs(-e, *args)) / (2 * h)
    Jl = st.linear_jacobian()
    assert np.max(np.abs(J - Jl)) < 1e-6 * np.max(np.abs(Jl))
    lam, V, Vi = modal_eigensystem(st)
    assert np.max(np.abs(V @ Vi - np.eye(N))) < 1e-12
    assert np.max(np.abs(Jl @ V - V * lam)) < 1e-12 * np.max(np.abs(Jl))


def _p_series(w: float) -> float:
    """p(w) = (1 - arctan(sqrt w)/sqrt w)/w = sum_k (-1)^k w^k/(2k + 3), summed in exact fractions
    (w < 0.6: 140 terms, remainder below 1e-31)."""
    W = Fraction(w)
    return float(sum(Fraction((-1) ** k, 2 * k + 3) * W**k for k in range(140)))


def test_joint_rotation_factor_is_the_arctangent():
    """g(w) = arctan(sqrt w)/sqrt w and p(w) = (1 - g)/w (the finite joint rotation, docs/nonlinear.md)
    against math.atan and the arctangent's series summed exactly, on both sides of the switch to the
    series at w = 1e-3 and across it (a coefficient of the series one off changes p by 2e-14 there)."""
    below = np.array([0.0, 1e-9, 2e-4, 7e-4, 9.99e-4])
    above = np.array([1e-3, 2e-3, 0.05, 0.3, 0.55])
    for w in (below, above, np.concatenate([below, above])):
        g, p = _g_and_p(w)
        sq = np.sqrt(np.maximum(w, 1e-300))
        g_atan = np.where(w > 0, np.arctan(sq) / sq, 1.0)
        p_exact = np.array([_p_series(float(v)) for v in w])
        assert np.allclose(g, g_atan, rtol=1e-15, atol=0)
        assert np.allclose(g, 1.0 - w * p_exact, rtol=1e-15, atol=0)
        series = w < 1e-3  # p by the series: to round-off; by (1 - g)/w: g's round-off over w
        assert np.allclose(p[series], p_exact[series], rtol=1e-15, atol=0)
        assert np.allclose(p[~series], p_exact[~series], rtol=0, atol=4e-16 / w[~series].clip(max=1.0))
    g, p = _g_and_p(np.array([4.0, 25.0]))  # beyond the series' radius: only the arctangent
    assert np.allclose(g, [math.atan(2.0) / 2.0, math.atan(5.0) / 5.0], rtol=1e-15, atol=0)
    assert np.allclose(p, (1.0 - g) / np.array([4.0, 25.0]), rtol=1e-15, atol=0)


# ------------------------------------------------------------------------------------ invariants
def _deflected_chain():
    n, L = 3, 4.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = np.array([0.35, -0.25, 0.3]) * Os
    T = 2 * math.pi / Os
    sc = fixed_scenario(n, L, omega, zeta=0.0, hold=2 * T, dt=T / 20)
    u0 = np.array([0.5, 0.25, 0.08, -0.3, -0.15, -0.05]) * L  # tip link ~0.25 rad
    ud0 = np.array([0.1, -0.05, 0.02, 0.2, 0.0, -0.03]) * L * Os
    return n, L, omega, T, sc, np.concatenate([u0, ud0])


def _jacobi(m, n, omega, d, Y):
    st = m.stage(n)
    H = np.array([st.jacobi_integral(y[:2 * n], y[2 * n:], omega, d) for y in Y])
    kin = np.array([0.5 * np.sum(np.concatenate([st.m, st.m]) * y[2 * n:] ** 2) for y in Y])
    return H, kin


def test_jacobi_integral_conserved_from_a_large_deflection():
    """Fixed length, constant (3-component) spin, no damping: the equations of motion conserve
    T2 - T0 + V (checked with scipy's DOP853 at rtol 1e-10, so that only the model is on trial)."""
    n, L, omega, T, sc, y0 = _deflected_chain()
    t = np.linspace(0.0, T, 21)
    m = Model(sc, method="DOP853", rtol=1e-10)
    Y = m.propagate(y0, n, t)
    H, kin = _jacobi(m, n, omega, L, Y)
    assert np.ptp(kin) > 0.3 * kin.max()  # energy really moves between kinetic and potential
    assert np.max(np.abs(H - H[0])) < 2e-9 * kin.max()  # measured 4.8e-10
    # ... and the state is genuinely nonlinear: the exact linearisation's acceleration differs
    lin = Model(sc, linearised=True)
    f_nl, f_lin = m.deriv(0.0, y0, n), lin.deriv(0.0, y0, n)
    assert np.max(np.abs(f_nl - f_lin)) > 0.01 * np.max(np.abs(f_nl))  # ~3 %


def test_jacobi_integral_with_the_production_integrator():
    """The default exponential integrator keeps the Jacobi integral to its tolerance."""
    n, L, omega, T, sc, y0 = _deflected_chain()
    t = np.linspace(0.0, 0.5 * T, 11)
    m = Model(sc, tol=1e-5, linearisation="fd")
    Y = m.propagate(y0, n, t)
    assert np.array_equal(Y[0], y0)  # the given state, not its round trip through the eigenbasis
    H, kin = _jacobi(m, n, omega, L, Y)
    assert np.max(np.abs(H - H[0])) < 1e-6 * kin.max()  # measured 2.8e-7


def test_switch_state_is_exact():
    """Extrusion: every particle keeps its position and velocity, the new one sits on the axis.
    Retraction: the others keep theirs, P_n's lateral state is dropped."""
    n, L, r = 4, 1.5, 0.3
    rng = np.random.default_rng(7)
    y = np.concatenate([rng.normal(size=2 * n) * 0.1 * L, rng.normal(size=2 * n) * 0.1])
    w, wd, d_dot = np.array([0.02, 0.01, 0.03]), np.zeros(3), 0.13
    old, new = Stage.build(n, RHO, EI, EJ, L, 0.0), Stage.build(n + 1, RHO, EI, EJ, L, 0.0)
    _, RR0, _ = old.core(y, w, wd, r + L, d_dot, 0.0)
    y1 = switch_state(y, n, n + 1)
    _, RR1, _ = new.core(y1, w, wd, r, d_dot, 0.0)
    assert np.allclose(RR1[:, :n], RR0, rtol=0, atol=1e-14)
    assert np.allclose(RR1[:, n], [0, 0, r + L, 0, 0, d_dot], rtol=0, atol=1e-14)
    y2 = switch_state(y, n, n - 1)
    assert y2.size == 4 * (n - 1)
    assert np.array_equal(y2.reshape(4, n - 1), y.reshape(4, n)[:, :-1])
    with pytest.raises(ValueError, match="^a switch changes n by one, not 4 -> 6$"):
        switch_state(y, n, n + 2)


def test_root_moment_is_eq52_of_the_exact_chain():
    """Eq. 52 exact, (r_k - r b3) x m_k a_k summed, against the truth's (dense Lagrangian
    accelerations, its own kinematics) at strongly deflected, moving states with all three spin
    components and an exit offset; the third component (about b3) included. The stage is damped
    (zeta = 0.08): the truth's accelerations get the damping's generalised force -C udot through its
    dense mass matrix M(u) = diag(m) + Jz^T diag(m) Jz."""
    n, L, r, zeta = 4, 1.7, 0.45, 0.08
    st = Stage.build(n, RHO, EI, EJ, L, zeta)
    ch = ec.ChainParams(n, L, RHO, EI, EJ, r)
    C = ec.damping_matrix(ch, zeta)
    Os = ch.omega_ref
    rng = np.random.default_rng(21)
    for _ in range(3):
        u = rng.normal(size=2 * n) * 0.12 * L
        ud = rng.normal(size=2 * n) * 0.3 * L * Os
        w, wd = rng.normal(size=3) * Os, rng.normal(size=3) * Os**2
        d, dd, ddd = r + 0.6, 0.2 * L * Os, -0.3 * L * Os**2
        inp = ec.Inputs(lambda t: w, lambda t: wd, lambda t: d, lambda t: dd, lambda t: ddd)
        Jz = ec._kinematics(ch, u[None], ud[None], np.array([d]), np.array([dd]))[2][0]
        M = np.diag(np.concatenate([ch.m, ch.m])) + Jz.T @ (ch.m[:, None] * Jz)
        udd = ec.accelerations(ch, u, ud, 0.0, inp) - np.linalg.solve(M, C @ ud)
        want = ec.root_moment_exact(ch, 0.0, u, ud, udd, inp)[0]
        got = st.root_moment(np.concatenate([u, ud]), w, wd, d, dd, ddd, r)
        assert np.max(np.abs(got - want)) < 1e-12 * np.max(np.abs(want))


def test_steady_spin_is_the_nonlinear_equilibrium():
    n, L = 5, 2.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = [0.3 * Os, 0.0, 0.3 * Os]  # a spin component along the beam: centrifugal load across it
    sc = fixed_scenario(n, L, omega, zeta=0.05, hold=20.0, initial="steady_spin")
    m = Model(sc)
    u = m.steady_state(0.0, n)
    st = m.stage(n)
    acc = st.rhs(np.concatenate([u, np.zeros(2 * n)]), np.array(omega), np.zeros(3), L, 0.0, 0.0)[2 * n:]
    assert np.max(np.abs(u)) > 0.05 * L  # a large deflection: the nonlinear equilibrium matters
    assert np.max(np.abs(acc)) < 1e-9 * Os**2 * L
    lin = Model(sc, linearised=True).steady_state(0.0, n)
    assert np.max(np.abs(lin - u)) > 1e-3 * np.max(np.abs(u))  # and it is not the linear one
    r = simulate_nonlinear(sc)
    assert np.max(np.abs(r.tip_x - u[0])) < 1e-8 * abs(u[0])  # it stays there


# ------------------------------------------------------------------------------------ integrator
def test_exponential_integrator_matches_dop853_across_a_switch():
    sc = wispsim.preset("fig1")
    t = np.arange(0.0, 46.0, 1.0)  # stage n = 3, the switch at 37.6 s, then n = 4
    ref = Model(sc, method="DOP853", rtol=1e-10)
    fast = Model(sc, tol=1e-7)
    r_ref = ref.outputs(*ref.integrate(t))
    r_fast = fast.outputs(*fast.integrate(t))
    assert list(r_fast.n_links[[0, -1]]) == [3, 4]
    assert series_rel(r_fast.tip_y, r_ref.tip_y) < 3e-8  # measured 7.2e-9
    assert series_rel(r_fast.root_moment, r_ref.root_moment) < 3e-7  # measured 6.9e-8


def test_fig1_cost_is_bounded():
    """Fig. 1 (L = 5 m, 27 switches, 1990 s) takes ~14k right-hand-side evaluations (a few seconds);
    a deterministic count, unlike wall time on a shared machine.  (Its response is checked against
    the linear model with all modes in test_paper_cases_agree_with_linear_all_modes.)"""
    r = simulate_nonlinear(wispsim.preset("fig1"))
    assert r.solver_stats["rhs_evaluations"] < 20_000


# ------------------------------------------------------------------------------------ vs linear model
@pytest.fixture(scope="module")
def fig4_l10():
    return wispsim.preset("fig4").with_overrides({"chain.link_length_m": 10.0})


def test_spinup_agrees_with_linear_all_modes(fig4_l10):
    nl = wispsim.simulate(fig4_l10.with_overrides({"model": "nonlinear"}))
    lin = linear_all_modes(fig4_l10)
    for a, b in ((nl.tip_y, lin.tip_y), (nl.root_moment, lin.root_moment)):  # measured: the nonlinear
        assert peak_rel(a, b) < 5e-5  # effect, 1.3e-5 (tip), 5.5e-6 (M)
        assert series_rel(a, b) < 5e-5  # 1.5e-5, 7.6e-6


def test_linear_difference_shrinks_quadratically_with_spin(fig4_l10):
    w = fig4_l10.spin["omega_rad_s"][0]
    diffs = []
    for s in (4.0, 2.0, 1.0):
        sc = fig4_l10.with_overrides({"spin.omega_rad_s": [s * w, 0.0, 0.0]})
        nl = simulate_nonlinear(sc, tol=1e-6)
        lin = linear_all_modes(sc)
        diffs.append(series_rel(nl.tip_y, lin.tip_y))
    ratios = np.array(diffs[:-1]) / np.array(diffs[1:])
    assert diffs[0] < 1e-3  # measured 2.3e-4
    assert np.all((ratios > 3.8) & (ratios < 4.2)), (diffs, ratios)  # measured 3.988, 3.997


@pytest.mark.parametrize("operation", ["extrude", "retract"])
def test_short_deployment_agrees_with_linear_all_modes(operation):
    """Extrusion 15 -> 50 m / retraction 50 -> 15 m at 1 deg/s: six stage switches each way."""
    base = wispsim.preset("fig1" if operation == "extrude" else "fig2")
    key = "deployment.final_length_m" if operation == "extrude" else "deployment.initial_length_m"
    sc = base.with_overrides({key: 50.0, "deployment.hold_s": 100.0})
    nl = simulate_nonlinear(sc)
    lin = linear_all_modes(sc)
    assert len(nl.switch_times) == 6
    for a, b in ((nl.tip_y, lin.tip_y), (nl.root_moment, lin.root_moment)):  # measured at most
        assert peak_rel(a, b) < 5e-5  # 1.3e-5 (retraction, M)
        assert series_rel(a, b) < 6e-5  # 1.8e-5 (retraction, M)


def test_linearised_mode_is_the_linear_model(fig4_l10):
    """Model(linearised=True) integrates the exact linearisation of the same chain: it reproduces the
    linear core (all modes, DOP853 reference path) -- so the calibration compares like with like."""
    sc = fig4_l10.with_overrides({"deployment.hold_s": 300.0})
    m = Model(sc, linearised=True, tol=1e-7)
    mine = m.outputs(*m.integrate())
    ref = linear_all_modes(sc, method="reference")
    assert series_rel(mine.tip_y, ref.tip_y) < 5e-10  # measured 1.1e-10
    assert series_rel(mine.root_moment, ref.root_moment) < 2e-9  # measured 5.6e-10


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig4", "fig1"])
def test_paper_cases_agree_with_linear_all_modes(name):
    """The paper's Fig. 4 (n = 29, 58 modes) and Fig. 1 (n = 3..29) against the linear core with all
    2n modes per stage: peaks within 1e-4 (the nonlinear effect is ~1e-5 here)."""
    sc = wispsim.preset(name)
    nl = simulate_nonlinear(sc)
    lin = linear_all_modes(sc)
    for a, b in ((nl.tip_y, lin.tip_y), (nl.root_moment, lin.root_moment)):
        assert peak_rel(a, b) < 1e-4
        assert series_rel(a, b) < 1e-2


# ------------------------------------------------------------------------------------ Result
def test_result_has_the_linear_models_fields():
    sc = wispsim.preset("fig1").with_overrides({"deployment.final_length_m": 30.0, "deployment.hold_s": 20.0,
                                                "model": "nonlinear"})
    r = wispsim.simulate(sc)
    lin = wispsim.simulate(sc.with_overrides({"model": "linear"}))
    assert r.model == "nonlinear" and r.method == "nonlinear"
    T = len(lin.t)
    assert np.array_equal(r.t, lin.t) and np.array_equal(r.n_links, lin.n_links)
    assert np.allclose(r.length, lin.length) and np.allclose(r.d, lin.d)
    assert r.q.shape == (T, 0) and r.qdot.shape == (T, 0)
    n_max = plan(sc.deployment, sc.chain["link_length_m"]).n_max
    assert r.x_particles.shape == r.y_particles.shape == (T, n_max)
    assert np.array_equal(np.isnan(r.y_particles), np.isnan(lin.y_particles[:, :n_max]))
    assert r.omega.shape == (T, 3) and np.array_equal(r.switch_times, lin.switch_times)
    assert r.deployment_duration == lin.deployment_duration and r.link_length == lin.link_length
    assert r.exit_offset == lin.exit_offset and np.array_equal(r.omega, lin.omega)
    assert np.array_equal(r.tip_y, r.y_particles[:, 0])
    s = r.summary
    assert s["model"] == "nonlinear" and np.isfinite(s["peak_root_moment_Nm"])
    shape = r.shape(len(r.t) - 1)
    link = np.linalg.norm(np.diff(shape, axis=0), axis=1)
    assert np.allclose(link, r.link_length)


# ------------------------------------------------------------------------------------ solver paths
def _spinup_chain(n=3, L=4.0, zeta=0.0):
    """A fixed-length chain spun up by Eq. 33 over two periods, and the same inputs written by the
    truth model (its own Eq. 33; d = r + L)."""
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    w = np.array([0.35, -0.25, 0.3]) * Os
    rise = 4 * math.pi / Os
    raw = fixed_scenario(n, L, w, zeta=zeta, hold=2 * rise).to_dict()
    raw["spin"].update(kind="spinup", rise_time_s=rise)
    sc = Scenario.from_dict(raw)
    omega, omega_dot = ec.spinup(w, rise)
    d = sc.chain["exit_offset_m"] + L
    return ch, Os, sc, ec.Inputs(omega, omega_dot, lambda t: d, lambda t: 0.0, lambda t: 0.0), rise


def test_calibration_mode_is_the_exact_linearisation_and_counts_its_evaluations():
    """Model(linearised=True) (the calibration mode) against the truth's linearisation of the exact
    chain about the straight configuration, at two times of a spin-up (a value kept for another time
    would show): a deflected state (deflections of twice the link: the model is linear), a state
    that moves without deflection, and rest; ``n_rhs`` counts the right-hand sides it evaluated."""
    n, L = 3, 4.0
    ch, Os, sc, inputs, rise = _spinup_chain(n, L)
    m = Model(sc, linearised=True)
    st = m.stage(n)
    calls = []
    exact_rhs = st.rhs
    st.rhs = lambda *a, **k: calls.append(1) or exact_rhs(*a, **k)
    rng = np.random.default_rng(11)
    deflected = np.concatenate([rng.normal(size=2 * n) * 2 * L, rng.normal(size=2 * n) * L * Os])
    moving = np.concatenate([np.zeros(2 * n), rng.normal(size=2 * n) * 0.1 * L * Os])
    rest = np.zeros(4 * n)
    expected = 0
    for t, cases in ((0.3 * rise, ((deflected, 3), (moving, 2), (rest, 0))), (0.7 * rise, ((rest, 1), (moving, 2)))):
        Ju, Jv, a0 = ec.linearize(ch, t, inputs)
        for y, evaluations in cases:
            u, ud = y[: 2 * n], y[2 * n :]
            want = np.concatenate([ud, a0 + Ju @ u + Jv @ ud])
            got = m.deriv(t, y, n)
            assert np.max(np.abs(got - want)) < 1e-8 * np.max(np.abs(want))  # measured 2e-10
            expected += evaluations
            assert m.n_rhs == len(calls) == expected


def test_calibration_mode_at_one_time_for_two_stages_is_each_chains_own_linearisation():
    """At a switch the calibration mode is asked for one time by two stages (the last step of one, the
    first of the next): each gets the truth's linearisation of its own chain, n free particles at
    d = r + l - n L, in turn for n = 3, 2, 3 at one time of a spin-up."""
    n, L = 3, 4.0
    ch, Os, sc, inputs, rise = _spinup_chain(n, L)
    m = Model(sc, linearised=True)
    r, t = sc.chain["exit_offset_m"], 0.4 * rise
    rng = np.random.default_rng(5)
    for k in (n, n - 1, n):
        d = r + (n + 1 - k) * L
        Ju, Jv, a0 = ec.linearize(ec.ChainParams(k, L, RHO, EI, EJ), t,
                                  ec.Inputs(inputs.omega, inputs.omega_dot, lambda t, d=d: d, lambda t: 0.0, lambda t: 0.0))
        u, ud = rng.normal(size=2 * k) * 0.5 * L, rng.normal(size=2 * k) * L * Os
        want = np.concatenate([ud, a0 + Ju @ u + Jv @ ud])
        got = m.deriv(t, np.concatenate([u, ud]), k)
        assert np.max(np.abs(got - want)) < 3e-9 * np.max(np.abs(want)), k  # measured 1.4e-10 to 7e-10


def test_finite_difference_jacobian_is_the_exact_linearisation():
    """The "fd" linearisation of the exponential integrator: Model.jacobian at the straight chain
    against the truth's [[0, I], [J_u, J_udot]] of the exact chain (centrifugal and gyroscopic terms)."""
    n, L = 3, 4.0
    ch, Os, sc, inputs, rise = _spinup_chain(n, L)
    m = Model(sc, linearisation="fd")
    for t in (0.4 * rise, 1.5 * rise):
        Ju, Jv, _ = ec.linearize(ch, t, inputs)
        want = np.block([[np.zeros((2 * n, 2 * n)), np.eye(2 * n)], [Ju, Jv]])
        J = m.jacobian(t, np.zeros(4 * n), n)
        assert np.max(np.abs(J - want)) < 1e-8 * np.max(np.abs(want))  # measured 3e-11


def test_linearised_steady_spin_is_the_linear_equilibrium_and_failures_are_named():
    """The linearised model's steady-spin state solves the truth's linearised statics
    J_u u + a0 = 0; a Newton iteration cut short and a chain with no unique equilibrium (no
    stiffness, no spin) raise a NonlinearError that says so."""
    n, L = 5, 2.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = np.array([0.3 * Os, 0.0, 0.3 * Os])
    sc = fixed_scenario(n, L, omega, zeta=0.05, hold=20.0, initial="steady_spin")
    Ju, _, a0 = ec.linearize(ch, 0.0, ec.Inputs.constant(omega, sc.chain["exit_offset_m"] + L))
    u_lin = np.linalg.solve(Ju, -a0)
    u = Model(sc, linearised=True).steady_state(0.0, n)
    assert np.max(np.abs(u - u_lin)) < 1e-7 * np.max(np.abs(u_lin))
    raw = _spinup_chain(n, L)[2].to_dict()
    raw["initial_state"] = "steady_spin"
    assert not np.any(Model(Scenario.from_dict(raw)).initial_state())  # a spin-up starts from omega = 0
    with pytest.raises(NonlinearError, match="^steady-spin equilibrium: Newton did not converge$"):
        Model(sc).steady_state(0.0, n, max_iter=1)
    raw = sc.to_dict()
    raw["boom"].update(EI_Nm2=0.0, EJ_Nm2=0.0)
    raw["spin"]["omega_rad_s"] = [0.0, 0.0, 0.0]
    with pytest.raises(NonlinearError, match=r"^no steady-spin equilibrium at t = 0 \(the spun chain is singular\); "
                                             r"use initial_state = rest_undeformed$"):
        Model(Scenario(raw)).steady_state(0.0, n)


def test_radau_path_follows_the_exact_chain():
    """The solve_ivp path with its analytic Jacobian (method "Radau") from a deflected state against
    the truth's own integration of the exact equations (scipy DOP853 on the dense Lagrangian)."""
    n, L, omega, T, sc, y0 = _deflected_chain()
    y0 = 0.2 * y0  # tip link ~0.05 rad: Radau's constant Jacobian (no spin, straight) stays close
    t = np.linspace(0.0, 0.1 * T, 3)
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    U, Ud = ec.simulate_nonlinear(ch, ec.Inputs.constant(omega, L), y0[: 2 * n], y0[2 * n :], t, rtol=1e-9, atol=1e-12)
    Y = Model(sc, method="Radau", rtol=1e-7).propagate(y0, n, t)
    assert np.max(np.abs(Y[:, : 2 * n] - U)) < 1e-7 * np.max(np.abs(U))  # measured 1.1e-10
    assert np.max(np.abs(Y[:, 2 * n :] - Ud)) < 1e-7 * np.max(np.abs(Ud))  # 2.2e-9



def test_a_solver_that_gives_up_names_the_stage_the_segment_and_its_reason():
    """A scipy method that gives up (the right-hand side made NaN from some time on) raises a
    NonlinearError with the stage, the segment and scipy's reason, whether it stops before the
    segment's first output time (it raised an IndexError) or after some."""
    n, L, omega, T, sc, y0 = _deflected_chain()
    t = np.linspace(0.0, 0.5 * T, 11)
    message = (f"nonlinear integration failed in stage n = {n} (0..{t[-1]:.6g} s): "
               "Required step size is less than spacing between numbers.")
    for x in (0.03 * T, 0.3 * T):
        m = Model(sc, method="DOP853", rtol=1e-8)
        clean = m.deriv

        def poisoned(tt, y, n, x=x):
            return clean(tt, y, n) if tt <= x and np.all(np.isfinite(y)) else np.full_like(y, np.nan)

        m.deriv = poisoned
        with pytest.raises(NonlinearError, match="^" + re.escape(message) + "$"):
            m.propagate(y0, n, t)


def test_the_exponential_step_is_fourth_order_and_its_extension_third():
    """One step of the exponential integrator on a forced oscillator y' = J y + N(t, y) (J the damped
    linear part, N a forcing and terms in both components), against solve_ivp at rtol 1e-13: the step's
    error falls as h^5 (order four) and that of its continuous extension inside the step as h^4
    (order three). A wrong weight of the scheme lowers the order: the step control then shrinks the
    step without end, which this shows in one step."""
    J = np.array([[0.0, 1.0], [-9.0, -0.6]])

    def f(t, y):
        return J @ y + np.array([0.4 * y[1] ** 2, np.cos(2 * t) - 2.0 * y[0] ** 3])

    y0 = np.array([0.5, -0.3])
    ex = _Exponential(J)
    step, inside = [], []
    for h in (0.1, 0.05, 0.025):
        want = solve_ivp(f, (0, h), y0, method="DOP853", rtol=1e-13, atol=1e-15, t_eval=[0.3 * h, h]).y
        new, _, saved = ex.step(f, 0.0, ex.to_modal(y0), h)
        step.append(np.abs(ex.to_physical(new) - want[:, 1]).max())
        inside.append(np.abs(ex.dense(saved, h, 0.3) - want[:, 0]).max())
    assert np.all(np.log2(np.divide(step[:-1], step[1:])) > 4.6), step  # measured 4.99, 5.01
    assert np.all(np.log2(np.divide(inside[:-1], inside[1:])) > 3.8), inside  # 4.04, 4.03


def test_an_ill_conditioned_eigenbasis_is_refused_with_its_condition_number():
    """A chain damped far past critical (zeta = 1e10, built past the validator's 0.99): its modal
    eigenvectors [phi; lam phi] have lam ~ -Omega / (2 zeta) and ~ -2 zeta Omega, a basis of 1-norm
    condition number 1.5e11 (numpy's, from its own inverse); the exponential integrator refuses it
    with the stage and that number."""
    n, L = 2, 6.0
    raw = fixed_scenario(n, L, [0.0, 0.0, 0.0], hold=1.0, dt=0.5).to_dict()
    raw["chain"]["damping_ratio"] = 1e10
    m = Model(Scenario(raw))
    cond = np.linalg.cond(modal_eigensystem(m.stage(n))[1], 1)
    assert cond > 1e10
    with pytest.raises(NonlinearError, match="^" + re.escape(
            f"stage n = {n}: the linearised chain has an ill-conditioned eigenbasis (cond {cond:.3g}); "
            "use method = 'Radau'") + "$"):
        m.integrate()


def test_the_nonlinear_model_streams_one_window_and_has_the_linear_chains_frequencies():
    """simulate_stream of the nonlinear chain: one window, the whole run; its spinning frequencies are
    those of the exact chain linearised about the straight configuration (the truth's J_u, J_udot)."""
    n, L = 2, 6.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = np.array([0.4 * Os, 0.0, 0.25 * Os])
    sc = fixed_scenario(n, L, omega, hold=10.0, dt=1.0).with_overrides({"model": "nonlinear"})
    parts = list(wispsim.simulate_stream(sc))
    whole = wispsim.simulate(sc)
    assert len(parts) == 1 and parts[0][0] == 1.0
    assert np.array_equal(parts[0][1].t, whole.t) and np.array_equal(parts[0][1].tip_y, whole.tip_y)
    assert np.array_equal(parts[0][1].root_moment, whole.root_moment)
    with pytest.raises(ValueError, match="^method 'reference': the nonlinear model has one entry method, 'fast' .*; "
                                         "use simulate_nonlinear for its solver options$"):
        wispsim.simulate(sc, method="reference")
    Ju, Jv, _ = ec.linearize(ch, 0.0, ec.Inputs.constant(omega, sc.chain["exit_offset_m"] + L))
    lam = np.linalg.eigvals(np.block([[np.zeros((2 * n, 2 * n)), np.eye(2 * n)], [Ju, Jv]]))
    want = np.sort(np.abs(lam.imag[lam.imag > 0]))
    f = wispsim.spinning_frequencies(sc, (n + 1) * L)
    assert f["n"] == n and np.allclose(f["spinning"], want, rtol=1e-7, atol=0)


def test_runs_on_given_times_and_across_nearly_equal_breakpoints_follow_the_exact_chain():
    """Model.integrate on times of its own (not the scenario's output grid), and a spin table of
    constant rows with two times 5e-12 s apart (a piece shorter than the run's resolution, skipped):
    both follow the truth's integration of the exact chain set spinning from rest."""
    n, L = 1, 6.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    omega = np.array([0.3, -0.2, 0.25]) * Os
    T = 2 * math.pi / Os
    sc = fixed_scenario(n, L, omega, hold=2 * T, dt=T / 8)
    t = np.array([0.0, 0.37, 1.13, 1.61]) * T
    U, _ = ec.simulate_nonlinear(ch, ec.Inputs.constant(omega, L), np.zeros(2 * n), np.zeros(2 * n), t,
                                 rtol=1e-8, atol=1e-11)
    m = Model(sc, tol=1e-5)
    t_run, n_run, states = m.integrate(t)
    assert np.array_equal(t_run, t) and list(n_run) == [n] * 4
    Y = np.array(states)[:, : 2 * n]
    assert np.max(np.abs(Y - U)) < 1e-6 * np.max(np.abs(U))  # measured 4e-9
    raw = sc.to_dict()
    raw["spin"].update(kind="table", table_t_s=[0.0, 1.3 * T, 1.3 * T + 5e-12, 2 * T],
                       table_omega_rad_s=[list(omega)] * 4)
    for table in (Model(Scenario.from_dict(raw), tol=1e-5), Model(Scenario.from_dict(raw), method="DOP853", rtol=1e-9)):
        Y = np.array(table.integrate(t)[2])[:, : 2 * n]  # the scipy path: pieces end between outputs
        assert np.max(np.abs(Y - U)) < 1e-6 * np.max(np.abs(U))


def test_linearised_root_moment_is_the_linearised_eq52():
    """Model(linearised=True).outputs: Eq. 52 linearised about the straight chain, along states of
    the linearised dynamics, against the truth's linearised Eq. 52 (central differences in u, udot,
    uddot of its exact moment) with its own linearised accelerations; a deflected state, one that
    moves without deflection, rest and a small deflection (every entry below 1), at four times of a
    spin-up (the second and third carry no moment:
    linearised, Eq. 52 is the root spring's torque, tests/test_truths_exact_chain.py)."""
    n, L = 3, 4.0
    ch, Os, sc, inputs, rise = _spinup_chain(n, L)
    m = Model(sc, linearised=True)
    rng = np.random.default_rng(17)
    states = [np.concatenate([rng.normal(size=2 * n) * 0.5 * L, rng.normal(size=2 * n) * L * Os]),
              np.concatenate([np.zeros(2 * n), rng.normal(size=2 * n) * 0.1 * L * Os]), np.zeros(4 * n),
              np.concatenate([rng.normal(size=2 * n) * 0.02 * L, rng.normal(size=2 * n) * 0.02 * L * Os])]
    t = np.array([0.2, 0.55, 0.9, 1.2]) * rise
    r = m.outputs(t, np.full(4, n), states)
    assert r.method == "linearised"
    scale = np.hypot(r.root_moment_1, r.root_moment_2).max()
    for i, (ti, y) in enumerate(zip(t, states)):
        Ju, Jv, a0 = ec.linearize(ch, ti, inputs)
        u, ud = y[: 2 * n], y[2 * n :]
        M1, M2 = ec.root_moment_eq52(ch, ti, u, ud, a0 + Ju @ u + Jv @ ud, inputs)
        want = np.array([M1[0], M2[0]])
        got = np.array([r.root_moment_1[i], r.root_moment_2[i]])
        assert np.max(np.abs(got - want)) < 1e-7 * scale, i  # measured 2e-10


def test_fd_linearisation_follows_the_exact_chain_during_a_spin_up():
    """linearisation = "fd" (J of the exact right-hand side at the segment's start, here 0.3 rise
    times into a spin-up) from a deflected state, against the truth's integration of the exact chain."""
    n, L = 3, 4.0
    ch, Os, sc, inputs, rise = _spinup_chain(n, L)
    y0 = 0.2 * _deflected_chain()[5]
    t = np.array([0.3, 0.32, 0.35]) * rise
    U, Ud = ec.simulate_nonlinear(ch, inputs, y0[: 2 * n], y0[2 * n :], t, rtol=1e-10, atol=1e-13)
    Y = Model(sc, tol=1e-8, linearisation="fd").propagate(y0, n, t)
    off = np.max(np.abs(Y[:, : 2 * n] - U)) / np.max(np.abs(U))
    assert off < 5e-11, off  # measured 1.8e-11


def test_exponential_weights_are_the_phi_functions():
    """phi_1..phi_3 of the exponential integrator against their integral definition
    phi_k(z) = int_0^1 e^((1-s) z) s^(k-1)/(k-1)! ds (Gauss-Legendre, 200 nodes), phi_0 = e^z: in the
    Taylor range (|z| < 0.1), just above it, and for the stiff, oscillatory modes (|z| up to 60)."""
    z = np.array([0.0, 0.05, 0.07j, -0.06 + 0.05j, 0.1, 0.3, 1.05j, -0.8 + 0.6j, -5.0, -0.5 + 40j, 60j])
    x, w = np.polynomial.legendre.leggauss(200)
    s, w = 0.5 * (x + 1), 0.5 * w
    kernel = np.exp(np.outer(z, 1 - s))
    want = [np.exp(z)] + [kernel @ (w * s ** (k - 1)) / math.factorial(k - 1) for k in (1, 2, 3)]
    for got, ref in zip(_phi123(z), want):
        assert np.allclose(got, ref, rtol=1e-11, atol=0)


def test_step_sizes_come_from_the_quarter_octave_ladder():
    """_quantise(h) is the largest h_max 2^(-k/4) <= h, k >= 0: each rung maps to itself, a step
    between two rungs to the lower one, a step above h_max to h_max."""
    h_max = 10.0
    for k in range(13):
        rung = h_max * 2.0 ** (-k / 4)
        assert _quantise(rung, h_max) == rung
        assert _quantise(rung * 1.01, h_max) == (rung if k else h_max)
        assert _quantise(rung * 0.99, h_max) == h_max * 2.0 ** (-(k + 1) / 4)
    assert _quantise(3 * h_max, h_max) == h_max


def test_simulate_nonlinear_passes_its_options_and_reports_them(monkeypatch):
    """simulate_nonlinear takes a scenario dict as well, passes tol, h_max, rtol and method on (a looser
    tolerance takes fewer evaluations, h_max bounds the step, solve_ivp's steps are not counted) and
    reports them: every right-hand side it evaluated (counted here), five per step of the
    exponential integrator, accepted or rejected; compute time within the elapsed time."""
    calls = []
    exact_rhs = Stage.rhs
    monkeypatch.setattr(Stage, "rhs", lambda self, *a, **k: calls.append(1) or exact_rhs(self, *a, **k))
    n, L = 1, 6.0
    ch = ec.ChainParams(n, L, RHO, EI, EJ)
    Os = ec.chain_frequencies(ch)[0][0]
    T = 2 * math.pi / Os
    sc = fixed_scenario(n, L, np.array([0.3, -0.2, 0.25]) * Os, hold=2 * T, dt=T / 8)
    runs = {}
    for key, kw in (("loose", dict(tol=1e-3)), ("short", dict(tol=1e-3, h_max=T / 100)), ("tight", dict(tol=1e-5)),
                    ("dop_loose", dict(method="DOP853", rtol=1e-4)), ("dop_tight", dict(method="DOP853", rtol=1e-9))):
        calls.clear()
        start = time.perf_counter()
        r = simulate_nonlinear(sc.to_dict() if key == "loose" else sc, **kw)
        elapsed = time.perf_counter() - start
        assert 0.0 < r.compute_time_s <= elapsed
        stats = r.solver_stats
        assert stats["rhs_evaluations"] == len(calls) > 0
        assert stats["method"] == kw.get("method", "exponential")
        assert stats["tol"] == (kw["tol"] if "tol" in kw else kw["rtol"])
        runs[key] = stats
    for key in ("loose", "short", "tight"):
        assert runs[key]["rhs_evaluations"] == 5 * (runs[key]["steps"] + runs[key]["rejected_steps"])
    assert runs["short"]["steps"] >= 200 > runs["loose"]["steps"]  # 2 T in steps of at most T/100
    assert runs["loose"]["rhs_evaluations"] < runs["tight"]["rhs_evaluations"]
    assert runs["dop_loose"]["steps"] == runs["dop_tight"]["steps"] == 0
    assert runs["dop_loose"]["rhs_evaluations"] < runs["dop_tight"]["rhs_evaluations"] / 2


def test_a_trial_stage_that_folds_a_link_is_retried_at_a_quarter_step_down_to_1e9_of_the_segment():
    """A trial stage that folds a link (NonlinearError) is retried with a quarter of the step until the
    step is below 1e-9 of the segment's length (of 1 s, for a segment shorter than that); then the
    folding is raised. From a folded state every trial's first stage folds, so the number of retries
    follows from that rule alone: a first step of 1.5 * 4^10 of the bound, the 11th quarter (0.375 of
    it) is the first below it, whatever the bound; on a 1 s segment from t = 2 s and on a 100 s one."""
    n, L = 3, 2.0
    sc = fixed_scenario(n, L, [0.0, 0.0, 0.0], hold=120.0, dt=1.0)
    y0 = np.zeros(4 * n)
    y0[n - 1] = 1.2 * L  # the root link past 90 degrees
    message = r"^a link turned 90 degrees to the b3 axis: the chain folded \(far outside the range of any beam model\)$"
    for a, b, bound in ((2.0, 3.0, 1e-9), (0.0, 100.0, 1e-7)):
        m = Model(sc, h_first=1.5 * 4 ** 10 * bound)
        exact = m.deriv
        calls = []

        def counted(t, y, n):
            calls.append(t)
            if len(calls) > 40:
                raise AssertionError("the retries do not end")
            return exact(t, y, n)

        m.deriv = counted
        with pytest.raises(NonlinearError, match=message):
            m.propagate(y0, n, [a, 0.5 * (a + b), b])
        assert m.n_rejected == 11 and m.n_steps == 0
        assert calls == [a] * 12  # one evaluation per trial: each one's first stage, at the step's start


def test_the_step_control_accepts_within_each_blocks_scale_and_sizes_the_next_step_by_the_cube_root(monkeypatch):
    """The step control. The error estimate of a step (the step minus its second-order stage u4) is
    measured, for the positions, against 1e-3 rtol L + tol max|u|, for the rates against
    1e-3 rtol L omega_1 + tol max|u'| (omega_1 the chain's first frequency, here the truth's), each
    block against its own scale; the step is accepted when the larger ratio r is at most 1. The
    estimate is O(h^3), so the next step (after a rejection too) is the ladder's rung at or below
    h min(2, max(0.2, 0.7 r^(-1/3))), within h_max. Recorded on every step tried (a step is rejected
    when the next one starts at the same time); the counts of accepted and rejected steps are the
    model's. A large deflection of the first mode (the rates' scale kept apart from the positions'),
    and a start from rest under a small spin (deflections below 1e-5 L: the absolute floor decides
    the first steps)."""
    calls = []
    exact_step = _Exponential.step

    def recorded(self, f, t, eta, h):
        if len(calls) > 2000:  # each case takes 20-30 steps
            raise AssertionError("the step control does not end")
        out = exact_step(self, f, t, eta, h)
        calls.append((t, h, self.to_physical(out[0]), self.to_physical(out[1])))
        return out

    monkeypatch.setattr(_Exponential, "step", recorded)
    n, tol, rtol = 3, 1e-4, 1e-8
    for L, spin, first_mode in ((4.0, [0.0, 0.0, 0.0], 0.3), (8.0, [1e-3, 0.0, 1e-3], 0.0)):
        ch = ec.ChainParams(n, L, RHO, EI, EJ)
        Ox, Px = ec.chain_frequencies(ch)[:2]
        T = 2 * math.pi / Ox[0]
        sc = fixed_scenario(n, L, np.array(spin) * Ox[0], hold=T, dt=T / 8)
        y0 = np.zeros(4 * n)
        y0[:n] = Px[:, 0] / np.abs(Px[:, 0]).max() * first_mode * L
        calls.clear()
        m = Model(sc, tol=tol, rtol=rtol)
        end = 0.5 * T
        m.propagate(y0, n, np.linspace(0.0, end, 5))
        floor = 1e-3 * rtol * L
        ratio = [max(np.abs(est[: 2 * n]).max() / (floor + tol * np.abs(new[: 2 * n]).max()),
                     np.abs(est[2 * n :]).max() / (floor * Ox[0] + tol * np.abs(new[2 * n :]).max()))
                 for _, _, new, est in calls]
        rejected = [calls[i + 1][0] == calls[i][0] for i in range(len(calls) - 1)] + [False]
        assert m.n_rejected == sum(rejected) > 0 and m.n_steps == len(calls) - sum(rejected)
        assert all(r <= 1.0 + 1e-9 for r, no in zip(ratio, rejected) if not no), L
        assert all(r > 1.0 - 1e-9 for r, no in zip(ratio, rejected) if no), L
        assert max(r for r, no in zip(ratio, rejected) if not no) > 0.3  # close to the bound: measured 0.75, 0.47
        sized = 0
        for (t, h, _, _), (t_next, h_next, _, _), r in zip(calls[:-1], calls[1:], ratio):
            if h < end - t and h_next < end - t_next:  # neither step cut short by the segment's end
                want = _quantise(min(m.h_max, h * min(2.0, max(0.2, 0.7 * r ** (-1.0 / 3.0)))), m.h_max)
                assert h_next == pytest.approx(want, rel=1e-12), (L, t, r)
                sized += 1
        assert sized > 10


def test_a_diverging_step_names_its_stage_and_time_and_a_chain_at_rest_stays_at_rest():
    """A step whose error is not finite (the right-hand side NaN) raises a NonlinearError with the
    stage and the step's start time: from the segment's first step on, its start. A chain at rest
    under no spin stays exactly at rest, its steps' error exactly zero, without a warning."""
    n, L, omega, T, sc, y0 = _deflected_chain()
    m = Model(sc)
    m.deriv = lambda t, y, n: np.full_like(y, np.nan)
    with pytest.raises(NonlinearError, match=f"^nonlinear integration diverged in stage n = {n} at t = 0.5 s$"):
        m.propagate(y0, n, [0.5, 0.6, 0.7])
    rest = Model(fixed_scenario(n, L, [0.0, 0.0, 0.0], hold=T, dt=T / 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Y = rest.propagate(np.zeros(4 * n), n, np.linspace(0.0, T, 5))
    assert np.array_equal(Y, np.zeros((5, 4 * n))) and rest.n_rejected == 0
