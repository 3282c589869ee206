"""The runs' solver in worker processes (app/solver_pool.py): a run streamed from a worker is the
run the server's own threads give, bit for bit (the solver is deterministic); failures come back as
the exceptions the session reports; a superseded run is dropped in its worker; a session's runs go
to a worker once it is warm, and are solved in the server before."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import wispsim
from wispsim import ScenarioError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "app"))
import solver_pool  # noqa: E402
import state as app_state  # noqa: E402

FIELDS = ("t", "length", "tip_x", "tip_y", "root_moment_1", "root_moment_2", "x_particles", "y_particles")


@pytest.fixture(scope="module")
def pool():
    p = solver_pool.SolverProcesses(1)
    deadline = time.monotonic() + 120
    while not p._is_warm(0):
        assert time.monotonic() < deadline, "the worker did not start"
        time.sleep(0.1)
    yield p
    p.shutdown()


def _scenario(omega1=0.02, **over):
    return wispsim.preset("fig1").with_overrides({"spin.omega_rad_s": [omega1, 0.0, 0.0], **over})


async def _all_windows(run):
    windows, asks = [], 0
    while True:
        got, ended = await run.advance()
        windows += got
        asks += 1
        if ended:
            return windows, asks


def test_a_run_from_a_worker_is_the_run_made_here(pool):
    scn = _scenario()
    here = wispsim.concat_results([part for _, part in wispsim.simulate_stream(scn, chunk_points=300)])
    run = pool.run(scn.to_json(), 10.0, 300)
    windows, asks = asyncio.run(_all_windows(run))
    there = wispsim.concat_results([part for _, part in windows])
    assert asks == 1  # one ask per push: the whole Fig. 1 run within 10 s
    assert windows[-1][0] == 1.0 and [p for p, _ in windows] == sorted(p for p, _ in windows)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(there, name), getattr(here, name), err_msg=name)
    assert there.summary["peak_root_moment_Nm"] == here.summary["peak_root_moment_Nm"]
    assert pool._runs == [0] and not run.open


def test_a_run_is_pushed_in_windows_when_asked_often(pool):
    """A push interval of 0: every window is its own ask (a long run streams to the views)."""
    run = pool.run(_scenario().to_json(), 0.0, 300)
    windows, asks = asyncio.run(_all_windows(run))
    assert asks == len(windows) > 1


def test_a_superseded_run_is_dropped_in_its_worker(pool):
    run = pool.run(_scenario(omega1=0.03).to_json(), 0.0, 300)
    asyncio.run(run.advance())
    assert pool._runs == [1]
    run.close()
    assert pool._runs == [0]
    assert pool._workers[0].submit(len, solver_pool._live).result(timeout=30) == 0  # the worker's module


def test_failures_come_back_as_the_session_reports_them(pool):
    raw = json.loads(_scenario().to_json())
    raw["chain"]["modes"] = -4
    run = pool.run(json.dumps(raw), 10.0, 300)
    with pytest.raises(ScenarioError) as err:
        asyncio.run(run.advance())
    assert err.value.errors and err.value.errors[0][0] == "chain.modes"
    assert pool._runs == [0]


def test_runs_go_to_the_worker_once_it_is_warm(pool, monkeypatch):
    """An AppState's run from the event loop: the worker's result equals run_sync's; before the
    worker is warm, and for a paper preset, the run is made in the server."""
    monkeypatch.setattr(app_state, "_solver", pool)
    s = app_state.AppState()
    s.omega1_deg_s = 1.3
    assert app_state._remote_run(s.current_scenario()) is not None
    assert app_state._remote_run(wispsim.preset("fig1")) is None
    asyncio.run(s.run())
    remote = s.result
    s.run_sync()
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(remote, name), getattr(s.result, name), err_msg=name)
    monkeypatch.setattr(pool, "_warm", [asyncio.Future(loop=asyncio.new_event_loop())])
    assert app_state._remote_run(s.current_scenario()) is None


def test_shutdown_stops_a_busy_worker_and_leaves_no_executor_thread_behind():
    """The server's exit (``docker stop``) must not leave an executor's thread running into the
    interpreter's exit hook, which then writes to the pipe that thread closes (a traceback in the
    log): shutdown ends the workers, even one in the middle of a task, and joins those threads."""
    p = solver_pool.SolverProcesses(1)
    busy = p._workers[0].submit(time.sleep, 120)  # queued behind the warm-up: a long task under way
    deadline = time.monotonic() + 120
    while not busy.running():
        assert time.monotonic() < deadline, "the worker did not start its task"
        time.sleep(0.05)
    processes, thread = list(p._workers[0]._processes.values()), p._workers[0]._executor_manager_thread
    assert processes and thread.is_alive()
    p.shutdown()
    assert not any(proc.is_alive() for proc in processes) and not thread.is_alive()
