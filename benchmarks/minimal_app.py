"""The reference for the dashboard's page-open time: a minimal Panel app, one slider and one
2,000-point Bokeh line (`panel serve benchmarks/minimal_app.py`; benchmarks/bench_dashboard.py)."""

import numpy as np
import panel as pn
from bokeh.models import ColumnDataSource
from bokeh.plotting import figure

pn.extension(design="native")

t = np.linspace(0.0, 2000.0, 2000)
source = ColumnDataSource({"t": t, "y": np.sin(t / 100.0)})
fig = figure(height=300, sizing_mode="stretch_width", title="minimal")
fig.line("t", "y", source=source)
slider = pn.widgets.FloatSlider(name="frequency", start=0.1, end=5.0, value=1.0)


def on_slider(event):
    source.data = {"t": t, "y": np.sin(event.new * t / 100.0)}


slider.param.watch(on_slider, "value_throttled")
pn.Column(slider, pn.pane.Bokeh(fig, sizing_mode="stretch_width"), sizing_mode="stretch_width").servable()
