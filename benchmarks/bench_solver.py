"""Solver speed and accuracy (issue 3). Run: .venv/bin/python benchmarks/bench_solver.py [--quick]

Prints, in one run: the fast path's time, the reference path's time, their ratio and the max
deviation; the same for a naive implementation (scipy solve_ivp, default RK45 tolerances, stage by
stage); the first call in a fresh process; the fine models (L = 1 m, 0.5 m) and their table builds.
Wall-clock figures depend on the machine; the ratios are the portable numbers.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import wispsim
from wispsim.modal import build_tables
from wispsim.simulate import Prepared, _reference


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def deviation(a, b):
    worst = 0.0
    for name in ("tip_x", "tip_y", "root_moment"):
        x, y = getattr(a, name), getattr(b, name)
        peak = np.abs(y).max()
        if peak > 0:
            worst = max(worst, np.abs(x - y).max() / peak)
    return worst


def fresh_process_first_call(scenario_name: str, cache_dir: str) -> float:
    code = ("import time, wispsim; s = wispsim.preset(%r); t = time.perf_counter(); wispsim.simulate(s); "
            "print(time.perf_counter() - t)" % scenario_name)
    env = dict(os.environ, WISPSIM_CACHE=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the slow reference/naive runs of the fine model")
    ap.add_argument("--json", help="write the figures as JSON here")
    args = ap.parse_args()
    report = {}
    fig1 = wispsim.preset("fig1")
    wispsim.simulate(fig1)
    t_fast, fast = best_of(lambda: wispsim.simulate(fig1), 15)
    t_ref, ref = best_of(lambda: wispsim.simulate(fig1, method="reference"), 1)
    t_naive, naive = best_of(lambda: _reference(Prepared(fig1), rtol=1e-3, atol=1e-6, method="RK45"), 1)
    report["fig1"] = {"fast_ms": t_fast * 1e3, "reference_s": t_ref, "naive_s": t_naive,
                      "reference_over_fast": t_ref / t_fast, "naive_over_fast": t_naive / t_fast,
                      "fast_max_deviation": deviation(fast, ref), "naive_max_deviation": deviation(naive, ref)}
    with tempfile.TemporaryDirectory() as empty:
        report["fig1"]["fresh_process_first_call_s"] = fresh_process_first_call("fig1", empty)
        report["fig1"]["fresh_process_disk_cached_s"] = fresh_process_first_call("fig1", empty)

    for L in (1.0, 0.5):
        fine = fig1.with_overrides({"chain.link_length_m": L})
        wispsim.simulate(fine)
        t_fine, fine_fast = best_of(lambda: wispsim.simulate(fine), 3)
        n_star = Prepared(fine).plan.n_max
        entry = {"n_star": n_star, "fast_ms": t_fine * 1e3}
        if L == 1.0 and not args.quick:
            t_fref, fine_ref = best_of(lambda: wispsim.simulate(fine, method="reference"), 1)
            entry.update(reference_s=t_fref, reference_over_fast=t_fref / t_fine,
                         fast_max_deviation=deviation(fine_fast, fine_ref))
        report[f"fig1_L{L:g}"] = entry
    ei, ej = fig1.bending_stiffness
    t_tab, _ = best_of(lambda: build_tables(0.3644, ei, ej, 0.5, 8, 299), 3)
    report["tables_n299_nu8_s"] = t_tab

    f = report["fig1"]
    print("Fig. 1 (extrusion 15->150 m, 1387 s + 600 s hold, L = 5 m, nu = 4, 1 s output)")
    print(f"  fast path (tables built)      {f['fast_ms']:8.1f} ms   max deviation from reference {f['fast_max_deviation']:.1e}")
    print(f"  reference (DOP853 rtol 1e-10) {f['reference_s']:8.2f} s    ratio reference/fast {f['reference_over_fast']:7.0f}")
    print(f"  naive (RK45 default tol)      {f['naive_s']:8.2f} s    ratio naive/fast {f['naive_over_fast']:7.0f}   "
          f"max deviation {f['naive_max_deviation']:.1e}")
    print(f"  fresh process, first call     {f['fresh_process_first_call_s']:8.3f} s (tables built)   "
          f"{f['fresh_process_disk_cached_s']:.3f} s (tables from disk cache)")
    for key in ("fig1_L1", "fig1_L0.5"):
        e = report[key]
        extra = (f"   reference {e['reference_s']:.1f} s (x{e['reference_over_fast']:.0f}), max deviation "
                 f"{e['fast_max_deviation']:.1e}") if "reference_s" in e else ""
        print(f"  {key:<12} n* = {e['n_star']:3d}     fast {e['fast_ms']:8.1f} ms{extra}")
    print(f"  modal tables n* = 299, nu = 8  {report['tables_n299_nu8_s']:.3f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()
