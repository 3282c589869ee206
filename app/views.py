"""Time-history plots and summary cards.

Plain Bokeh figures over ``ColumnDataSource`` objects in ``pn.pane.Bokeh`` (a streamed CDS costs
a fraction of a HoloViews DynamicMap + Buffer). A run clears the live source and ``.stream``s each
window the solver yields; pinned runs, the nonlinear check and the continuous beam are extra
sources drawn dashed / dotted / dash-dotted, each made when first drawn. One vertical ``Span`` per
figure is the shared time cursor. ``TracePlots(state, live=False)`` builds the same figures once
from the state, without panes or watchers (the downloadable report).
"""

from __future__ import annotations

import html
import math

import numpy as np
import panel as pn
from bokeh.core.properties import value
from bokeh.models import ColumnDataSource, HoverTool, Span, Title
from bokeh.plotting import figure

PIN_COLOURS = ("#7f7f7f", "#9467bd", "#8c564b", "#e377c2")
LIVE = {"x": "#1f77b4", "y": "#d62728", "M": "#1b3a5c", "l": "#2ca02c"}
NONLINEAR_COLOUR = "#ff7f0e"
BEAM_COLOUR = "#17becf"
FIG_KW = dict(sizing_mode="stretch_width", toolbar_location="right", tools="pan,box_zoom,wheel_zoom,reset,save",
              active_scroll=None)

# thresholds of M / allowable for the card colour
AMBER_FROM, RED_FROM = 0.8, 1.0
# A value below this fraction of its quantity's scale is shown as 0: an exact zero computed in
# double precision comes out ~1e-16 of the scale (x₁ = 4e-17 m beside y₁ = 1 m for a spin about b₁
# alone), while any deflection a user could act on is far above 1e-9 of the largest one.
ROUND_OFF = 1e-9


def shown(value: float, scale: float, fmt: str = ".3g") -> str:
    """``value`` formatted with ``fmt``, or "0" if it is round-off: |value| <= ROUND_OFF * |scale|."""
    return "0" if abs(value) <= ROUND_OFF * abs(scale) else format(value, fmt)


def _empty():
    return {"t": np.zeros(0), "tip_x": np.zeros(0), "tip_y": np.zeros(0), "M": np.zeros(0), "length": np.zeros(0)}


def _rows(r) -> dict:
    return {"t": np.asarray(r.t, float), "tip_x": np.asarray(r.tip_x, float), "tip_y": np.asarray(r.tip_y, float),
            "M": np.asarray(r.root_moment, float), "length": np.asarray(r.length, float)}


def _finish(fig, legend_items=None):
    fig.xaxis.axis_label = "t (s)"
    fig.title.text_font_size = "12pt"
    fig.toolbar.logo = None
    for r in fig.renderers:  # nothing is ever selected or muted: "auto" draws the same without two
        r.nonselection_glyph = r.muted_glyph = "auto"  # extra glyph models per line (page build time)
    if fig.legend:
        fig.legend.location = "top_left"
        fig.legend.click_policy = "hide"
        fig.legend.label_text_font_size = "9pt"
        fig.legend.background_fill_alpha = 0.6
    return fig


class TracePlots:
    """Tip deflection, root moment with the allowable line, boom length; shared x range and cursor."""

    def __init__(self, state, live: bool = True):
        self.state = state
        self.src = ColumnDataSource(_empty(), name="live")
        self.allow_src = ColumnDataSource({"t": [0.0, 1.0], "A": [135.0, 135.0]}, name="allowable")

        self.f_tip = figure(height=230, title="Tip deflection x₁, y₁ (m)", y_axis_label="m", **FIG_KW)
        self.f_M = figure(height=230, title="Root bending moment M (N·m)", y_axis_label="N·m",
                          x_range=self.f_tip.x_range, **FIG_KW)
        # the peak against the allowable on a line of its own: one title line was cut at 1280 px
        self.M_note = Title(text="", text_font_size="10pt", text_font_style="normal")
        self.f_M.add_layout(self.M_note, "above")
        self.f_len = figure(height=190, title="Boom outside length l (m)", y_axis_label="m",
                            x_range=self.f_tip.x_range, **FIG_KW)
        self.figs = (self.f_tip, self.f_M, self.f_len)

        rx = self.f_tip.line("t", "tip_x", source=self.src, line_color=LIVE["x"], line_width=2, legend_label="x₁")
        ry = self.f_tip.line("t", "tip_y", source=self.src, line_color=LIVE["y"], line_width=2, legend_label="y₁")
        rm = self.f_M.line("t", "M", source=self.src, line_color=LIVE["M"], line_width=2, legend_label="M")
        rl = self.f_len.line("t", "length", source=self.src, line_color=LIVE["l"], line_width=2, legend_label="l")
        # the allowable moment, drawn as data so the y range always includes it (the margin is visible)
        self.allow_r = self.f_M.line("t", "A", source=self.allow_src, line_color="#c0392b", line_dash="dashed",
                                     line_width=2, legend_label="allowable")
        self._m_data_renderers = [rm]  # the M axis fitted to these when zoomed (overlays join as drawn)
        self._zoom_M = False
        # overlay key ("pin0".."pin3", "nonlinear", "beam") -> (source, renderers); made when first
        # drawn: hidden up front, their ~115 models were a quarter of the page a session builds
        self._overlays: dict[str, tuple[ColumnDataSource, list]] = {}
        for fig, rends, fmt in ((self.f_tip, [rx, ry], "@tip_x{0.0000} / @tip_y{0.0000} m"),
                                (self.f_M, [rm], "@M{0.000} N·m"), (self.f_len, [rl], "@length{0.00} m")):
            fig.add_tools(HoverTool(renderers=rends, mode="vline", tooltips=[("t", "@t{0.0} s"), ("", fmt)]))

        self.cursors = [Span(location=0.0, dimension="height", line_color="#555555", line_width=1.5,
                             line_dash="dotdash", name="cursor") for _ in self.figs]
        for fig, span in zip(self.figs, self.cursors):
            fig.add_layout(span)
            _finish(fig)
        self._legend_visibility()
        self._gen = None
        self._fresh = False
        if not live:  # a snapshot of what the user sees now
            self._on_result()
            self._on_pins()
            self._on_nonlinear()
            self._on_beam()
            return
        self.panes = [pn.pane.Bokeh(f, sizing_mode="stretch_width") for f in self.figs]

        state.param.watch(self._on_started, "started")
        state.param.watch(self._on_chunk, "chunk")
        state.param.watch(self._on_result, "result")
        state.param.watch(self._on_cursor, "cursor")
        state.param.watch(self._on_pins, "pinned")
        state.param.watch(self._on_nonlinear, "nonlinear_result")
        state.param.watch(self._on_beam, "beam_result")
        if state.result is not None:
            self._on_result()

    # ---- streaming ---------------------------------------------------------------------------
    def _overlay_lines(self, key: str):
        """The source and lines of overlay ``key``, made on first use."""
        if key in self._overlays:
            return self._overlays[key]
        src = ColumnDataSource(_empty(), name=key)
        if key.startswith("pin"):
            i = int(key[3:])
            kw = dict(line_color=PIN_COLOURS[i], line_dash="dashed", line_width=1.5)
            lab = f"pin {i + 1}"
            lines = [(self.f_tip, "tip_y", lab), (self.f_tip, "tip_x", lab), (self.f_M, "M", lab),
                     (self.f_len, "length", lab)]
        else:
            kw = (dict(line_color=NONLINEAR_COLOUR, line_dash="dotted", line_width=2.5) if key == "nonlinear"
                  else dict(line_color=BEAM_COLOUR, line_dash="dashdot", line_width=2))
            lines = [(self.f_tip, "tip_x", f"x₁ {key}"), (self.f_tip, "tip_y", f"y₁ {key}"),
                     (self.f_M, "M", f"M {key}")]
        rends = [fig.line("t", col, source=src, legend_label=lab, visible=False, **kw) for fig, col, lab in lines]
        for r in rends:
            r.nonselection_glyph = r.muted_glyph = "auto"
        self._m_data_renderers += [r for r, (fig, _, _) in zip(rends, lines) if fig is self.f_M]
        self._overlays[key] = (src, rends)
        if self._zoom_M:
            self.set_zoom_M(True)
        return src, rends

    def _on_started(self, event):
        gen, scn = event.new
        self._gen = gen
        self._fresh = True  # the previous run stays drawn until the first window of this one arrives
        self._overlay(None, "nonlinear")
        a = scn.boom["allowable_root_moment_Nm"]
        self._allowable(list(self.allow_src.data["t"]), a)

    def _allowable(self, t, a):
        """The allowable-moment line over ``t`` (sent only when it changes: most runs keep it)."""
        new = {"t": [float(x) for x in t], "A": [a, a]}
        if {k: list(v) for k, v in self.allow_src.data.items()} != new:
            with pn.io.unlocked():
                self.allow_src.data = new

    def _on_chunk(self, event):
        gen, part, _progress = event.new
        if gen != self._gen:
            return
        with pn.io.unlocked():
            if self._fresh:
                self.src.data = _rows(part)
                self._fresh = False
            else:
                self.src.stream(_rows(part))

    def _on_result(self, *_):
        r = self.state.result
        if r is None:
            return
        s = r.summary
        with pn.io.unlocked():
            rows = _rows(r)
            if self._fresh or len(self.src.data["t"]) != len(rows["t"]) or self._gen != self.state.generation:
                self._fresh = False
                self.src.data = rows  # restore after a failed run, or the first page
            a = s["allowable_root_moment_Nm"]
            self._allowable([r.t[0], r.t[-1]], a)
            margin = 1.0 - s["root_moment_ratio"]
            self.M_note.text = (f"peak {100 * s['root_moment_ratio']:.1f} % of the allowable {a:g} N·m · "
                                f"margin {100 * margin:.0f} %")
            self.M_note.text_color = "#c0392b" if margin < 0 else "#222222"
        self._gen = self.state.generation
        self._on_cursor()

    def set_zoom_M(self, zoom: bool):
        """zoom: M axis fitted to the curves; otherwise it always includes the allowable line."""
        self._zoom_M = zoom
        with pn.io.unlocked():
            self.f_M.y_range.renderers = list(self._m_data_renderers) if zoom else "auto"

    def _on_cursor(self, *_):
        r = self.state.result
        if r is None or not len(r.t):
            return
        i = min(max(self.state.cursor, 0), len(r.t) - 1)
        with pn.io.unlocked():
            for span in self.cursors:
                span.location = float(r.t[i])

    def _on_pins(self, *_):
        pins = self.state.pinned
        with pn.io.unlocked():
            for i in range(len(PIN_COLOURS)):
                on = i < len(pins)
                if not on and f"pin{i}" not in self._overlays:
                    continue
                src, rends = self._overlay_lines(f"pin{i}")
                src.data = ({k: np.asarray(pins[i][k], float) for k in ("t", "tip_x", "tip_y", "M", "length")}
                            if on else _empty())
                for rend in rends:
                    rend.visible = on
                if on:  # which run it is ("pin 1" alone said nothing of it)
                    self._relabel(rends, pins[i]["label"])
            self._legend_visibility()

    def _relabel(self, rends, text):
        for fig in self.figs:
            for item in fig.legend[0].items:
                if any(r in rends for r in item.renderers):
                    item.label = value(text)

    def _legend_visibility(self):
        for fig in self.figs:
            for item in fig.legend[0].items:
                item.visible = any(r.visible for r in item.renderers)

    def _on_nonlinear(self, *_):
        self._overlay(self.state.nonlinear_result, "nonlinear")

    def _on_beam(self, *_):
        self._overlay(self.state.beam_result, "beam")

    def _overlay(self, r, key):
        """Draw the overlay run ``r`` (None: hide it)."""
        if r is None and key not in self._overlays:
            return
        with pn.io.unlocked():
            src, renderers = self._overlay_lines(key)
            src.data = _empty() if r is None else _rows(r)
            for rend in renderers:
                rend.visible = r is not None
            self._legend_visibility()


def _card(title: str, value: str, sub: str = "", kind: str = "neutral") -> str:
    return (f'<div class="ws-card ws-{kind}"><div class="ws-card-title">{html.escape(title)}</div>'
            f'<div class="ws-card-value">{value}</div><div class="ws-card-sub">{sub}</div></div>')


MODEL_NAMES = {"linear": "paper's chain", "continuum": "continuous beam", "nonlinear": "nonlinear chain"}


def _versus_beam(result, key: str, beam_key: str, unit: str) -> str:
    """A chain run's difference from the continuous beam on the same scenario (its summary's
    ``discretization_error``: chain / beam - 1), or "" where the summary has none."""
    s = result.summary
    err = (s.get("discretization_error") or {}).get(key)
    if err is None or not math.isfinite(err) or beam_key not in s:
        return ""
    pct = 100.0 * err
    text = f"{pct:+.1f}" if abs(pct) < 9.95 else f"{pct:+.0f}"
    return (f'<div class="ws-disc">chain L = {result.link_length:g} m: <b>{text.replace("-", "−")} %</b> '
            f'{"over" if err >= 0 else "under"} the continuous beam ({s[beam_key]:.4g} {unit})</div>')


def summary_html(result, running: bool = False, progress: float = 0.0) -> str:
    """The summary cards (HTML) for a Result; text is what the browser tests read."""
    if result is None:
        return '<div class="ws-cards"><div class="ws-card">computing Fig. 1…</div></div>'
    s = result.summary
    ratio = s["root_moment_ratio"]
    kind = "red" if ratio >= RED_FROM else ("amber" if ratio >= AMBER_FROM else "green")
    valid = s["linear_valid"]
    tip = s["peak_tip_deflection_m"]
    cards = [
        _card("Peak tip deflection", f'<span class="ws-peak-tip">{tip:.4g}</span> m',
              f'|x₁| <span class="ws-peak-x">{shown(s["peak_tip_x_m"], tip)}</span> m, '
              f'|y₁| <span class="ws-peak-y">{shown(s["peak_tip_y_m"], tip)}</span> m · '
              f't = {s["peak_tip_deflection_time_s"]:.0f} s'
              + _versus_beam(result, "tip_deflection", "beam_peak_tip_deflection_m", "m")),
        _card("Peak root moment M", f'<span class="ws-peak-M">{s["peak_root_moment_Nm"]:.4g}</span> N·m',
              f'<b>{100 * ratio:.1f} %</b> of allowable {s["allowable_root_moment_Nm"]:g} N·m · '
              f't = {s["peak_root_moment_time_s"]:.0f} s'
              + _versus_beam(result, "root_moment", "beam_peak_root_moment_Nm", "N·m"), kind),
        _card("Linear validity", "valid" if valid else "check nonlinear",
              f'{"largest slope of the beam" if s["model"] == "continuum" else "max link rotation"} '
              f'{s["peak_link_rotation_rad"]:.3g} rad (limit {s["linear_validity_limit_rad"]:g})',
              "green" if valid else "amber"),
        _card("Deployment", f'<span class="ws-duration">{s["deployment_duration_s"]:.0f}</span> s',
              f'{result.scenario.deployment["operation"]} → final l = {s["final_length_m"]:.4g} m · '
              f'{s["stage_switches"]} stage switches'),
        _card("Compute", f'{1000 * s["compute_time_s"]:.0f} ms',
              f'{len(result.t)} outputs · <span class="ws-model">{MODEL_NAMES.get(s["model"], s["model"])}</span>'
              f' / {s["method"]}'),
    ]
    flags = "".join(f'<li>{html.escape(f)}</li>' for f in s["flags"])
    flag_html = f'<ul class="ws-flags">{flags}</ul>' if flags else ""
    return f'<div class="ws-cards">{"".join(cards)}</div>{flag_html}'
