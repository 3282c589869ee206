"""A commit's solver against the working tree's, alternating in one process (a shared machine's
speed drifts by tens of percent from minute to minute; the ratio of the two in one run does not).

    .venv/bin/python benchmarks/ab_commits.py d0cb0ff fig1 fig5 fig1:chain fig1@0.25:chain
    .venv/bin/python benchmarks/ab_commits.py d0cb0ff --sweep 64

A case is a preset, ``:chain`` for the paper's chain (else the continuous beam), ``@L`` for the
chain's link length. Each case: both versions run alternately, CPU time, best of --repeats; the
largest deviation of the tip and moment between them is printed beside the ratio. ``--sweep N``:
the Fig. 1 sweep of bench_sweep.py (N rows, both models), best of 3, scenarios per CPU-second.
The commit's ``wispsim`` is unpacked (``git archive``) into a temporary folder as package
``wispsim_base``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def unpack(rev: str, into: Path) -> None:
    archive = subprocess.run(["git", "archive", rev, "wispsim"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    (into / "wispsim").rename(into / "wispsim_base")
    sys.path.insert(0, str(into))


def runner(pkg: str, name: str):
    top = importlib.import_module(pkg)
    inputs = importlib.import_module(f"{pkg}.inputs").ScenarioInputs
    preset, _, model = name.partition(":")
    preset, _, link = preset.partition("@")
    overrides = {} if model == "chain" else {"model": "continuum"}
    if link:
        overrides["chain.link_length_m"] = float(link)
    module = importlib.import_module(f"{pkg}.models.{'chain' if model == 'chain' else 'beam'}")
    scenario = top.preset(preset).with_overrides(overrides)

    def run():
        result = module.simulate(inputs(scenario))
        result.summary
        return result
    return run


def deviation(a, b) -> float:
    scale = max(np.abs(b.tip_x).max(), np.abs(b.tip_y).max())
    return max(np.abs(a.tip_x - b.tip_x).max() / scale, np.abs(a.tip_y - b.tip_y).max() / scale,
               np.abs(a.root_moment - b.root_moment).max() / np.abs(b.root_moment).max())


def alternate(fns: dict, repeats: int) -> dict:
    best = {k: np.inf for k in fns}
    for _ in range(repeats):
        for key, fn in fns.items():
            start = time.process_time()
            fn()
            best[key] = min(best[key], time.process_time() - start)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the commit to compare with (e.g. d0cb0ff)")
    ap.add_argument("cases", nargs="*", default=["fig1", "fig1:chain"])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--sweep", type=int, help="also the Fig. 1 sweep of this many rows, both models")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        unpack(args.rev, Path(tmp))
        print(f"load average {os.getloadavg()[0]:.1f}; CPU ms, best of {args.repeats}, alternating")
        for case in args.cases:
            new, old = runner("wispsim", case), runner("wispsim_base", case)
            dev = deviation(new(), old())
            best = alternate({"new": new, "old": old}, args.repeats)
            print(f"  {case:<18} {args.rev} {1e3 * best['old']:7.2f}   working tree {1e3 * best['new']:7.2f}   "
                  f"ratio {best['new'] / best['old']:.3f}   deviation {dev:.1e}")
        if args.sweep:
            sys.path.insert(0, str(ROOT / "benchmarks"))
            from bench_sweep import grid_spec
            for model in ("continuum", "linear"):
                spec = grid_spec(args.sweep, model)
                sweeps = {"new": importlib.import_module("wispsim.sweep"),
                          "old": importlib.import_module("wispsim_base.sweep")}
                best = alternate({k: (lambda m=m: m.sweep(spec)) for k, m in sweeps.items()}, 3)
                print(f"  sweep of {args.sweep} ({model}): {args.rev} {args.sweep / best['old']:.0f}/CPU-s   "
                      f"working tree {args.sweep / best['new']:.0f}/CPU-s   ratio {best['new'] / best['old']:.3f}")


if __name__ == "__main__":
    main()
