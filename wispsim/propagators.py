"""Step propagators interpolated along smooth pieces of a run (the continuous beam's fast path;
docs/model.md, "The continuous beam", Integration).

Along a piece of equal steps whose coefficients are one smooth function of time, the Magnus-4 step
propagator E(t) = exp(X(t)) is itself a smooth function of the step's time. It is computed exactly
at PIECE_NODES Chebyshev-Lobatto steps of the piece, and at two check steps mid-way in the widest
gaps between them; at every other step it is the Chebyshev series through the nodes. A piece whose
check is off by more than PIECE_TOLERANCE (per entry, of that entry's size over the piece) is
halved and tried again; pieces shorter than MIN_PIECE_STEPS are computed step by step. The layout
(pieces, nodes, checks) depends on the whole run only, so a run computed in windows (streamed)
gets the same propagators as in one go.
"""

from __future__ import annotations

import numpy as np

from .integrate import exponentials

PIECE_NODES = 12
MIN_PIECE_STEPS = 3 * PIECE_NODES
MAX_PIECE_STEPS = 256
# A piece lasts at most this share of its coefficients' timescale. For terms in 1 / l (the beam's
# Omega ~ 1 / l^2) the timescale is l / |l_dot|, the distance to the singularity at l = 0: on Fig. 1
# pieces of 0.1 of it have a last series term below 1e-12 of each entry's size and interpolate to
# 5e-13 (0.2: up to 2e-10 at the short lengths, where the checks then halve pieces).
PIECE_TIMESCALES = 0.1
PIECE_TOLERANCE = 1e-11
_LOBATTO = (1 - np.cos(np.pi * np.arange(PIECE_NODES) / (PIECE_NODES - 1))) / 2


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
    for k in range(2, PIECE_NODES):
        np.multiply(u, T[k - 1], out=T[k])
        T[k] *= 2
        T[k] -= T[k - 2]
    return T


class SmoothPropagators:
    """The propagators of steps 0..N-1 (start times t0, lengths h, the coefficients' timescale in
    s, per step), where ``exponents(idx)`` gives the Magnus exponents of the steps idx. Building it
    computes and checks every piece's nodes; calling it gives the propagators of a range of steps."""

    def __init__(self, exponents, t0: np.ndarray, h: np.ndarray, cut: np.ndarray, timescale: np.ndarray):
        self.exponents = exponents
        N = len(h)
        starts = smooth_pieces(t0, h, cut, timescale)
        a, b = starts, np.append(starts[1:], N)[: len(starts)]
        exact, kept = [], []
        while len(a):
            short = b - a < MIN_PIECE_STEPS
            exact += list(zip(a[short], b[short]))
            a, b = a[~short], b[~short]
            if not len(a):
                break
            m = (b - a)[:, None]
            nodes = a[:, None] + np.rint((m - 1) * _LOBATTO).astype(int)
            gaps = np.diff(nodes, axis=1)
            widest = np.argsort(gaps, axis=1)[:, -2:]
            checks = np.take_along_axis(nodes, widest, 1) + np.take_along_axis(gaps, widest, 1) // 2
            idx = np.unique(np.concatenate([nodes.ravel(), checks.ravel()]))
            E = exponentials(exponents(idx))
            at_nodes, at_checks = E[np.searchsorted(idx, nodes)], E[np.searchsorted(idx, checks)]
            P, D = len(a), E[0].size
            u = lambda j: 2.0 * (j - a[:, None]) / (m - 1) - 1  # noqa: E731
            coef = np.linalg.solve(chebyshev(u(nodes)), at_nodes.reshape(P, PIECE_NODES, D))
            size = np.abs(at_nodes.reshape(P, PIECE_NODES, D)).max(axis=1)
            size += 1e-12 * size.max(axis=1, keepdims=True)
            off = np.abs(chebyshev(u(checks)) @ coef - at_checks.reshape(P, 2, D))
            ok = np.all(off <= PIECE_TOLERANCE * size[:, None, :], axis=(1, 2))
            kept += [(a[p], b[p], nodes[p], at_nodes[p], coef[p]) for p in np.flatnonzero(ok)]
            mid = (a[~ok] + b[~ok]) // 2
            a, b = np.concatenate([a[~ok], mid]), np.concatenate([mid, b[~ok]])
        self.exact = exact
        self.starts = np.array([k[0] for k in kept], int)
        self.ends = np.array([k[1] for k in kept], int)
        if kept:
            self.nodes, self.at_nodes, self.coef = (np.stack([k[i] for k in kept]) for i in (2, 3, 4))

    def __call__(self, lo: int, hi: int) -> np.ndarray:
        """The propagators of steps lo..hi-1: exponentiated on the step-by-step pieces, from the series
        elsewhere, the exact ones at the nodes."""
        steps = [np.arange(max(a, lo), min(b, hi)) for a, b in self.exact if a < hi and b > lo]
        direct = np.concatenate(steps) if steps else np.zeros(0, int)
        out = None
        if len(direct):
            E = exponentials(self.exponents(direct))
            out = np.empty((hi - lo,) + E.shape[1:])
            out[direct - lo] = E
        p = np.flatnonzero((self.starts < hi) & (self.ends > lo))
        if len(p):
            if out is None:
                out = np.empty((hi - lo,) + self.at_nodes.shape[2:])
            a, b = self.starts[p], self.ends[p]
            first, last = np.maximum(a, lo), np.minimum(b, hi)
            edges = np.concatenate([[0], np.cumsum(last - first)])
            j = np.arange(edges[-1]) + np.repeat(first - edges[:-1], last - first)
            piece = np.repeat(np.arange(len(p)), last - first)
            T = chebyshev_rows(np.minimum(2.0 * (j - a[piece]) / (b - a - 1)[piece] - 1, 1.0))
            flat = out.reshape(hi - lo, -1)
            for i, k in enumerate(p):
                flat[first[i] - lo : last[i] - lo] = T[:, edges[i] : edges[i + 1]].T @ self.coef[k]
            nodes = self.nodes[p]
            inside = (nodes >= lo) & (nodes < hi)
            out[nodes[inside] - lo] = self.at_nodes[p][inside]
        return out
