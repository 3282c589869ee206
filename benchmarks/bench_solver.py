"""Solver speed and accuracy. Run: .venv/bin/python benchmarks/bench_solver.py [--quick]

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
from wispsim.models import beam, chain
from wispsim.models.chain import Prepared, reference
from wispsim.scenario import MAX_LINKS


def best_of(fn, repeats, clock=time.perf_counter):
    times = []
    for _ in range(repeats):
        start = clock()
        out = fn()
        times.append(clock() - start)
    return min(times), out


def deviation(a, b):
    """Largest deviation of a from b: tip components against the peak tip deflection of b (a plane
    at rest is exactly 0 on the fast path and round-off on the reference), the moment against its peak."""
    tip = max(np.abs(b.tip_x).max(), np.abs(b.tip_y).max())
    return max(np.abs(a.tip_x - b.tip_x).max() / tip, np.abs(a.tip_y - b.tip_y).max() / tip,
               np.abs(a.root_moment - b.root_moment).max() / np.abs(b.root_moment).max())


FRONTIER_LINKS = (5.0, 2.0, 1.0, 0.5, 0.25)
FRONTIER_MODES = (2, 4, 6, 8, 12)
FRONTIER_PROCESSES = 3
# the beam's step grid is shared by runs with the same deployment (a slider's spin moves, a
# sweep's rows); this row makes it afresh each run, as a new deployment does
FRESH_GRID = "nu = 4, step grid made afresh"


def converged_fig1():
    """The beam's own converged Fig. 1 peaks: 16 modes, 1 rad of the fastest mode per step (the
    chain's L -> 0 limit agrees within 0.2 %, tests/test_beam.py)."""
    prep = beam.Prepared(ScenarioInputs(wispsim.preset("fig1").with_overrides({"model": "continuum", "chain.modes": 16})))
    prep.max_phase = 1.0
    (_, (r,)), = beam.fast_windows([prep], None)
    return r.summary["peak_tip_y_m"], r.summary["peak_root_moment_Nm"]


GLIBC_DEFAULT_THRESHOLD_BYTES = 128 << 10  # glibc's static M_MMAP_THRESHOLD / M_TRIM_THRESHOLD


def allocator_effect_fresh(quick: bool) -> dict | None:
    """``allocator_effect`` in a fresh process: the heap of the runs before would decide it."""
    cmd = [sys.executable, __file__, "--allocator-only"] + (["--quick"] if quick else [])
    return json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)


def allocator_effect(quick: bool) -> dict | None:
    """The beam's Fig. 1 with glibc's default allocator thresholds and with wispsim's
    (``wispsim.allocator``), alternated in one process (CPU time, best of N each); None off glibc."""
    import ctypes

    from wispsim import allocator

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except AttributeError:
        return None
    sc = wispsim.preset("fig1").with_overrides({"model": "continuum"})
    run = lambda: _answered(beam.simulate(ScenarioInputs(sc)))  # noqa: E731
    best = {"glibc_default_ms": np.inf, "wispsim_ms": np.inf}
    for _ in range(3 if quick else 10):
        for key in best:
            if key == "glibc_default_ms":
                mallopt(allocator.M_MMAP_THRESHOLD, GLIBC_DEFAULT_THRESHOLD_BYTES)
                mallopt(allocator.M_TRIM_THRESHOLD, GLIBC_DEFAULT_THRESHOLD_BYTES)
            else:
                allocator.reuse_freed_memory()
            run()
            best[key] = min(best[key], 1e3 * best_of(run, 3, time.process_time)[0])
    return best


def _answered(result):
    """A result with its summary worked out (peaks, validity): what every answer includes."""
    result.summary
    return result


def frontier(quick: bool) -> list[dict]:
    """Accuracy against time on Fig. 1, in one run: the chain at L = 5 .. 0.25 m and the continuous
    beam at nu = 2 .. 12 (each model alone, warm: the chain's tables built, best of N)."""
    y_conv, m_conv = converged_fig1()
    fig1 = wispsim.preset("fig1")
    rows = []
    cases = [("chain", f"L = {L:g} m", chain, fig1.with_overrides({"chain.link_length_m": L})) for L in FRONTIER_LINKS]
    cases += [("continuum", f"nu = {nu}", beam, fig1.with_overrides({"model": "continuum", "chain.modes": nu}))
              for nu in FRONTIER_MODES]
    cases.append(("continuum", FRESH_GRID, beam, fig1.with_overrides({"model": "continuum"})))
    for model, label, module, sc in cases:
        def run():
            if label == FRESH_GRID:
                beam.SHARED_STEPS.clear()
            return _answered(module.simulate(ScenarioInputs(sc)))

        run()
        t, r = best_of(run, 3 if quick else 15, time.process_time)
        s = r.summary
        rows.append({"model": model, "setting": label, "ms": t * 1e3, "peak_y1_m": s["peak_tip_y_m"],
                     "peak_M_Nm": s["peak_root_moment_Nm"], "error_y1": s["peak_tip_y_m"] / y_conv - 1,
                     "error_M": s["peak_root_moment_Nm"] / m_conv - 1})
    return rows, (y_conv, m_conv)


def fresh_process_first_call(scenario_name: str, cache_dir: str) -> float:
    code = ("import time, wispsim; s = wispsim.preset(%r); t = time.perf_counter(); wispsim.simulate(s); "
            "print(time.perf_counter() - t)" % scenario_name)
    env = dict(os.environ, WISPSIM_CACHE=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip())


def fresh_import_cpu_s(processes: int = 5) -> float:
    """CPU time of ``import wispsim`` in a fresh interpreter, the best of ``processes`` (numpy and
    scipy.linalg included: every process that simulates pays it once)."""
    code = "import time; t = time.process_time(); import wispsim; print(time.process_time() - t)"
    return min(float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
               for _ in range(processes))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the slow reference/naive runs of the fine model")
    ap.add_argument("--json", help="write the figures as JSON here")
    ap.add_argument("--write-docs", action="store_true", help="regenerate docs/performance.md from this run")
    ap.add_argument("--allocator-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--frontier-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.allocator_only:
        print(json.dumps(allocator_effect(args.quick)))
        return
    if args.frontier_only:
        rows, converged = frontier(args.quick)
        print(json.dumps({"rows": rows, "converged": converged}))
        return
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
    report["import_cpu_s"] = fresh_import_cpu_s()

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
    # in fresh processes, like the allocator's figures: after the reference runs above the heap's
    # layout changes a warm run's time by up to 40 % (measured); and the best of FRONTIER_PROCESSES
    # of them per row: one process's row was 1.5-1.7x another's on this shared machine
    cmd = [sys.executable, __file__, "--frontier-only"] + (["--quick"] if args.quick else [])
    runs = [json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
            for _ in range(1 if args.quick else FRONTIER_PROCESSES)]
    rows = runs[0]["rows"]
    for row in rows:
        row["ms"] = min(r["ms"] for run in runs for r in run["rows"] if r["setting"] == row["setting"]
                        and r["model"] == row["model"])
    report["frontier"], report["frontier_converged"] = rows, tuple(runs[0]["converged"])
    report["allocator"] = allocator_effect_fresh(args.quick)
    report["frontier_load"] = os.getloadavg()[0]

    f = report["fig1"]
    print("Fig. 1 (extrusion 15->150 m, 1387 s + 600 s hold, L = 5 m, nu = 4, 1 s output)")
    print(f"  fast path (tables built)      {f['fast_ms']:8.1f} ms   max deviation from reference {f['fast_max_deviation']:.1e}")
    print(f"  reference (DOP853 rtol 1e-10) {f['reference_s']:8.2f} s    ratio reference/fast {f['reference_over_fast']:7.0f}")
    print(f"  naive (RK45 default tol)      {f['naive_s']:8.2f} s    ratio naive/fast {f['naive_over_fast']:7.0f}   "
          f"max deviation {f['naive_max_deviation']:.1e}")
    print(f"  fresh process, first call     {f['fresh_process_first_call_s']:8.3f} s (tables built)   "
          f"{f['fresh_process_disk_cached_s']:.3f} s (tables from disk cache)")
    print(f"  import wispsim (fresh, CPU)   {report['import_cpu_s']:8.3f} s")
    for key in ("fig1_L1", "fig1_L0.5"):
        e = report[key]
        extra = (f"   reference {e['reference_s']:.1f} s (x{e['reference_over_fast']:.0f}), max deviation "
                 f"{e['fast_max_deviation']:.1e}") if "reference_s" in e else ""
        print(f"  {key:<12} n* = {e['n_star']:3d}     fast {e['fast_ms']:8.1f} ms{extra}")
    print(f"  modal tables n* = 299, nu = 8  {report['tables_n299_nu8_s']:.3f} s")
    print("Accuracy vs time on Fig. 1 (each model alone, warm); error of the peaks against the converged beam "
          f"(y1 = {report['frontier_converged'][0]:.5f} m, M = {report['frontier_converged'][1]:.4f} N m)")
    for row in report["frontier"]:
        print(f"  {row['model']:<9} {row['setting']:<10} {row['ms']:8.2f} ms   y1 {100 * row['error_y1']:+7.3f} %   "
              f"M {100 * row['error_M']:+7.3f} %")
    if report["allocator"]:
        a = report["allocator"]
        print(f"  beam nu = 4 with glibc's default allocator thresholds {a['glibc_default_ms']:.2f} ms, "
              f"with wispsim's {a['wispsim_ms']:.2f} ms")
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
        ("`import wispsim` in a fresh process (CPU, best of 5; scipy's integrate and interpolate load on first use, "
         "by the reference paths and spin tables)", f"{report['import_cpu_s']:.3f} s"),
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
              "(exact for frozen coefficients; the step, at most 1 s, follows the inputs' timescale, "
              "1/200 of the length timescale l/|l_dot| and at most 40 rad of phase of the fastest kept mode), "
              "balances each exponent per oscillator, exponentiates only a few steps of each smooth piece "
              "(interpolating the rest) and the settled steps once per length, and forms the states in one banded "
              "triangular solve (the recurrence as forward substitution, BLAS dtbsv); runs that differ only in the spin share their step grid; a plane that stays at rest (a spin "
              "normal to the boom, as in Figs. 1 and 2) is left out (docs/model.md, 'Numerical integration'); "
              "modal tables (banded eigensolver, nu/2 modes per n) are cached in memory and on disk.",
              "", "The dashboard's end-to-end figures (slider move to redrawn page, in a browser) are in "
              "[dashboard-latency.md](dashboard-latency.md), from `benchmarks/bench_dashboard.py`."]
    lines += frontier_section(report)
    Path(__file__).resolve().parent.parent.joinpath("docs", "performance.md").write_text("\n".join(lines) + "\n")


def frontier_section(report) -> list[str]:
    rows = report["frontier"]
    by = {(r["model"], r["setting"]): r for r in rows}
    beam4, chain5, chain025 = by[("continuum", "nu = 4")], by[("chain", "L = 5 m")], by[("chain", "L = 0.25 m")]
    y_conv, m_conv = report["frontier_converged"]
    out = ["", "## Accuracy against time: the chain and the continuous beam (Fig. 1)", "",
           "Each model alone (`wispsim.models.chain`, `wispsim.models.beam`) with its summary (peaks, validity), warm, "
           f"in fresh processes, the best of {FRONTIER_PROCESSES} (after the reference runs the heap's layout changes a run's time by up to 40 %), "
           "CPU time of the process (less sensitive to other jobs than wall time), best of N, in one run. Error of "
           f"the peak y1 and peak root moment against the converged beam (16 modes, 1 rad per step: y1 = {y_conv:.5f} m, "
           f"M = {m_conv:.4f} N m; the chain's own L -> 0 limit agrees within 0.2 %, `tests/test_beam.py`). "
           "A chain run through `wispsim.simulate` also runs the beam once for its `discretization_error`. "
           f"Load average at the end of these runs: {report['frontier_load']:.1f} on {os.cpu_count()} cores.", "",
           "| model | setting | CPU time (ms) | peak y1 error | peak M error |", "|---|---|---|---|---|"]
    out += [f"| {r['model']} | {r['setting']} | {r['ms']:.2f} | {100 * r['error_y1']:+.3f} % | {100 * r['error_M']:+.3f} % |"
            for r in rows]
    fresh = by[("continuum", FRESH_GRID)]
    worse = all(abs(chain025[k]) > abs(beam4[k]) for k in ("error_y1", "error_M"))
    reach = ": the beam's accuracy is out of the chain's reach at any link length it takes" if worse else ""
    out += ["", f"Continuous beam, nu = 4: {beam4['ms']:.2f} ms ({fresh['ms']:.2f} ms when its step grid is made "
            "afresh, as for a new deployment; runs that differ only in the spin share it); the chain at L = 5 m takes "
            f"{chain5['ms'] / beam4['ms']:.1f}x as long (errors {100 * chain5['error_y1']:+.1f} % / "
            f"{100 * chain5['error_M']:+.1f} %), at L = 0.25 m (about 1 % in M) {chain025['ms'] / beam4['ms']:.0f}x. "
            f"L = 0.25 m is the finest link the chain takes on a 150 m boom (n* <= {MAX_LINKS}); there its peaks are "
            f"{100 * chain025['error_y1']:+.2f} % / {100 * chain025['error_M']:+.2f} % off the converged ones, the "
            f"beam's at nu = 4 {100 * beam4['error_y1']:+.2f} % / {100 * beam4['error_M']:+.2f} %{reach}. "
            "Where the beam's time goes: docs/sweeps.md (`benchmarks/bench_sweep.py --breakdown`)."]
    a = report.get("allocator")
    if a:
        out += ["", "## Memory allocator", "",
                "A run makes temporaries of 0.1-10 MB (stacks of step matrices). With glibc's default thresholds "
                "(128 KiB) each is handed back to the system when freed and faulted in again, page by page, on the "
                "next run; importing wispsim sets them so that freed blocks up to 32 MB stay in the process "
                "(`wispsim/allocator.py`). The beam's Fig. 1, alternated in one fresh process (CPU time, best of N): "
                f"{a['glibc_default_ms']:.2f} ms with glibc's defaults, {a['wispsim_ms']:.2f} ms with wispsim's "
                f"({100 * (1 - a['wispsim_ms'] / a['glibc_default_ms']):.0f} % less)."]
    return out


if __name__ == "__main__":
    main()
