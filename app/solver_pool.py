"""The runs' solver in worker processes of their own (the dashboard server's, app_hooks.py).

In the server's threads the solver shared the interpreter lock with the event loop, which
serialises every session's updates: in the load test (benchmarks/load_test.py, 20 sessions) the
solver held it for about a third of the server's time (sampled with py-spy), and each session's
update waited for it. Here a run streams from a worker process: the loop asks the run's worker
for the windows due next (``advance``) and publishes them; the worker keeps the run's generator
between asks, so a run stays in one worker. Spawned, not forked: forking a threaded server is
unsafe.

This module is imported by the workers: only wispsim, no panel.
"""

from __future__ import annotations

import asyncio
import itertools
import multiprocessing
import pickle
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

# ---- in a worker process ------------------------------------------------------------------------
_live: dict = {}  # run id -> the run's window generator


class RunFailed(Exception):
    """A run's exception that does not cross processes as it is: what it said."""

    def __init__(self, detail: str):
        super().__init__(detail)
        self.detail = detail


def _portable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any exception that does not round-trip
        return RunFailed(repr(exc))


def advance(run_id: int, push_interval_s: float, scenario_json: str | None = None, chunk_points: int = 300):
    """The run's windows from here until a push to the views is due (``push_interval_s`` of solving)
    or the run ends: (list of (progress, partial Result), ended). ``scenario_json`` starts the run."""
    try:
        if scenario_json is not None:
            from wispsim import Scenario, simulate_stream

            _live[run_id] = iter(simulate_stream(Scenario.from_json(scenario_json), chunk_points=chunk_points))
        it = _live[run_id]
        windows, t0 = [], time.perf_counter()
        for progress, part in it:
            windows.append((progress, part))
            if progress < 1.0 and time.perf_counter() - t0 >= push_interval_s:
                return windows, False
        _live.pop(run_id, None)
        return windows, True
    except Exception as exc:  # noqa: BLE001 - sent back to the session that asked
        _live.pop(run_id, None)
        raise _portable(exc) from None


def close(run_id: int) -> None:
    it = _live.pop(run_id, None)
    if it is not None:
        it.close()


def warm() -> None:
    """Import and run the solver once (its first run in a process is several times slower)."""
    import wispsim

    scn = wispsim.preset("fig1").with_overrides({"spin.omega_rad_s": [0.02, 0.0, 0.0]})
    for _ in wispsim.simulate_stream(scn):
        pass


# ---- in the server ------------------------------------------------------------------------------
class SolverProcesses:
    """``n`` single-process executors; a run goes to the warm one with the fewest runs under way.

    A worker is warm once it has imported and run the solver (``warm``): starting one took 2-4 s
    on a loaded machine, and runs asked for meanwhile are solved in the server (``run`` is None)."""

    def __init__(self, n: int):
        self._ctx = multiprocessing.get_context("spawn")
        self._workers, self._warm = [], []
        for _ in range(n):
            self._add()
        self._runs = [0] * n
        self._ids = itertools.count()

    def _add(self, i: int | None = None) -> None:
        worker = ProcessPoolExecutor(max_workers=1, mp_context=self._ctx)
        warming = worker.submit(warm)
        if i is None:
            self._workers.append(worker)
            self._warm.append(warming)
        else:
            self._workers[i], self._warm[i] = worker, warming

    def _is_warm(self, i: int) -> bool:
        f = self._warm[i]
        return f.done() and not f.cancelled() and f.exception() is None

    def run(self, scenario_json: str, push_interval_s: float, chunk_points: int) -> "RemoteRun | None":
        warm_ones = [i for i in range(len(self._workers)) if self._is_warm(i)]
        if not warm_ones:
            return None
        i = min(warm_ones, key=self._runs.__getitem__)
        return RemoteRun(self, i, next(self._ids), scenario_json, push_interval_s, chunk_points)

    def shutdown(self) -> None:
        """Stop the workers at once and wait for each executor's thread. A thread left running
        (``wait=False``) closes its wake-up pipe while the interpreter's exit hook for executors
        writes to it (concurrent.futures, Python 3.11): an OSError traceback in the server's log
        at some `docker stop`s. The workers are terminated first, so no run under way (a nonlinear
        window can take seconds) holds the stop up."""
        for w in self._workers:
            for process in list((getattr(w, "_processes", None) or {}).values()):
                process.terminate()
            w.shutdown(wait=True, cancel_futures=True)


class RemoteRun:
    """One run in a worker process; ``await advance()`` -> (windows, ended)."""

    def __init__(self, pool: SolverProcesses, i: int, run_id: int, scenario_json: str, push_interval_s: float,
                 chunk_points: int):
        self.pool, self.i, self.run_id = pool, i, run_id
        self._start = scenario_json
        self.push_interval_s, self.chunk_points = push_interval_s, chunk_points
        self.open = True
        pool._runs[i] += 1

    async def advance(self):
        from wispsim import SimulationError

        start, self._start = self._start, None
        worker = self.pool._workers[self.i]
        try:
            windows, ended = await asyncio.get_running_loop().run_in_executor(
                worker, advance, self.run_id, self.push_interval_s, start, self.chunk_points)
        except BrokenProcessPool:
            if self.pool._workers[self.i] is worker:
                self.pool._add(self.i)
            self._done()
            raise SimulationError("the solver's worker process stopped (out of memory?); try again") from None
        except RunFailed as exc:
            self._done()
            raise RuntimeError(exc.detail) from None
        except BaseException:  # cancelled: the worker may still hold the run
            self.close()
            raise
        if ended:
            self._done()
        return windows, ended

    def close(self) -> None:
        """Drop a run that will not be asked again (superseded)."""
        if self.open:
            self._done()
            try:
                self.pool._workers[self.i].submit(close, self.run_id)
            except RuntimeError:  # the executor is shut down or broken: the run went with it
                pass

    def _done(self) -> None:
        if self.open:
            self.open = False
            self.pool._runs[self.i] -= 1
