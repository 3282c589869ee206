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

    t_start, cluster = timed(lambda: sw.local_cluster(args.workers))  # what `wispsim sweep --workers N` starts

    def cpu(client):  # CPU seconds so far: this process (client and scheduler) + all workers
        return time.process_time() + sum(client.run(time.process_time).values())

    def warm(client):
        client.run(lambda: sw.run_chunk(spec.base, [(0, spec.overrides(0))]))

    with cluster, Client(cluster) as client:
        warm(client)
        # Per-task overhead: round trips of empty chunks (scheduler + serialisation + worker, no work).
        k = 200
        t_empty, _ = timed(lambda: client.gather([client.submit(sw.run_chunk, spec.base, [], pure=False)
                                                  for _ in range(k)]))
        ci, ti = cpu(client), time.perf_counter()
        time.sleep(5.0)
        idle = (cpu(client) - ci) / (time.perf_counter() - ti)  # heartbeats, monitors: CPU-s per second
        c0 = cpu(client)
        t_dask, df_dask = timed(lambda: sw.sweep(spec, scheduler=client))
        c1 = cpu(client)
        t_dask1, df_dask1 = timed(lambda: sw.sweep(spec, scheduler=client, chunk_size=1))
        c2 = cpu(client)
    # The stock LocalCluster (nanny sets MALLOC_TRIM_THRESHOLD_=65536 in the workers), for comparison.
    os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": ":0"}) as stock, \
            Client(stock) as client:
        warm(client)
        c3 = cpu(client)
        t_stock, df_stock = timed(lambda: sw.sweep(spec, scheduler=client))
        c4 = cpu(client)
    exact = df_dask.equals(df_in) and df_dask1.equals(df_in) and df_stock.equals(df_in)
    default_chunk = max(1, min(sw.MAX_CHUNK, math.ceil(n / (4 * args.workers))))

    w = args.workers
    rows = [("in-process, 1 core", n / t_in, t_in, cpu_in, None)]
    rows.append((f"Dask {w} workers, chunks of {default_chunk}", n / t_dask, t_dask, c1 - c0, t_dask))
    rows.append((f"Dask {w} workers, chunks of 1", n / t_dask1, t_dask1, c2 - c1, t_dask1))
    rows.append((f"  stock LocalCluster, chunks of {default_chunk}", n / t_stock, t_stock, c4 - c3, t_stock))
    print(f"\nsweep benchmark: {n} Fig. 1 scenarios, {os.cpu_count()} cores, BLAS 1 thread; "
          f"Dask results identical to in-process: {exact}")
    print(f"{'back end':<36} {'scen/s':>7} {'wall s':>7} {'CPU ms/scen':>11} {'CPU ovh ms/scen':>15} {'wall ovh ms/scen':>16}")
    for label, rate, wall, cpu_s, t in rows:
        cpu_ovh = "-" if t is None else f"{(cpu_s - cpu_in) / n * 1e3:.2f}"
        wall_ovh = "-" if t is None else f"{(t * w - t_in) / n * 1e3:.2f}"
        print(f"{label:<36} {rate:7.1f} {wall:7.2f} {cpu_s / n * 1e3:11.2f} {cpu_ovh:>15} {wall_ovh:>16}")
    busy = t_in > 1.3 * cpu_in
    print(f"\nin-process per scenario: {t_in / n * 1e3:.2f} ms wall, {cpu_in / n * 1e3:.2f} ms CPU"
          + ("  (wall >> CPU: the machine is busy, wall-clock figures are not representative)" if busy else ""))
    print(f"LocalCluster start ({w} workers): {t_start:.2f} s (not in the figures above)")
    print(f"Dask per-task overhead: {t_empty / k * 1e3:.2f} ms per task (throughput of {k} empty chunks)")
    print(f"idle cluster background: {idle:.3f} CPU-s per s (in the CPU ovh above: "
          f"{idle * t_dask / n * 1e3:.2f} ms/scen of the chunks-of-{default_chunk} run)")
    print("stock LocalCluster: the nanny's MALLOC_TRIM_THRESHOLD_=65536 (wispsim.sweep.local_cluster unsets it)")
    print("CPU ovh = (CPU of client + scheduler + workers - in-process CPU) / scenarios;"
          " wall ovh = (wall x workers - in-process wall) / scenarios")

if __name__ == "__main__":
    main()
