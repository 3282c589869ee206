"""What every model takes from a scenario: the base motion, the deployment, the output grid, the
initial-state choice, the boom's properties (docs/model.md, "Substitute system" and "Deployment
profiles"). Nothing here knows how a model discretises the boom."""

from __future__ import annotations

import numpy as np

from .deployment import DeploymentPlan
from .deployment import plan as deployment_plan
from .motion import SpinHistory
from .scenario import Scenario


def output_times(total: float, dt: float) -> np.ndarray:
    """Output grid 0, dt, 2 dt, ... with the end time appended when dt does not divide it."""
    t = np.arange(0.0, total + 1e-9 * max(total, 1.0), dt)
    if t[-1] < total - 1e-9 * max(total, 1.0):
        t = np.append(t, total)
    return t


def batch_base_motion(runs: list["ScenarioInputs"], t: np.ndarray, member: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """omega, omega_dot (N, 3) at times t (N,) of the runs ``member`` (N,), for runs computed
    together (``wispsim.simulate_batch``). Constant spins and spin-ups of one rise time share their
    ramp (``SpinHistory.ramp``), which is then computed once for every row; tables run by run."""
    spins = [run.spin for run in runs]
    if _one_ramp(spins):
        ramp, ramp_rate = spins[0].ramp(t)
        final = np.stack([s.omega_final for s in spins])[member]
        return ramp[:, None] * final, ramp_rate[:, None] * final
    omega, omega_dot = np.empty((len(t), 3)), np.empty((len(t), 3))
    for m, spin in enumerate(spins):
        rows = np.flatnonzero(member == m)
        omega[rows], omega_dot[rows] = spin(t[rows])
    return omega, omega_dot


def base_motion_rows(runs: list["ScenarioInputs"], t) -> tuple[np.ndarray, np.ndarray]:
    """omega, omega_dot of several runs at the same times t, one row per (run, time), run first:
    (len(runs) x len(t), 3) each; a shared ramp computed once at t."""
    spins = [run.spin for run in runs]
    if _one_ramp(spins):
        ramp, ramp_rate = spins[0].ramp(t)
        final = np.stack([s.omega_final for s in spins])[:, None, :]
        return (ramp[:, None] * final).reshape(-1, 3), (ramp_rate[:, None] * final).reshape(-1, 3)
    return batch_base_motion(runs, np.tile(t, len(runs)), np.repeat(np.arange(len(runs)), len(t)))


def _one_ramp(spins) -> bool:
    """Whether the spins share ``SpinHistory.ramp``: constant spins, or spin-ups of one rise time."""
    first = spins[0]
    return first.kind != "table" and all(s.kind == first.kind and s.rise_time == first.rise_time for s in spins)


class ScenarioInputs:
    """The scenario as time functions and constants in SI units, shared by all models."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.spin = SpinHistory.from_spin(scenario.spin)
        self.deployment: DeploymentPlan = deployment_plan(scenario.deployment)
        self.r = scenario.chain["exit_offset_m"]
        self.rho = scenario.boom["mass_per_length_kg_m"]
        self.EI, self.EJ = scenario.bending_stiffness
        self.zeta = np.asarray(scenario.damping)
        self.modes = scenario.chain["modes"]
        self.initial_state = scenario.data["initial_state"]
        self.total = self.deployment.t_end + scenario.deployment["hold_s"]
        self.t_out = output_times(self.total, scenario.data["output"]["dt_s"])

    def base_motion(self, t) -> tuple[np.ndarray, np.ndarray]:
        """omega(t), omega_dot(t) of B in N, components in b1 b2 b3 (Eq. 7), shape t.shape + (3,)."""
        return self.spin(t)

    def length(self, t):
        """Outside length l(t), l_dot, l_ddot (Eqs. 34-35 or the smooth profile)."""
        return self.deployment.kinematics(t)

    def moving_planes(self) -> tuple[bool, bool]:
        """Whether the x- and the y-plane deflections can leave rest. With omega_3 = 0 and one of
        omega_1, omega_2 zero at all times the planes do not couple (the gyroscopic, omega_1 omega_2
        and omega_3_dot terms vanish: Eqs. 18-19, B5) and a plane whose forcing is identically zero
        (x is driven by omega_2, y by omega_1: Eqs. 20, B8) starts and stays at rest, in either
        initial state. Models then integrate only the other plane."""
        spin = self.spin
        rows = np.vstack([spin.omega_final[None, :], spin.table_omega.reshape(-1, 3)]) \
            if spin.kind == "table" else spin.omega_final[None, :]
        zero = np.all(rows == 0.0, axis=0)
        if not zero[2]:
            return True, True
        return bool(not zero[1]), bool(not zero[0])  # both when omega_1 and omega_2 both act

    def moving_coordinates(self, nu: int) -> np.ndarray:
        """Indices of the modal coordinates that can move, in the models' ordering x1, y1, x2, y2, ..."""
        x, y = self.moving_planes()
        every = np.arange(nu)
        return every[(every % 2 == 0) & x | (every % 2 == 1) & y]

    def input_timescale(self) -> float:
        """Shortest time over which omega(t) or l(t) change shape (a spin-up's rise time, a table's
        spacing, a smooth profile's duration or the paper profile's T_max): Magnus-4 errors from the
        inputs' drift scale as (step / that)^4."""
        spin, plan = self.spin, self.deployment
        scales = [np.inf]
        if spin.kind == "spinup":
            scales.append(spin.rise_time)
        elif spin.kind == "table":
            scales.append(np.diff(spin.table_t).min())
        if plan.operation != "fixed":
            scales.append(plan.t_end if plan.profile == "smooth" else plan.t_max)
        return float(min(scales))

    @property
    def steady_from(self) -> float:
        """Time after which every input is constant (omega, l held; omega_dot = l_dot = l_ddot = 0):
        steps that start there or later and have the same length have the same coefficients."""
        return max(self.spin.settled_time, self.deployment.t_end)

    @property
    def breakpoints(self) -> np.ndarray:
        """Times where an input is not smooth (end of deployment, spin breakpoints)."""
        return np.concatenate([[self.deployment.t_end], self.spin.breakpoints])
