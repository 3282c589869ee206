"""Running a sweep: the unit of work (a chunk of scenarios), the in-process and Dask back ends, resume.

Dask tasks are CHUNKS of scenarios (``run_chunk``, importable on any worker that has ``wispsim``
installed), so the per-task overhead is paid once per chunk.
"""

from __future__ import annotations

import itertools
import math
import os
import warnings
from typing import Any, Callable, Iterator

import numpy as np

from ..scenario import Scenario, ScenarioError
from ..simulate import BATCH_RUNS, simulate_batch
from .sinks import open_sink
from .spec import MAX_SWEEP_ROWS, METRIC_COLUMNS, SweepSpec, build_scenario, load_spec
from .table import frame

AUTO_DASK_ROWS = 2_000  # with neither scheduler nor workers given, larger sweeps start a LocalCluster
MAX_CHUNK = 250  # scenarios per chunk (Dask task / write unit), at most
MAX_ERROR_CHARS = 2_000


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".replace("\r", " ").replace("\n", " ")
    return text[:MAX_ERROR_CHARS]


def checked_base(base: dict | Scenario) -> dict | Scenario:
    """The base as a Scenario, validated once (each row then checks only the fields it changes), or
    the data itself if the validator rejects it (every row then reports the base's errors)."""
    if isinstance(base, Scenario):
        return base
    try:
        return Scenario.from_dict(base)
    except ScenarioError:
        return base


def run_chunk(base: dict | Scenario, items: list[tuple[int, dict]]) -> list[dict]:
    """Build, validate and simulate a chunk of scenarios: one result record per (row, overrides).

    The Dask task and the in-process unit of work (same code: a chunk gives the same floats on either;
    the back ends chunk a sweep differently, and a row batched with other rows agrees to round-off,
    docs/sweeps.md "Throughput"). The
    scenarios go to ``simulate_batch`` together (those that differ only in the spin are computed as
    one batch), without the continuous beam that ``simulate`` also runs on a chain's scenario for
    its discretization-error keys (the table has no such column; it halves a chain row's cost). A
    rejected or failing scenario gives a record with status "error"; nothing raises.
    """
    base = checked_base(base)
    scenarios: list = []
    for _, overrides in items:
        try:
            scenarios.append(build_scenario(base, overrides))
        except Exception as exc:  # recorded per scenario: the sweep goes on
            scenarios.append(exc)
    with np.errstate(over="ignore", invalid="ignore"):  # a divergence is reported as an error row
        built = [i for i, sc in enumerate(scenarios) if not isinstance(sc, Exception)]
        results = dict(zip(built, simulate_batch([scenarios[i] for i in built], beam_peaks=False)))
    return [_record(row, results.get(i, scenarios[i])) for i, (row, _) in enumerate(items)]


def _record(row: int, outcome) -> dict:
    """A row's record from its Result's summary, or from the exception that stopped it."""
    rec: dict = {"row": int(row)}
    if not isinstance(outcome, Exception):
        try:
            s = outcome.summary
            rec.update({c: float(s[c]) for c in METRIC_COLUMNS}, linear_valid=bool(s["linear_valid"]),
                       deployment_duration_s=float(s["deployment_duration_s"]), status="ok", error="")
            return rec
        except Exception as exc:  # recorded per scenario: the sweep goes on
            outcome = exc
    rec.update({c: None for c in METRIC_COLUMNS}, linear_valid=None, deployment_duration_s=None,
               status="error", error=_error_text(outcome))
    return rec


def _chunks(seq: list, size: int) -> list[list]:
    return [seq[i : i + size] for i in range(0, len(seq), size)]


def _run_inprocess(spec: SweepSpec, todo: list[int], chunk_size: int | None) -> Iterator[tuple[list, Any]]:
    size = chunk_size or max(2 * BATCH_RUNS, min(100, math.ceil(len(todo) / 100)))  # at least two batches
    base = checked_base(spec.base)  # once for the whole sweep
    for rows in _chunks(todo, size):
        yield rows, run_chunk(base, [(r, spec.overrides(r)) for r in rows])


def local_cluster(n_workers: int | None = None, **kwargs):
    """A ``LocalCluster`` for sweeps: N single-threaded worker processes, no dashboard (the
    workers import wispsim, which keeps their freed memory for reuse: ``wispsim.allocator``, also
    under the nanny's MALLOC_TRIM_THRESHOLD_). Use it as a context manager."""
    from distributed import LocalCluster

    # no dashboard; the scheduler's small HTTP server (health, metrics) on a free port, not 8787
    opts = dict(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                scheduler_kwargs={"dashboard_address": ":0"})
    return LocalCluster(**{**opts, **kwargs})


def _run_dask(spec: SweepSpec, todo: list[int], scheduler, workers: int | None,
              chunk_size: int | None) -> Iterator[tuple[list, Any]]:
    import contextlib

    from distributed import Client, as_completed

    with contextlib.ExitStack() as stack:
        if isinstance(scheduler, Client):
            client = scheduler
        elif scheduler:
            client = stack.enter_context(Client(scheduler))
        else:
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(Client(cluster))
        nthreads = max(1, sum(client.nthreads().values()))
        size = chunk_size or max(1, min(MAX_CHUNK, math.ceil(len(todo) / (4 * nthreads))))
        pending = iter(_chunks(todo, size))
        futures: dict = {}
        ac = as_completed(loop=client.loop)  # this client's, not the process's default one

        def submit(rows):
            fut = client.submit(run_chunk, spec.base, [(r, spec.overrides(r)) for r in rows], pure=False)
            futures[fut] = rows
            ac.add(fut)

        try:
            for rows in itertools.islice(pending, 2 * nthreads + 2):  # a bounded window in flight
                submit(rows)
            for fut in ac:
                rows = futures.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # the task itself failed (worker lost, ...): rows not run
                    result = exc
                yield rows, result
                nxt = next(pending, None)
                if nxt is not None:
                    submit(nxt)
        finally:
            if futures:
                client.cancel(list(futures))


def check_workers(workers) -> None:
    """Refuse a worker count other than None (automatic), 0 (in-process) or N >= 1 (a LocalCluster of
    N workers), before anything is written or started: ``LocalCluster(n_workers=-1)`` never returns."""
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 0):
        raise ValueError(f"--workers: value {workers!r} is not an integer >= 0 (0: in-process; N: N worker processes)")


def _choose_backend(n_todo: int, scheduler, workers):
    if scheduler:
        return "dask", None
    if workers is not None:
        return ("inprocess", None) if workers == 0 else ("dask", workers)
    cpus = os.cpu_count() or 1
    if n_todo > AUTO_DASK_ROWS and cpus > 1:
        return "dask", cpus
    return "inprocess", None



def sweep(spec, scheduler=None, workers: int | None = None, out=None, resume: bool = False,
          progress: Callable[[int, int], Any] | None = None, cap: int = MAX_SWEEP_ROWS,
          chunk_size: int | None = None, on_chunk: Callable[[list[dict]], Any] | None = None):
    """Run a sweep; return a pandas DataFrame, one row per scenario, sorted by ``row``.

    spec: a dict (the JSON spec), a path to a spec file, or a SweepSpec.
    scheduler: a Dask scheduler address ("tcp://host:8786") or a ``distributed.Client``.
    workers: 0 runs in-process; N >= 1 starts a ``LocalCluster`` of N single-threaded worker processes.
        With neither, sweeps of up to AUTO_DASK_ROWS rows run in-process, larger ones on a LocalCluster.
    out: ``.csv`` or ``.parquet`` path, written incrementally per chunk. An existing ``out`` is refused
        unless ``resume``; with ``resume`` its finished rows (ok or error) are kept and not re-run.
    progress: ``progress(done, total)`` after each chunk (in the calling thread); return False to stop
        early (the DataFrame then holds the rows finished so far).
    cap: the largest number of rows accepted.
    chunk_size: scenarios per chunk (default in-process: ~1 % of the sweep, at least 2 x BATCH_RUNS so
        that rows of one deployment run as batches; on Dask ~1/4 per worker).
    on_chunk: ``on_chunk(records)`` with each finished chunk's row records (dicts keyed by column), in
        the calling thread, before ``progress`` (live views).

    ``df.attrs``: spec_hash, rows_total, rows_resumed, rows_run, rows_not_run (chunks whose Dask task
    failed or that were stopped; they are not written, so a resume runs them).
    """
    spec = load_spec(spec, cap=cap)
    records, attrs = sweep_records(spec, scheduler, workers, out, resume, progress, chunk_size, on_chunk)
    df = frame(spec, records)
    df.attrs.update(attrs)
    return df


def sweep_records(spec: SweepSpec, scheduler=None, workers: int | None = None, out=None, resume: bool = False,
                  progress: Callable[[int, int], Any] | None = None, chunk_size: int | None = None,
                  on_chunk: Callable[[list[dict]], Any] | None = None) -> tuple[list[dict], dict]:
    """``sweep`` without the DataFrame (for callers that read a few rows, as ``limit`` does):
    (the row records sorted by row, the attrs ``sweep`` puts on its DataFrame)."""
    if chunk_size is not None and (not isinstance(chunk_size, int) or chunk_size < 1):
        raise ValueError(f"chunk_size: value {chunk_size!r} must be an integer >= 1")
    check_workers(workers)
    sink, done = (None, {}) if out is None else open_sink(out, spec, resume)
    done = {r: rec for r, rec in done.items() if 0 <= r < spec.n_rows}
    records: dict[int, dict] = dict(done)
    todo = [r for r in range(spec.n_rows) if r not in done]
    total = spec.n_rows
    not_run = 0
    stopped = False
    if progress is not None and progress(len(records), total) is False:
        stopped = True
    if todo and not stopped:
        backend, nworkers = _choose_backend(len(todo), scheduler, workers)
        runs = (_run_inprocess(spec, todo, chunk_size) if backend == "inprocess"
                else _run_dask(spec, todo, scheduler, nworkers, chunk_size))
        try:
            for rows, result in runs:
                if isinstance(result, BaseException):
                    not_run += len(rows)
                    warnings.warn(f"sweep: a chunk of {len(rows)} scenarios failed as a task and was not "
                                  f"written ({_error_text(result)}); rerun with resume to retry it",
                                  RuntimeWarning, stacklevel=3)
                    for r in rows:
                        records[r] = {"row": r, **{c: None for c in METRIC_COLUMNS}, "linear_valid": None,
                                      "deployment_duration_s": None, "status": "error",
                                      "error": "not run: the task failed: " + _error_text(result)}
                    continue
                for rec in result:
                    rec.update(spec.axis_columns(rec["row"]), spec_hash=spec.hash)
                if sink is not None:
                    sink.write(result)
                records.update((rec["row"], rec) for rec in result)
                if on_chunk is not None:
                    on_chunk(result)
                if progress is not None and progress(len(records), total) is False:
                    stopped = True
                    break
        finally:
            runs.close()
    attrs = dict(spec_hash=spec.hash, rows_total=total, rows_resumed=len(done),
                 rows_run=len(records) - len(done) - not_run, rows_not_run=total - len(records) + not_run)
    return sorted(records.values(), key=lambda r: r["row"]), attrs

