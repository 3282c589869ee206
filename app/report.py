"""The downloadable design-review report: one standalone HTML file of what the dashboard shows.

The scenario (JSON), the summary cards, the three time-history plots (with the pins and overlays
on screen) and the model and wispsim version, built from the session's state. Bokeh's JavaScript
and the dashboard's CSS are inlined, so the file opens on a machine with no network and no server.
"""

from __future__ import annotations

import asyncio
import datetime
import html
import pathlib
import types

from bokeh.embed import components
from bokeh.embed.bundle import bundle_for_objs_and_resources
from bokeh.layouts import column
from bokeh.resources import INLINE

import wispsim
from views import MODEL_NAMES, TracePlots, summary_html

CSS = (pathlib.Path(__file__).resolve().parent.parent / "assets" / "wispsim.css").read_text(encoding="utf-8")

PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
{resources}
<style>
{css}
body {{ margin: 16px 24px; color: #222; }}
h1 {{ font-size: 20px; color: #1b3a5c; margin: 0 0 4px 0; }}
.ws-report-meta {{ font-size: 12.5px; color: #56627a; margin-bottom: 12px; }}
.ws-report-plots {{ max-width: 1100px; margin: 12px 0; }}
pre.ws-report-scenario {{ background: #f4f6f9; border: 1px solid #d5dbe3; border-radius: 6px; padding: 8px 12px;
  font-size: 12px; white-space: pre-wrap; overflow-wrap: anywhere; }}
</style>
</head>
<body>
<h1>{title}</h1>
<div class="ws-report-meta">{meta}</div>
{summary}
<div class="ws-report-plots">{plots_div}</div>
<h2 style="font-size: 15px; color: #1b3a5c;">Scenario (load it in the dashboard or run it with
<code>wispsim run scenario.json</code>)</h2>
<pre class="ws-report-scenario">{scenario}</pre>
{plots_script}
</body>
</html>
"""


def snapshot(state) -> types.SimpleNamespace:
    """What the report draws, taken from the session's state at one instant."""
    return types.SimpleNamespace(result=state.result, generation=state.generation, cursor=state.cursor,
                                 pinned=list(state.pinned), nonlinear_result=state.nonlinear_result,
                                 beam_result=state.beam_result)


async def report_html_off_loop(state) -> str:
    """``report_html`` of a snapshot, in a worker thread: building and serializing the figures
    takes ~1 s, which on the event loop would stall every session of the server. No context is
    copied into the thread (``run_in_executor``), so the figures see no session document."""
    return await asyncio.get_running_loop().run_in_executor(None, report_html, snapshot(state))


def report_html(state) -> str:
    """The report of ``state``'s shown result (an AppState or its ``snapshot``); "" if no run has
    finished."""
    r = state.result
    if r is None:
        return ""
    plots = TracePlots(state, live=False)
    for fig in plots.figs:
        fig.sizing_mode = "stretch_width"
    layout = column(*plots.figs, sizing_mode="stretch_width")
    script, div = components(layout)
    # only the code these figures need, inlined; in a Panel process the resources also list the
    # extensions' files by relative URL (Tabulator's), which a standalone file could not load
    bundle = bundle_for_objs_and_resources([layout], INLINE)
    resources = bundle.scripts() + "".join(f"<style>{css}</style>" for css in bundle.css_raw)
    model = r.summary["model"]
    name = r.scenario.data["name"]
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    meta = (f"model: <b>{html.escape(MODEL_NAMES.get(model, model))}</b> (<code>{html.escape(model)}</code>, "
            f"{html.escape(r.summary['method'])}) · wispsim {html.escape(wispsim.__version__)} · "
            f"{len(r.t)} outputs to t = {r.t[-1]:.0f} s · made {stamp}. Equations: docs/model.md.")
    return PAGE.format(title=html.escape(f"wispsim report — {name}"), resources=resources, css=CSS,
                       meta=meta, summary=summary_html(r), plots_div=div, plots_script=script,
                       scenario=html.escape(r.scenario.to_json()))
