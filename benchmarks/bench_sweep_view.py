"""The dashboard's Sweep tab: what sets its cell caps, and its throughput in-process and on Dask.

    .venv/bin/python benchmarks/bench_sweep_view.py [--workers 2] [--out docs/dashboard-sweeps.md]

1. The heat map's cost on the server's event loop per size of grid: building the full table
   (``cell_table``), serializing it as Bokeh sends it to the browser (once per sweep), the
   contour, and one 25-cell patch (what each finished Dask task sends). The event loop serves
   every session, so a step that takes more than ~0.3 s is a stall for all of them.
2. The CPU one scenario costs the server in-process (Fig. 1 size, the tab's default 8 x 8 grid).
3. The tab's own run path (``SweepView.compute``, as the Run button calls it) in-process and on a
   real Dask scheduler with N single-threaded workers started as `dask scheduler` / `dask worker`
   subprocesses on loopback (tests/dask_loopback.py), after one warm-up sweep (the workers'
   imports and modal tables). The machine's other load shows in the figures: compare within a run.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "app"), str(ROOT / "tests")]

import sweep_view  # noqa: E402
from bokeh.document import Document  # noqa: E402
from bokeh.protocol import Protocol  # noqa: E402
from dask_loopback import LoopbackCluster  # noqa: E402

import wispsim  # noqa: E402


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def fake_records(spec):
    """Finished cells with plausible values: the push cost does not depend on the physics."""
    return {r: {"row": r, "status": "ok", "root_moment_ratio": 0.3 + 1e-4 * r, "peak_tip_deflection_m": 0.2,
                "peak_root_moment_Nm": 40.0, "linear_valid": True, "error": ""} for r in range(spec.n_rows)}


def push_costs(n_axis: int) -> dict:
    """The view's own refresh() at the start of a sweep (the whole table) and during it (a poll that
    finds 25 new cells: their patch, the contour, the status line), on a document as the server holds it."""
    view = sweep_view.sweep_panel(lambda s: None, scheduler="")
    view.x_n.end = view.y_n.end = n_axis
    view.x_n.value = view.y_n.value = n_axis
    spec = sweep_view.sw.parse_spec(sweep_view.build_spec(wispsim.preset("fig1"),
                                                          ("deployment.duration_s", 100, 1500, n_axis),
                                                          ("spin.rate_deg_s", 0.25, 3.0, n_axis)), cap=10**6)
    view.spec, view.total, view.running = spec, spec.n_rows, True
    doc = Document()
    doc.add_root(view.ratio_fig)
    doc.add_root(view.deflection_fig)
    events = []
    doc.on_change(lambda event: events.append(event))
    records = fake_records(spec)

    def first_push():  # build the table, and the message a browser gets: JSON plus binary buffers
        view.refresh()
        msg = Protocol().create("PULL-DOC-REPLY", "request", doc)
        return len(msg.content_json) + sum(memoryview(b.data).nbytes for b in msg.buffers)

    t_first, size = timed(first_push)
    view.records = {r: records[r] for r in range(spec.n_rows // 2)}
    view.done = len(view.records)
    view.refresh()  # half the cells in
    view.records.update({r: records[r] for r in range(spec.n_rows // 2, spec.n_rows // 2 + 25)})
    view.done = len(view.records)
    events.clear()

    def poll():
        view.refresh()
        return len(Protocol().create("PATCH-DOC", events).content_json)

    t_poll, patch_size = timed(poll)
    return {"cells": spec.n_rows, "first_s": t_first, "mb": size / 1e6, "poll_s": t_poll, "patch_kb": patch_size / 1e3}


def view_run(address: str, n_axis: int) -> dict:
    view = sweep_view.sweep_panel(lambda s: None, scheduler=address)
    view.x_n.value = view.y_n.value = n_axis
    spec = view.start()
    cpu0 = time.process_time()
    view.compute(spec)
    cpu = time.process_time() - cpu0
    assert view.error is None and view.done == spec.n_rows, view.error
    return {"cells": spec.n_rows, "wall_s": view.elapsed_s, "rate": spec.n_rows / view.elapsed_s,
            "server_cpu_s": cpu, "where": view.ran_on}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "dashboard-sweeps.md"))
    args = ap.parse_args()

    push_costs(8)  # warm: the first view and message built in a process pay for imports
    pushes = [push_costs(n) for n in (50, 100, 200)]
    runs = []
    view_run("", 2)  # warm this process's imports and modal tables
    runs.append(view_run("", 8))
    with tempfile.TemporaryDirectory() as tmp, LoopbackCluster(Path(tmp), n_workers=args.workers) as cluster:
        view_run(cluster.address, 4)  # warm the workers
        runs.append(view_run(cluster.address, 8))
        runs.append(view_run(cluster.address, 20))
    per_scenario = runs[0]["server_cpu_s"] / runs[0]["cells"]

    lines = [
        "# The dashboard's Sweep tab: caps and throughput",
        "",
        f"Generated by `benchmarks/bench_sweep_view.py --workers {args.workers}` on "
        f"{datetime.date.today().isoformat()} ({os.cpu_count()} cores; other load on the machine shows in the "
        "figures). Fig. 1 size scenarios over deployment duration x spin rate.",
        "",
        "## The heat map on the server's event loop",
        "",
        "| cells | first push: table and message | its size | one poll while running (25 new cells) | its patch |",
        "|---:|---:|---:|---:|---:|",
    ]
    for p in pushes:
        lines.append(f"| {p['cells']} | {1000 * p['first_s']:.0f} ms | {p['mb']:.2f} MB | {1000 * p['poll_s']:.0f} ms | "
                     f"{p['patch_kb']:.1f} kB |")
    big = pushes[-1]
    lines += [
        "",
        "Each sweep sends its whole table once (all cells pending), then only patches of the cells that "
        "finished since the last poll (every 0.25 s), and recomputes the contour when cells arrived.",
        "",
        "## Where it runs",
        "",
        "| run | cells | wall | scenarios/s | server CPU |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in runs:
        lines.append(f"| {r['where']} | {r['cells']} | {r['wall_s']:.1f} s | {r['rate']:.1f} | {r['server_cpu_s']:.2f} s |")
    lines += [
        "",
        "## The caps",
        "",
        f"- **In-process: {sweep_view.MAX_ROWS} cells** (50 x 50). The scenarios run on the server's own core, "
        f"shared with every session: {1000 * per_scenario:.0f} ms of CPU each here, so a full "
        f"{sweep_view.MAX_ROWS}-cell sweep holds about {per_scenario * sweep_view.MAX_ROWS:.0f} s of it.",
        f"- **On Dask: {sweep_view.MAX_ROWS_DASK} cells** (100 x 100). The server only draws; the workers "
        "compute. What limits it is the heat map on the event loop, which serves every session: the first "
        f"push takes {1000 * pushes[1]['first_s']:.0f} ms at {pushes[1]['cells']} cells and each poll while cells "
        f"arrive {1000 * pushes[1]['poll_s']:.0f} ms (every {sweep_view.POLL_S} s), against "
        f"{1000 * big['first_s']:.0f} ms and {1000 * big['poll_s']:.0f} ms at {big['cells']} cells, where the "
        "loop would be busy most of the time. At 100 points per axis a cell is already ~5 px wide on the "
        "~500 px plot. Larger sweeps: `wispsim sweep --scheduler` (docs/sweeps.md).",
        "",
    ]
    Path(args.out).write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
