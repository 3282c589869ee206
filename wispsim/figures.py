"""The paper's figures (1, 2, 4, 5, 6) as standalone HTML pages (Bokeh, resources inlined: offline)."""

from __future__ import annotations

from pathlib import Path

from .presets import PRESETS, preset
from .simulate import simulate

FIGURES = {"fig1": "Fig. 1", "fig2": "Fig. 2", "fig4": "Fig. 4", "fig5": "Fig. 5", "fig6": "Fig. 6"}


def figure_layout(result, title: str):
    """The paper's panels: tip deflection(s), root moment with the allowable line, boom length."""
    from bokeh.layouts import column
    from bokeh.models import ColumnDataSource, Span
    from bokeh.plotting import figure

    src = ColumnDataSource({"t": result.t, "x1": result.tip_x, "y1": result.tip_y, "M": result.root_moment,
                            "length": result.length})
    kw = dict(width=800, height=220, tools="pan,wheel_zoom,box_zoom,reset,save,hover", x_axis_label="time (s)")
    panels = []
    name = result.scenario.data["name"]
    if name in ("fig5", "fig6"):
        px = figure(title=f"{title}: tip deflection x1", y_axis_label="x1 (m)", **kw)
        px.line("t", "x1", source=src, line_width=2)
        panels.append(px)
    py = figure(title=f"{title}: tip deflection y1", y_axis_label="y1 (m)", **kw)
    py.line("t", "y1", source=src, line_width=2, color="#c0392b")
    panels.append(py)
    pm = figure(title="root bending moment M (Eq. 30)", y_axis_label="M (N m)", x_range=py.x_range, **kw)
    pm.line("t", "M", source=src, line_width=2, color="#2c3e50")
    allowable = result.scenario.boom["allowable_root_moment_Nm"]
    pm.add_layout(Span(location=allowable, dimension="width", line_dash="dashed", line_color="red"))
    pm.y_range.end = max(float(result.root_moment.max()) * 1.1, allowable * 1.05)
    pm.y_range.start = 0
    panels.append(pm)
    if result.scenario.deployment["operation"] != "fixed":
        pl = figure(title="boom length", y_axis_label="length (m)", x_range=py.x_range, **kw)
        pl.line("t", "length", source=src, line_width=2, color="#27ae60")
        panels.append(pl)
    for p in panels[1:]:
        p.x_range = panels[0].x_range
    return column(*panels)


def write_figures(out_dir: Path) -> list[Path]:
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, title in FIGURES.items():
        result = simulate(preset(name))
        layout = figure_layout(result, title)
        html = file_html(layout, INLINE, title=f"wispsim {title}: {PRESETS[name]['description'][:60]}")
        path = out_dir / f"{name}.html"
        path.write_text(html, encoding="utf-8")
        paths.append(path)
    return paths
