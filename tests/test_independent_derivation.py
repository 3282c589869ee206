"""Issue test 1: the modal solver against an independent derivation.

``wispsim.simulate(..., method="reference")`` (modal coordinates, Eqs. 8-32 with nu = 2n modes)
must reproduce the physical-coordinate chain of ``tests/truths/exact_chain.py``: exact particle
kinematics and Kane's equations in x_k, y_k, linearised numerically (central differences) about the
straight chain, integrated with DOP853 (rtol 1e-11); the root moment straight from Eq. 52 with
particle accelerations, linearised the same way.  With all 2n modes kept the modal transformation
is invertible, so the two must agree to integration accuracy.  Tolerance: 1e-6 of each signal's
peak.  The reference shares only the prescribed inputs with wispsim (omega(t), omega_dot(t) from
``wispsim.motion.SpinHistory``; l, l_dot, l_ddot from ``wispsim.deployment.plan``).

Each case has all three omega components non-zero and varying (spin table), EI != EJ (catches
swapped planes), an exit offset r != 0, and an extrusion that stays inside one stage (no switch).
The responses are large for a 15-20 m boom, which does not matter: both models are linear.
"""

from __future__ import annotations

import numpy as np
import pytest

from wispsim import Scenario, simulate
from wispsim.deployment import plan
from wispsim.motion import SpinHistory

try:  # tests/ on sys.path (rootdir-less "prepend" import mode)
    from truths import exact_chain as ec
except ImportError:  # tests is a package
    from tests.truths import exact_chain as ec

TOL = 1e-6

SPIN_TABLE = {
    "kind": "table",
    "table_t_s": [0.0, 40.0, 90.0, 140.0, 200.0],
    "table_omega_rad_s": [[0.012, -0.006, 0.009], [0.036, 0.018, 0.024], [0.030, -0.024, 0.036],
                          [0.048, 0.012, -0.018], [0.042, -0.018, 0.030]],
}


def _scenario(n, L, profile, damping):
    return {
        "name": f"independent-n{n}",
        "boom": {"mass_per_length_kg_m": 0.3644, "EI_Nm2": 150.0, "EJ_Nm2": 240.0},
        "chain": {"link_length_m": L, "modes": 2 * n, "damping_ratio": damping, "exit_offset_m": 1.5},
        "spin": SPIN_TABLE,
        "deployment": {"operation": "extrude", "initial_length_m": (n + 0.1) * L,
                       "final_length_m": (n + 0.9) * L, "profile": profile, "duration_s": 150.0,
                       "hold_s": 50.0},
        "output": {"dt_s": 1.0},
    }


CASES = {
    "n3-paper-undamped": (3, 5.0, "paper", 0.0),
    "n3-paper-zeta0.05": (3, 5.0, "paper", 0.05),
    "n5-smooth-undamped": (5, 3.0, "smooth", 0.0),
    "n5-smooth-zeta-per-mode": (5, 3.0, "smooth", [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10]),
}

_cache: dict = {}


def _run(case):
    if case in _cache:
        return _cache[case]
    n_expected, L, profile, damping = CASES[case]
    s = Scenario.from_dict(_scenario(n_expected, L, profile, damping))
    res = simulate(s, method="reference")
    r = s.chain["exit_offset_m"]
    p = plan(s.deployment, L)
    n = int(p.n_initial)
    spin = SpinHistory.from_spin(s.spin)
    inputs = ec.Inputs.from_wispsim(spin, p, n, L, r)
    EI, EJ = s.bending_stiffness
    z = s.chain["damping_ratio"]
    zeta = None if (np.isscalar(z) and z == 0) else z  # list: order x1, y1, x2, y2, ... as in the scenario
    sol = ec.simulate_linear(n, L, s.boom["mass_per_length_kg_m"], EI, EJ, inputs, res.t, zeta=zeta, r=r)
    M1, M2 = ec.root_moment_of(sol, inputs)
    _cache[case] = (s, res, p, n, inputs, sol, M1, M2)
    return _cache[case]


def _dev(mine, theirs):
    mine, theirs = np.asarray(mine), np.asarray(theirs)
    return float(np.max(np.abs(mine - theirs)) / np.max(np.abs(mine)))


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_modal_solver_reproduces_physical_chain(case):
    s, res, p, n, inputs, sol, M1, M2 = _run(case)
    # the scenario is what it claims: one stage, n as intended, omega fully 3-D and varying
    assert n == CASES[case][0] and len(p.switch_times) == 0
    assert np.all(np.asarray(res.n_links) == n)
    w = np.array([inputs.at(t)[0] for t in res.t])
    assert np.all(np.abs(w).min(axis=0) > 0) and np.all(np.ptp(w, axis=0) > 0.01)
    np.testing.assert_allclose(res.t, sol.t)
    devs = {
        "x1": _dev(sol.x[:, 0], res.tip_x),
        "y1": _dev(sol.y[:, 0], res.tip_y),
        "M1": _dev(M1, res.root_moment_1),
        "M2": _dev(M2, res.root_moment_2),
        "x_k": _dev(sol.x, np.asarray(res.x_particles)[:, :n]),
        "y_k": _dev(sol.y, np.asarray(res.y_particles)[:, :n]),
    }
    print(case, {k: f"{v:.2e}" for k, v in devs.items()})
    bad = {k: v for k, v in devs.items() if not v < TOL}
    assert not bad, f"{case}: deviations relative to peak over {TOL:g}: {bad}"


@pytest.mark.slow
def test_case_is_sensitive_to_the_eq32_omega1_omega2_sign():
    """The printed Eq. 32 has (-w3_dot - w1 w2) where (-w3_dot + w1 w2) belongs; that error would
    change M2 by 2 w1 w2 sum_k m_k (Z_k - r) y_k.  In these cases that is far above the tolerance,
    so the comparison above does test the term."""
    s, res, p, n, inputs, sol, M1, M2 = _run("n3-paper-undamped")
    ch = sol.chain
    P = [inputs.at(t) for t in sol.t]
    w = np.array([q[0] for q in P])
    d = np.array([q[2] for q in P])
    Zr = d[:, None] - ch.r + (n - np.arange(1, n + 1) + 1)[None, :] * ch.L  # Z_k - r
    delta = 2 * w[:, 0] * w[:, 1] * np.sum(ch.m * Zr * sol.y, axis=1)
    assert np.max(np.abs(delta)) > 1e3 * TOL * np.max(np.abs(M2))
