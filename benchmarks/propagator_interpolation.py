"""How far the beam's interpolated step propagators are from each step's own exponential.

    .venv/bin/python benchmarks/propagator_interpolation.py [--timescales 0.1 0.15 0.2]

For each case, every distinct step's Magnus-4 propagator is exponentiated on its own and compared
with what ``wispsim.propagators.SmoothPropagators`` gives it (the series of its piece, or its own
exponential on a short piece): the worst entry over that entry's largest size in the piece. Also
the exponentials the layout costs (nodes and checks of every piece, steps one by one). With
``--timescales`` the piece length (``PIECE_TIMESCALES``) is varied in one run.
"""

import argparse

import numpy as np

import wispsim
from wispsim import propagators as P
from wispsim.inputs import ScenarioInputs
from wispsim.integrate import exponentials
from wispsim.models import beam

CASES = [("fig1", {}), ("fig2", {}), ("fig5", {}), ("fig1", {"chain.modes": 8}),
         ("fig1", {"deployment.profile": "smooth", "deployment.duration_s": 300.0})]


def case(name, overrides, timescales):
    prep = beam.Prepared(ScenarioInputs(wispsim.preset(name).with_overrides({"model": "continuum", **overrides})))
    steps = prep.steps()
    starts, t0, h = steps.starts, steps.t0, steps.h
    exponents = beam.step_exponents([prep], steps)
    own = exponentials(exponents(np.arange(len(starts), dtype=float), np.zeros(len(starts), int)))
    rows = []
    for share in timescales:
        P.PIECE_TIMESCALES = share
        props = P.SmoothPropagators(exponents, t0, h, np.isin(t0, prep.breaks), prep.coefficient_timescale(t0))
        E = props(0, len(starts))[:, 0]
        worst = 0.0
        for a, b in zip(props.starts, props.ends):
            size = np.abs(own[a:b]).max(axis=0)
            size += 1e-12 * size.max()
            worst = max(worst, float((np.abs(E[a:b] - own[a:b]) / size).max()))
        rows.append((share, len(props.starts) * P.NODE_COST + len(props.direct), len(props.direct), worst))
    return len(starts), rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timescales", type=float, nargs="+", default=[P.PIECE_TIMESCALES])
    args = ap.parse_args()
    kept = P.PIECE_TIMESCALES
    print("| case | distinct steps | piece / timescale | exponentials | of them one by one | worst entry |")
    print("|---|---|---|---|---|---|")
    for name, overrides in CASES:
        distinct, rows = case(name, overrides, args.timescales)
        label = name + "".join(f", {k} = {v:g}" if isinstance(v, float) else f", {k} = {v}" for k, v in overrides.items())
        for share, count, direct, worst in rows:
            print(f"| {label} | {distinct} | {share:g} | {count} | {direct} | {worst:.1e} |")
    P.PIECE_TIMESCALES = kept


if __name__ == "__main__":
    main()
