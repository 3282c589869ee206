"""The Sweep tab of a `panel serve app` whose WISPSIM_DASK_SCHEDULER names a real Dask scheduler
with one worker on loopback (tests/dask_loopback.py), in headless Chromium: the tab says where it
runs, the sweep runs on the worker (it counts the tasks itself), and the heat map is drawn."""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path

import pytest
from conftest import AppPage, _free_port, _require_chromium
from dask_loopback import LoopbackCluster
from harness import start_server, wait_live
from process_group import stop_group
from test_dashboard import _png_colours

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "app"))
import sweep_view  # noqa: E402

pytestmark = pytest.mark.browser
sw = importlib.import_module("wispsim.sweep")
TIMEOUT_MS = 90_000  # a hang detector
HEATMAP_JS = """() => { for (const v of Bokeh.index.all_views())
  if (v.model.type === 'Figure' && v.model.title && String(v.model.title.text).startsWith('Peak M / allowable'))
    return v.el;
  return null; }"""


@pytest.fixture(scope="module")
def dask_server(tmp_path_factory):
    _require_chromium()
    work = tmp_path_factory.mktemp("dask-server")
    with LoopbackCluster(work / "dask", n_workers=1) as cluster:
        port = _free_port()
        log = work / "panel.log"
        proc = start_server(port, log, {"WISPSIM_DASK_SCHEDULER": cluster.address,
                                        "WISPSIM_LIBRARY": str(work / "library.sqlite3")})
        try:
            wait_live(proc, port, log, 90)
            yield {"url": f"http://127.0.0.1:{port}/app", "cluster": cluster, "log": log}
        except RuntimeError as exc:
            pytest.fail(str(exc))
        finally:
            stop_group(proc)


def test_the_sweep_tab_runs_on_dask_says_so_and_draws_the_heat_map(page, dask_server, artifacts):
    cluster = dask_server["cluster"]
    app = AppPage(page, dask_server["url"]).open()
    before = sum(cluster.executed().values())
    page.get_by_text("Sweep", exact=True).first.click()
    page.locator(".ws-sweep-where", has_text=f"on Dask at {cluster.address}: 1 worker").first.wait_for(
        timeout=TIMEOUT_MS)
    page.get_by_role("button", name="Run sweep").first.click()
    page.get_by_text("64 / 64 scenarios in").first.wait_for(timeout=TIMEOUT_MS)
    status = page.get_by_text("64 / 64 scenarios in").first.inner_text()
    assert f"on Dask at {cluster.address}" in status
    (artifacts / "sweep-dask.txt").write_text(status + "\n")  # the throughput seen from the page
    executed = sum(cluster.executed().values()) - before
    assert executed == math.ceil(64 / min(sweep_view.DASK_CHUNK, math.ceil(64 / 4)))  # on the worker
    # the cells in the browser are the in-process sweep's numbers (fig1, the tab's default grid)
    cells = app.source("sweep_cells")
    view = sweep_view.sweep_panel(lambda s: None, scheduler="")
    want = sw.sweep(view.make_spec(), workers=0)
    assert cells["ratio"] == pytest.approx(list(want["root_moment_ratio"]), rel=1e-12)
    assert min(cells["ratio"]) < 1.0 < max(cells["ratio"]) and app.source("sweep_boundary")["xs"]
    # the heat map is on screen and painted: its figure's pixels hold the palette, not a blank canvas
    heatmap = page.evaluate_handle(HEATMAP_JS).as_element()
    assert heatmap is not None and heatmap.is_visible()
    shot = dask_server["log"].parent / "heatmap.png"
    heatmap.screenshot(path=str(shot))
    assert _png_colours(shot) > 30
    assert app.errors() == [], app.errors()
