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
from wispsim.inputs import ScenarioInputs
from wispsim.models.chain import Prepared, reference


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
    ap.add_argument("--write-docs", action="store_true", help="regenerate docs/performance.md from this run")
    args = ap.parse_args()
    report = {}
    fig1 = wispsim.preset("fig1")
    wispsim.simulate(fig1)
    t_fast, fast = best_of(lambda: wispsim.simulate(fig1), 15)
    t_ref, ref = best_of(lambda: wispsim.simulate(fig1, method="reference"), 1)
    t_naive, naive = best_of(lambda: reference(Prepared(ScenarioInputs(fig1)), rtol=1e-3, atol=1e-6, method="RK45"), 1)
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
        n_star = Prepared(ScenarioInputs(fine)).plan.n_max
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
    if args.write_docs:
        write_docs(report)


def write_docs(report):
    import platform
    from pathlib import Path

    f = report["fig1"]
    rows = [
        ("Fig. 1 fast path, tables built (target <= 20 ms)", f"{f['fast_ms']:.1f} ms"),
        ("Fig. 1 first call in a fresh process, tables built (target <= 0.5 s)", f"{f['fresh_process_first_call_s']:.3f} s"),
        ("Fig. 1 first call in a fresh process, tables from the disk cache", f"{f['fresh_process_disk_cached_s']:.3f} s"),
        ("Fig. 1 reference path (DOP853, rtol 1e-10)", f"{f['reference_s']:.2f} s (x{f['reference_over_fast']:.0f} the fast path)"),
        ("Fig. 1 naive path (RK45, default tolerances)", f"{f['naive_s']:.2f} s (x{f['naive_over_fast']:.0f}), "
         f"max deviation {f['naive_max_deviation']:.1e} of peak"),
        ("Fig. 1 fast path max deviation from reference", f"{f['fast_max_deviation']:.1e} of peak (bar: 1e-4)"),
    ]
    for key, label in (("fig1_L1", "L = 1 m"), ("fig1_L0.5", "L = 0.5 m")):
        e = report[key]
        text = f"{e['fast_ms']:.1f} ms"
        if "reference_s" in e:
            text += f"; reference {e['reference_s']:.1f} s; max deviation {e['fast_max_deviation']:.1e}"
        rows.append((f"Fig. 1 with {label} (n* = {e['n_star']}), tables built (target for L = 1 m: <= 100 ms)", text))
    rows.append(("Modal tables n* = 299, nu = 8 (target <= 1 s)", f"{report['tables_n299_nu8_s']:.3f} s"))
    lines = ["# Performance", "",
             f"Generated by `python benchmarks/bench_solver.py --write-docs` on {platform.machine()}, "
             f"Python {platform.python_version()}, one process (the machine has {os.cpu_count()} cores).",
             f"Load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (other jobs running "
             "make every wall-clock figure slower; the ratios are the portable figures). Times are best-of-N.", "",
             "| measurement | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    lines += ["", "How: Eq. 26 is linear between switches; the fast path takes fourth-order Magnus steps "
              "(exact for frozen coefficients; the step, at most 1 s, follows the inputs' timescale and "
              "at most 40 rad of phase of the fastest kept mode), computes "
              "all step exponentials in one vectorised scaling-and-squaring call and reuses them over a held "
              "length; modal tables (banded eigensolver, nu/2 modes per n) are cached in memory and on disk.",
              "", "The dashboard's end-to-end figures (slider move to redrawn page, in a browser) are in "
              "[dashboard-latency.md](dashboard-latency.md), from `benchmarks/bench_dashboard.py`."]
    Path(__file__).resolve().parent.parent.joinpath("docs", "performance.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
