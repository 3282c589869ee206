"""The paper's cases (Figs. 1, 2, 4, 5, 6) as scenarios. nu = 4, zeta = 0.05, L = 5 m, WISP boom."""

from __future__ import annotations

import math

from .scenario import Scenario, ScenarioError

DEG = math.pi / 180.0
W5 = math.sqrt(1 / 1.01) * DEG  # Eq. 36: |omega| = 1 deg/s with omega_3 = 0.1 omega_1

_PAPER_TIMING = ("Paper profile (v_max = 0.133 m/s, T_max = 1500 s); the 135 m take ~1390 s (paper: 1387 s) "
                 "with the paper's timing (docs/model.md, 'Deployment profiles'), then 600 s of hold.")


def _deploy(operation: str) -> dict:
    lengths = (15.0, 150.0) if operation == "extrude" else (150.0, 15.0)
    return {"operation": operation, "initial_length_m": lengths[0], "final_length_m": lengths[1],
            "profile": "paper", "v_max_m_s": 0.133, "t_max_s": 1500.0, "duration_s": None,
            "paper_offset_s": None, "hold_s": 600.0}


PRESETS: dict[str, dict] = {
    "fig1": {
        "name": "fig1",
        "description": "Fig. 1: extrusion 15 -> 150 m, spin 1 deg/s about b1 (normal to the boom). "
                       + _PAPER_TIMING + " Starts at rest, undeformed.",
        "spin": {"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.0]},
        "deployment": _deploy("extrude"),
        "initial_state": "rest_undeformed",
    },
    "fig2": {
        "name": "fig2",
        "description": "Fig. 2: retraction 150 -> 15 m, spin 1 deg/s about b1. " + _PAPER_TIMING
                       + " Starts at rest in the steady-spin equilibrium of the deployed boom.",
        "spin": {"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.0]},
        "deployment": _deploy("retract"),
        "initial_state": "steady_spin",
    },
    "fig4": {
        "name": "fig4",
        "description": "Fig. 4: spin-up (Eq. 33) of the 150 m boom about b1 to 0.125 deg/s (0.0021815 rad/s) "
                       "over 300 s; L = 5 m, n* = 29; 600 s simulated. Starts at rest, undeformed.",
        "spin": {"kind": "spinup", "omega_rad_s": [0.125 / 57.3, 0.0, 0.0], "rise_time_s": 300.0},
        "deployment": {"operation": "fixed", "initial_length_m": 150.0, "final_length_m": 150.0, "hold_s": 600.0},
        "initial_state": "rest_undeformed",
    },
    "fig5": {
        "name": "fig5",
        "description": "Fig. 5: extrusion 15 -> 150 m, omega_1 = (1/1.01)^0.5 deg/s, omega_3 = 0.1 omega_1 (Eq. 36). "
                       + _PAPER_TIMING + " Starts at rest, undeformed.",
        "spin": {"kind": "constant", "omega_rad_s": [W5, 0.0, 0.1 * W5]},
        "deployment": _deploy("extrude"),
        "initial_state": "rest_undeformed",
    },
    "fig6": {
        "name": "fig6",
        "description": "Fig. 6: retraction 150 -> 15 m, omega as in Fig. 5 (Eq. 36). " + _PAPER_TIMING
                       + " Starts at rest in the steady-spin equilibrium of the deployed boom (Fig. 6 depends on it).",
        "spin": {"kind": "constant", "omega_rad_s": [W5, 0.0, 0.1 * W5]},
        "deployment": _deploy("retract"),
        "initial_state": "steady_spin",
    },
}
for _p in PRESETS.values():
    _p.setdefault("chain", {"link_length_m": 5.0, "modes": 4, "damping_ratio": 0.05, "exit_offset_m": 0.0})


def preset(name: str) -> Scenario:
    """The named paper case as a validated Scenario."""
    if name not in PRESETS:
        raise ScenarioError([("preset", f"unknown preset {name!r} (known: {', '.join(PRESETS)})")])
    return Scenario.from_dict(PRESETS[name])
