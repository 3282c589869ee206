"""3D view of the deflected boom at the cursor time: a small canvas component (``beam3d.js``).

All particles P1..P_{n+2} (``Result.shape``) in the base frame b1 b2 b3, the base body as a box,
the axes b1 b2 b3, lateral deflections multiplied by an exaggeration factor. The scene (ranges,
body, axes) is fixed for a whole run so the animation (driven by the Player through
``state.cursor``) does not rescale; the camera lives in the browser, so rotating or zooming costs
the server nothing and survives new results.

Drawn on a 2D canvas, not WebGL: see the note at the top of ``beam3d.js`` for the measurements.
A ReactiveHTML component, not a JSComponent: the browser compiles a ReactiveHTML script with
``new Function`` as the view renders, whereas Panel 1.9.4 imports a JSComponent's module through
es-module-shims, two imports in a row, each waiting behind the rest of the page's build: the 3D
view was drawn 0.3-0.9 s after the plots (traced in Chromium), the last thing of a page open.
"""

from __future__ import annotations

import pathlib

import numpy as np
import panel as pn
import param
from panel.reactive import ReactiveHTML
from views import shown


def _nice(v: float) -> float:
    """The next of 1, 2, 5 x 10^k at or above v (scene ranges change in steps, not every run)."""
    e = 10.0 ** np.floor(np.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * e >= v * (1 - 1e-12):
            return float(m * e)
    return float(10 * e)


class BeamCanvas(ReactiveHTML):
    """The browser half: draws ``frame`` inside ``scene`` (keys documented in beam3d.js)."""

    scene = param.Dict(default={})
    frame = param.Dict(default={})

    _template = ('<canvas id="canvas" class="ws-beam3d-canvas" style="width: 100%; height: 100%; display: block; '
                 'cursor: grab; touch-action: none; background: white"></canvas>')
    _scripts = {"render": pathlib.Path(__file__).with_name("beam3d.js").read_text(encoding="utf-8"),
                "scene": "if (state.draw) state.draw()", "frame": "if (state.draw) state.draw()",
                "after_layout": "if (state.resize) state.resize()",
                "remove": "state.observer.disconnect()"}


def scene_for(r, k: float) -> dict:
    """Ranges, body and axes for a whole run (lateral lengths in exaggerated metres)."""
    lateral = np.nanmax(np.abs(np.concatenate([r.x_particles.ravel(), r.y_particles.ravel(), [0.0]])))
    z_max = float(np.max(r.length) + r.exit_offset + r.link_length)
    side = max(2.0, 0.04 * z_max)
    w = _nice(max(1.25 * k * lateral, 0.08 * z_max, side))
    return {"w": w, "z_lo": r.exit_offset - 1.5 * side, "z_hi": 1.03 * z_max, "box_side": side,
            "box_top": r.exit_offset, "axis_len": 0.8 * w, "b3_len": 0.25 * z_max, "k": k}


class Beam3D:
    def __init__(self, state, height: int = 430):
        self.state = state
        self.pane = BeamCanvas(height=height, sizing_mode="stretch_width", css_classes=["ws-beam3d"])
        # fixed height, no wrapping: a caption that changes height would re-lay out the page
        self.caption = pn.pane.HTML("", sizing_mode="stretch_width", height=22, margin=(0, 10),
                                    styles={"font-size": "13px", "color": "#1b3a5c", "white-space": "nowrap",
                                            "overflow": "hidden", "text-overflow": "ellipsis"})
        # one watcher: a new result and its cursor arrive in one batch and redraw once
        state.param.watch(self._on_change, ["result", "cursor", "exaggeration"])
        self._redraw(static=True)

    def _redraw(self, static: bool):
        r = self.state.result
        if r is None or not len(r.t):
            return
        i = min(max(self.state.cursor, 0), len(r.t) - 1)
        k = float(self.state.exaggeration)
        p = r.shape(i)
        frame = {"x": (k * p[:, 0]).tolist(), "y": (k * p[:, 1]).tolist(), "z": p[:, 2].tolist()}
        if static:
            self.pane.param.update(scene=scene_for(r, k), frame=frame)
        else:
            self.pane.frame = frame
        scale = r.summary["peak_tip_deflection_m"]
        points = "sample points" if r.model == "continuum" else "links"  # the beam has no links
        self.caption.object = (f"<b>t = {r.t[i]:.0f} s</b> · l = {r.length[i]:.1f} m · "
                               f"n = {int(r.n_links[i])} {points} · tip x₁ = {shown(r.tip_x[i], scale)} m, "
                               f"y₁ = {shown(r.tip_y[i], scale)} m")

    def _on_change(self, *events):
        self._redraw(static=any(e.name in ("result", "exaggeration") for e in events))

    def trace_data(self):
        """Boom coordinates currently shown (for tests)."""
        f = self.pane.frame
        return np.asarray(f["x"]), np.asarray(f["y"]), np.asarray(f["z"])
