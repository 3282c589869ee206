"""The Sweep view's logic without a browser: spec from the widgets, cells, contour, click -> scenario."""

from __future__ import annotations

import asyncio
import importlib
import math
import sys
from pathlib import Path

import pytest

import wispsim
from wispsim import ScenarioError

APP = Path(__file__).resolve().parents[1] / "app"
if str(APP) not in sys.path:
    sys.path.insert(0, str(APP))

import sweep_view  # noqa: E402  (the app's own module: an import error must fail, not skip)
sw = importlib.import_module("wispsim.sweep")
sweep_run = importlib.import_module("wispsim.sweep.run")  # where the runners look up run_chunk


def short_fig1():
    return wispsim.preset("fig1").with_overrides({"deployment.hold_s": 60.0})


def small_view(selected, nx=3, ny=2):
    view = sweep_view.sweep_panel(selected.append, short_fig1, scheduler="")  # in-process
    view.x_n.value, view.y_n.value = nx, ny
    return view


def test_defaults_are_duration_by_spin_rate_for_fig1():
    view = sweep_view.sweep_panel(lambda s: None)
    assert view.x_axis.value == "Deployment duration" and view.y_axis.value == "Spin rate |ω|"
    # fig1 uses the paper profile, which cannot last longer than t_max_s = 1500 s
    assert (view.x_lo.value, view.x_hi.value) == (100.0, 1500.0)
    assert (view.y_lo.value, view.y_hi.value) == (0.25, 3.0)
    assert view.x_n.value == view.y_n.value == 8
    spec = view.make_spec()
    assert spec.fields == ["deployment.duration_s", "spin.rate_deg_s"] and spec.n_rows == 64
    smooth = sweep_view.sweep_panel(lambda s: None, lambda: wispsim.preset("fig1").with_overrides(
        {"deployment.profile": "smooth"}))
    assert (smooth.x_lo.value, smooth.x_hi.value) == (100.0, 2000.0)
    view.y_axis.value = "Spin-axis tilt ω₃/|ω|"  # choosing an axis loads its default range
    assert (view.y_lo.value, view.y_hi.value) == (0.0, 0.5) and view.y_lo.label == "from"


def test_run_fills_the_maps_and_a_click_selects_that_scenario():
    selected = []
    view = small_view(selected)
    spec = view.run_blocking()
    data = view.source.data
    assert len(data["row"]) == 6 and all(s == "ok" for s in data["status"])
    assert view.progress.value == 100 and "6 / 6 scenarios" in view.status.object
    df = sw.sweep(spec, workers=0)
    assert list(data["ratio"]) == list(df["root_moment_ratio"])
    assert list(data["deflection"]) == list(df["peak_tip_deflection_m"])
    # cells tile the plane: neighbours share edges; x is the first axis
    assert data["right"][0] == pytest.approx(data["left"][2]) and data["x"][0] < data["x"][2]
    assert data["top"][0] == pytest.approx(data["bottom"][1])
    view.select_row(4)
    assert len(selected) == 1
    expected = spec.scenario(4).to_dict()
    got = selected[0].to_dict()
    assert got.pop("name") == "fig1 · duration_s 1500 · rate_deg_s 0.25" and expected.pop("name") == "fig1"
    # described by the cell first: fig1's own description ("spin 1 deg/s") is not this cell's
    base_text = expected.pop("description")
    assert got.pop("description") == f"fig1 · duration_s 1500 · rate_deg_s 0.25. The base: {base_text}"
    assert got == expected  # the cell's scenario, exactly (named after the cell)
    ov = spec.overrides(4)
    assert selected[0].deployment["duration_s"] == ov["deployment.duration_s"]
    assert math.hypot(*selected[0].spin["omega_rad_s"]) == pytest.approx(ov["spin.rate_deg_s"] * math.pi / 180)


def test_contour_of_ratio_one_and_failed_cells():
    # allowable swept over 5..50 N m: the 1.0 contour of M/allowable crosses the grid
    selected = []
    view = small_view(selected, nx=3, ny=3)
    view.y_axis.value = "Allowable root moment"
    view.y_lo.value, view.y_hi.value = 5.0, 60.0
    view.run_blocking()
    data = view.source.data
    assert min(data["ratio"]) < 1.0 < max(data["ratio"])
    assert view.contour.data["xs"] and len(view.contour.data["xs"][0]) >= 2
    assert "over the allowable" in view.status.object
    # a failing cell: durations past t_max_s are refused by the validator -> grey cell with the error
    view.x_hi.value = 1800.0
    view.y_axis.value = "Spin rate |ω|"
    view.run_blocking()
    data = view.source.data
    bad = [i for i, s in enumerate(data["status"]) if s == "error"]
    assert bad and all(math.isnan(data["ratio"][i]) for i in bad)
    assert "deployment.duration_s" in data["error"][bad[0]] and "failed" in view.status.object
    n = len(selected)
    view.select_row(int(data["row"][bad[0]]))  # clicking an invalid cell selects nothing
    assert len(selected) == n and "not a valid scenario" in view.status.object


def test_bad_inputs_and_the_cap_are_reported_not_raised():
    view = small_view([])
    view.y_axis.value = view.x_axis.value
    with pytest.raises(ScenarioError, match="two different axes"):
        view.make_spec()
    asyncio.run(view._on_run_click())  # the button handler shows the error instead
    assert "Cannot run" in view.status.object and not view.running
    view.y_axis.value = "Spin rate |ω|"
    view.x_n.value = view.y_n.value = 50
    spec = view.make_spec()
    assert spec.n_rows == 2500 == sweep_view.MAX_ROWS
    view.x_lo.value = -5.0  # a scenario value the validator refuses: failed rows, not an exception
    view.x_n.value, view.y_n.value = 2, 1
    view.run_blocking()
    assert view.source.data["status"][0] == "error"


def test_async_run_updates_progress_and_can_be_stopped(monkeypatch):
    import time

    real_chunk = sweep_run.run_chunk

    def slow_chunk(base, items):  # 0.3 s per chunk (of 16 rows: two batches), so the 0.25 s poll sees it part-way
        time.sleep(0.3)
        return real_chunk(base, items)

    monkeypatch.setattr(sweep_run, "run_chunk", slow_chunk)
    view = small_view([], nx=6, ny=8)  # three chunks
    seen = []
    real_refresh = view.refresh

    def refresh():
        real_refresh()
        seen.append(view.progress.value)
        if view.done >= 2:
            view.stop()

    view.refresh = refresh
    asyncio.run(view._on_run_click())
    assert not view.running and view.run_button.disabled is False
    assert seen[-1] < 100 and "stopped" in view.status.object  # stopped part-way
    assert 0 < sum(s == "ok" for s in view.source.data["status"]) < 48
    assert view.__panel__() is view.__panel__()  # one layout per view


def test_the_default_grid_shows_the_boundary_and_zoom_narrows_to_it():
    # fig1's default 8 x 8 grid (100..1500 s x 0.25..3 deg/s) reaches the allowable
    view = sweep_view.sweep_panel(lambda s: None, short_fig1, scheduler="")
    spec = view.run_blocking()
    ratio = view.source.data["ratio"]
    assert min(ratio) < 1.0 < max(ratio)
    lines = view.contour.data
    assert lines["xs"] and "in-process" in view.where.object
    # every contour vertex lies between two grid nodes whose directly simulated M / allowable
    # straddle 1.0 (the nodes' values come from simulate(), not from the view)
    gx, gy = spec.grid
    direct = lambda x, y: wispsim.simulate(sw.build_scenario(spec.base, {spec.fields[0]: x, spec.fields[1]: y})
                                           ).summary["root_moment_ratio"]
    x, y = lines["xs"][0][len(lines["xs"][0]) // 2], lines["ys"][0][len(lines["ys"][0]) // 2]
    if x in gx:  # a vertex on a vertical grid line: bracketed along y
        j = max(k for k in range(len(gy)) if gy[k] <= y)
        a, b = direct(x, gy[j]), direct(x, gy[min(j + 1, len(gy) - 1)])
    else:
        i = max(k for k in range(len(gx)) if gx[k] <= x)
        a, b = direct(gx[i], y), direct(gx[min(i + 1, len(gx) - 1)], y)
    assert min(a, b) <= 1.0 <= max(a, b)
    # a margin moves the line to M = allowable x margin
    view.margin.value = 0.5
    assert view.contour.data["xs"] != lines["xs"] and "over allowable × 0.5" in view.status.object
    view.margin.value = 1.0
    (x0, x1), (y0, y1) = sweep_view.boundary_ranges(spec, view.contour.data)
    assert view.zoom_to_boundary()
    assert (view.x_lo.value, view.x_hi.value, view.y_lo.value, view.y_hi.value) == (x0, x1, y0, y1)
    assert x1 - x0 < gx[-1] - gx[0]  # narrower than the sweep it came from
    xs = [v for seg in lines["xs"] for v in seg]
    assert x0 <= min(xs) and max(xs) <= x1
    zoomed = view.run_blocking()
    assert zoomed.grid[0][0] == x0 and view.contour.data["xs"]  # the boundary is still on the zoomed grid
    view.margin.value = 5.0  # no cell reaches 5 x the allowable (the largest margin): nothing to zoom to, and why
    assert not view.zoom_to_boundary() and "not on this grid" in view.status.object


def test_points_and_a_margin_outside_their_range_are_explained_and_the_boundary_kept():
    """The boxes take any number (the browser's bounded spinner dropped one outside its bounds
    silently); points beyond 1..MAX_COUNT and a margin beyond MARGIN_RANGE are refused by name."""
    view = small_view([])
    view.run_blocking()
    lines = view.contour.data
    for box, name in ((view.x_n, "x"), (view.y_n, "y")):
        for n in (0, sweep_view.MAX_COUNT + 1):
            box.value = n
            with pytest.raises(ScenarioError, match=rf"{name} axis points: value {n} is out of range "
                                                    rf"\(allowed 1\.\.{sweep_view.MAX_COUNT}\)"):
                view.make_spec()
            asyncio.run(view._on_run_click())
            assert f"Cannot run: {name} axis points: value {n}" in view.status.object and not view.running
        box.value = sweep_view.MAX_COUNT
        view.make_spec()
        box.value = 2
    view.margin.value = 0.0
    assert "× 0.0: out of range (allowed 0.05..5); the boundary drawn is × 1" in view.status.object
    assert view.contour.data is lines and view.level == 1.0
    assert not view.zoom_to_boundary() and "out of range" in view.status.object
    with pytest.raises(ScenarioError, match="out of range"):
        view.make_spec()
    view.margin.value = 0.05  # the bound itself is allowed
    assert view.level == 0.05 and "over allowable × 0.05" in view.status.object


def test_live_updates_are_patches_that_end_equal_to_the_full_table(monkeypatch):
    view = small_view([], nx=6, ny=4)  # two chunks of at most 16 rows
    patches = []
    cds = type(view.source)
    real_patch = cds.patch
    monkeypatch.setattr(cds, "patch", lambda self, p, *a: (patches.append(p), real_patch(self, p, *a)))
    real_on_chunk = sweep_run.run_chunk

    def chunk_then_refresh(base, items):  # a refresh between chunks, as the event loop's poll does
        out = real_on_chunk(base, items)
        view.refresh()
        return out

    monkeypatch.setattr(sweep_run, "run_chunk", chunk_then_refresh)
    spec = view.run_blocking()
    assert patches and all(len(p["ratio"]) < spec.n_rows for p in patches)
    full = sweep_view.cell_table(spec, view.records)
    assert {k: list(v) for k, v in view.source.data.items()} == {k: list(v) for k, v in full.items()}
