"""wispsim dashboard (minimal first version): Fig. 1 computed on page open."""
import panel as pn
from bokeh.models import ColumnDataSource
from bokeh.plotting import figure

import wispsim

pn.extension()


def create_app():
    result = wispsim.simulate(wispsim.preset("fig1"))
    src = ColumnDataSource({"t": result.t, "M": result.root_moment, "y": result.tip_y})
    p = figure(height=300, sizing_mode="stretch_width", title="Root moment M (N m) vs t (s)")
    p.line("t", "M", source=src)
    s = result.summary
    md = pn.pane.Markdown(f"**Peak M** {s['peak_root_moment_Nm']:.3f} N m · **peak tip** {s['peak_tip_deflection_m']:.3f} m")
    return pn.template.BootstrapTemplate(title="wispsim", main=[md, pn.pane.Bokeh(p)])


create_app().servable()
