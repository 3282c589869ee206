"""3D view of the deflected boom at the cursor time: ``pn.pane.Plotly`` with ``go.Scatter3d``.

All particles P1..P_{n+2} (``Result.shape``) in the base frame b1 b2 b3, the base body as a box,
the axes b1 b2 b3, lateral deflections multiplied by an exaggeration factor. Scene ranges are fixed
for a whole run so the animation (driven by the Player through ``state.cursor``) does not rescale;
``uirevision`` keeps the user's camera when the data change.
"""

from __future__ import annotations

import numpy as np
import panel as pn
import plotly.graph_objects as go

BOX_FACES_I = [0, 0, 4, 4, 0, 0, 1, 1, 0, 0, 3, 3]
BOX_FACES_J = [1, 2, 5, 6, 1, 5, 2, 6, 3, 7, 2, 6]
BOX_FACES_K = [2, 3, 6, 7, 5, 4, 6, 5, 7, 4, 6, 7]


def _box(s: float, top: float):
    h = s / 2
    xs = [-h, h, h, -h, -h, h, h, -h]
    ys = [-h, -h, h, h, -h, -h, h, h]
    zs = [top - s] * 4 + [top] * 4
    return xs, ys, zs


def _nice(v: float) -> float:
    """The next of 1, 2, 5 x 10^k at or above v (scene ranges change in steps, not every run)."""
    e = 10.0 ** np.floor(np.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * e >= v * (1 - 1e-12):
            return float(m * e)
    return float(10 * e)


class Beam3D:
    def __init__(self, state, height: int = 470, defer=None):
        self.state = state
        self._defer = defer or (lambda fn: fn())
        self._deferred = False
        self.fig = go.Figure(data=[
            go.Scatter3d(x=[], y=[], z=[], mode="lines+markers", name="boom (particles)",
                         line=dict(color="#1b3a5c", width=6), marker=dict(size=3, color="#1b3a5c")),
            go.Scatter3d(x=[], y=[], z=[], mode="markers", name="tip P₁", marker=dict(size=6, color="#d62728")),
            go.Mesh3d(x=[], y=[], z=[], i=BOX_FACES_I, j=BOX_FACES_J, k=BOX_FACES_K, name="base body B",
                      color="#b0b7c3", opacity=0.55, flatshading=True, showlegend=True, hoverinfo="name"),
            go.Scatter3d(x=[], y=[], z=[], mode="lines+text", name="b₁ b₂ b₃", text=[],
                         textfont=dict(size=14, color="#333333"), line=dict(color="#555555", width=4),
                         hoverinfo="skip"),
        ])
        self.fig.update_layout(
            margin=dict(l=0, r=0, t=0, b=0), uirevision="keep", showlegend=True,
            legend=dict(x=0, y=1, bgcolor="rgba(255,255,255,0.6)", font=dict(size=10)),
            scene=dict(aspectmode="manual", aspectratio=dict(x=0.6, y=0.6, z=1.6),
                       camera=dict(eye=dict(x=1.6, y=1.3, z=0.5), up=dict(x=0, y=0, z=1)),
                       xaxis=dict(title="b₁ (m)"), yaxis=dict(title="b₂ (m)"), zaxis=dict(title="b₃ (m)")),
        )
        # an empty template: plotly's default one is ~100 kB, re-validated whenever the pane re-renders
        self.fig.update_layout(template=go.layout.Template(), paper_bgcolor="white",
                               font=dict(family="system-ui, sans-serif", size=11))
        # fixed height, no wrapping: a caption that changes height would resize the WebGL canvas
        self.caption = pn.pane.HTML("", sizing_mode="stretch_width", height=22, margin=(0, 10),
                                    styles={"font-size": "13px", "color": "#1b3a5c", "white-space": "nowrap",
                                            "overflow": "hidden", "text-overflow": "ellipsis"})
        # Updates go out as plotly restyle / relayout messages (fig.plotly_restyle / plotly_update,
        # which the pane forwards to Plotly.restyle in the browser) rather than re-rendering the pane:
        # a re-render is a Plotly.react + resize that rebuilds the WebGL scene (shader compiles), far
        # too slow per Player frame in software GL. No batch_update(): panel 1.9.4 forwards its
        # "undefined" placeholders for untouched traces, which Bokeh cannot serialise.
        self.pane = pn.pane.Plotly(self.fig, height=height, sizing_mode="stretch_width",
                                   config={"displaylogo": False, "responsive": True})
        self._static_for = None
        # one watcher: a new result and its cursor arrive in one batch and redraw once
        state.param.watch(self._on_change, ["result", "cursor", "exaggeration"])
        if state.result is not None:
            self._on_result()

    # ---- geometry ------------------------------------------------------------------------------
    def _set_static(self, r, k):
        """Ranges, box and axes for the whole run (do not change while the Player animates)."""
        lateral = np.nanmax(np.abs(np.concatenate([r.x_particles.ravel(), r.y_particles.ravel(), [0.0]])))
        zmax = float(np.max(r.length) + r.exit_offset + r.link_length)
        s = max(2.0, 0.04 * zmax)  # base body side
        w = _nice(max(1.25 * k * lateral, 0.08 * zmax, s))
        top = r.exit_offset
        key = (s, w, top, zmax, k)
        if key == self._static_for:  # same scene: no relayout (each one costs a WebGL scene rebuild)
            return
        self._static_for = key
        bx, by, bz = _box(s, top)
        a = 0.8 * w
        self.fig.plotly_update(
            restyle_data={"x": [bx, [0, a, None, 0, 0, None, 0, 0]], "y": [by, [0, 0, None, 0, a, None, 0, 0]],
                          "z": [bz, [0, 0, None, 0, 0, None, 0, 0.25 * zmax]],
                          "text": [[""] * 8, ["", "b₁", "", "", "b₂", "", "", "b₃"]]},
            relayout_data={"scene.xaxis.range": [-w, w], "scene.yaxis.range": [-w, w],
                           "scene.zaxis.range": [top - 1.5 * s, zmax * 1.03],
                           "scene.xaxis.title.text": f"b₁ (m, ×{k:g})", "scene.yaxis.title.text": f"b₂ (m, ×{k:g})"},
            trace_indexes=[2, 3])

    def _update_shape(self, r, i, k):
        p = r.shape(i)
        self.fig.plotly_restyle({"x": [k * p[:, 0], [k * p[0, 0]]], "y": [k * p[:, 1], [k * p[0, 1]]],
                                 "z": [p[:, 2], [p[0, 2]]]}, trace_indexes=[0, 1])
        n = int(r.n_links[i])
        # the caption is a separate pane: a changing plotly layout costs a fuller redraw per frame
        self.caption.object = (f"<b>t = {r.t[i]:.0f} s</b> · l = {r.length[i]:.1f} m · n = {n} links · "
                               f"tip x₁ = {r.tip_x[i]:.3g} m, y₁ = {r.tip_y[i]:.3g} m")

    def _redraw(self, *_, static=False):
        r = self.state.result
        if r is None or not len(r.t):
            return
        i = min(max(self.state.cursor, 0), len(r.t) - 1)
        k = float(self.state.exaggeration)
        if static:
            self._set_static(r, k)
        self._update_shape(r, i, k)

    def _on_result(self, *_):
        self._redraw(static=True)

    def _on_change(self, *events):
        if any(e.name == "result" for e in events):
            if not self._deferred:
                self._deferred = True
                self._defer(self._deferred_redraw)
            return
        if self._deferred:  # a redraw with the new ranges is on its way
            return
        self._redraw(static=any(e.name == "exaggeration" for e in events))

    def _deferred_redraw(self):
        self._deferred = False
        self._redraw(static=True)

    def trace_data(self):
        """Boom coordinates currently shown (for tests)."""
        b = self.fig.data[0]
        return np.asarray(b.x), np.asarray(b.y), np.asarray(b.z)
