"""A run's step grid and what follows from it alone, for the fast paths of both linear models
(docs/model.md, "Numerical integration"): the same for every spin of one deployment and output
grid, so runs share it (``wispsim.shared``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .integrate import settled_runs
from .propagators import smooth_pieces


@dataclass(frozen=True)
class StepGrid:
    """Arrays read-only. ``nodes``: the step nodes; ``starts``: the first step of each distinct
    step and ``run``: the distinct step of every step (``settled_runs``); ``t0``, ``h``: the
    distinct steps' start times and lengths; ``pieces``: their smooth pieces (``smooth_pieces``);
    ``stage``: the chain's stage of every step, and ``switch_after`` its switch at the step's end
    (+1, -1 or 0; None for the beam)."""
    nodes: np.ndarray
    starts: np.ndarray
    run: np.ndarray
    t0: np.ndarray
    h: np.ndarray
    pieces: np.ndarray
    stage: np.ndarray | None = None
    switch_after: np.ndarray | None = None


def step_grid(nodes: np.ndarray, steady_from: float, breaks: np.ndarray, timescale, stage=None,
              switch_after=None) -> StepGrid:
    """The grid of ``nodes``: the steps that start at ``steady_from`` or later (every input settled)
    with equal lengths are one distinct step; pieces are cut at the input ``breaks``, where the
    ``stage`` changes, and by ``timescale(t0)``, the coefficients' timescale at the distinct
    steps' start times."""
    h = np.diff(nodes)
    starts, run = settled_runs(h, int(np.searchsorted(nodes[:-1], steady_from)))
    t0 = nodes[:-1][starts]
    cut = np.isin(t0, breaks)
    if stage is not None:
        cut[1:] |= stage[starts][1:] != stage[starts][:-1]
    grid = StepGrid(nodes, starts, run, t0, h[starts], smooth_pieces(t0, h[starts], cut, timescale(t0)), stage,
                    switch_after)
    for array in (grid.nodes, grid.starts, grid.run, grid.t0, grid.h, grid.pieces, stage, switch_after):
        if array is not None:
            array.flags.writeable = False
    return grid
