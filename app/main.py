"""wispsim dashboard: `panel serve app`.

Everything is built inside ``create_app()``, which Panel runs once per browser session, so every
session has its own state, plots and callbacks. The app holds no physics: ``state.AppState``
builds scenarios with the core's validator and runs ``wispsim``; this file lays out the widgets,
plots, 3D view, files, URL and library around it.
"""

from __future__ import annotations

import asyncio
import functools
import html
import io
import logging
import math
import pathlib
import sys
import time
import urllib.parse

import panel as pn
import panel.io.resources as panel_resources
import param
from bokeh.document import without_document_lock

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # sibling modules (also when main.py is imported by a test)
    sys.path.insert(0, str(HERE))

import wispsim  # noqa: E402
from wispsim.library import LibraryStore, default_path  # noqa: E402
from beam3d import Beam3D  # noqa: E402
from library import LibraryView  # noqa: E402
import limits_view  # noqa: E402
import sweep_view  # noqa: E402
from state import LABELS, AppState, runs_in_flight  # noqa: E402
from report import report_html_off_loop  # noqa: E402
from views import TracePlots, summary_html  # noqa: E402
from offloop import builder_then_document, idle_event, off_loop  # noqa: E402
import heap  # noqa: E402 - after the imports: freezes what they made (heap.py)
import panel_patches  # noqa: E402,F401
import gil  # noqa: E402,F401

log = logging.getLogger("wispsim.app")

# the template's design set globally too: otherwise Panel 1.9.4 renders components without the
# design's base stylesheet and attaches it on each one's first update, a page-wide style
# recalculation that made the first slider move after opening the page ~1 s slower
pn.extension("tabulator", notifications=False, design="native", apply_signatures=False)
# Panel 1.9.4 sends MathJax (1.8 MB of script to download and compile at every page open) to any
# page with an HTML pane; these panes never typeset maths (their ``disable_math`` is on)
panel_resources._panel_use_mathjax = lambda roots: False

ASSETS = HERE.parent / "assets"
CSS = (ASSETS / "wispsim.css").read_text(encoding="utf-8")
STATIC = "app/static"  # app/static -> ../assets, served by Panel at /app/static/
PLAYER_FRAMES = 240
BELOW_THE_FOLD_GAP_MS = 30
BELOW_THE_FOLD_MAX_WAIT_S = 1.0  # how long one such part waits for other sessions' runs
OWN_RUN_MAX_WAIT_S = 5.0  # ... and for its own session's

PRESET_LABELS = {
    "Fig. 1 — extrusion 15→150 m, ω₁ = 1 deg/s": "fig1",
    "Fig. 2 — retraction 150→15 m, ω₁ = 1 deg/s": "fig2",
    "Fig. 4 — spin-up of the 150 m boom": "fig4",
    "Fig. 5 — extrusion, ω₃ = 0.1 ω₁": "fig5",
    "Fig. 6 — retraction, ω₃ = 0.1 ω₁": "fig6",
    "custom (file, library or link)": "custom",
}

# (param, widget kind, soft start, soft end, step)
SLIDERS = {
    "omega1_deg_s": (-3.0, 3.0, 0.01), "omega2_deg_s": (-3.0, 3.0, 0.01), "omega3_deg_s": (-3.0, 3.0, 0.01),
    "rise_time_s": (1.0, 1200.0, 1.0),
    "initial_length_m": (1.0, 300.0, 0.5), "final_length_m": (1.0, 300.0, 0.5),
    "v_max_m_s": (0.01, 0.5, 0.001), "t_max_s": (100.0, 5000.0, 10.0), "duration_s": (100.0, 5000.0, 1.0),
    "hold_s": (0.0, 3000.0, 10.0), "damping_ratio": (0.0, 0.5, 0.005),
    "link_length_m": (1.0, 20.0, 0.5), "exit_offset_m": (0.0, 10.0, 0.1), "dt_s": (0.1, 10.0, 0.1),
}
INPUTS = ("tube_outer_diameter_m", "tube_wall_m", "mass_per_length_kg_m", "youngs_modulus_GPa", "EI_Nm2",
          "EJ_Nm2", "allowable_root_moment_Nm")
CHOICES = {
    "model": {"paper's chain (Eqs. 8–32)": "linear", "continuous beam (docs/model.md)": "continuum"},
    "spin_kind": {"constant ω": "constant", "spin-up (Eq. 33)": "spinup", "table (from a file)": "table"},
    "operation": {"extrude": "extrude", "retract": "retract", "fixed length": "fixed"},
    "profile": {"paper (Eqs. 34/35)": "paper", "smooth": "smooth"},
    "initial_state": {"at rest, undeformed": "rest_undeformed", "steady-spin equilibrium": "steady_spin"},
}


class OfflineTemplate(pn.template.VanillaTemplate):
    """The vanilla template without its one internet resource (the Lato web font from Google):
    engineers run this on closed networks, and system fonts are set in assets/wispsim.css.

    Vanilla rather than Bootstrap: Bootstrap's design attaches bootstrap.min.css to every
    component's shadow root, and the browser's work after an update (style recalculation and
    layout) took 0.3-0.5 s with it against 0.06-0.13 s with the native design, profiled in Chromium."""

    _resources = {"css": {}}


def _signed_in(user: str) -> pn.pane.HTML:
    """Header: who is signed in (Panel's sign-in, docker/serve.sh) and the way out. "logout" is
    relative to the page, so it is Panel's /logout also under a --prefix."""
    return pn.pane.HTML(f'<span class="ws-user">Signed in as <b>{html.escape(user)}</b> · '
                        '<a href="logout" style="color: inherit">Sign out</a></span>',
                        styles={"color": "white", "margin-left": "auto"}, css_classes=["ws-user"])


def _set_widget_value(widget, v, soft=None):
    """Set a widget from the state, keeping its throttled value in step so that moving it back to an
    earlier value later still registers as a change. A slider spans its ``soft`` (start, end) range
    widened to take ``v``, and only as far as the value on screen needs: a mistyped 3000 m would
    otherwise have left the length slider's 1..300 m in its first tenth for good."""
    if isinstance(v, float) and isinstance(widget, pn.widgets.FloatSlider) and soft is not None:
        start, end = min(soft[0], v), max(soft[1], v)
        if (widget.start, widget.end) != (start, end):
            widget.param.update(start=start, end=end)
    if widget.value != v:
        widget.value = v
    if "value_throttled" in widget.param and widget.value_throttled != v:
        with param.edit_constant(widget):
            widget.value_throttled = v


# the sidebar's cards below the preset: (title, fields); NOTE is the damping note's place
NOTE = "damping_note"
COLLAPSED = ("advanced",)
FIELDS_PER_TURN = 5
CARDS = {
    "spin": ("Spin of the base B", ("spin_kind", "omega1_deg_s", "omega2_deg_s", "omega3_deg_s", "rise_time_s")),
    "deployment": ("Deployment", ("operation", "initial_length_m", "final_length_m", "profile", "fit_duration",
                                  "v_max_m_s", "t_max_s", "duration_s", "hold_s")),
    "model": ("Model and output", ("model", "modes", "damping_ratio", NOTE, "link_length_m", "exit_offset_m",
                                   "initial_state", "dt_s")),
    "advanced": ("Advanced: boom properties", INPUTS),
}


class Controls:
    """Widgets bound to the state. Sliders update the state on release (``value_throttled``).

    A card's widgets are made with the card (``card``): the page is built in parts, one per turn of
    the server's event loop, and the watchers below act on the widgets made so far."""

    def __init__(self, state: AppState):
        self.state = state
        self.widgets: dict[str, pn.widgets.Widget] = {}
        self.inputs: dict[str, pn.widgets.Widget] = {}
        self.errors: dict[str, pn.pane.HTML] = {}
        self.containers: dict[str, pn.Column] = {}
        self._syncing = set()
        self.preset = pn.widgets.Select(label="Preset", options=PRESET_LABELS, value=state.preset,
                                        sizing_mode="stretch_width")
        self._bind("preset", self.preset, [(self.preset, "value")], [self.preset])
        self.reset = pn.widgets.Button(label="Reset to preset", button_type="default", width=130,
                                       disabled=state.preset not in wispsim.PRESETS)
        self.reset.on_click(self._reset)
        # a scenario from a file, the library, a link or a sweep has no preset to go back to: the
        # button did nothing when pressed
        state.param.watch(lambda e: setattr(self.reset, "disabled", e.new not in wispsim.PRESETS), "preset")
        self.description = pn.pane.HTML("", css_classes=["ws-note"], stylesheets=[CSS], sizing_mode="stretch_width")
        self.damping_note = pn.pane.HTML("", css_classes=["ws-note"], stylesheets=[CSS], visible=False)
        state.param.watch(self._on_errors, "errors")
        state.param.watch(self._on_visibility, ["spin_kind", "operation", "profile", "fit_duration", "model"])
        state.param.watch(self._on_description, ["scenario", "preset"])
        state.param.watch(self._on_damping_note, "damping_note")
        self._on_description()
        self._on_damping_note()

    def _make(self, pname):
        """The widget(s) of field ``pname``, bound to the state."""
        state = self.state
        if pname in SLIDERS:
            start, end, step = SLIDERS[pname]
            value = getattr(state, pname)
            # a throttled slider plus a number box for exact values (lighter than EditableFloatSlider,
            # whose per-widget JS link made each session's document noticeably slower to build). The
            # box has no bounds: Bokeh's spinner drops a typed value outside them without a word, so
            # every value goes to the validator, which explains a bad one under the widget.
            slider = pn.widgets.FloatSlider(label=LABELS[pname], start=min(start, value), end=max(end, value),
                                            step=step, value=value, sizing_mode="stretch_width",
                                            format="0[.]000", margin=(5, 5, 5, 10))
            box = pn.widgets.FloatInput(value=value, step=step, width=90, align="end", margin=(5, 10, 5, 0))
            self._bind(pname, slider, [(slider, "value_throttled"), (box, "value")], [slider, box])
        elif pname == "modes":
            modes = pn.widgets.IntSlider(label=LABELS["modes"], start=2, end=16, step=2, value=state.modes,
                                         sizing_mode="stretch_width")
            self._bind("modes", modes, [(modes, "value_throttled")], [modes])
        elif pname in INPUTS:
            w = pn.widgets.FloatInput(label=LABELS[pname], value=getattr(state, pname),
                                      placeholder="blank: from the tube" if pname.startswith("E") else "",
                                      sizing_mode="stretch_width")
            self._bind(pname, w, [(w, "value")], [w])
        elif pname in CHOICES:
            options = CHOICES[pname]
            kind = pn.widgets.RadioButtonGroup if pname in ("operation", "profile") else pn.widgets.Select
            kw = dict(button_type="default") if kind is pn.widgets.RadioButtonGroup else {}
            w = kind(label=LABELS[pname] if kind is pn.widgets.Select else "", options=options,
                     value=getattr(state, pname), sizing_mode="stretch_width", **kw)
            self._bind(pname, w, [(w, "value")], [w])
        else:  # fit_duration
            w = pn.widgets.Checkbox(label=LABELS[pname], value=getattr(state, pname))
            self._bind(pname, w, [(w, "value")], [w])

    def _bind(self, pname, main, sources, targets):
        """Widgets -> state on ``sources`` (widget, attribute); state -> every widget in ``targets``."""
        self.widgets[pname] = main
        row = targets[0] if len(targets) == 1 else pn.Row(*targets, sizing_mode="stretch_width", margin=0)
        self.containers[pname] = pn.Column(row, margin=0, sizing_mode="stretch_width",
                                           css_classes=[f"ws-w-{pname}"])  # stable hook for the tests
        if len(targets) > 1:
            self.inputs[pname] = targets[1]

        def to_state(event, pname=pname):
            if pname in self._syncing:
                return
            if event.new is None and pname not in ("EI_Nm2", "EJ_Nm2"):
                event.obj.value = getattr(self.state, pname)  # a cleared box showed blank over the run
                return
            value = event.new
            if isinstance(event.obj, pn.widgets.FloatSlider):  # a drag lands on 1.8699999999999992 for 1.87
                value = round(value, max(0, -math.floor(math.log10(event.obj.step))))
            setattr(self.state, pname, value)

        def to_widgets(event, pname=pname):
            self._syncing.add(pname)
            try:
                for w in targets:
                    _set_widget_value(w, event.new, SLIDERS.get(pname))
            finally:
                self._syncing.discard(pname)

        for w, attr in sources:
            w.param.watch(to_state, attr)
        self.state.param.watch(to_widgets, pname)

    def field(self, pname):
        return self.containers[pname]

    def _reset(self, *_):
        if self.state.preset in wispsim.PRESETS:
            self.state.load_preset(self.state.preset)

    def _on_errors(self, *_):
        """The message under each widget the validator named. A field's error pane is made on its
        first error: made up front, the ~30 hidden panes made every session build ~15 % slower."""
        errs = self.state.errors
        for pname, msg in errs.items():
            if pname not in self.errors and pname in self.containers:
                self.errors[pname] = pn.pane.HTML("", css_classes=["ws-field-error"], stylesheets=[CSS],
                                                  sizing_mode="stretch_width", margin=(0, 10))
                self.containers[pname].append(self.errors[pname])
        for pname, pane in list(self.errors.items()):  # a card's part may add to it from its thread
            msg = errs.get(pname, "")
            pane.object = f"⚠ {html.escape(msg)}" if msg else ""
            pane.visible = bool(msg)

    def _on_visibility(self, *_):
        s = self.state
        w = self.widgets
        moving = s.operation != "fixed"
        paper = s.profile == "paper"
        shown = {"rise_time_s": s.spin_kind == "spinup", "final_length_m": moving, "profile": moving,
                 "fit_duration": moving and paper, "v_max_m_s": moving and paper and not s.fit_duration,
                 "t_max_s": moving and paper, "duration_s": moving and (s.fit_duration or not paper)}
        for pname, visible in shown.items():
            if pname in self.containers:
                self.containers[pname].visible = visible
        if "model" in w:
            if s.model not in w["model"].options.values():  # a file's model with no place in the choice
                w["model"].options = {**w["model"].options, f"{s.model} (from the file)": s.model}
            beam = s.model == "continuum"
            w["link_length_m"].label = f"{LABELS['link_length_m']}{' — unused by the beam' if beam else ''}"
            w["link_length_m"].disabled = self.inputs["link_length_m"].disabled = beam
        if "omega1_deg_s" in w:
            for i in (1, 2, 3):
                p = f"omega{i}_deg_s"
                w[p].label = f"ω{'₁₂₃'[i - 1]} (deg/s){' — final value' if s.spin_kind == 'spinup' else ''}"
                w[p].disabled = self.inputs[p].disabled = s.spin_kind == "table"
        if "hold_s" in w:
            w["initial_length_m"].label = "Initial length (m)" if moving else "Length (m)"
            w["hold_s"].label = "Hold after deployment (s)" if moving else "Simulated time (s)"

    def _on_description(self, *_):
        scn = self.state.scenario
        text = scn.data.get("description", "") if scn is not None else ""
        self.description.object = html.escape(text)

    def _on_damping_note(self, *_):
        self.damping_note.object = html.escape(self.state.damping_note)
        self.damping_note.visible = bool(self.state.damping_note)

    def top(self):
        return pn.Column(self.field("preset"), pn.Row(self.reset), self.description, sizing_mode="stretch_width")

    def make(self, key):
        """The widgets of sidebar card ``key`` of CARDS (once)."""
        for pname in CARDS[key][1]:
            if pname != NOTE and pname not in self.widgets:
                self._make(pname)
        self._on_visibility()
        self._on_errors()

    def card(self, key):
        """Sidebar card ``key`` of CARDS, its widgets made now if they were not; those of a card that
        starts collapsed (Advanced) when it is first opened: its seven inputs were a tenth of a
        session's build on the server, for a card most users never open."""
        title, fields = CARDS[key]
        collapsed = key in COLLAPSED
        card = pn.Card(title=title, collapsed=collapsed, sizing_mode="stretch_width")

        def fill():
            self.make(key)
            card.objects = self._views(fields)

        def on_open(event):
            if not event.new and not card.objects:
                fill()

        if collapsed:
            card.param.watch(on_open, "collapsed")
        else:
            fill()
        return card

    def card_steps(self, key, parent):
        """Steps, one per turn of the server's event loop, that put sidebar card ``key`` in
        ``parent``, FIELDS_PER_TURN fields at a time: a field's Bokeh models cost the server ~8 ms
        (CPU), and the Deployment card in one turn held the loop for 70-85 ms."""
        title, fields = CARDS[key]
        parts = [fields[i:i + FIELDS_PER_TURN] for i in range(0, len(fields), FIELDS_PER_TURN)]
        card = pn.Card(title=title, sizing_mode="stretch_width")

        def first():
            self.make(key)
            card.objects = self._views(parts[0])
            parent.append(card)

        return [first, *[lambda part=part: card.extend(self._views(part)) for part in parts[1:]]]

    def _views(self, fields):
        return [self.damping_note if p == NOTE else self.field(p) for p in fields]


def _sweep_tab(state: AppState, select_single_run):
    def on_select(scenario):
        state.load_scenario(scenario, preset="custom", run=True, message=f"Loaded from the sweep: {scenario.data['name']}")
        select_single_run()

    try:
        return sweep_view.sweep_panel(on_select, lambda: state.scenario)
    except Exception as exc:  # noqa: BLE001 - the single-run view must keep working
        log.exception("sweep view failed")
        return pn.pane.Markdown(f"### The sweep view failed to start\n`{exc!r}`")


def _limits_card(state: AppState):
    def on_load(scenario):
        state.load_scenario(scenario, preset="custom", run=True, message=f"Loaded from the limits: {scenario.data['name']}")

    return limits_view.limits_panel(lambda: state.scenario, on_load)


def _own_scroll(tab):
    return pn.Column(tab, sizing_mode="stretch_width", margin=0, styles={"overflow-x": "auto"})


# Bokeh builds a session's models on the server's event loop, in one go: meanwhile every other
# session of the server waits (benchmarks/bench_dashboard.py measures how long). So a page is built
# in parts, each made in a worker thread while the loop answers the others (offloop.py).


def _in_turns(steps, below_the_fold=(), own_runs=lambda: 0, first_holds_document=False):
    """Run ``steps``, one at a time (each made off the loop: offloop.py), right after the session's
    first part, while the browser loads the page's scripts (it pulls the document with whatever is
    built by then, and drops the patches sent before, which that document includes; the parts built
    after the pull reach it as patches, panel_patches.py), and ``below_the_fold`` once the browser
    has drawn the page (Panel's onload), BELOW_THE_FOLD_GAP_MS apart and each after the runs of the
    server's sessions under way (waiting BELOW_THE_FOLD_MAX_WAIT_S at most) and after the session's
    own (``own_runs()`` of them, OWN_RUN_MAX_WAIT_S at most; they would wait for the part), so that
    updates go first: the browser pulls and draws a smaller page first. With
    ``first_holds_document``, the first step is a session callback, which holds the session's
    document from the start (the browser's pull waits for it); every other step takes the builder
    thread and then its session's document (``builder_then_document``; ``steps`` ahead of any
    part below the fold), so that the session's messages do not wait behind other pages' parts
    queued for the thread. All at once
    where there is no server session (a test building the app). With every part after onload, a
    page opened ~1.5x slower (measured as in benchmarks/bench_dashboard.py); with the parts
    before the runs, 20 sessions changing ω₁ at once while the last pages were still building
    waited up to 1.4 s for them (benchmarks/load_test.py)."""
    doc = pn.state.curdoc
    if doc is None or doc.session_context is None:
        for step in [*steps, *below_the_fold]:
            step()
        return
    pending = list(steps)
    # building: a step popped, not yet done; deferred: since when the next step waits
    later = {"on": False, "deferred": None, "building": False}

    def schedule():
        if later["on"]:
            asyncio.get_running_loop().call_later(BELOW_THE_FOLD_GAP_MS / 1000, _task, next_step)
        else:  # the page's own steps: as soon as the builder is free, before parts below the fold
            _task(next_step)

    async def first_step():  # a session callback: it holds the session's document
        await next_step(locked=True)

    @without_document_lock
    async def first_step_unlocked():
        await next_step()

    async def next_step(locked=False):
        if later["on"]:
            if doc.session_context.destroyed:
                return
            now = time.monotonic()
            if later["deferred"] is None:
                later["deferred"] = now
            waited = now - later["deferred"]
            if (own_runs() and waited < OWN_RUN_MAX_WAIT_S
                    or runs_in_flight() and waited < BELOW_THE_FOLD_MAX_WAIT_S):
                schedule()
                return
        later["building"] = True
        try:
            step = pending.pop(0)
            await (off_loop(doc, step) if locked else builder_then_document(doc, step, urgent=not later["on"]))
        finally:
            later.update(building=False, deferred=None)
        if pending:
            schedule()

    def drawn():
        idle = not pending and not later["building"]  # else the chain under way goes on with them
        pending.extend(below_the_fold)
        later["on"] = True
        if idle and pending:
            schedule()

    # the session exists from then on; the page's first part holds its document from then on, so
    # that the browser's pull waits for it; later parts take the builder first (builder_then_document)
    doc.add_next_tick_callback(first_step if first_holds_document else first_step_unlocked)
    if below_the_fold:
        pn.state.onload(drawn)


_tasks: set = set()


def _task(coroutine_function):
    task = asyncio.ensure_future(coroutine_function())
    _tasks.add(task)  # the loop keeps only a weak reference
    task.add_done_callback(_tasks.discard)


def _build_on_first_view(tabs: pn.Tabs, builders: dict):
    """Fill tab ``i`` with ``builders[i]()`` the first time it is shown, once: the Library and
    Sweep tabs were a quarter of the page's models. (Panel's ``dynamic`` tabs had the Library's
    first render link cdn.holoviz.org, which fails on a closed network.)"""

    def on_active(event):
        build = builders.pop(event.new, None)
        if build is None:
            return

        def fill(tab=tabs[event.new]):
            tab.objects = [build()]

        doc = pn.state.curdoc
        if doc is None or doc.session_context is None:
            fill()
        else:  # a large part: built off the loop like the page's parts below the fold
            _task(functools.partial(builder_then_document, doc, fill, urgent=True))

    tabs.param.watch(on_active, "active")


def _player_frames(n_outputs: int) -> tuple[float, int]:
    """(outputs per Player frame, last frame): at most PLAYER_FRAMES frames over a run."""
    stride = max(1.0, (n_outputs - 1) / (PLAYER_FRAMES - 1))
    return stride, max(int(round((n_outputs - 1) / stride)), 1)


def _query_from_request() -> dict:
    args = pn.state.session_args or {}
    out = {}
    for key in ("preset", "s"):
        if key in args and args[key]:
            raw = args[key][0]
            out[key] = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else str(raw)
    return out


def create_app():
    """The page: the template, answered at once; its contents built in parts (``_in_turns``)."""
    sidebar = pn.Column(sizing_mode="stretch_width", margin=0)
    main = pn.Column(sizing_mode="stretch_width", margin=0)
    template = OfflineTemplate(
        title="wispsim — boom extrusion & retraction from a spinning spacecraft",
        logo=f"{STATIC}/logo.svg", favicon=f"{STATIC}/logo.svg", header_background="#1b3a5c",
        sidebar_width=360, raw_css=[CSS],
        # no header spinner: Panel turns every session's on for any session's callback, and the
        # updates of 20 spinners per event took a quarter of the server's time in the load test
        busy_indicator=None,
        # one root per area: Bokeh re-walks every model of the document for each root it adds
        sidebar=[sidebar],
        main=[main],
        header=[_signed_in(pn.state.user)] if pn.state.user else [],
    )
    _in_turns([lambda: _contents(template, sidebar, main)], first_holds_document=True)
    return template


def _contents(template, sidebar, main):
    state = AppState()
    state.publish = pn.io.hold
    query = _query_from_request()
    pristine = not query.get("s") and query.get("preset", "fig1") in wispsim.PRESETS
    state.load_query(query, run=False)
    if pristine:
        state.run_sync()  # a paper preset: cheap, so the page opens with the result already computed

    controls = Controls(state)

    # ---- status, progress, summary --------------------------------------------------------------
    banner = pn.pane.Alert("", alert_type="info", visible=False, sizing_mode="stretch_width", margin=(0, 5),
                           css_classes=["ws-banner"])
    # always shown (toggling visibility re-lays out the page on every run): blue while streaming
    progress = pn.indicators.Progress(value=100, max=100, bar_color="success", height=8, css_classes=["ws-progress"],
                                      sizing_mode="stretch_width", margin=(2, 10))
    status = pn.pane.HTML("", css_classes=["ws-status"], stylesheets=[CSS], sizing_mode="stretch_width", margin=(0, 10))
    summary = pn.pane.HTML(summary_html(state.result), stylesheets=[CSS], sizing_mode="stretch_width",
                           name="summary")

    def on_message(*_):
        banner.object = html.escape(state.message)
        banner.alert_type = state.message_kind
        banner.visible = bool(state.message)

    def on_progress(*_):
        if state.running and state.progress == 0.0:
            return  # shown from the first window on: most runs end before it, and the bar would flicker
        progress.param.update(value=int(round(100 * state.progress)),
                              bar_color="info" if state.running else "success")
        if state.running:
            status.object = f"computing… {100 * state.progress:.0f} %"

    # the parts of the page made in later turns (below) that on_result updates once they exist
    parts: dict = {}
    frames = {"stride": 1.0, "setting": False}  # Player frame -> output index (at most PLAYER_FRAMES)

    def show_in_player(r):
        frames["stride"], last = _player_frames(len(r.t))
        frames["setting"] = True
        try:  # the state put the cursor at the peak tip deflection
            parts["player"].param.update(end=last, value=int(round(state.cursor / frames["stride"])))
        finally:
            frames["setting"] = False

    def on_result(*_):
        summary.object = summary_html(state.result)
        r = state.result
        if r is not None:
            status.object = (f"<b>{html.escape(r.scenario.data['name'])}</b> · {len(r.t)} outputs to t = {r.t[-1]:.0f} s · "
                             f"solver {1000 * r.compute_time_s:.0f} ms · server update "
                             f"<span class='ws-server-ms'>{1000 * state.last_latency_s:.0f}</span> ms")
            if "player" in parts:
                show_in_player(r)
            for dl, suffix in parts.get("downloads", ()):
                dl.filename = f"{state.file_stem()}{suffix}"
            sync_url()

    state.param.watch(on_message, ["message", "message_kind"])
    state.param.watch(on_progress, ["progress", "running"])
    state.param.watch(on_result, "result")  # first: the numbers reach the browser before the plots

    # ---- plots, 3D view and player ----------------------------------------------------------
    # side by side while both get their minimum width, else the 3D view below the plots
    plots_row = pn.Row(sizing_mode="stretch_width", styles={"flex-wrap": "wrap"})

    def add_plots():  # the figures are the page's largest part: made in a turn of their own
        parts["plots"] = plots = TracePlots(state)
        traces = pn.Column(*plots.panes, sizing_mode="stretch_width", margin=0)
        plots_row.append(pn.Column(traces, sizing_mode="stretch_width",
                                   styles={"flex": "58 1 460px", "min-width": "0"}))

    def add_view3d():
        beam = Beam3D(state, height=430)
        parts["player"] = player = pn.widgets.Player(
            label="time", css_classes=["ws-player"], start=0, end=1, value=0, interval=120, loop_policy="loop",
            show_loop_controls=False, show_value=False, sizing_mode="stretch_width", height=60, scale_buttons=0.8)
        if state.result is not None:
            show_in_player(state.result)

        def on_player(event):
            if not frames["setting"] and state.result is not None:
                state.cursor = min(int(round(event.new * frames["stride"])), len(state.result.t) - 1)

        player.param.watch(on_player, "value")
        exaggeration = pn.widgets.FloatSlider(label="Deflection exaggeration (×)", start=1, end=100, step=1,
                                              value=state.exaggeration, sizing_mode="stretch_width")
        exaggeration.param.watch(lambda e: setattr(state, "exaggeration", float(e.new)), "value_throttled")
        view3d = pn.Column(beam.caption, beam.pane, player, exaggeration, sizing_mode="stretch_width", margin=0)
        plots_row.append(pn.Column(view3d, sizing_mode="stretch_width",
                                   styles={"flex": "42 1 330px", "min-width": "0"}))

    # ---- compare --------------------------------------------------------------------------------
    def add_compare():
        pin_btn = pn.widgets.Button(label="Pin this run", button_type="default", css_classes=["ws-pin"])
        clear_btn = pn.widgets.Button(label="Clear pins", button_type="default")
        nl_btn = pn.widgets.Button(label="Check with nonlinear model", button_type="warning", css_classes=["ws-nl"])
        nl_msg = pn.pane.HTML("", css_classes=["ws-note"], stylesheets=[CSS], sizing_mode="stretch_width")
        zoom_M = pn.widgets.Checkbox(label="fit M axis to the curve", value=False, margin=(12, 10))
        zoom_M.param.watch(lambda e: parts["plots"].set_zoom_M(e.new), "value")
        beam_box = pn.widgets.Checkbox(label="overlay the continuous beam", value=state.overlay_beam,
                                       margin=(12, 10), css_classes=["ws-overlay-beam"],
                                       disabled=state.model != "linear")
        beam_box.param.watch(lambda e: setattr(state, "overlay_beam", e.new), "value")
        state.param.watch(lambda e: setattr(beam_box, "disabled", e.new != "linear"), "model")
        pin_btn.on_click(lambda e: state.pin())
        clear_btn.on_click(lambda e: state.clear_pins())

        async def run_nonlinear(_):
            await state.check_nonlinear()

        nl_btn.on_click(run_nonlinear)
        state.param.watch(lambda e: setattr(nl_msg, "object", html.escape(e.new or "")), "nonlinear_message")
        state.param.watch(lambda e: setattr(nl_btn, "loading", e.new), "nonlinear_running")
        single.extend([pn.Row(pin_btn, clear_btn, zoom_M, beam_box, nl_btn, sizing_mode="stretch_width",
                              styles={"flex-wrap": "wrap"}), nl_msg, status])

    # ---- files ----------------------------------------------------------------------------------
    def files_card():
        stem = state.file_stem()
        dl_csv = pn.widgets.FileDownload(callback=lambda: io.StringIO(state.csv_text()), filename=f"{stem}.csv",
                                         label="Download results (CSV)", button_type="primary",
                                         css_classes=["ws-dl-csv"], sizing_mode="stretch_width")
        dl_json = pn.widgets.FileDownload(callback=lambda: io.StringIO(state.scenario_json()),
                                          filename=f"{stem}.json", label="Download scenario (JSON)",
                                          button_type="default", css_classes=["ws-dl-json"],
                                          sizing_mode="stretch_width")

        async def report_file():
            return io.StringIO(await report_html_off_loop(state))

        dl_report = pn.widgets.FileDownload(callback=report_file, filename=f"{stem}-report.html",
                                            label="Download report (HTML)", button_type="default",
                                            css_classes=["ws-dl-report"], sizing_mode="stretch_width")
        parts["downloads"] = [(dl_csv, ".csv"), (dl_json, ".json"), (dl_report, "-report.html")]
        upload = pn.widgets.FileInput(accept=".json,application/json", multiple=False, sizing_mode="stretch_width",
                                      css_classes=["ws-upload"], label="upload")

        def on_upload(event):
            if event.new is None:
                return
            state.load_upload(event.new, upload.filename or "upload")

        upload.param.watch(on_upload, "value")
        return pn.Card(dl_csv, dl_json, dl_report, pn.pane.HTML("<b>Upload a scenario JSON</b> (≤ 1 MB)",
                                                                stylesheets=[CSS], css_classes=["ws-note"]),
                       upload, title="Files: download / upload", sizing_mode="stretch_width", collapsed=False)

    # ---- URL ------------------------------------------------------------------------------------
    def sync_url():
        if pn.state.location is None:
            return
        q = state.url_query()
        search = "?" + urllib.parse.urlencode(q) if q else ""
        if pn.state.location.search != search:
            pn.state.location.search = search

    # ---- library --------------------------------------------------------------------------------
    def library_tab():
        # relative paths are relative to the directory holding app/ (where `panel serve app` runs)
        library = LibraryView(state, LibraryStore(default_path(base=HERE.parent)), user=pn.state.user)
        if pn.state.curdoc is not None and pn.state.curdoc.session_context is not None:
            library.start_polling()
        return library.panel

    # ---- layout ---------------------------------------------------------------------------------
    single = pn.Column(pn.Row(progress, sizing_mode="stretch_width"), summary, plots_row, sizing_mode="stretch_width")
    # inactive tabs are laid out (visibility: hidden): each tab scrolls its own overflow, so a wide
    # hidden tab cannot make the page scroll sideways in a narrow window
    tabs = pn.Tabs(("Single run", single), ("Library", _own_scroll(pn.Spacer(height=0))),
                   ("Sweep", _own_scroll(pn.Spacer(height=0))),
                   sizing_mode="stretch_width", dynamic=False)

    def select_single_run():
        tabs.active = 0

    _build_on_first_view(tabs, {1: library_tab, 2: lambda: _sweep_tab(state, select_single_run)})

    sidebar.extend([controls.top(), controls.card("spin")])  # a bokeh.client session finds ω1
    main.extend([banner, tabs])  # and the summary in the pulled page

    # the rest of the page in parts, one per turn of the event loop
    _in_turns([
        add_plots,
        add_view3d,
    ], below_the_fold=[
        *controls.card_steps("deployment", sidebar),
        add_compare,
        *controls.card_steps("model", sidebar),
        lambda: single.append(_limits_card(state)),
        lambda: sidebar.extend([controls.card("advanced"), files_card()]),
        heap.page_built,
    ], own_runs=lambda: state.runs_in_flight)
    if pn.state.curdoc is not None and pn.state.curdoc.session_context is not None:
        state.ready = idle_event(pn.state.curdoc).wait
        heap.session_opened()
        pn.state.on_session_destroyed(heap.session_closed)
    on_message()
    on_result()
    if not pristine:
        pn.state.onload(state.run)  # a linked scenario may be long: stream it after the page is up
    template.wispsim_state = state  # for tests / debugging


create_app().servable(title="wispsim")
