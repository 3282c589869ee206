"""A sweep row's CPU outside the solver, for the chain (L = 5 m) and the continuous beam.

    .venv/bin/python benchmarks/bench_sweep_overhead.py [--rows 100] [--reps 5]

Fig. 1 scenarios over deployment duration x spin rate (the grid of benchmarks/bench_sweep.py), one
core (BLAS pinned to one thread). For each model: the in-process sweep's CPU per row, and the
same scenarios' model runs alone (``MODELS[model].simulate(ScenarioInputs(scenario))``, built
beforehand) in the same process, so the difference is the row's own work: its scenario from the
spec, the summary, the record and the table. The parts are then timed one by one. The sweep's
system time and page faults per row show whether the heap a scenario frees goes back to the kernel
and is faulted in again by the next (~500 faults, 0.5-0.9 ms per Fig. 1 row with the solver of
an earlier version; none with the current one). CPU figures are best of ``--reps``; on a shared
machine compare within one run.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from bench_sweep import MODELS as LABELS  # noqa: E402
from bench_sweep import grid_spec  # noqa: E402

from wispsim.inputs import ScenarioInputs  # noqa: E402
from wispsim.simulate import MODELS  # noqa: E402
from wispsim.sweep.table import frame  # noqa: E402

sw = importlib.import_module("wispsim.sweep")
run = importlib.import_module("wispsim.sweep.run")


def usage() -> tuple[float, float, int]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime, r.ru_minflt


def best(fn, reps: int) -> tuple[float, float, float]:
    """Least CPU s of ``reps`` calls, with its (user, system, page faults)."""
    out = None
    for _ in range(reps):
        u0, s0, f0 = usage()
        fn()
        u1, s1, f1 = usage()
        if out is None or u1 - u0 + s1 - s0 < out[0] + out[1]:
            out = (u1 - u0, s1 - s0, f1 - f0)
    return out


def sweep_only(model: str, rows: int, reps: int) -> dict:
    spec = sw.parse_spec(grid_spec(rows, model))
    sw.sweep(sw.parse_spec(grid_spec(4, model)), workers=0)  # warm caches (modal tables)
    u, s, f = best(lambda: sw.sweep(spec, workers=0), reps)
    return {"cpu_ms": (u + s) / spec.n_rows * 1e3, "sys_ms": s / spec.n_rows * 1e3, "faults": f / spec.n_rows}


def measure(model: str, rows: int, reps: int) -> dict:
    spec = sw.parse_spec(grid_spec(rows, model))
    n = spec.n_rows
    items = [(r, spec.overrides(r)) for r in range(n)]
    base = getattr(run, "checked_base", lambda b: b)(spec.base)  # as run_chunk has it (older code: the data)
    scenarios = [sw.build_scenario(base, ov) for _, ov in items]
    out = {"rows": n, **sweep_only(model, rows, reps)}
    mod = MODELS[model]

    def alone():
        for sc in scenarios:  # each result dropped at once, as in a sweep
            mod.simulate(ScenarioInputs(sc), "fast")

    u, s, _ = best(alone, reps)
    out["model_ms"] = (u + s) / n * 1e3
    results = [mod.simulate(ScenarioInputs(sc), "fast") for sc in scenarios[:20]]

    def summaries():
        for res in results:
            for cached in ("summary", "link_rotation", "root_moment"):
                res.__dict__.pop(cached, None)
            res.summary

    records = sw.run_chunk(spec.base, items)
    for rec in records:
        rec.update(spec.axis_columns(rec["row"]), spec_hash=spec.hash)
    parts = {"the row's scenario (build_scenario on run_chunk's base)":
             lambda: [sw.build_scenario(base, ov) for _, ov in items],
             "the summary (peaks, link rotation)": summaries,
             "axis columns and the table (frame)": lambda: ([spec.axis_columns(r) for r in range(n)],
                                                             frame(spec, records))}
    counts = {"the summary (peaks, link rotation)": len(results)}
    out["parts"] = {}
    for name, fn in parts.items():
        u, s, _ = best(fn, reps)
        out["parts"][name] = (u + s) / counts.get(name, n) * 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    res = {m: measure(m, args.rows, args.reps) for m in LABELS}
    rows = next(iter(res.values()))["rows"]
    lines = [f"{rows} Fig. 1 rows per measurement, CPU ms per row (best of {args.reps}):", "",
             "| what | " + " | ".join(LABELS.values()) + " |", "|---|" + "---|" * len(LABELS)]

    def line(what, fn):
        lines.append(f"| {what} | " + " | ".join(fn(res[m]) for m in LABELS) + " |")

    line("sweep, in-process", lambda r: f"{r['cpu_ms']:.2f} (system {r['sys_ms']:.2f}, {r['faults']:.0f} page faults)")
    line("the same scenarios' model runs alone", lambda r: f"{r['model_ms']:.2f}")
    line("**a row's own work** (sweep - model alone)", lambda r: f"**{r['cpu_ms'] - r['model_ms']:.2f}**")
    for name in next(iter(res.values()))["parts"]:
        line(f"- {name}", lambda r, name=name: f"{r['parts'][name]:.3f}")
    line("scenarios per CPU-second (sweep)", lambda r: f"{1e3 / r['cpu_ms']:.0f}")
    load = os.getloadavg()[0]
    lines += ["", f"{os.cpu_count()} cores, load average {load:.1f} while measured."]
    print("\n".join(lines))


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
