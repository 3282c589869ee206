"""The "Sweep" view: a 2-axis envelope (default deployment duration x spin rate) of the current scenario.

``sweep_panel(on_select, base_scenario_getter=None)`` returns a Panel viewable with two axis
selectors (field, lo, hi, count), Run / Stop, a live progress bar, a heat map of peak M / allowable
with its boundary contour (M = allowable x margin), and a heat map of the peak tip deflection.
Cells fill in as chunks finish; cells where the linear model is beyond its validity are hatched; a
rejected or failed scenario is a grey cell with its error in the hover. Clicking a cell calls
``on_select(scenario)`` with that cell's (validated) scenario, e.g. to load it in the single-run
view. "Zoom to the boundary" sets the axis ranges around the contour and runs again.

Where it runs: on the Dask scheduler named by WISPSIM_DASK_SCHEDULER (app/dask_backend.py) when it
answers, else in-process (``wispsim.sweep.sweep(..., workers=0)``); either way from a worker
thread, with the progress and the maps updated from the event loop (polling), never from the
thread. A scheduler that is down at Run falls back to in-process (within the in-process cap); one
that goes away mid-sweep stops the sweep with the finished cells kept. A Dask LocalCluster is not
started here: with processes it hangs inside a Panel server (docs/sweeps.md). No physics here: the
scenarios come from the sweep spec and the one validator.
"""

from __future__ import annotations

import asyncio
import html
import importlib
import math
import threading
import time

import numpy as np
import panel as pn
from bokeh.models import ColorBar, ColumnDataSource, HoverTool, LinearColorMapper, TapTool
from bokeh.palettes import RdYlGn11, interp_palette
from bokeh.plotting import figure

import dask_backend
import wispsim
from wispsim import Scenario, ScenarioError

sw = importlib.import_module("wispsim.sweep")  # the package (``wispsim.sweep`` may also name the function)

# Caps on cells per sweep (docs/dashboard-sweeps.md, from benchmarks/bench_sweep_view.py). In-process
# the scenarios share the server's one core with every session (~10-25 ms of CPU each at Fig. 1 size:
# 2 500 cells hold it for half a minute). On Dask the server only draws: the limit is the heat map on
# the event loop, a 100 x 100 table's first push (~1 MB, 0.1-0.25 s) and each poll while cells arrive
# (~30-45 ms); at 40 000 cells those are ~0.5 s and ~0.15 s, a loop busy most of the time.
MAX_ROWS = 2_500
MAX_ROWS_DASK = 10_000
MAX_COUNT, MAX_COUNT_DASK = 50, 100  # grid points per axis
DASK_CHUNK = 25  # scenarios per Dask task at most: cells arrive, and Stop acts, every ~0.5 s of a worker
POLL_S = 0.25

# label -> (field, default lo, default hi, unit). Fig. 1's default 8 x 8 grid (100..1500 s x 0.25..3
# deg/s) spans M / allowable 0.02..3.2, so the allowable boundary is on it (600..1500 s x 0.25..2
# deg/s peaked at 0.36 and never showed it).
AXES: dict[str, tuple[str, float, float, str]] = {
    "Deployment duration": ("deployment.duration_s", 100.0, 2000.0, "s"),
    "Spin rate |ω|": ("spin.rate_deg_s", 0.25, 3.0, "deg/s"),
    "Spin-axis tilt ω₃/|ω|": ("spin.tilt", 0.0, 0.5, ""),
    "Paper v_max": ("deployment.v_max_m_s", 0.1, 0.3, "m/s"),
    "Damping ratio ζ": ("chain.damping_ratio", 0.01, 0.2, ""),
    "Link length L": ("chain.link_length_m", 2.5, 10.0, "m"),
    "Final length": ("deployment.final_length_m", 50.0, 200.0, "m"),
    "Allowable root moment": ("boom.allowable_root_moment_Nm", 5.0, 60.0, "N m"),
}
LABEL_OF = {v[0]: k for k, v in AXES.items()}
DEFAULT_X, DEFAULT_Y = "Deployment duration", "Spin rate |ω|"
DEFAULT_COUNT = 8
MARGIN_RANGE = (0.05, 5.0)  # the boundary's M / allowable

RATIO_PALETTE = interp_palette(RdYlGn11, 256)  # green (0) -> yellow (1.0, the allowable) -> red (2)
DEFLECTION_PALETTE = "Viridis256"
NAN_COLOR = "#d0d0d0"


def _fig1() -> Scenario:
    return wispsim.preset("fig1")


def default_range(field: str, base: Scenario) -> tuple[float, float]:
    """The default (lo, hi) of an axis for this base scenario.

    A paper-profile deployment cannot last longer than its t_max_s (the validator refuses it), so
    the default duration range stops there (fig1: 100..1500 s rather than 100..2000 s).
    """
    label = LABEL_OF[field]
    lo, hi = AXES[label][1], AXES[label][2]
    dep = base.deployment
    if field == "deployment.duration_s" and dep.get("profile") == "paper":
        hi = min(hi, float(dep["t_max_s"]))
    return lo, hi


def build_spec(base: Scenario, x: tuple[str, float, float, int], y: tuple[str, float, float, int]) -> dict:
    """The sweep spec of the view: x and y as (field, lo, hi, count); grid mode, linear spacing."""
    axes = [{"field": f, "range": [float(lo), float(hi)], "count": int(n)} for f, lo, hi, n in (x, y)]
    return {"base": base.to_dict(), "axes": axes, "mode": "grid"}


VALUE_COLUMNS = ("ratio", "deflection", "moment", "hatch", "status", "error")
COLUMNS = ("row", "x", "y", "left", "right", "bottom", "top") + VALUE_COLUMNS


def cell_values(rec: dict | None) -> dict:
    """The value columns of one cell from its result record (None: not finished yet)."""
    ok = rec is not None and rec.get("status") == "ok"
    return {"ratio": float(rec["root_moment_ratio"]) if ok else math.nan,
            "deflection": float(rec["peak_tip_deflection_m"]) if ok else math.nan,
            "moment": float(rec["peak_root_moment_Nm"]) if ok else math.nan,
            "hatch": "/" if ok and rec.get("linear_valid") is False else " ",
            "status": "pending" if rec is None else rec.get("status", ""),
            "error": "" if rec is None else (rec.get("error") or "")}


def cell_table(spec, records: dict[int, dict]) -> dict:
    """Column data for the heat maps: one entry per grid cell of ``spec``, entry i = row i (x axis =
    first axis). Numeric columns are numpy arrays: Bokeh sends those as binary buffers, ~10x faster
    to serialize than lists (benchmarks/bench_sweep_view.py).

    Cells not finished yet, or whose scenario failed, have NaN values (drawn grey). ``left/right/
    bottom/top`` are cell edges half-way between grid values.
    """
    gx, gy = (np.asarray(g, float) for g in spec.grid)
    ex, ey = np.asarray(_edges(gx)), np.asarray(_edges(gy))
    rows = np.arange(spec.n_rows)
    i, j = np.divmod(rows, len(gy))  # grid rows: the first axis outermost (SweepSpec.overrides)
    n = spec.n_rows
    out = {"row": rows, "x": gx[i], "y": gy[j], "left": ex[i], "right": ex[i + 1], "bottom": ey[j],
           "top": ey[j + 1], "ratio": np.full(n, np.nan), "deflection": np.full(n, np.nan),
           "moment": np.full(n, np.nan), "hatch": [" "] * n, "status": ["pending"] * n, "error": [""] * n}
    for row, rec in records.items():
        for k, v in cell_values(rec).items():
            out[k][row] = v
    return out


def _edges(values: list) -> list[float]:
    v = np.asarray(values, float)
    if len(v) == 1:
        half = 0.5 * (abs(v[0]) or 1.0) * 0.1
        return [v[0] - half, v[0] + half]
    mid = 0.5 * (v[1:] + v[:-1])
    return [v[0] - (mid[0] - v[0])] + list(mid) + [v[-1] + (v[-1] - mid[-1])]


def ratio_grid(spec, records: dict[int, dict]) -> np.ndarray:
    """M / allowable as Z[j, i] at (x_i, y_j) of the grid; NaN where not finished or failed."""
    gx, gy = spec.grid
    ix, iy = {v: i for i, v in enumerate(gx)}, {v: j for j, v in enumerate(gy)}
    Z = np.full((len(gy), len(gx)), np.nan)
    fx, fy = spec.fields
    for row, rec in records.items():
        if rec.get("status") == "ok":
            ov = spec.overrides(row)
            Z[iy[ov[fy]], ix[ov[fx]]] = rec["root_moment_ratio"]
    return Z


def contour_lines(spec, records: dict[int, dict], level: float = 1.0) -> dict[str, list]:
    """The ``level`` contour of M / allowable over the grid as multi_line data {"xs", "ys"}."""
    gx, gy = spec.grid
    if len(gx) < 2 or len(gy) < 2:
        return {"xs": [], "ys": []}
    Z = ratio_grid(spec, records)
    if not np.isfinite(Z).any() or np.nanmin(Z) > level or np.nanmax(Z) < level:
        return {"xs": [], "ys": []}
    import contourpy

    gen = contourpy.contour_generator(np.asarray(gx, float), np.asarray(gy, float), np.ma.masked_invalid(Z))
    lines = [seg for seg in gen.lines(level) if len(seg) >= 2]
    return {"xs": [list(s[:, 0]) for s in lines], "ys": [list(s[:, 1]) for s in lines]}


def boundary_ranges(spec, lines: dict[str, list]) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """Axis ranges around a contour: its extent plus one grid step each side, inside the swept ranges
    (so every value is one the validator already accepted). None when there is no contour."""
    if not lines["xs"]:
        return None
    out = []
    for values, pts in zip(spec.grid, (lines["xs"], lines["ys"])):
        v = np.asarray(values, float)
        p = np.concatenate([np.asarray(s, float) for s in pts])
        step = float(np.max(np.diff(v))) if len(v) > 1 else 0.0
        lo, hi = max(v[0], float(p.min()) - step), min(v[-1], float(p.max()) + step)
        if hi <= lo:  # a contour along one grid line: keep a cell either side
            lo, hi = max(v[0], lo - step), min(v[-1], hi + step)
        out.append((lo, hi))
    return out[0], out[1]


class SweepView(pn.viewable.Viewer):
    """State and widgets of the view (a Panel Viewer). Logic methods work without a server.

    scheduler: the Dask scheduler address; default: WISPSIM_DASK_SCHEDULER ("" runs in-process).
    """

    def __init__(self, on_select, base_scenario_getter=None, scheduler: str | None = None, **params):
        super().__init__(**params)
        self.on_select = on_select
        self.get_base = base_scenario_getter or _fig1
        self.address = dask_backend.scheduler_address() if scheduler is None else scheduler.strip()
        self.dask_state: tuple[str, str] | None = None  # ("ok", "N workers") / ("down", why); None: not checked
        base = self._base_or_fig1()
        labels = list(AXES)
        self.count_max = MAX_COUNT_DASK if self.address else MAX_COUNT
        self.x_axis = pn.widgets.Select(label="x axis", options=labels, value=DEFAULT_X, width=200)
        self.y_axis = pn.widgets.Select(label="y axis", options=labels, value=DEFAULT_Y, width=200)
        self.x_lo, self.x_hi = pn.widgets.FloatInput(label="from", width=95), pn.widgets.FloatInput(label="to", width=95)
        self.y_lo, self.y_hi = pn.widgets.FloatInput(label="from", width=95), pn.widgets.FloatInput(label="to", width=95)
        # no start / end on these boxes: Bokeh's spinner keeps its old value for a typed one outside
        # them, silently; make_spec and _on_margin say what is allowed instead
        self.x_n = pn.widgets.IntInput(label="points", value=DEFAULT_COUNT, width=80)
        self.y_n = pn.widgets.IntInput(label="points", value=DEFAULT_COUNT, width=80)
        self._set_range(self.x_axis.value, self.x_lo, self.x_hi, base)
        self._set_range(self.y_axis.value, self.y_lo, self.y_hi, base)
        self.x_axis.param.watch(lambda e: self._set_range(e.new, self.x_lo, self.x_hi, self._base_or_fig1()), "value")
        self.y_axis.param.watch(lambda e: self._set_range(e.new, self.y_lo, self.y_hi, self._base_or_fig1()), "value")
        self.run_button = pn.widgets.Button(label="Run sweep", color="primary", width=120)
        self.stop_button = pn.widgets.Button(label="Stop", color="default", width=80, disabled=True)
        self.progress = pn.indicators.Progress(value=0, max=100, width=210, bar_color="primary")  # under the two buttons
        self.margin = pn.widgets.FloatInput(label="Boundary: M = allowable ×", value=1.0, step=0.05, width=190)
        self.level = 1.0  # the boundary drawn: the margin's last value in MARGIN_RANGE
        self.zoom_button = pn.widgets.Button(label="Zoom to the boundary", width=170, align="end",
                                             css_classes=["ws-sweep-zoom"])
        self.status = pn.pane.Markdown("Choose two axes and press **Run sweep**.", sizing_mode="stretch_width")
        self.where = pn.pane.Markdown(self.where_text(), sizing_mode="stretch_width", css_classes=["ws-sweep-where"],
                                      margin=(0, 10))
        self.run_button.on_click(self._on_run_click)
        self.stop_button.on_click(lambda e: self.stop())
        self.zoom_button.on_click(self._on_zoom_click)
        self.margin.param.watch(self._on_margin, "value")

        self.spec = None
        self.records: dict[int, dict] = {}
        self.done = self.total = 0
        self.error: str | None = None
        self.ran_on = ""  # where the last sweep ran, for its status line
        self.elapsed_s: float | None = None
        self.running = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._shown_spec = None  # the spec whose full table the maps hold; later records go as patches
        self._shown: set[int] = set()
        self._contour_key = None
        self.source = ColumnDataSource({k: [] for k in COLUMNS}, name="sweep_cells")
        self.contour = ColumnDataSource({"xs": [], "ys": []}, name="sweep_boundary")
        self.ratio_mapper = LinearColorMapper(palette=list(RATIO_PALETTE), low=0.0, high=2.0, nan_color=NAN_COLOR,
                                              high_color="#67001f")
        self.deflection_mapper = LinearColorMapper(palette=DEFLECTION_PALETTE, low=0.0, high=1.0, nan_color=NAN_COLOR)
        self.ratio_fig = self._heatmap("Peak M / allowable (line: allowable × margin)", "ratio",
                                       self.ratio_mapper)
        self.ratio_fig.multi_line("xs", "ys", source=self.contour, line_color="black", line_width=3)
        self.deflection_fig = self._heatmap("Peak tip deflection (m)", "deflection", self.deflection_mapper)
        self.source.selected.on_change("indices", self._on_cell_selected)
        self._layout = None
        self._doc = None

    # ---- logic (no server needed) --------------------------------------------------------------
    @property
    def cap(self) -> int:
        """Cells allowed per sweep: the Dask cap unless Dask was found unavailable."""
        return MAX_ROWS_DASK if self.address and (self.dask_state or ("ok",))[0] == "ok" else MAX_ROWS

    def where_text(self) -> str:
        if not self.address:
            return f"Runs **in-process**, at most {MAX_ROWS} cells."
        if self.dask_state is None:
            return f"Runs **on Dask at {html.escape(self.address)}** (checking…), at most {MAX_ROWS_DASK} cells."
        kind, text = self.dask_state
        if kind == "ok":
            return f"Runs **on Dask at {html.escape(self.address)}: {text}**, at most {MAX_ROWS_DASK} cells."
        return f"Runs **in-process**, at most {MAX_ROWS} cells: {html.escape(text)}."

    def check_backend(self):
        """Connect to the configured scheduler (blocking): the client, or None to run in-process."""
        if not self.address:
            return None
        try:
            client = dask_backend.client(self.address)
            n = dask_backend.workers(client)
        except dask_backend.DaskUnavailable as exc:
            self.dask_state = ("down", str(exc))
            return None
        self.dask_state = ("ok", f"{n} worker" + ("s" if n != 1 else ""))
        return client

    def _base_or_fig1(self) -> Scenario:
        try:
            base = self.get_base()
        except Exception:  # the single-run view holds an invalid scenario: fall back for defaults
            return _fig1()
        return base if isinstance(base, Scenario) else Scenario.from_dict(base)

    def _set_range(self, label, lo_w, hi_w, base):
        lo, hi = default_range(AXES[label][0], base)
        lo_w.value, hi_w.value = lo, hi
        unit = AXES[label][3]
        lo_w.label, hi_w.label = (f"from ({unit})", f"to ({unit})") if unit else ("from", "to")

    def margin_error(self) -> str | None:
        """Why the margin box's value cannot be the boundary's level, or None."""
        m, (lo, hi) = self.margin.value, MARGIN_RANGE
        if m is not None and lo <= m <= hi:
            return None
        return (f"Boundary: M = allowable × {m}: out of range (allowed {lo:g}..{hi:g}); "
                f"the boundary drawn is × {self.level:g}")

    def _on_margin(self, event):
        error = self.margin_error()
        if error is None:
            self.level = float(self.margin.value)
            self._push()
        else:
            self.status.object = html.escape(error)

    def make_spec(self):
        """The validated SweepSpec for the current widgets and base scenario (raises ScenarioError)."""
        if self.x_axis.value == self.y_axis.value:
            raise ScenarioError([("axes", "choose two different axes")])
        margin_error = self.margin_error()
        if margin_error:
            raise ScenarioError([("margin", margin_error)])
        for name, box in (("x", self.x_n), ("y", self.y_n)):
            if box.value is not None and not 1 <= box.value <= self.count_max:
                raise ScenarioError([(f"{name} axis points", f"value {box.value} is out of range "
                                                             f"(allowed 1..{self.count_max})")])
        base = self.get_base()
        base = base if isinstance(base, Scenario) else Scenario.from_dict(base)
        x = (AXES[self.x_axis.value][0], self.x_lo.value, self.x_hi.value, self.x_n.value)
        y = (AXES[self.y_axis.value][0], self.y_lo.value, self.y_hi.value, self.y_n.value)
        for (f, lo, hi, n) in (x, y):
            if lo is None or hi is None or n is None:
                raise ScenarioError([(f, "give from, to and points")])
        return sw.parse_spec(build_spec(base, x, y), cap=self.cap)

    def start(self):
        """Validate and reset for a run; returns the spec (raises ScenarioError on bad input)."""
        spec = self.make_spec()
        with self._lock:
            self.spec, self.records, self.done, self.total, self.error = spec, {}, 0, spec.n_rows, None
        self.elapsed_s = None
        self._stop.clear()
        self.running = True
        return spec

    def compute(self, spec):
        """Run the sweep (blocking; called in a worker thread by the app, directly by tests)."""
        def on_chunk(records):
            with self._lock:
                self.records.update((r["row"], dict(r)) for r in records)

        def progress(done, total):
            self.done, self.total = done, total
            return not self._stop.is_set()

        t0 = time.perf_counter()
        try:
            client = self.check_backend()
            if client is None and spec.n_rows > MAX_ROWS:
                self.error = (f"{spec.n_rows} cells is over the in-process cap of {MAX_ROWS}"
                              + (f" ({self.dask_state[1]})" if self.dask_state else "") + ": choose fewer points")
                return
            self.ran_on = "in-process" if client is None else f"on Dask at {self.address}"
            if client is None:
                sw.sweep(spec, workers=0, cap=MAX_ROWS, progress=progress, on_chunk=on_chunk)
            else:
                chunk = max(1, min(DASK_CHUNK, math.ceil(spec.n_rows / (4 * dask_backend.threads(client)))))
                df = sw.sweep(spec, scheduler=client, cap=MAX_ROWS_DASK, chunk_size=chunk, progress=progress,
                              on_chunk=on_chunk)
                self._note_not_run(df, client)
        except Exception as exc:  # shown in the status line; the view stays usable
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.elapsed_s = time.perf_counter() - t0
            self.running = False

    def _note_not_run(self, df, client):
        """Dask tasks that did not finish (scheduler gone, task failed): grey "not run" cells, the
        finished ones kept, and the reason in the status line."""
        lost = df[df["error"].astype(str).str.startswith("not run")]
        if lost.empty:
            return
        with self._lock:
            for row, err in zip(lost["row"], lost["error"]):
                self.records[int(row)] = {"row": int(row), "status": "not run", "error": str(err)}
            self.done = sum(1 for r in self.records.values() if r["status"] != "not run")
        if self._stop.is_set():
            return
        if not dask_backend.is_connected(client):
            self.dask_state = ("down", f"the Dask scheduler at {self.address} went away")
            self.error = (f"the Dask scheduler at {self.address} went away after {self.done} of {self.total} "
                          f"scenarios: the {self.done} finished cells are kept, {len(lost)} were not run; "
                          "press Run to sweep again (in-process if it is still down)")
        else:
            self.error = f"{len(lost)} scenarios were not run on Dask: {lost['error'].iloc[0]}"

    def run_blocking(self):
        """start + compute + refresh in the calling thread (tests, notebooks)."""
        spec = self.start()
        self.compute(spec)
        self.refresh()
        return spec

    def stop(self):
        self._stop.set()

    def _push(self):
        """refresh() with the session's document lock: on the next tick in a server, directly otherwise.

        Bokeh models (the heat map sources) may only change under the lock; an async callback does
        not hold it across awaits."""
        doc = self._doc
        if doc is not None and getattr(doc, "session_context", None) is not None:
            doc.add_next_tick_callback(self.refresh)
        else:
            self.refresh()

    def refresh(self):
        """Push the records finished so far to the maps, the progress bar and the status line: the
        whole table once per sweep, then patches of the cells that finished since."""
        self.where.object = self.where_text()
        spec = self.spec
        if spec is None:
            return
        with self._lock:
            records = dict(self.records)
        if self._shown_spec is not spec:
            self.source.data = cell_table(spec, records)
            self._shown_spec, self._shown = spec, set(records)
        else:
            new = [r for r in records if r not in self._shown]
            if new:
                vals = {r: cell_values(records[r]) for r in new}
                self.source.patch({k: [(r, vals[r][k]) for r in new] for k in VALUE_COLUMNS})
                self._shown.update(new)
        level = self.level
        key = (id(spec), len(records), level)
        if key != self._contour_key:  # the contour costs ~20 ms at 10 000 cells: only when it can change
            self.contour.data = contour_lines(spec, records, level)
            self._contour_key = key
        data = self.source.data
        fin = np.asarray(data["deflection"])[np.isfinite(data["deflection"])]
        if fin.size:
            lo = float(fin.min())
            self.deflection_mapper.low, self.deflection_mapper.high = lo, max(float(fin.max()), lo + 1e-12)
        fx, fy = spec.fields
        for fig in (self.ratio_fig, self.deflection_fig):
            fig.xaxis.axis_label = _axis_label(fx)
            fig.yaxis.axis_label = _axis_label(fy)
        self.progress.value = int(round(100 * self.done / max(self.total, 1)))
        self.status.object = self.summary_text(data)

    def summary_text(self, data) -> str:
        n = len(data["row"])
        status = data["status"]
        ok = [i for i in range(n) if status[i] == "ok"]
        err = [i for i in range(n) if status[i] == "error"]
        not_run = sum(1 for s in status if s == "not run")
        head = f"{self.done} / {self.total} scenarios" + (" (running)" if self.running else "")
        if not self.running and self.elapsed_s and self.done:
            head += f" in {self.elapsed_s:.1f} s ({self.done / self.elapsed_s:.3g} /s, {html.escape(self.ran_on)})"
        parts = [head]
        if ok:
            level = self.level
            k = max(ok, key=lambda i: data["ratio"][i])
            over = sum(1 for i in ok if data["ratio"][i] > level)
            parts.append(f"max M/allowable **{data['ratio'][k]:.3g}** at ({data['x'][k]:.4g}, {data['y'][k]:.4g})")
            bound = "the allowable" if level == 1.0 else f"allowable × {level:g}"
            parts.append(f"{over} cell{'s' if over != 1 else ''} over {bound}")
            nonlin = sum(1 for i in ok if data["hatch"][i] != " ")
            if nonlin:
                parts.append(f"{nonlin} hatched: beyond linear validity")
        if err:
            parts.append(f"{len(err)} failed (grey; e.g. {html.escape(data['error'][err[0]])})")
        if not_run:
            parts.append(f"{not_run} not run (grey)")
        if self.error:
            parts.append(f"error: {html.escape(self.error)}")
        if not self.running and self.done < self.total and not self.error:
            parts.append("stopped")
        return " · ".join(parts) + ". Click a cell to load its scenario."

    def _on_cell_selected(self, attr, old, new):
        if not new or self.spec is None:
            return
        row = int(self.source.data["row"][new[0]])
        try:
            scenario = self.spec.scenario(row)
        except ScenarioError as exc:
            self.status.object = html.escape(f"Cell {row} is not a valid scenario: {exc}")
            return
        self.on_select(renamed(scenario, cell_name(self.spec, row, scenario)))

    def select_row(self, row: int):
        """Act as if the cell of ``row`` were clicked (tests)."""
        self.source.selected.indices = [list(self.source.data["row"]).index(row)]

    def zoom_to_boundary(self) -> bool:
        """Set the axis ranges around the boundary contour of the last sweep; False (and why, in the
        status line) when there is none."""
        spec = self.spec
        level = self.level
        margin_error = self.margin_error()
        if margin_error:
            self.status.object = html.escape(margin_error)
            return False
        if spec is None or self.running:
            self.status.object = "Run a sweep first; then **Zoom to the boundary** narrows it to the contour."
            return False
        with self._lock:
            records = dict(self.records)
        rng = boundary_ranges(spec, contour_lines(spec, records, level))
        if rng is None:
            Z = ratio_grid(spec, records)
            seen = f" (M / allowable {np.nanmin(Z):.3g}..{np.nanmax(Z):.3g})" if np.isfinite(Z).any() else ""
            self.status.object = (f"The boundary M = allowable × {level:g} is not on this grid{seen}: widen the "
                                  "ranges (e.g. shorter durations, faster spin) and run again.")
            return False
        fx, fy = spec.fields
        for field, sel, lo_w, hi_w, (lo, hi) in ((fx, self.x_axis, self.x_lo, self.x_hi, rng[0]),
                                                 (fy, self.y_axis, self.y_lo, self.y_hi, rng[1])):
            sel.value = LABEL_OF[field]  # the swept axes (the pickers may have changed since)
            lo_w.value, hi_w.value = lo, hi
        return True

    # ---- server-side run -----------------------------------------------------------------------
    async def _on_zoom_click(self, event=None):
        if self.zoom_to_boundary():
            await self._on_run_click()

    async def _on_run_click(self, event=None):
        if self.running:
            return
        self._doc = pn.state.curdoc
        try:
            spec = self.start()
        except ScenarioError as exc:
            self.status.object = html.escape("Cannot run: " + "; ".join(f"{f}: {m}" for f, m in exc.errors))
            return
        self.run_button.disabled, self.stop_button.disabled = True, False
        self._push()
        try:
            task = asyncio.ensure_future(asyncio.to_thread(self.compute, spec))
            while not task.done():
                await asyncio.wait({task}, timeout=POLL_S)
                self._push()
            await task
        finally:
            self.running = False
            self._push()
            self.run_button.disabled, self.stop_button.disabled = False, True

    def _start_probe(self):
        """Say where sweeps will run as soon as the page is up: connect in a thread (up to
        CONNECT_TIMEOUT_S when the scheduler is down), then update the line on the event loop."""
        doc = pn.state.curdoc

        def probe():
            self.check_backend()
            if doc is not None and doc.session_context is not None:
                doc.add_next_tick_callback(lambda: setattr(self.where, "object", self.where_text()))
            else:
                self.where.object = self.where_text()

        threading.Thread(target=probe, name="wispsim-dask-probe", daemon=True).start()

    # ---- layout --------------------------------------------------------------------------------
    def _heatmap(self, title, column, mapper):
        p = figure(title=title, height=380, sizing_mode="stretch_width", tools="tap,reset,save",
                   toolbar_location="above")
        r = p.quad(left="left", right="right", bottom="bottom", top="top", source=self.source,
                   fill_color={"field": column, "transform": mapper}, line_color="white", line_width=0.5,
                   hatch_pattern="hatch", hatch_color="black", hatch_alpha=0.35, hatch_scale=8,
                   selection_line_color="black", selection_line_width=2.5, nonselection_fill_alpha=0.75)
        p.add_tools(HoverTool(renderers=[r], tooltips=[
            ("row", "@row"), ("x", "@x{0.[000]}"), ("y", "@y{0.[000]}"), ("M / allowable", "@ratio{0.000}"),
            ("peak M (N m)", "@moment{0.00}"), ("tip deflection (m)", "@deflection{0.000}"),
            ("status", "@status"), ("error", "@error")]))
        tap = p.select_one(TapTool)
        if tap is not None:
            tap.renderers = [r]
        p.add_layout(ColorBar(color_mapper=mapper, width=10), "right")
        p.grid.visible = False
        return p

    def __panel__(self):
        if self._layout is None:
            self._layout = self._build_layout()
        return self._layout

    def _build_layout(self):
        # the selects are labelled "x axis" / "y axis" themselves; in a narrow window the blocks wrap
        axis = lambda sel, lo, hi, n: pn.Column(sel, pn.Row(lo, hi, n))
        controls = pn.Row(axis(self.x_axis, self.x_lo, self.x_hi, self.x_n),
                          axis(self.y_axis, self.y_lo, self.y_hi, self.y_n),
                          pn.Column(pn.Row(self.run_button, self.stop_button), self.progress),
                          styles={"flex-wrap": "wrap"})
        if self.address and self.dask_state is None:
            self._start_probe()
        return pn.Column(controls, pn.Row(self.margin, self.zoom_button, self.where, styles={"flex-wrap": "wrap"},
                                          sizing_mode="stretch_width"),
                         self.status,
                         pn.Row(pn.pane.Bokeh(self.ratio_fig, sizing_mode="stretch_width"),
                                pn.pane.Bokeh(self.deflection_fig, sizing_mode="stretch_width"),
                                sizing_mode="stretch_width"),
                         pn.pane.Markdown("Hatched: link rotation beyond the linear model's validity. Grey: "
                                          "rejected, failed or not run (hover for the reason). Sweeps run on Dask "
                                          "when WISPSIM_DASK_SCHEDULER names a scheduler; larger ones: "
                                          "`wispsim sweep` (docs/sweeps.md).",
                                          styles={"font-size": "0.85em", "color": "#555"}),
                         sizing_mode="stretch_width")


def cell_name(spec, row: int, scenario: Scenario) -> str:
    """A scenario name that says where it came from, e.g. "fig1 · duration_s 1114 · rate_deg_s 1"."""
    parts = [f"{f.rpartition('.')[2]} {v:.4g}" if isinstance(v, float) else f"{f.rpartition('.')[2]} {v}"
             for f, v in spec.overrides(row).items()]
    return " · ".join([str(scenario.data.get("name", "sweep"))] + parts)[:200]


def renamed(scenario: Scenario, name: str) -> Scenario:
    """``scenario`` named ``name``, its description saying so before the base's own, which says
    nothing of the values that made it (Fig. 1's "spin 1 deg/s" under a cell at 1.6 deg/s)."""
    base = scenario.data.get("description", "")
    name = name[:200]
    text = f"{name}. The base: {base}" if base else name
    return scenario.with_overrides({"name": name, "description": text[:2000]})


def _axis_label(field: str) -> str:
    label = LABEL_OF.get(field, field)
    unit = AXES[label][3] if label in AXES else ""
    return f"{label} ({unit})" if unit else label


def sweep_panel(on_select, base_scenario_getter=None, scheduler: str | None = None):
    """The Sweep view: a Panel viewable (a ``SweepView``, which also holds the state and logic).

    on_select(scenario): called with the clicked cell's Scenario. base_scenario_getter(): the
    scenario to sweep around (read when Run is pressed); default: the fig1 preset. scheduler: a
    Dask scheduler address; default WISPSIM_DASK_SCHEDULER ("": in-process).
    """
    return SweepView(on_select, base_scenario_getter, scheduler)
