"""Time integration of Eq. 26 between stage switches, with the re-projection (Eqs. 21-25) at switches.

State s = [q, q', 1] (the constant 1 carries the forcing f), s' = A(t) s with
    A = [[0, I, 0], [-(K + Omega^2), -(G + 2 zeta Omega), f], [0, 0, 0]].

Fast path (``magnus4``): fourth-order Magnus integrator with two Gauss points per step,
    s_{i+1} = expm(h/2 (A1 + A2) + sqrt(3)/12 h^2 [A2, A1]) s_i,
which propagates the modal oscillators exactly for frozen coefficients, so its step is set by how
fast omega(t), d(t) change (slow), not by the highest modal frequency. All step exponentials are
computed at once (batched scaling-and-squaring Taylor); the only serial part is the product.

Reference path (``reference``): scipy's DOP853 at rtol 1e-10 on each stage, same switches.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from .equations import system_matrices

FAST_MAX_STEP_S = 1.0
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


def distinct_runs(*columns) -> tuple[np.ndarray, np.ndarray]:
    """Rows where any column changes from the row before: (first row of each run, run index of every row).

    Identical consecutive rows (a held length under constant spin) give identical coefficients, so
    they are computed once and gathered.
    """
    key = np.column_stack([np.reshape(c, (len(c), -1)) for c in columns])
    new = np.ones(len(key), bool)
    new[1:] = np.any(key[1:] != key[:-1], axis=1)
    return np.flatnonzero(new), np.cumsum(new) - 1


_TAYLOR = 1.0 / np.cumprod(np.concatenate([[1.0], np.arange(1.0, 17.0)]))  # 1/k!, k = 0..16


def expm_batch(X: np.ndarray) -> np.ndarray:
    """exp of each matrix in a stack: scaling and squaring with a degree-16 Taylor polynomial.

    Each matrix is scaled by its own 2^s so that ||X / 2^s||_1 <= 1 (truncation error below
    1/17! ~ 3e-15, relative); the polynomial is evaluated Paterson-Stockmeyer style in powers of
    Y^4 (7 products instead of 16); matrices sharing s are processed together.
    """
    norms = np.abs(X).sum(axis=1).max(axis=1)
    s = np.where(norms > 1.0, np.ceil(np.log2(np.maximum(norms, 1.0))), 0).astype(int)
    out = np.empty_like(X)
    c = _TAYLOR
    for si in np.unique(s):
        idx = np.nonzero(s == si)[0]
        Y = X[idx] / 2.0**si
        Y2 = Y @ Y
        Y3 = Y2 @ Y
        Y4 = Y2 @ Y2

        diag = np.arange(X.shape[-1])

        def block(j):
            B = c[4 * j + 1] * Y
            B += c[4 * j + 2] * Y2
            B += c[4 * j + 3] * Y3
            B[:, diag, diag] += c[4 * j]
            return B

        E = block(3)
        E += c[16] * Y4
        for j in (2, 1, 0):
            E = np.matmul(Y4, E)
            E += block(j)
        for _ in range(si):
            E = E @ E
        out[idx] = E
    return out


def step_nodes(t_out: np.ndarray, breaks: np.ndarray, max_step: float) -> np.ndarray:
    """Sorted step nodes: output times, breakpoints, and subdivisions so no step exceeds max_step."""
    nodes = np.unique(np.concatenate([t_out, breaks[(breaks > t_out[0]) & (breaks < t_out[-1])]]))
    gaps = np.diff(nodes)
    pieces = np.maximum(1, np.ceil(gaps / max_step - 1e-9).astype(int))
    if pieces.max() == 1:
        return nodes
    frac = [np.arange(p) / p for p in range(1, pieces.max() + 1)]
    extra = [nodes[i] + gaps[i] * frac[p - 1][1:] for i, p in enumerate(pieces) if p > 1]
    return np.unique(np.concatenate([nodes, *extra]))


def step_exponentials(A1, A2, h, chunk=1024):
    """Magnus-4 step propagators expm(h/2 (A1 + A2) + sqrt(3)/12 h^2 [A2, A1]) for a stack of steps.

    Runs of identical exponents (a held length under constant spin) are exponentiated once; the rest
    is worked in chunks that stay in cache (large stacks of small matrices are memory-bound).
    State s = [q, q', 1]: each exponent X is balanced first, exp(X) = D exp(D^-1 X D) D^-1 with
    D = diag(I, c I, 1) and c a power of 2 near sqrt(|X_q'q| / |X_qq'|) (~ the modal frequency), so
    the scaling is exact and ||X|| drops from ~Omega^2 h to ~Omega h: about half the squarings.
    """
    hh = h[:, None, None]
    X = 0.5 * hh * (A1 + A2) + (math.sqrt(3) / 12) * hh**2 * (A2 @ A1 - A1 @ A2)
    new_run = np.ones(len(h), bool)
    new_run[1:] = np.any(X[1:] != X[:-1], axis=(1, 2))
    starts = np.nonzero(new_run)[0]
    distinct = X[starts]
    nu = (X.shape[-1] - 1) // 2
    q, v, one = slice(0, nu), slice(nu, 2 * nu), 2 * nu
    upper = np.abs(distinct[:, q, v]).sum(axis=(1, 2))
    lower = np.abs(distinct[:, v, q]).sum(axis=(1, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.round(0.5 * np.log2(lower / upper))
    c = np.where(np.isfinite(e), 2.0 ** np.clip(np.nan_to_num(e), -500, 500), 1.0)[:, None, None]
    distinct[:, q, v] *= c
    distinct[:, v, q] /= c
    distinct[:, v, one] /= c[:, :, 0]
    E = np.empty_like(distinct)
    for a in range(0, len(starts), chunk):
        E[a : a + chunk] = expm_batch(distinct[a : a + chunk])
    E[:, q, v] /= c
    E[:, v, q] *= c
    E[:, v, one] *= c[:, :, 0]
    return E[np.cumsum(new_run) - 1]


def apply_switches(tb, E, stage, switch_after):
    """Compose the re-projection (Eqs. 21-25) into the propagator of each step that ends at a switch."""
    nu = tb.nu
    for i in np.nonzero(switch_after)[0]:
        P = tb.up[stage[i] - 1] if switch_after[i] > 0 else tb.down[stage[i] - 1]
        S = np.eye(2 * nu + 1)
        S[:nu, :nu] = P
        S[nu : 2 * nu, nu : 2 * nu] = P
        E[i] = S @ E[i]
    return E


def integrate_magnus(tb, stage, inputs, zeta, s0, nodes, switch_after):
    """Fast path. ``stage``: n of each step; ``switch_after[i]``: 0, +1 or -1 switch at node i+1.

    Returns the states at every node (len(nodes), 2 nu + 1), states at switch nodes taken after the switch.
    """
    h = np.diff(nodes)
    in1, in2 = inputs(nodes[:-1] + GAUSS[0] * h, stage), inputs(nodes[:-1] + GAUSS[1] * h, stage)
    starts, run = distinct_runs(stage, h, *in1, *in2)
    A1 = augmented_matrices(tb, stage[starts], [a[starts] for a in in1], zeta)
    A2 = augmented_matrices(tb, stage[starts], [a[starts] for a in in2], zeta)
    E = apply_switches(tb, step_exponentials(A1, A2, h[starts])[run], stage, switch_after)
    s = s0
    trajectory = [s0]
    for Ei in list(E):
        s = Ei.dot(s)
        trajectory.append(s)
    states = np.array(trajectory)
    if not np.all(np.isfinite(states)):
        bad = int(np.argmax(~np.all(np.isfinite(states), axis=1)))
        raise DivergenceError(f"non-finite state at t = {nodes[bad]:.6g} s (stage n = {stage[max(bad - 1, 0)]})")
    return states


def integrate_reference(tb, segments, inputs, zeta, s0, t_out, rtol=1e-10, atol=1e-13, method="DOP853"):
    """Reference path: DOP853 per stage. ``segments``: list of (t_start, t_end, n, switch_at_end).

    Returns states at t_out (after a switch at a coinciding time, as the fast path does).
    """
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
            P = tb.up[n - 1] if switch > 0 else tb.down[n - 1]
            y = np.concatenate([P @ y[:nu], P @ y[nu:]])
            at_end = np.isclose(t_out, tb_, rtol=0, atol=1e-12)
            out[at_end, : 2 * nu] = y
    out[:, 2 * nu] = 1.0
    return out
