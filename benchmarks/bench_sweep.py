"""Sweep throughput in scenarios per CPU-second, in-process (one core) and on a real Dask LocalCluster
(loopback, 2 single-threaded workers), for the chain (L = 5 m) and the continuous beam; the
dashboard's 8 x 8 default sweep; optionally a 50 x 50 grid on 2 workers.

    .venv/bin/python benchmarks/bench_sweep.py [--rows 64] [--big] [--write-docs]
    .venv/bin/python benchmarks/bench_sweep.py --breakdown [--write-docs]   # one chain and one beam run, stage by stage
    .venv/bin/python benchmarks/bench_sweep.py --batches [--write-docs]     # CPU per run by batch size

Scenarios: Fig. 1 (15 -> 150 m extrusion, 600 s hold, 1 s outputs) over deployment duration
600..1500 s x spin rate 0.25..2 deg/s. BLAS is pinned to one thread (as Dask does on its workers),
so in-process is one core. CPU-seconds on Dask are those of every process (client, scheduler and
workers), so the figure includes the distributed overhead. Every sweep row is checked against a
one-by-one ``wispsim.simulate()`` of its scenario (the largest relative deviation of its floats; a
chunk's scenarios that differ only in the spin run as one batch, ``wispsim.simulate_batch``, whose
BLAS products round a row differently with its place in the batch). ``--write-docs`` puts the table
into docs/sweeps.md.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import wispsim  # noqa: E402

sw = importlib.import_module("wispsim.sweep")  # the package (wispsim.sweep also names the function)
DOC = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"
BEGIN, END = "<!-- bench_sweep:begin -->", "<!-- bench_sweep:end -->"
MODELS = {"linear": "chain L = 5 m", "continuum": "continuous beam"}
CHECK_COLUMNS = ("peak_tip_x_m", "peak_tip_y_m", "peak_tip_deflection_m", "peak_root_moment_Nm",
                 "root_moment_ratio", "peak_link_rotation_rad", "deployment_duration_s", "linear_valid")


def grid_spec(rows: int, model: str) -> dict:
    nx = max(1, int(math.sqrt(rows)))
    ny = max(1, rows // nx)
    return {"base": "fig1", "set": {"model": model},
            "axes": [{"field": "deployment.duration_s", "range": [600, 1500], "count": nx},
                     {"field": "spin.rate_deg_s", "range": [0.25, 2.0], "count": ny}]}


def cpu_timed(fn, client=None):
    """(wall s, CPU s of this process and of the cluster's workers, result)."""
    def cpu():
        return time.process_time() + (sum(client.run(time.process_time).values()) if client is not None else 0.0)

    c0, t0 = cpu(), time.perf_counter()
    out = fn()
    t1 = time.perf_counter()
    return t1 - t0, cpu() - c0, out


def deviation_from_simulate(spec, df, k: int) -> float:
    """The largest relative deviation of rows 0..k-1 of the sweep from one-by-one simulate()
    summaries (a flag that differs counts as 1)."""
    worst = 0.0
    for row in range(min(k, spec.n_rows)):
        one = wispsim.simulate(spec.scenario(row)).summary
        for c in CHECK_COLUMNS:
            a, b = float(df.loc[row, c]), float(one[c])
            worst = max(worst, abs(a - b) / max(abs(b), 1e-300) if b else float(a != b))
    return worst


def frame_deviation(a, b) -> float:
    """The largest relative deviation between two sweep tables' check columns."""
    return max(float(((a[c].astype(float) - b[c].astype(float)).abs() / b[c].astype(float).abs().clip(1e-300)).max())
               for c in CHECK_COLUMNS)


BREAK_BEGIN, BREAK_END = "<!-- chain_breakdown:begin -->", "<!-- chain_breakdown:end -->"
BEAM_BREAK_BEGIN, BEAM_BREAK_END = "<!-- beam_breakdown:begin -->", "<!-- beam_breakdown:end -->"
GRID = ("step grid: nodes, stages, identical steps after the inputs settle, smooth pieces (made afresh, as "
        "for a new deployment; the run below shares it with the runs before)")
BEAM_GRID = ("step grid: nodes, identical steps after the inputs settle, smooth pieces (made afresh, as for a new "
             "deployment; the run below shares it with the runs before)")


def chain_breakdown(reps: int = 20) -> str:
    """Where one Fig. 1 chain run's CPU goes, stage by stage of the fast path (the same calls as
    ``wispsim.models.chain.simulate``, timed one by one, best of ``reps``)."""
    import numpy as np

    from wispsim import integrate as ig
    from wispsim.inputs import ScenarioInputs
    from wispsim.models import chain
    from wispsim.result import Result

    sc = wispsim.preset("fig1")
    prep = chain.Prepared(ScenarioInputs(sc))
    grid = prep.steps()
    stage, switch_after, starts, run = grid.stage, grid.switch_after, grid.starts, grid.run
    E = chain._step_propagators([prep], grid)(0, len(starts))[run]
    s0 = prep.initial_state()
    res = chain.simulate(ScenarioInputs(sc))

    def best(fn):
        return best_cpu_ms(fn, reps)

    keep = np.concatenate([prep.coords, prep.tb.nu + prep.coords, [2 * prep.tb.nu]])

    parts = [
        ("scenario inputs and preparation (deployment plan, stages, tables from the cache)",
         lambda: chain.Prepared(ScenarioInputs(sc))),
        (GRID,
         lambda: (chain.SHARED_STEPS.clear(), prep.steps())),
        ("step propagators: A(t) (Eqs. 18-20, 26) and Magnus exponentials at the pieces' nodes, the series between",
         lambda: chain._step_propagators([prep], grid)(0, len(starts))),
        ("stage switches (Eqs. 21-25)",
         lambda: ig.apply_switches(prep.moving, E.copy(), stage, switch_after)),
        ("the states' recurrence s_i+1 = E_i s_i (banded forward substitution)", lambda: ig.propagate(E, s0[keep][None])),
        ("outputs (Eqs. 8-9, 26, 28-32)", lambda: chain.outputs([prep], prep.moving, prep.moving_zeta, prep.t_out,
                                                                   res.q[None, :, prep.coords], res.qdot[None, :, prep.coords],
                                                                   "fast")),
        ("summary (peaks, link rotation)", lambda: Result.summary.func(res) and Result.link_rotation.func(res)),
    ]
    total = best(lambda: chain.simulate(ScenarioInputs(sc)).summary)
    rows = [(name, best(fn)) for name, fn in parts]
    out = [f"One Fig. 1 chain run: {len(run)} steps ({len(starts)} distinct), nu = {prep.tb.nu}, "
           f"{len(prep.t_out)} outputs; CPU ms, best of {reps}:", "",
           "| stage | CPU ms | share of the run |", "|---|---|---|"]
    rows.append(("the rest: trajectory array, Result, Python, caches cold when the stages run in one go",
                 total - sum(ms for name, ms in rows if name != GRID)))
    out += [f"| {name} | {ms:.2f} | {'not in the run: shared' if name == GRID else f'{100 * ms / total:.0f} %'} |"
            for name, ms in rows]
    out.append(f"| whole run (model alone, with its summary) | {total:.2f} | 100 % |")
    return "\n".join(out)


def best_cpu_ms(fn, reps: int) -> float:
    """The least CPU time of ``reps`` calls of ``fn`` after one warm-up call, in ms."""
    fn()
    times = []
    for _ in range(reps):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times) * 1e3


def beam_breakdown(reps: int = 20) -> str:
    """Where one Fig. 1 continuous-beam run's CPU goes, stage by stage of the fast path (the calls
    of ``wispsim.models.beam.fast_windows``, timed one by one, best of ``reps``), and which share of
    it is the exponentials and the recurrence (the numerical kernels proper) against numpy's work
    per call and per output row around them."""
    import numpy as np

    from wispsim import integrate as ig
    from wispsim.inputs import ScenarioInputs
    from wispsim.models import beam
    from wispsim.propagators import SmoothPropagators
    from wispsim.result import Result

    sc = wispsim.preset("fig1").with_overrides({"model": "continuum"})
    prep = beam.Prepared(ScenarioInputs(sc))
    grid = prep.steps()
    exponents = beam.step_exponents([prep], grid)
    calls = []

    def recorded(position, member):
        calls.append((position, member))
        return exponents(position, member)

    def propagators(exps):
        return SmoothPropagators(exps, grid.t0, grid.h, pieces=grid.pieces)

    P = propagators(recorded)
    X = [exponents(*c) for c in calls]
    E = P(0, len(grid.h))[grid.run]
    keep = np.concatenate([prep.active, prep.nu + prep.active, [2 * prep.nu]])
    s0 = prep.initial_state()[keep][None]
    res = beam.simulate(ScenarioInputs(sc))
    q, qd = res.q[None], res.qdot[None]
    parts = [
        ("scenario inputs and preparation (deployment plan, spin, Eq. B5's constant terms from the cache)",
         lambda: beam.Prepared(ScenarioInputs(sc))),
        (BEAM_GRID, lambda: (beam.SHARED_STEPS.clear(), prep.steps())),
        ("Magnus exponents at the pieces' nodes and checks: Eq. B5's coefficients at two Gauss points a step",
         lambda: [exponents(*c) for c in calls]),
        ("their exponentials (balanced scaling and squaring)", lambda: [ig.exponentials(x.copy()) for x in X]),
        ("the series at every step", lambda: P(0, len(grid.h))),
        ("the states' recurrence s_i+1 = E_i s_i (banded forward substitution)", lambda: ig.propagate(E, s0)),
        ("outputs (Eqs. B1, B5, B9: tip, root moment from the inertia loads, shape samples, slope)",
         lambda: beam.outputs([prep], prep.t_out, q, qd, "fast")),
        ("summary (peaks, slope)", lambda: Result.summary.func(res)),
    ]
    total = best_cpu_ms(lambda: beam.simulate(ScenarioInputs(sc)).summary, reps)
    rows = [(name, best_cpu_ms(fn, reps)) for name, fn in parts]
    rows.insert(4, ("the pieces' series through the nodes and their checks (the rest of building the propagators)",
                    best_cpu_ms(lambda: propagators(exponents), reps) - rows[2][1] - rows[3][1]))
    kernels = sum(ms for name, ms in rows if name.startswith(("their exponentials", "the states' recurrence")))
    rows.append(("the rest: Python, state arrays, Result, caches cold when the stages run in one go",
                 total - sum(ms for name, ms in rows if name != BEAM_GRID)))
    out = [f"One Fig. 1 continuous-beam run: {len(grid.run)} steps ({len(grid.h)} distinct, {len(grid.pieces)} smooth "
           f"pieces), nu = {prep.nu} ({len(prep.active)} moving), {sum(len(c[0]) for c in calls)} exponentials, "
           f"{len(prep.t_out)} outputs; CPU ms, best of {reps}:", "",
           "| stage | CPU ms | share of the run |", "|---|---|---|"]
    out += [f"| {name} | {ms:.2f} | {'not in the run: shared' if name == BEAM_GRID else f'{100 * ms / total:.0f} %'} |"
            for name, ms in rows]
    out += [f"| whole run (model alone, with its summary) | {total:.2f} | 100 % |", "",
            f"The exponentials and the recurrence, the kernels a compiled language would speed up most, are "
            f"{kernels:.2f} ms ({100 * kernels / total:.0f} %) of the run; were they free, the run would take "
            f"{total - kernels:.2f} ms."]
    return "\n".join(out)


BATCH_BEGIN, BATCH_END = "<!-- batch_sizes:begin -->", "<!-- batch_sizes:end -->"


def batch_sizes(sizes=(1, 2, 4, 8, 16), reps: int = 10) -> str:
    """CPU per run of Fig. 1 runs that differ only in the spin rate, computed together in batches of
    each size (each model's ``simulate_batch``, with its summary), against the same runs one by one
    in the same loop."""
    from wispsim.inputs import ScenarioInputs
    from wispsim.models import beam, chain

    out = ["| runs in a batch | chain L = 5 m, CPU ms per run | continuous beam, CPU ms per run |", "|---|---|---|"]
    rows = {}
    for module, model in ((chain, "linear"), (beam, "continuum")):
        for size in sizes:
            scenarios = [wispsim.preset("fig1").with_overrides(
                {"model": model, "spin.omega_rad_s": [math.radians(0.25 + 1.75 * k / max(size - 1, 1)), 0.0, 0.0]})
                for k in range(size)]

            def batch():
                return [r.summary for r in module.simulate_batch([module.Prepared(ScenarioInputs(s)) for s in scenarios])]

            batch()
            best = min(cpu_timed(batch)[1] for _ in range(reps))
            rows.setdefault(size, {})[model] = best / size * 1e3
    for size, by in rows.items():
        base = rows[1]
        out.append(f"| {size} | {by['linear']:.2f} ({base['linear'] / by['linear']:.2f}x) | "
                   f"{by['continuum']:.2f} ({base['continuum'] / by['continuum']:.2f}x) |")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    out += ["", f"Best of {reps}; the factor is against a batch of one, the run alone; load average {load:.1f}."]
    return "\n".join(out)


def write_block(begin: str, end: str, text: str) -> None:
    doc = DOC.read_text(encoding="utf-8")
    new, n = re.subn(re.escape(begin) + ".*?" + re.escape(end), lambda _: f"{begin}\n{text}\n{end}", doc, flags=re.S)
    if n != 1:
        raise SystemExit(f"{DOC}: no {begin} ... {end} block to replace")
    DOC.write_text(new, encoding="utf-8")
    print(f"-> {DOC}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=64, help="scenarios per measurement (default 64)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--big", action="store_true", help="also a 50 x 50 grid on the workers")
    ap.add_argument("--write-docs", action="store_true")
    ap.add_argument("--breakdown", action="store_true", help="only: where one Fig. 1 run's CPU goes, chain and beam")
    ap.add_argument("--batches", action="store_true", help="only: CPU per run against the runs computed together")
    args = ap.parse_args()
    tables = {"batches": [(batch_sizes, BATCH_BEGIN, BATCH_END)],
              "breakdown": [(chain_breakdown, BREAK_BEGIN, BREAK_END), (beam_breakdown, BEAM_BREAK_BEGIN, BEAM_BREAK_END)]}
    for option, wanted in tables.items():
        if getattr(args, option):  # these tables alone
            for table, begin, end in wanted:
                text = table()
                print(text)
                if args.write_docs:
                    write_block(begin, end, text)
            return
    from distributed import Client

    lines = ["| what | chain L = 5 m | continuous beam |", "|---|---|---|"]
    res: dict[str, dict[str, str]] = {}
    specs = {m: sw.parse_spec(grid_spec(args.rows, m)) for m in MODELS}
    for m, spec in specs.items():
        sw.sweep(sw.parse_spec(grid_spec(4, m)), workers=0)  # warm caches (modal tables)
        wall, cpu, df = min((cpu_timed(lambda: sw.sweep(spec, workers=0)) for _ in range(3)), key=lambda r: r[1])
        assert (df["status"] == "ok").all()
        res.setdefault("in-process, scenarios per CPU-second (1 core, best of 3)", {})[m] = f"{spec.n_rows / cpu:.0f}"
        res.setdefault("in-process, CPU ms per scenario", {})[m] = f"{cpu / spec.n_rows * 1e3:.1f}"
        res.setdefault("rows against one-by-one simulate(), largest relative deviation (first 16 checked)", {})[m] = \
            f"{deviation_from_simulate(spec, df, 16):.0e}"
        one = [spec.scenario(r) for r in range(spec.n_rows)]  # the same scenarios
        _, cpu1, _ = cpu_timed(lambda: [wispsim.simulate(s).summary for s in one])  # each Result dropped once read
        res.setdefault("the same scenarios by simulate() one by one, CPU ms per scenario", {})[m] = \
            f"{cpu1 / len(one) * 1e3:.1f}"
        dash = sw.parse_spec(grid_spec(64, m))
        wall8, cpu8, _ = cpu_timed(lambda: sw.sweep(dash, workers=0))
        res.setdefault("dashboard 8 x 8 default sweep in-process, wall s / CPU s", {})[m] = f"{wall8:.2f} / {cpu8:.2f}"

    t0 = time.perf_counter()
    with sw.local_cluster(args.workers) as cluster, Client(cluster) as client:
        t_start = time.perf_counter() - t0
        for m, spec in specs.items():
            client.run(lambda m=m: sw.run_chunk(sw.parse_spec(grid_spec(1, m)).base, [(0, {})]))  # warm workers
            wall, cpu, df = cpu_timed(lambda: sw.sweep(spec, scheduler=client), client)
            assert (df["status"] == "ok").all()
            local = sw.sweep(spec, workers=0)
            key = f"Dask {args.workers} workers, scenarios per CPU-second (all processes)"
            res.setdefault(key, {})[m] = f"{spec.n_rows / cpu:.0f}"
            res.setdefault(f"Dask {args.workers} workers, scenarios per wall second", {})[m] = f"{spec.n_rows / wall:.0f}"
            res.setdefault("Dask rows against in-process rows, largest relative deviation", {})[m] = \
                f"{frame_deviation(df, local):.0e}"
            if args.big:
                big = sw.parse_spec(grid_spec(2500, m))
                wall50, cpu50, _ = cpu_timed(lambda: sw.sweep(big, scheduler=client), client)
                res.setdefault(f"50 x 50 grid on {args.workers} workers, wall s / CPU s (all processes)", {})[m] = \
                    f"{wall50:.1f} / {cpu50:.1f}"
    for what, by in res.items():
        lines.append(f"| {what} | {by.get('linear', '-')} | {by.get('continuum', '-')} |")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines.append("")
    lines.append(f"{args.rows} Fig. 1 scenarios per measurement; {os.cpu_count()} cores, load average "
                 f"{load:.1f} while measured; LocalCluster start {t_start:.1f} s (not in the figures).")
    text = "\n".join(lines)
    print(text)
    if args.write_docs:
        write_block(BEGIN, END, text)


if __name__ == "__main__":
    main()
