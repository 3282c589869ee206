"""Step propagators interpolated along smooth pieces of a run (the fast paths of both linear
models; docs/model.md, "The continuous beam", Integration).

Along a piece of equal steps whose coefficients are one smooth function of time, the Magnus-4 step
propagator E(t) = exp(X(t)) is itself a smooth function of the step's start time. It is computed
exactly at PIECE_NODES Chebyshev-Lobatto points of the piece (steps that start there: in general
between two of the run's steps) and at two check points mid-way in the widest gaps between them; at
every step of the piece it is the Chebyshev series through the nodes. A piece whose check is off by
more than PIECE_TOLERANCE (per entry, of that entry's size over the piece) is halved and tried
again; pieces shorter than MIN_PIECE_STEPS are computed step by step. The layout (pieces, nodes,
checks) depends on the whole run only, so a run computed in windows (streamed) gets the same
propagators as in one go.
"""

from __future__ import annotations

import numpy as np

from .integrate import exponentials, small_matmul

PIECE_NODES = 12
NODE_COST = PIECE_NODES + 2  # exponentials per piece: its nodes and two checks
MIN_PIECE_STEPS = 2 * NODE_COST
MAX_PIECE_STEPS = 256
# A piece lasts at most this share of its coefficients' timescale. For terms in 1 / l (the beam's
# Omega ~ 1 / l^2) the timescale is l / |l_dot|, the distance to the singularity at l = 0. Every
# step's interpolated propagator against its own exponential, worst entry over its size in the
# piece (benchmarks/propagator_interpolation.py: Figs. 1, 2, 5, 8 modes, a 300 s smooth
# extrusion): 0.15 of it, 5e-12 (1.5e-11 on Fig. 2, as with 0.1); 0.1 costs a third more
# exponentials on Fig. 1 and puts a fast deployment's first pieces under MIN_PIECE_STEPS (370 of
# its steps exponentiated one by one, 86 with 0.15); 0.2 has pieces the checks halve.
PIECE_TIMESCALES = 0.15
PIECE_TOLERANCE = 1e-11


def smooth_pieces(t0: np.ndarray, h: np.ndarray, cut: np.ndarray, timescale: np.ndarray) -> np.ndarray:
    """Start index of each piece of consecutive steps of equal length whose coefficients are one
    smooth function of time: a new piece where the step length changes, where a step does not start
    where the last ended (a run of identical steps left out), where ``cut`` says so (an input
    breakpoint), every PIECE_TIMESCALES of the coefficients' ``timescale`` (s, per step), and after
    MAX_PIECE_STEPS steps."""
    new = np.ones(len(h), bool)
    new[1:] = cut[1:] | (np.abs(np.diff(h)) > 1e-9 * h[1:]) | (np.abs(t0[1:] - t0[:-1] - h[:-1]) > 1e-9 * h[1:])
    elapsed = np.cumsum(h / timescale)
    run = np.cumsum(new) - 1
    band = np.floor((elapsed - elapsed[new][run]) / PIECE_TIMESCALES)
    new[1:] |= band[1:] != band[:-1]
    first = np.flatnonzero(new)
    position = np.arange(len(h)) - first[np.cumsum(new) - 1]
    return np.flatnonzero(new | (position % MAX_PIECE_STEPS == 0))


def chebyshev(u: np.ndarray) -> np.ndarray:
    """T_0..T_{PIECE_NODES-1} at u in [-1, 1] by their recurrence, shape u.shape + (PIECE_NODES,)."""
    return np.moveaxis(chebyshev_rows(u), 0, -1)


def chebyshev_rows(u: np.ndarray) -> np.ndarray:
    """The same, polynomial first: shape (PIECE_NODES,) + u.shape (each row contiguous)."""
    T = np.empty((PIECE_NODES,) + u.shape)
    T[0] = 1.0
    T[1] = u
    twice = 2 * u
    for k in range(2, PIECE_NODES):
        np.multiply(twice, T[k - 1], out=T[k])
        T[k] -= T[k - 2]
    return T


# The nodes u_k = -cos(pi k / (PIECE_NODES - 1)) of every piece, mapped onto its steps' start times;
# the two checks mid-way in the widest gaps (the middle ones). Series coefficients and the series
# at the checks are fixed linear maps of the values at the nodes.
NODES_U = -np.cos(np.pi * np.arange(PIECE_NODES) / (PIECE_NODES - 1))
_WIDEST = np.argsort(np.diff(NODES_U), kind="stable")[-2:]
CHECKS_U = (NODES_U[_WIDEST] + NODES_U[_WIDEST + 1]) / 2
COEFFICIENTS_FROM_NODES = np.linalg.inv(chebyshev(NODES_U))
CHECKS_FROM_NODES = chebyshev(CHECKS_U) @ COEFFICIENTS_FROM_NODES


def _ranges(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The integers a_i .. b_i - 1 of every range, concatenated."""
    n = b - a
    return np.repeat(a - np.cumsum(n) + n, n) + np.arange(n.sum())


class SmoothPropagators:
    """The propagators of steps 0..N-1 (start times t0, lengths h, the coefficients' timescale in
    s, per step; or the ``pieces`` from ``smooth_pieces`` of those, when known) of each of
    ``members`` runs on that one step grid (scenarios that differ only in the spin, computed
    together), where ``exponents(position, member)`` gives the Magnus exponents of steps at
    (fractional) step positions of the runs ``member``: j + f is the step of length h_j that starts
    f h_j after step j. Building it computes and checks every piece's nodes and exponentiates the
    steps of the short pieces, every run's in one call (its fixed cost is that of ~60 matrices); a
    piece whose check fails is halved for that run alone, so each run gets the propagators it would
    get alone. Calling it gives the propagators of a range of steps, (steps, members, n, n)."""

    def __init__(self, exponents, t0: np.ndarray, h: np.ndarray, cut: np.ndarray | None = None,
                 timescale: np.ndarray | None = None, pieces: np.ndarray | None = None, members: int = 1):
        N = len(h)
        self.members, self.steps = members, N
        starts = smooth_pieces(t0, h, cut, timescale) if pieces is None else pieces
        ends = np.append(starts[1:], N)[: len(starts)]
        m = np.repeat(np.arange(members), len(starts))
        a, b = np.concatenate([starts] * members), np.concatenate([ends] * members)
        direct, direct_E, kept_m, kept_a, kept_b, kept_coef = [], [], [], [], [], []
        self.shape = None  # of one propagator
        while len(a):
            short = b - a < MIN_PIECE_STEPS
            steps = _ranges(a[short], b[short])
            step_members = np.repeat(m[short], (b - a)[short])
            m, a, b = m[~short], a[~short], b[~short]
            span = (b - a - 1)[:, None] / 2.0
            u = np.concatenate([NODES_U, CHECKS_U])
            E = exponentials(exponents(np.concatenate([steps.astype(float), (a[:, None] + span * (u + 1)).ravel()]),
                                       np.concatenate([step_members, np.repeat(m, NODE_COST)])))
            self.shape = E.shape[1:]
            direct.append(step_members * N + steps)
            direct_E.append(E[: len(steps)])
            if not len(a):
                break
            E = E[len(steps) :].reshape(len(a), NODE_COST, -1)
            at_nodes, at_checks = E[:, :PIECE_NODES], E[:, PIECE_NODES:]
            size = np.abs(at_nodes).max(axis=1)
            size += 1e-12 * size.max(axis=1, keepdims=True)
            off = np.abs(CHECKS_FROM_NODES @ at_nodes - at_checks)
            ok = np.all(off <= PIECE_TOLERANCE * size[:, None, :], axis=(1, 2))
            kept_m.append(m[ok])
            kept_a.append(a[ok])
            kept_b.append(b[ok])
            kept_coef.append(COEFFICIENTS_FROM_NODES @ at_nodes[ok])
            mid = (a[~ok] + b[~ok]) // 2
            m, a, b = np.concatenate([m[~ok], m[~ok]]), np.concatenate([a[~ok], mid]), np.concatenate([mid, b[~ok]])
        flat = np.concatenate(direct or [np.zeros(0, int)])
        order = np.argsort(flat, kind="stable")
        self.direct = flat[order]  # member * N + step of the steps exponentiated one by one
        self.direct_E = np.concatenate(direct_E)[order] if direct_E else np.zeros((0,) + (self.shape or (0, 0)))
        self._group_pieces(*(np.concatenate(v or [np.zeros(0, int)]) for v in (kept_m, kept_a, kept_b)),
                           np.concatenate(kept_coef) if kept_coef else np.zeros((0, PIECE_NODES, 0)))

    def _group_pieces(self, m, a, b, coef):
        """The kept pieces by their steps (a, b), each group with its runs and their series
        coefficients side by side (PIECE_NODES, runs x n x n): one product evaluates a group."""
        if self.members == 1:  # each piece its own group
            first = np.arange(len(a))
            self.starts, self.ends, self.coef, self.piece_members = a, b, coef, (m, first, first + 1)
            return
        group = a * (self.steps + 1) + b
        order = np.argsort(group * self.members + m)
        m, a, b, coef, group = m[order], a[order], b[order], coef[order], group[order]
        new = np.ones(len(a), bool)
        new[1:] = group[1:] != group[:-1]
        first = np.flatnonzero(new)
        last = np.append(first[1:], len(a))
        self.starts, self.ends = a[first], b[first]
        self.piece_members = m, first, last
        sizes = last - first
        if len(a) and np.all(sizes == sizes[0]):  # the usual case: every run kept every piece
            self.coef = coef.reshape(len(first), sizes[0], PIECE_NODES, -1).swapaxes(1, 2).reshape(len(first), PIECE_NODES, -1)
        else:
            self.coef = [coef[i:j].swapaxes(0, 1).reshape(PIECE_NODES, -1) for i, j in zip(first, last)]

    def __call__(self, lo: int, hi: int) -> np.ndarray:
        """The propagators of steps lo..hi-1 of every run, (hi - lo, members, n, n): the
        exponentiated ones on the step-by-step pieces, from the series elsewhere."""
        S, k = self.members, hi - lo
        out = np.empty((k, S) + (self.shape or (0, 0)))
        member, step = np.divmod(self.direct, self.steps)
        inside = (step >= lo) & (step < hi)
        out.reshape((k * S,) + out.shape[2:])[((step - lo) * S + member)[inside]] = self.direct_E[inside]
        p = np.flatnonzero((self.starts < hi) & (self.ends > lo))
        if len(p):
            a, b = self.starts[p], self.ends[p]
            first, last = np.maximum(a, lo), np.minimum(b, hi)
            edges = np.concatenate([[0], np.cumsum(last - first)])
            j = np.arange(edges[-1]) + np.repeat(first - edges[:-1], last - first)
            piece = np.repeat(np.arange(len(p)), last - first)
            T = chebyshev_rows(np.minimum(2.0 * (j - a[piece]) / (b - a - 1)[piece] - 1, 1.0))
            every, each = out.reshape(k, -1), out.reshape(k, S, -1)
            members, group_first, group_last = self.piece_members
            for i, g in enumerate(p):
                basis = T[:, edges[i] : edges[i + 1]].T
                if group_last[g] - group_first[g] == S:  # every run: written in place
                    small_matmul(basis, self.coef[g], out=every[first[i] - lo : last[i] - lo])
                else:
                    each[first[i] - lo : last[i] - lo, members[group_first[g] : group_last[g]]] = \
                        small_matmul(basis, self.coef[g]).reshape(len(basis), -1, each.shape[2])
        return out
