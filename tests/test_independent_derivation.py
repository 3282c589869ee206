"""The modal solver against an independent derivation, and the prescribed inputs against their
definitions.

``wispsim.simulate(..., method="reference")`` (modal coordinates, Eqs. 8-32 with nu = 2n modes)
must reproduce the physical-coordinate chain of ``tests/truths/exact_chain.py``: exact particle
kinematics and Kane's equations in x_k, y_k, linearised numerically (central differences) about the
straight chain, integrated with DOP853 (rtol 1e-11); the root moment straight from Eq. 52 with
particle accelerations, linearised the same way.  With all 2n modes kept the modal transformation
is invertible, so the two must agree to integration accuracy.

The truth shares nothing with wispsim but the scenario's numbers: omega(t), omega_dot(t) are the
analytic function a spin table was sampled from (and its derivative) or Eq. 33 written again;
l, l_dot, l_ddot come from the profile formulas (Eqs. 34/35, v sin^2) written again in the truth;
n from the truth's own stage rule; EI from the tube's geometry.

The quick case (default selection, a few seconds) has every term of Eqs. 18-20 and 31-32 active:
all three omega components varying (a dense spin table), omega1 omega2 != 0, a fast smooth
extrusion (l_ddot up to 0.063 m/s^2, above the centrifugal axial load), an exit offset r != 0,
EI (from the tube) != EJ, and a damping ratio per mode.  The long cases are ``slow``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from wispsim import Scenario, simulate
from wispsim.deployment import DeploymentError, plan
from wispsim.inputs import output_times
from wispsim.motion import SpinHistory

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import exact_chain as ec
except ImportError:  # tests is a package
    from tests.truths import exact_chain as ec

RHO = 0.3644
TUBE = {"youngs_modulus_Pa": 7.0e10, "tube_outer_diameter_m": 0.02, "tube_wall_m": 0.0015}  # EI = 263 N m^2

# Quick case: deviation measured 2.6e-8 (M1; x_k, y_k 4.5e-9) of the peak, from PCHIP through the
# 0.25 s table against the analytic spin function the truth integrates (0.5 s rows: 3.4e-7).
TOL_QUICK = 1e-7
# Slow cases (Eq. 33: 4.5e-10; a 0.5 s table over 200 s: 1.3e-8 with per-mode damping).
TOL_SLOW = 5e-8


PHASES = np.array([-0.75, math.pi - 0.75, -0.6])
AMPS = np.array([0.012, 0.010, 0.015])
MEANS = np.array([0.030, -0.020, 0.025])


def spin_function(t, window=30.0):
    """omega(t) in rad/s over 0..window: each component a sine arc of 1.5 rad around its steepest
    point (|slope| >= 0.73 of its peak, so PCHIP's shape-preserving slopes stay accurate), all three
    non-zero throughout."""
    return MEANS + AMPS * np.sin(1.5 / window * t + PHASES)


def spin_function_dot(t, window=30.0):
    return 1.5 / window * AMPS * np.cos(1.5 / window * t + PHASES)


def spin_table(window, dt):
    times = np.arange(0.0, window + 0.5 * dt, dt)
    return {"kind": "table", "table_t_s": times.tolist(),
            "table_omega_rad_s": [spin_function(t, window).tolist() for t in times]}


# ------------------------------------------------------------------ the inputs against their definitions
def test_spin_table_rates_are_the_derivative_of_the_tabulated_function():
    """PCHIP through samples of a smooth function: omega and omega_dot against the function and its
    analytic derivative.  Measured (0.25 s rows): omega 5.3e-8, omega_dot 5.1e-5 of their peaks
    (O(h^2): 2.0e-4 with 0.5 s rows)."""
    s = Scenario.from_dict({"spin": spin_table(30.0, 0.25), "deployment": {"operation": "fixed",
                                                                           "initial_length_m": 20.0, "hold_s": 30.0}})
    t = np.linspace(0.0, 30.0, 977)
    w, wd = SpinHistory.from_spin(s.spin)(t)
    w_ref = np.array([spin_function(ti) for ti in t])
    wd_ref = np.array([spin_function_dot(ti) for ti in t])
    assert np.max(np.abs(w - w_ref)) < 2e-7 * np.max(np.abs(w_ref))
    assert np.max(np.abs(wd - wd_ref)) < 1.5e-4 * np.max(np.abs(wd_ref))
    w_after, wd_after = SpinHistory.from_spin(s.spin)(np.array([40.0]))
    assert np.allclose(w_after[0], spin_function(30.0), rtol=1e-12) and np.all(wd_after == 0)  # held


def test_each_spin_table_is_interpolated_on_its_own():
    """Two tables in one process (the interpolants are cached): each gives its own rows back."""
    t = np.array([0.0, 1.0, 2.0])
    rows_a = [[0.01, 0.02, 0.03], [0.02, 0.01, 0.0], [0.0, 0.0, 0.01]]
    rows_b = [[-0.01, 0.0, 0.02], [0.03, -0.02, 0.01], [0.01, 0.01, 0.01]]
    for times, rows in (([0, 1, 2], rows_a), (t.tolist(), rows_b), (t.tolist(), rows_a)):  # whole-second times too
        s = Scenario.from_dict({"spin": {"kind": "table", "table_t_s": times, "table_omega_rad_s": rows}})
        np.testing.assert_allclose(SpinHistory.from_spin(s.spin)(t)[0], rows, rtol=0, atol=1e-15)
    late = Scenario.from_dict({"spin": {"kind": "table", "table_t_s": [5.0, 6.0, 7.0], "table_omega_rad_s": rows_b}})
    w, wd = SpinHistory.from_spin(late.spin)(np.array([0.0, 2.5]))  # before the first row: held
    np.testing.assert_allclose(w, [rows_b[0], rows_b[0]], rtol=0, atol=1e-15)
    assert np.all(wd == 0)


def test_spinup_is_eq33():
    w = [0.004, -0.002, 0.003]
    s = Scenario.from_dict({"spin": {"kind": "spinup", "omega_rad_s": w, "rise_time_s": 120.0}})
    om, omd = ec.spinup(w, 120.0)
    t = np.array([0.0, 0.5, 7.0, 45.5, 60.0, 119.0, 120.0, 300.0])
    got_w, got_wd = SpinHistory.from_spin(s.spin)(t)
    np.testing.assert_allclose(got_w, [om(ti) for ti in t], rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(got_wd, [omd(ti) for ti in t], rtol=1e-13, atol=1e-18)


DEPLOYMENTS = {
    "smooth-extrude": {"operation": "extrude", "initial_length_m": 15.5, "final_length_m": 41.0,
                       "profile": "smooth", "duration_s": 90.0},
    "smooth-retract": {"operation": "retract", "initial_length_m": 40.0, "final_length_m": 12.0,
                       "profile": "smooth", "duration_s": 70.0},
    "smooth-one-switch": {"operation": "extrude", "initial_length_m": 15.5, "final_length_m": 24.0,
                          "profile": "smooth", "duration_s": 30.0},
    "paper-extrude-duration": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 150.0,
                               "profile": "paper", "duration_s": 1000.0},
    "paper-retract-duration": {"operation": "retract", "initial_length_m": 150.0, "final_length_m": 15.0,
                               "profile": "paper", "duration_s": 800.0},
    "paper-extrude-vmax": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 150.0,
                           "profile": "paper"},
    "paper-retract-vmax": {"operation": "retract", "initial_length_m": 150.0, "final_length_m": 15.0,
                           "profile": "paper"},
}


def truth_profile(dep, T=1500.0, v_max=0.133):
    if dep["profile"] == "smooth":
        return ec.smooth_profile(dep["initial_length_m"], dep["final_length_m"], dep["duration_s"]), dep["duration_s"]
    length, D, _ = ec.paper_profile(dep["operation"], dep["initial_length_m"], dep["final_length_m"], T,
                                    duration=dep.get("duration_s"), v_max=None if "duration_s" in dep else v_max)
    return length, D


@pytest.mark.parametrize("name", list(DEPLOYMENTS))
def test_deployment_kinematics_stages_and_switches_are_the_profile_formulas(name):
    """l, l_dot, l_ddot (Eqs. 34/35 with the paper's timing, or v sin^2), the duration, the first
    stage and every switch time against the truth's formulas and its own root finding."""
    dep, L = DEPLOYMENTS[name], 5.0
    p = plan(Scenario.from_dict({"deployment": dep}).deployment, L)
    length, D = truth_profile(dep)
    assert p.t_end == pytest.approx(D, rel=1e-10)
    t = np.concatenate([np.linspace(0.0, D, 173), [D + 50.0]])
    got = np.array(p.kinematics(t)).T
    want = np.array([length(ti) for ti in t])
    for j, scale in enumerate(np.max(np.abs(want), axis=0)):
        np.testing.assert_allclose(got[:, j], want[:, j], rtol=0, atol=1e-11 * scale)
    l0, lf = dep["initial_length_m"], dep["final_length_m"]
    assert p.n_initial == ec.first_stage(dep["operation"], l0, L)
    np.testing.assert_allclose(p.switch_times, ec.switch_times(dep["operation"], length, l0, lf, D, L),
                               rtol=0, atol=1e-8 * D)
    assert len(p.switch_times) == abs(p.n_final - p.n_initial) > 0
    step, k = (1 if dep["operation"] == "extrude" else -1), np.arange(1, len(p.switch_times) + 1)
    np.testing.assert_array_equal(p.stage(p.switch_times), p.n_initial + step * k)  # at a switch: after it
    np.testing.assert_array_equal(p.stage(p.switch_times - 1e-6 * D), p.n_initial + step * (k - 1))


@pytest.mark.parametrize("dep, shortest", [
    ({"operation": "extrude", "initial_length_m": 4.0, "final_length_m": 30.0}, "deployment.initial_length_m"),
    ({"operation": "retract", "initial_length_m": 30.0, "final_length_m": 4.0}, "deployment.final_length_m"),
    ({"operation": "fixed", "initial_length_m": 4.0, "final_length_m": 30.0}, "deployment.initial_length_m")])
def test_a_link_up_to_the_shortest_outside_length(dep, shortest):
    """0 < L <= min(l0, lf): L = 4 m is allowed, 4.5 m refused naming the link and the shorter length."""
    d = Scenario.from_dict({"deployment": dep, "chain": {"link_length_m": 1.0}}).deployment
    assert plan(d, 4.0).n_initial >= 1
    with pytest.raises(DeploymentError) as err:
        plan(d, 4.5)
    assert err.value.field == "chain.link_length_m"
    assert "4.5 m" in str(err.value) and f"({shortest})" in str(err.value)


PAPER = {"operation": "extrude", "initial_length_m": 10.0, "final_length_m": 20.0, "profile": "paper",
         "v_max_m_s": 0.133, "t_max_s": 1500.0, "duration_s": None, "paper_offset_s": None, "hold_s": 0.0}


@pytest.mark.parametrize("change, field, words", [
    ({"final_length_m": 10.0}, "deployment.final_length_m", "value 10 m must be greater than initial_length_m = 10 m"),
    ({"final_length_m": 8.0}, "deployment.final_length_m", "value 8 m must be greater than initial_length_m = 10 m"),
    ({"operation": "retract", "final_length_m": 10.0}, "deployment.final_length_m",
     "value 10 m must be less than initial_length_m = 10 m for a retraction"),
    ({"operation": "retract", "final_length_m": 12.0}, "deployment.final_length_m", "value 12 m must be less than"),
    ({"duration_s": 1600.0}, "deployment.duration_s", "value 1600 s is longer than the paper profile lasts (t_max_s = 1500 s)"),
    ({"paper_offset_s": 1500.0}, "deployment.paper_offset_s", "value 1500 s must be less than t_max_s = 1500 s"),
    ({"paper_offset_s": 600.0, "duration_s": 1000.0}, "deployment.duration_s",
     "value 1000 s is longer than the paper profile lasts (t_max_s - offset = 900 s)"),
    ({"paper_offset_s": 600.0, "duration_s": 900.5}, "deployment.duration_s", "value 900.5 s is longer"),
    ({"v_max_m_s": 0.005}, "deployment.v_max_m_s", "v_max = 0.005 m/s and t_max_s = 1500 s covers only 5.625 m, "
     "never reaching the 10 m from 10 m to 20 m"),
])
def test_the_plan_refuses_what_its_profile_cannot_do(change, field, words):
    """Each refusal names the field, the value and the limit (the paper profile covers 3/4 v T_max)."""
    with pytest.raises(DeploymentError) as err:
        plan({**PAPER, **change})
    assert err.value.field == field and words in str(err.value)


def test_profile_durations_at_their_limits():
    """The smooth profile without a duration lasts the paper's 1387 s; a paper duration equal to
    t_max_s is allowed (the extrusion then runs Eq. 34 from tau = 0 to T_max)."""
    smooth = plan({**PAPER, "profile": "smooth"})
    assert smooth.t_end == 1387.0 and smooth.v == pytest.approx(2 * 10.0 / 1387.0, rel=1e-15)
    full = plan({**PAPER, "duration_s": 1500.0})
    assert full.t_end == 1500.0 and full.offset == 0.0
    assert full.v == pytest.approx(10.0 / covered_paper("extrude", 1500.0, 1.0, 1500.0, 0.0), rel=1e-12)


def test_a_plan_without_a_link_length_has_no_stages():
    p = plan(PAPER)
    assert p.link_length is None and p.n_initial == p.n_final == 0 and p.switch_times.size == 0
    assert p.final_length == 20.0


def test_a_retraction_within_two_links_keeps_one_free_particle():
    """l0 in (L, 2L]: the retraction starts with n = 1 (d = r + l0 - L) and never switches."""
    d = Scenario.from_dict({"deployment": {"operation": "retract", "initial_length_m": 8.0, "final_length_m": 5.0,
                                           "profile": "smooth", "duration_s": 10.0},
                            "chain": {"link_length_m": 5.0, "modes": 2}}).deployment
    p = plan(d, 5.0)
    assert p.n_initial == ec.first_stage("retract", 8.0, 5.0) == 1 and p.switch_times.size == 0


def test_a_fixed_length_ignores_the_final_length():
    """operation = fixed: final_length_m plays no part (here shorter than the link: no error)."""
    s = Scenario.from_dict({"deployment": {"operation": "fixed", "initial_length_m": 20.0, "final_length_m": 3.0},
                            "chain": {"link_length_m": 5.0}})
    p = plan(s.deployment, 5.0)
    assert p.final_length == p.min_length == p.max_length == 20.0 and p.t_end == 0.0
    assert p.n_initial == p.n_final == ec.first_stage("fixed", 20.0, 5.0)


def covered_paper(operation, t, v, T, tau0):
    """Length covered from tau0 to tau0 + t: the integral of Eq. 34 (extrusion) or Eq. 35
    (retraction), written out."""
    tau = tau0 + t
    if operation == "extrude":
        return v * (t - (tau**4 - tau0**4) / (4 * T**3))
    return v * (t - ((T - tau0) ** 4 - (T - tau) ** 4) / (4 * T**3))


OFFSET_CASES = {  # (operation, l0, lf, paper_offset_s) with v_max = 0.133 m/s, T_max = 1500 s
    "extrude-offset": ("extrude", 15.0, 95.0, 300.0),  # 80 m, reached before T - offset = 1200 s
    "retract-offset": ("retract", 140.0, 20.0, 300.0),  # 120 m
    "extrude-short": ("extrude", 10.0, 10.05, 0.0),  # 5 cm from full speed (Eq. 34 from tau = 0): 0.38 s
    "extrude-timing": ("extrude", 10.0, 10.05, None),  # the paper's timing: from rest, 19 s
}


@pytest.mark.parametrize("name", list(OFFSET_CASES))
def test_paper_end_time_is_the_profiles_root_with_any_offset(name):
    """v_max given: the deployment ends where the profile has covered |lf - l0| (Eqs. 34/35), also
    with an explicit offset into the profile and for a deployment shorter than a second."""
    op, l0, lf, offset = OFFSET_CASES[name]
    T, v, dist = 1500.0, 0.133, abs(lf - l0)
    dep = {"operation": op, "initial_length_m": l0, "final_length_m": lf, "profile": "paper",
           "t_max_s": T, "v_max_m_s": v, "paper_offset_s": offset}
    p = plan(Scenario.from_dict({"deployment": dep}).deployment)
    if offset is None:  # the paper's timing: the time reverse of a retraction from tau = 0, ending at T
        want = brentq(lambda t: covered_paper("retract", t, v, T, 0.0) - dist, 0.0, T, xtol=1e-14)
        offset = T - want
        assert covered_paper(op, want, v, T, offset) == pytest.approx(dist, rel=1e-9)
    else:
        want = brentq(lambda t: covered_paper(op, t, v, T, offset) - dist, 0.0, T - offset, xtol=1e-14)
    assert p.t_end == pytest.approx(want, rel=1e-9)
    assert p.offset == pytest.approx(offset, rel=1e-12)


@pytest.mark.parametrize("share", [1 + 1e-13, 1 - 1e-9])
def test_a_deployment_that_needs_the_whole_profile_ends_at_its_end(share):
    """v_max given and 300 s into the profile, an extrusion of what the profile covers up to T_max
    (Eq. 34 integrated here): a hair more ends exactly at T_max - offset, where the speed reaches
    zero (the profile covers no more); 1e-9 less ends 0.029 s before it, the profile's root."""
    T, v, offset, l0 = 1500.0, 0.133, 300.0, 15.0
    dist = covered_paper("extrude", T - offset, v, T, offset) * share
    dep = {"operation": "extrude", "initial_length_m": l0, "final_length_m": l0 + dist, "profile": "paper",
           "t_max_s": T, "v_max_m_s": v, "paper_offset_s": offset}
    p = plan(Scenario.from_dict({"deployment": dep}).deployment)
    if share > 1:
        assert p.t_end == T - offset
    else:
        want = brentq(lambda t: covered_paper("extrude", t, v, T, offset) - dist, 0.0, T - offset, xtol=1e-14)
        assert abs(p.t_end - want) < 1e-10 and p.t_end < T - offset  # measured 2.3e-11 s


def test_output_grid_is_every_dt_and_ends_at_the_end_time():
    """0, dt, 2 dt, ... and the end time itself when dt does not divide it; an end time off a grid
    point by rounding only (the deployment's end is root-found) adds no sliver step."""
    np.testing.assert_array_equal(output_times(10.5, 1.0), np.append(np.arange(11.0), 10.5))
    np.testing.assert_array_equal(output_times(10.0, 1.0), np.arange(11.0))
    t = output_times(1.0e4 + 1e-7, 1.0)  # 1e-11 relative past a grid point
    assert t.size == 10001 and np.min(np.diff(t)) > 0.999


def test_bending_stiffness_from_the_tube_geometry():
    s = Scenario.from_dict({"boom": dict(TUBE)})
    EI = ec.tube_bending_stiffness(TUBE["youngs_modulus_Pa"], TUBE["tube_outer_diameter_m"], TUBE["tube_wall_m"])
    assert s.bending_stiffness == pytest.approx((EI, EI), rel=1e-14)
    s2 = Scenario.from_dict({"boom": {**TUBE, "EJ_Nm2": 300.0}})
    assert s2.bending_stiffness == pytest.approx((EI, 300.0), rel=1e-14)


# ------------------------------------------------------------------ the response against the truth
def _dev(mine, theirs):
    mine, theirs = np.asarray(mine), np.asarray(theirs)
    return float(np.max(np.abs(mine - theirs)) / np.max(np.abs(mine)))


def compare(data, spin_fns, length, D, n, tol):
    """Run wispsim (reference path, all 2n modes) and the truth on the same scenario numbers."""
    s = Scenario.from_dict(data)
    res = simulate(s, method="reference")
    boom, chain = data["boom"], data["chain"]
    EI = boom.get("EI_Nm2") or ec.tube_bending_stiffness(boom["youngs_modulus_Pa"], boom["tube_outer_diameter_m"],
                                                        boom["tube_wall_m"])
    EJ = boom.get("EJ_Nm2") or EI
    L, r = chain["link_length_m"], chain["exit_offset_m"]
    omega, omega_dot, breaks = spin_fns
    inputs = ec.Inputs.stage(omega, omega_dot, length, n, L, r, breakpoints=(*breaks, D))
    z = chain["damping_ratio"]
    zeta = None if (np.isscalar(z) and z == 0) else z  # list: order x1, y1, x2, y2, ... in both
    sol = ec.simulate_linear(n, L, boom["mass_per_length_kg_m"], EI, EJ, inputs, res.t, zeta=zeta, r=r)
    M1, M2 = ec.root_moment_of(sol, inputs)
    # the scenario is what it claims: one stage of n particles, omega fully 3-D and varying
    assert np.all(np.asarray(res.n_links) == n) and len(res.switch_times) == 0
    w = np.array([omega(t) for t in res.t])
    assert np.all(np.abs(w[1:]).min(axis=0) > 0) and np.all(np.ptp(w, axis=0) > 0.1 * np.abs(w).max(axis=0))
    np.testing.assert_allclose(res.t, sol.t)
    devs = {
        "x1": _dev(sol.x[:, 0], res.tip_x),
        "y1": _dev(sol.y[:, 0], res.tip_y),
        "M1": _dev(M1, res.root_moment_1),
        "M2": _dev(M2, res.root_moment_2),
        "x_k": _dev(sol.x, np.asarray(res.x_particles)[:, :n]),
        "y_k": _dev(sol.y, np.asarray(res.y_particles)[:, :n]),
    }
    print({k: f"{v:.2e}" for k, v in devs.items()})
    bad = {k: v for k, v in devs.items() if not v < tol}
    assert not bad, f"deviations relative to peak over {tol:g}: {bad}"
    return s, res, sol, inputs


def quick_case():
    n, L, D, hold = 3, 5.0, 20.0, 10.0
    l0, lf = (n + 0.1) * L, (n + 0.9) * L
    data = {
        "name": "independent-quick",
        "boom": {**TUBE, "mass_per_length_kg_m": RHO, "EJ_Nm2": 330.0},
        "chain": {"link_length_m": L, "modes": 2 * n, "damping_ratio": [0.01, 0.02, 0.03, 0.04, 0.05, 0.06],
                  "exit_offset_m": 1.5},
        "spin": spin_table(D + hold, 0.25),
        "deployment": {"operation": "extrude", "initial_length_m": l0, "final_length_m": lf, "profile": "smooth",
                       "duration_s": D, "hold_s": hold},
        "output": {"dt_s": 0.5},
    }
    assert ec.first_stage("extrude", l0, L) == n
    return data, (spin_function, spin_function_dot, ()), ec.smooth_profile(l0, lf, D), D, n


def test_quick_case_every_term_against_the_physical_chain():
    data, spin, length, D, n = quick_case()
    s, res, sol, inputs = compare(data, spin, length, D, n, TOL_QUICK)
    l_ddot = np.array([length(t)[2] for t in res.t])
    w = np.array([spin[0](t) for t in res.t])
    # l_ddot (0.063 m/s^2) above the centrifugal axial load (w1^2 + w2^2) l at its largest (0.052)
    assert np.max(np.abs(l_ddot)) > np.max(w[:, 0] ** 2 + w[:, 1] ** 2) * data["deployment"]["final_length_m"]
    assert np.all(np.abs(w[:, 0] * w[:, 1]) > 1e-4) and np.all(np.abs(w[:, 2]) > 0.01)


SLOW_CASES = {  # n, L, profile, damping, spin
    "n3-paper-spinup-undamped": (3, 5.0, "paper", 0.0, "spinup"),
    "n3-paper-spinup-zeta0.05": (3, 5.0, "paper", 0.05, "spinup"),
    "n5-smooth-table-undamped": (5, 3.0, "smooth", 0.0, "table"),
    "n5-smooth-table-zeta-per-mode": (5, 3.0, "smooth", [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10],
                                      "table"),
}


def slow_case(case):
    n, L, profile, damping, spin_kind = SLOW_CASES[case]
    l0, lf, D, hold = (n + 0.1) * L, (n + 0.9) * L, 150.0, 50.0
    if spin_kind == "spinup":
        w_final, Tr = [0.04, -0.03, 0.035], 120.0
        spin = {"kind": "spinup", "omega_rad_s": w_final, "rise_time_s": Tr}
        fns = (*ec.spinup(w_final, Tr), (Tr,))
    else:
        W = D + hold
        spin = spin_table(W, 0.5)
        fns = (lambda t: spin_function(t, W), lambda t: spin_function_dot(t, W), ())
    if profile == "paper":
        length, D_truth, _ = ec.paper_profile("extrude", l0, lf, 1500.0, duration=D)
    else:
        length, D_truth = ec.smooth_profile(l0, lf, D), D
    data = {
        "name": f"independent-{case}",
        "boom": {"mass_per_length_kg_m": RHO, "EI_Nm2": 150.0, "EJ_Nm2": 240.0},
        "chain": {"link_length_m": L, "modes": 2 * n, "damping_ratio": damping, "exit_offset_m": 1.5},
        "spin": spin,
        "deployment": {"operation": "extrude", "initial_length_m": l0, "final_length_m": lf, "profile": profile,
                       "duration_s": D, "hold_s": hold},
        "output": {"dt_s": 1.0},
    }
    return data, fns, length, D_truth, n


@pytest.mark.slow
@pytest.mark.parametrize("case", list(SLOW_CASES))
def test_modal_solver_reproduces_physical_chain(case):
    data, fns, length, D, n = slow_case(case)
    compare(data, fns, length, D, n, TOL_SLOW)
