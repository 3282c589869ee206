"""The Sweep tab on a REAL Dask cluster: `dask scheduler` and `dask worker` subprocesses on loopback
(tests/dask_loopback.py), not a mock. The workers count the tasks they executed, so the tests see
that the work was done there; results must equal the in-process sweep's exactly (same unit of work).
"""

from __future__ import annotations

import asyncio
import importlib
import math
import sys
import threading
import time
from pathlib import Path

import pytest

import wispsim
from dask_loopback import LoopbackCluster, free_port
from wispsim import ScenarioError

APP = Path(__file__).resolve().parents[1] / "app"
if str(APP) not in sys.path:
    sys.path.insert(0, str(APP))

import sweep_view  # noqa: E402

sw = importlib.import_module("wispsim.sweep")


def short_fig1():
    return wispsim.preset("fig1").with_overrides({"deployment.hold_s": 60.0})


def view_on(address, nx, ny, selected=None):
    view = sweep_view.sweep_panel((selected if selected is not None else []).append, short_fig1, scheduler=address)
    view.x_n.value, view.y_n.value = nx, ny
    return view


def inprocess(spec):
    df = sw.sweep(spec, workers=0)
    return dict(zip(df["row"], df["root_moment_ratio"]))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with LoopbackCluster(tmp_path_factory.mktemp("dask"), n_workers=1) as c:
        yield c


def test_the_sweep_runs_on_the_worker_and_says_so(cluster):
    before = sum(cluster.executed().values())
    selected = []
    view = view_on(cluster.address, 3, 2, selected)
    assert "checking" in view.where_text() and view.count_max == sweep_view.MAX_COUNT_DASK
    spec = view.run_blocking()
    assert f"on Dask at {cluster.address}: 1 worker" in view.where.object
    assert f"on Dask at {cluster.address}" in view.status.object and "6 / 6 scenarios" in view.status.object
    data = view.source.data
    assert all(s == "ok" for s in data["status"])
    # the same run_chunk, in other chunks: the runs batched together differ, and with them BLAS's
    # rounding (measured 3e-15 relative)
    assert dict(zip(data["row"], data["ratio"])) == pytest.approx(inprocess(spec), rel=1e-12, abs=0)
    chunks = math.ceil(6 / min(sweep_view.DASK_CHUNK, math.ceil(6 / 4)))
    assert sum(cluster.executed().values()) - before == chunks  # counted by the worker itself
    view.select_row(5)  # a click still loads the cell's scenario
    assert selected and selected[0].to_dict()["deployment"] == spec.scenario(5).to_dict()["deployment"]
    # the cap on Dask is the heat map's, not the server's core
    view.x_n.value = view.y_n.value = 100
    assert view.make_spec().n_rows == sweep_view.MAX_ROWS_DASK
    view.x_n.value = 101
    with pytest.raises(ScenarioError, match=r"^x axis points: value 101 is out of range \(allowed 1\.\.100\)$"):
        view.make_spec()


def test_stop_and_results_as_they_come_through_the_button_handler(cluster):
    view = view_on(cluster.address, 16, 16)  # 256 cells: 11 chunks of at most 25, ~1 s of work on one worker
    seen = []
    real_refresh = view.refresh

    def refresh():
        real_refresh()
        seen.append(view.done)
        if view.done >= 16:
            view.stop()

    view.refresh = refresh
    asyncio.run(view._on_run_click())
    assert not view.running and view.run_button.disabled is False
    done = sum(s == "ok" for s in view.source.data["status"])
    assert 16 <= done < 256 and "stopped" in view.status.object
    assert 0 in seen and any(0 < d < 256 for d in seen)  # progress seen before the end


def test_a_scheduler_that_is_down_falls_back_to_in_process():
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    view = view_on(address, 2, 2)
    view.run_blocking()
    assert all(s == "ok" for s in view.source.data["status"])
    assert "in-process" in view.status.object and "error" not in view.status.object
    assert "did not answer" in view.where.object and f"at most {sweep_view.MAX_ROWS} cells" in view.where.object
    view.x_n.value = view.y_n.value = 60  # 3600 cells: fine on Dask, over the in-process cap
    with pytest.raises(ScenarioError, match="cap of 2500"):
        view.make_spec()


@pytest.mark.filterwarnings("ignore:sweep. a chunk:RuntimeWarning")  # the runner's note on each lost task
def test_a_scheduler_killed_mid_sweep_stops_with_the_finished_cells_kept(tmp_path):
    with LoopbackCluster(tmp_path, n_workers=1) as c:
        view = view_on(c.address, 10, 10)  # 100 cells in chunks of 25
        spec = view.start()
        worker = threading.Thread(target=view.compute, args=(spec,))
        worker.start()
        deadline = time.time() + 120
        while view.done == 0 and view.running and time.time() < deadline:
            time.sleep(0.02)
        c.kill_scheduler()
        worker.join(timeout=120)
        assert not worker.is_alive()
        view.refresh()
    data = view.source.data
    ok = [r for r, s in zip(data["row"], data["status"]) if s == "ok"]
    not_run = [r for r, s in zip(data["row"], data["status"]) if s == "not run"]
    assert 0 < len(ok) < 100 and len(ok) + len(not_run) == 100, (len(ok), len(not_run))
    want = inprocess(spec)
    assert [data["ratio"][r] for r in ok] == [want[r] for r in ok]  # the finished cells, intact
    assert "went away" in view.status.object and f"the {len(ok)} finished cells are kept" in view.status.object
    assert "in-process" in view.where.object
    view.x_n.value = view.y_n.value = 2
    view.run_blocking()  # the next run: in-process (the scheduler is gone), complete
    assert all(s == "ok" for s in view.source.data["status"]) and "in-process" in view.status.object
