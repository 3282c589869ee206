"""The paper's linear chain: stages, switches and outputs (Eqs. 8-32), integrated by
``wispsim.integrate`` (fast Magnus path and a tight reference path)."""

from __future__ import annotations

import numpy as np

from ..equations import modal_acceleration, root_moment, system_matrices
from ..inputs import ScenarioInputs, base_motion_rows, batch_base_motion
from ..integrate import (FAST_MAX_STEP_S, GAUSS, apply_switches, augmented_matrices,
                         integrate_reference, length_limited, magnus_exponents, output_windows, small_matmul,
                         step_nodes)
from ..modal import build_tables, tables
from ..motion import SpinHistory
from ..propagators import SmoothPropagators
from ..result import Result
from ..scenario import MAX_LENGTH_M, Scenario
from ..shared import SharedStore
from ..stages import ChainStages
from ..step_grid import StepGrid, step_grid
from .entry_points import WindowedModel
from .frozen import initial_state, oscillation_frequencies

# Steps per input timescale for the fast path: 150 keeps x1, y1, M within ~2e-5 of the reference
# for a 74 s spin-up (tests/test_accuracy.py); with the paper's 300 s spin-up or 1500 s T_max the
# 1 s cap governs.
STEPS_PER_TIMESCALE = 150.0
# Largest phase of the fastest kept mode per step. Magnus-4 is exact for frozen coefficients, but
# its error from the coefficients' drift grows with the modal frequency: with 12 modes on a 15 m
# boom (465 rad/s) a 0.67 s step was 5e-4 off the reference in M, 0.1 s 1.6e-5. 40 rad keeps the
# paper's nu = 4 cases at 1 s steps (34 rad/s at 15 m).
MAX_PHASE_PER_STEP_RAD = 40.0


class Prepared(ChainStages):
    """Everything about a scenario that does not depend on the integration: stages, inputs, tables."""

    def __init__(self, inputs: ScenarioInputs):
        super().__init__(inputs)
        self.tb = tables(inputs.rho, inputs.EI, inputs.EJ, self.L, inputs.modes, self.plan.n_max)
        self.zeta = inputs.zeta
        # The fast path works on the coordinates that can move (``ScenarioInputs.moving_planes``).
        self.coords = inputs.moving_coordinates(self.tb.nu)
        self.moving = self.tb.restricted(self.coords)
        self.moving_zeta = self.zeta[self.coords]
        omega_max = float(self.tb.omega[self.plan.n_min - self.tb.first : self.plan.n_max - self.tb.first + 1].max())
        self.max_step = min(FAST_MAX_STEP_S, self.base.input_timescale() / STEPS_PER_TIMESCALE,
                            MAX_PHASE_PER_STEP_RAD / max(omega_max, 1e-12))

    def steps(self) -> StepGrid:
        """The run's ``StepGrid`` (``_step_plan``; pieces within a stage, between input breakpoints,
        over the inputs' timescale), shared by the scenarios that differ in nothing it depends on
        (the deployment and link length, the output grid, the inputs' breakpoints and timescale, the
        step cap): a sweep's rows or a slider's moves that change only the spin's rate or axis."""
        def make():
            nodes, stage, switch_after = _step_plan(self)
            timescale = self.base.input_timescale()
            return step_grid(nodes, self.base.steady_from, self.breaks, lambda t0: np.full(len(t0), timescale),
                             stage, switch_after)

        return SHARED_STEPS.get(self._steps_key(), make)

    def _steps_key(self) -> tuple:
        return (tuple(sorted(self.scenario.deployment.items())), self.L, self.scenario.data["output"]["dt_s"],
                tuple(self.breaks), self.base.input_timescale(), self.max_step)

    @property
    def state_size(self) -> int:
        """The fast path's state [q, q', 1] over the moving coordinates."""
        return 2 * self.moving.nu + 1

    def batch_key(self) -> tuple:
        """Runs with equal keys share their step grid, modal tables, exit offset, damping and moving
        coordinates (they differ only in the spin): ``simulate_batch`` computes them together."""
        b = self.base
        return self._steps_key() + (b.rho, b.EI, b.EJ, b.modes, b.r, tuple(np.ravel(self.zeta)), tuple(self.coords))

    def initial_state(self) -> np.ndarray:
        """[q, q', 1] at t = 0; for a steady spin, Eq. 26's static equilibrium at the spin at t = 0
        held steady (omega_dot = d_dot = d_ddot = 0)."""
        def steady():
            n0 = np.array([self.plan.n_initial])
            omega, _, d, _, _ = self.inputs(np.array([0.0]), n0)
            zero3, zero = np.zeros((1, 3)), np.zeros(1)
            Kt, _, f = system_matrices(self.tb, n0, omega, zero3, d, zero, zero, self.zeta)
            return Kt[0], f[0]

        return initial_state(self.tb.nu, self.base.initial_state, steady, "chain")


SHARED_STEPS = SharedStore(64)  # Prepared.steps by what they depend on


def _step_plan(prep: Prepared):
    nodes = length_limited(step_nodes(prep.t_out, prep.breaks, prep.max_step), prep.plan.kinematics)
    stage = prep.plan.stage(0.5 * (nodes[:-1] + nodes[1:]))
    switch_after = np.append(np.diff(stage), 0)
    return nodes, stage, switch_after


def fast_windows(preps: list[Prepared], chunk_points: int | None):
    """The fast path of runs with one ``batch_key``: yields (progress, a Result window per run)."""
    prep = preps[0]
    grid = prep.steps()
    stage, switch_after = grid.stage, grid.switch_after
    nu, a_ = prep.tb.nu, prep.moving.nu
    keep = np.concatenate([prep.coords, nu + prep.coords, [2 * nu]])
    s = np.stack([p.initial_state()[keep] for p in preps])
    propagators = _step_propagators(preps, grid)

    def switches(E, i0, i1):
        return apply_switches(prep.moving, E, stage[i0:i1], switch_after[i0:i1])

    def where(i):
        return f" (stage n = {stage[max(i - 1, 0)]})"

    for progress, times, states in output_windows(prep.t_out, grid.nodes, s, propagators, grid.run, chunk_points,
                                                  switches, where):
        by_run = states.swapaxes(0, 1)
        results = outputs(preps, prep.moving, prep.moving_zeta, times, by_run[:, :, :a_], by_run[:, :, a_ : 2 * a_],
                          "fast")
        for result in results:
            result.q, result.qdot = (_all_coordinates(prep, v) for v in (result.q, result.qdot))
        yield progress, results


def batch_inputs(preps: list[Prepared], t, n, member) -> tuple:
    """``ChainStages.inputs`` at times t in stages n of the runs ``member`` (one step grid: the
    length and so d are the same for all)."""
    inputs = preps[0].inputs(t, n)
    if len(preps) == 1:
        return inputs
    return batch_base_motion([p.base for p in preps], t, member) + inputs[2:]


def _step_propagators(preps: list[Prepared], grid: StepGrid) -> SmoothPropagators:
    """The Magnus-4 propagators of the runs' distinct steps (``SmoothPropagators``: pieces within a
    stage, between input breakpoints)."""
    prep = preps[0]
    stage = grid.stage[grid.starts]  # of each distinct step

    def exponents(position, member):
        k = np.floor(position).astype(int)
        n, hs = np.tile(stage[k], 2), grid.h[k]
        t0 = grid.t0[k] + (position - k) * hs
        gauss = np.concatenate([t0 + GAUSS[0] * hs, t0 + GAUSS[1] * hs])
        A = augmented_matrices(prep.moving, n, batch_inputs(preps, gauss, n, np.concatenate([member, member])),
                               prep.moving_zeta)
        return magnus_exponents(A[: len(k)], A[len(k) :], hs)

    return SmoothPropagators(exponents, grid.t0, grid.h, pieces=grid.pieces, members=len(preps))


def _all_coordinates(prep: Prepared, v: np.ndarray) -> np.ndarray:
    """Modal coordinates of the moving planes placed among all nu (zeros for a plane at rest)."""
    full = np.zeros((len(v), prep.tb.nu))
    full[:, prep.coords] = v
    return full


def reference(prep: Prepared, **solver) -> Result:
    plan = prep.plan
    edges = np.concatenate([[0.0], plan.switch_times, [prep.total]])
    step = 1 if plan.operation == "extrude" else -1
    segments = [(edges[i], edges[i + 1], plan.n_initial + step * i, step if i < len(edges) - 2 else 0)
                for i in range(len(edges) - 1)]
    states = integrate_reference(prep.tb, segments, prep.inputs, prep.zeta, prep.initial_state(), prep.t_out, **solver)
    nu = prep.tb.nu
    return outputs([prep], prep.tb, prep.zeta, prep.t_out, states[None, :, :nu], states[None, :, nu : 2 * nu],
                   "reference")[0]


def outputs(preps: list[Prepared], tb, zeta, t_out, q, qd, method) -> list[Result]:
    """Eqs. 8-9 (particle deflections), 28-29 (tip), 26 (q''), 30-32 (root moment), from the modal
    coordinates of ``tb`` (all of them, or those that move) of runs with one ``batch_key`` (q, qd:
    (runs, times, coordinates)), one Result per run; every output is a function of its own time's
    row, so the runs' rows are computed as one."""
    prep = preps[0]
    S, T = len(preps), len(t_out)
    n_out = prep.plan.stage(t_out)
    n = np.tile(n_out, S)
    inputs = prep.inputs(t_out, n_out)
    if S > 1:  # each run's spin, the stages and length they share
        inputs = base_motion_rows([p.base for p in preps], t_out) + tuple(np.tile(v, S) for v in inputs[2:])
    omega, omega_dot, d, d_dot, d_ddot = inputs
    x, y = (v.reshape(S * T, -1) for v in particle_deflections(tb, n_out, q))
    q, qd = q.reshape(S * T, -1), qd.reshape(S * T, -1)
    qdd = modal_acceleration(tb, n, *inputs, zeta, q, qd)
    M1, M2 = root_moment(tb, n, omega, omega_dot, d, d_dot, d_ddot, prep.r, q, qd, qdd)
    length, d = prep.plan.kinematics(t_out)[0], d[:T]
    return [Result(scenario=p.scenario, t=t_out, length=length, n_links=n_out, d=d, tip_x=x[rows, 0], tip_y=y[rows, 0],
                   root_moment_1=M1[rows], root_moment_2=M2[rows], q=q[rows], qdot=qd[rows], x_particles=x[rows],
                   y_particles=y[rows], omega=omega[rows], switch_times=p.plan.switch_times,
                   deployment_duration=p.plan.t_end, link_length=p.L, exit_offset=p.r, model="linear", method=method)
            for p, rows in zip(preps, (slice(m * T, (m + 1) * T) for m in range(S)))]


def particle_deflections(tb, n, q) -> tuple[np.ndarray, np.ndarray]:
    """x_k, y_k of P_1..P_n (Eqs. 8-9) at each output, NaN beyond n (q: (runs, outputs, nu), the
    stages n: (outputs,)): the modal matrices of each run of outputs in one stage times that run's q
    (a gather of the stage's matrices per output would copy n_max x nu numbers per output), in
    products below BLAS's threading threshold (``small_matmul``: a long hold at L = 0.25 m is one
    product of 1.5M multiply-adds, and the threads it wakes spin on the other core afterwards)."""
    x = np.full(q.shape[:-1] + (tb.n_max,), np.nan)
    y = np.full(q.shape[:-1] + (tb.n_max,), np.nan)
    starts = np.flatnonzero(np.diff(n, prepend=-1))
    for a, b in zip(starts, np.append(starts[1:], len(n))):
        k = n[a]
        for plane, modes in ((x, tb.A[k - tb.first, :k].T), (y, tb.B[k - tb.first, :k].T)):
            if len(q) == 1:  # written in place
                small_matmul(q[0, a:b], modes, out=plane[0, a:b, :k])
            else:  # every run's outputs of the stage, one product
                plane[:, a:b, :k] = small_matmul(q[:, a:b].reshape(-1, q.shape[-1]), modes).reshape(len(q), b - a, k)
    return x, y


def spinning_frequencies(scenario: Scenario, length: float) -> dict:
    """Natural frequencies of the chain at outside length ``length`` under the spin at t = 0.

    All 2n modes of the chain, with the gyroscopic (G, Eq. 18) and centrifugal (K, Eq. 19) terms of
    Eq. 26 at fixed length (d_dot = d_ddot = 0), no damping: the imaginary parts of the eigenvalues
    of [[0, I], [-(K + Omega^2), -G]]. Returns {"n", "nonrotating", "spinning"} in rad/s.
    """
    L = scenario.chain["link_length_m"]
    if not (np.isfinite(length) and L <= length <= MAX_LENGTH_M):
        raise ValueError(f"--length: value {length!r} m is out of range (allowed {L:g} m <= length <= {MAX_LENGTH_M:g} m)")
    n = max(1, int(np.ceil(length / L - 1e-9)) - 1)
    EI, EJ = scenario.bending_stiffness
    # the frozen chain's own stage alone: every stage's tables with all 2n modes would take ~290 n^3
    # bytes (4 GB at n = 199)
    tb = build_tables(scenario.boom["mass_per_length_kg_m"], EI, EJ, L, 2 * n, n, first=n)
    omega, omega_dot = SpinHistory.from_spin(scenario.spin)(np.array([0.0]))
    d = np.array([scenario.chain["exit_offset_m"] + length - n * L])
    nn, zero = np.array([n]), np.zeros(1)
    Kt, G, _ = system_matrices(tb, nn, omega, omega_dot, d, zero, zero, np.zeros(2 * n))
    return {"n": n, "nonrotating": np.sort(tb.omega[0]), "spinning": oscillation_frequencies(Kt[0], G[0])}


_ENTRY_POINTS = WindowedModel(Prepared, fast_windows, reference)
simulate, simulate_batch, stream = _ENTRY_POINTS.simulate, _ENTRY_POINTS.simulate_batch, _ENTRY_POINTS.stream
