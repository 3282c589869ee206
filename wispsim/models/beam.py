"""The continuous beam: the Euler-Bernoulli boom on 0 <= s <= l(t) outside the exit, its material
moving axially at l_dot, nu assumed modes in xi = s/l (docs/model.md, "The continuous beam",
Eqs. B1-B10; kernels in ``wispsim.beam_modes``).

One smooth linear time-varying system (Eq. B5) of size 2 nu + 1 over the whole run (no stages),
integrated with the chain's fourth-order Magnus steps (``wispsim.integrate``)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..beam_modes import (eigenfunctions, elastic_root_moment, matrices, modal_frequencies, root_moment, system,
                          system_terms, term_scalars)
from ..inputs import ScenarioInputs, base_motion_rows, batch_base_motion
from ..integrate import (FAST_MAX_STEP_S, GAUSS, DivergenceError, length_limited, magnus_exponents,
                         output_windows, small_matmul, small_matmul_t, step_nodes)
from ..motion import SpinHistory
from ..propagators import SmoothPropagators
from ..result import Result
from ..scenario import MAX_LENGTH_M, Scenario
from ..shared import SharedStore
from ..step_grid import StepGrid, step_grid
from .entry_points import WindowedModel
from .frozen import initial_state, oscillation_frequencies

# Deflected shape for the 3D view and the slope (validity) check: points along the beam at
# xi = 1, 1 - 1/n, ..., 1/n (tip first, like the chain's P_1..P_n), then the exit.
SHAPE_SAMPLES = 32
_AT_REST = np.zeros(SHAPE_SAMPLES)
_AT_REST.flags.writeable = False
# Magnus steps: at most 1 s, 1/150 of the inputs' timescale (as the chain's), and at most
# MAX_PHASE_PER_STEP_RAD of the fastest kept mode and FIRST_MODE_PHASE_PER_STEP_RAD of the first
# at the current length. Unlike the chain's, the beam's stiffness diag(Omega^2) itself drifts with
# l(t), and the error a step makes in a mode grows as its phase per step to the fourth power:
# 4 rad costs 1e-3 of the peak in the mode that carries the response (1 rad: 9e-6), but little in
# a weakly excited higher one (calibrated against the reference path, tests/test_beam.py,
# tests/test_moving_planes.py).
STEPS_PER_TIMESCALE = 150.0
MAX_PHASE_PER_STEP_RAD = 4.0
FIRST_MODE_PHASE_PER_STEP_RAD = 1.0


SHARED_STEPS = SharedStore(64)  # Prepared.steps by what they depend on


class Prepared:
    """A scenario's inputs as the beam's time functions and constant matrices."""

    def __init__(self, inputs: ScenarioInputs):
        self.base = inputs
        self.scenario = inputs.scenario
        self.plan = inputs.deployment
        self.nu = inputs.modes
        self.mats = matrices(self.nu)
        self.r, self.rho, self.EI, self.EJ = inputs.r, inputs.rho, inputs.EI, inputs.EJ
        self.zeta = inputs.zeta
        self.t_out = inputs.t_out
        self.breaks = inputs.breakpoints
        self.omega_hat, self.omega_first = _frequency_range_at_1m(self.nu, self.EI, self.EJ, self.rho)
        self.max_step = min(FAST_MAX_STEP_S, self.base.input_timescale() / STEPS_PER_TIMESCALE)
        self.max_phase = MAX_PHASE_PER_STEP_RAD
        self.phi_samples, self.dphi_samples = _samples(self.nu)
        self.active = inputs.moving_coordinates(self.nu)
        self.used, self.terms = _active_terms(self.nu, self.r, self.EI, self.EJ, self.rho,
                                              tuple(np.ravel(self.zeta)), tuple(self.active))

    def coefficient_timescale(self, t) -> np.ndarray:
        """Time over which Eq. B5's coefficients change shape at t: the inputs' timescale, and
        l / |l_dot| (they depend on 1 / l, e.g. Omega ~ 1 / l^2)."""
        length, l_dot, _ = self.base.length(t)
        with np.errstate(divide="ignore"):
            return np.minimum(self.base.input_timescale(), length / np.abs(l_dot))

    def time_functions(self, t):
        """omega, omega_dot (N, 3), l, l_dot, l_ddot (N,) at times t."""
        omega, omega_dot = self.base.base_motion(t)
        return (omega, omega_dot) + tuple(self.base.length(t))

    def system(self, t, steady=False):
        """K, D, f of Eq. B5 at times t; ``steady``: the spin at t held (omega_dot = l_dot = l_ddot = 0)."""
        omega, omega_dot, length, l_dot, l_ddot = self.time_functions(t)
        if steady:
            omega_dot, l_dot, l_ddot = np.zeros_like(omega_dot), np.zeros_like(l_dot), np.zeros_like(l_ddot)
        return system(self.mats, omega, omega_dot, length, l_dot, l_ddot, self.r, self.EI, self.EJ, self.rho,
                      self.zeta)

    def steps(self) -> StepGrid:
        """The run's ``StepGrid``, shared by the scenarios that differ in nothing it depends on (the
        deployment, the output grid, the inputs' breakpoints and timescale, the step rules and the
        modes' frequencies): a sweep's rows or a slider's moves that change only the spin's rate or
        axis."""
        return SHARED_STEPS.get(self._steps_key(), lambda: step_grid(self._new_step_nodes(), self.base.steady_from,
                                                                     self.breaks, self.coefficient_timescale))

    def _steps_key(self) -> tuple:
        return (tuple(sorted(self.scenario.deployment.items())), self.scenario.data["output"]["dt_s"],
                tuple(self.breaks), self.base.input_timescale(), self.max_step, self.max_phase, self.omega_hat,
                self.omega_first)

    @property
    def state_size(self) -> int:
        """The fast path's state [q, q', 1] over the active coordinates."""
        return 2 * len(self.active) + 1

    def batch_key(self) -> tuple:
        """Runs with equal keys share their step grid and every constant of Eq. B5 over the same
        active coordinates (they differ only in the spin): ``simulate_batch`` computes them together."""
        return self._steps_key() + (self.nu, self.r, self.rho, self.EI, self.EJ, tuple(np.ravel(self.zeta)),
                                    tuple(self.active))

    def step_nodes(self) -> np.ndarray:
        """The run's step nodes (``steps``)."""
        return self.steps().nodes

    def _new_step_nodes(self) -> np.ndarray:
        """Output times, input breakpoints, and subdivisions by the step rule above (the modes'
        frequencies Omega / l^2 taken at the shorter end of each interval's length range; the phase
        rules only while the length changes), then by the length timescale (``length_limited``)."""
        nodes = step_nodes(self.t_out, self.breaks, np.inf)
        ends = self.base.length(nodes)[0]
        shortest = np.minimum(ends[:-1], ends[1:])
        phase_step = shortest**2 * min(self.max_phase / self.omega_hat, FIRST_MODE_PHASE_PER_STEP_RAD / self.omega_first)
        by_phase = np.where(nodes[:-1] < self.plan.t_end, phase_step, np.inf)
        return length_limited(step_nodes(nodes, np.zeros(0), np.minimum(self.max_step, by_phase)), self.base.length)

    def scalars(self, functions) -> np.ndarray:
        """The scalar functions of time of Eq. B5's affine form (``term_scalars``) that act on the
        active coordinates, (N, u), at evaluated time functions."""
        return term_scalars(*functions, self.r).T[self.used].T

    def rows(self, scalars) -> np.ndarray:
        """The rows [-K, -D, f] of Eq. B5 over the active coordinates, (N, a, 2a + 1)."""
        a = len(self.active)
        return small_matmul(scalars, self.terms).reshape(len(scalars), a, 2 * a + 1)

    def augmented(self, scalars) -> np.ndarray:
        """A(t) of s' = A s, s = [q, q', 1] over the active coordinates."""
        a = len(self.active)
        A = np.zeros((len(scalars), 2 * a + 1, 2 * a + 1))
        A[:, :a, a : 2 * a] = np.eye(a)
        A[:, a : 2 * a, :] = self.rows(scalars)
        return A

    def acceleration(self, scalars, q, qd) -> np.ndarray:
        """q'' from Eq. B5 (zero on the coordinates at rest)."""
        act = self.active
        z = np.concatenate([q[:, act], qd[:, act], np.ones((len(q), 1))], axis=1)
        qdd = np.zeros_like(q)
        qdd[:, act] = np.einsum("naj,nj->na", self.rows(scalars), z)
        return qdd

    def initial_state(self) -> np.ndarray:
        """[q, q', 1] at t = 0; for a steady spin, Eq. B5's static equilibrium under the spin at t = 0."""
        def steady():
            K, _, f = self.system(np.zeros(1), steady=True)
            return K[0], f[0]

        return initial_state(self.nu, self.base.initial_state, steady, "beam")


def fast_windows(preps: list[Prepared], chunk_points: int | None):
    """The fast path of runs with one ``batch_key``: yields (progress, a Result window per run)."""
    prep = preps[0]
    steps = prep.steps()
    nu, act = prep.nu, prep.active
    a_ = len(act)
    keep = np.concatenate([act, nu + act, [2 * nu]])
    s = np.stack([p.initial_state()[keep] for p in preps])
    propagators = SmoothPropagators(step_exponents(preps, steps), steps.t0, steps.h, pieces=steps.pieces,
                                    members=len(preps))
    for progress, times, states in output_windows(prep.t_out, steps.nodes, s, propagators, steps.run, chunk_points):
        by_run = states.swapaxes(0, 1)
        q, qd = np.zeros((len(preps), len(times), nu)), np.zeros((len(preps), len(times), nu))
        q[:, :, act], qd[:, :, act] = by_run[:, :, :a_], by_run[:, :, a_ : 2 * a_]
        yield progress, outputs(preps, times, q, qd, "fast")


def batch_time_functions(preps: list[Prepared], t, member) -> tuple:
    """omega, omega_dot (N, 3), l, l_dot, l_ddot (N,) at times t of the runs ``member`` (one step
    grid: the length is the same for all)."""
    if len(preps) == 1:
        return preps[0].time_functions(t)
    return batch_base_motion([p.base for p in preps], t, member) + tuple(preps[0].base.length(t))


def step_exponents(preps: list[Prepared], grid: StepGrid):
    """``exponents(position, member)`` of ``SmoothPropagators`` for the grid's distinct steps: the
    Magnus-4 exponents of Eq. B5 over the active coordinates."""
    prep = preps[0]

    def exponents(position, member):
        k = np.floor(position).astype(int)
        hs = grid.h[k]
        t0 = grid.t0[k] + (position - k) * hs
        sc = prep.scalars(batch_time_functions(preps, np.concatenate([t0 + GAUSS[0] * hs, t0 + GAUSS[1] * hs]),
                                               np.concatenate([member, member])))
        return magnus_exponents(prep.augmented(sc[: len(k)]), prep.augmented(sc[len(k) :]), hs)

    return exponents


def reference(prep: Prepared, rtol=1e-10, atol=1e-13, method="DOP853") -> Result:
    """Eq. B5 by scipy's DOP853 at rtol 1e-10 between input breakpoints (the check of the fast path)."""
    from scipy.integrate import solve_ivp  # on first use, as in ``wispsim.motion``

    nu, t_out = prep.nu, prep.t_out

    def rhs(t, x):
        K, D, f = prep.system(np.array([t]))
        return np.concatenate([x[nu:], f[0] - K[0] @ x[:nu] - D[0] @ x[nu:]])

    cuts = np.unique(np.concatenate([[0.0, t_out[-1]], prep.breaks[(prep.breaks > 0) & (prep.breaks < t_out[-1])]]))
    y = prep.initial_state()[: 2 * nu]
    out = np.empty((len(t_out), 2 * nu))
    for ta, tb in zip(cuts[:-1], cuts[1:]):
        mask = (t_out >= ta) & (t_out <= tb)
        eval_t = np.union1d(t_out[mask], [tb])
        sol = solve_ivp(rhs, (ta, tb), y, method=method, rtol=rtol, atol=atol, t_eval=eval_t)
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            raise DivergenceError(f"reference integration failed ({ta:.6g}..{tb:.6g} s): {sol.message}")
        out[mask] = sol.y.T[np.searchsorted(eval_t, t_out[mask])]
        y = sol.y[:, -1]
    return outputs([prep], t_out, out[None, :, :nu], out[None, :, nu:], "reference")[0]


def outputs(preps: list[Prepared], t_out, q, qd, method) -> list[Result]:
    """Tip deflections (Eq. B1 at xi = 1), root moment from the inertia loads (Eq. B9), shape, slope
    of runs with one ``batch_key`` (q, qd: (runs, times, nu)), one Result per run; every output is a
    function of its own time's row, so the runs' rows are computed as one."""
    prep = preps[0]
    S, T = len(preps), len(t_out)
    functions = prep.time_functions(t_out)
    if S > 1:  # each run's spin, the length they share
        functions = base_motion_rows([p.base for p in preps], t_out) + tuple(np.tile(v, S) for v in functions[2:])
    omega, omega_dot, length, l_dot, l_ddot = functions
    q, qd = q.reshape(S * T, -1), qd.reshape(S * T, -1)
    qdd = prep.acceleration(prep.scalars(functions), q, qd)
    M1, M2 = root_moment(prep.mats, omega, omega_dot, length, l_dot, l_ddot, prep.r, prep.rho, q, qd, qdd)
    (x, dx), (y, dy) = (_plane_samples(prep, q, rows, moving)
                        for rows, moving in zip((prep.mats.ex, prep.mats.ey), prep.base.moving_planes()))
    slope = np.arctan(np.sqrt(_largest_square_sum(dx, dy, S * T)) / length)
    length, n, d = length[:T], np.full(T, SHAPE_SAMPLES), np.full(T, prep.r)
    return [Result(scenario=p.scenario, t=t_out, length=length, n_links=n, d=d, tip_x=x[rows, 0], tip_y=y[rows, 0],
                   root_moment_1=M1[rows], root_moment_2=M2[rows], q=q[rows], qdot=qd[rows], x_particles=x[rows],
                   y_particles=y[rows], omega=omega[rows], switch_times=np.zeros(0),
                   deployment_duration=p.plan.t_end, link_length=0.0, exit_offset=p.r, model="continuum",
                   method=method, sample_spacing=length / SHAPE_SAMPLES, slope=slope[rows],
                   notes=unused_fields(p.scenario))
            for p, rows in zip(preps, (slice(m * T, (m + 1) * T) for m in range(S)))]


def _plane_samples(prep: Prepared, q, rows, moving):
    """One plane's deflections at the shape samples (T, SHAPE_SAMPLES) and its xi-slopes there,
    sample first (SHAPE_SAMPLES, T); for a plane at rest (``ScenarioInputs.moving_planes``) zeros,
    read-only (one row broadcast), and None."""
    if not moving:
        return np.broadcast_to(_AT_REST, (len(q), SHAPE_SAMPLES)), None
    Q = q[:, rows.astype(bool)]
    return small_matmul(Q, prep.phi_samples.T), small_matmul_t(Q, prep.dphi_samples.T)


def _largest_square_sum(dx, dy, rows: int) -> np.ndarray:
    """max over the samples (axis 0) of dx^2 + dy^2 (a plane at rest given as None); overwrites dx, dy."""
    moving = [d for d in (dx, dy) if d is not None]
    if len(moving) < 2:  # the largest |d| without a temporary |d|
        return np.maximum(moving[0].max(axis=0), -moving[0].min(axis=0)) ** 2 if moving else np.zeros(rows)
    dx *= dx
    dy *= dy
    dx += dy
    return dx.max(axis=0)


# Cached: the scenarios of a sweep share them.
@lru_cache(maxsize=64)
def _frequency_range_at_1m(nu: int, EI: float, EJ: float, rho: float) -> tuple[float, float]:
    """The fastest and the slowest kept mode's frequency at l = 1 m (Omega scales as 1 / l^2)."""
    at_1m = modal_frequencies(matrices(nu), EI, EJ, rho, np.ones(1))
    return float(at_1m.max()), float(at_1m.min())


@lru_cache(maxsize=64)
def _active_terms(nu: int, r: float, EI: float, EJ: float, rho: float, zeta: tuple, active: tuple):
    """The constant matrices of Eq. B5's affine form (``system_terms``) restricted to the active
    coordinates, less the terms that act on none of them: (used term indices, the terms flattened
    (u, a (2a + 1))), read-only."""
    act = np.array(active, int)
    a = np.concatenate([act, nu + act, [2 * nu]])
    terms = system_terms(matrices(nu), r, EI, EJ, rho, np.array(zeta))[:, act][:, :, a]
    used = np.flatnonzero(np.any(terms != 0, axis=(1, 2)))
    flat = terms[used].reshape(len(used), terms.shape[1] * terms.shape[2])
    for array in (used, flat):
        array.flags.writeable = False
    return used, flat


@lru_cache(maxsize=16)
def _samples(nu: int):
    """phi_k and phi_k' at the shape samples xi = 1, 1 - 1/n, ..., 1/n."""
    xi = 1.0 - np.arange(SHAPE_SAMPLES) / SHAPE_SAMPLES
    phi, dphi, _ = eigenfunctions(matrices(nu).beta, xi)
    return phi, dphi


def unused_fields(scenario: Scenario) -> list[str]:
    return [f"chain.link_length_m = {scenario.chain['link_length_m']:g} m is not used by the continuous beam "
            "(no links: docs/model.md, 'The continuous beam')"]


def elastic_moment(result: Result) -> tuple[np.ndarray, np.ndarray]:
    """The modal-sum root moment (Eq. B10) of a beam result, for the convergence table."""
    prep = Prepared(ScenarioInputs(result.scenario))
    _, _, length, l_dot, _ = prep.time_functions(result.t)
    return elastic_root_moment(prep.mats, length, prep.EI, prep.EJ, prep.rho, prep.zeta, result.q, result.qdot, l_dot)


def spinning_frequencies(scenario: Scenario, length: float) -> dict:
    """Natural frequencies of the beam at outside length ``length`` under the spin at t = 0.

    Eq. B5 at fixed length (l_dot = l_ddot = 0), undamped, with the scenario's nu modes: the
    imaginary parts of the eigenvalues of [[0, I], [-K, -D]]. Returns {"n", "nonrotating",
    "spinning"} in rad/s; "n" is 0 (no links).
    """
    if not (np.isfinite(length) and 0 < length <= MAX_LENGTH_M):
        raise ValueError(f"--length: value {length!r} m is out of range (allowed 0 m < length <= {MAX_LENGTH_M:g} m)")
    nu = scenario.chain["modes"]
    mats = matrices(nu)
    EI, EJ = scenario.bending_stiffness
    rho = scenario.boom["mass_per_length_kg_m"]
    omega, omega_dot = SpinHistory.from_spin(scenario.spin)(np.array([0.0]))
    zero, ell = np.zeros(1), np.array([float(length)])
    K, D, _ = system(mats, omega, omega_dot, ell, zero, zero, scenario.chain["exit_offset_m"], EI, EJ, rho,
                     np.zeros(nu))
    return {"n": 0, "nonrotating": np.sort(modal_frequencies(mats, EI, EJ, rho, ell)[0]),
            "spinning": oscillation_frequencies(K[0], D[0])}


_ENTRY_POINTS = WindowedModel(Prepared, fast_windows, reference)
simulate, simulate_batch, stream = _ENTRY_POINTS.simulate, _ENTRY_POINTS.simulate_batch, _ENTRY_POINTS.stream
