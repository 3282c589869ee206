"""Sweep throughput: scenarios/s in-process (one core) and on a 2-worker Dask LocalCluster, and the
overhead of the distributed path per task and per scenario.

    .venv/bin/python benchmarks/bench_sweep.py [--rows 400]

Scenarios: Fig. 1 (15 -> 150 m extrusion, 600 s hold) over deployment duration 600..1500 s x spin
rate 0.25..2 deg/s. BLAS is pinned to one thread (as Dask does on its workers), so "in-process" is
one core. The machine this was written on has 2 cores, so 2 workers is the most that can help;
other processes on the machine show up directly in the figures (run it on a quiet machine).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import importlib  # noqa: E402

sw = importlib.import_module("wispsim.sweep")  # the module (wispsim.sweep may also name the function)


def grid_spec(rows: int) -> dict:
    nx = max(1, int(math.sqrt(rows)))
    ny = max(1, rows // nx)
    return {"base": "fig1", "axes": [{"field": "deployment.duration_s", "range": [600, 1500], "count": nx},
                                     {"field": "spin.rate_deg_s", "range": [0.25, 2.0], "count": ny}]}


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=256, help="scenarios per measurement (default 256)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    spec = sw.parse_spec(grid_spec(args.rows))
    n = spec.n_rows
    sw.sweep(sw.parse_spec(grid_spec(4)), workers=0)  # warm caches (modal tables) like a worker's first chunk
    cpu0 = time.process_time()
    t_in, df_in = timed(lambda: sw.sweep(spec, workers=0))
    cpu_in = time.process_time() - cpu0
    assert (df_in["status"] == "ok").all()

    t_start, cluster = timed(lambda: LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                                  dashboard_address=None))
    rows = []
    with cluster, Client(cluster) as client:
        client.run(lambda: sw.run_chunk(spec.base, [(0, spec.overrides(0))]))  # warm the workers
        # Per-task overhead: round trips of empty chunks (scheduler + serialisation + worker, no work).
        k = 200
        t_empty, _ = timed(lambda: client.gather([client.submit(sw.run_chunk, spec.base, [], pure=False)
                                                  for _ in range(k)]))
        t_dask, df_dask = timed(lambda: sw.sweep(spec, scheduler=client))
        t_dask1, df_dask1 = timed(lambda: sw.sweep(spec, scheduler=client, chunk_size=1))
    exact = df_dask.equals(df_in) and df_dask1.equals(df_in)
    default_chunk = max(1, min(sw.MAX_CHUNK, math.ceil(n / (4 * args.workers))))

    w = args.workers
    rows.append(("in-process, 1 core", f"{n / t_in:8.1f}", f"{t_in:7.2f}", "-", "-"))
    for label, t in ((f"Dask {w} workers, chunks of {default_chunk}", t_dask), (f"Dask {w} workers, chunks of 1", t_dask1)):
        per_scn = (t * w - t_in) / n  # worker-seconds beyond the in-process compute, per scenario
        rows.append((label, f"{n / t:8.1f}", f"{t:7.2f}", f"{per_scn * 1e3:7.2f}", f"{t_in / (t * w):6.0%}"))
    print(f"\nsweep benchmark: {n} Fig. 1 scenarios, {os.cpu_count()} cores, BLAS 1 thread; results identical: {exact}")
    print(f"{'back end':<34} {'scen/s':>8} {'wall s':>7} {'ovh ms/scen':>11} {'effic.':>6}")
    for r in rows:
        print(f"{r[0]:<34} {r[1]:>8} {r[2]:>7} {r[3]:>11} {r[4]:>6}")
    print(f"\nin-process per scenario:               {t_in / n * 1e3:7.2f} ms wall, {cpu_in / n * 1e3:.2f} ms CPU"
          + ("  (wall >> CPU: the machine is busy; figures are not representative)" if t_in > 1.3 * cpu_in else ""))
    print(f"LocalCluster start ({w} workers):       {t_start:7.2f} s (not in the figures above)")
    print(f"Dask per-task overhead (empty chunks): {t_empty / k * 1e3:7.2f} ms per task, {k} tasks, throughput")
    print("ovh ms/scen = (wall x workers - in-process wall) / scenarios; effic. = in-process wall / (wall x workers)")


if __name__ == "__main__":
    main()
