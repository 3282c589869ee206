"""Time integration of Eq. 26 between stage switches, with the re-projection (Eqs. 21-25) at switches.

State s = [q, q', 1] (the constant 1 carries the forcing f), s' = A(t) s with
    A = [[0, I, 0], [-(K + Omega^2), -(G + 2 zeta Omega), f], [0, 0, 0]].

Fast path (``magnus4``): fourth-order Magnus integrator with two Gauss points per step,
    s_{i+1} = expm(h/2 (A1 + A2) + sqrt(3)/12 h^2 [A2, A1]) s_i,
which propagates the modal oscillators exactly for frozen coefficients, so its step is set by how
fast omega(t), d(t) change (slow), not by the highest modal frequency. The step exponentials are
computed at once (batched scaling-and-squaring Taylor; along smooth pieces only at a few steps and
interpolated between, ``wispsim.propagators``); the only serial part is the recurrence of the states
(``propagate``).

Reference path (``reference``): scipy's DOP853 at rtol 1e-10 on each stage, same switches.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.linalg.blas import dtbsv

from .equations import system_matrices

FAST_MAX_STEP_S = 1.0
# Steps per length timescale l / |l_dot| while the length changes (both linear models): the
# coefficients drift with l, and on fast deployments 1 s steps were 1.5-2e-4 of the peak off the
# reference in M (a 300 s smooth extrusion 15 -> 60 m or retraction 60 -> 15 m; the fast path's bar
# is 1e-4), with this rule 2e-5 to 6e-5; the paper's cases keep their steps
# (tests/test_fast_deployments.py).
STEPS_PER_LENGTH_TIMESCALE = 200.0
GAUSS = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)


class SimulationError(RuntimeError):
    """A valid scenario whose integration failed (diverged, singular equilibrium)."""


class DivergenceError(SimulationError):
    """The integration produced non-finite numbers."""


def augmented_matrices(tb, n, inp, zeta):
    """A(t) of the augmented first-order system at evaluated inputs ``inp`` = (omega, omega_dot, d,
    d_dot, d_ddot), stage ``n`` per row."""
    Kt, Dt, f = system_matrices(tb, n, *inp, zeta)
    N, nu = f.shape
    A = np.zeros((N, 2 * nu + 1, 2 * nu + 1))
    A[:, :nu, nu : 2 * nu] = np.eye(nu)
    A[:, nu : 2 * nu, :nu] = -Kt
    A[:, nu : 2 * nu, nu : 2 * nu] = -Dt
    A[:, nu : 2 * nu, 2 * nu] = f
    return A


def settled_runs(h: np.ndarray, steady: int) -> tuple[np.ndarray, np.ndarray]:
    """(first step of each run of identical steps, run index of every step), for steps whose
    coefficients are constant from step ``steady`` on (every input settled:
    ``ScenarioInputs.steady_from``): there consecutive steps of the same length are identical and
    computed once; the steps before are each their own."""
    new = np.ones(len(h), bool)
    new[steady + 1 :] = h[steady + 1 :] != h[steady:-1]
    return np.flatnonzero(new), np.cumsum(new) - 1


_SINGLE_THREAD_MULADDS = 1 << 18


def small_matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """a @ b for a tall a (N, k) and a small b (k, m), in row blocks below OpenBLAS's threading
    threshold (~2^18 multiply-adds): its threads spin while they wait, so a threaded product of
    this kind costs several times the CPU of a single-threaded one (and waits for a core on a
    loaded machine); einsum's own loop is eight times slower. ``out``: where to write it."""
    rows = max(1, _SINGLE_THREAD_MULADDS // max(1, b.shape[0] * b.shape[1]))
    if out is None:
        if len(a) <= rows:
            return a @ b
        out = np.empty((len(a), b.shape[1]))
    for i in range(0, len(a), rows):
        np.matmul(a[i : i + rows], b, out=out[i : i + rows])
    return out


def small_matmul_t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(a @ b).T as a contiguous (m, N) array, for a tall a (N, k) and a small b (k, m): b.T @ a.T
    in column blocks below OpenBLAS's threading threshold (``small_matmul``). Its rows are the
    products' columns, each contiguous for the elementwise work that follows."""
    cols = max(1, _SINGLE_THREAD_MULADDS // max(1, b.shape[0] * b.shape[1]))
    out = np.empty((b.shape[1], len(a)))
    for i in range(0, len(a), cols):
        np.matmul(b.T, a[i : i + cols].T, out=out[:, i : i + cols])
    return out


_TAYLOR = 1.0 / np.cumprod(np.concatenate([[1.0], np.arange(1.0, 17.0)]))  # 1/k!, k = 0..16
_BLOCKS = _TAYLOR[:16].reshape(4, 4)  # row j: the coefficients of I, Y, Y^2, Y^3 in block j


def inf_norms(X: np.ndarray) -> np.ndarray:
    """||X_i||_inf (largest absolute row sum) of each matrix in a stack, column by column: numpy's
    reductions over an axis of length 5-9 cost more than these few vector operations."""
    A = np.abs(X)
    rows = A[:, :, 0].copy()
    for j in range(1, X.shape[2]):
        rows += A[:, :, j]
    return rows.max(axis=1)


def expm_batch(X: np.ndarray) -> np.ndarray:
    """exp of each matrix in a stack: scaling and squaring with a degree-16 Taylor polynomial.

    Each matrix is scaled by its own 2^s so that ||X / 2^s||_inf <= 1 (truncation error below
    1/17! ~ 3e-15, relative); the polynomial is evaluated Paterson-Stockmeyer style in powers of
    Y^4 (6 products instead of 16). The matrices are sorted by s, so that the k-th squaring is one
    product over the suffix of those with s >= k.
    """
    N, n, _ = X.shape
    if N == 0:
        return X.copy()
    norms = inf_norms(X)
    s = np.where(norms > 1.0, np.ceil(np.log2(np.maximum(norms, 1.0))), 0).astype(int)
    order = np.argsort(s, kind="stable")
    s = s[order]
    powers = np.empty((3, N, n, n))  # Y, Y^2, Y^3
    Y = powers[0]
    np.multiply(X[order], np.ldexp(1.0, -s)[:, None, None], out=Y)
    np.matmul(Y, Y, out=powers[1])
    np.matmul(powers[1], Y, out=powers[2])
    Y4 = powers[1] @ powers[1]
    # the four blocks c_4j I + c_4j+1 Y + c_4j+2 Y^2 + c_4j+3 Y^3 (j = 0..3) in one product
    blocks = small_matmul_t(powers.reshape(3, -1).T, _BLOCKS[:, 1:].T).reshape(4, N, n, n)
    diag = np.arange(n)
    blocks[:, :, diag, diag] += _BLOCKS[:, :1, None]
    E = _TAYLOR[16] * Y4
    E += blocks[3]
    F = np.empty_like(E)
    for j in (2, 1, 0):
        np.matmul(Y4, E, out=F)
        F += blocks[j]
        E, F = F, E
    for first in np.searchsorted(s, np.arange(1, s[-1] + 1)):
        E[first:] = E[first:] @ E[first:]
    out = np.empty_like(E)
    out[order] = E
    return out


def step_nodes(t_out: np.ndarray, breaks: np.ndarray, max_step) -> np.ndarray:
    """Sorted step nodes: output times, breakpoints, and equal subdivisions of each gap so that no
    step exceeds max_step (a number, or one per gap of the output times and breakpoints)."""
    inside = breaks[(breaks > t_out[0]) & (breaks < t_out[-1])]
    # np.unique sorts: skipped for the usual increasing grid with no breakpoint to merge in
    increasing = len(inside) == 0 and np.all(t_out[1:] > t_out[:-1])
    nodes = t_out if increasing else np.unique(np.concatenate([t_out, inside]))
    gaps = np.diff(nodes)
    pieces = np.maximum(1, np.ceil(gaps / max_step - 1e-9).astype(int))
    if pieces.max() == 1:
        return nodes
    gap_of = np.repeat(np.arange(len(gaps)), pieces)
    within = np.arange(len(gap_of)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    return np.append(nodes[gap_of] + gaps[gap_of] * (within / pieces[gap_of]), nodes[-1])


def length_limited(nodes: np.ndarray, kinematics) -> np.ndarray:
    """The nodes subdivided so that no step exceeds the length timescale at its ends, the shorter l
    over the larger |l_dot|, by STEPS_PER_LENGTH_TIMESCALE (``kinematics(t)`` -> l, l_dot, l_ddot)."""
    length, l_dot, _ = kinematics(nodes)
    speed = np.maximum(np.abs(l_dot[:-1]), np.abs(l_dot[1:]))
    with np.errstate(divide="ignore"):
        limit = np.minimum(length[:-1], length[1:]) / speed / STEPS_PER_LENGTH_TIMESCALE
    return step_nodes(nodes, np.zeros(0), limit)


def magnus_exponents(A1, A2, h) -> np.ndarray:
    """The fourth-order Magnus exponents h/2 (A1 + A2) + sqrt(3)/12 h^2 [A2, A1] of a stack of steps
    (A1, A2: A at the two Gauss points of each step)."""
    hh = h[:, None, None]
    X = A1 + A2
    X *= 0.5 * hh
    C = A2 @ A1
    C -= A1 @ A2
    C *= (math.sqrt(3) / 12) * hh**2
    X += C
    return X


def balancing(X: np.ndarray) -> np.ndarray:
    """Per coordinate k of s = [q, q', 1], a power of 2 near sqrt(|X_q'k q k| / |X_qk q'k|) (~ the
    modal frequency of coordinate k times the step), for the exact similarity D^-1 X D with
    D = diag(I, diag(c), 1): it balances each oscillator's pair of entries, so that ||X|| drops
    from ~Omega_k^2 h to ~Omega_k h (about half the squarings)."""
    nu = (X.shape[-1] - 1) // 2
    k = np.arange(nu)
    upper, lower = np.abs(X[:, k, nu + k]), np.abs(X[:, nu + k, k])
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.round(0.5 * np.log2(lower / upper))
    e[~np.isfinite(e)] = 0.0  # a zero entry (an oscillator at rest, a constant coordinate): left as it is
    return np.ldexp(1.0, np.clip(e, -500, 500).astype(int))


EXPM_CHUNK = 512  # matrices per expm_batch call: its nine work arrays then stay in a core's L2 cache


def exponentials(X: np.ndarray) -> np.ndarray:
    """exp of each Magnus exponent of a stack (overwritten), each balanced first (``balancing``):
    exp(X) = D exp(D^-1 X D) D^-1, exact."""
    nu = (X.shape[-1] - 1) // 2
    d = np.ones((len(X), X.shape[-1]))
    d[:, nu : 2 * nu] = balancing(X)
    scale = d[:, None, :] / d[:, :, None]  # (D^-1 X D)_ij = X_ij d_j / d_i; powers of 2: exact
    X *= scale
    E = np.empty_like(X)
    for a in range(0, len(E), EXPM_CHUNK):
        E[a : a + EXPM_CHUNK] = expm_batch(X[a : a + EXPM_CHUNK])
    E /= scale
    return E


def propagate(E: np.ndarray, s0: np.ndarray) -> np.ndarray:
    """States s_0 .. s_N of s_{i+1} = E_i s_i, of one run or of each of several runs: E (N, n, n)
    and s0 (n,) -> (N + 1, n), or E (N, runs, n, n) and s0 (runs, n) -> (N + 1, runs, n).

    The recurrence is the lower block-bidiagonal system [I; -E_0, I; -E_1, I; ...] [s_0; s_1; ...]
    = [s0; 0; ...], and forward substitution on it is the recurrence itself: one banded triangular
    solve (BLAS dtbsv, lower bandwidth 2n - 1) runs it in compiled code, where a Python loop of
    one product per step would cost more than the arithmetic (2.6x faster than products of the
    steps in blocks with 5 x 5 steps, 1.9x with 9 x 9)."""
    N, n = E.shape[0], E.shape[-1]
    runs = s0.reshape(-1, n)
    E = E.reshape(N, len(runs), n, n)
    # LAPACK's lower band storage, column by column: column j = i n + c (component c of s_i) holds
    # A[j + k, j], k = 0 .. 2n - 1; -E_i[r, c] sits at k = n + r - c, so in the flat array at
    # j 2n + n + r - c = i 2n^2 + n + r + c (2n - 1): a strided view takes all of -E at once. The
    # entries between (the identity's own block) stay 0; the unit diagonal is not stored. Every run's
    # band is filled in one pass over E.
    size = (N + 1) * n * 2 * n
    bands = np.zeros((len(runs), size))
    np.negative(E, out=as_strided(bands[:, n:], shape=E.shape,
                                  strides=(8 * 2 * n * n, 8 * size, 8, 8 * (2 * n - 1))))
    states = np.empty((N + 1, len(runs), n))
    for m, s in enumerate(runs):
        x = np.zeros((N + 1) * n)
        x[:n] = s
        states[:, m] = dtbsv(2 * n - 1, bands[m].reshape((N + 1) * n, 2 * n).T, x, lower=1, diag=1,
                             overwrite_x=1).reshape(N + 1, n)
    return states.reshape((N + 1,) + s0.shape)


def output_windows(t_out, nodes, s0, propagators, run, chunk_points, compose=None, where=None):
    """The fast path's states at the output times t_out (a subset of the step nodes) of each run on
    one step grid (s0: (runs, n)), in windows of ``chunk_points`` outputs (one window for None):
    yields (progress 0..1, times, states there (times, runs, n)).

    ``propagators(lo, hi)`` gives the propagators (hi - lo, runs, n, n) of the distinct steps
    lo..hi-1 and ``run`` the distinct step of every step (``settled_runs``); ``compose(E, i0, i1)``
    adds what happens at the end of steps i0..i1-1 (the chain's switches); ``where(i)`` says more
    about node i in the message of a run that diverges."""
    at = np.searchsorted(nodes, t_out)
    bounds = [0, len(t_out) - 1] if chunk_points is None else \
        sorted(set(list(range(0, len(t_out) - 1, max(1, chunk_points))) + [len(t_out) - 1]))
    s = s0
    first = True
    for a, b in zip(bounds[:-1] or [0], bounds[1:] or [0]):
        i0, i1 = at[a], at[b]
        if i1 > i0:
            lo = run[i0]
            E = propagators(lo, run[i1 - 1] + 1)[run[i0:i1] - lo]
            states = propagate(E if compose is None else compose(E, i0, i1), s)
        else:
            states = s[None]
        if not np.isfinite(states).all():
            bad = i0 + int(np.argmax(~np.isfinite(states).reshape(len(states), -1).all(axis=1)))
            raise DivergenceError(f"non-finite state at t = {nodes[bad]:.6g} s{where(bad) if where else ''}")
        s = states[-1]
        rows = at[a + (0 if first else 1) : b + 1] - i0
        times = t_out[a + (0 if first else 1) : b + 1]
        first = False
        yield b / max(len(t_out) - 1, 1), times, states[rows]


def apply_switches(tb, E, stage, switch_after):
    """Compose the re-projection (Eqs. 21-25) into the propagator of each step that ends at a switch
    (E: (steps, runs, n, n))."""
    at = np.flatnonzero(switch_after)
    if len(at) == 0:
        return E
    nu = tb.nu
    P = np.where((switch_after[at] > 0)[:, None, None], tb.up[stage[at] - tb.first], tb.down[stage[at] - tb.first])
    S = np.zeros((len(at), 2 * nu + 1, 2 * nu + 1))
    S[:, :nu, :nu] = S[:, nu : 2 * nu, nu : 2 * nu] = P
    S[:, 2 * nu, 2 * nu] = 1.0
    E[at] = S[:, None] @ E[at]
    return E


def integrate_reference(tb, segments, inputs, zeta, s0, t_out, rtol=1e-10, atol=1e-13, method="DOP853"):
    """Reference path: DOP853 per stage. ``segments``: list of (t_start, t_end, n, switch_at_end).

    Returns states at t_out (after a switch at a coinciding time, as the fast path does: the next
    stage's segment starts there, from the re-projected state, and writes that output last).
    """
    from scipy.integrate import solve_ivp  # on first use, as in ``wispsim.motion``: only the reference path needs it

    nu = tb.nu
    out = np.full((len(t_out), 2 * nu + 1), np.nan)
    y = s0[: 2 * nu].copy()
    for (ta, tb_, n, switch) in segments:
        def rhs(t, x, n=int(n)):
            Kt, Dt, f = system_matrices(tb, n, *inputs(np.array([t]), n), zeta)
            return np.concatenate([x[nu:], f[0] - Kt[0] @ x[:nu] - Dt[0] @ x[nu:]])

        mask = (t_out >= ta) & (t_out <= tb_)
        if tb_ > ta:
            eval_t = np.union1d(t_out[mask], [tb_])
            sol = solve_ivp(rhs, (ta, tb_), y, method=method, rtol=rtol, atol=atol, t_eval=eval_t)
            if sol.status != 0 or not np.all(np.isfinite(sol.y)):
                raise DivergenceError(f"reference integration failed in stage n = {n} ({ta:.6g}..{tb_:.6g} s): {sol.message}")
            out[mask, : 2 * nu] = sol.y.T[np.searchsorted(eval_t, t_out[mask])]
            y = sol.y[:, -1]
        if switch:
            P = tb.up[n - tb.first] if switch > 0 else tb.down[n - tb.first]
            y = np.concatenate([P @ y[:nu], P @ y[nu:]])
    out[:, 2 * nu] = 1.0
    return out
