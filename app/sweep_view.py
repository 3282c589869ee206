"""The "Sweep" view: a 2-axis envelope (default deployment duration x spin rate) of the current scenario.

``sweep_panel(on_select, base_scenario_getter=None)`` returns a Panel viewable with two axis
selectors (field, lo, hi, count), Run / Stop, a live progress bar, a heat map of peak M / allowable
with its 1.0 contour, and a heat map of the peak tip deflection. Cells fill in as chunks finish;
cells where the linear model is beyond its validity are hatched; a rejected or failed scenario is a
grey cell with its error in the hover. Clicking a cell calls ``on_select(scenario)`` with that
cell's (validated) scenario, e.g. to load it in the single-run view.

Runs are in-process (``wispsim.sweep.sweep(..., workers=0)``) in a worker thread; the progress and
the maps are updated from the event loop (polling), never from the thread. A Dask LocalCluster is
not used here: with processes it hangs inside a Panel server (docs/sweeps.md), and in-process is fine
up to the view's cap of MAX_ROWS rows. No physics here: the scenarios come from the sweep spec and
the one validator.
"""

from __future__ import annotations

import asyncio
import html
import importlib
import math
import threading

import numpy as np
import panel as pn
from bokeh.models import ColorBar, ColumnDataSource, HoverTool, LinearColorMapper, TapTool
from bokeh.palettes import RdYlGn11, interp_palette
from bokeh.plotting import figure

import wispsim
from wispsim import Scenario, ScenarioError

sw = importlib.import_module("wispsim.sweep")  # the module (``wispsim.sweep`` may also name the function)

MAX_ROWS = 2_500  # cap on cells (rows) per sweep in the dashboard
MAX_COUNT = 50  # grid points per axis
POLL_S = 0.25

# label -> (field, default lo, default hi, unit)
AXES: dict[str, tuple[str, float, float, str]] = {
    "Deployment duration": ("deployment.duration_s", 600.0, 2000.0, "s"),
    "Spin rate |ω|": ("spin.rate_deg_s", 0.25, 2.0, "deg/s"),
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

RATIO_PALETTE = interp_palette(RdYlGn11, 256)  # green (0) -> yellow (1.0, the allowable) -> red (2)
DEFLECTION_PALETTE = "Viridis256"
NAN_COLOR = "#d0d0d0"


def _fig1() -> Scenario:
    return wispsim.preset("fig1")


def default_range(field: str, base: Scenario) -> tuple[float, float]:
    """The default (lo, hi) of an axis for this base scenario.

    A paper-profile deployment cannot last longer than its t_max_s (the validator refuses it), so
    the default duration range stops there (fig1: 600..1500 s rather than 600..2000 s).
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


def cell_table(spec, records: dict[int, dict]) -> dict[str, list]:
    """Column data for the heat maps: one entry per grid cell of ``spec`` (x axis = first axis).

    Cells not finished yet, or whose scenario failed, have NaN values (drawn grey). ``left/right/
    bottom/top`` are cell edges half-way between grid values.
    """
    fx, fy = spec.fields
    gx, gy = spec.grid
    ex, ey = _edges(gx), _edges(gy)
    out: dict[str, list] = {k: [] for k in ("row", "x", "y", "left", "right", "bottom", "top", "ratio",
                                            "deflection", "moment", "hatch", "status", "error")}
    for row in range(spec.n_rows):
        ov = spec.overrides(row)
        i, j = gx.index(ov[fx]), gy.index(ov[fy])
        rec = records.get(row)
        ok = rec is not None and rec.get("status") == "ok"
        out["row"].append(row)
        out["x"].append(float(ov[fx]))
        out["y"].append(float(ov[fy]))
        out["left"].append(ex[i])
        out["right"].append(ex[i + 1])
        out["bottom"].append(ey[j])
        out["top"].append(ey[j + 1])
        out["ratio"].append(float(rec["root_moment_ratio"]) if ok else math.nan)
        out["deflection"].append(float(rec["peak_tip_deflection_m"]) if ok else math.nan)
        out["moment"].append(float(rec["peak_root_moment_Nm"]) if ok else math.nan)
        out["hatch"].append("/" if ok and rec.get("linear_valid") is False else " ")
        out["status"].append("pending" if rec is None else rec.get("status", ""))
        out["error"].append("" if rec is None else (rec.get("error") or ""))
    return out


def _edges(values: list) -> list[float]:
    v = np.asarray(values, float)
    if len(v) == 1:
        half = 0.5 * (abs(v[0]) or 1.0) * 0.1
        return [v[0] - half, v[0] + half]
    mid = 0.5 * (v[1:] + v[:-1])
    return [v[0] - (mid[0] - v[0])] + list(mid) + [v[-1] + (v[-1] - mid[-1])]


def contour_lines(spec, records: dict[int, dict], level: float = 1.0) -> dict[str, list]:
    """The ``level`` contour of M / allowable over the grid as multi_line data {"xs", "ys"}."""
    gx, gy = spec.grid
    if len(gx) < 2 or len(gy) < 2:
        return {"xs": [], "ys": []}
    Z = np.full((len(gy), len(gx)), np.nan)
    fx, fy = spec.fields
    for row, rec in records.items():
        if rec.get("status") == "ok":
            ov = spec.overrides(row)
            Z[gy.index(ov[fy]), gx.index(ov[fx])] = rec["root_moment_ratio"]
    if not np.isfinite(Z).any() or np.nanmin(Z) > level or np.nanmax(Z) < level:
        return {"xs": [], "ys": []}
    import contourpy

    gen = contourpy.contour_generator(np.asarray(gx, float), np.asarray(gy, float), np.ma.masked_invalid(Z))
    lines = [seg for seg in gen.lines(level) if len(seg) >= 2]
    return {"xs": [list(s[:, 0]) for s in lines], "ys": [list(s[:, 1]) for s in lines]}


class SweepView(pn.viewable.Viewer):
    """State and widgets of the view (a Panel Viewer). Logic methods work without a server."""

    def __init__(self, on_select, base_scenario_getter=None, **params):
        super().__init__(**params)
        self.on_select = on_select
        self.get_base = base_scenario_getter or _fig1
        base = self._base_or_fig1()
        labels = list(AXES)
        self.x_axis = pn.widgets.Select(label="x axis", options=labels, value=DEFAULT_X, width=200)
        self.y_axis = pn.widgets.Select(label="y axis", options=labels, value=DEFAULT_Y, width=200)
        self.x_lo, self.x_hi = pn.widgets.FloatInput(label="from", width=95), pn.widgets.FloatInput(label="to", width=95)
        self.y_lo, self.y_hi = pn.widgets.FloatInput(label="from", width=95), pn.widgets.FloatInput(label="to", width=95)
        self.x_n = pn.widgets.IntInput(label="points", value=DEFAULT_COUNT, start=1, end=MAX_COUNT, width=80)
        self.y_n = pn.widgets.IntInput(label="points", value=DEFAULT_COUNT, start=1, end=MAX_COUNT, width=80)
        self._set_range(self.x_axis.value, self.x_lo, self.x_hi, base)
        self._set_range(self.y_axis.value, self.y_lo, self.y_hi, base)
        self.x_axis.param.watch(lambda e: self._set_range(e.new, self.x_lo, self.x_hi, self._base_or_fig1()), "value")
        self.y_axis.param.watch(lambda e: self._set_range(e.new, self.y_lo, self.y_hi, self._base_or_fig1()), "value")
        self.run_button = pn.widgets.Button(label="Run sweep", color="primary", width=120)
        self.stop_button = pn.widgets.Button(label="Stop", color="default", width=80, disabled=True)
        self.progress = pn.indicators.Progress(value=0, max=100, width=210, bar_color="primary")  # under the two buttons
        self.status = pn.pane.Markdown("Choose two axes and press **Run sweep**.", sizing_mode="stretch_width")
        self.run_button.on_click(self._on_run_click)
        self.stop_button.on_click(lambda e: self.stop())

        self.spec = None
        self.records: dict[int, dict] = {}
        self.done = self.total = 0
        self.error: str | None = None
        self.running = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.source = ColumnDataSource({k: [] for k in ("row", "x", "y", "left", "right", "bottom", "top", "ratio",
                                                        "deflection", "moment", "hatch", "status", "error")})
        self.contour = ColumnDataSource({"xs": [], "ys": []})
        self.ratio_mapper = LinearColorMapper(palette=list(RATIO_PALETTE), low=0.0, high=2.0, nan_color=NAN_COLOR,
                                              high_color="#67001f")
        self.deflection_mapper = LinearColorMapper(palette=DEFLECTION_PALETTE, low=0.0, high=1.0, nan_color=NAN_COLOR)
        self.ratio_fig = self._heatmap("Peak root moment / allowable (black: 1.0)", "ratio", self.ratio_mapper)
        self.ratio_fig.multi_line("xs", "ys", source=self.contour, line_color="black", line_width=3)
        self.deflection_fig = self._heatmap("Peak tip deflection (m)", "deflection", self.deflection_mapper)
        self.source.selected.on_change("indices", self._on_cell_selected)
        self._layout = None
        self._doc = None

    # ---- logic (no server needed) --------------------------------------------------------------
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

    def make_spec(self):
        """The validated SweepSpec for the current widgets and base scenario (raises ScenarioError)."""
        if self.x_axis.value == self.y_axis.value:
            raise ScenarioError([("axes", "choose two different axes")])
        base = self.get_base()
        base = base if isinstance(base, Scenario) else Scenario.from_dict(base)
        x = (AXES[self.x_axis.value][0], self.x_lo.value, self.x_hi.value, self.x_n.value)
        y = (AXES[self.y_axis.value][0], self.y_lo.value, self.y_hi.value, self.y_n.value)
        for (f, lo, hi, n) in (x, y):
            if lo is None or hi is None or n is None:
                raise ScenarioError([(f, "give from, to and points")])
        return sw.parse_spec(build_spec(base, x, y), cap=MAX_ROWS)

    def start(self):
        """Validate and reset for a run; returns the spec (raises ScenarioError on bad input)."""
        spec = self.make_spec()
        with self._lock:
            self.spec, self.records, self.done, self.total, self.error = spec, {}, 0, spec.n_rows, None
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

        try:
            sw.sweep(spec, workers=0, cap=MAX_ROWS, progress=progress, on_chunk=on_chunk)
        except Exception as exc:  # shown in the status line; the view stays usable
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.running = False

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
        """Push the records finished so far to the maps, the progress bar and the status line."""
        spec = self.spec
        if spec is None:
            return
        with self._lock:
            records = dict(self.records)
        data = cell_table(spec, records)
        self.source.data = data
        self.contour.data = contour_lines(spec, records)
        fin = [v for v in data["deflection"] if math.isfinite(v)]
        if fin:
            self.deflection_mapper.low, self.deflection_mapper.high = min(fin), max(max(fin), min(fin) + 1e-12)
        fx, fy = spec.fields
        for fig, f in ((self.ratio_fig, fx), (self.deflection_fig, fx)):
            fig.xaxis.axis_label = _axis_label(f)
            fig.yaxis.axis_label = _axis_label(fy)
        self.progress.value = int(round(100 * self.done / max(self.total, 1)))
        self.status.object = self.summary_text(data)

    def summary_text(self, data) -> str:
        n = len(data["row"])
        ok = [i for i in range(n) if data["status"][i] == "ok"]
        err = [i for i in range(n) if data["status"][i] == "error"]
        parts = [f"{self.done} / {self.total} scenarios" + (" (running)" if self.running else "")]
        if ok:
            k = max(ok, key=lambda i: data["ratio"][i])
            over = sum(1 for i in ok if data["ratio"][i] > 1.0)
            parts.append(f"max M/allowable **{data['ratio'][k]:.3g}** at ({data['x'][k]:.4g}, {data['y'][k]:.4g})")
            parts.append(f"{over} cell{'s' if over != 1 else ''} over the allowable")
            nonlin = sum(1 for i in ok if data["hatch"][i] != " ")
            if nonlin:
                parts.append(f"{nonlin} hatched: beyond linear validity")
        if err:
            parts.append(f"{len(err)} failed (grey; e.g. {data['error'][err[0]]})")
        if self.error:
            parts.append(f"error: {self.error}")
        if not self.running and self.done < self.total:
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
        self.on_select(scenario.with_overrides({"name": cell_name(self.spec, row, scenario)}))

    def select_row(self, row: int):
        """Act as if the cell of ``row`` were clicked (tests)."""
        self.source.selected.indices = [list(self.source.data["row"]).index(row)]

    # ---- server-side run -----------------------------------------------------------------------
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
        axis = lambda label, sel, lo, hi, n: pn.Column(pn.pane.Markdown(f"**{label}**", margin=(0, 5)), sel,
                                                        pn.Row(lo, hi, n))
        controls = pn.Row(axis("x", self.x_axis, self.x_lo, self.x_hi, self.x_n),
                          axis("y", self.y_axis, self.y_lo, self.y_hi, self.y_n),
                          pn.Column(pn.Row(self.run_button, self.stop_button), self.progress))
        return pn.Column(controls, self.status,
                         pn.Row(pn.pane.Bokeh(self.ratio_fig, sizing_mode="stretch_width"),
                                pn.pane.Bokeh(self.deflection_fig, sizing_mode="stretch_width"),
                                sizing_mode="stretch_width"),
                         pn.pane.Markdown(f"In-process, at most {MAX_ROWS} cells. Hatched: link rotation beyond "
                                          "the linear model's validity. Grey: rejected or failed scenario (hover "
                                          "for the reason). Larger sweeps, on Dask: `wispsim sweep` (docs/sweeps.md).",
                                          styles={"font-size": "0.85em", "color": "#555"}),
                         sizing_mode="stretch_width")


def cell_name(spec, row: int, scenario: Scenario) -> str:
    """A scenario name that says where it came from, e.g. "fig1 · duration_s 1114 · rate_deg_s 1"."""
    parts = [f"{f.rpartition('.')[2]} {v:.4g}" if isinstance(v, float) else f"{f.rpartition('.')[2]} {v}"
             for f, v in spec.overrides(row).items()]
    return " · ".join([str(scenario.data.get("name", "sweep"))] + parts)[:200]


def _axis_label(field: str) -> str:
    label = LABEL_OF.get(field, field)
    unit = AXES[label][3] if label in AXES else ""
    return f"{label} ({unit})" if unit else label


def sweep_panel(on_select, base_scenario_getter=None):
    """The Sweep view: a Panel viewable (a ``SweepView``, which also holds the state and logic).

    on_select(scenario): called with the clicked cell's Scenario. base_scenario_getter(): the
    scenario to sweep around (read when Run is pressed); default: the fig1 preset.
    """
    return SweepView(on_select, base_scenario_getter)
